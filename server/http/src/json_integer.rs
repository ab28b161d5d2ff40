//! Integers as the OpenAPI document has them. The document says `integer`, and JSON Schema counts
//! `1852.0` as one (some clients write every number as a float), but serde's integer types refuse
//! it: a request the document allows would be turned away as malformed. The fields of request
//! bodies that are integers read through these instead, which take `7` and `7.0` alike and refuse
//! `7.5` by name.

use serde::{Deserialize, Deserializer};

/// A whole number written as a JSON integer or as a float without a fraction. Beyond `i64` it
/// saturates: such a value is refused later by the range its field has (an index past the round,
/// a time over a day), with that field's message.
struct Whole(i64);

impl<'de> Deserialize<'de> for Whole {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Whole, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = Whole;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a whole number")
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Whole, E> {
                Ok(Whole(v))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Whole, E> {
                Ok(Whole(i64::try_from(v).unwrap_or(i64::MAX)))
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Whole, E> {
                if !v.is_finite() || v.fract() != 0.0 {
                    return Err(E::custom(format!("{v} is not a whole number")));
                }
                // `as` saturates at the ends of i64
                Ok(Whole(v as i64))
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// A count or an index: `usize`, never negative.
pub(crate) fn index<'de, D: Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
    let Whole(v) = Whole::deserialize(d)?;
    usize::try_from(v).map_err(|_| serde::de::Error::custom(format!("{v} is negative")))
}

/// A side in CSS pixels: `u32`, saturated at its ends (the caller refuses what no screen is).
pub(crate) fn pixels<'de, D: Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
    let Whole(v) = Whole::deserialize(d)?;
    Ok(v.clamp(0, i64::from(u32::MAX)) as u32)
}

/// An `i64`.
pub(crate) fn whole<'de, D: Deserializer<'de>>(d: D) -> Result<i64, D::Error> {
    Ok(Whole::deserialize(d)?.0)
}

/// An optional `i64` (use with `#[serde(default)]`: a missing field is `None`).
pub(crate) fn optional<'de, D: Deserializer<'de>>(d: D) -> Result<Option<i64>, D::Error> {
    Ok(Option::<Whole>::deserialize(d)?.map(|Whole(v)| v))
}

/// A list of `i64`.
pub(crate) fn list<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<i64>, D::Error> {
    Ok(Vec::<Whole>::deserialize(d)?.into_iter().map(|Whole(x)| x).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Deserialize, Debug, PartialEq)]
    struct Body {
        #[serde(deserialize_with = "index")]
        index: usize,
        #[serde(default, deserialize_with = "optional")]
        ms: Option<i64>,
        #[serde(default, deserialize_with = "list")]
        values: Vec<i64>,
        #[serde(deserialize_with = "pixels")]
        side: u32,
    }

    fn read(text: &str) -> Result<Body, String> {
        serde_json::from_str(text).map_err(|e| e.to_string())
    }

    #[test]
    fn integers_written_as_floats_are_taken_and_fractions_refused_by_name() {
        let both = [
            r#"{"index": 3, "ms": 850, "values": [1, 7], "side": 1852}"#,
            r#"{"index": 3.0, "ms": 850.0, "values": [1.0, 7], "side": 1852.0}"#,
        ];
        for text in both {
            assert_eq!(read(text).unwrap(), Body { index: 3, ms: Some(850), values: vec![1, 7], side: 1852 }, "{text}");
        }
        let absent = read(r#"{"index": 0, "side": 1}"#).unwrap();
        assert_eq!((absent.ms, absent.values), (None, vec![]));
        let null = read(r#"{"index": 0, "ms": null, "side": 1}"#).unwrap();
        assert_eq!(null.ms, None);
        assert!(read(r#"{"index": 0, "values": null, "side": 1}"#).unwrap_err().contains("expected a sequence"));
        assert!(read(r#"{"index": 2.5, "side": 1}"#).unwrap_err().contains("2.5 is not a whole number"));
        assert!(read(r#"{"index": -1, "side": 1}"#).unwrap_err().contains("-1 is negative"));
        assert!(
            read(r#"{"index": 0, "values": [1, 7.25], "side": 1}"#).unwrap_err().contains("7.25 is not a whole number")
        );
        assert!(read(r#"{"index": "3", "side": 1}"#).unwrap_err().contains("expected a whole number"));
        // beyond the field's type: saturated, for the field's own range check to refuse
        assert_eq!(read(r#"{"index": 0, "side": 1e12}"#).unwrap().side, u32::MAX);
        assert_eq!(read(r#"{"index": 0, "ms": 1e30, "side": 1}"#).unwrap().ms, Some(i64::MAX));
    }
}
