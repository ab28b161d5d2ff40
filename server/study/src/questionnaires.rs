//! The instruments of the paper's study (Section 5): the System Usability Scale, NASA-TLX (raw),
//! the four 7-point Likert items rated for each model, and the ranking; with validation of the
//! values a participant submits.

use crate::protocol::Questionnaire;

/// SUS: ten statements rated 1 (strongly disagree) to 5 (strongly agree).
pub const SUS_ITEMS: [&str; 10] = [
    "I think that I would like to use this system frequently.",
    "I found the system unnecessarily complex.",
    "I thought the system was easy to use.",
    "I think that I would need the support of a technical person to be able to use this system.",
    "I found the various functions in this system were well integrated.",
    "I thought there was too much inconsistency in this system.",
    "I would imagine that most people would learn to use this system very quickly.",
    "I found the system very cumbersome to use.",
    "I felt very confident using the system.",
    "I needed to learn a lot of things before I could get going with this system.",
];

/// NASA-TLX: six subscales rated on 21 points (0 = very low, 20 = very high; performance: 0 =
/// perfect, 20 = failure).
pub const NASA_TLX_ITEMS: [&str; 6] = [
    "Mental demand: how mentally demanding was the task?",
    "Physical demand: how physically demanding was the task?",
    "Temporal demand: how hurried or rushed was the pace of the task?",
    "Performance: how successful were you in accomplishing what you were asked to do?",
    "Effort: how hard did you have to work to accomplish your level of performance?",
    "Frustration: how insecure, discouraged, irritated, stressed and annoyed were you?",
];

/// The Likert items rated for each model, 1 (strongly disagree) to 7 (strongly agree). S2 is
/// negatively worded (a low rating is good); values are stored as given.
pub const LIKERT_ITEMS: [&str; 4] = [
    "S1: The robot perceives accurately what my preferences are.",
    "S2: The robot does not understand how I would like the task to be completed.",
    "S3: The robot's learned relationship is responsive to my input.",
    "S4: The robot's learned relationship corresponds well with my expectations for how it should behave in different contexts.",
];

/// Items of a questionnaire and the inclusive range of their values.
pub fn items(q: Questionnaire) -> (&'static [&'static str], i64, i64) {
    match q {
        Questionnaire::Sus => (&SUS_ITEMS, 1, 5),
        Questionnaire::NasaTlx => (&NASA_TLX_ITEMS, 0, 20),
    }
}

/// Checks that `values` answers every item of an instrument within its range.
pub fn validate(values: &[i64], n_items: usize, lo: i64, hi: i64, what: &str) -> Result<(), String> {
    if values.len() != n_items {
        return Err(format!("{what}: expected {n_items} values, got {}", values.len()));
    }
    if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !(lo..=hi).contains(*v)) {
        return Err(format!("{what}: item {} is {v}, outside {lo}..={hi}", i + 1));
    }
    Ok(())
}

/// Checks that `ranks` ranks `n` models with each rank 1..=n used once.
pub fn validate_ranking(ranks: &[i64], n: usize) -> Result<(), String> {
    let mut sorted = ranks.to_vec();
    sorted.sort_unstable();
    if sorted != (1..=n as i64).collect::<Vec<_>>() {
        return Err(format!("ranking: expected each of the ranks 1..={n} once, got {ranks:?}"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_checked_against_the_instrument() {
        assert!(validate(&[3; 10], 10, 1, 5, "sus").is_ok());
        assert_eq!(validate(&[3; 9], 10, 1, 5, "sus"), Err("sus: expected 10 values, got 9".into()));
        let e = validate(&[1, 2, 3, 4, 5, 6, 1, 1, 1, 1], 10, 1, 5, "sus").unwrap_err();
        assert!(e.contains("item 6 is 6"), "{e}");
        assert!(validate(&[0, 20, 10, 5, 5, 5], 6, 0, 20, "nasa_tlx").is_ok());
        assert!(validate_ranking(&[2, 1, 4, 3], 4).is_ok());
        assert!(validate_ranking(&[1, 1, 2, 3], 4).is_err());
        assert!(validate_ranking(&[1, 2, 3], 4).is_err());
    }
}
