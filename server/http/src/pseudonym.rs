//! Keyed pseudonyms of external ids, for analysts: `HMAC-SHA256(study key, external id)`, cut to
//! 16 hex digits. The key is the study's, made once and kept in the database, so one Prolific id
//! has one pseudonym in every table and every re-export of a study (the tables stay joinable and
//! a later export lines up with an earlier one), a different one in another study, and none that
//! anyone without the key can work back from or recompute from a list of candidate ids.

use hmac::{Hmac, Mac};
use sha2::Sha256;

/// A study's pseudonym key.
#[derive(Clone)]
pub struct PseudonymKey(Vec<u8>);

impl std::fmt::Debug for PseudonymKey {
    /// Never the key: a log line or a panic message must not give it away.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("PseudonymKey(***)")
    }
}

impl PseudonymKey {
    /// The key as stored (its text's bytes: the stored form is the key).
    pub fn new(stored: &str) -> PseudonymKey {
        PseudonymKey(stored.as_bytes().to_vec())
    }

    /// The pseudonym of `external_id`: `ps-` and 16 hex digits (64 bits: among a study's
    /// participants, a collision is as likely as none at all is certain).
    pub fn of(&self, external_id: &str) -> String {
        // HMAC takes a key of any length; `new_from_slice` cannot fail for it.
        let mut mac = match <Hmac<Sha256> as Mac>::new_from_slice(&self.0) {
            Ok(m) => m,
            Err(_) => unreachable!("HMAC accepts keys of every length"),
        };
        mac.update(external_id.as_bytes());
        let digest = mac.finalize().into_bytes();
        let hex: String = digest[..8].iter().map(|b| format!("{b:02x}")).collect();
        format!("ps-{hex}")
    }
}

#[cfg(test)]
mod tests {
    use super::PseudonymKey;

    #[test]
    fn pseudonyms_are_stable_per_key_and_differ_between_keys() {
        let key = PseudonymKey::new("key");
        // RFC 4231-style check against a known HMAC-SHA256: HMAC("key", "The quick brown fox
        // jumps over the lazy dog") = f7bc83f430538424b13298e6aa6fb143ef4d59a1...
        assert_eq!(key.of("The quick brown fox jumps over the lazy dog"), "ps-f7bc83f430538424");
        assert_eq!(key.of("PROLIFIC-1"), key.of("PROLIFIC-1"));
        assert_ne!(key.of("PROLIFIC-1"), key.of("PROLIFIC-2"));
        assert_ne!(key.of("PROLIFIC-1"), PseudonymKey::new("another").of("PROLIFIC-1"));
        assert_eq!(format!("{key:?}"), "PseudonymKey(***)");
    }
}
