//! The store against real SQLite files: every shared check, plus WAL on disk.

mod common;

use attune_store::{Backend, Store};

/// A database file in a scratch folder (removed when the folder is dropped).
fn url(name: &str) -> (String, std::path::PathBuf, tempfile::TempDir) {
    let dir = tempfile::Builder::new().prefix(&format!("attune-store-{name}-")).tempdir().expect("a scratch folder");
    let path = dir.path().join("attune.db");
    (format!("sqlite://{}", path.display()), path, dir)
}

/// A fresh store and the folder that holds it, which must outlive it.
async fn fresh(name: &str) -> (Store, tempfile::TempDir) {
    let (url, _, dir) = url(name);
    let store = Store::open(&url).await.unwrap();
    assert_eq!(store.backend(), Backend::Sqlite);
    (store, dir)
}

#[tokio::test]
async fn the_stores_clock_decides_its_times() {
    let (store, _dir) = fresh("clock").await;
    common::the_stores_clock_decides_its_times(store).await;
}

#[tokio::test]
async fn researcher_tokens() {
    let (store, _dir) = fresh("tokens").await;
    common::researcher_tokens(store).await;
}

#[tokio::test]
async fn audit_log_is_append_only() {
    let (store, _dir) = fresh("audit").await;
    common::audit_log_is_append_only(store).await;
}

#[tokio::test]
async fn outcomes_end_a_participant_once() {
    let (store, _dir) = fresh("outcomes").await;
    common::outcomes_end_a_participant_once(store).await;
}

#[tokio::test]
async fn population_priors() {
    let (store, _dir) = fresh("priors").await;
    common::population_priors_kept_and_erased_with_who_they_pool(store).await;
}

#[tokio::test]
async fn rewards() {
    let (store, _dir) = fresh("rewards").await;
    common::rewards_kept_beside_models_and_erased(store).await;
}

#[tokio::test]
async fn erasure_leaves_a_tombstone() {
    let (store, _dir) = fresh("erasure").await;
    common::erasure_leaves_a_tombstone(store).await;
}

/// The bytes of an erased participant leave the database file and its write-ahead log: their id
/// and their written preference are found in the files before the erasure, and nowhere after.
#[tokio::test]
async fn an_erased_participants_bytes_leave_the_database_file_and_its_log() {
    use attune_study::step_key::StepKey;
    use attune_study::step_payload::StepPayload;
    let (url, path, _dir) = url("erased-bytes");
    let store = Store::open(&url).await.unwrap();
    let study = store.ensure_study("paid", "Paid", 7, "p").await.unwrap();
    let (id, words) = ("PROLIFIC-5f1e9c0a7b", "I want the utensil kept far from the hot stove, zq7x");
    let new = attune_store::NewParticipant { external_id: Some(id), ..common::newcomer(study, "t-erase") };
    let p = store.create_participant(&new).await.unwrap();
    let other = store.create_participant(&common::newcomer(study, "t-other")).await.unwrap();
    let round = attune_study::protocol::RoundId::parse("stove").unwrap();
    store.complete_step(p.id, &StepKey::Preference { round }, &StepPayload::Text { text: words.into() }).await.unwrap();
    for i in 0..40 {
        // the participant rows are rewritten on every answer (their tallies): old copies must go too
        store.record_answer(&common::answer(p.id, i, "state1"), &[]).await.unwrap();
        store.record_answer(&common::answer(other.id, i, "state2"), &[]).await.unwrap();
    }
    let wal = path.with_extension("db-wal");
    let found = |needle: &str| {
        [&path, &wal].iter().any(|f| {
            let bytes = std::fs::read(f).unwrap_or_default();
            bytes.windows(needle.len()).any(|w| w == needle.as_bytes())
        })
    };
    assert!(found(id) && found(words), "before the erasure the files hold the id and the text");
    let erased = store.erase_participant("paid", &p, &attune_store::Actor::command_line("pi")).await.unwrap();
    assert!(erased.log_emptied, "{erased:?}");
    assert!(!found(id), "the external id is gone from {} and its log", path.display());
    assert!(!found(words), "the written preference is gone from {} and its log", path.display());
    assert_eq!(store.answers(other.id).await.unwrap().len(), 40, "the others' answers stay");
}

#[tokio::test]
async fn protocol_changes_under_participants() {
    let (store, _dir) = fresh("protocol-changes").await;
    common::protocol_changes_under_participants(store).await;
}

#[tokio::test]
async fn console_tallies() {
    let (store, _dir) = fresh("tallies").await;
    common::console_tallies(store).await;
}

#[tokio::test]
async fn resume_code_reset() {
    let (store, _dir) = fresh("resume-reset").await;
    common::resume_code_reset(store).await;
}

#[tokio::test]
async fn enrolment_resumes() {
    let (store, _dir) = fresh("enrolment").await;
    common::enrolment_resumes(store).await;
}

#[tokio::test]
async fn a_fresh_file_is_created_in_wal_mode_and_reopens_with_its_data() {
    let (url, path, _dir) = url("reopen");
    common::reopening_keeps_the_data(&url).await;
    assert!(path.exists());
    assert!(path.with_file_name("attune.db-wal").exists(), "WAL journal");
}

#[tokio::test]
async fn the_same_answer_twice_is_recorded_once_and_a_different_one_refused() {
    let (store, _dir) = fresh("idempotent").await;
    common::idempotent_answers(store).await;
}

#[tokio::test]
async fn concurrent_joins_get_distinct_numbers() {
    let (store, _dir) = fresh("joins").await;
    common::concurrent_joins(store).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_participants_rows_are_written_at_once_without_failing() {
    let (store, _dir) = fresh("one-participant").await;
    common::one_participants_writes_at_once(store).await;
}

#[tokio::test]
async fn each_job_is_claimed_once_and_running_jobs_return_to_the_queue() {
    let (store, _dir) = fresh("jobs").await;
    common::jobs_claimed_once(store).await;
}

#[tokio::test]
async fn steps_tokens_and_serving_times_keep_their_first_record() {
    let (store, _dir) = fresh("steps").await;
    common::first_records_kept(store).await;
}

#[tokio::test]
async fn condition_numbers_given_back() {
    let (store, _dir) = fresh("slots").await;
    common::condition_numbers_given_back(store).await;
}

#[tokio::test]
async fn a_full_write_queue_refuses_writes_at_once_and_stores_nothing_of_them() {
    let (store, _dir) = fresh("backpressure").await;
    let study = store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    let p = store.create_participant(&common::newcomer(study, "h")).await.unwrap();
    // a disk that stalls: the batcher cannot commit, writes pile up in the queue
    let held = attune_store::testing::hold_writes(&store).await;
    let n = attune_store::WRITE_QUEUE + 100;
    let writes: Vec<_> = (0..n as i64)
        .map(|i| {
            let store = store.clone();
            let a = attune_store::NewAnswer {
                participant: p.id,
                round: common::round_id("stove"),
                query_index: i,
                answer: attune_sim::Answer::Equal,
                server_ms: 1,
                client_ms: None,
                events: Vec::new(),
            };
            tokio::spawn(async move { store.record_answer(&a, &[]).await })
        })
        .collect();
    // the refusals come at once, while the gate is still held: wait for them, not for a timer
    while writes.iter().filter(|w| w.is_finished()).count() < 100 {
        tokio::task::yield_now().await;
    }
    let mut pending = Vec::new();
    let mut busy = 0;
    for w in writes {
        if w.is_finished() {
            match w.await.unwrap() {
                Err(attune_store::StoreError::Busy(m)) => {
                    assert!(m.contains("waiting"), "{m}");
                    busy += 1;
                }
                other => panic!("nothing is stored while the disk stalls: {other:?}"),
            }
        } else {
            pending.push(w);
        }
    }
    drop(held);
    let mut stored = 0;
    for w in pending {
        match w.await.unwrap() {
            Ok(_) => stored += 1,
            Err(attune_store::StoreError::Busy(_)) => busy += 1,
            Err(e) => panic!("{e}"),
        }
    }
    assert!(busy >= 100, "beyond the queue's {} places the writes were refused: {busy}", attune_store::WRITE_QUEUE);
    assert_eq!(stored + busy, n);
    assert_eq!(store.answers(p.id).await.unwrap().len(), stored, "exactly the acknowledged answers are stored");
}

/// A PostgreSQL URL whose server never answers (a socket that takes connections into its backlog
/// and says nothing, as behind a firewall that drops packets) is reported once the timeout has
/// passed, naming the host and port; no error ever shows a password, a mistyped scheme's included.
#[tokio::test]
async fn a_database_that_does_not_answer_is_reported_in_time_naming_where_and_no_password() {
    use std::time::{Duration, Instant};
    let silent = std::net::TcpListener::bind("127.0.0.1:0").expect("a loopback port");
    let port = silent.local_addr().unwrap().port();
    let url = format!("postgres://lab:s3cret@127.0.0.1:{port}/attune?sslpassword=s3cret");
    let started = Instant::now();
    let e = Store::open_within(&url, Duration::from_millis(500)).await.expect_err("nobody answers");
    let waited = started.elapsed();
    let text = e.to_string();
    assert!(matches!(e, attune_store::StoreError::Connect { .. }), "{text}");
    assert!(text.contains(&format!("at 127.0.0.1:{port}")), "{text}");
    assert!(!text.contains("s3cret"), "{text}");
    assert!(waited >= Duration::from_millis(500) && waited < Duration::from_secs(5), "gave up after {waited:?}");
    let typo = Store::open("postgress://lab:s3cret@db/attune").await.expect_err("no such scheme").to_string();
    assert!(typo.contains("`postgress://lab:***@db/attune`") && !typo.contains("s3cret"), "{typo}");
    drop(silent);
}

#[tokio::test]
async fn stored_credentials_open_nothing() {
    let (store, _dir) = fresh("credentials").await;
    common::stored_credentials_open_nothing(store).await;
}

#[tokio::test]
async fn legacy_resume_codes_are_sealed() {
    let (store, _dir) = fresh("legacy").await;
    common::legacy_resume_codes_are_sealed(store).await;
}
