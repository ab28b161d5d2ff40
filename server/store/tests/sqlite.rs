//! The store against real SQLite files: every shared check, plus WAL on disk.

mod common;

use attune_store::{Backend, Store};

fn url(name: &str) -> (String, std::path::PathBuf) {
    let dir = std::env::temp_dir().join(format!("attune-store-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("attune.db");
    (format!("sqlite://{}", path.display()), path)
}

async fn fresh(name: &str) -> Store {
    let store = Store::open(&url(name).0).await.unwrap();
    assert_eq!(store.backend(), Backend::Sqlite);
    store
}

#[tokio::test]
async fn a_fresh_file_is_created_in_wal_mode_and_reopens_with_its_data() {
    let (url, path) = url("reopen");
    common::reopening_keeps_the_data(&url).await;
    assert!(path.exists());
    assert!(path.with_file_name("attune.db-wal").exists(), "WAL journal");
}

#[tokio::test]
async fn the_same_answer_twice_is_recorded_once_and_a_different_one_refused() {
    common::idempotent_answers(fresh("idempotent").await).await;
}

#[tokio::test]
async fn concurrent_joins_get_distinct_numbers() {
    common::concurrent_joins(fresh("joins").await).await;
}

#[tokio::test]
async fn each_job_is_claimed_once_and_running_jobs_return_to_the_queue() {
    common::jobs_claimed_once(fresh("jobs").await).await;
}

#[tokio::test]
async fn steps_tokens_and_serving_times_keep_their_first_record() {
    common::first_records_kept(fresh("steps").await).await;
}
