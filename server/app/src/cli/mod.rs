//! The subcommands; each module parses its arguments with clap and runs with plain values.

pub mod analyze;
pub mod bench;
pub mod bench_calibrated;
pub mod bench_choice;
pub mod bench_console;
pub mod bench_launch;
pub mod bench_playback;
pub mod bench_prior;
pub mod bench_reward;
pub mod bench_stream;
pub mod experiment;
pub mod key;
pub mod migrate;
pub mod participant;
pub mod render;
pub mod report;
pub mod representation;
pub mod researcher;
pub mod reward_round;
pub mod robustness;
pub mod selection;
pub mod serve;
pub mod simulate;
pub mod states;
pub mod study;
pub mod warm_start;
pub mod warm_start_bundle;

use indicatif::{ProgressBar, ProgressStyle};

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress_bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    let style = ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({per_sec}, eta {eta})")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    bar.set_style(style);
    bar.set_message(what.to_string());
    bar
}

/// The number of threads to use when the user did not say: every core.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// Writes a file atomically: to a temporary sibling first, then renamed over the target, so a
/// crash or an error never leaves a half-written file under the requested name.
pub fn write_atomically(path: &std::path::Path, bytes: &[u8]) -> anyhow::Result<()> {
    use anyhow::Context;
    let parent = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
    let name = path.file_name().with_context(|| format!("{} is not a file path", path.display()))?;
    let tmp = parent.join(format!(".{}.partial", name.to_string_lossy()));
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot move {} to {}", tmp.display(), path.display()))?;
    Ok(())
}
