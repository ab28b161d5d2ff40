//! The server's credential key: what makes the credentials the database holds useless to anyone
//! who has only the database (a backup, a copy, a read-only role, an SQL injection elsewhere).
//!
//! A join key is stored as `HMAC(key, "join-key" | study | external id | key)`: a retried join
//! finds its participant by recomputing it, a copy of the column opens nothing, and the same key
//! sent with another external id names no one. A resume code is not stored at all: it is
//! `HMAC(key, "resume-code" | participant row | nonce)`, written in the resume alphabet, and only
//! the random nonce is kept, so the server can show the code on every page and check a typed one,
//! while the database alone cannot give it. Session tokens need no key: they are 256 random bits
//! stored as their SHA-256, which no one can invert.
//!
//! The key lives outside the database (a key file, or the environment): see `attune serve
//! --key-file`. Every input is prefixed with its kind, so that no value made for one purpose can
//! stand in for another's.

use crate::participants::StudyId;
use hmac::{Hmac, Mac};
use sha2::Sha256;

/// 32 bytes that never enter the database.
#[derive(Clone)]
pub struct CredentialKey([u8; 32]);

impl std::fmt::Debug for CredentialKey {
    /// Never the key: a log line or a panic message must not give it away.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("CredentialKey(***)")
    }
}

/// Why a key could not be read or made.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// The key file could not be read, made or written.
    #[error("the key file {path}: {why}")]
    File {
        /// The file.
        path: String,
        /// What failed.
        why: String,
    },
    /// The key given is too short to be a secret.
    #[error(
        "{what}: a key needs at least 32 characters (it has {len}); make one with `head -c 32 /dev/urandom | base64`"
    )]
    TooShort {
        /// Where it came from.
        what: String,
        /// Its length.
        len: usize,
    },
}

/// The kinds of value the key makes: each is prefixed to its input, so none stands in for another.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Purpose {
    /// A join key's stored form.
    JoinKey,
    /// A participant's resume code.
    ResumeCode,
    /// The stored form of a resume code from before codes were derived (migration 0016).
    LegacyResumeCode,
    /// A study's pseudonym key (when the key is the lab's own, see [`CredentialKey::derive`]).
    PseudonymKey,
}

impl Purpose {
    fn label(self) -> &'static [u8] {
        match self {
            Purpose::JoinKey => b"attune/join-key/v1",
            Purpose::ResumeCode => b"attune/resume-code/v1",
            Purpose::LegacyResumeCode => b"attune/legacy-resume-code/v1",
            Purpose::PseudonymKey => b"attune/pseudonym-key/v1",
        }
    }
}

/// Letters and digits no one misreads (no 0/O, 1/I/L, U/V): what resume codes are written in.
pub const RESUME_ALPHABET: &[u8] = b"ABCDEFGHJKMNPQRSTWXYZ23456789";

impl CredentialKey {
    /// A key from its text (a key file's content or an environment variable): at least 32
    /// characters, hashed to 32 bytes so any text of that length will do.
    pub fn from_text(what: &str, text: &str) -> Result<CredentialKey, KeyError> {
        let text = text.trim();
        if text.len() < 32 {
            return Err(KeyError::TooShort { what: what.to_string(), len: text.len() });
        }
        use sha2::Digest;
        Ok(CredentialKey(Sha256::digest(text.as_bytes()).into()))
    }

    /// The key in `path`, made (64 random hex digits, readable by its owner only) if the file
    /// does not exist yet.
    pub fn from_file_or_new(path: &std::path::Path) -> Result<CredentialKey, KeyError> {
        let file = |why: String| KeyError::File { path: path.display().to_string(), why };
        match std::fs::read_to_string(path) {
            Ok(text) => CredentialKey::from_text(&path.display().to_string(), &text),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                let text = random_hex(32);
                let mut options = std::fs::OpenOptions::new();
                options.write(true).create_new(true);
                #[cfg(unix)]
                std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
                use std::io::Write;
                let mut f = options.open(path).map_err(|e| file(e.to_string()))?;
                f.write_all(format!("{text}\n").as_bytes())
                    .and_then(|()| f.sync_all())
                    .map_err(|e| file(e.to_string()))?;
                CredentialKey::from_text(&path.display().to_string(), &text)
            }
            Err(e) => Err(file(e.to_string())),
        }
    }

    /// A key for this process only: for tests and tools whose credentials need not outlive them.
    pub fn ephemeral() -> CredentialKey {
        use rand::RngExt;
        let mut rng = rand::rng();
        CredentialKey(std::array::from_fn(|_| rng.random::<u8>()))
    }

    /// `HMAC(key, purpose | each part, length-prefixed)`: parts cannot run into each other.
    fn mac(&self, purpose: Purpose, parts: &[&[u8]]) -> [u8; 32] {
        let mut mac = match <Hmac<Sha256> as Mac>::new_from_slice(&self.0) {
            Ok(m) => m,
            Err(_) => unreachable!("HMAC accepts keys of every length"),
        };
        mac.update(purpose.label());
        for part in parts {
            mac.update(&(part.len() as u64).to_be_bytes());
            mac.update(part);
        }
        mac.finalize().into_bytes().into()
    }

    /// The stored form of a join key sent for `study` with `external_id`.
    pub fn join_key(&self, study: StudyId, external_id: Option<&str>, key: &str) -> String {
        // "no id" and "the empty id" differ: the first part says which it is.
        let id = external_id.map(|s| [b"1", s.as_bytes()].concat()).unwrap_or_else(|| b"0".to_vec());
        hex(&self.mac(Purpose::JoinKey, &[&study.get().to_be_bytes(), &id, key.as_bytes()]))
    }

    /// The resume code of participant row `participant` with `nonce`: `XXXXX-XXXXX`, ten symbols
    /// of [`RESUME_ALPHABET`] (48 bits), against five tries per participant and a few per address.
    pub fn resume_code(&self, participant: i64, nonce: &str) -> String {
        let mac = self.mac(Purpose::ResumeCode, &[&participant.to_be_bytes(), nonce.as_bytes()]);
        // 29^10 < 2^49: ten symbols from a 64-bit number are near enough uniform (bias < 2^-15).
        let mut n = u64::from_be_bytes([mac[0], mac[1], mac[2], mac[3], mac[4], mac[5], mac[6], mac[7]]);
        let base = RESUME_ALPHABET.len() as u64;
        let symbols: String = (0..10)
            .map(|_| {
                let s = RESUME_ALPHABET[(n % base) as usize];
                n /= base;
                char::from(s)
            })
            .collect();
        format!("{}-{}", &symbols[..5], &symbols[5..])
    }

    /// The stored form of a resume code from before codes were derived (it was stored as given):
    /// checked, never shown.
    pub fn legacy_resume_code(&self, participant: i64, normalised_code: &str) -> String {
        hex(&self.mac(Purpose::LegacyResumeCode, &[&participant.to_be_bytes(), normalised_code.as_bytes()]))
    }

    /// A key for one purpose and one name (a study's pseudonyms), from this one.
    pub fn derive(&self, purpose: Purpose, name: &str) -> String {
        hex(&self.mac(purpose, &[name.as_bytes()]))
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// `n` random bytes as hex, from the OS-seeded generator.
pub(crate) fn random_hex(n: usize) -> String {
    use rand::RngExt;
    let mut rng = rand::rng();
    (0..n).map(|_| format!("{:02x}", rng.random::<u8>())).collect()
}

/// A resume code as compared: letters and digits only (people type spaces and dashes), upper case.
pub(crate) fn normalised(code: &str) -> String {
    code.bytes().filter(u8::is_ascii_alphanumeric).map(|b| char::from(b.to_ascii_uppercase())).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn join_keys_are_bound_to_their_study_and_id() {
        let key = CredentialKey::from_text("test", &"k".repeat(32)).unwrap();
        let k = "a".repeat(43);
        let stored = key.join_key(crate::StudyId(1), Some("P1"), &k);
        assert_eq!(stored, key.join_key(crate::StudyId(1), Some("P1"), &k), "the same join finds its participant");
        assert_ne!(stored, key.join_key(crate::StudyId(1), Some("P2"), &k), "another id");
        assert_ne!(stored, key.join_key(crate::StudyId(2), Some("P1"), &k), "another study");
        assert_ne!(
            key.join_key(crate::StudyId(1), None, &k),
            key.join_key(crate::StudyId(1), Some(""), &k),
            "no id is not the empty id"
        );
        assert_ne!(
            stored,
            CredentialKey::from_text("test", &"x".repeat(32)).unwrap().join_key(crate::StudyId(1), Some("P1"), &k)
        );
        assert!(!stored.contains(&k) && stored.len() == 64);
    }

    #[test]
    fn resume_codes_are_readable_and_keyed() {
        let key = CredentialKey::from_text("test", &"k".repeat(32)).unwrap();
        let code = key.resume_code(5, "n1");
        assert_eq!(code.len(), 11);
        assert!(code.chars().all(|c| c == '-' || RESUME_ALPHABET.contains(&(c as u8))), "{code}");
        assert_eq!(code, key.resume_code(5, "n1"));
        assert_ne!(code, key.resume_code(6, "n1"));
        assert_ne!(code, key.resume_code(5, "n2"));
        assert_ne!(code, CredentialKey::ephemeral().resume_code(5, "n1"));
        assert_eq!(normalised(" abcde-12345 "), "ABCDE12345");
    }

    #[test]
    fn short_keys_are_refused_and_the_key_never_printed() {
        assert!(matches!(CredentialKey::from_text("env", "short"), Err(KeyError::TooShort { len: 5, .. })));
        assert_eq!(format!("{:?}", CredentialKey::ephemeral()), "CredentialKey(***)");
    }

    #[test]
    fn a_key_file_is_made_once() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("attune.key");
        let made = CredentialKey::from_file_or_new(&path).unwrap();
        let again = CredentialKey::from_file_or_new(&path).unwrap();
        assert_eq!(made.resume_code(1, "n"), again.resume_code(1, "n"));
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            assert_eq!(std::fs::metadata(&path).unwrap().permissions().mode() & 0o777, 0o600);
        }
    }
}
