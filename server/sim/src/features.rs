//! The six base features of Appendix B, raw and normalised.

use crate::scene::TABLE_TOP_Z;
use crate::state::State;
use std::fmt;
use std::str::FromStr;

/// Cap of the laptop distance (m).
pub const LAPTOP_CAP: f64 = 0.8;
/// Cap of the human distance (m).
pub const HUMAN_CAP: f64 = 1.0;
/// Cap of the stove distance (m).
pub const STOVE_CAP: f64 = 0.8;

/// A hand-crafted base feature phi(s).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum BaseFeature {
    /// Height of the end-effector above the table surface (m).
    Table,
    /// Planar (XY) distance from the end-effector to the laptop, capped at 0.8 m.
    Laptop,
    /// Planar (XY) distance from the end-effector to the human, capped at 1.0 m.
    Human,
    /// Cosine between the EE x axis (the utensil's pointing direction) and the direction from the
    /// EE to the human: 1 pointing at the human, -1 pointing away.
    Point,
    /// World-z component of the EE x axis (the cup's upright axis): 1 upright.
    CupAngle,
    /// Planar (XY) distance from the end-effector to the stove, capped at 0.8 m.
    Stove,
}

fn xy_distance(a: &[f32; 3], b: &[f32; 3]) -> f64 {
    let dx = a[0] as f64 - b[0] as f64;
    let dy = a[1] as f64 - b[1] as f64;
    dx.hypot(dy)
}

impl BaseFeature {
    /// Every base feature.
    pub const ALL: [BaseFeature; 6] = [
        BaseFeature::Table,
        BaseFeature::Laptop,
        BaseFeature::Human,
        BaseFeature::Point,
        BaseFeature::CupAngle,
        BaseFeature::Stove,
    ];

    /// The feature's name as the paper and the CSV columns write it.
    pub fn name(self) -> &'static str {
        match self {
            BaseFeature::Table => "table",
            BaseFeature::Laptop => "laptop",
            BaseFeature::Human => "human",
            BaseFeature::Point => "point",
            BaseFeature::CupAngle => "cup_angle",
            BaseFeature::Stove => "stove",
        }
    }

    /// The raw (unnormalised) value of the feature in a state.
    pub fn raw(self, s: &State) -> f64 {
        let ee = &s.ee_position;
        match self {
            BaseFeature::Table => ee[2] as f64 - TABLE_TOP_Z,
            BaseFeature::Laptop => xy_distance(ee, &s.laptop).min(LAPTOP_CAP),
            BaseFeature::Human => xy_distance(ee, &s.human).min(HUMAN_CAP),
            BaseFeature::Stove => xy_distance(ee, &s.stove).min(STOVE_CAP),
            BaseFeature::CupAngle => s.rotation(2, 0),
            BaseFeature::Point => {
                let x = [s.rotation(0, 0), s.rotation(1, 0), s.rotation(2, 0)];
                let d = [0, 1, 2].map(|i| s.human[i] as f64 - ee[i] as f64);
                let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                if n == 0.0 {
                    // At the human's own position no direction exists; neither towards nor away.
                    0.0
                } else {
                    (x[0] * d[0] + x[1] * d[1] + x[2] * d[2]) / n
                }
            }
        }
    }
}

impl fmt::Display for BaseFeature {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not one of the six base features.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown feature `{0}` (expected one of table, laptop, human, point, cup_angle, stove)")]
pub struct UnknownFeature(pub String);

impl FromStr for BaseFeature {
    type Err = UnknownFeature;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        BaseFeature::ALL.into_iter().find(|f| f.name() == s).ok_or_else(|| UnknownFeature(s.to_string()))
    }
}

/// The observed range of a feature over a state set, used to normalise it to `[0, 1]`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FeatureRange {
    /// Smallest raw value in the set.
    pub min: f64,
    /// Largest raw value in the set.
    pub max: f64,
}

impl FeatureRange {
    /// The range of a sequence of raw values; `None` when it is empty.
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<FeatureRange> {
        values.into_iter().fold(None, |r, v| match r {
            None => Some(FeatureRange { min: v, max: v }),
            Some(FeatureRange { min, max }) => Some(FeatureRange { min: min.min(v), max: max.max(v) }),
        })
    }

    /// Maps a raw value to `[0, 1]` by this range (values outside the range map outside `[0, 1]`,
    /// as they do for states that were not in the set). A degenerate range maps everything to 0.
    pub fn normalize(&self, raw: f64) -> f64 {
        let span = self.max - self.min;
        if span > 0.0 { (raw - self.min) / span } else { 0.0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state_at(ee: [f32; 3]) -> State {
        State {
            ee_position: ee,
            ee_rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            laptop: [-0.5, -0.3, -0.1],
            stove: [0.5, -0.4, -0.1],
            human: [0.1, -1.1, 0.35],
            context: [0.0, 0.0],
        }
    }

    #[test]
    fn distances_by_hand_and_at_their_caps() {
        // EE 0.3 m in x and 0.4 m in y from the laptop: 0.5 m, z ignored.
        let s = state_at([-0.2, 0.1, 0.4]);
        assert!((BaseFeature::Laptop.raw(&s) - 0.5).abs() < 1e-6);
        // Far from the laptop: capped at 0.8.
        let far = state_at([0.7, 0.2, 0.0]);
        assert_eq!(BaseFeature::Laptop.raw(&far), LAPTOP_CAP);
        // Stove: 0.3, 0.4 => 0.5; far away capped at 0.8.
        let s = state_at([0.2, 0.0, 0.0]);
        assert!((BaseFeature::Stove.raw(&s) - 0.5).abs() < 1e-6);
        assert_eq!(BaseFeature::Stove.raw(&state_at([-0.6, 0.2, 0.0])), STOVE_CAP);
        // Human: 0.6, 0.8 => 1.0 exactly at the cap; nearer is below.
        let s = state_at([0.7, -0.3, 0.0]);
        assert!((BaseFeature::Human.raw(&s) - 1.0).abs() < 1e-6);
        let s = state_at([0.1, -0.7, 0.0]);
        assert!((BaseFeature::Human.raw(&s) - 0.4).abs() < 1e-6);
        assert_eq!(BaseFeature::Human.raw(&state_at([-0.8, 0.3, 0.0])), HUMAN_CAP);
    }

    #[test]
    fn table_is_height_above_the_surface() {
        let s = state_at([0.0, -0.4, 0.25]);
        assert!((BaseFeature::Table.raw(&s) - 0.35).abs() < 1e-6);
    }

    #[test]
    fn cup_angle_is_world_z_of_the_ee_x_axis() {
        let mut s = state_at([0.0, -0.4, 0.2]);
        assert_eq!(BaseFeature::CupAngle.raw(&s), 0.0);
        // EE x axis pointing straight up: rotation about y by -90 degrees, column 0 = (0, 0, 1).
        s.ee_rotation = [0.0, 0.0, -1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0];
        assert_eq!(BaseFeature::CupAngle.raw(&s), 1.0);
        s.ee_rotation = [0.0, 0.0, 1.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0];
        assert_eq!(BaseFeature::CupAngle.raw(&s), -1.0);
    }

    #[test]
    fn point_is_one_towards_the_human_and_minus_one_away() {
        // EE at the human's height, 0.5 m in +y of it, x axis along -y.
        let mut s = state_at([0.1, -0.6, 0.35]);
        s.ee_rotation = [0.0, -1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0];
        assert!((BaseFeature::Point.raw(&s) - 1.0).abs() < 1e-6);
        s.ee_rotation = [0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0];
        assert!((BaseFeature::Point.raw(&s) + 1.0).abs() < 1e-6);
        // Perpendicular: x axis along world x.
        s.ee_rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        assert!(BaseFeature::Point.raw(&s).abs() < 1e-6);
        // 45 degrees off: x axis (0, -1, 1)/sqrt2 towards a human straight along -y.
        let h = std::f32::consts::FRAC_1_SQRT_2;
        s.ee_rotation = [0.0, 1.0, 0.0, -h, 0.0, h, h, 0.0, h];
        assert!((BaseFeature::Point.raw(&s) - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-6);
    }

    #[test]
    fn names_parse_back() {
        for f in BaseFeature::ALL {
            assert_eq!(f.name().parse::<BaseFeature>(), Ok(f));
        }
        assert!("Stove".parse::<BaseFeature>().is_err());
    }

    #[test]
    fn normalisation_maps_the_range_onto_unit_interval() {
        let r = FeatureRange::of([0.2, 0.8, 0.5]).unwrap();
        assert_eq!(r, FeatureRange { min: 0.2, max: 0.8 });
        assert_eq!(r.normalize(0.2), 0.0);
        assert_eq!(r.normalize(0.8), 1.0);
        assert!((r.normalize(0.5) - 0.5).abs() < 1e-12);
        assert_eq!(FeatureRange::of([]), None);
        assert_eq!(FeatureRange { min: 1.0, max: 1.0 }.normalize(1.0), 0.0);
    }
}
