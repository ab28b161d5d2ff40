//! Checks every backend must pass; each takes a freshly migrated, empty store.

use attune_store::{
    Actor, AuditAction, Enrolment, ExternalIds, JobStatus, NewAnswer, NewParticipant, NewResearcherToken, RESUME_TRIES,
    Role, Store, StoreError, now_ms,
};
use std::collections::HashSet;

pub use attune_store::testing::newcomer;
use attune_study::devices::Device;
use attune_study::protocol::RoundId;

/// A condition of its own for each condition number.
pub fn condition(n: i64) -> attune_study::counterbalance::ConditionNames {
    attune_study::counterbalance::ConditionNames {
        round_order: vec![round_id(&format!("round-{n}"))],
        model_orders: Vec::new(),
    }
}

/// A round id the tests name.
pub fn round_id(id: &str) -> RoundId {
    id.parse().expect("a round id")
}

pub fn answer(participant: attune_store::ParticipantId, index: i64, answer: &str) -> NewAnswer {
    NewAnswer {
        participant,
        round: round_id("stove"),
        query_index: index,
        answer: answer.parse().expect("an answer name"),
        server_ms: 900 + index,
        client_ms: Some(850),
        events: vec![attune_study::interaction::InteractionEvent::Seen { which: 1, t_ms: Some(120) }],
    }
}

/// Data survives closing and reopening the store at `url`; a changed protocol is refused.
pub async fn reopening_keeps_the_data(url: &str) {
    let store = Store::open(url).await.unwrap();
    let study = store.ensure_study("demo", "Demo", 7, "protocol v1").await.unwrap();
    let p = store
        .create_participant(&NewParticipant {
            study,
            token_hash: "h1",
            external_id: Some("PROLIFIC-1"),
            recruiter: attune_store::RecruiterIds { study: Some("STUDY-7"), session: Some("SESSION-1") },
            join_key: None,
            resume_code: None,
            max_participants: None,
            device: Some(Device::Phone),
            screen: Some("390x844@3"),
            completion_code: "C1",
            idle_after_ms: 1_800_000,
            pilot: false,
        })
        .await
        .unwrap();
    store.record_answer(&answer(p.id, 0, "state1"), &[]).await.unwrap();
    drop(store);
    // Reopening applies no migration twice and keeps the data.
    let store = Store::open(url).await.unwrap();
    assert_eq!(store.ensure_study("demo", "Demo", 7, "protocol v1").await.unwrap(), study);
    let back = store.participant_by_token("h1").await.unwrap().unwrap();
    assert_eq!(back.external_id.as_deref(), Some("PROLIFIC-1"));
    assert_eq!((back.device, back.screen.as_deref()), (Some(Device::Phone), Some("390x844@3")));
    assert_eq!(
        (back.recruiter_study.as_deref(), back.recruiter_session.as_deref()),
        (Some("STUDY-7"), Some("SESSION-1")),
        "the recruiter's ids of the submission"
    );
    assert_eq!(store.answers(p.id).await.unwrap().len(), 1);
    assert_eq!(store.answer_counts(p.id).await.unwrap(), vec![(round_id("stove"), 1)]);
    assert_eq!(store.participant_by_number(study, p.number).await.unwrap(), Some(back.clone()));
    assert_eq!(store.participant_by_number(study, p.number + 1).await.unwrap(), None);
    // a changed protocol under the same slug is refused once someone has joined...
    let refused = store.ensure_study("demo", "Demo", 7, "protocol v2").await;
    assert!(
        matches!(&refused, Err(StoreError::Conflict(m)) if m.contains("participants under another version")),
        "{refused:?}"
    );
    // ...and taken while no one has: a protocol edited before its study starts
    let fresh = store.ensure_study("empty", "Empty", 7, "protocol v1").await.unwrap();
    assert_eq!(store.ensure_study("empty", "Empty again", 8, "protocol v2").await.unwrap(), fresh);
    assert_eq!(store.ensure_study("empty", "Empty again", 8, "protocol v2").await.unwrap(), fresh);
    assert!(matches!(store.ensure_study("demo", "Demo", 7, "protocol v2").await, Err(StoreError::Conflict(_))));
}

pub async fn idempotent_answers(store: Store) {
    let study = store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    let p = store.create_participant(&newcomer(study, "h")).await.unwrap();
    let first = store.record_answer(&answer(p.id, 3, "equal"), &[]).await.unwrap();
    let again = store.record_answer(&answer(p.id, 3, "equal"), &[]).await.unwrap();
    assert_eq!(first, again);
    assert_eq!(store.answers(p.id).await.unwrap(), vec![first.clone()]);
    // the events are the export's to read, as submitted
    let with_events = store.answers_with_events(p.id).await.unwrap();
    assert_eq!(with_events, vec![(first.clone(), serde_json::json!([{ "kind": "seen", "which": 1, "t_ms": 120 }]))]);
    let other = store.record_answer(&answer(p.id, 3, "state2"), &[]).await;
    assert!(matches!(other, Err(StoreError::Conflict(m)) if m.contains("already answered `equal`")));
    assert_eq!(first.server_ms, 903);
    assert_eq!(first.client_ms, Some(850));
}

pub async fn concurrent_joins(store: Store) {
    let study = store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    let mut tasks = Vec::new();
    for i in 0..64 {
        let s = store.clone();
        tasks.push(tokio::spawn(async move {
            s.create_participant(&newcomer(study, &format!("h{i}"))).await.unwrap().number
        }));
    }
    let mut numbers = Vec::new();
    for t in tasks {
        numbers.push(t.await.unwrap());
    }
    numbers.sort();
    assert_eq!(numbers, (0..64).collect::<Vec<i64>>());
}

/// An external id enrols once per study, and never takes over on its own: a join repeated with
/// its key resumes the participant with the new token (the old one stops working); a join from
/// elsewhere with their id resumes them only with their resume code (wrong codes are counted and,
/// at [`RESUME_TRIES`], locked), and never once they have finished. Concurrent joins with one id
/// make one participant.
pub async fn enrolment_resumes(store: Store) {
    let study = store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    let other = store.ensure_study("other", "Other", 7, "q").await.unwrap();
    let join = |study: attune_store::StudyId,
                token: &'static str,
                external_id: Option<&'static str>,
                join_key: Option<&'static str>,
                resume_code: Option<&'static str>| {
        let s = store.clone();
        async move {
            s.enrol(&NewParticipant {
                external_id,
                recruiter: Default::default(),
                join_key,
                resume_code,
                ..newcomer(study, token)
            })
            .await
            .unwrap()
        }
    };
    let Enrolment::New(first) = join(study, "t1", Some("PROLIFIC-7"), Some("k1"), None).await else {
        panic!("a new id enrols")
    };
    let code: &'static str = Box::leak(first.resume_code.clone().into_boxed_str());
    assert_eq!(code.len(), 11, "a code of their own: {code}");
    assert_eq!(store.participant_by_id(first.id).await.unwrap().unwrap().resume_code, code, "the same on every read");
    let spelt = Box::leak(code.to_lowercase().replace('-', " ").into_boxed_str());
    // the id alone: nothing changes, the session stays theirs
    assert_eq!(join(study, "t2", Some("PROLIFIC-7"), Some("k2"), None).await, Enrolment::ResumeCodeNeeded);
    assert_eq!(join(study, "t2", Some("PROLIFIC-7"), None, None).await, Enrolment::ResumeCodeNeeded);
    assert_eq!(store.participant_by_token("t1").await.unwrap().map(|p| p.id), Some(first.id));
    assert_eq!(store.participant_by_token("t2").await.unwrap(), None);
    // a wrong code is counted; the right one (as people type it) resumes on the new device
    assert_eq!(
        join(study, "t2", Some("PROLIFIC-7"), Some("k2"), Some("AAAAA-AAAAA")).await,
        Enrolment::WrongResumeCode { tries_left: RESUME_TRIES - 1 }
    );
    let Enrolment::Resumed(again) = join(study, "t2", Some("PROLIFIC-7"), Some("k2"), Some(spelt)).await else {
        panic!("the id with its code resumes")
    };
    assert_eq!((again.id, again.number), (first.id, first.number));
    assert_eq!(store.participant_by_token("t1").await.unwrap(), None, "the old token stops working");
    assert_eq!(store.participant_by_token("t2").await.unwrap().map(|p| p.id), Some(first.id));
    // the new device's key now finds them: its retried join needs no code
    assert!(
        matches!(join(study, "t2b", Some("PROLIFIC-7"), Some("k2"), None).await, Enrolment::Resumed(p) if p.id == first.id)
    );
    // a join key is bound to the id it came with: with another id it names no one
    assert!(
        matches!(join(study, "t2c", Some("PROLIFIC-8"), Some("k2"), None).await, Enrolment::New(p) if p.id != first.id)
    );
    // a retried join without an id: its key finds what it made
    let Enrolment::New(anon) = join(study, "t3", None, Some("k3"), None).await else { panic!("a keyed join enrols") };
    assert!(matches!(join(study, "t4", None, Some("k3"), None).await, Enrolment::Resumed(p) if p.id == anon.id));
    // once they started, the key has done its job and is gone
    attune_store::testing::start(&store, &anon).await;
    assert!(matches!(join(study, "t4b", None, Some("k3"), None).await, Enrolment::New(p) if p.id != anon.id));
    assert_eq!(store.participant_by_token("t4").await.unwrap().map(|p| p.id), Some(anon.id), "their session stays");
    // ids and keys are per study
    assert!(matches!(join(other, "t5", Some("PROLIFIC-7"), Some("k1"), None).await, Enrolment::New(_)));
    // wrong codes up to the limit lock resuming by code, even with the right one; the browser
    // that holds the session goes on
    let Enrolment::New(target) = join(study, "t6", Some("P01"), Some("k6"), None).await else { panic!() };
    let target_code: &'static str = Box::leak(target.resume_code.clone().into_boxed_str());
    for tries_left in (1..RESUME_TRIES).rev() {
        assert_eq!(join(study, "x", Some("P01"), None, Some("WRONG")).await, Enrolment::WrongResumeCode { tries_left });
    }
    assert_eq!(join(study, "x", Some("P01"), None, Some("WRONG")).await, Enrolment::ResumeLocked);
    assert_eq!(join(study, "x", Some("P01"), None, Some(target_code)).await, Enrolment::ResumeLocked);
    assert_eq!(store.participant_by_token("t6").await.unwrap().map(|p| p.id), Some(target.id));
    assert_eq!(store.participant_by_token("x").await.unwrap(), None);
    // a participant who finished is resumed by no other browser; that they finished is told
    // only to a join with their code (without, the answer is the one every known id gets)
    let Enrolment::New(done) = join(study, "t7", Some("P02"), Some("k7"), None).await else { panic!() };
    let done_code: &'static str = Box::leak(done.resume_code.clone().into_boxed_str());
    attune_store::testing::start(&store, &done).await;
    store.end_participant(done.id, attune_study::outcome::Outcome::Completed, None).await.unwrap();
    assert_eq!(join(study, "y", Some("P02"), None, Some(done_code)).await, Enrolment::Finished);
    assert_eq!(join(study, "y", Some("P02"), None, None).await, Enrolment::ResumeCodeNeeded);
    assert_eq!(
        join(study, "y", Some("P02"), Some("k7"), None).await,
        Enrolment::ResumeCodeNeeded,
        "its key was cleared"
    );
    assert_eq!(store.participant_by_token("t7").await.unwrap().map(|p| p.id), Some(done.id), "their token is kept");
    // concurrent joins with one new id: one participant, one number taken, the others told to
    // bring a code
    let tasks: Vec<_> = (0..16)
        .map(|i| {
            let s = store.clone();
            tokio::spawn(async move {
                let token = format!("c{i}");
                let key = format!("ck{i}");
                s.enrol(&NewParticipant {
                    external_id: Some("PROLIFIC-RACE"),
                    recruiter: Default::default(),
                    join_key: Some(&key),
                    ..newcomer(study, &token)
                })
                .await
                .unwrap()
            })
        })
        .collect();
    let mut outcomes = Vec::new();
    for t in tasks {
        outcomes.push(t.await.unwrap());
    }
    assert_eq!(outcomes.iter().filter(|e| matches!(e, Enrolment::New(_))).count(), 1, "one participant for one id");
    assert!(outcomes.iter().all(|e| matches!(e, Enrolment::New(_) | Enrolment::ResumeCodeNeeded)), "{outcomes:?}");
    let all = store.participants(study).await.unwrap();
    assert_eq!(all.len(), 7, "PROLIFIC-7, PROLIFIC-8, the two keyed joins, P01, P02, PROLIFIC-RACE");
    assert_eq!(store.places_held(study, 1_800_000).await.unwrap(), 2, "a join takes no place: those who started do");
    for p in all.iter().filter(|p| p.started_ms.is_none()).take(3) {
        attune_store::testing::start(&store, p).await;
    }
    assert_eq!(store.places_held(study, 1_800_000).await.unwrap(), 5);
    assert_eq!(store.places_held(other, 1_800_000).await.unwrap(), 0, "counted per study");
    // at its cap a study enrols no one new, and everyone enrolled still comes back
    let capped = |token: &'static str, id: &'static str, resume_code: Option<&'static str>| NewParticipant {
        external_id: Some(id),
        recruiter: Default::default(),
        resume_code,
        max_participants: Some(5),
        ..newcomer(study, token)
    };
    assert!(matches!(store.enrol(&capped("t9", "PROLIFIC-NEW", None)).await, Err(StoreError::Full(_))));
    assert!(matches!(store.enrol(&capped("t10", "PROLIFIC-7", Some(code))).await.unwrap(), Enrolment::Resumed(_)));
    assert_eq!(store.participants(study).await.unwrap().len(), 7);
}

/// Researcher tokens keep their role, scope and expiry; revoking one is final; each change is on
/// the audit log with who made it.
pub async fn researcher_tokens(store: Store) {
    store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    assert_eq!(store.study_slugs().await.unwrap(), vec!["demo".to_string()]);
    let new = |hash, study, expires_ms, role| NewResearcherToken {
        token_hash: hash,
        label: "lab",
        study,
        expires_ms,
        role,
        external_ids: false,
    };
    let cli = Actor::command_line("ada");
    let all = store.create_researcher_token(&new("h-all", None, None, Role::Owner), &cli).await.unwrap();
    let one = store
        .create_researcher_token(&new("h-one", Some("demo"), Some(now_ms() + 60_000), Role::Viewer), &cli)
        .await
        .unwrap();
    let old =
        store.create_researcher_token(&new("h-old", None, Some(now_ms() - 1), Role::Analyst), &cli).await.unwrap();
    let now = now_ms();
    assert_eq!(store.researcher_token("h-all").await.unwrap().unwrap().refusal_at(now), None);
    let scoped = store.researcher_token("h-one").await.unwrap().unwrap();
    assert!(scoped.reaches("demo") && !scoped.reaches("hri26") && all.reaches("hri26"));
    assert_eq!((scoped.role, scoped.sees_external_ids()), (Role::Viewer, ExternalIds::Hidden));
    assert_eq!(old.sees_external_ids(), ExternalIds::Pseudonymised);
    assert_eq!(all.sees_external_ids(), ExternalIds::Real);
    assert!(
        store.researcher_token("h-old").await.unwrap().unwrap().refusal_at(now).is_some_and(|w| w.contains("expired"))
    );
    assert!(store.revoke_researcher_token(one.id, &cli).await.unwrap());
    assert!(!store.revoke_researcher_token(one.id, &cli).await.unwrap(), "a second revoke does nothing");
    assert!(!store.revoke_researcher_token(9999, &cli).await.unwrap());
    let revoked = store.researcher_token("h-one").await.unwrap().unwrap();
    assert!(revoked.refusal_at(now).is_some_and(|w| w.contains("revoked")));
    assert_eq!(store.researcher_token("h-none").await.unwrap(), None);
    let ids: Vec<i64> = store.researcher_tokens().await.unwrap().iter().map(|t| t.id).collect();
    assert_eq!(ids, vec![all.id, one.id, old.id]);

    // The audit log of `demo`: its registration, the every-study tokens, the demo token's making
    // and revoking (once: the second revoke changed nothing and wrote nothing).
    let log = store.audit_log("demo").await.unwrap();
    let acts: Vec<(AuditAction, Option<&str>)> = log.iter().map(|e| (e.action, e.study.as_deref())).collect();
    assert_eq!(
        acts,
        vec![
            (AuditAction::StudyRegistered, Some("demo")),
            (AuditAction::TokenCreated, None),
            (AuditAction::TokenCreated, Some("demo")),
            (AuditAction::TokenCreated, None),
            (AuditAction::TokenRevoked, Some("demo")),
        ]
    );
    assert!(log[1..].iter().all(|e| e.who == "command line (ada)" && e.token_id.is_none() && e.address.is_none()));
    assert!(log[2].detail.contains(&format!("token {} `lab` (viewer, study demo", one.id)), "{}", log[2].detail);
    // Another study's log holds the every-study tokens, never demo's own lines.
    store.ensure_study("hri26", "HRI", 1, "q").await.unwrap();
    let other: Vec<AuditAction> = store.audit_log("hri26").await.unwrap().iter().map(|e| e.action).collect();
    assert_eq!(other, vec![AuditAction::TokenCreated, AuditAction::TokenCreated, AuditAction::StudyRegistered]);
}

/// The audit log takes lines and gives them back; the database itself refuses to change or delete
/// one, whoever asks. Replacing a protocol before anyone joined is a line of its own; a study's
/// pseudonym key is made once.
pub async fn audit_log_is_append_only(store: Store) {
    let study = store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    store.ensure_study("demo", "Demo", 8, "p2").await.unwrap();
    let by = Actor::token(4, "ra laptop", "203.0.113.9");
    store.audit(&by, Some("demo"), AuditAction::Export, "answers.csv (pseudonymised external ids)").await.unwrap();
    let log = store.audit_log("demo").await.unwrap();
    let acts: Vec<AuditAction> = log.iter().map(|e| e.action).collect();
    assert_eq!(acts, vec![AuditAction::StudyRegistered, AuditAction::StudyChanged, AuditAction::Export]);
    let export = &log[2];
    assert_eq!(
        (export.token_id, export.who.as_str(), export.address.as_deref()),
        (Some(4), "ra laptop", Some("203.0.113.9"))
    );
    assert!(log.windows(2).all(|w| w[0].id < w[1].id && w[0].at_ms <= w[1].at_ms));
    let mut emptying =
        vec!["UPDATE audit_log SET who = 'nobody'", "DELETE FROM audit_log", "DELETE FROM audit_log WHERE id = 1"];
    if store.backend() == attune_store::Backend::Postgres {
        // TRUNCATE fires no row trigger; a statement trigger refuses it.
        emptying.push("TRUNCATE audit_log");
    }
    for sql in emptying {
        let refused = attune_store::testing::execute_raw(&store, sql).await.expect_err(sql);
        assert!(refused.to_string().contains("append-only"), "{sql}: {refused}");
    }
    assert_eq!(store.audit_log("demo").await.unwrap(), log, "nothing changed");

    let key = store.pseudonym_key(study, "k1").await.unwrap();
    assert_eq!(key, "k1");
    assert_eq!(store.pseudonym_key(study, "k2").await.unwrap(), "k1", "made once");
}

/// A participant who lost their resume code gets a new one and their tries back; the old one no
/// longer resumes them, and the audit log says who helped.
pub async fn resume_code_reset(store: Store) {
    let study = store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    let join = |token, code| NewParticipant {
        external_id: Some("PROLIFIC-9"),
        recruiter: Default::default(),
        resume_code: code,
        ..newcomer(study, token)
    };
    let Enrolment::New(p) = store.enrol(&join("t1", None)).await.unwrap() else { panic!("a new participant") };
    let old = p.resume_code.clone();
    for _ in 0..attune_store::RESUME_TRIES {
        store.enrol(&join("t2", Some("WRONG-CODE1"))).await.unwrap();
    }
    assert!(matches!(store.enrol(&join("t2", Some(&old))).await.unwrap(), Enrolment::ResumeLocked));
    let owner = Actor::token(1, "pi", "198.51.100.7");
    let new = store.reset_resume_code("demo", &p, &owner).await.unwrap();
    assert_ne!(new, old);
    assert_eq!(store.participant_by_id(p.id).await.unwrap().unwrap().resume_code, new, "shown from now on");
    assert!(matches!(store.enrol(&join("t3", Some(&old))).await.unwrap(), Enrolment::WrongResumeCode { .. }));
    assert!(matches!(store.enrol(&join("t4", Some(&new))).await.unwrap(), Enrolment::Resumed(_)));
    // The right code gave back the try that t3's wrong one took: a mistyped code later in the
    // study does not start from tries already spent.
    let next = store.enrol(&join("t5", Some("WRONG-CODE1"))).await.unwrap();
    assert!(
        matches!(next, Enrolment::WrongResumeCode { tries_left } if tries_left == attune_store::RESUME_TRIES - 1),
        "{next:?}"
    );
    let last = store.audit_log("demo").await.unwrap().pop().unwrap();
    assert_eq!((last.action, last.detail.as_str()), (AuditAction::ResumeCodeReset, "participant 0: a new resume code"));
    assert_eq!(last.address.as_deref(), Some("198.51.100.7"));
}

/// One participant's rows written at once from many connections (two of their models stored by
/// two workers, answers and served queries arriving together), as a busy server does: every write
/// succeeds. On PostgreSQL each such write checks that the participant's part has not ended and
/// then bumps their revision; with a shared lock for the check, two writes each waited for the
/// other's (a deadlock, one write failed), and the job whose model was lost then waited out its
/// lease and was tried twice.
pub async fn one_participants_writes_at_once(store: Store) {
    let study = store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    let p = store.create_participant(&newcomer(study, "h")).await.unwrap();
    const JOBS: i64 = 12;
    for n in 1..=JOBS {
        store.enqueue_job(p.id, &round_id("stove"), n).await.unwrap();
    }
    let model = attune_store::testing::model(1);
    let mut jobs = Vec::new();
    while let Some(job) = store.claim_job(&format!("worker-{}", jobs.len()), 60_000).await.unwrap() {
        jobs.push(job);
    }
    assert_eq!(jobs.len() as i64, JOBS);
    for round in 0..3 {
        let start = std::sync::Arc::new(tokio::sync::Barrier::new(2 * JOBS as usize));
        let mut writes = Vec::new();
        for (k, job) in jobs.iter().enumerate() {
            let (s, go, job, model) = (store.clone(), start.clone(), job.clone(), model.clone());
            writes.push(tokio::spawn(async move {
                go.wait().await;
                if round == 0 {
                    s.finish_job(&job, &model).await.map(|_| ())
                } else {
                    let index = round * 100 + k as i64;
                    s.mark_served(job.participant, &round_id("stove"), index, attune_store::now_ms()).await.map(|_| ())
                }
            }));
            let (s, go) = (store.clone(), start.clone());
            let a = answer(p.id, round * 100 + k as i64, "state1");
            writes.push(tokio::spawn(async move {
                go.wait().await;
                s.record_answer(&a, &[]).await.map(|_| ())
            }));
        }
        for w in writes {
            w.await.unwrap().unwrap_or_else(|e| panic!("round {round}: a write failed: {e}"));
        }
    }
    let done = store.jobs(p.id).await.unwrap();
    assert!(done.iter().all(|j| j.status == JobStatus::Done && j.attempts == 1), "{done:?}");
    assert_eq!(store.answers(p.id).await.unwrap().len() as i64, 3 * JOBS);
}

pub async fn jobs_claimed_once(store: Store) {
    let study = store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    let p = store.create_participant(&newcomer(study, "h")).await.unwrap();
    // the last answer of a round queues its jobs in the same transaction, once
    let last = NewAnswer { round: round_id("human"), ..answer(p.id, 99, "equal") };
    store.record_answer(&last, &[25, 50, 100]).await.unwrap();
    store.record_answer(&last, &[25, 50, 100]).await.unwrap();
    store.enqueue_job(p.id, &round_id("human"), 50).await.unwrap(); // and explicit queueing is idempotent too
    assert_eq!(store.jobs(p.id).await.unwrap().len(), 3);
    let mut claims = Vec::new();
    for w in 0..6 {
        let s = store.clone();
        claims.push(tokio::spawn(async move { s.claim_job(&format!("worker-{w}"), 60_000).await.unwrap() }));
    }
    let mut got = Vec::new();
    for c in claims {
        if let Some(job) = c.await.unwrap() {
            got.push(job.id);
        }
    }
    let distinct: HashSet<_> = got.iter().collect();
    assert_eq!((got.len(), distinct.len()), (3, 3), "three jobs, each claimed by exactly one worker");
    assert!(store.claim_job("late", 60_000).await.unwrap().is_none(), "a live lease is never taken");
    let held = store.jobs(p.id).await.unwrap();
    let holder = |j: &attune_store::TrainingJob| j.claimed_by.clone().unwrap();
    let (a, b, c) = (&held[0], &held[1], &held[2]);
    assert!(store.renew_lease(a, &holder(a), 60_000).await.unwrap(), "its holder renews a lease");
    assert!(!store.renew_lease(a, "someone-else", 60_000).await.unwrap(), "no one else can");
    // b's process died: its lease runs out (renewed into the past here), and the next claim takes it
    assert!(store.renew_lease(b, &holder(b), -1).await.unwrap());
    let again = store.claim_job("again", 60_000).await.unwrap().unwrap();
    assert_eq!((again.id, again.attempts), (b.id, 2));
    assert!(!store.renew_lease(b, &holder(b), 60_000).await.unwrap(), "the old holder lost it");
    // a failed try waits for its retry time, then runs again with its error kept; the last try ends it
    store.fail_job(&again, "first try", Some(attune_store::now_ms() + 60_000)).await.unwrap();
    assert!(store.claim_job("x", 60_000).await.unwrap().is_none(), "not before its retry time");
    store.fail_job(c, "boom", Some(attune_store::now_ms() - 1)).await.unwrap();
    let retried = store.claim_job("x", 60_000).await.unwrap().unwrap();
    assert_eq!((retried.id, retried.attempts, retried.error.as_deref()), (c.id, 2, Some("boom")));
    store.fail_job(&retried, "boom again", None).await.unwrap();
    assert!(store.claim_job("x", 60_000).await.unwrap().is_none(), "a failed job is never claimed");
    // a stopping worker gives its job back at once, and the try does not count
    store.release_job(a, &holder(a)).await.unwrap();
    let job = store.claim_job("next", 60_000).await.unwrap().unwrap();
    assert_eq!((job.id, job.attempts), (a.id, 1));
    // a stopping process's last give-back: whatever is still claimed in a worker's name
    assert_eq!(store.release_jobs_of("next").await.unwrap(), 1);
    assert_eq!(store.release_jobs_of("next").await.unwrap(), 0, "nothing is given back twice");
    let job = store.claim_job("next", 60_000).await.unwrap().unwrap();
    assert_eq!((job.id, job.attempts), (a.id, 1), "the try did not count");
    let model = attune_store::testing::model(2);
    store.finish_job(&job, &model).await.unwrap();
    assert_eq!(
        store.model(p.id, &round_id("human"), job.n_answers).await.unwrap(),
        Some(model),
        "the model kept, as given"
    );
    let jobs = store.jobs(p.id).await.unwrap();
    let status = |id| jobs.iter().find(|j| j.id == id).map(|j| (j.status, j.error.clone())).unwrap();
    assert_eq!(status(a.id), (JobStatus::Done, None));
    assert_eq!(status(b.id), (JobStatus::Queued, Some("first try".to_string())));
    assert_eq!(status(c.id), (JobStatus::Failed, Some("boom again".to_string())));
}

/// A participant who goes idle gives their condition number to the next one to join; those
/// who finished or are active keep theirs, and numbers are otherwise handed out in order.
pub async fn condition_numbers_given_back(store: Store) {
    let study = store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    // A participant takes their number when they start (consent), not when they join.
    let join = |token: &'static str, idle_after_ms: i64| {
        let store = store.clone();
        async move {
            let p = match store.enrol(&NewParticipant { idle_after_ms, ..newcomer(study, token) }).await.unwrap() {
                Enrolment::New(p) => p,
                other => panic!("a join with a new token enrols: {other:?}"),
            };
            let consent = attune_study::step_payload::StepPayload::Seen {};
            match store.start_participant(&p, None, idle_after_ms, &consent, &condition).await {
                Ok(attune_store::Start::Started { condition_number }) => {
                    let now = store.participant_by_id(p.id).await.unwrap().unwrap();
                    assert_eq!(now.condition_number, condition_number);
                    assert_eq!(now.condition, Some(condition(condition_number)), "its condition with it");
                    now
                }
                other => panic!("a start without a cap starts: {other:?}"),
            }
        }
    };
    let hour = 3_600_000;
    let first = join("a", hour).await;
    // joins that never start hold nothing
    for token in ["x1", "x2", "x3"] {
        store.enrol(&NewParticipant { idle_after_ms: hour, ..newcomer(study, token) }).await.unwrap();
    }
    let second = join("b", hour).await;
    assert_eq!((first.condition_number, second.condition_number), (0, 1));
    store.end_participant(first.id, attune_study::outcome::Outcome::Completed, None).await.unwrap();
    // nobody was idle for an hour: the next number
    assert_eq!(join("c", hour).await.condition_number, 2);
    // with a threshold in the future every unfinished participant counts as idle: the first
    // finished and keeps 0, so 1 (given back by the second) is the smallest free number
    let fourth = join("d", -hour).await;
    assert_eq!((fourth.number, fourth.condition_number), (6, 1));
    // activity counts: an answer from the second keeps them active within the hour
    store.record_answer(&answer(second.id, 0, "state1"), &[]).await.unwrap();
    let fifth = join("e", hour).await;
    assert_eq!(fifth.condition_number, 3, "0..=2 are held (finished, answered, started within the hour)");
    assert_eq!(attune_store::testing::start(&store, &fifth).await, attune_store::Start::AlreadyStarted, "once");
}

/// Nothing the database holds opens a session: every text of every participant and token row,
/// replayed as a session token's hash, a join key (with each participant's id) or a resume code,
/// resumes no one; and neither does the plain value of what is stored hashed.
pub async fn stored_credentials_open_nothing(store: Store) {
    let study = store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    let key = "k".repeat(43);
    let mut ids = Vec::new();
    for (i, id) in ["PROLIFIC-1", "PROLIFIC-2", "PROLIFIC-3"].iter().enumerate() {
        let token = format!("token-hash-{i}");
        let p = store
            .create_participant(&NewParticipant {
                external_id: Some(id),
                join_key: Some(&key),
                recruiter: attune_store::RecruiterIds { study: Some("ST"), session: Some("SE") },
                ..newcomer(study, &token)
            })
            .await
            .unwrap();
        ids.push((id.to_string(), p));
    }
    let started = &ids[1].1;
    attune_store::testing::start(&store, started).await;
    let values = attune_store::testing::text_values(&store, "participants").await;
    assert!(!values.iter().any(|v| v.contains(&key)), "the join key is not stored as sent");
    for (_, p) in &ids {
        assert!(!values.contains(&p.resume_code), "no resume code is stored: {}", p.resume_code);
    }
    let before = store.participants(study).await.unwrap();
    for (n, value) in values.iter().enumerate() {
        for (id, p) in &ids {
            let token = format!("replay-{n}-{}", p.number);
            let join = NewParticipant { external_id: Some(id), ..newcomer(study, &token) };
            for replay in
                [NewParticipant { join_key: Some(value), ..join }, NewParticipant { resume_code: Some(value), ..join }]
            {
                let e = store.enrol(&replay).await.unwrap();
                assert!(!matches!(e, Enrolment::Resumed(_) | Enrolment::Finished), "{value:?} opened {id}: {e:?}");
            }
        }
        if let Some(p) = store.participant_by_token(value).await.unwrap() {
            // Only a token hash is a token hash: the hashes the participants were made with.
            assert!(value.starts_with("token-hash-"), "{value:?} found participant {}", p.number);
        }
    }
    // what was refused changed nothing: nobody's token moved (wrong codes were counted, no more)
    let after = store.participants(study).await.unwrap();
    assert_eq!(before, after);
    for (i, (_, p)) in ids.iter().enumerate() {
        let holder = store.participant_by_token(&format!("token-hash-{i}")).await.unwrap().map(|q| q.id);
        assert_eq!(holder, Some(p.id));
    }
    // the key itself, sent again with its id, finds the one who has not started
    let retried = NewParticipant { external_id: Some("PROLIFIC-1"), join_key: Some(&key), ..newcomer(study, "t-r") };
    assert!(matches!(store.enrol(&retried).await.unwrap(), Enrolment::Resumed(p) if p.id == ids[0].1.id));
    let after_start =
        NewParticipant { external_id: Some("PROLIFIC-2"), join_key: Some(&key), ..newcomer(study, "t-s") };
    // (the replayed codes locked resuming by code for them: the key would have come first)
    assert_eq!(store.enrol(&after_start).await.unwrap(), Enrolment::ResumeLocked, "cleared at the start");
}

/// Resume codes stored as given before migration 0016 are hashed when the store gets its key:
/// the old code still resumes, the new one shown works too, and neither is stored.
pub async fn legacy_resume_codes_are_sealed(store: Store) {
    let study = store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    let p = store
        .create_participant(&NewParticipant { external_id: Some("OLD-1"), ..newcomer(study, "t-old") })
        .await
        .unwrap();
    let sql = format!("UPDATE participants SET resume_code = 'HJKMN-PQRST', resume_nonce = NULL WHERE id = {}", p.id);
    attune_store::testing::execute_raw(&store, &sql).await.unwrap();
    let key = attune_store::CredentialKey::from_text("test", &"lab key ".repeat(5)).unwrap();
    let store = store.keyed(key, false).await.unwrap();
    let values = attune_store::testing::text_values(&store, "participants").await;
    assert!(!values.iter().any(|v| v.contains("HJKMN")), "{values:?}");
    let shown = store.participant_by_id(p.id).await.unwrap().unwrap().resume_code;
    assert!(!shown.is_empty() && shown != "HJKMN-PQRST");
    let join = |token: &'static str, code: &'static str| NewParticipant {
        external_id: Some("OLD-1"),
        resume_code: Some(code),
        ..newcomer(study, token)
    };
    assert!(matches!(store.enrol(&join("t-a", "hjkmn pqrst")).await.unwrap(), Enrolment::Resumed(_)), "the old code");
    let shown: &'static str = Box::leak(shown.into_boxed_str());
    assert!(matches!(store.enrol(&join("t-b", shown)).await.unwrap(), Enrolment::Resumed(_)), "the one shown");
    // a second start seals nothing twice
    let again = store.keyed(attune_store::CredentialKey::from_text("test", &"lab key ".repeat(5)).unwrap(), false);
    let again = again.await.unwrap();
    assert!(matches!(again.enrol(&join("t-c", "HJKMN-PQRST")).await.unwrap(), Enrolment::Resumed(_)));
}

pub async fn first_records_kept(store: Store) {
    let study = store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    let p = store.create_participant(&newcomer(study, "h")).await.unwrap();
    use attune_study::step_key::StepKey;
    use attune_study::step_payload::StepPayload;
    assert!(store.complete_step(p.id, &StepKey::Consent, &StepPayload::Seen {}).await.unwrap());
    let again = StepPayload::Text { text: "again".into() };
    assert!(!store.complete_step(p.id, &StepKey::Consent, &again).await.unwrap());
    assert_eq!(store.completed_steps(p.id).await.unwrap(), vec![(StepKey::Consent, StepPayload::Seen {})]);
    // Checks are steps: a try at the quiz and an attention check read back as they were stored.
    let quiz = (StepKey::Comprehension { attempt: 0 }, StepPayload::Quiz { chosen: vec![0, 2], wrong: vec![1] });
    let round = attune_study::protocol::RoundId::parse("stove").unwrap();
    let check = (
        StepKey::AttentionCheck { round, check: 0 },
        StepPayload::Check { answer: attune_sim::Answer::State1, expected: attune_sim::Answer::Equal },
    );
    for (key, payload) in [&quiz, &check] {
        assert!(store.complete_step(p.id, key, payload).await.unwrap());
    }
    let read = store.completed_steps(p.id).await.unwrap();
    assert_eq!(read.len(), 3);
    assert!(read.contains(&quiz) && read.contains(&check), "{read:?}");
    assert_eq!(read.iter().filter(|(_, payload)| payload.failed_check()).count(), 2);
    assert_eq!(store.mark_served(p.id, &round_id("stove"), 0, 1_000).await.unwrap(), 1_000);
    assert_eq!(
        store.mark_served(p.id, &round_id("stove"), 0, 5_000).await.unwrap(),
        1_000,
        "a reload keeps the first serving time"
    );
    assert_eq!(store.researcher_token("r").await.unwrap(), None);
    store.add_researcher_token("r", "lab laptop").await.unwrap();
    assert!(store.researcher_token("r").await.unwrap().is_some());
    assert!(matches!(Store::open("mysql://x").await, Err(StoreError::UnsupportedUrl(_))));
}

/// The console's tallies (one read of the participants' rows) move with every change to a
/// participant's rows, whichever write made it, and with nothing else; serving a query is
/// activity only. A study's answer times come after a row id, in the order stored.
pub async fn console_tallies(store: Store) {
    let study = store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    let other = store.ensure_study("other", "Other", 7, "p").await.unwrap();
    let a = store.create_participant(&newcomer(study, "a")).await.unwrap();
    let b = store.create_participant(&newcomer(study, "b")).await.unwrap();
    let elsewhere = store.create_participant(&newcomer(other, "c")).await.unwrap();
    store.record_answer(&answer(elsewhere.id, 0, "state1"), &[]).await.unwrap();
    let tally = |store: Store| async move { store.tallies(study).await.unwrap()[0] };
    let tallies = store.tallies(study).await.unwrap();
    assert_eq!(
        tallies.iter().map(|t| t.participant).collect::<Vec<_>>(),
        vec![a.id, b.id],
        "join order, this study only"
    );
    assert_eq!(tallies[0].answers, 0);
    assert_eq!(tallies[0].last_active_ms, a.joined_ms, "joining is the first activity");
    // every kind of change moves the revision
    let mut last = tallies[0];
    let mut moved = |now: attune_store::ParticipantTally, what: &str| {
        assert!(!now.same_rows(&last), "{what} moves the revision");
        last = now;
    };
    let first = store.record_answer(&answer(a.id, 0, "state1"), &[]).await.unwrap();
    moved(tally(store.clone()).await, "an answer");
    let second = store.record_answer(&answer(a.id, 1, "equal"), &[25]).await.unwrap();
    let now = tally(store.clone()).await;
    assert_eq!(now.answers, 2);
    assert!(now.last_active_ms >= second.answered_ms);
    moved(now, "an answer with its job");
    let (consent, seen) = (attune_study::step_key::StepKey::Consent, attune_study::step_payload::StepPayload::Seen {});
    store.complete_step(a.id, &consent, &seen).await.unwrap();
    moved(tally(store.clone()).await, "a step");
    let job = store.claim_job("w", 60_000).await.unwrap().unwrap();
    moved(tally(store.clone()).await, "a job claimed");
    store.finish_job(&job, &attune_store::testing::model(3)).await.unwrap();
    moved(tally(store.clone()).await, "a job done with its model");
    store.enqueue_job(a.id, &round_id("stove"), 50).await.unwrap();
    moved(tally(store.clone()).await, "a job queued");
    let failing = store.claim_job("w", 60_000).await.unwrap().unwrap();
    store.fail_job(&failing, "boom", None).await.unwrap();
    moved(tally(store.clone()).await, "a job failed");
    let choice = attune_store::QueryChoice {
        round: round_id("stove"),
        query: 20,
        states: (4, 9),
        strategy: attune_learn::selection::Strategy::Uniform,
        score: None,
        fallback: false,
        chosen_ms: now_ms(),
    };
    store.record_choice(a.id, &choice).await.unwrap();
    moved(tally(store.clone()).await, "a query choice");
    // nothing written: the same rows; a lease renewed or a query served: the same rows too
    assert!(tally(store.clone()).await.same_rows(&last));
    store.enqueue_job(a.id, &round_id("stove"), 100).await.unwrap();
    let held = store.claim_job("w", 60_000).await.unwrap().unwrap();
    let now = tally(store.clone()).await;
    store.renew_lease(&held, "w", 60_000).await.unwrap();
    assert!(tally(store.clone()).await.same_rows(&now), "a renewed lease changes nothing shown");
    store.mark_served(a.id, &round_id("stove"), 2, now_ms() + 5).await.unwrap();
    let served = tally(store.clone()).await;
    assert!(served.same_rows(&now), "serving is activity, not data");
    assert!(served.last_active_ms > now.last_active_ms, "served after everything else");
    assert_eq!(store.tallies(study).await.unwrap()[1].revision, 0, "the other participant's rows did not change");
    // the study's answer times after a row id, in the order stored
    let times = store.answer_times(study, 0).await.unwrap();
    assert_eq!(times.iter().map(|t| t.id).collect::<Vec<_>>(), vec![first.id, second.id], "not the other study's");
    assert_eq!((times[1].server_ms, times[1].client_ms, times[1].round.as_str()), (901, Some(850), "stove"));
    assert_eq!(store.answer_times(study, first.id).await.unwrap().len(), 1);
    assert!(store.answer_times(study, second.id).await.unwrap().is_empty());
    store.end_participant(b.id, attune_study::outcome::Outcome::Completed, None).await.unwrap();
    assert_eq!(store.participant_counts(study).await.unwrap(), (2, 1));
    assert_eq!(store.participant_counts(other).await.unwrap(), (1, 0));
    store.create_participant(&NewParticipant { pilot: true, ..newcomer(other, "pilot") }).await.unwrap();
    assert_eq!(store.participant_counts(other).await.unwrap(), (1, 0), "a pilot is no participant");
}

/// A participant's part ends once, with the first outcome asked for; from then on the database
/// refuses every write for them; one who declined keeps no ids; those who ended without
/// completing and pilots take no place and hold no condition number; screenings are counted.
pub async fn outcomes_end_a_participant_once(store: Store) {
    use attune_store::Screening;
    use attune_study::outcome::Outcome;
    let study = store.ensure_study("paid", "Paid", 7, "p").await.unwrap();
    let enrol = |token: &'static str, external_id: Option<&'static str>, pilot: bool| {
        let store = store.clone();
        async move {
            let new = NewParticipant {
                external_id,
                device: Some(Device::Desktop),
                max_participants: Some(2),
                pilot,
                ..newcomer(study, token)
            };
            store.enrol(&new).await
        }
    };
    let created = |e: Result<Enrolment, StoreError>| match e.unwrap() {
        Enrolment::New(p) => p,
        other => panic!("a new participant: {other:?}"),
    };
    let declines = created(enrol("t-a", Some("PID-A"), false).await);
    let completes = created(enrol("t-b", Some("PID-B"), false).await);
    // Joins take no place; starting does.
    let idles = created(enrol("t-w", Some("PID-W"), false).await);
    attune_store::testing::start(&store, &completes).await;
    attune_store::testing::start(&store, &idles).await;
    assert!(matches!(enrol("t-c", Some("PID-C"), false).await, Err(StoreError::Full(_))), "two places");
    let consent = attune_study::step_payload::StepPayload::Seen {};
    let full = store.start_participant(&declines, Some(2), 1_800_000, &consent, &condition).await.unwrap();
    assert_eq!(full, attune_store::Start::Full, "who joined before the places went cannot start");
    assert!(store.completed_steps(declines.id).await.unwrap().is_empty(), "and their consent is not kept");
    // A pilot takes no place, and walks the conditions among the pilots.
    let pilot = created(enrol("t-p", None, true).await);
    assert!(pilot.pilot);
    assert_eq!(pilot.condition_number, 0, "the first pilot's own turn, not the participants' next number");

    let ending = store.end_participant(declines.id, Outcome::Declined, Some("CDECLINE")).await.unwrap();
    assert_eq!((ending.outcome, ending.code.as_deref()), (Outcome::Declined, Some("CDECLINE")));
    // The first ending stands.
    let again = store.end_participant(declines.id, Outcome::Withdrawn, Some("X")).await.unwrap();
    assert_eq!(again, ending);
    let stored = store.participant_by_number(study, 0).await.unwrap().unwrap();
    assert_eq!(stored.ending.as_ref(), Some(&ending));
    assert_eq!((stored.external_id, stored.device), (None, None), "a participant who declined keeps no ids");
    assert_eq!(stored.finished_ms, None, "declining is not finishing");
    // Every table that holds a participant's data refuses them now.
    let refused = store.record_answer(&answer(declines.id, 0, "state1"), &[]).await;
    assert!(matches!(refused, Err(StoreError::Ended)), "{refused:?}");
    let refused = store.mark_served(declines.id, &round_id("stove"), 0, now_ms()).await;
    assert!(matches!(refused, Err(StoreError::Ended)), "{refused:?}");
    let consent = attune_study::step_key::StepKey::Consent;
    let refused = store.complete_step(declines.id, &consent, &attune_study::step_payload::StepPayload::Seen {}).await;
    assert!(matches!(refused, Err(StoreError::Ended)), "{refused:?}");
    let refused = store.enqueue_job(declines.id, &round_id("stove"), 5).await;
    assert!(matches!(refused, Err(StoreError::Ended)), "{refused:?}");
    assert!(store.answers(declines.id).await.unwrap().is_empty());
    assert!(store.completed_steps(declines.id).await.unwrap().is_empty());

    // One who started and timed out gives back their place and their condition number.
    store.end_participant(idles.id, Outcome::TimedOut, None).await.unwrap();
    let next = created(enrol("t-d", Some("PID-D"), false).await);
    assert_eq!(next.condition_number, 1, "the number they would take");
    assert_eq!(attune_store::testing::start(&store, &next).await, attune_store::Start::Started { condition_number: 1 });
    assert_eq!(store.places_held(study, 1_800_000).await.unwrap(), 2, "pilots and those who ended take no place");
    // Completing sets the finish time too; the id then joins no more.
    let done = store.end_participant(completes.id, Outcome::Completed, Some("C0MPLETE")).await.unwrap();
    let stored = store.participant_by_number(study, 1).await.unwrap().unwrap();
    assert_eq!(stored.finished_ms, Some(done.at_ms));
    assert_eq!(stored.external_id.as_deref(), Some("PID-B"), "kept: the recruiter's submission is matched by it");
    assert_eq!(enrol("t-b2", Some("PID-B"), false).await.unwrap(), Enrolment::ResumeCodeNeeded);

    for why in [Screening::Device, Screening::Device, Screening::Full] {
        store.record_screening(study, why).await.unwrap();
    }
    let counts = store.screenings(study).await.unwrap();
    assert_eq!(counts, vec![(Screening::Device, 2), (Screening::Full, 1), (Screening::Closed, 0)]);
}

/// Erasure deletes every row of a participant's data and leaves a tombstone (number, condition,
/// outcome, time; no id), on the audit log by number; others' data is untouched, and nothing can
/// be written for the erased participant afterwards.
pub async fn erasure_leaves_a_tombstone(store: Store) {
    use attune_study::outcome::Outcome;
    use attune_study::step_key::StepKey;
    use attune_study::step_payload::StepPayload;
    let study = store.ensure_study("paid", "Paid", 7, "p").await.unwrap();
    let enrol = |token: &'static str, id: &'static str| {
        let store = store.clone();
        async move {
            let new = NewParticipant {
                external_id: Some(id),
                device: Some(Device::Phone),
                recruiter: attune_store::RecruiterIds { study: Some("ST"), session: Some("SE") },
                ..newcomer(study, token)
            };
            store.create_participant(&new).await.unwrap()
        }
    };
    let gone = enrol("t-gone", "PID-GONE").await;
    let stays = enrol("t-stays", "PID-STAYS").await;
    for p in [&gone, &stays] {
        attune_store::testing::start(&store, p).await;
        let round = attune_study::protocol::RoundId::parse("stove").unwrap();
        let text = StepPayload::Text { text: "far from the stove".into() };
        store.complete_step(p.id, &StepKey::Preference { round }, &text).await.unwrap();
        store.mark_served(p.id, &round_id("stove"), 0, now_ms()).await.unwrap();
        store.record_answer(&answer(p.id, 0, "state2"), &[5]).await.unwrap();
        let job = store.claim_job("w", 60_000).await.unwrap().unwrap();
        store.finish_job(&job, &attune_store::testing::model(3)).await.unwrap();
    }
    let gone = store.participant_by_id(gone.id).await.unwrap().unwrap();
    let by = Actor::command_line("pi");
    let erased = store.erase_participant("paid", &gone, &by).await.unwrap();
    assert_eq!(erased.number, gone.number);
    assert_eq!(erased.rows, 6, "two steps, a serving, an answer, a job and its model");
    assert!(erased.log_emptied);
    let tomb = store.participant_by_number(study, gone.number).await.unwrap().unwrap();
    assert_eq!(
        (tomb.number, tomb.condition_number, &tomb.condition),
        (gone.number, gone.condition_number, &gone.condition)
    );
    let ending = tomb.ending.clone().unwrap();
    assert_eq!((ending.outcome, ending.code.as_deref()), (Outcome::Withdrawn, None), "codes go");
    assert_eq!(
        (&tomb.external_id, &tomb.device, &tomb.recruiter_study, &tomb.recruiter_session, tomb.resume_code.as_str()),
        (&None, &None, &None, &None, ""),
        "the tombstone keeps no id"
    );
    // and no time finer than the day, no key, no token, no code
    let day = 86_400_000;
    assert!(ending.at_ms % day == 0 && now_ms() - ending.at_ms < 2 * day, "the day: {}", ending.at_ms);
    assert_eq!((tomb.joined_ms, tomb.started_ms, tomb.finished_ms), (ending.at_ms, None, None));
    assert_eq!((tomb.completion_code.as_str(), tomb.earlier_completed), ("", None));
    assert_eq!(store.participant_by_token("t-gone").await.unwrap(), None, "their token opens nothing");
    let tally = store.tallies(study).await.unwrap();
    let tomb_tally = tally.iter().find(|t| t.participant == gone.id).unwrap();
    assert_eq!(tomb_tally.last_active_ms, ending.at_ms, "nor when they were last active, but for the day");
    assert!(store.answers(gone.id).await.unwrap().is_empty());
    assert!(store.completed_steps(gone.id).await.unwrap().is_empty());
    assert!(store.jobs(gone.id).await.unwrap().is_empty());
    assert_eq!(store.model(gone.id, &round_id("stove"), 5).await.unwrap(), None);
    assert!(matches!(store.record_answer(&answer(gone.id, 1, "state1"), &[]).await, Err(StoreError::Ended)));
    // the other participant keeps everything
    assert_eq!(store.answers(stays.id).await.unwrap().len(), 1);
    assert_eq!(store.completed_steps(stays.id).await.unwrap().len(), 2);
    assert!(store.model(stays.id, &round_id("stove"), 5).await.unwrap().is_some());
    // the id may join again, as someone new
    let back = enrol("t-back", "PID-GONE").await;
    assert_ne!(back.id, gone.id);
    let last = store.audit_log("paid").await.unwrap().pop().unwrap();
    assert_eq!(last.action, AuditAction::ParticipantErased);
    assert_eq!(last.detail, format!("participant {}: erased, 6 rows (withdrawn)", gone.number));
    assert!(!last.detail.contains("PID"), "the audit log names the number, never the id");
}

/// A study with participants takes a protocol that changes only who may enrol (closing it), and
/// refuses any other change; pilots alone never hold a protocol in place.
pub async fn protocol_changes_under_participants(store: Store) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/demo.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let fewer = text.replacen("queries = 10", "queries = 8", 1);
    let closed = text.replacen("seed = 7", "seed = 7\nopen = false", 1);
    let study = store.ensure_study("demo", "Demo", 7, &text).await.unwrap();
    let pilot = NewParticipant { pilot: true, ..newcomer(study, "t-pilot") };
    store.create_participant(&pilot).await.unwrap();
    assert_eq!(store.ensure_study("demo", "Demo", 7, &fewer).await.unwrap(), study, "a pilot holds nothing in place");
    store.ensure_study("demo", "Demo", 7, &text).await.unwrap();
    store.create_participant(&newcomer(study, "t-real")).await.unwrap();
    let refused = store.ensure_study("demo", "Demo", 7, &fewer).await;
    assert!(matches!(refused, Err(StoreError::Conflict(_))), "{refused:?}");
    assert_eq!(store.ensure_study("demo", "Demo", 7, &closed).await.unwrap(), study, "closing it is fine");
    let last = store.audit_log("demo").await.unwrap().pop().unwrap();
    assert!(last.detail.contains("only who may enrol changed"), "{}", last.detail);
}

/// Who had completed when a participant joined is kept with them (pilots not counted); priors
/// are kept once per version, listed without their models, and erased with anyone they pool.
pub async fn population_priors_kept_and_erased_with_who_they_pool(store: Store) {
    use attune_study::outcome::Outcome;
    let study = store.ensure_study("warm", "Warm", 7, "p").await.unwrap();
    let first = store.create_participant(&newcomer(study, "t-0")).await.unwrap();
    assert_eq!(first.earlier_completed, Some(0));
    store.end_participant(first.id, Outcome::Completed, None).await.unwrap();
    let pilot = store.create_participant(&NewParticipant { pilot: true, ..newcomer(study, "t-pilot") }).await.unwrap();
    store.end_participant(pilot.id, Outcome::Completed, None).await.unwrap();
    let declined = store.create_participant(&newcomer(study, "t-no")).await.unwrap();
    store.end_participant(declined.id, Outcome::Declined, None).await.unwrap();
    let later = store.create_participant(&newcomer(study, "t-1")).await.unwrap();
    assert_eq!(later.earlier_completed, Some(1), "the pilot and one who declined do not count");
    assert_eq!(store.participant_by_id(later.id).await.unwrap(), Some(later.clone()));
    // participants up to number 10, so that "10" names someone
    for n in 4..=10 {
        store.create_participant(&newcomer(study, &format!("t-{n}"))).await.unwrap();
    }

    let record = |version: &str, participants: &[&str]| attune_store::PriorRecord {
        version: version.into(),
        round: round_id("stove"),
        kind: attune_learn::warm_start::PriorKind::Pretrained,
        participants: participants.iter().map(|p| p.to_string()).collect(),
        answers: 10 * participants.len() as i64,
        created_ms: 0,
    };
    let with_first = record("v-with-first", &[&first.number.to_string(), "10"]);
    let (one, two) = (attune_store::testing::prior(1), attune_store::testing::prior(2));
    assert!(store.save_prior(study, &with_first, &one).await.unwrap());
    assert!(store.save_prior(study, &with_first, &two).await.unwrap());
    assert_eq!(store.prior("v-with-first").await.unwrap(), Some(one.clone()), "the first kept");
    // "10" must not be taken for participant 1's number, nor "0" inside it
    store.save_prior(study, &record("v-without", &["10", &later.number.to_string()]), &one).await.unwrap();
    let kept = store.priors(study).await.unwrap();
    assert_eq!(kept.len(), 2);
    let listed = kept.iter().find(|p| p.version == "v-with-first").unwrap();
    assert_eq!((&listed.participants, listed.answers), (&with_first.participants, 20));
    assert_eq!(store.prior("v-none").await.unwrap(), None);

    store.erase_participant("warm", &first, &Actor::command_line("pi")).await.unwrap();
    let left: Vec<String> = store.priors(study).await.unwrap().into_iter().map(|p| p.version).collect();
    assert_eq!(left, ["v-without"], "the prior that pooled the erased participant's answers is gone");
    assert_eq!(store.prior("v-with-first").await.unwrap(), None);
    // a prior trained while a member of its crowd was erased is not stored after the erasure
    let trained_before = record("v-late", &[&first.number.to_string(), "10"]);
    assert!(!store.save_prior(study, &trained_before, &one).await.unwrap(), "refused");
    assert_eq!(store.prior("v-late").await.unwrap(), None);
    assert!(!store.save_prior(study, &record("v-ghost", &["10", "99"]), &one).await.unwrap(), "nor one of no one");
}

/// A reward job's outcome is stored with the job done, read back per round, and erased with the
/// participant; it never lands among the calibrated features in `models`.
pub async fn rewards_kept_beside_models_and_erased(store: Store) {
    let study = store.ensure_study("reward", "Reward", 7, "p").await.unwrap();
    let p = store.create_participant(&newcomer(study, "t-0")).await.unwrap();
    store.enqueue_job(p.id, &round_id("reward"), 20).await.unwrap();
    let job = store.claim_job("w", 60_000).await.unwrap().unwrap();
    assert_eq!((job.round.as_str(), job.n_answers), ("reward", 20));
    let (first, second) = (attune_store::testing::rewards(1), attune_store::testing::rewards(2));
    assert_ne!(first, second);
    store.finish_reward_job(&job, &first).await.unwrap();
    store.finish_reward_job(&job, &second).await.unwrap();
    assert_eq!(store.reward(p.id, &round_id("reward")).await.unwrap(), Some(first.clone()), "the first kept");
    assert_eq!(store.reward(p.id, &round_id("other")).await.unwrap(), None);
    assert_eq!(store.rewards(p.id).await.unwrap(), [(round_id("reward"), first)]);
    assert!(store.models(p.id).await.unwrap().is_empty(), "not a model");
    let jobs = store.jobs(p.id).await.unwrap();
    assert_eq!(jobs[0].status, JobStatus::Done);
    store.erase_participant("reward", &p, &Actor::command_line("pi")).await.unwrap();
    assert!(store.rewards(p.id).await.unwrap().is_empty());
}

/// A store on a manual clock stamps what it keeps by that clock, and what it decides by time
/// (who still holds a place, which job may run again) moves with it, not with the system's.
pub async fn the_stores_clock_decides_its_times(store: Store) {
    let clock = attune_store::Clock::manual(1_000_000);
    let store = store.with_clock(clock.clone());
    let study = store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    let p = store.create_participant(&newcomer(study, "h")).await.unwrap();
    assert_eq!(p.joined_ms, 1_000_000);
    attune_store::testing::start(&store, &p).await;
    let ack = store.record_answer(&answer(p.id, 0, "state1"), &[5]).await.unwrap();
    assert_eq!(ack.answered_ms, 1_000_000, "stamped by the store's clock, through the write queue too");
    let minute = 60_000;
    assert_eq!(store.places_held(study, 30 * minute).await.unwrap(), 1, "active: holds a place");
    assert!(clock.advance(31 * minute));
    assert_eq!(store.places_held(study, 30 * minute).await.unwrap(), 0, "idle past the limit: gives it back");
    // A failed try waits for its retry time on this clock.
    let job = store.claim_job("w", minute).await.unwrap().expect("the answer queued a job");
    store.fail_job(&job, "first try", Some(store.now_ms() + minute)).await.unwrap();
    assert!(store.claim_job("w", minute).await.unwrap().is_none(), "not before its retry time");
    assert!(clock.advance(minute));
    assert!(store.claim_job("w", minute).await.unwrap().is_some(), "at its retry time, by the clock");
    assert!(!attune_store::Clock::system().advance(1), "the system's clock is not moved");
}
