//! The store against a real PostgreSQL server: every shared check, each on its own database
//! (see `attune_store::testing` for where the server comes from).

mod common;

use attune_store::testing::TestPostgres;
use attune_store::{Backend, Store};

async fn fresh(pg: &TestPostgres, name: &str) -> Store {
    let store = Store::open(&pg.fresh_database(name).await).await.unwrap();
    assert_eq!(store.backend(), Backend::Postgres);
    store
}

#[tokio::test]
async fn every_store_check_passes_on_postgresql() {
    let pg = TestPostgres::get();
    common::reopening_keeps_the_data(&pg.fresh_database("reopen").await).await;
    common::idempotent_answers(fresh(&pg, "idempotent").await).await;
    common::concurrent_joins(fresh(&pg, "joins").await).await;
    common::enrolment_resumes(fresh(&pg, "enrolment").await).await;
    common::researcher_tokens(fresh(&pg, "tokens").await).await;
    common::audit_log_is_append_only(fresh(&pg, "audit").await).await;
    common::resume_code_reset(fresh(&pg, "resume_reset").await).await;
    common::console_tallies(fresh(&pg, "tallies").await).await;
    common::jobs_claimed_once(fresh(&pg, "jobs").await).await;
    common::one_participants_writes_at_once(fresh(&pg, "one_participant").await).await;
    common::condition_numbers_given_back(fresh(&pg, "slots").await).await;
    common::first_records_kept(fresh(&pg, "steps").await).await;
    common::outcomes_end_a_participant_once(fresh(&pg, "outcomes").await).await;
    common::erasure_leaves_a_tombstone(fresh(&pg, "erasure").await).await;
    common::population_priors_kept_and_erased_with_who_they_pool(fresh(&pg, "priors").await).await;
    common::rewards_kept_beside_models_and_erased(fresh(&pg, "rewards").await).await;
    common::protocol_changes_under_participants(fresh(&pg, "protocol_changes").await).await;
    common::stored_credentials_open_nothing(fresh(&pg, "credentials").await).await;
    common::legacy_resume_codes_are_sealed(fresh(&pg, "legacy").await).await;
}
