//! A throwaway PostgreSQL server for tests, shared by the store's and the server's test suites.
//!
//! [`TestPostgres::get`] uses the server at `ATTUNE_TEST_POSTGRES` (a maintenance URL such as
//! `postgres://postgres@127.0.0.1:55432/postgres`, which `.ci/run` starts and exports); without it,
//! it starts a cluster from the machine's PostgreSQL binaries (Debian's `postgresql` package) and
//! stops it on drop. With neither it panics and says what to install: a test never passes
//! without the database it claims to test.

use crate::participants::StudyId;
use attune_study::counterbalance::ConditionNames;
use std::path::PathBuf;
use std::process::Command;

/// A PostgreSQL server for a test run.
pub struct TestPostgres {
    /// The maintenance URL (`.../postgres`).
    pub url: String,
    cluster: Option<PathBuf>,
}

impl TestPostgres {
    /// The server of `ATTUNE_TEST_POSTGRES`, or a fresh cluster.
    ///
    /// # Panics
    /// When neither is available, naming the package to install.
    pub fn get() -> TestPostgres {
        if let Ok(url) = std::env::var("ATTUNE_TEST_POSTGRES") {
            return TestPostgres { url, cluster: None };
        }
        let (dir, url) = start_cluster();
        TestPostgres { url, cluster: Some(dir) }
    }

    /// A URL for a new, empty database `name` on the server (dropped first if it exists).
    pub async fn fresh_database(&self, name: &str) -> String {
        use sqlx::Connection;
        let db = format!("attune_{}_{name}", std::process::id());
        let mut conn = sqlx::PgConnection::connect(&self.url).await.expect("connecting to the test PostgreSQL");
        sqlx::query(&format!("DROP DATABASE IF EXISTS {db} WITH (FORCE)"))
            .execute(&mut conn)
            .await
            .expect("dropping a test database");
        sqlx::query(&format!("CREATE DATABASE {db}")).execute(&mut conn).await.expect("creating a test database");
        match self.url.rsplit_once('/') {
            Some((base, _)) => format!("{base}/{db}"),
            None => panic!("ATTUNE_TEST_POSTGRES must end in /DATABASE"),
        }
    }
}

impl Drop for TestPostgres {
    fn drop(&mut self) {
        if let Some(dir) = &self.cluster {
            let _ = run_as_postgres(&format!("{} -D {}/data -m immediate stop", bin("pg_ctl"), dir.display()));
        }
    }
}

fn bin(name: &str) -> String {
    let mut versions: Vec<PathBuf> = std::fs::read_dir("/usr/lib/postgresql")
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    versions.sort();
    versions
        .iter()
        .rev()
        .map(|v| v.join("bin").join(name))
        .find(|p| p.exists())
        .map(|p| p.display().to_string())
        .unwrap_or_else(|| panic!("PostgreSQL server binaries not found: install Debian's `postgresql` package, or set ATTUNE_TEST_POSTGRES to a server URL"))
}

fn is_root() -> bool {
    Command::new("id").arg("-u").output().map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0").unwrap_or(false)
}

/// PostgreSQL refuses to run as root: run its tools as the `postgres` user then.
fn run_as_postgres(cmd: &str) -> std::process::Output {
    let out = if is_root() {
        Command::new("su").args(["postgres", "-s", "/bin/sh", "-c", cmd]).output()
    } else {
        Command::new("sh").args(["-c", cmd]).output()
    };
    out.expect("running a PostgreSQL tool")
}

fn start_cluster() -> (PathBuf, String) {
    let dir = std::env::temp_dir().join(format!("attune-pg-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    if is_root() {
        Command::new("chown").args(["postgres"]).arg(&dir).status().unwrap();
    }
    let port = 56000 + (std::process::id() % 1000) as u16;
    let init = run_as_postgres(&format!("{} -D {}/data -A trust -U postgres", bin("initdb"), dir.display()));
    assert!(init.status.success(), "initdb failed: {}", String::from_utf8_lossy(&init.stderr));
    let start = run_as_postgres(&format!(
        "{} -D {d}/data -w -o '-k {d} -p {port} -c listen_addresses=127.0.0.1 -c fsync=off' -l {d}/log start",
        bin("pg_ctl"),
        d = dir.display()
    ));
    assert!(start.status.success(), "pg_ctl start failed: {}", String::from_utf8_lossy(&start.stderr));
    (dir, format!("postgres://postgres@127.0.0.1:{port}/postgres"))
}

/// Holds SQLite's write gate until the guard is dropped, so writes pile up in the write queue as
/// they would behind a slow disk: for tests of the queue's backpressure. `None` on PostgreSQL.
pub async fn hold_writes(store: &crate::Store) -> Option<tokio::sync::OwnedMutexGuard<()>> {
    match &store.write_gate {
        Some(gate) => Some(gate.clone().lock_owned().await),
        None => None,
    }
}

/// Runs one statement as it stands on the store's own connections, as someone with the database
/// file or a database login (not attune) could: for tests of what the schema itself refuses.
pub async fn execute_raw(store: &crate::Store, sql: &str) -> Result<u64, sqlx::Error> {
    sqlx::query(sql).execute(&store.pool).await.map(|r| r.rows_affected())
}

/// A participant to enrol with nothing but a token: no ids, no cap, the default idle time (the
/// store's checks and the server's unit tests make their participants from it).
pub fn newcomer(study: StudyId, token_hash: &str) -> crate::NewParticipant<'_> {
    crate::NewParticipant {
        study,
        token_hash,
        external_id: None,
        recruiter: Default::default(),
        join_key: None,
        resume_code: None,
        max_participants: None,
        device: None,
        screen: None,
        completion_code: "C",
        idle_after_ms: 1_800_000,
        pilot: false,
    }
}

/// Starts `participant` as their consent would (no cap, the default idle time, an empty
/// condition): what a store check does to give a participant a place.
pub async fn start(store: &crate::Store, participant: &crate::Participant) -> crate::Start {
    let consent = attune_study::step_payload::StepPayload::Seen {};
    match store
        .start_participant(participant, None, 1_800_000, &consent, &|_| ConditionNames {
            round_order: Vec::new(),
            model_orders: Vec::new(),
        })
        .await
    {
        Ok(s) => s,
        Err(e) => panic!("starting participant {}: {e}", participant.number),
    }
}

/// Every text value of every row of `table`, columns that hold none left out: what a copy of the
/// database gives away (the credential checks replay each).
pub async fn text_values(store: &crate::Store, table: &str) -> Vec<String> {
    use sqlx::{Column, Row};
    let rows = match sqlx::query(&format!("SELECT * FROM {table}")).fetch_all(&store.pool).await {
        Ok(rows) => rows,
        Err(e) => panic!("reading {table}: {e}"),
    };
    let mut values = Vec::new();
    for row in &rows {
        for column in row.columns() {
            if let Ok(Some(text)) = row.try_get::<Option<String>, _>(column.ordinal()) {
                values.push(text);
            }
        }
    }
    values
}

/// A small calibrated feature of the Weighted Block's `table` feature, trained in a few
/// milliseconds on `seed`: something real for the store to keep and give back.
pub fn model(seed: u64) -> attune_learn::CalibratedFeature {
    use attune_learn::{CalibratedFeature, Dataset, Pair, TrainConfig};
    let data = Dataset::new(attune_sim::Environment::Block, 12, seed, 1).expect("12 block states");
    let pairs = (0..5).map(|i| Pair { first: i, second: i + 6, label: 1.0, head: 0 }).collect();
    let config = TrainConfig { epochs: 3, ..TrainConfig::CALIBRATED_FEATURE };
    CalibratedFeature::train(data.inputs, 2, &data.table.calibrated_rows[2], pairs, data.describe(), config, seed)
}

/// A population prior around [`model`]`(seed)`, versioned `test-SEED`.
pub fn prior(seed: u64) -> attune_learn::warm_start::PopulationPrior {
    use attune_learn::warm_start::{PopulationPrior, PriorKind, PriorProvenance};
    let feature = model(seed);
    let provenance =
        PriorProvenance { participants: Vec::new(), answers: 0, left_out: None, version: format!("test-{seed}") };
    PopulationPrior { start: feature.net.clone(), feature, kind: PriorKind::Pretrained, provenance }
}

/// A reward round's outcome: a reward over the base features from two answers on `seed`'s
/// states, as both rewards, with no behaviours.
pub fn rewards(seed: u64) -> attune_learn::reward_round::RoundRewards {
    use attune_learn::reward_round::{LearnedReward, RewardBasis, RoundRewards};
    let data = attune_learn::Dataset::new(attune_sim::Environment::Block, 12, seed, 1).expect("12 block states");
    let states: Vec<attune_sim::State> = (0..12).map(|i| *data.state(i)).collect();
    let answers = [(0, 6, attune_sim::Answer::State1), (1, 7, attune_sim::Answer::State2)];
    let reward = LearnedReward::train(RewardBasis::Base, &[None, None, None], &data.inputs, &states, &answers, seed);
    RoundRewards {
        calibrated: reward.clone(),
        calibrated_features: Vec::new(),
        comparison: reward,
        comparison_features: Vec::new(),
        behaviours: Vec::new(),
    }
}
