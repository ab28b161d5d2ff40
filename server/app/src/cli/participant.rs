//! `attune participant erase`: erases a participant's data on request (a withdrawal by e-mail, a
//! GDPR request), also while the server runs. What is erased and what stays is the store's
//! [`attune_store::Store::erase_participant`]; the command finds the participant and says what
//! it did. Written to the audit log as this machine's user.

use anyhow::Context;
use clap::{Args, Subcommand};

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum ParticipantCommand {
    /// Erase a participant: every answer, step, text, job and model of theirs is deleted, their
    /// ids cleared; a tombstone (number, condition, outcome `withdrawn`, time) stays.
    Erase(EraseArgs),
}

/// Options of `erase`.
#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("who").required(true).args(["number", "external_id"])))]
pub struct EraseArgs {
    /// Database URL (as for `serve`).
    #[arg(long, env = "DATABASE_URL", default_value = "sqlite://attune.db")]
    pub db: String,
    /// The study's slug.
    #[arg(long)]
    pub study: String,
    /// The participant's number (the console's `#`).
    #[arg(long)]
    pub number: Option<i64>,
    /// The participant's external id (e.g. their Prolific id).
    #[arg(long)]
    pub external_id: Option<String>,
}

pub fn run(cmd: ParticipantCommand) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(async {
        match cmd {
            ParticipantCommand::Erase(a) => erase(a).await,
        }
    })
}

async fn erase(a: EraseArgs) -> anyhow::Result<()> {
    let store = super::researcher::open(&a.db, false).await?;
    let study = store
        .study_id(&a.study)
        .await?
        .with_context(|| format!("no study `{}` in {}", a.study, super::serve::redacted(&a.db)))?;
    let (found, who) = match (a.number, &a.external_id) {
        (Some(n), _) => (store.participant_by_number(study, n).await?, format!("participant {n}")),
        (None, Some(id)) => {
            (store.participant_by_external_id(study, id).await?, "the participant with that external id".into())
        }
        (None, None) => anyhow::bail!("say who: --number N or --external-id ID"),
    };
    let p = found.with_context(|| format!("study `{}` has no {who}", a.study))?;
    if p.ending.as_ref().is_some_and(|e| e.outcome == attune_study::outcome::Outcome::Withdrawn) {
        anyhow::bail!("participant {} of study `{}` was erased already", p.number, a.study);
    }
    // The participant is not on the page to see a code: a researcher's erasure gives none.
    let erased = store.erase_participant(&a.study, &p, &super::researcher::command_line()).await?;
    println!(
        "erased participant {} of study `{}`: {} rows deleted; kept: number, condition, outcome withdrawn and its time",
        erased.number, a.study, erased.rows
    );
    if !erased.log_emptied {
        eprintln!(
            "note: the write-ahead log was busy; the erased rows' old copies leave it at the next checkpoint (or when the server stops)"
        );
    }
    Ok(())
}
