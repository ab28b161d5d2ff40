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
    common::the_stores_clock_decides_its_times(fresh(&pg, "clock").await).await;
}

/// `url` (a database of the test server) as `user` with `password`: the test server may trust
/// local logins or check passwords, and both roles here have one.
fn as_role(url: &str, user: &str, password: &str) -> String {
    let (scheme, rest) = url.split_once("://").expect("a URL");
    let rest = rest.rsplit_once('@').map_or(rest, |(_, host)| host);
    format!("{scheme}://{user}:{password}@{rest}")
}

/// Statements run on the test server as its superuser, in database `url`.
async fn as_superuser(url: &str, statements: &[&str]) {
    use sqlx::Connection;
    let mut conn = sqlx::PgConnection::connect(url).await.expect("connecting as the superuser");
    for sql in statements {
        sqlx::query(sql).execute(&mut conn).await.unwrap_or_else(|e| panic!("{sql}: {e}"));
    }
}

/// The roles of a least-privilege setup, named for this process (roles are the server's, not a
/// database's): the owner that migrates, and the server's own.
struct Roles {
    owner: String,
    server: String,
}

const OWNER_PASSWORD: &str = "owner-password-1";
const SERVER_PASSWORD: &str = "server-password-1";

impl Roles {
    async fn make(pg: &TestPostgres) -> Roles {
        let roles = Roles {
            owner: format!("attune_{}_owner", std::process::id()),
            server: format!("attune_{}_server", std::process::id()),
        };
        // Left over from an earlier run of this process id: their databases go first.
        let drops: Vec<String> = LEAST_PRIVILEGE_DATABASES
            .iter()
            .map(|name| format!("DROP DATABASE IF EXISTS attune_{}_{name} WITH (FORCE)", std::process::id()))
            .collect();
        as_superuser(&pg.url, &drops.iter().map(String::as_str).collect::<Vec<_>>()).await;
        as_superuser(
            &pg.url,
            &[
                &format!("DROP ROLE IF EXISTS {}", roles.server),
                &format!("DROP ROLE IF EXISTS {}_member", roles.owner),
                &format!("DROP ROLE IF EXISTS {}", roles.owner),
                &format!("CREATE ROLE {} LOGIN CREATEROLE PASSWORD '{OWNER_PASSWORD}'", roles.owner),
                &format!("CREATE ROLE {}_member IN ROLE {}", roles.owner, roles.owner),
            ],
        )
        .await;
        roles
    }

    /// A fresh database `name` owned by the owner role, migrated by it, the server role granted
    /// what it needs (made by the first grant, with its password): the owner's URL and the
    /// server's, and the superuser's.
    async fn database(&self, pg: &TestPostgres, name: &str) -> (String, String, String) {
        let url = pg.fresh_database(name).await;
        let db = url.rsplit('/').next().unwrap();
        as_superuser(&pg.url, &[&format!("ALTER DATABASE {db} OWNER TO {}", self.owner)]).await;
        let owner_url = as_role(&url, &self.owner, OWNER_PASSWORD);
        let (owner, migrated) = Store::migrate(&owner_url).await.unwrap();
        assert_eq!(migrated.already, 0);
        let granted = owner.grant_server_role(&self.server, Some(SERVER_PASSWORD)).await.unwrap();
        assert!(granted.warnings.is_empty(), "{:?}", granted.warnings);
        (owner_url, as_role(&url, &self.server, SERVER_PASSWORD), url)
    }

    async fn remove(self, pg: &TestPostgres, databases: &[&str]) {
        let mut statements: Vec<String> = databases
            .iter()
            .map(|name| format!("DROP DATABASE IF EXISTS attune_{}_{name} WITH (FORCE)", std::process::id()))
            .collect();
        for role in [self.server, format!("{}_member", self.owner), self.owner] {
            statements.push(format!("DROP ROLE IF EXISTS {role}"));
        }
        as_superuser(&pg.url, &statements.iter().map(String::as_str).collect::<Vec<_>>()).await;
    }
}

/// Issue 46: the database's owner role migrates (`attune migrate --grant ROLE`), and the server's
/// own role does the server's work with exactly the grants it needs: it cannot create a table,
/// empty or change the audit log, drop its triggers or replace their function, or migrate.
#[tokio::test]
async fn the_server_role_does_the_servers_work_and_nothing_more() {
    let pg = TestPostgres::get();
    let roles = Roles::make(&pg).await;
    let (owner_url, server_url, superuser_url) = roles.database(&pg, "least_privilege").await;
    let owner = Store::open(&owner_url).await.unwrap();
    // Migrating again applies nothing; granting again gives the same.
    let (_, again) = Store::migrate(&owner_url).await.unwrap();
    let known = std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../migrations/postgres")).unwrap().count();
    assert_eq!((again.already, again.applied.len()), (known, 0));
    let granted = owner.grant_server_role(&roles.server, None).await.unwrap();
    assert!(!granted.created && !granted.password_set && granted.warnings.is_empty(), "{granted:?}");
    assert!(granted.grants.contains(&"SELECT, INSERT on audit_log".to_string()), "{:?}", granted.grants);

    use sqlx::{Connection, Row};
    let mut check = sqlx::PgConnection::connect(&superuser_url).await.unwrap();
    let superuser: String = sqlx::query("SELECT current_user::TEXT").fetch_one(&mut check).await.unwrap().get(0);
    // Roles that could undo the audit log's protection are refused.
    let refusals = [
        (roles.owner.clone(), "the role that runs the migrations"),
        (format!("{}_member", roles.owner), "owns (or has the rights of the owner of)"),
        (superuser, "superuser"),
        (format!("{}_nobody", roles.owner), "there is no role"),
    ];
    for (role, why) in refusals {
        let refused = owner.grant_server_role(&role, None).await.unwrap_err().to_string();
        assert!(refused.contains(why), "{role}: {refused}");
    }

    // The grants are exactly SERVER_PRIVILEGES, on every table the migrations make.
    let tables: Vec<String> =
        sqlx::query("SELECT tablename::TEXT FROM pg_tables WHERE schemaname = 'public' ORDER BY 1")
            .fetch_all(&mut check)
            .await
            .unwrap()
            .iter()
            .map(|r| r.get(0))
            .collect();
    let mut listed: Vec<String> = attune_store::SERVER_PRIVILEGES.iter().map(|(t, _)| t.to_string()).collect();
    listed.sort();
    assert_eq!(tables, listed, "every table the migrations make has its line in SERVER_PRIVILEGES");
    for (table, privileges) in attune_store::SERVER_PRIVILEGES {
        for privilege in ["SELECT", "INSERT", "UPDATE", "DELETE", "TRUNCATE", "REFERENCES", "TRIGGER"] {
            let held: bool = sqlx::query("SELECT has_table_privilege($1, $2, $3)")
                .bind(&roles.server)
                .bind(format!("public.{table}"))
                .bind(privilege)
                .fetch_one(&mut check)
                .await
                .unwrap()
                .get(0);
            assert_eq!(held, privileges.split(", ").any(|p| p == privilege), "{privilege} on {table}");
        }
    }
    let may_create: bool = sqlx::query("SELECT has_schema_privilege($1, 'public', 'CREATE')")
        .bind(&roles.server)
        .fetch_one(&mut check)
        .await
        .unwrap()
        .get(0);
    assert!(!may_create);

    // The server's role opens the migrated database without migrating, and does the server's work.
    let server = Store::open(&server_url).await.unwrap();
    let study = server.ensure_study("demo", "Demo", 7, "p").await.unwrap();
    let p = server.create_participant(&common::newcomer(study, "h1")).await.unwrap();
    attune_store::testing::start(&server, &p).await;
    let last = attune_store::NewAnswer { round: common::round_id("human"), ..common::answer(p.id, 0, "state1") };
    server.record_answer(&last, &[1]).await.unwrap();
    server
        .audit(&attune_store::Actor::server(), Some("demo"), attune_store::AuditAction::Export, "answers.csv")
        .await
        .unwrap();
    let token = attune_store::NewResearcherToken {
        token_hash: "th",
        label: "lab",
        study: None,
        expires_ms: None,
        role: attune_store::Role::Owner,
        external_ids: false,
    };
    server.create_researcher_token(&token, &attune_store::Actor::command_line("ra")).await.unwrap();
    let job = server.claim_job("worker", 60_000).await.unwrap().expect("the round's job");
    server.finish_job(&job, &attune_store::testing::model(1)).await.unwrap();
    let erased = server.erase_participant("demo", &p, &attune_store::Actor::command_line("ra")).await.unwrap();
    assert!(erased.rows > 0);
    let log = server.audit_log("demo").await.unwrap();
    assert!(log.len() >= 3, "{log:?}");

    // ...and nothing more.
    let forbidden = [
        "CREATE TABLE intruder (id BIGINT)",
        "CREATE FUNCTION intruder() RETURNS INT LANGUAGE sql AS 'SELECT 1'",
        "UPDATE audit_log SET who = 'nobody'",
        "DELETE FROM audit_log",
        "TRUNCATE audit_log",
        "DROP TRIGGER audit_log_append_only ON audit_log",
        "DROP TRIGGER audit_log_not_truncated ON audit_log",
        "ALTER TABLE audit_log DISABLE TRIGGER ALL",
        "DROP TABLE audit_log",
        "CREATE OR REPLACE FUNCTION audit_log_is_append_only() RETURNS trigger LANGUAGE plpgsql AS \
         $$ BEGIN RETURN NULL; END; $$",
        "TRUNCATE participants",
        "DELETE FROM participants",
        "DELETE FROM studies",
        "DELETE FROM researcher_tokens",
        "DELETE FROM _sqlx_migrations",
        "ALTER TABLE answers ADD COLUMN intruder TEXT",
    ];
    for sql in forbidden {
        let refused = attune_store::testing::execute_raw(&server, sql).await.expect_err(sql);
        let why = refused.to_string();
        assert!(why.contains("permission denied") || why.contains("must be owner"), "{sql}: {why}");
    }
    assert_eq!(server.audit_log("demo").await.unwrap(), log, "the audit log is as it was");

    // A schema the server's binary does not know, or that differs, is refused as sqlx refuses
    // it; one that lacks a migration sends the server's role to `attune migrate`.
    let newest: i64 =
        sqlx::query("SELECT MAX(version) FROM _sqlx_migrations").fetch_one(&mut check).await.unwrap().get(0);
    let open_as_server = || Store::open(&server_url);
    sqlx::query(
        "INSERT INTO _sqlx_migrations (version, description, success, checksum, execution_time) \
                 VALUES (9999, 'from a newer attune', TRUE, '\\x00', 0)",
    )
    .execute(&mut check)
    .await
    .unwrap();
    let newer = open_as_server().await.unwrap_err();
    assert!(
        matches!(newer, attune_store::StoreError::Migration(sqlx::migrate::MigrateError::VersionMissing(9999))),
        "{newer}"
    );
    sqlx::query("DELETE FROM _sqlx_migrations WHERE version = 9999").execute(&mut check).await.unwrap();
    sqlx::query("UPDATE _sqlx_migrations SET checksum = checksum || '\\x00'::BYTEA WHERE version = $1")
        .bind(newest)
        .execute(&mut check)
        .await
        .unwrap();
    let changed = open_as_server().await.unwrap_err();
    assert!(
        matches!(changed, attune_store::StoreError::Migration(sqlx::migrate::MigrateError::VersionMismatch(v)) if v == newest),
        "{changed}"
    );
    sqlx::query("UPDATE _sqlx_migrations SET checksum = substring(checksum FROM 1 FOR 48) WHERE version = $1")
        .bind(newest)
        .execute(&mut check)
        .await
        .unwrap();
    sqlx::query("CREATE TEMP TABLE kept AS SELECT * FROM _sqlx_migrations WHERE version = $1")
        .bind(newest)
        .execute(&mut check)
        .await
        .unwrap();
    sqlx::query("DELETE FROM _sqlx_migrations WHERE version = $1").bind(newest).execute(&mut check).await.unwrap();
    let behind = open_as_server().await.unwrap_err().to_string();
    assert!(
        behind.contains(&format!("lacks migration {newest:04}"))
            && behind.contains(&format!("`attune migrate --db OWNER-URL --grant {}`", roles.server)),
        "{behind}"
    );
    sqlx::query("INSERT INTO _sqlx_migrations SELECT * FROM kept").execute(&mut check).await.unwrap();
    open_as_server().await.unwrap();
    // A role that may not read the migrations' table is sent there too.
    sqlx::query(&format!("REVOKE SELECT ON _sqlx_migrations FROM {}", roles.server)).execute(&mut check).await.unwrap();
    let unchecked = open_as_server().await.unwrap_err().to_string();
    assert!(unchecked.contains("cannot be checked") && unchecked.contains("attune migrate"), "{unchecked}");
    // A database no one has migrated: the same.
    let empty = pg.fresh_database("least_privilege_empty").await;
    let unmigrated = Store::open(&as_role(&empty, &roles.server, SERVER_PASSWORD)).await.unwrap_err().to_string();
    assert!(unmigrated.contains("attune migrate") && unmigrated.contains("permission denied"), "{unmigrated}");
    check.close().await.unwrap();
    drop((owner, server));

    // Every shared check but the audit log's (whose refusals, for this role, are the permission
    // errors above) passes as the server's role: what the store does needs nothing more.
    let (_, url, _) = roles.database(&pg, "lp_reopen").await;
    common::reopening_keeps_the_data(&url).await;
    let as_server = async |name: &str| Store::open(&roles.database(&pg, name).await.1).await.unwrap();
    common::idempotent_answers(as_server("lp_idempotent").await).await;
    common::concurrent_joins(as_server("lp_joins").await).await;
    common::enrolment_resumes(as_server("lp_enrolment").await).await;
    common::researcher_tokens(as_server("lp_tokens").await).await;
    common::resume_code_reset(as_server("lp_resume_reset").await).await;
    common::console_tallies(as_server("lp_tallies").await).await;
    common::jobs_claimed_once(as_server("lp_jobs").await).await;
    common::one_participants_writes_at_once(as_server("lp_one_participant").await).await;
    common::condition_numbers_given_back(as_server("lp_slots").await).await;
    common::first_records_kept(as_server("lp_steps").await).await;
    common::outcomes_end_a_participant_once(as_server("lp_outcomes").await).await;
    common::erasure_leaves_a_tombstone(as_server("lp_erasure").await).await;
    common::population_priors_kept_and_erased_with_who_they_pool(as_server("lp_priors").await).await;
    common::rewards_kept_beside_models_and_erased(as_server("lp_rewards").await).await;
    common::protocol_changes_under_participants(as_server("lp_protocol_changes").await).await;
    common::stored_credentials_open_nothing(as_server("lp_credentials").await).await;
    common::legacy_resume_codes_are_sealed(as_server("lp_legacy").await).await;
    roles.remove(&pg, &LEAST_PRIVILEGE_DATABASES).await;
}

/// The databases of the test above (dropped before its roles can be).
const LEAST_PRIVILEGE_DATABASES: [&str; 20] = [
    "least_privilege",
    "least_privilege_empty",
    "lp_reopen",
    "lp_idempotent",
    "lp_joins",
    "lp_enrolment",
    "lp_tokens",
    "lp_resume_reset",
    "lp_tallies",
    "lp_jobs",
    "lp_one_participant",
    "lp_slots",
    "lp_steps",
    "lp_outcomes",
    "lp_erasure",
    "lp_priors",
    "lp_rewards",
    "lp_protocol_changes",
    "lp_credentials",
    "lp_legacy",
];
