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
}

pub fn run(args: ResearcherTokenArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(async {
        let store = Store::open(&args.db).await.with_context(|| format!("opening {}", args.db))?;
        let token = new_token();
        store.add_researcher_token(&hash_token(&token), &args.label).await?;
        println!("{token}");
        eprintln!(
            "researcher token `{}` created in {}; it is shown only now: use it as `Authorization: Bearer <token>`",
            args.label, args.db
        );
        Ok(())
    })
}
