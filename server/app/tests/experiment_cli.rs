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
