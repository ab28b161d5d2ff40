//! The schema and the database roles that use it.
//!
//! A migration needs the right to create and alter tables; the server does not (issue 46: a role
//! that owns the audit log can drop the triggers that keep it append-only). So on PostgreSQL two
//! roles can share the work: the database's owner applies the migrations ([`Store::migrate`],
//! `attune migrate`) and gives the server's role exactly what the server does to each table
//! ([`Store::grant_server_role`], [`SERVER_PRIVILEGES`]); the server then opens the database as
//! its own role, and [`Store::open`] runs sqlx's migrator only when a migration the binary knows
//! is missing (the migrator's first statement, `CREATE TABLE IF NOT EXISTS _sqlx_migrations`,
//! needs the right to create tables even when the table is there). One role that owns everything
//! works as it always did: its first start applies the migrations.

use crate::{Backend, Store, StoreError};
use sqlx::migrate::{MigrateError, Migration, Migrator};
use sqlx::{AnyPool, Row};

/// What the server does to each table of the PostgreSQL schema, and so all that
/// [`Store::grant_server_role`] grants its role: no table is dropped, altered or emptied, the
/// audit log is only read and appended to, and rows are deleted only where an erasure deletes
/// them ([`crate::PARTICIPANT_TABLES`], the population priors). `_sqlx_migrations` is read at
/// every start, to check that the schema is the one the binary knows. Nothing else is needed:
/// identity columns take no grant on their sequences, and the triggers' functions run with the
/// rights of whoever writes, which these include (the ones that update `participants` too).
pub const SERVER_PRIVILEGES: [(&str, &str); 14] = [
    ("studies", "SELECT, INSERT, UPDATE"),
    ("participants", "SELECT, INSERT, UPDATE"),
    ("step_completions", "SELECT, INSERT, DELETE"),
    ("queries_served", "SELECT, INSERT, DELETE"),
    ("answers", "SELECT, INSERT, DELETE"),
    // claims and leases are updates, and `FOR UPDATE SKIP LOCKED` needs UPDATE too
    ("training_jobs", "SELECT, INSERT, UPDATE, DELETE"),
    ("models", "SELECT, INSERT, DELETE"),
    ("rewards", "SELECT, INSERT, DELETE"),
    ("query_choices", "SELECT, INSERT, DELETE"),
    ("population_priors", "SELECT, INSERT, DELETE"),
    ("screenings", "SELECT, INSERT"),
    // revoking a token is an update
    ("researcher_tokens", "SELECT, INSERT, UPDATE"),
    ("audit_log", "SELECT, INSERT"),
    ("_sqlx_migrations", "SELECT"),
];

/// One migration of the schema.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SchemaMigration {
    /// Its number (`0016` is 16).
    pub version: i64,
    /// Its description (from the file name).
    pub description: String,
}

/// What [`Store::migrate`] found and did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Migrated {
    /// How many migrations the database had already.
    pub already: usize,
    /// The ones applied now, in order.
    pub applied: Vec<SchemaMigration>,
}

/// What [`Store::grant_server_role`] did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Granted {
    /// The role was made (with the password given).
    pub created: bool,
    /// The role was there and its password was set to the one given.
    pub password_set: bool,
    /// What it may do now, one line a grant (`SELECT, INSERT on audit_log`).
    pub grants: Vec<String>,
    /// What it may do besides, which these grants did not give and cannot take back (a grant
    /// someone else made, PUBLIC's right to create in the schema before PostgreSQL 15).
    pub warnings: Vec<String>,
}

/// The role a PostgreSQL database was opened as may not bring its schema up to date (see
/// [`Store::open`]); it says to run `attune migrate` as the owner. It comes as
/// `StoreError::Database(sqlx::Error::Configuration(..))`, whose message is this one's, once
/// (`StoreError::Migration` would repeat it in every link of an error chain printed whole).
#[derive(Debug)]
pub struct MigrationNeedsOwner {
    role: String,
    /// What is wrong, and what the role may not do about it.
    problem: String,
    /// What PostgreSQL said.
    why: String,
}

impl std::fmt::Display for MigrationNeedsOwner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} ({}): run `attune migrate --db OWNER-URL --grant {}` as the database's owner role first",
            self.problem, self.why, self.role
        )
    }
}

impl std::error::Error for MigrationNeedsOwner {}

/// The migrations this binary knows for `backend`.
fn migrator(backend: Backend) -> &'static Migrator {
    match backend {
        Backend::Sqlite => &crate::SQLITE_MIGRATIONS,
        Backend::Postgres => &crate::POSTGRES_MIGRATIONS,
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// A row of `_sqlx_migrations`.
struct Applied {
    version: i64,
    checksum: String,
    success: bool,
}

/// The rows of `_sqlx_migrations`, or `None` where the table is not there (a new database).
async fn applied(pool: &AnyPool, backend: Backend) -> Result<Option<Vec<Applied>>, sqlx::Error> {
    let (exists, rows) = match backend {
        Backend::Postgres => (
            "SELECT CASE WHEN to_regclass('_sqlx_migrations') IS NULL THEN 0::BIGINT ELSE 1::BIGINT END",
            "SELECT version, encode(checksum, 'hex') AS checksum, CASE WHEN success THEN 1::BIGINT ELSE 0::BIGINT END AS success \
             FROM _sqlx_migrations ORDER BY version",
        ),
        Backend::Sqlite => (
            "SELECT COUNT(*) FROM sqlite_master WHERE type = 'table' AND name = '_sqlx_migrations'",
            "SELECT version, lower(hex(checksum)) AS checksum, CASE WHEN success THEN 1 ELSE 0 END AS success \
             FROM _sqlx_migrations ORDER BY version",
        ),
    };
    let there: i64 = sqlx::query(exists).fetch_one(pool).await?.try_get(0)?;
    if there == 0 {
        return Ok(None);
    }
    let mut out = Vec::new();
    for row in sqlx::query(rows).fetch_all(pool).await? {
        out.push(Applied {
            version: row.try_get("version")?,
            checksum: row.try_get("checksum")?,
            success: row.try_get::<i64, _>("success")? == 1,
        });
    }
    Ok(Some(out))
}

/// How many migrations the database has and which ones it lacks, refused as sqlx's migrator
/// refuses, in its order: one that failed half-way, one the binary does not know (a newer
/// binary applied it), one that differs from the binary's.
async fn pending(pool: &AnyPool, backend: Backend) -> Result<(usize, Vec<&'static Migration>), StoreError> {
    let known = migrator(backend);
    let ups = || known.iter().filter(|m| !m.migration_type.is_down_migration());
    let Some(applied) = applied(pool, backend).await? else {
        return Ok((0, ups().collect()));
    };
    if let Some(dirty) = applied.iter().find(|a| !a.success) {
        return Err(MigrateError::Dirty(dirty.version).into());
    }
    if let Some(newer) = applied.iter().find(|a| !known.version_exists(a.version)) {
        return Err(MigrateError::VersionMissing(newer.version).into());
    }
    let mut missing = Vec::new();
    for m in ups() {
        match applied.iter().find(|a| a.version == m.version) {
            Some(a) if a.checksum != hex(&m.checksum) => return Err(MigrateError::VersionMismatch(m.version).into()),
            Some(_) => {}
            None => missing.push(m),
        }
    }
    Ok((applied.len(), missing))
}

/// PostgreSQL's "insufficient_privilege" (also "must be owner of table").
fn lacks_privilege(e: &sqlx::Error) -> Option<String> {
    match e {
        sqlx::Error::Database(db) if db.code().as_deref() == Some("42501") => Some(db.message().to_string()),
        _ => None,
    }
}

async fn current_role(pool: &AnyPool) -> String {
    match sqlx::query("SELECT current_user::TEXT").fetch_one(pool).await.and_then(|r| r.try_get::<String, _>(0)) {
        Ok(role) => role,
        Err(_) => "?".into(),
    }
}

/// `what` is wrong and the role may not `deed`.
fn needs_owner(role: String, what: &str, deed: &str, why: String) -> StoreError {
    let problem = format!("{what} and role `{role}` may not {deed}");
    let e = MigrationNeedsOwner { role, problem, why };
    StoreError::Database(sqlx::Error::Configuration(Box::new(e)))
}

/// Brings the schema up to date: reads `_sqlx_migrations` and runs sqlx's migrator only when a
/// migration is missing. A refusal for want of privilege says to run `attune migrate` as the
/// owner ([`MigrationNeedsOwner`]).
pub(crate) async fn bring_up_to_date(pool: &AnyPool, backend: Backend) -> Result<Migrated, StoreError> {
    let (already, missing) = match pending(pool, backend).await {
        Err(StoreError::Database(e)) if backend == Backend::Postgres && lacks_privilege(&e).is_some() => {
            let why = lacks_privilege(&e).unwrap_or_default();
            return Err(needs_owner(
                current_role(pool).await,
                "the schema's version cannot be checked",
                "read it",
                why,
            ));
        }
        other => other?,
    };
    if !missing.is_empty()
        && let Err(e) = migrator(backend).run(pool).await
    {
        let why = match &e {
            MigrateError::Execute(e) | MigrateError::ExecuteMigration(e, _) if backend == Backend::Postgres => {
                lacks_privilege(e)
            }
            _ => None,
        };
        return Err(match why {
            Some(why) => {
                let list: Vec<String> = missing.iter().map(|m| format!("{:04}", m.version)).collect();
                let what = match list.as_slice() {
                    [one] => format!("the database lacks migration {one}"),
                    [first, .., last] if list.len() > 3 => {
                        format!("the database lacks {} migrations ({first} to {last})", list.len())
                    }
                    _ => format!("the database lacks migrations {}", list.join(", ")),
                };
                let deed = if list.len() == 1 { "apply it" } else { "apply them" };
                needs_owner(current_role(pool).await, &what, deed, why)
            }
            None => e.into(),
        });
    }
    let applied = missing
        .iter()
        .map(|m| SchemaMigration { version: m.version, description: m.description.to_string() })
        .collect();
    Ok(Migrated { already, applied })
}

/// `name` as a quoted SQL identifier.
fn ident(name: &str) -> String {
    format!("\"{}\"", name.replace('"', "\"\""))
}

/// Standard base64, padded (what PostgreSQL's SCRAM verifiers use).
fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], chunk.get(1).copied().unwrap_or(0), chunk.get(2).copied().unwrap_or(0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(char::from(ALPHABET[(n >> (18 - 6 * i) & 63) as usize]));
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// The SCRAM-SHA-256 verifier PostgreSQL stores for `password` (ASCII, which SASLprep leaves
/// as it is) with `salt`, as `psql`'s `\password` makes it: the password itself never reaches
/// the server, nor its log.
fn scram_verifier(password: &str, salt: &[u8]) -> String {
    use hmac::{Hmac, Mac};
    use sha2::{Digest, Sha256};
    const ITERATIONS: u32 = 4096;
    let mac = |key: &[u8], parts: &[&[u8]]| -> [u8; 32] {
        let mut mac = match <Hmac<Sha256> as Mac>::new_from_slice(key) {
            Ok(m) => m,
            Err(_) => unreachable!("HMAC accepts keys of every length"),
        };
        for part in parts {
            mac.update(part);
        }
        mac.finalize().into_bytes().into()
    };
    // PBKDF2-HMAC-SHA-256, one block
    let mut u = mac(password.as_bytes(), &[salt, &1u32.to_be_bytes()]);
    let mut salted = u;
    for _ in 1..ITERATIONS {
        u = mac(password.as_bytes(), &[&u]);
        salted.iter_mut().zip(u).for_each(|(s, x)| *s ^= x);
    }
    let stored_key = Sha256::digest(mac(&salted, &[b"Client Key"]));
    let server_key = mac(&salted, &[b"Server Key"]);
    format!("SCRAM-SHA-256${ITERATIONS}:{}${}:{}", base64(salt), base64(&stored_key), base64(&server_key))
}

fn refused(why: String) -> StoreError {
    StoreError::Conflict(why)
}

impl Store {
    /// Connects to `url` and applies every migration the binary knows that the database lacks
    /// (what `attune migrate` does, as the database's owner): the store, with what it found and
    /// applied. A database with a migration this binary does not know, or one that differs, is
    /// refused as [`Store::open`] refuses it.
    pub async fn migrate(url: &str) -> Result<(Store, Migrated), StoreError> {
        let (pool, backend) = Store::connect(url, crate::CONNECT_TIMEOUT).await?;
        let migrated = bring_up_to_date(&pool, backend).await?;
        Ok((Store::on(pool, backend), migrated))
    }

    /// Gives PostgreSQL role `role` exactly what the server needs on this database, and nothing
    /// else this store's role granted it before: CONNECT, USAGE on the schema (not CREATE), and
    /// on each table [`SERVER_PRIVILEGES`] (no TRUNCATE anywhere; on the audit log SELECT and
    /// INSERT only). With `password`, a missing role is made (LOGIN, that password) and an
    /// existing one's password set to it, sent as a SCRAM verifier, never as the password. One
    /// transaction, run as the tables' owner after [`Store::migrate`].
    ///
    /// Refused ([`StoreError::Conflict`]) for this store's own role, a superuser, a role that
    /// owns (or has the rights of the owner of) the database, the schema, a table or a function
    /// of it (an owner can drop the audit log's triggers), a missing role without a password, a
    /// password that is empty or not printable ASCII, and on SQLite.
    pub async fn grant_server_role(&self, role: &str, password: Option<&str>) -> Result<Granted, StoreError> {
        if self.backend != Backend::Postgres {
            return Err(refused("database roles are PostgreSQL's: an SQLite file has none".into()));
        }
        check_role_and_password(role, password)?;
        let mut tx = self.pool.begin().await?;
        let here = sqlx::query("SELECT current_user::TEXT, current_database()::TEXT, current_schema()::TEXT")
            .fetch_one(&mut *tx)
            .await?;
        let (me, database, schema): (String, String, String) = (here.try_get(0)?, here.try_get(1)?, here.try_get(2)?);
        if role == me {
            return Err(refused(format!(
                "`{role}` is the role that runs the migrations: give the server a role of its own"
            )));
        }
        let exists = role_may_serve(&mut tx, role, &me, password.is_some()).await?;
        let (created, password_set) = match password {
            Some(p) => set_password(&mut tx, role, p, exists).await?,
            None => (false, false),
        };
        let mut grants = grant_server_rights(&mut tx, role, &database, &schema).await?;
        let warnings = extra_rights(&mut tx, role, &schema).await?;
        tx.commit().await?;
        grants.dedup();
        Ok(Granted { created, password_set, grants, warnings })
    }
}

/// A role name PostgreSQL takes, and a password the server can be given on a command line.
fn check_role_and_password(role: &str, password: Option<&str>) -> Result<(), StoreError> {
    if role.is_empty() || role.len() > 63 || role.contains('\0') {
        return Err(refused(format!("`{role}` is not a PostgreSQL role name")));
    }
    if let Some(p) = password
        && (p.is_empty() || !p.bytes().all(|b| b.is_ascii_graphic()))
    {
        return Err(refused(
            "the server role's password must be printable ASCII, without spaces (e.g. `openssl rand -hex 24`)".into(),
        ));
    }
    Ok(())
}

/// Whether `role` exists, once it is known that it may be the server's: not a superuser, and no
/// owner of the database, the schema, a table or a function (either could drop the audit log's
/// triggers); a missing role needs a password to be made with.
async fn role_may_serve(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    role: &str,
    me: &str,
    with_password: bool,
) -> Result<bool, StoreError> {
    let found =
        sqlx::query("SELECT CASE WHEN rolsuper THEN 1::BIGINT ELSE 0::BIGINT END FROM pg_roles WHERE rolname = $1")
            .bind(role)
            .fetch_optional(&mut **tx)
            .await?;
    let exists = match found {
        Some(row) if row.try_get::<i64, _>(0)? == 1 => {
            return Err(refused(format!(
                "role `{role}` is a superuser: it could drop the audit log's triggers; give the server a role of its own"
            )));
        }
        Some(_) => true,
        None => false,
    };
    if exists {
        let owns: Vec<String> = sqlx::query(
            "SELECT 'table ' || c.relname FROM pg_class c WHERE c.relnamespace = \
               (SELECT oid FROM pg_namespace WHERE nspname = current_schema()) \
               AND c.relkind IN ('r', 'p', 'v', 'm', 'S') AND pg_has_role(CAST($1 AS name), c.relowner, 'USAGE') \
             UNION ALL SELECT 'function ' || p.proname FROM pg_proc p WHERE p.pronamespace = \
               (SELECT oid FROM pg_namespace WHERE nspname = current_schema()) \
               AND pg_has_role(CAST($1 AS name), p.proowner, 'USAGE') \
             UNION ALL SELECT 'schema ' || n.nspname FROM pg_namespace n WHERE n.nspname = current_schema() \
               AND pg_has_role(CAST($1 AS name), n.nspowner, 'USAGE') \
             UNION ALL SELECT 'database ' || d.datname FROM pg_database d WHERE d.datname = current_database() \
               AND pg_has_role(CAST($1 AS name), d.datdba, 'USAGE') \
             ORDER BY 1",
        )
        .bind(role)
        .fetch_all(&mut **tx)
        .await?
        .iter()
        .map(|row| row.try_get::<String, _>(0))
        .collect::<Result<_, _>>()?;
        if !owns.is_empty() {
            return Err(refused(format!(
                "role `{role}` owns (or has the rights of the owner of) {}: it could drop the audit log's triggers; \
                 make `{me}` the owner (ALTER ... OWNER TO), or give the server another role",
                owns.join(", ")
            )));
        }
    } else if !with_password {
        return Err(refused(format!(
            "there is no role `{role}`: create it (CREATE ROLE {role} LOGIN PASSWORD '...'), or give its password \
             to `attune migrate` in ATTUNE_SERVER_DB_PASSWORD"
        )));
    }
    Ok(exists)
}

/// Sets `role`'s password (making the role, LOGIN, if it does not exist), sent as a SCRAM
/// verifier: whether it was made, and whether an existing one's password was set.
async fn set_password(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    role: &str,
    password: &str,
    exists: bool,
) -> Result<(bool, bool), StoreError> {
    let r = ident(role);
    let verifier = scram_verifier(password, &rand::random::<[u8; 16]>());
    if exists {
        sqlx::query(&format!("ALTER ROLE {r} WITH LOGIN PASSWORD '{verifier}'")).execute(&mut **tx).await?;
        Ok((false, true))
    } else {
        sqlx::query(&format!("CREATE ROLE {r} LOGIN PASSWORD '{verifier}'")).execute(&mut **tx).await?;
        Ok((true, false))
    }
}

/// Gives `role` the server's rights and no others: CONNECT, USAGE on the schema, and
/// [`SERVER_PRIVILEGES`] on its tables. What it granted, in words.
async fn grant_server_rights(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    role: &str,
    database: &str,
    schema: &str,
) -> Result<Vec<String>, StoreError> {
    let r = ident(role);
    let (db, s) = (ident(database), ident(schema));
    let mut grants = Vec::new();
    let connect: i64 = sqlx::query(
        "SELECT CASE WHEN has_database_privilege(CAST($1 AS name), current_database(), 'CONNECT') \
         THEN 1::BIGINT ELSE 0::BIGINT END",
    )
    .bind(role)
    .fetch_one(&mut **tx)
    .await?
    .try_get(0)?;
    if connect == 0 {
        sqlx::query(&format!("GRANT CONNECT ON DATABASE {db} TO {r}")).execute(&mut **tx).await?;
    }
    grants.push(format!("CONNECT on database {database}"));
    for sql in [
        format!("REVOKE ALL ON SCHEMA {s} FROM {r}"),
        format!("GRANT USAGE ON SCHEMA {s} TO {r}"),
        format!("REVOKE ALL ON ALL TABLES IN SCHEMA {s} FROM {r}"),
        format!("REVOKE ALL ON ALL SEQUENCES IN SCHEMA {s} FROM {r}"),
    ] {
        sqlx::query(&sql).execute(&mut **tx).await?;
    }
    grants.push(format!("USAGE on schema {schema}"));
    for (table, privileges) in SERVER_PRIVILEGES {
        sqlx::query(&format!("GRANT {privileges} ON TABLE {s}.{} TO {r}", ident(table))).execute(&mut **tx).await?;
        grants.push(format!("{privileges} on {table}"));
    }
    Ok(grants)
}

/// What `role` may still do beyond [`SERVER_PRIVILEGES`] once they are granted.
async fn extra_rights(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    role: &str,
    schema: &str,
) -> Result<Vec<String>, StoreError> {
    let mut warnings = Vec::new();
    let create: i64 = sqlx::query(
        "SELECT CASE WHEN has_schema_privilege(CAST($1 AS name), current_schema(), 'CREATE') \
         THEN 1::BIGINT ELSE 0::BIGINT END",
    )
    .bind(role)
    .fetch_one(&mut **tx)
    .await?
    .try_get(0)?;
    if create == 1 {
        warnings.push(format!(
            "role `{role}` may still create tables in schema {schema} (PUBLIC may, before PostgreSQL 15): \
             REVOKE CREATE ON SCHEMA {schema} FROM PUBLIC"
        ));
    }
    let tables: Vec<String> =
        sqlx::query("SELECT tablename::TEXT FROM pg_tables WHERE schemaname = current_schema() ORDER BY 1")
            .fetch_all(&mut **tx)
            .await?
            .iter()
            .map(|row| row.try_get::<String, _>(0))
            .collect::<Result<_, _>>()?;
    for table in tables {
        let granted = SERVER_PRIVILEGES.iter().find(|(t, _)| *t == table).map(|(_, p)| *p);
        let mut extra = Vec::new();
        for privilege in ["SELECT", "INSERT", "UPDATE", "DELETE", "TRUNCATE", "REFERENCES", "TRIGGER"] {
            if granted.is_some_and(|g| g.split(", ").any(|p| p == privilege)) {
                continue;
            }
            let held: i64 = sqlx::query(
                "SELECT CASE WHEN has_table_privilege(CAST($1 AS name), \
                 (SELECT c.oid FROM pg_class c WHERE c.relname = $2 AND c.relnamespace = \
                   (SELECT oid FROM pg_namespace WHERE nspname = current_schema())), $3) \
                 THEN 1::BIGINT ELSE 0::BIGINT END",
            )
            .bind(role)
            .bind(&table)
            .bind(privilege)
            .fetch_one(&mut **tx)
            .await?
            .try_get(0)?;
            if held == 1 {
                extra.push(privilege);
            }
        }
        if !extra.is_empty() {
            warnings.push(format!(
                "role `{role}` may still {} on {table}, granted by another role (or to PUBLIC): REVOKE it as that role",
                extra.join(", ")
            ));
        }
    }
    Ok(warnings)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scram_verifier_is_the_one_postgresql_makes() {
        // `SET password_encryption = 'scram-sha-256'; CREATE ROLE kat PASSWORD 'pencil';` on
        // PostgreSQL 15, then `SELECT rolpassword FROM pg_authid WHERE rolname = 'kat'`.
        let made = "SCRAM-SHA-256$4096:mvjQdCc2is7yn7ktC3qEqA==$TyxtSSBIK3Q6ANPiA/I1nzBXrnH92gzoL0tjqcAFol4=:\
                    ugCiPDGxBBJLkbvSHqPB8qWP+hqe+U25IEOw6om7RYQ=";
        let salt = [0x9a, 0xf8, 0xd0, 0x74, 0x27, 0x36, 0x8a, 0xce, 0xf2, 0x9f, 0xb9, 0x2d, 0x0b, 0x7a, 0x84, 0xa8];
        assert_eq!(base64(&salt), "mvjQdCc2is7yn7ktC3qEqA==");
        assert_eq!(scram_verifier("pencil", &salt), made);
        assert_eq!((base64(b"a"), base64(b"ab"), base64(b"abc")), ("YQ==".into(), "YWI=".into(), "YWJj".into()));
    }

    #[test]
    fn every_table_an_erasure_empties_may_be_emptied_by_the_server() {
        for table in crate::PARTICIPANT_TABLES {
            let (_, privileges) = SERVER_PRIVILEGES.iter().find(|(t, _)| *t == table).expect(table);
            assert!(privileges.contains("DELETE"), "{table}");
        }
        let audit = SERVER_PRIVILEGES.iter().find(|(t, _)| *t == "audit_log").map(|(_, p)| *p);
        assert_eq!(audit, Some("SELECT, INSERT"));
        assert!(SERVER_PRIVILEGES.iter().all(|(_, p)| !p.contains("TRUNCATE")));
    }

    #[test]
    fn a_role_name_is_quoted() {
        assert_eq!(ident("attune_server"), "\"attune_server\"");
        assert_eq!(ident("a\"b"), "\"a\"\"b\"");
    }
}
