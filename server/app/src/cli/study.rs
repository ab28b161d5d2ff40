//! `attune study check`: validate protocol files and show what each participant would get.

use attune_study::counterbalance::Condition;
use attune_study::flow::{Progress, current_step};
use attune_study::protocol::{ModelVariant, Protocol};
use clap::{Args, Subcommand};
use std::path::PathBuf;

/// Study protocol tools.
#[derive(Debug, Subcommand)]
pub enum StudyCommand {
    /// Validate protocol files (or every `*.toml` in a folder) and print their plan.
    Check(CheckArgs),
}

/// Arguments of `attune study check`.
#[derive(Debug, Args)]
pub struct CheckArgs {
    /// Protocol files or folders.
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Participants to show the counterbalanced conditions for.
    #[arg(long, default_value_t = 12, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub participants: u32,
}

pub fn run(cmd: StudyCommand) -> anyhow::Result<()> {
    match cmd {
        StudyCommand::Check(a) => check(a),
    }
}

fn model_label(m: &ModelVariant) -> String {
    match m {
        ModelVariant::BaseFeature => "base".into(),
        ModelVariant::Trained(n) => n.to_string(),
    }
}

/// Steps a participant passes through, completing each as asked (the models count as ready).
fn steps_of(protocol: &Protocol, condition: &Condition) -> usize {
    let mut progress = Progress::new(protocol);
    let mut n = 0;
    loop {
        n += 1;
        if !progress.complete(&current_step(protocol, condition, &progress)) {
            return n;
        }
    }
}

fn check(a: CheckArgs) -> anyhow::Result<()> {
    let mut protocols = Vec::new();
    for p in &a.paths {
        if p.is_dir() {
            protocols.extend(Protocol::load_dir(p)?);
        } else {
            protocols.push(Protocol::load(p)?);
        }
    }
    for p in &protocols {
        let rewards = match p.reward_rounds.len() {
            0 => String::new(),
            n => format!(" and {n} reward round{}", if n == 1 { "" } else { "s" }),
        };
        println!("{} ({}): {} rounds{rewards}, seed {}", p.slug.as_str(), p.title, p.rounds.len(), p.seed);
        print_rounds(p)?;
        print_reward_rounds(p);
        print_recruiting(p);
        print_conditions(p, a.participants);
    }
    Ok(())
}

/// Each round: what it asks and shows, its queries drawn.
fn print_rounds(p: &Protocol) -> anyhow::Result<()> {
    for (k, r) in p.rounds.iter().enumerate() {
        // Drawing the pairs proves the round's states can be sampled collision-free.
        let pairs = p.query_pairs(k)?;
        println!(
            "  round {}: {} / {} by {}, {} queries ({} pairs drawn), models after {:?}, questionnaires [{}]",
            r.id,
            r.environment,
            r.feature,
            r.context,
            r.queries,
            pairs.len(),
            r.models_after,
            r.questionnaires.iter().map(|q| q.name()).collect::<Vec<_>>().join(", ")
        );
        println!("    asks: {}", r.prompt());
        let vary: Vec<&str> = r.pairs.vary.iter().map(|e| e.name()).collect();
        let hidden: Vec<&str> = r.hidden.iter().map(|o| o.name()).collect();
        println!(
            "    pairs: {}, varying {}; hidden: {}; models shown at {} {:?} over {} states",
            r.pairs.shared.as_deref().map_or("its own".to_string(), |n| format!("shared set `{n}`")),
            vary.join(" and "),
            if hidden.is_empty() { "nothing".to_string() } else { hidden.join(", ") },
            r.context,
            r.inspection_contexts.iter().map(|v| (v * 1000.0).round() / 1000.0).collect::<Vec<_>>(),
            r.reference_states
        );
    }
    Ok(())
}

/// Each reward round: what its reward is over, and where its behaviours are compared.
fn print_reward_rounds(p: &Protocol) {
    for r in &p.reward_rounds {
        let names = r.environment.features();
        let taught: Vec<String> = r.taught.iter().map(|(f, id)| format!("{} (round {id})", names[*f].name())).collect();
        let base: Vec<&str> = r.base.iter().map(|&f| names[f].name()).collect();
        let comparison = match r.comparison {
            attune_study::protocol::RewardComparison::BaseFeatures => "base features".to_string(),
            attune_study::protocol::RewardComparison::ModelsAfter(n) => format!("the models after {n} answers"),
        };
        let elements = r.environment.context_elements();
        let contexts: Vec<String> = r
            .contexts
            .iter()
            .map(|c| format!("{} {:.3} {} {:.3}", elements[0].name(), c[0], elements[1].name(), c[1]))
            .collect();
        println!(
            "  reward round {}: {}, {} reward queries over {}{}; compared with a reward over {comparison}",
            r.id,
            r.environment,
            r.queries,
            taught.join(", "),
            if base.is_empty() { String::new() } else { format!(" and base {}", base.join(", ")) },
        );
        println!("    asks: {}", r.prompt);
        println!("    behaviours compared at: {}", contexts.join("; "));
    }
}

/// What the recruiting platform needs: the time limit, the checks, the completion codes.
fn print_recruiting(p: &Protocol) {
    // What the researcher enters on the recruiting platform: a code per outcome, the return address.
    println!("  time limit: {}", p.time_limit.map_or("none".to_string(), |l| format!("{} minutes", l.as_secs() / 60)));
    // The checks the recruiter's rules allow judging by: where they are and what failing does.
    match &p.comprehension {
        None => println!("  comprehension quiz: none"),
        Some(q) => {
            println!("  comprehension quiz: {} questions, {} tries (then screened_out)", q.questions.len(), q.tries)
        }
    }
    let placed: Vec<String> = p
        .rounds
        .iter()
        .flat_map(|r| {
            r.attention_checks.iter().map(move |c| format!("{} after {} ({})", r.id, c.after, c.answer.name()))
        })
        .collect();
    println!(
        "  attention checks: {}; {}",
        if placed.is_empty() { "none".to_string() } else { placed.join(", ") },
        p.attention
            .end_after_failures
            .map_or("failures recorded only".to_string(), |n| format!("failed_checks after {n} failed"))
    );
    println!("  completion:");
    for line in p.completion.describe() {
        println!("    {line}");
    }
}

/// The first participants' conditions: round and model orders, and their steps.
fn print_conditions(p: &Protocol, participants: u32) {
    for i in 0..participants {
        let c = Condition::assign(p, i);
        let rounds: Vec<String> = c
            .round_order
            .iter()
            .map(|&r| {
                format!(
                    "{} [{}]",
                    p.rounds[r].id,
                    c.model_orders[r].iter().map(model_label).collect::<Vec<_>>().join(" ")
                )
            })
            .collect();
        println!("  participant {i:>3}: {} ({} steps)", rounds.join(", "), steps_of(p, &c));
    }
}
