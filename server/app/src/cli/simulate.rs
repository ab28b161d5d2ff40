//! `attune simulate`: simulated participants walking a study over HTTP exactly as the browser
//! does, answering with the simulated human of `server/sim` ([`attune_client::simulate`]). Used
//! by the integration tests and as the load generator.

use anyhow::{Context, bail};
use attune_client::{Ratings, Simulation};
use attune_sim::Rationality;
use clap::Args;

/// Arguments of `attune simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// The server, e.g. http://127.0.0.1:8080.
    #[arg(long)]
    pub url: String,
    /// The study's slug.
    #[arg(long)]
    pub study: String,
    /// Participants to simulate.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub participants: u64,
    /// Seed of the simulated humans (participant i uses seed * 100000 + i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Participants in flight at once (default: all).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub concurrency: Option<u64>,
    /// `perfect` or a Bradley-Terry rationality beta.
    #[arg(long, default_value = "perfect", value_parser = super::experiment::parse_rationality)]
    pub rationality: Rationality,
    /// Appends every join (`external_id session_token (join) -1 -`) and every acknowledged answer
    /// (`external_id session_token round index answer`) to this file, flushed as they happen (the
    /// crash test compares it with the database).
    #[arg(long)]
    pub ack_log: Option<std::path::PathBuf>,
    /// Stop each participant after this many answers (to leave them mid-study).
    #[arg(long)]
    pub max_answers: Option<u64>,
    /// Mean time a participant looks at a query before answering (ms, uniform in 0.5x..1.5x);
    /// 0 answers as fast as the server allows (a stress test rather than a study).
    #[arg(long, default_value_t = 0)]
    pub think_ms: u64,
    /// How the Likert ratings and rankings are made: `random` (uniform, the default), or `fit`:
    /// each inspected model is rated by how well it orders states as the participant's own
    /// ground truth does (needs `--researcher-token`, to look up which model is shown where).
    #[arg(long, value_enum, default_value_t = RatingsBy::Random)]
    pub ratings: RatingsBy,
    /// A researcher token (for `--ratings fit`).
    #[arg(long, env = "ATTUNE_RESEARCHER_TOKEN")]
    pub researcher_token: Option<String>,
    /// This share of the participants (spread evenly through them) answers every query at
    /// random, with `-inattentive` at the end of their external id: how well the answer-quality
    /// flag finds them is printed at the end (with `--researcher-token`).
    #[arg(long, default_value_t = 0.0, value_parser = parse_share)]
    pub inattentive: f64,
    /// Whose preference each participant answers by: `general` (the ground truth of Appendix C,
    /// the same for everyone) or `personal`: per round, half of the participants hold the
    /// general preference and the others one of the paper's Appendix D variants (a context below
    /// which the feature does not matter, "on at all", a distance past which nothing changes),
    /// seeded per participant; ratings (`--ratings fit`) then judge models by the participant's
    /// own preference.
    #[arg(long, value_enum, default_value_t = PreferencesBy::General)]
    pub preferences: PreferencesBy,
    /// Walk pilot sessions, opened with `--researcher-token` (an owner's): marked `pilot`, they
    /// take no condition number or place and stay out of the analysis and the exports, so a
    /// researcher can try a study without touching its data.
    #[arg(long)]
    pub pilot: bool,
    /// With `--ratings fit`: write every inspected model's fit to its participant's own
    /// preference (before the rating noise) to this CSV (`participant, round, model, group,
    /// fit`; `participant` is the simulated participant's seed, the same person in every study
    /// walked with the same `--seed`).
    #[arg(long)]
    pub fits: Option<std::path::PathBuf>,
    /// With a reward round: score every attentive participant's two behaviours by their own
    /// reward (the ground-truth return of the trajectory each reward chose, min-max normalised
    /// within the context's set, as the paper's induced-trajectory metric scores it), print the
    /// comparison and write it to this CSV (`participant, number, round, context, context_1,
    /// context_2, calibrated, comparison, preferred`). Needs `--researcher-token` (an analyst's
    /// or owner's: the rewards and trajectories are looked up with it).
    #[arg(long)]
    pub behaviours: Option<std::path::PathBuf>,
}

/// How a simulated participant rates and ranks the models they inspect (`--ratings`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RatingsBy {
    /// Uniformly at random.
    Random,
    /// By how well each model orders states as the participant's own ground truth does.
    Fit,
}

/// Whose preference a simulated participant answers by (`--preferences`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PreferencesBy {
    /// The ground truth of Appendix C, the same for everyone.
    General,
    /// Per round, half hold the general preference, the others one of Appendix D's variants.
    Personal,
}

fn parse_share(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("`{s}` is not a share in 0..=1")),
    }
}

/// The library's run from the command line: the researcher token where an option needs it.
fn simulation(args: &SimulateArgs) -> anyhow::Result<Simulation> {
    let ratings = match (args.ratings, &args.researcher_token) {
        (RatingsBy::Fit, Some(token)) => Ratings::Fit { token: token.clone() },
        (RatingsBy::Fit, None) => {
            bail!("--ratings fit needs --researcher-token (to look up which model is shown where)")
        }
        (RatingsBy::Random, _) => Ratings::Random,
    };
    let pilot_token = match (args.pilot, &args.researcher_token) {
        (true, Some(token)) => Some(token.clone()),
        (true, None) => bail!("--pilot needs --researcher-token (an owner's: pilot sessions are opened with it)"),
        (false, _) => None,
    };
    Ok(Simulation {
        url: args.url.clone(),
        study: args.study.clone(),
        participants: args.participants,
        seed: args.seed,
        concurrency: args.concurrency,
        rationality: args.rationality,
        ack_log: args.ack_log.clone(),
        max_answers: args.max_answers,
        think_ms: args.think_ms,
        ratings,
        inattentive: args.inattentive,
        personal_preferences: args.preferences == PreferencesBy::Personal,
        pilot_token,
    })
}

pub fn run(args: SimulateArgs) -> anyhow::Result<()> {
    let simulation = simulation(&args)?;
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    let walked = runtime.block_on(attune_client::simulate(&simulation, &super::progress_bar))?;
    print!("{}", walked.summary()?);
    if let Some(path) = &args.fits {
        std::fs::write(path, walked.fits_csv()?).with_context(|| format!("cannot write {}", path.display()))?;
    }
    walked.all_walked()?;
    if let Some(token) = &args.researcher_token {
        println!("{}", runtime.block_on(walked.detection(token))?);
    }
    if let Some(path) = &args.behaviours {
        let Some(token) = &args.researcher_token else {
            bail!("--behaviours needs --researcher-token (the rewards and trajectories are looked up with it)")
        };
        let behaviours = runtime.block_on(walked.behaviours(token))?;
        print!("{behaviours}");
        super::write_atomically(path, behaviours.csv()?.as_bytes())?;
    }
    Ok(())
}
