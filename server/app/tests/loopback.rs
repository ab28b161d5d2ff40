//! The real server on loopback, driven by `attune simulate` exactly as browsers would, on SQLite
//! and on PostgreSQL; and a crash test: SIGKILL while participants answer, restart, nothing
//! acknowledged is lost or doubled, and unfinished training jobs complete.

use attune_store::Store;
use attune_store::testing::TestPostgres;
use std::collections::HashSet;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::Stdio;

mod common;

use common::{Server, attune};

fn studies() -> PathBuf {
    common::repo().join("studies")
}

fn temp_dir(name: &str) -> tempfile::TempDir {
    common::temp_dir("loopback", name)
}

fn serve(db: &str) -> Server {
    common::serve(db, &[])
}

fn simulate(url: &str, study: &str, participants: u32, extra: &[&str]) -> std::process::Output {
    attune()
        .args(["simulate", "--url", url, "--study", study, "--participants", &participants.to_string()])
        .args(extra)
        .output()
        .unwrap()
}

async fn check_hri26_end_to_end(db: &str) {
    let researcher = common::researcher_token(db);
    let server = serve(db);
    let out = simulate(&server.url, "hri26", 2, &["--seed", "3"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary = String::from_utf8_lossy(&out.stdout);
    assert!(summary.contains("participants 2 (finished 2), answers 500"), "{summary}");
    // The bundle holds every answer of every participant with its response times.
    let client = reqwest::Client::new();
    let bundle = client
        .get(format!("{}/api/researcher/studies/hri26/export/bundle.zip", server.url))
        .bearer_auth(&researcher)
        .send()
        .await
        .unwrap();
    assert_eq!(bundle.status(), 200);
    let bytes = bundle.bytes().await.unwrap();
    let scratch = temp_dir("bundle");
    let bundle_path = scratch.path().join("bundle.zip");
    std::fs::write(&bundle_path, &bytes).unwrap();
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes.to_vec())).unwrap();
    let mut read = |name: &str| {
        let mut f = zip.by_name(name).unwrap();
        let mut s = String::new();
        std::io::Read::read_to_string(&mut f, &mut s).unwrap();
        s
    };
    let answers = read("answers.csv");
    let rows: Vec<&str> = answers.lines().skip(1).collect();
    assert_eq!(rows.len(), 500);
    for r in &rows {
        let f: Vec<&str> = r.split(',').collect();
        assert!(f[7].parse::<i64>().unwrap() >= 0 && f[8].parse::<i64>().unwrap() > 0, "response times in {r}");
        assert_eq!((f[3], f[5]), (f[4], "false"), "hri26 asks no repeats: each position asks its own pair");
    }
    assert!(rows.iter().any(|r| r.starts_with("0,")) && rows.iter().any(|r| r.starts_with("1,")));
    let manifest: serde_json::Value = serde_json::from_str(&read("manifest.json")).unwrap();
    assert_eq!(manifest["answers"], 500);
    assert_eq!(manifest["seed"], 2026);
    assert!(manifest["dictionary"]["answers.csv"].is_array());
    assert!(read("protocol.toml").contains("slug = \"hri26\""));
    assert_eq!(read("models.jsonl").lines().count(), 16);
    assert_eq!(read("models.csv").lines().count(), 1 + 16);
    assert_eq!(read("jobs.csv").lines().count(), 1 + 16);
    assert!(read("steps.csv").contains("questionnaire:stove:nasa_tlx"));
    // every query's two states, so that the study stands without attune: 250 queries, 2 states
    let pairs = read("pairs.csv");
    let mut lines = pairs.lines();
    assert!(lines.next().unwrap().starts_with("round,query_index,state,environment,ee_x,ee_y,ee_z,r00"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2 * 250);
    assert!(rows.iter().all(|r| r.len() == 4 + 23 + 7), "round, index, state, environment, 23 values, 7 joints");
    let stove0: Vec<&Vec<&str>> = rows.iter().filter(|r| r[0] == "stove" && r[1] == "0").collect();
    assert_eq!((stove0.len(), stove0[0][2], stove0[1][2], stove0[0][3]), (2, "1", "2", "utensil"));
    assert_ne!(stove0[0][4..], stove0[1][4..], "the two states of a query differ");
    // Appendix D: the two Utensil rounds ask about the same pairs, heat and sharpness both varying
    let of =
        |round: &str| -> Vec<Vec<&str>> { rows.iter().filter(|r| r[0] == round).map(|r| r[1..].to_vec()).collect() };
    assert_eq!(of("human"), of("stove"), "the human and stove rounds share their state pairs");
    let contexts =
        |column: usize| -> std::collections::BTreeSet<&str> { of("stove").iter().map(|r| r[column - 1]).collect() };
    let (heat, sharpness) = (contexts(4 + 21), contexts(4 + 22));
    assert_eq!((heat.len(), sharpness.len()), (8, 4), "{heat:?} {sharpness:?}");
    assert!(manifest["dictionary"]["pairs.csv"].as_array().unwrap().len() == 34);
    // the analysis: both participants' SUS, NASA-TLX, Likert ratings of every model and ranks
    let analysis: serde_json::Value = client
        .get(format!("{}/api/researcher/studies/hri26/analysis", server.url))
        .bearer_auth(&researcher)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let stove = analysis["rounds"].as_array().unwrap().iter().find(|r| r["round"] == "stove").unwrap();
    assert_eq!(stove["sus"]["summary"]["n"], 2, "{stove}");
    let sus = stove["sus"]["summary"]["mean"].as_f64().unwrap();
    assert!((0.0..=100.0).contains(&sus));
    assert_eq!(stove["nasa_tlx_raw"]["summary"]["n"], 2);
    assert_eq!(stove["nasa_tlx_subscales"]["Mental demand"]["n"], 2, "{stove}");
    assert_eq!(stove["nasa_tlx_subscales"].as_object().unwrap().len(), 6);
    assert_eq!(analysis["sus_averaged"]["n"], 2, "each participant's SUS over the two test rounds");
    assert_eq!(analysis["nasa_tlx_mean"]["raw"]["n"], 2, "each participant's NASA-TLX over the two test rounds");
    // both answered every round: a time per round from their answers (the bundle's must agree, below)
    for r in analysis["time_per_round"].as_array().unwrap() {
        assert!(r["n"] == 2 && r["mean_minutes"].as_f64().is_some_and(|m| m > 0.0), "{r}");
    }
    assert!(analysis["ranking_friedman"]["df"] == 3.0, "{}", analysis["ranking_friedman"]);
    assert_eq!(stove["models"], serde_json::json!(["base", "trained_25", "trained_50", "trained_100"]));
    for item in stove["likert"].as_array().unwrap() {
        assert_eq!(item["by_model"]["trained_100"]["n"], 2, "{item}");
        let anova = &item["anova"];
        assert!(anova.is_null() || anova["df_conditions"] == 3.0, "{anova}");
    }
    assert_eq!(stove["ranking"]["base"]["n"], 2);
    // the bundle alone gives the same analysis, where no server runs
    let offline = attune().arg("analyze").arg(&bundle_path).output().unwrap();
    assert!(offline.status.success(), "{}", String::from_utf8_lossy(&offline.stderr));
    let offline: serde_json::Value = serde_json::from_slice(&offline.stdout).unwrap();
    assert_eq!(offline, analysis, "attune analyze BUNDLE.zip = GET .../analysis");
    // Figure 6: the experimental rounds only, drawn the same from the bundle as by the server
    let figure = scratch.path().join("figure-6.svg");
    let drawn = attune().arg("analyze").arg(&bundle_path).arg("--figure").arg(&figure).output().unwrap();
    assert!(drawn.status.success(), "{}", String::from_utf8_lossy(&drawn.stderr));
    let offline_svg = std::fs::read_to_string(&figure).unwrap();
    let served = client
        .get(format!("{}/api/researcher/studies/hri26/plots/figure-6.svg", server.url))
        .bearer_auth(&researcher)
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert_eq!(offline_svg, served);
    for label in [">\nhuman\n<", ">\nstove\n<", "0 (base)", ">\n100\n<", "2 participants"] {
        assert!(served.contains(label), "figure 6 shows {label}");
    }
    assert!(!served.contains("familiarization"), "the familiarization round is not an experimental round");
    let not_a_bundle = attune().arg("analyze").arg(studies().join("demo.toml")).output().unwrap();
    assert_eq!(not_a_bundle.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&not_a_bundle.stderr).contains("not a zip bundle"));
    // without the token: refused
    let refused =
        client.get(format!("{}/api/researcher/studies/hri26/export/bundle.zip", server.url)).send().await.unwrap();
    assert_eq!(refused.status(), 401);
    drop(server);
    let store = Store::open(db).await.unwrap();
    let study =
        store.ensure_study("hri26", "", 0, &std::fs::read_to_string(studies().join("hri26.toml")).unwrap()).await;
    let study = study.unwrap();
    let people = store.participants(study).await.unwrap();
    assert_eq!(people.len(), 2);
    for p in &people {
        assert!(p.finished_ms.is_some());
        let answers = store.answers(p.id).await.unwrap();
        assert_eq!(answers.len(), 250, "50 + 100 + 100 answers");
        assert!(answers.iter().all(|a| a.client_ms.is_some() && a.server_ms >= 0));
        let jobs = store.jobs(p.id).await.unwrap();
        assert_eq!(jobs.len(), 8, "models after 25, 50; 25, 50, 100; 25, 50, 100");
        assert!(jobs.iter().all(|j| j.status == attune_store::JobStatus::Done), "{jobs:?}");
        for (round, n) in [("familiarization", 50), ("human", 100), ("stove", 25)] {
            let cf = store.model(p.id, &round.parse().unwrap(), n).await.unwrap().expect("model stored");
            assert_eq!(cf.provenance.pairs.len(), n as usize);
        }
        let steps = store.completed_steps(p.id).await.unwrap();
        assert!(steps.iter().any(|(k, _)| k.to_string() == "questionnaire:human:sus"));
        assert!(steps.iter().any(|(k, _)| k.to_string() == "ranking:stove"));
    }
}

/// Random answerers among attentive ones: the flag finds them, the exports and the analysis
/// carry it, and the analysis without them leaves them out (online and from the bundle alike).
#[tokio::test(flavor = "multi_thread")]
async fn random_answerers_are_flagged_and_can_be_left_out_of_the_analysis() {
    let dir = temp_dir("quality");
    let db = format!("sqlite://{}", dir.path().join("q.db").display());
    let researcher = common::researcher_token(&db);
    let server = serve(&db);
    let extra = ["--inattentive", "0.5", "--rationality", "20", "--researcher-token", &researcher, "--seed", "4"];
    let out = simulate(&server.url, "hri26", 4, &extra);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary = String::from_utf8_lossy(&out.stdout);
    assert!(
        summary.contains("answer quality: flagged 2 of 2 random answerers (100%), 0 of 2 others (0%)"),
        "{summary}"
    );
    let client = reqwest::Client::new();
    let get = |path: String| {
        let (client, researcher, url) = (client.clone(), researcher.clone(), server.url.clone());
        async move {
            let r = client.get(format!("{url}{path}")).bearer_auth(&researcher).send().await.unwrap();
            assert_eq!(r.status(), 200, "{path}");
            r.bytes().await.unwrap()
        }
    };
    let people: serde_json::Value =
        serde_json::from_slice(&get("/api/researcher/studies/hri26/participants".into()).await).unwrap();
    let mut flagged = Vec::new();
    for p in people["participants"].as_array().unwrap() {
        let random = p["external_id"].as_str().unwrap().ends_with("-inattentive");
        let q = &p["quality"];
        assert_eq!(q["flagged"], random, "{p}");
        assert_eq!(q["rounds"].as_array().unwrap().len(), 3);
        if random {
            flagged.push(p["number"].as_i64().unwrap());
            assert!(q["reasons"][0].as_str().unwrap().starts_with("later answers follow their own model"), "{q}");
        }
    }
    flagged.sort_unstable();
    let all: serde_json::Value =
        serde_json::from_slice(&get("/api/researcher/studies/hri26/analysis".into()).await).unwrap();
    let without: serde_json::Value =
        serde_json::from_slice(&get("/api/researcher/studies/hri26/analysis?without_flagged=true".into()).await)
            .unwrap();
    assert_eq!(all["flagged"], serde_json::json!(flagged));
    assert_eq!((all["participants"].as_i64(), all["left_out"].as_array().map(Vec::len)), (Some(4), Some(0)));
    assert_eq!(without["left_out"], serde_json::json!(flagged));
    assert_eq!(without["participants"], 2);
    assert_eq!(without["sus_averaged"]["n"], 2, "only the two attentive participants' SUS");
    // the bundle: the flag and its reasons per participant, the signs per round
    let bytes = get("/api/researcher/studies/hri26/export/bundle.zip".into()).await;
    let bundle_path = dir.path().join("bundle.zip");
    std::fs::write(&bundle_path, &bytes).unwrap();
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes.to_vec())).unwrap();
    let mut read = |name: &str| {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut zip.by_name(name).unwrap(), &mut s).unwrap();
        s
    };
    let participants = read("participants.csv");
    let header: Vec<&str> = participants.lines().next().unwrap().split(',').collect();
    assert!(header.windows(2).any(|w| w == ["flagged", "flag_reasons"]), "{header:?}");
    assert_eq!(participants.lines().filter(|l| l.contains(",true,")).count(), 2, "{participants}");
    let quality = read("quality.csv");
    assert!(quality.starts_with("participant,round,repeats,repeats_agreed,held_out,held_out_agreed,answers,fast\n"));
    assert_eq!(quality.lines().count(), 1 + 4 * 3);
    for line in quality.lines().skip(1) {
        let f: Vec<usize> = line.split(',').skip(2).map(|v| v.parse().unwrap()).collect();
        assert_eq!(f[0], 0, "no repeats in hri26");
        assert!(f[3] <= f[2] && f[5] <= f[4] && f[2] > 0, "{line}");
    }
    for (args, expected) in [(vec![], &all), (vec!["--without-flagged"], &without)] {
        let offline = attune().arg("analyze").arg(&bundle_path).args(&args).output().unwrap();
        assert!(offline.status.success(), "{}", String::from_utf8_lossy(&offline.stderr));
        let offline: serde_json::Value = serde_json::from_slice(&offline.stdout).unwrap();
        assert_eq!(&offline, expected, "attune analyze {args:?} = GET .../analysis");
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_simulated_participant_completes_hri26_on_sqlite() {
    let scratch = temp_dir("sqlite");
    let dir = scratch.path();
    check_hri26_end_to_end(&format!("sqlite://{}", dir.join("attune.db").display())).await;
}

#[tokio::test(flavor = "multi_thread")]
async fn a_simulated_participant_completes_hri26_on_postgresql() {
    let pg = TestPostgres::get();
    check_hri26_end_to_end(&pg.fresh_database("loopback").await).await;
}

#[tokio::test(flavor = "multi_thread")]
async fn acknowledged_answers_survive_sigkill_and_jobs_finish_after_restart() {
    let scratch = temp_dir("crash");
    let dir = scratch.path();
    let db = format!("sqlite://{}", dir.join("attune.db").display());
    let server = serve(&db);
    // 12 participants answering as fast as they can; the server dies under them. The simulator
    // writes a line for each acknowledgement as it gets it; the test reads them as they come.
    let mut sim = attune()
        .args(["simulate", "--url", &server.url, "--study", "demo", "--participants", "12", "--ack-log", "/dev/stdout"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(sim.stdout.take().unwrap()).lines();
    let mut log: Vec<String> = Vec::new();
    // Enough answers acknowledged, one participant's whole round among them, so that training
    // jobs are queued or running at the kill.
    let round_closed = |l: &str| l.ends_with(" 9 state1") || l.ends_with(" 9 state2") || l.ends_with(" 9 equal");
    while !(log.len() >= 40 && log.iter().any(|l| round_closed(l))) {
        let line = lines.next().expect("the simulation stopped before the kill").unwrap();
        log.push(line);
    }
    drop(server); // SIGKILL
    log.extend(lines.map_while(Result::ok)); // what was acknowledged before the simulator noticed
    let _ = sim.wait();
    let acked: Vec<(String, String, String, i64, String)> = log
        .iter()
        .filter(|l| l.starts_with("sim-")) // acknowledgements, not the closing summary
        .map(|l| {
            let f: Vec<&str> = l.split(' ').collect();
            (f[0].to_string(), f[1].to_string(), f[2].to_string(), f[3].parse().unwrap(), f[4].to_string())
        })
        .collect();
    let joined: HashSet<String> =
        acked.iter().filter(|(_, _, r, ..)| r == "(join)").map(|(_, t, ..)| t.clone()).collect();
    let acked: Vec<_> = acked.into_iter().filter(|(_, _, r, ..)| r != "(join)").collect();
    assert!(acked.len() >= 40);

    // Restart on the same file: every acknowledged answer is there, exactly once.
    let server = serve(&db);
    let store = Store::open(&db).await.unwrap();
    let study = store
        .ensure_study("demo", "", 0, &std::fs::read_to_string(studies().join("demo.toml")).unwrap())
        .await
        .unwrap();
    let mut stored = Vec::new();
    for p in store.participants(study).await.unwrap() {
        for a in store.answers(p.id).await.unwrap() {
            stored.push((
                p.external_id.clone().unwrap_or_default(),
                a.round.to_string(),
                a.query_index,
                a.answer.name().to_string(),
            ));
        }
    }
    let distinct: HashSet<_> = stored.iter().cloned().collect();
    assert_eq!(distinct.len(), stored.len(), "no answer stored twice");
    for (who, _, round, index, answer) in &acked {
        assert!(
            distinct.contains(&(who.clone(), round.clone(), *index, answer.clone())),
            "acknowledged {who} {round} {index} {answer} is missing"
        );
    }

    // Jobs queued or running at the kill complete after the restart: every participant waits on
    // the server until its step is no longer the break (the step request long-polls it).
    let client = reqwest::Client::new();
    let finished_round = acked.iter().filter(|(.., index, _)| *index == 9).count();
    assert!(finished_round > 0, "a participant finished a round before the kill");
    for token in &joined {
        let mut kind = String::from("break");
        for _ in 0..10 {
            let v: serde_json::Value = client
                .get(format!("{}/api/session/step?wait_ms=20000", server.url))
                .bearer_auth(token)
                .send()
                .await
                .unwrap()
                .json()
                .await
                .unwrap();
            kind = v["step"]["kind"].as_str().unwrap().to_string();
            if kind != "break" {
                break;
            }
        }
        assert_ne!(kind, "break", "the models were never trained after the restart");
    }
    for p in store.participants(study).await.unwrap() {
        if store.answers(p.id).await.unwrap().len() == 10 {
            let jobs = store.jobs(p.id).await.unwrap();
            assert!(jobs.len() == 2 && jobs.iter().all(|j| j.status == attune_store::JobStatus::Done), "{jobs:?}");
        }
    }
}

/// Three `attune serve` processes on one PostgreSQL database, participants spread over two of
/// them, the third restarted (SIGTERM, start again) while they train: every job is trained
/// exactly once (no process takes a live one's job), every answer is stored once, everyone
/// finishes. A fourth process that cannot bind its port leaves the jobs alone.
#[tokio::test(flavor = "multi_thread")]
async fn three_servers_on_one_postgresql_share_the_work_and_train_each_job_once() {
    let pg = TestPostgres::get();
    let db = pg.fresh_database("three").await;
    // Each job's story in the servers' logs, for a failure to tell.
    let serve = |db: &str| common::serve(db, &[("RUST_LOG", "info,attune_service::trainer=debug")]);
    let a = serve(&db);
    let b = serve(&db);
    let mut c = serve(&db);
    let run = |url: &str, seed: &str| {
        attune()
            .args(["simulate", "--url", url, "--study", "demo", "--participants", "6", "--seed", seed])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let on_a = run(&a.url, "11");
    let on_b = run(&b.url, "12");
    // While they answer, the third process (training its share of the jobs) is restarted, and
    // a fourth that cannot bind its port comes and goes.
    let mut restarts = 0;
    let mut stopped_logs = Vec::new();
    let store = Store::open(&db).await.unwrap();
    let started = std::time::Instant::now();
    while restarts < 3 && started.elapsed() < std::time::Duration::from_secs(120) {
        let pid = c.child.id().to_string();
        assert!(std::process::Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
        let status = c.child.wait().unwrap();
        assert!(status.success(), "a drained stop exits 0: {status:?}");
        let taken = attune()
            .args(["serve", "--addr", a.url.trim_start_matches("http://"), "--render-backends", "none", "--db", &db])
            .output()
            .unwrap();
        assert!(!taken.status.success(), "the fourth cannot bind");
        stopped_logs.push(format!("c, stopped {restarts}:\n{}", c.warnings()));
        c = serve(&db);
        restarts += 1;
    }
    for (name, sim) in [("a", on_a), ("b", on_b)] {
        let out = sim.wait_with_output().unwrap();
        assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
        let summary = String::from_utf8_lossy(&out.stdout);
        assert!(summary.contains("participants 6 (finished 6), answers 60"), "{name}: {summary}");
    }
    let study = store
        .ensure_study("demo", "", 0, &std::fs::read_to_string(studies().join("demo.toml")).unwrap())
        .await
        .unwrap();
    let participants = store.participants(study).await.unwrap();
    assert_eq!(participants.len(), 12);
    let mut jobs = Vec::new();
    for p in &participants {
        assert!(p.finished_ms.is_some(), "participant {} finished", p.number);
        let answers = store.answers(p.id).await.unwrap();
        let distinct: HashSet<_> = answers.iter().map(|x| (x.round.clone(), x.query_index)).collect();
        assert_eq!((answers.len(), distinct.len()), (10, 10), "participant {}: each answer once", p.number);
        jobs.extend(store.jobs(p.id).await.unwrap());
        assert_eq!(store.models(p.id).await.unwrap().len(), 2, "participant {}: a model per job", p.number);
    }
    assert_eq!(jobs.len(), 24);
    let logs = || {
        let live = [("a", &a), ("b", &b), ("c", &c)].map(|(name, s)| format!("{name}:\n{}", s.warnings()));
        format!("{}\n{}", stopped_logs.join("\n"), live.join("\n"))
    };
    assert!(
        jobs.iter().all(|j| j.status == attune_store::JobStatus::Done && j.attempts == 1),
        "every job trained once, none by two processes: {jobs:?}\nthe servers' warnings:\n{}",
        logs()
    );
    let trainers: HashSet<String> = jobs.iter().filter_map(|j| j.claimed_by.clone()).collect();
    let processes: HashSet<&str> = trainers.iter().filter_map(|t| t.split('-').next()).collect();
    assert!(processes.len() >= 2, "the jobs were shared among the processes: {processes:?}");
}

/// `attune simulate --pilot` walks pilot sessions: they finish the study, the balance and the
/// export know nothing of them, and they are erased in one action.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn simulated_pilots_finish_the_study_and_count_towards_nothing() {
    let scratch = temp_dir("pilots");
    let db = format!("sqlite://{}", scratch.path().join("attune.db").display());
    let researcher = common::researcher_token(&db);
    let server = serve(&db);
    let out = simulate(&server.url, "demo", 2, &["--pilot", "--researcher-token", &researcher]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary = String::from_utf8_lossy(&out.stdout);
    assert!(summary.contains("participants 2 (finished 2)"), "{summary}");
    let out = simulate(&server.url, "demo", 1, &["--pilot"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--pilot needs --researcher-token"), "{err}");
    let client = reqwest::Client::new();
    let get = |path: &str| client.get(format!("{}{path}", server.url)).bearer_auth(&researcher).send();
    let list: serde_json::Value = get("/api/researcher/studies/demo/participants").await.unwrap().json().await.unwrap();
    let rows = list["participants"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    assert!(rows.iter().all(|p| p["pilot"] == true && p["outcome"] == "completed"), "{list}");
    let balance: serde_json::Value = get("/api/researcher/studies/demo/balance").await.unwrap().json().await.unwrap();
    assert!(balance["conditions"].as_array().unwrap().is_empty(), "no condition is held by a pilot: {balance}");
    let csv = get("/api/researcher/studies/demo/export/answers.csv").await.unwrap().text().await.unwrap();
    assert_eq!(csv.lines().count(), 1, "no pilot's answers in the export: {csv}");
    let erased: serde_json::Value = client
        .delete(format!("{}/api/researcher/studies/demo/pilots", server.url))
        .bearer_auth(&researcher)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(erased["erased"], 2, "{erased}");
}
