//! Running the server as a lab does: stopping it with SIGTERM while participants have streams
//! open, a second process that cannot bind its port, and researcher tokens for a mistyped
//! database.

use std::time::{Duration, Instant};

mod common;

use common::attune;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_ends_open_streams_with_a_reconnect_hint_and_exits_0() {
    let scratch = common::temp_dir("operations", "sigterm");
    let db = format!("sqlite://{}", scratch.path().join("a.db").display());
    let mut server = common::serve(&db, &[("ATTUNE_RENDER_BACKENDS", "none")]);
    let client = reqwest::Client::new();
    let joined = common::join_demo(&server.url, serde_json::json!({})).await;
    let token = joined.token.as_str();
    // a participant's event stream, open, with its first step already sent
    let mut events = client.get(format!("{}/api/session/events", server.url)).bearer_auth(token).send().await.unwrap();
    let first = events.chunk().await.unwrap().expect("a first event");
    assert!(String::from_utf8_lossy(&first).contains("event: step"), "{first:?}");
    let pid = server.child.id().to_string();
    let sent = Instant::now();
    assert!(std::process::Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    let rest = tokio::time::timeout(Duration::from_secs(5), async {
        let mut all = String::new();
        while let Ok(Some(chunk)) = events.chunk().await {
            all.push_str(&String::from_utf8_lossy(&chunk));
        }
        all
    })
    .await
    .expect("the event stream ends once the server stops");
    assert!(rest.contains("event: closing") && rest.contains("retry: 1000"), "a reconnect hint: {rest:?}");
    let status = loop {
        if let Some(status) = server.child.try_wait().unwrap() {
            break status;
        }
        assert!(sent.elapsed() < Duration::from_secs(10), "the server stops within 10 s of SIGTERM");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert!(status.success(), "a clean stop exits 0: {status:?}");
}

#[test]
fn a_server_that_cannot_bind_its_port_leaves_the_database_alone() {
    let scratch = common::temp_dir("operations", "bind");
    let first = format!("sqlite://{}", scratch.path().join("first.db").display());
    let server = common::serve(&first, &[("ATTUNE_RENDER_BACKENDS", "none")]);
    let addr = server.url.trim_start_matches("http://");
    let second = scratch.path().join("second.db");
    let out = attune()
        .args(["serve", "--addr", addr, "--render-backends", "none", "--studies"])
        .arg(common::repo().join("studies"))
        .arg("--db")
        .arg(format!("sqlite://{}", second.display()))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("cannot listen on"), "{stderr}");
    assert!(!second.exists(), "the database was not opened: {}", second.display());
}

#[test]
fn a_researcher_token_for_a_database_that_does_not_exist_is_refused_unless_created() {
    let scratch = common::temp_dir("operations", "token");
    let missing = format!("sqlite://{}", scratch.path().join("typo.db").display());
    let out = attune().args(["researcher-token", "--db", &missing]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("does not exist") && stderr.contains("--create-db"), "{stderr}");
    assert!(out.stdout.is_empty(), "no token printed");
    assert!(!scratch.path().join("typo.db").exists());
    let out = attune().args(["researcher-token", "--db", &missing, "--create-db"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim().len(), 64, "one token, printed once");
    // the old spelling, which read as the `create` subcommand, still works and says so
    let other = format!("sqlite://{}", scratch.path().join("other.db").display());
    let out = attune().args(["researcher-token", "--db", &other, "--create"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim().len(), 64);
    let note = String::from_utf8_lossy(&out.stderr);
    assert!(note.contains("`--create` is now `--create-db`"), "{note}");
}

#[test]
fn researcher_tokens_are_created_for_one_study_listed_and_revoked() {
    let scratch = common::temp_dir("operations", "token-cli");
    let db = format!("sqlite://{}", scratch.path().join("a.db").display());
    // a server registers the shipped studies in the database
    drop(common::serve(&db, &[("ATTUNE_RENDER_BACKENDS", "none")]));
    let run = |args: &[&str]| attune().arg("researcher-token").args(args).args(["--db", &db]).output().unwrap();
    let out = run(&["issue", "--study", "demo", "--expires", "30d", "--label", "assistant"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let token = String::from_utf8_lossy(&out.stdout).trim().to_string();
    assert_eq!(token.len(), 64);
    // the subcommand's old name, `create`, still issues one and names the new one
    let out = run(&["create", "--label", "old-spelling"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim().len(), 64);
    let note = String::from_utf8_lossy(&out.stderr);
    assert!(note.contains("`researcher-token create` is now `researcher-token issue`"), "{note}");
    let out = run(&["issue", "--study", "nope"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("no study `nope`"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = run(&["issue", "--expires", "soon"]);
    assert_eq!(out.status.code(), Some(2), "a bad duration is a usage error");
    let listed = String::from_utf8_lossy(&run(&["list"]).stdout).to_string();
    let line = listed.lines().find(|l| l.contains("assistant")).unwrap_or_else(|| panic!("{listed}"));
    assert!(line.contains("demo") && line.ends_with("active") && !listed.contains(&token), "{listed}");
    let id = line.split_whitespace().next().unwrap().to_string();
    assert!(run(&["revoke", &id]).status.success());
    let listed = String::from_utf8_lossy(&run(&["list"]).stdout).to_string();
    assert!(listed.lines().any(|l| l.contains("assistant") && l.ends_with("revoked")), "{listed}");
    assert_eq!(run(&["revoke", &id]).status.code(), Some(2), "revoking twice says so");
}

#[test]
fn a_researcher_token_has_the_role_it_was_made_with() {
    let scratch = common::temp_dir("operations", "token-roles");
    let db = format!("sqlite://{}", scratch.path().join("a.db").display());
    drop(common::serve(&db, &[("ATTUNE_RENDER_BACKENDS", "none")]));
    let run = |args: &[&str]| attune().arg("researcher-token").args(args).args(["--db", &db]).output().unwrap();
    for (label, extra) in [
        ("watcher", &["--role", "viewer"][..]),
        ("statistician", &["--role", "analyst"][..]),
        ("payer", &["--role", "analyst", "--external-ids"][..]),
        ("principal", &[][..]),
    ] {
        let out = run(&[&["issue", "--label", label][..], extra].concat());
        assert!(out.status.success(), "{label}: {}", String::from_utf8_lossy(&out.stderr));
    }
    let listed = String::from_utf8_lossy(&run(&["list"]).stdout).to_string();
    let role_of = |label: &str| {
        let line = listed.lines().find(|l| l.contains(label)).unwrap_or_else(|| panic!("{label}: {listed}"));
        line.split_whitespace().nth(2).unwrap_or_default().to_string()
    };
    assert_eq!(role_of("watcher"), "viewer");
    assert_eq!(role_of("statistician"), "analyst");
    assert_eq!(role_of("payer"), "analyst+", "an analyst allowed the real ids is marked");
    assert_eq!(role_of("principal"), "owner", "without --role a token is an owner's, as before roles");
    for bad in [
        &["--role", "boss"][..],
        &["--role", "owner", "--external-ids"][..],
        &["--role", "viewer", "--external-ids"][..],
    ] {
        let out = run(&[&["issue", "--label", "bad"][..], bad].concat());
        assert_eq!(out.status.code(), Some(2), "{bad:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("role") || stderr.contains("external-ids"), "{bad:?}: {stderr}");
    }
    let listed = String::from_utf8_lossy(&run(&["list"]).stdout).to_string();
    assert!(!listed.contains("bad"), "a refused token is not made: {listed}");
}

/// `attune participant erase` while the server runs: the participant's rows go, their id and
/// written preference leave the database file and its log, their browser shows the withdrawn
/// end page; erasing again, an unknown study or no one named is a one-line error, exit 2.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_participant_is_erased_from_the_command_line_while_the_server_runs() {
    let scratch = common::temp_dir("operations", "erase");
    let file = scratch.path().join("a.db");
    let db = format!("sqlite://{}", file.display());
    let server = common::serve(&db, &[("ATTUNE_RENDER_BACKENDS", "none")]);
    let id = "PROLIFIC-ERASE-4b7d1c";
    let joined = common::joined_at_first_query(&server.url, serde_json::json!({ "external_id": id })).await;
    let client = reqwest::Client::new();
    let found = |needle: &str| {
        [file.clone(), file.with_extension("db-wal")].iter().any(|f| {
            let bytes = std::fs::read(f).unwrap_or_default();
            bytes.windows(needle.len()).any(|w| w == needle.as_bytes())
        })
    };
    assert!(found(id), "the id is in the database before");
    let out =
        attune().args(["participant", "erase", "--db", &db, "--study", "demo", "--external-id", id]).output().unwrap();
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(said.starts_with("erased participant 0 of study `demo`:"), "{said}");
    assert!(!found(id), "the id left the database file and its log");
    let step: serde_json::Value = client
        .get(format!("{}/api/session/step", server.url))
        .bearer_auth(&joined.token)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(step["step"]["outcome"], "withdrawn", "{step}");
    for (args, mention) in [
        (vec!["--number", "0"], "erased already"),
        (vec!["--number", "9"], "no participant 9"),
        (vec!["--study", "nope", "--number", "0"], "no study `nope`"),
        (vec![], "--number"),
    ] {
        let mut cmd = attune();
        cmd.args(["participant", "erase", "--db", &db]);
        if !args.contains(&"--study") {
            cmd.args(["--study", "demo"]);
        }
        let out = cmd.args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(mention), "{args:?}: `{err}` names {mention}");
    }
    drop(server);
}
