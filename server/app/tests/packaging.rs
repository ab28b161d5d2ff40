//! The packaging files (Containerfile, compose.yaml, the Debian package's environment file and
//! unit) set only settings `attune serve` reads, and every `serve` setting can come from the
//! environment, as a container or a unit's environment file gives it. `scripts/package-test`
//! tries the built image and package themselves (docs/deploy.md).

use std::collections::BTreeSet;
use std::process::Command;

fn repo() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn serve_help() -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_attune")).args(["serve", "--help"]).output().unwrap();
    assert!(out.status.success());
    String::from_utf8(out.stdout).unwrap()
}

/// The variables `serve --help` names, and ATTUNE_WEB_DIR (read by the page routes, not a flag).
fn variables() -> BTreeSet<String> {
    let help = serve_help();
    let mut names: BTreeSet<String> =
        help.split("[env: ").skip(1).map(|t| t.split(['=', ']']).next().unwrap().to_string()).collect();
    names.insert("ATTUNE_WEB_DIR".into());
    names
}

#[test]
fn every_serve_setting_has_a_variable() {
    let help = serve_help();
    // each option's block: from one `--name` line to the next
    let blocks: Vec<&str> = help.split("\n      --").skip(1).collect();
    assert!(blocks.len() >= 18, "{help}");
    for block in blocks {
        let name = block.split_whitespace().next().unwrap();
        if ["help"].contains(&name) {
            continue;
        }
        assert!(block.contains("[env: "), "`attune serve --{name}` has no environment variable");
    }
}

/// What compose.yaml takes from its .env file, not settings of `serve`: the owner role's password
/// (the database's and `attune migrate`'s) and the server role's (`attune migrate --grant` makes
/// the role with it; the servers' URLs carry it).
const COMPOSE_PASSWORDS: [&str; 2] = ["ATTUNE_DB_PASSWORD", "ATTUNE_SERVER_DB_PASSWORD"];

/// `ATTUNE_*` and `DATABASE_URL` assignments in `text` (`NAME=` or `NAME:`).
fn assigned(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for word in text.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '=' || c == ':')) {
        let name = word.trim_start_matches('#').split(['=', ':']).next().unwrap_or("");
        let assigns = word.len() > name.len();
        if assigns && (name.starts_with("ATTUNE_") || name == "DATABASE_URL") && !COMPOSE_PASSWORDS.contains(&name) {
            out.insert(name.to_string());
        }
    }
    out
}

#[test]
fn the_packaging_files_set_only_what_serve_reads() {
    let known = variables();
    for file in ["Containerfile", "compose.yaml", "packaging/debian/attune.default"] {
        let text = std::fs::read_to_string(repo().join(file)).unwrap();
        let set = assigned(&text);
        assert!(set.contains("DATABASE_URL"), "{file} names no database: {set:?}");
        for name in &set {
            assert!(known.contains(name), "{file} sets {name}, which attune serve does not read");
        }
    }
    // the unit reads the environment file the package installs, and runs serve as attune
    let unit = std::fs::read_to_string(repo().join("packaging/debian/attune.service")).unwrap();
    for line in [
        "EnvironmentFile=/etc/default/attune",
        "ExecStart=/usr/bin/attune serve",
        "User=attune",
        "NoNewPrivileges=yes",
        "PrivateTmp=yes",
        "ProtectSystem=strict",
        "StateDirectory=attune",
    ] {
        assert!(unit.lines().any(|l| l == line), "attune.service: no `{line}`");
    }
}

#[test]
fn a_setting_from_the_environment_is_checked_like_its_flag() {
    let out = Command::new(env!("CARGO_BIN_EXE_attune"))
        .args(["serve", "--addr", "127.0.0.1:0"])
        .env("ATTUNE_JOIN_LIMIT", "many")
        .env("DATABASE_URL", "sqlite:///nonexistent-dir/attune.db")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--join-limit") && err.contains("many"), "{err}");
}
