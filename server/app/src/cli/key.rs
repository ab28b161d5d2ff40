//! The server's credential key (see `attune_store::credentials`): what makes the join keys and
//! resume codes the database holds open nothing for whoever has only the database.
//!
//! Where it comes from, first found first: `ATTUNE_KEY` (the key's text, at least 32
//! characters: a secret store or a systemd credential sets it), `--key-file PATH` (made if it
//! does not exist), or, for a SQLite file, `FILE.key` beside the database (made on the first
//! start, readable by its owner only). The first two are the lab's own key: the studies'
//! pseudonym keys are then derived from it too, and no longer read from the database. A
//! PostgreSQL database needs one of them, the same on every server that shares it.

use anyhow::Context;
use attune_store::CredentialKey;
use std::path::{Path, PathBuf};

/// The key for database `url` and whether it is the lab's own.
pub fn credential_key(key_file: Option<&Path>, url: &str) -> anyhow::Result<(CredentialKey, bool)> {
    if let Ok(text) = std::env::var("ATTUNE_KEY") {
        return Ok((CredentialKey::from_text("ATTUNE_KEY", &text)?, true));
    }
    if let Some(path) = key_file {
        let key = CredentialKey::from_file_or_new(path).with_context(|| "reading the server's key")?;
        return Ok((key, true));
    }
    if let Some(rest) = url.strip_prefix("sqlite://").or_else(|| url.strip_prefix("sqlite:")) {
        let file = rest.split('?').next().unwrap_or(rest);
        if file.is_empty() || file.contains(":memory:") {
            // A database that ends with the process: so may its credentials.
            return Ok((CredentialKey::ephemeral(), false));
        }
        let beside = PathBuf::from(format!("{file}.key"));
        return Ok((CredentialKey::from_file_or_new(&beside)?, false));
    }
    if !(url.starts_with("postgres://") || url.starts_with("postgresql://")) {
        // Not a database attune opens: the store says so, naming the URL's scheme.
        return Ok((CredentialKey::ephemeral(), false));
    }
    anyhow::bail!(
        "a PostgreSQL database needs the server's key, the same on every server that shares it: \
         --key-file PATH (made if missing) or ATTUNE_KEY"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sqlite_file_gets_a_key_beside_it_and_postgres_must_be_given_one() {
        // ATTUNE_KEY is not set in the tests' environment (the suite never sets it).
        let dir = tempfile::tempdir().unwrap();
        let db = format!("sqlite://{}", dir.path().join("a.db").display());
        let (key, lab) = credential_key(None, &db).unwrap();
        assert!(!lab && dir.path().join("a.db.key").exists());
        assert_eq!(credential_key(None, &db).unwrap().0.resume_code(1, "n"), key.resume_code(1, "n"), "the same key");
        let named = dir.path().join("lab.key");
        let (_, lab) = credential_key(Some(&named), "postgres://x/y").unwrap();
        assert!(lab && named.exists());
        let refused = credential_key(None, "postgres://x/y").unwrap_err().to_string();
        assert!(refused.contains("--key-file"), "{refused}");
    }
}
