//! Keyed pseudonyms of external ids, for analysts: `HMAC-SHA256(study key, id)`, cut to 16 hex
//! digits. One Prolific id has one pseudonym in every table and every re-export of a study (the
//! tables stay joinable and a later export lines up with an earlier one), a different one in
//! another study, and none that anyone without the key can work back from or recompute from a
//! list of candidate ids.
//!
//! Where the key comes from decides who can recompute them. Given the lab's own key (`serve
//! --key-file` or `ATTUNE_KEY`), a study's key is derived from it and never stored, and each id
//! is hashed with its kind (a participant's id, a submission's id), so that equal strings of two
//! kinds do not get one pseudonym. Without it, the study's key is made once and kept in the
//! database, and ids are hashed as they are: the pseudonyms of studies run before lab keys
//! existed stay what they were.

use hmac::{Hmac, Mac};
use sha2::Sha256;

/// The kinds of id that get pseudonyms.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IdKind {
    /// The participant's id at the recruiter (Prolific's PROLIFIC_PID).
    Participant,
    /// The recruiter's id of the submission (Prolific's SESSION_ID).
    Submission,
}

/// A study's pseudonym key.
#[derive(Clone)]
pub struct PseudonymKey {
    key: Vec<u8>,
    /// Whether ids are hashed with their kind (a key derived from the lab's).
    by_kind: bool,
}

impl std::fmt::Debug for PseudonymKey {
    /// Never the key: a log line or a panic message must not give it away.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("PseudonymKey(***)")
    }
}

impl PseudonymKey {
    /// The key as the database stores it (its text's bytes: the stored form is the key).
    pub fn new(stored: &str) -> PseudonymKey {
        PseudonymKey { key: stored.as_bytes().to_vec(), by_kind: false }
    }

    /// A key derived from the lab's own (see the module's text).
    pub fn lab(derived: &str) -> PseudonymKey {
        PseudonymKey { key: derived.as_bytes().to_vec(), by_kind: true }
    }

    /// The pseudonym of an id of `kind`: `ps-` and 16 hex digits (64 bits: among a study's
    /// participants, a collision is as likely as none at all is certain).
    pub fn of(&self, kind: IdKind, id: &str) -> String {
        // HMAC takes a key of any length; `new_from_slice` cannot fail for it.
        let mut mac = match <Hmac<Sha256> as Mac>::new_from_slice(&self.key) {
            Ok(m) => m,
            Err(_) => unreachable!("HMAC accepts keys of every length"),
        };
        if self.by_kind {
            mac.update(match kind {
                IdKind::Participant => b"participant\0",
                IdKind::Submission => b"submission\0\0",
            });
        }
        mac.update(id.as_bytes());
        let digest = mac.finalize().into_bytes();
        let hex: String = digest[..8].iter().map(|b| format!("{b:02x}")).collect();
        format!("ps-{hex}")
    }
}

#[cfg(test)]
mod tests {
    use super::{IdKind, PseudonymKey};

    #[test]
    fn pseudonyms_are_stable_per_key_and_differ_between_keys() {
        let key = PseudonymKey::new("key");
        // RFC 4231-style check against a known HMAC-SHA256: HMAC("key", "The quick brown fox
        // jumps over the lazy dog") = f7bc83f430538424b13298e6aa6fb143ef4d59a1...
        let of = |k: &PseudonymKey, id| k.of(IdKind::Participant, id);
        assert_eq!(of(&key, "The quick brown fox jumps over the lazy dog"), "ps-f7bc83f430538424");
        assert_eq!(of(&key, "PROLIFIC-1"), of(&key, "PROLIFIC-1"));
        assert_ne!(of(&key, "PROLIFIC-1"), of(&key, "PROLIFIC-2"));
        assert_ne!(of(&key, "PROLIFIC-1"), of(&PseudonymKey::new("another"), "PROLIFIC-1"));
        assert_eq!(key.of(IdKind::Submission, "X"), key.of(IdKind::Participant, "X"), "a stored key: ids as they are");
        assert_eq!(format!("{key:?}"), "PseudonymKey(***)");
    }

    #[test]
    fn a_lab_key_separates_the_kinds_of_id() {
        let lab = PseudonymKey::lab("derived");
        assert_ne!(lab.of(IdKind::Participant, "X"), lab.of(IdKind::Submission, "X"));
        assert_ne!(lab.of(IdKind::Participant, "X"), PseudonymKey::new("derived").of(IdKind::Participant, "X"));
        assert_eq!(lab.of(IdKind::Participant, "X"), lab.of(IdKind::Participant, "X"));
    }
}
