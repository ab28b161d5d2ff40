//! The browser UI end to end: the real server on loopback with a fresh SQLite database, and
//! `node web/tests/e2e.mjs` driving headless Chromium through the demo study as a participant and
//! then through the researcher console (see that script for every check it makes).
//!
//! Needs /usr/bin/chromium, node and `web/tests/node_modules/playwright-core`; without them the
//! test fails and says what to install. Screenshots go to `target/ui-screenshots/`, or to
//! `docs/ui/` with `ATTUNE_UPDATE_SCREENSHOTS=1` (commit those).

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;

use common::serve_studies;

/// What is missing to run the browser test, as the commands that install it.
fn missing_tools(root: &Path) -> Vec<String> {
    let mut missing = Vec::new();
    if !Path::new("/usr/bin/chromium").exists() {
        missing.push("Chromium: `apt-get install -y chromium` (gives /usr/bin/chromium)".to_string());
    }
    if Command::new("node").arg("--version").output().map(|o| !o.status.success()).unwrap_or(true) {
        missing.push("Node.js 18 or later: `apt-get install -y nodejs npm`".to_string());
    }
    for package in ["playwright-core", "axe-core"] {
        if !root.join(format!("web/tests/node_modules/{package}/package.json")).exists() {
            missing.push(format!("{package}: `npm ci --prefix web/tests` (from the repository root)"));
        }
    }
    missing
}

#[test]
fn a_participant_completes_the_demo_study_in_chromium_and_the_console_shows_it() {
    let root = common::repo();
    let missing = missing_tools(&root);
    assert!(missing.is_empty(), "the browser test needs:\n  {}", missing.join("\n  "));

    let scratch = common::temp_dir("browser", "e2e");
    let dir = scratch.path();
    let db = format!("sqlite://{}", dir.join("attune.db").display());
    let researcher = common::researcher_token(&db);
    // The shipped protocols, the demo for desktops and tablets only (`desk`), on which a phone
    // must be turned away before consent, and a closed one.
    let studies = dir.join("studies");
    std::fs::create_dir_all(&studies).unwrap();
    for name in ["demo.toml", "hri26.toml"] {
        std::fs::copy(root.join("studies").join(name), studies.join(name)).unwrap();
    }
    let demo = std::fs::read_to_string(root.join("studies/demo.toml")).unwrap();
    let desk = demo.replacen("slug = \"demo\"", "slug = \"desk\"", 1).replacen(
        "devices = [\"desktop\", \"tablet\", \"phone\"]",
        "devices = [\"desktop\", \"tablet\"]",
        1,
    );
    assert_ne!(desk, demo);
    // A paid study's codes and the way back to the recruiter (whose site the script stands in for).
    let completion = "\n[completion]\nredirect = \"https://recruiter.example/complete?cc={code}&pid={external_id}\"\n\
                      auto_redirect_seconds = 2\n[completion.codes]\ncompleted = \"generated\"\n\
                      declined = \"CDECLINE\"\nscreened_out = \"CSCREEN\"\nwithdrawn = \"CWITHDRW\"\n";
    std::fs::write(studies.join("desk.toml"), format!("{desk}{completion}")).unwrap();
    // one closed to new participants (`shut`), whose join page must say so
    let shut = demo.replacen("slug = \"demo\"", "slug = \"shut\"\nopen = false", 1);
    std::fs::write(studies.join("shut.toml"), format!("{shut}{completion}")).unwrap();
    // and the demo as a paid study (`paid`), whose consent a participant declines
    let paid = demo.replacen("slug = \"demo\"", "slug = \"paid\"", 1);
    std::fs::write(studies.join("paid.toml"), format!("{paid}{completion}")).unwrap();
    // and with a comprehension quiz and two attention checks (`checked`), ended after two failed
    let checked = demo.replacen("slug = \"demo\"", "slug = \"checked\"", 1).replacen(
        "queries = 10",
        "queries = 10\nattention_checks = [{ after = 3, answer = \"equal\" }, { after = 6, answer = \"state1\" }]",
        1,
    );
    let checks = "\n[comprehension]\ntries = 2\n[[comprehension.questions]]\n\
                  question = \"What do you answer when both states respect the feature equally well?\"\n\
                  options = [\"State 1\", \"States are equal\", \"State 2\"]\nanswer = \"States are equal\"\n\
                  [[comprehension.questions]]\nquestion = \"Is there a right answer to a query?\"\n\
                  options = [\"Yes\", \"No: I answer by my own preference\"]\nanswer = \"No: I answer by my own preference\"\n\
                  [attention]\nend_after_failures = 2\n";
    let codes =
        completion.replacen("withdrawn = \"CWITHDRW\"", "withdrawn = \"CWITHDRW\"\nfailed_checks = \"CFAILED\"", 1);
    std::fs::write(studies.join("checked.toml"), format!("{checked}{checks}{codes}")).unwrap();
    // A one-minute study (`timed`), whose participant's minute runs out while the rest of the
    // test runs.
    let timed = demo.replacen("slug = \"demo\"", "slug = \"timed\"\nmax_minutes = 1", 1);
    let timed_codes =
        completion.replacen("withdrawn = \"CWITHDRW\"", "withdrawn = \"CWITHDRW\"\ntimed_out = \"CTIMEOUT\"", 1);
    std::fs::write(studies.join("timed.toml"), format!("{timed}{timed_codes}")).unwrap();
    // A crowd (`crowd`): the demo with two attention checks, walked by 200 simulated participants
    // before the browser opens its console: most finish, a tenth answer at random (and fail
    // checks), some stop mid-study; and two pilots.
    // Two hundred join within seconds, more than a study takes a minute by default.
    let crowd = checked.replacen("slug = \"checked\"", "slug = \"crowd\"\njoins_per_minute = 1000", 1);
    std::fs::write(studies.join("crowd.toml"), format!("{crowd}\n[attention]\nend_after_failures = 2\n")).unwrap();
    // The demo followed by a reward round (`rewarded`): 5 reward queries, two comparisons.
    let at = demo.find("[counterbalance]").unwrap();
    let rewarded = format!(
        "{}[[rounds]]\nkind = \"reward\"\nid = \"reward\"\nenvironment = \"utensil\"\nfeatures_from = [\"stove\"]\n\
         base_features = [\"human\", \"point\"]\nqueries = 5\n\
         inspection_contexts = [{{ heat = 0.0, sharpness = 1.0 }}, {{ heat = 1.0, sharpness = 0.0 }}]\n\n{}",
        &demo[..at],
        &demo[at..]
    )
    .replacen("slug = \"demo\"", "slug = \"rewarded\"", 1);
    std::fs::write(studies.join("rewarded.toml"), rewarded).unwrap();
    let server = serve_studies(&db, &studies, &[]);
    let simulated = Instant::now();
    for (n, seed, extra) in [
        ("170", "1", &["--inattentive", "0.1"][..]),
        ("30", "2", &["--max-answers", "4"][..]),
        ("2", "3", &["--pilot", "--researcher-token", researcher.as_str()][..]),
    ] {
        let out = common::attune()
            .args(["simulate", "--url", &server.url, "--study", "crowd", "--participants", n, "--seed", seed])
            .args(["--concurrency", "16"])
            .args(extra)
            .output()
            .unwrap();
        assert!(out.status.success(), "simulate {n}: {}", String::from_utf8_lossy(&out.stderr));
    }
    println!("202 simulated participants of `crowd` took {:.1} s", simulated.elapsed().as_secs_f64());

    let shots = if std::env::var_os("ATTUNE_UPDATE_SCREENSHOTS").is_some_and(|v| v == "1") {
        root.join("docs/ui")
    } else {
        root.join("target/ui-screenshots")
    };
    let started = Instant::now();
    let mut node = Command::new("node")
        .arg(root.join("web/tests/e2e.mjs"))
        .current_dir(&root)
        .env("ATTUNE_URL", &server.url)
        .env("ATTUNE_RESEARCHER_TOKEN", &researcher)
        .env("ATTUNE_SCREENSHOTS", &shots)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let drain =
        |r: Box<dyn std::io::Read + Send>| std::thread::spawn(move || std::io::read_to_string(r).unwrap_or_default());
    let stdout = drain(Box::new(node.stdout.take().unwrap()));
    let stderr = drain(Box::new(node.stderr.take().unwrap()));
    // The script time-boxes each wait; this bounds the whole run in case Chromium hangs.
    let limit = Duration::from_secs(600);
    let status = loop {
        if let Some(status) = node.try_wait().unwrap() {
            break Some(status);
        }
        if started.elapsed() > limit {
            let _ = node.kill();
            let _ = node.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let (stdout, stderr) = (stdout.join().unwrap(), stderr.join().unwrap());
    println!("{stdout}");
    eprintln!("{stderr}");
    println!("e2e.mjs took {:.1} s; screenshots in {}", started.elapsed().as_secs_f64(), shots.display());
    let status = status.unwrap_or_else(|| panic!("the browser test ran past {} s and was stopped", limit.as_secs()));
    assert!(status.success(), "the browser test failed:\n{stderr}\n(its log is above)");
    // The server goes before its scratch folder does.
    drop(server);
    drop(scratch);
}
