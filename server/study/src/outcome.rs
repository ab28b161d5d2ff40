//! How a participant's part in a study ends, and what the end page gives them to take back to
//! the recruiting platform: a code per outcome (fixed, as the platform issued it, or made for the
//! participant) and the address to return to.
//!
//! A recruiting platform such as Prolific pays, returns or rejects a submission by the code it
//! comes back with, so every way out of a study has its own: finishing, declining consent, being
//! screened out, running out of time, failing the attention checks and withdrawing.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;
use std::time::Duration;

/// How a participant's part in a study ended. Each participant ends with exactly one.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// They did every step.
    Completed,
    /// They did not agree to the consent information ("I do not agree").
    Declined,
    /// They were turned away before joining: a device the study does not accept, a study that
    /// is full or closed.
    ScreenedOut,
    /// The study's time limit (`[study] max_minutes`) ran out.
    TimedOut,
    /// They failed more attention checks than the protocol allows.
    FailedChecks,
    /// They withdrew, and their data was erased.
    Withdrawn,
}

impl Outcome {
    /// Every outcome, in the order the console and `attune study check` list them.
    pub const ALL: [Outcome; 6] = [
        Outcome::Completed,
        Outcome::Declined,
        Outcome::ScreenedOut,
        Outcome::TimedOut,
        Outcome::FailedChecks,
        Outcome::Withdrawn,
    ];

    /// The protocol's, the API's and the store's name.
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Completed => "completed",
            Outcome::Declined => "declined",
            Outcome::ScreenedOut => "screened_out",
            Outcome::TimedOut => "timed_out",
            Outcome::FailedChecks => "failed_checks",
            Outcome::Withdrawn => "withdrawn",
        }
    }
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not one of [`Outcome::ALL`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not an outcome (use {names})", names = Outcome::ALL.map(Outcome::name).join(", "))]
pub struct UnknownOutcome(pub String);

impl FromStr for Outcome {
    type Err = UnknownOutcome;
    fn from_str(s: &str) -> Result<Outcome, UnknownOutcome> {
        Outcome::ALL.into_iter().find(|o| o.name() == s).ok_or_else(|| UnknownOutcome(s.to_string()))
    }
}

/// The code a participant is given for an outcome.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CompletionCode {
    /// Made for each participant when they reach the outcome (`"generated"`): the researcher
    /// matches it to the participant's record in the export.
    Generated,
    /// The same for everyone, as the recruiting platform issued it (Prolific's `C1A2B3C4`).
    Fixed(String),
}

/// A fixed code the protocol gives that is not one a participant can copy and type.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not a code: use 1-64 letters, digits, `-` or `_`, or \"generated\"")]
pub struct BadCode(pub String);

impl CompletionCode {
    /// `"generated"` or a fixed code.
    pub fn parse(s: &str) -> Result<CompletionCode, BadCode> {
        if s == "generated" {
            return Ok(CompletionCode::Generated);
        }
        let fits = (1..=64).contains(&s.len()) && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if fits { Ok(CompletionCode::Fixed(s.to_string())) } else { Err(BadCode(s.to_string())) }
    }
}

impl fmt::Display for CompletionCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CompletionCode::Generated => f.write_str("generated per participant"),
            CompletionCode::Fixed(code) => f.write_str(code),
        }
    }
}

/// What a redirect template may say between braces.
pub const PLACEHOLDERS: [&str; 4] = ["code", "external_id", "study_id", "session_id"];

/// A redirect template the protocol gives that is not a web address with known placeholders.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BadRedirect {
    /// Not `https://` or `http://` and a host.
    #[error("`{0}` is not a web address (it must start with https:// or http:// and name a host)")]
    NotAnAddress(String),
    /// A placeholder that is not one of [`PLACEHOLDERS`].
    #[error("`{{{0}}}` is not a placeholder (use {{code}}, {{external_id}}, {{study_id}} or {{session_id}})")]
    UnknownPlaceholder(String),
    /// A brace that opens or closes no placeholder.
    #[error("a `{{` or `}}` that is not part of a placeholder")]
    StrayBrace,
}

/// The address the end page sends a participant back to, with placeholders filled in per
/// participant: `https://app.prolific.com/submissions/complete?cc={code}`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RedirectTemplate(String);

/// The values of a redirect's placeholders for one participant; a missing one is left empty.
#[derive(Clone, Copy, Debug, Default)]
pub struct RedirectValues<'a> {
    /// The outcome's code (`{code}`).
    pub code: Option<&'a str>,
    /// The participant's id from the join link (`{external_id}`).
    pub external_id: Option<&'a str>,
    /// The platform's study id (`{study_id}`).
    pub study_id: Option<&'a str>,
    /// The platform's submission id (`{session_id}`).
    pub session_id: Option<&'a str>,
}

impl RedirectTemplate {
    /// Checks a template: an absolute web address whose braces are all known placeholders.
    pub fn parse(s: &str) -> Result<RedirectTemplate, BadRedirect> {
        let rest = s.strip_prefix("https://").or_else(|| s.strip_prefix("http://"));
        let host_ok = rest.is_some_and(|r| {
            let host = r.split(['/', '?', '#']).next().unwrap_or("");
            !host.is_empty() && !host.contains('{')
        });
        if !host_ok || s.chars().any(|c| c.is_whitespace() || c.is_control() || c == '"' || c == '<' || c == '>') {
            return Err(BadRedirect::NotAnAddress(s.to_string()));
        }
        let template = RedirectTemplate(s.to_string());
        for piece in template.pieces() {
            if let Piece::Placeholder(name) = piece?
                && !PLACEHOLDERS.contains(&name)
            {
                return Err(BadRedirect::UnknownPlaceholder(name.to_string()));
            }
        }
        Ok(template)
    }

    /// The template as the protocol gave it.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The address for one participant: each placeholder replaced by its value, percent-encoded
    /// so that an id cannot end the query parameter it is put in or start another.
    pub fn fill(&self, values: &RedirectValues<'_>) -> String {
        let mut out = String::with_capacity(self.0.len() + 32);
        for piece in self.pieces() {
            match piece {
                Ok(Piece::Text(t)) => out.push_str(t),
                Ok(Piece::Placeholder(name)) => {
                    let value = match name {
                        "code" => values.code,
                        "external_id" => values.external_id,
                        "study_id" => values.study_id,
                        "session_id" => values.session_id,
                        _ => None,
                    };
                    percent_encode(value.unwrap_or(""), &mut out);
                }
                // Refused by `parse`, so never met here.
                Err(_) => {}
            }
        }
        out
    }

    fn pieces(&self) -> impl Iterator<Item = Result<Piece<'_>, BadRedirect>> {
        let mut rest = self.0.as_str();
        std::iter::from_fn(move || {
            if rest.is_empty() {
                return None;
            }
            match rest.find(['{', '}']) {
                None => Some(Ok(Piece::Text(std::mem::take(&mut rest)))),
                Some(0) if rest.starts_with('{') => match rest.find('}') {
                    Some(end) if !rest[1..end].contains('{') => {
                        let name = &rest[1..end];
                        rest = &rest[end + 1..];
                        Some(Ok(Piece::Placeholder(name)))
                    }
                    _ => {
                        rest = "";
                        Some(Err(BadRedirect::StrayBrace))
                    }
                },
                Some(0) => {
                    rest = "";
                    Some(Err(BadRedirect::StrayBrace))
                }
                Some(at) => {
                    let text = &rest[..at];
                    rest = &rest[at..];
                    Some(Ok(Piece::Text(text)))
                }
            }
        })
    }
}

enum Piece<'a> {
    Text(&'a str),
    Placeholder(&'a str),
}

/// RFC 3986's unreserved characters stay; every other byte becomes `%XX`.
fn percent_encode(value: &str, out: &mut String) {
    for b in value.bytes() {
        if b.is_ascii_alphanumeric() || matches!(b, b'-' | b'.' | b'_' | b'~') {
            out.push(char::from(b));
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
}

/// How long the end page waits before it sends a participant back on its own, unless the
/// protocol says: long enough to read and copy the code, short enough that no one waits.
pub const DEFAULT_AUTO_REDIRECT: Duration = Duration::from_secs(5);

/// The protocol's `[completion]`: a code per outcome and where to send participants back.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CompletionSettings {
    /// The recruiting platform's return address, if participants are sent back to one.
    pub redirect: Option<RedirectTemplate>,
    /// How long the end page shows before following `redirect` on its own; zero shows the
    /// button only.
    pub auto_redirect: Duration,
    /// The code given for each outcome; an outcome without one ends without a code.
    pub codes: BTreeMap<Outcome, CompletionCode>,
}

impl Default for CompletionSettings {
    /// A protocol without `[completion]`: a code made for each participant who completes, none
    /// for the other outcomes, and no redirect (attune before outcomes had codes did that).
    fn default() -> CompletionSettings {
        CompletionSettings {
            redirect: None,
            auto_redirect: Duration::ZERO,
            codes: BTreeMap::from([(Outcome::Completed, CompletionCode::Generated)]),
        }
    }
}

impl CompletionSettings {
    /// The code rule for an outcome, if it has one.
    pub fn code(&self, outcome: Outcome) -> Option<&CompletionCode> {
        self.codes.get(&outcome)
    }

    /// The settings as lines for `attune study check`: what to enter on the recruiting platform.
    pub fn describe(&self) -> Vec<String> {
        let mut lines = vec![match &self.redirect {
            Some(r) => format!("redirect: {}", r.as_str()),
            None => "redirect: none (the end page shows the code only)".to_string(),
        }];
        if self.redirect.is_some() {
            lines.push(match self.auto_redirect.as_secs() {
                0 => "auto redirect: off (a button only)".to_string(),
                s => format!("auto redirect: after {s} s"),
            });
        }
        for outcome in Outcome::ALL {
            lines.push(match self.code(outcome) {
                Some(code) => format!("{outcome}: {code}"),
                None => format!("{outcome}: no code"),
            });
        }
        lines
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outcomes_read_back_from_their_names() {
        for o in Outcome::ALL {
            assert_eq!(o.name().parse::<Outcome>(), Ok(o));
        }
        assert!("finished".parse::<Outcome>().is_err());
    }

    #[test]
    fn a_code_is_generated_or_typeable() {
        assert_eq!(CompletionCode::parse("generated"), Ok(CompletionCode::Generated));
        assert_eq!(CompletionCode::parse("C1A2B3C4"), Ok(CompletionCode::Fixed("C1A2B3C4".into())));
        assert!(CompletionCode::parse("").is_err());
        assert!(CompletionCode::parse("C1 A2").is_err());
        assert!(CompletionCode::parse(&"X".repeat(65)).is_err());
    }

    #[test]
    fn a_redirect_fills_its_placeholders_percent_encoded() {
        let t =
            RedirectTemplate::parse("https://app.prolific.com/submissions/complete?cc={code}&p={external_id}").unwrap();
        let url = t.fill(&RedirectValues { code: Some("C1A2"), external_id: Some("a&b=c d"), ..Default::default() });
        assert_eq!(url, "https://app.prolific.com/submissions/complete?cc=C1A2&p=a%26b%3Dc%20d");
        let without = t.fill(&RedirectValues::default());
        assert_eq!(without, "https://app.prolific.com/submissions/complete?cc=&p=");
    }

    #[test]
    fn a_redirect_must_be_an_address_with_known_placeholders() {
        assert!(matches!(RedirectTemplate::parse("javascript:alert(1)"), Err(BadRedirect::NotAnAddress(_))));
        assert!(matches!(RedirectTemplate::parse("https://"), Err(BadRedirect::NotAnAddress(_))));
        assert!(matches!(RedirectTemplate::parse("https://{code}.example/"), Err(BadRedirect::NotAnAddress(_))));
        assert!(matches!(RedirectTemplate::parse("https://x.example/ a"), Err(BadRedirect::NotAnAddress(_))));
        assert_eq!(
            RedirectTemplate::parse("https://x.example/?cc={cod}"),
            Err(BadRedirect::UnknownPlaceholder("cod".into()))
        );
        assert_eq!(RedirectTemplate::parse("https://x.example/?cc={code"), Err(BadRedirect::StrayBrace));
        assert_eq!(RedirectTemplate::parse("https://x.example/?cc=}"), Err(BadRedirect::StrayBrace));
        assert!(RedirectTemplate::parse("http://localhost:8080/done?cc={code}&s={session_id}&t={study_id}").is_ok());
    }
}
