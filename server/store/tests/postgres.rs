//! The store against a real PostgreSQL server: every shared check, each on its own database.
//!
//! The server is the one at `ATTUNE_TEST_POSTGRES` (a maintenance URL such as
//! `postgres://postgres@127.0.0.1:55432/postgres`, which `.ci/run` starts and exports). Without it
//! this test starts a throwaway cluster itself from the machine's PostgreSQL binaries (Debian's
//! `postgresql` package) and stops it when done; with neither it fails and says what to install.

mod common;

use attune_store::{Backend, Store};
use sqlx::Connection;
use std::path::PathBuf;
use std::process::Command;

/// A cluster this test started; stopped on drop (also when a check panics).
struct Cluster {
    dir: PathBuf,
    url: String,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = run_as_postgres(&format!("{} -D {}/data -m immediate stop", bin("pg_ctl"), self.dir.display()));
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

fn start_cluster() -> Cluster {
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
    Cluster { url: format!("postgres://postgres@127.0.0.1:{port}/postgres"), dir }
}

/// A new, empty database on the server, as a migrated store.
async fn fresh(admin: &str, name: &str) -> (Store, String) {
    let db = format!("attune_{}_{name}", std::process::id());
    let mut conn = sqlx::PgConnection::connect(admin).await.unwrap();
    sqlx::query(&format!("DROP DATABASE IF EXISTS {db}")).execute(&mut conn).await.unwrap();
    sqlx::query(&format!("CREATE DATABASE {db}")).execute(&mut conn).await.unwrap();
    let url = match admin.rsplit_once('/') {
        Some((base, _)) => format!("{base}/{db}"),
        None => panic!("ATTUNE_TEST_POSTGRES must end in /DATABASE"),
    };
    let store = Store::open(&url).await.unwrap();
    assert_eq!(store.backend(), Backend::Postgres);
    (store, url)
}

#[tokio::test]
async fn every_store_check_passes_on_postgresql() {
    let cluster = match std::env::var("ATTUNE_TEST_POSTGRES") {
        Ok(_) => None,
        Err(_) => Some(start_cluster()),
    };
    let admin = std::env::var("ATTUNE_TEST_POSTGRES")
        .unwrap_or_else(|_| cluster.as_ref().map(|c| c.url.clone()).unwrap_or_default());
    let (_, url) = fresh(&admin, "reopen").await;
    common::reopening_keeps_the_data(&url).await;
    common::idempotent_answers(fresh(&admin, "idempotent").await.0).await;
    common::concurrent_joins(fresh(&admin, "joins").await.0).await;
    common::jobs_claimed_once(fresh(&admin, "jobs").await.0).await;
    common::first_records_kept(fresh(&admin, "steps").await.0).await;
    drop(cluster);
}
