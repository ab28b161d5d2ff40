//! `attune migrate`: brings a database's schema up to date and exits, run as the database's owner
//! role (the one that may create and alter tables); with `--grant ROLE`, gives the server's own
//! PostgreSQL role exactly what `attune serve` needs and no more (docs/deploy.md, "A database role
//! with only what the server needs"). Upgrades run it before the new server starts.

use anyhow::Context;
use attune_store::{Backend, Store};
use clap::Args;

/// The variable that holds the server role's password, for `--grant` to make the role (or set
/// its password). Never a flag: a command line is seen by every user of the machine.
pub const SERVER_PASSWORD_VARIABLE: &str = "ATTUNE_SERVER_DB_PASSWORD";

/// Arguments of `attune migrate`.
#[derive(Debug, Args)]
pub struct MigrateArgs {
    /// Database URL (as for `serve`), as the role that owns the database's tables.
    #[arg(long, env = "DATABASE_URL", default_value = "sqlite://attune.db")]
    pub db: String,
    /// PostgreSQL only: give ROLE exactly what `attune serve` needs (CONNECT, USAGE on the schema,
    /// on each table only what the server does to it; on the audit log SELECT and INSERT), and
    /// nothing else this role granted it before. With ATTUNE_SERVER_DB_PASSWORD set, ROLE is made
    /// if missing (LOGIN, that password) or its password set to it.
    #[arg(long, value_name = "ROLE")]
    pub grant: Option<String>,
}

pub fn run(args: MigrateArgs) -> anyhow::Result<()> {
    let db = super::serve::redacted(&args.db);
    if args.grant.is_some() && !(args.db.starts_with("postgres://") || args.db.starts_with("postgresql://")) {
        anyhow::bail!("--grant is for PostgreSQL: {db} has no roles");
    }
    let password = match std::env::var(SERVER_PASSWORD_VARIABLE) {
        Ok(p) if p.is_empty() && args.grant.is_some() => {
            anyhow::bail!(
                "{SERVER_PASSWORD_VARIABLE} is set but empty: set the server role's password in it, or unset it"
            )
        }
        Ok(p) => Some(p),
        Err(_) => None,
    };
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(async {
        println!("migrating {db}");
        let (store, migrated) = Store::migrate(&args.db).await.with_context(|| format!("migrating {db}"))?;
        for m in &migrated.applied {
            println!("applied {:04} {}", m.version, m.description);
        }
        let total = migrated.already + migrated.applied.len();
        match migrated.applied.len() {
            0 => println!("the schema was up to date ({total} migrations)"),
            n => println!("the schema is up to date ({total} migrations, {n} applied now)"),
        }
        if let Some(role) = &args.grant {
            debug_assert_eq!(store.backend(), Backend::Postgres);
            let granted = store
                .grant_server_role(role, password.as_deref())
                .await
                .with_context(|| format!("granting role `{role}` what the server needs"))?;
            if granted.created {
                println!("role {role}: made, LOGIN, with the password in {SERVER_PASSWORD_VARIABLE}");
            } else if granted.password_set {
                println!("role {role}: its password set to the one in {SERVER_PASSWORD_VARIABLE}");
            }
            for line in &granted.grants {
                println!("granted {role}: {line}");
            }
            for warning in &granted.warnings {
                eprintln!("warning: {warning}");
            }
            println!("the server may now run as {role}: attune serve --db postgres://{role}:...@HOST/DATABASE");
        }
        drop(store);
        Ok(())
    })
}
