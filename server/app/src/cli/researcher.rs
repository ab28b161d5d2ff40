//! `attune researcher-token`: create a researcher token (printed once, stored hashed).

use anyhow::Context;
use attune_http::{hash_token, new_token};
use attune_store::Store;
use clap::Args;

/// Arguments of `attune researcher-token`.
#[derive(Debug, Args)]
pub struct ResearcherTokenArgs {
    /// Database URL (as for `serve`).
    #[arg(long, env = "DATABASE_URL", default_value = "sqlite://attune.db")]
    pub db: String,
    /// A label to recognise the token by (who or where it is used).
    #[arg(long, default_value = "researcher")]
    pub label: String,
    /// Create the SQLite database if it does not exist (without it, a mistyped path is an error
    /// rather than a new, empty database the server never reads).
    #[arg(long)]
    pub create: bool,
}

/// The file of a `sqlite://` URL, unless it is in memory.
fn sqlite_file(url: &str) -> Option<std::path::PathBuf> {
    let rest = url.strip_prefix("sqlite://").or_else(|| url.strip_prefix("sqlite:"))?;
    let path = rest.split('?').next().unwrap_or(rest);
    (!path.is_empty() && !path.contains(":memory:")).then(|| std::path::PathBuf::from(path))
}

pub fn run(args: ResearcherTokenArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    let db = super::serve::redacted(&args.db);
    if let Some(file) = sqlite_file(&args.db)
        && !args.create
        && !file.exists()
    {
        anyhow::bail!("{} does not exist (start `attune serve --db {db}` first, or add --create)", file.display());
    }
    runtime.block_on(async {
        let store = Store::open(&args.db).await.with_context(|| format!("opening {db}"))?;
        let token = new_token();
        store.add_researcher_token(&hash_token(&token), &args.label).await?;
        println!("{token}");
        eprintln!(
            "researcher token `{}` created in {}; it is shown only now: use it as `Authorization: Bearer <token>`",
            args.label, db
        );
        Ok(())
    })
}
