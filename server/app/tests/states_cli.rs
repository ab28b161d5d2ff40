//! `attune states` as a user runs it: the binary, real files, exit codes.

use attune_sim::{Environment, StateSet};
use std::process::Command;

fn attune() -> Command {
    Command::new(env!("CARGO_BIN_EXE_attune"))
}

fn temp_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("attune-test-{name}-")).tempdir().expect("a scratch folder")
}

#[test]
fn writes_the_documented_columns_and_the_library_states() {
    let scratch = temp_dir("columns");
    let dir = scratch.path();
    let out = dir.join("utensil.csv");
    let run =
        attune().args(["states", "--env", "utensil", "--n", "40", "--seed", "3", "--out"]).arg(&out).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let mut want: Vec<String> = "ee_x,ee_y,ee_z,r00,r01,r02,r10,r11,r12,r20,r21,r22,laptop_x,laptop_y,laptop_z,stove_x,stove_y,stove_z,human_x,human_y,human_z,ctx_heat,ctx_sharpness,q1,q2,q3,q4,q5,q6,q7,ik_residual_m"
        .split(',')
        .map(String::from)
        .collect();
    for f in ["stove", "human", "point"] {
        want.push(format!("raw_{f}"));
        want.push(format!("norm_{f}"));
    }
    for f in ["stove", "human", "point"] {
        want.push(format!("gt_{f}"));
    }
    assert_eq!(header, want);
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 40);
    // The file holds exactly the library's states, bit for bit (shortest round-trip floats).
    let set = StateSet::sample(Environment::Utensil, 40, 3, 1, |_| {}).unwrap();
    for (row, s) in rows.iter().zip(&set.states) {
        assert_eq!(row.len(), want.len());
        let state: Vec<f32> = row[..23].iter().map(|&v| v as f32).collect();
        assert_eq!(state, s.state.to_array().to_vec());
        assert_eq!(&row[23..30], &s.joints.0[..]);
        assert_eq!(row[30], s.ik_residual_m);
        assert!(row[30] <= 1e-3);
        let gt = set.normalization.ground_truth(&s.state);
        assert_eq!(&row[37..40], &gt[..]);
        for k in [32, 34, 36] {
            assert!((0.0..=1.0).contains(&row[k]), "normalised column {k} = {}", row[k]);
        }
    }
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("utensil.csv.json")).unwrap()).unwrap();
    assert_eq!(manifest["seed"], 3);
    assert_eq!(manifest["environment"], "utensil");
    assert_eq!(manifest["scene"]["human"][1], -1.0);
}

#[test]
fn same_seed_gives_the_same_file() {
    let scratch = temp_dir("determinism");
    let dir = scratch.path();
    let run = |name: &str, threads: &str| {
        let out = dir.join(name);
        let st = attune()
            .args(["states", "--env", "block", "--n", "25", "--seed", "9", "--threads", threads, "--out"])
            .arg(&out)
            .status()
            .unwrap();
        assert!(st.success());
        std::fs::read(&out).unwrap()
    };
    assert_eq!(run("a.csv", "1"), run("b.csv", "2"));
}

#[test]
fn bad_arguments_get_one_line_and_exit_code_2() {
    let scratch = temp_dir("bad");
    let dir = scratch.path();
    let target = dir.join("x.csv");
    let t = target.to_str().unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["states", "--env", "kitchen", "--n", "5", "--seed", "1", "--out", t], "kitchen"),
        (vec!["states", "--env", "cup", "--n", "0", "--seed", "1", "--out", t], "--n"),
        (vec!["states", "--env", "cup", "--n", "five", "--seed", "1", "--out", t], "five"),
        (vec!["states", "--env", "cup", "--n", "5", "--out", t], "--seed"),
        (
            vec!["states", "--env", "cup", "--n", "5", "--seed", "1", "--out", "/nonexistent-dir/x.csv"],
            "nonexistent-dir",
        ),
        (vec!["states", "--env", "cup", "--n", "5", "--seed", "1", "--out", dir.to_str().unwrap()], "directory"),
        (vec!["states", "--env", "cup", "--n", "5", "--seed", "1", "--out", t, "--frobnicate"], "frobnicate"),
    ];
    for (args, mention) in cases {
        let out = attune().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(mention), "{args:?}: {err} should name {mention}");
        assert!(err.starts_with("error:"), "{err}");
    }
    assert!(!target.exists(), "no file is written for a failed command");
}

#[test]
fn study_check_validates_the_shipped_protocols_and_names_a_bad_key() {
    let studies = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies");
    let ok = attune().args(["study", "check"]).arg(&studies).output().unwrap();
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    let text = String::from_utf8_lossy(&ok.stdout);
    assert!(text.contains("hri26") && text.contains("demo"));
    assert!(text.contains("In which state is the distance to the person better respected?"));
    assert_eq!(text.matches("participant ").count(), 48, "12 participants for each of the four studies");
    // a reward round is described: what it reads, what it asks, where its behaviours are compared
    assert!(
        text.contains("reward round reward: utensil, 20 reward queries over human (round human), stove (round stove) and base point; compared with a reward over base features"),
        "{text}"
    );
    assert!(text.contains("behaviours compared at: heat 0.000 sharpness 1.000; heat 1.000 sharpness 0.000"), "{text}");

    let scratch = temp_dir("protocol");
    let dir = scratch.path();
    let bad = dir.join("bad.toml");
    let text = std::fs::read_to_string(studies.join("demo.toml")).unwrap().replace("queries = 10", "queries = 0");
    std::fs::write(&bad, text).unwrap();
    let out = attune().args(["study", "check"]).arg(&bad).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("bad.toml") && err.contains("rounds[0].queries") && err.contains("outside"), "{err}");

    // A paid study's settings are printed as they are to be entered on the recruiting platform.
    let paid = dir.join("paid.toml");
    let demo = std::fs::read_to_string(studies.join("demo.toml")).unwrap();
    let text = demo.replacen("seed = 7", "seed = 7\nmax_minutes = 45", 1).replacen(
        "queries = 10",
        "queries = 10\nattention_checks = [{ after = 4, answer = \"state2\" }]",
        1,
    ) + "\n[completion]\nredirect = \"https://app.prolific.com/submissions/complete?cc={code}\"\n\
           [completion.codes]\ncompleted = \"C1A2B3C4\"\nscreened_out = \"CSCREEN\"\ntimed_out = \"generated\"\n\
           [comprehension]\n[[comprehension.questions]]\nquestion = \"q\"\noptions = [\"a\", \"b\"]\nanswer = \"a\"\n\
           [attention]\nend_after_failures = 1\n";
    std::fs::write(&paid, &text).unwrap();
    let out = attune().args(["study", "check"]).arg(&paid).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let printed = String::from_utf8_lossy(&out.stdout);
    for line in [
        "time limit: 45 minutes",
        "redirect: https://app.prolific.com/submissions/complete?cc={code}",
        "auto redirect: after 5 s",
        "completed: C1A2B3C4",
        "declined: no code",
        "screened_out: CSCREEN",
        "timed_out: generated per participant",
        "comprehension quiz: 1 questions, 2 tries (then screened_out)",
        "attention checks: stove after 4 (state2); failed_checks after 1 failed",
    ] {
        assert!(printed.contains(line), "`{line}` in:\n{printed}");
    }
    // A generated code for those screened out is refused, naming the key.
    std::fs::write(&paid, text.replace("screened_out = \"CSCREEN\"", "screened_out = \"generated\"")).unwrap();
    let out = attune().args(["study", "check"]).arg(&paid).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("completion.codes.screened_out") && err.contains("fixed code"), "{err}");
}

#[test]
fn serve_refuses_a_bad_protocol_folder_with_one_line_naming_file_and_key() {
    let scratch = temp_dir("serve-bad");
    let dir = scratch.path();
    let studies = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies");
    let text = std::fs::read_to_string(studies.join("demo.toml"))
        .unwrap()
        .replace("context = \"heat\"", "context = \"humidity\"");
    std::fs::write(dir.join("demo.toml"), text).unwrap();
    let db = format!("sqlite://{}", dir.join("attune.db").display());
    let out = attune().args(["serve", "--addr", "127.0.0.1:0", "--db", &db, "--studies"]).arg(dir).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("demo.toml") && err.contains("rounds[0].context") && err.contains("humidity"), "{err}");
    let out = attune()
        .args(["serve", "--addr", "127.0.0.1:0", "--db", "mysql://nope", "--studies"])
        .arg(&studies)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(err.contains("unsupported database URL"), "{err}");
}
