//! `attune`: the study server and the command-line tools around the simulated world.
//!
//! Every failure ends with one line on stderr and exit code 2; `--help` and `--version` exit 0.

mod cli;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// attune: learning contextually-adaptive rewards with calibrated features.
#[derive(Debug, Parser)]
#[command(name = "attune", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the study server (SQLite by default) with the protocols in studies/.
    Serve(cli::serve::ServeArgs),
    /// Apply the database's migrations and exit, as its owner role; --grant ROLE gives the
    /// server's own PostgreSQL role only what the server needs.
    Migrate(cli::migrate::MigrateArgs),
    /// Create a researcher token for the researcher API (printed once).
    ResearcherToken(cli::researcher::ResearcherTokenArgs),
    /// A study's participants: erase one (withdrawal, or a request to delete their data).
    #[command(subcommand)]
    Participant(cli::participant::ParticipantCommand),
    /// Walk simulated participants through a study over HTTP (tests, load).
    Simulate(cli::simulate::SimulateArgs),
    /// Sample collision-free states of an environment and write them as CSV.
    States(cli::states::StatesArgs),
    /// Measure throughput of the simulated world.
    #[command(subcommand)]
    Bench(cli::bench::BenchCommand),
    /// Run the paper's simulated experiments (Exp. 1 and 2) and write results, plots and a summary.
    Experiment(cli::experiment::ExperimentArgs),
    /// Study protocols: validate them and see each participant's condition.
    #[command(subcommand)]
    Study(cli::study::StudyCommand),
    /// Render one frame (a state, or a learned feature as a point cloud) to a PNG or JPEG file.
    Render(cli::render::RenderArgs),
    /// A study's analysis from its exported bundle alone, as JSON (what GET .../analysis answers).
    Analyze(cli::analyze::AnalyzeArgs),
    /// Write the environments report (feature ranges, histograms, EE positions) to a folder.
    SceneReport(cli::report::ReportArgs),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                let _ = e.print();
                return if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                    ExitCode::from(2)
                } else {
                    ExitCode::SUCCESS
                };
            }
            // clap renders the problem, a blank line, then usage; keep the problem, on one line.
            let text = e.render().to_string();
            let problem: Vec<&str> =
                text.lines().map(str::trim).skip_while(|l| l.is_empty()).take_while(|l| !l.is_empty()).collect();
            eprintln!(
                "{}",
                if problem.is_empty() { "error: invalid arguments".to_string() } else { problem.join(" ") }
            );
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Serve(args) => cli::serve::run(args),
        Command::Migrate(args) => cli::migrate::run(args),
        Command::Simulate(args) => cli::simulate::run(args),
        Command::ResearcherToken(args) => cli::researcher::run(args),
        Command::Participant(cmd) => cli::participant::run(cmd),
        Command::States(args) => cli::states::run(args),
        Command::Bench(cmd) => cli::bench::run(cmd),
        Command::SceneReport(args) => cli::report::run(args),
        Command::Analyze(args) => cli::analyze::run(args),
        Command::Experiment(args) => cli::experiment::run(args),
        Command::Study(cmd) => cli::study::run(cmd),
        Command::Render(args) => cli::render::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // `{:#}` joins anyhow's context chain on one line.
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
