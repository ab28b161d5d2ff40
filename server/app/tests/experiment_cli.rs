//! `attune experiment` in shards, as a lab runs a sweep as a job array: the shards put together by
//! `attune experiment merge` give the files one run of the whole sweep gives.

mod common;

use common::attune;
use std::path::Path;

fn run(args: &[&str], out: &Path) -> std::process::Output {
    attune()
        .args(["experiment", "--smoke", "--seeds", "3", "--threads", "2"])
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// Every file under `dir` but summary.md (which says how long the run took), by relative path.
fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let path = e.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let name = path.strip_prefix(dir).unwrap().display().to_string();
                if name != "summary.md" && name != "shard.json" {
                    out.push((name, std::fs::read(&path).unwrap()));
                }
            }
        }
    }
    out.sort();
    out
}

#[test]
fn shards_merged_give_the_files_of_one_run_and_a_missing_shard_is_refused() {
    let scratch = common::temp_dir("experiment", "shards");
    let dir = scratch.path();
    let whole = run(&[], &dir.join("whole"));
    assert!(whole.status.success(), "{}", String::from_utf8_lossy(&whole.stderr));
    for i in 1..=2 {
        let shard = run(&["--shard", &format!("{i}/2")], &dir.join(format!("shard{i}")));
        assert!(shard.status.success(), "{}", String::from_utf8_lossy(&shard.stderr));
        assert!(dir.join(format!("shard{i}/shard.json")).exists());
    }
    // given in either order
    let merged = attune()
        .args(["experiment", "merge", "--out"])
        .arg(dir.join("merged"))
        .arg(dir.join("shard2"))
        .arg(dir.join("shard1"))
        .output()
        .unwrap();
    assert!(merged.status.success(), "{}", String::from_utf8_lossy(&merged.stderr));
    let (a, b) = (files(&dir.join("whole")), files(&dir.join("merged")));
    let names: Vec<&str> = a.iter().map(|(n, _)| n.as_str()).collect();
    assert!(names.contains(&"results.csv") && names.contains(&"curves.csv"), "{names:?}");
    assert!(names.iter().any(|n| n.ends_with(".svg")) && names.iter().any(|n| n.starts_with("models")), "{names:?}");
    assert_eq!(a.len(), b.len(), "{names:?}");
    for ((name, x), (other, y)) in a.iter().zip(&b) {
        assert_eq!(name, other);
        assert!(x == y, "{name} differs between one run and the merged shards");
    }
    // one shard short: refused with one line and exit code 2, nothing written
    let short = attune()
        .args(["experiment", "merge", "--out"])
        .arg(dir.join("short"))
        .arg(dir.join("shard1"))
        .output()
        .unwrap();
    assert_eq!(short.status.code(), Some(2));
    let err = String::from_utf8_lossy(&short.stderr);
    assert!(err.contains("each of 1..=2 is needed once"), "{err}");
    assert!(!dir.join("short/results.csv").exists());
    let bad = run(&["--shard", "3/2"], &dir.join("bad"));
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("is not I/N"));
}

#[test]
fn the_warm_start_sweep_writes_its_csvs_and_plots_and_a_bundle_that_is_none_is_refused_in_one_line() {
    let scratch = common::temp_dir("experiment", "warm-start");
    let out = scratch.path().join("ws");
    let run =
        attune().args(["experiment", "warm-start", "--smoke", "--threads", "2", "--out"]).arg(&out).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let curves = std::fs::read_to_string(out.join("curves.csv")).unwrap();
    assert_eq!(curves.lines().next(), Some("rationality,env,feature,group,method,seed,k,mse,spearman"));
    let methods: std::collections::BTreeSet<&str> =
        curves.lines().skip(1).map(|l| l.split(',').nth(4).unwrap()).collect();
    assert_eq!(methods.into_iter().collect::<Vec<_>>(), ["population", "scratch", "warm"]);
    let kinds = std::fs::read_to_string(out.join("kinds.csv")).unwrap();
    for kind in ["pretrained", "meta", "outputs"] {
        assert!(kinds.contains(&format!(",{kind},")), "{kind}");
    }
    for name in ["mse-shared-perfect.svg", "spearman-variant-20.svg", "summary.md", "priors.csv"] {
        assert!(out.join(name).exists(), "{name}");
    }
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(summary.contains("Best kind of prior by the targets: `"), "{summary}");

    let not_a_bundle = scratch.path().join("answers.zip");
    std::fs::write(&not_a_bundle, "participant,round\n").unwrap();
    let refused = attune()
        .args(["experiment", "warm-start", "--bundle"])
        .arg(&not_a_bundle)
        .arg("--out")
        .arg(scratch.path().join("b"))
        .output()
        .unwrap();
    assert_eq!(refused.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("answers.zip") && stderr.contains("not a zip bundle"), "{stderr}");
}

#[test]
fn the_reward_round_simulation_writes_each_participants_behaviour_and_the_comparison() {
    let scratch = common::temp_dir("experiment", "reward-round");
    let out = scratch.path().join("rr");
    let run =
        attune().args(["experiment", "reward-round", "--smoke", "--threads", "2", "--out"]).arg(&out).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let csv = std::fs::read_to_string(out.join("behaviour.csv")).unwrap();
    assert_eq!(csv.lines().next(), Some("seed,participant,m_rew,heat,sharpness,basis,induced"));
    // 2 participants x 2 budgets x 2 bases x 2 contexts
    assert_eq!(csv.lines().count(), 17);
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(summary.contains("| M_REW | calibrated | base | difference [95% interval] | wins | sign test p |"));
    assert!(summary.contains("<!-- contexts: behaviour.csv -->"), "{summary}");
}
