//! `attune states`: a seeded state set of one environment as CSV, with a JSON manifest.

use anyhow::{Context, bail};
use attune_sim::{Environment, SampledState, Scene, StateSet};
use clap::Args;
use std::fmt::Write as _;
use std::path::PathBuf;

/// Arguments of `attune states`.
#[derive(Debug, Args)]
pub struct StatesArgs {
    /// Environment: block, cup or utensil.
    #[arg(long, value_parser = parse_env)]
    pub env: Environment,
    /// Number of states (at least 1).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub n: u64,
    /// Seed of the set; the same seed gives the same states bit for bit.
    #[arg(long)]
    pub seed: u64,
    /// Output CSV file; a manifest `<FILE>.json` is written beside it.
    #[arg(long)]
    pub out: PathBuf,
    /// Worker threads (default: every core); the result does not depend on it.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub threads: Option<u64>,
}

pub fn parse_env(s: &str) -> Result<Environment, String> {
    s.parse::<Environment>().map_err(|e| e.to_string())
}

/// The CSV header for an environment, in the documented column order.
pub fn header(env: Environment) -> Vec<String> {
    let mut cols: Vec<String> = ["ee_x", "ee_y", "ee_z", "r00", "r01", "r02", "r10", "r11", "r12", "r20", "r21", "r22"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    for obj in ["laptop", "stove", "human"] {
        for axis in ["x", "y", "z"] {
            cols.push(format!("{obj}_{axis}"));
        }
    }
    cols.extend(env.context_elements().map(|c| format!("ctx_{}", c.name())));
    cols.extend((1..=7).map(|i| format!("q{i}")));
    cols.push("ik_residual_m".into());
    for f in env.features() {
        cols.push(format!("raw_{}", f.name()));
        cols.push(format!("norm_{}", f.name()));
    }
    cols.extend(env.ground_truth().map(|g| format!("gt_{}", g.name())));
    cols
}

/// One CSV row. Floats are written in their shortest round-trip form, so reading a value back
/// gives the same bits.
pub fn row(set: &StateSet, s: &SampledState) -> Vec<String> {
    let mut out = Vec::new();
    let mut push = |v: String| out.push(v);
    for v in s.state.to_array() {
        push(v.to_string());
    }
    for q in s.joints.0 {
        push(q.to_string());
    }
    push(s.ik_residual_m.to_string());
    let norm = &set.normalization;
    let raw = norm.raw(&s.state);
    let normalized = norm.normalized(&s.state);
    for i in 0..3 {
        push(raw[i].to_string());
        push(normalized[i].to_string());
    }
    for g in norm.ground_truth(&s.state) {
        push(g.to_string());
    }
    out
}

/// The whole CSV document.
pub fn csv(set: &StateSet) -> Result<String, attune_report::RowError> {
    attune_report::csv_document(&header(set.env), set.states.iter().map(|s| row(set, s)))
}

/// The manifest: what produced the file, so that it can be reproduced and read.
pub fn manifest(set: &StateSet) -> serde_json::Value {
    let scene = Scene::TABLETOP;
    let ranges: serde_json::Map<String, serde_json::Value> = set
        .env
        .features()
        .iter()
        .zip(set.normalization.ranges)
        .map(|(f, r)| (f.name().to_string(), serde_json::json!({"min": r.min, "max": r.max})))
        .collect();
    serde_json::json!({
        "software": format!("attune {}", env!("CARGO_PKG_VERSION")),
        "environment": set.env.name(),
        "n": set.len(),
        "seed": set.seed,
        "rng": "ChaCha8, stream = state index",
        "columns": header(set.env),
        "normalization": ranges,
        "scene": {
            "table_top_z": attune_sim::TABLE_TOP_Z,
            "laptop": scene.laptop.to_array(),
            "stove": scene.stove.to_array(),
            "human": scene.human.to_array(),
        },
        "mean_targets_drawn": set.states.iter().map(|s| s.targets_drawn as f64).sum::<f64>() / set.len() as f64,
    })
}

pub fn run(args: StatesArgs) -> anyhow::Result<()> {
    if args.out.is_dir() {
        bail!("--out {} is a directory; give a file path", args.out.display());
    }
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty())
        && !parent.is_dir()
    {
        bail!("--out {}: folder {} does not exist", args.out.display(), parent.display());
    }
    let n = args.n as usize;
    let threads = args.threads.map(|t| t as usize).unwrap_or_else(super::default_threads);
    eprintln!("scene: {}", Scene::TABLETOP.describe());
    let bar = super::progress_bar(args.n, &format!("sampling {} states", args.env));
    let set = StateSet::sample(args.env, n, args.seed, threads, |done| bar.set_position(done as u64))
        .with_context(|| format!("sampling {} states of {}", n, args.env))?;
    bar.finish_and_clear();
    super::write_atomically(&args.out, csv(&set)?.as_bytes())?;
    let mut manifest_path = args.out.clone().into_os_string();
    manifest_path.push(".json");
    let manifest_path = PathBuf::from(manifest_path);
    let json = serde_json::to_string_pretty(&manifest(&set)).context("serialising the manifest")?;
    super::write_atomically(&manifest_path, json.as_bytes())?;
    let mut summary = String::new();
    for (f, r) in set.env.features().iter().zip(set.normalization.ranges) {
        let _ = write!(summary, " {}=[{:.3}, {:.3}]", f.name(), r.min, r.max);
    }
    eprintln!("wrote {} states of {} (seed {}) to {}; ranges:{}", n, args.env, args.seed, args.out.display(), summary);
    Ok(())
}
