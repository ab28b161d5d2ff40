//! The seven ground-truth calibrated feature functions of Appendix C.1.2.
//!
//! Each maps a normalised base feature `phi` and one context value `c` (both expected in
//! `[0, 1]`) to a calibrated value in `[0, 1]`; higher means the feature is better respected.
//! They stand in for a person's preferences in the simulated experiments.

use crate::env::ContextElement;
use crate::features::BaseFeature;
use std::f64::consts::PI;
use std::fmt;

/// Gaussian bump `N / (2 pi sigma^2) * exp(-((phi - mu_phi)^2 + (c - mu_c)^2) / (2 sigma^2)) + b`.
pub fn gaussian(phi: f64, c: f64, sigma: f64, mu_phi: f64, mu_c: f64, n: f64, b: f64) -> f64 {
    let s2 = sigma * sigma;
    n / (2.0 * PI * s2) * (-((phi - mu_phi).powi(2) + (c - mu_c).powi(2)) / (2.0 * s2)).exp() + b
}

/// Logistic `L / (1 + e^(-k (phi - mu))) + b`.
pub fn logistic(phi: f64, l: f64, k: f64, mu: f64, b: f64) -> f64 {
    l / (1.0 + (-k * (phi - mu)).exp()) + b
}

/// Bowl `N_phi (phi - mu_phi)^2 + N_c (c - mu_c)^2 + b`.
pub fn bowl(phi: f64, c: f64, n_phi: f64, n_c: f64, mu_phi: f64, mu_c: f64, b: f64) -> f64 {
    n_phi * (phi - mu_phi).powi(2) + n_c * (c - mu_c).powi(2) + b
}

/// The paper's modified logistic, exactly as printed: `L / (1 + e^(-k) * (phi - mu)) + b`.
///
/// The exponential multiplies the shifted input instead of taking it as its exponent. With the
/// published parameters this form stays within range on `phi` in `[0, 1]` (its pole lies outside),
/// where the ordinary logistic would not reproduce the paper's surfaces.
pub fn modified_logistic(phi: f64, l: f64, k: f64, mu: f64, b: f64) -> f64 {
    l / (1.0 + (-k).exp() * (phi - mu)) + b
}

fn unit(x: f64) -> f64 {
    x.clamp(0.0, 1.0)
}

/// A ground-truth calibrated feature: which base feature, reshaped by which context element.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum GroundTruthFeature {
    /// Stove heat -> `stove`.
    Stove,
    /// Block weight -> `table`.
    Table,
    /// Block weight -> `laptop`.
    LaptopByWeight,
    /// Cup fullness -> `cup_angle`.
    CupAngle,
    /// Cup fullness -> `laptop`.
    LaptopByFullness,
    /// Utensil sharpness -> `human`.
    Human,
    /// Utensil sharpness -> `point`.
    Point,
}

impl GroundTruthFeature {
    /// All seven.
    pub const ALL: [GroundTruthFeature; 7] = [
        GroundTruthFeature::Stove,
        GroundTruthFeature::Table,
        GroundTruthFeature::LaptopByWeight,
        GroundTruthFeature::CupAngle,
        GroundTruthFeature::LaptopByFullness,
        GroundTruthFeature::Human,
        GroundTruthFeature::Point,
    ];

    /// The base feature it reshapes.
    pub fn base_feature(self) -> BaseFeature {
        match self {
            GroundTruthFeature::Stove => BaseFeature::Stove,
            GroundTruthFeature::Table => BaseFeature::Table,
            GroundTruthFeature::LaptopByWeight | GroundTruthFeature::LaptopByFullness => BaseFeature::Laptop,
            GroundTruthFeature::CupAngle => BaseFeature::CupAngle,
            GroundTruthFeature::Human => BaseFeature::Human,
            GroundTruthFeature::Point => BaseFeature::Point,
        }
    }

    /// The context element that reshapes it.
    pub fn context(self) -> ContextElement {
        match self {
            GroundTruthFeature::Stove => ContextElement::Heat,
            GroundTruthFeature::Table | GroundTruthFeature::LaptopByWeight => ContextElement::Weight,
            GroundTruthFeature::CupAngle | GroundTruthFeature::LaptopByFullness => ContextElement::Fullness,
            GroundTruthFeature::Human | GroundTruthFeature::Point => ContextElement::Sharpness,
        }
    }

    /// Name used in CSV columns (`gt_<name>`): the base feature's name.
    pub fn name(self) -> &'static str {
        self.base_feature().name()
    }

    /// The calibrated value for normalised base feature `phi` and context value `c`.
    pub fn value(self, phi: f64, c: f64) -> f64 {
        match self {
            GroundTruthFeature::Stove => {
                if c == 0.0 {
                    1.0
                } else {
                    unit(bowl(phi, c, 1.0, 2.0, -1.0, 1.0, -3.0))
                }
            }
            // The bowl is never negative, so only the upper clamp applies (as printed).
            GroundTruthFeature::Table => bowl(phi, c, 1.8, 1.5, 1.0, 1.0, 0.0).min(1.0),
            GroundTruthFeature::LaptopByWeight => {
                if c == 0.0 || phi >= 1.0 {
                    1.0
                } else {
                    unit(bowl(phi, c, 2.5, 2.5, 0.0, 1.0, -1.0))
                }
            }
            GroundTruthFeature::CupAngle => {
                if c == 0.0 || phi >= 1.0 {
                    1.0
                } else {
                    unit(modified_logistic(phi, -2.0, -1.1, 2.0, -0.65) + bowl(phi, c, 0.5, 1.2, -0.2, 1.0, -1.0))
                }
            }
            GroundTruthFeature::LaptopByFullness => {
                if c == 0.0 || phi >= 1.0 {
                    1.0
                } else {
                    unit(bowl(phi, c, 2.0, 1.5, 0.0, 1.0, -1.5))
                }
            }
            GroundTruthFeature::Human => {
                if phi >= 1.0 {
                    1.0
                } else {
                    unit(gaussian(phi, c, 0.2, 1.0, 0.0, 6.0, -0.55) + modified_logistic(phi, -2.0, -1.1, 2.0, -0.4))
                }
            }
            GroundTruthFeature::Point => {
                if phi < 1.0 / 3.0 {
                    1.0
                } else {
                    unit(modified_logistic(phi, 0.2, -1.0, 0.5, 0.0) + gaussian(phi, c, 0.5, 0.4, 0.0, 2.0, -0.5))
                }
            }
        }
    }
}

impl fmt::Display for GroundTruthFeature {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({} -> {})", self.name(), self.context().name(), self.base_feature().name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use GroundTruthFeature as G;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn base_functions_by_hand() {
        // Gaussian at its peak: N / (2 pi sigma^2) + b.
        assert!(close(gaussian(1.0, 0.0, 0.2, 1.0, 0.0, 6.0, -0.55), 6.0 / (2.0 * PI * 0.04) - 0.55));
        // one sigma away in phi: factor e^(-1/2)
        let g = gaussian(0.8, 0.0, 0.2, 1.0, 0.0, 6.0, 0.0);
        assert!(close(g, 6.0 / (2.0 * PI * 0.04) * (-0.5f64).exp()));
        assert!(close(logistic(0.5, 2.0, 3.0, 0.5, 1.0), 2.0));
        assert!(close(bowl(0.5, 0.25, 2.0, 4.0, 0.0, 1.0, -1.0), 2.0 * 0.25 + 4.0 * 0.5625 - 1.0));
        // X(0; -2, -1.1, 2, -0.65) = -2 / (1 + e^1.1 * (-2)) - 0.65
        let e = 1.1f64.exp();
        assert!(close(modified_logistic(0.0, -2.0, -1.1, 2.0, -0.65), -2.0 / (1.0 - 2.0 * e) - 0.65));
        // the printed form, not the ordinary logistic
        assert!(!close(modified_logistic(0.3, 1.0, 2.0, 0.5, 0.0), logistic(0.3, 1.0, 2.0, 0.5, 0.0)));
    }

    #[test]
    fn stove_by_hand_and_at_zero_heat() {
        assert_eq!(G::Stove.value(0.0, 0.0), 1.0);
        assert_eq!(G::Stove.value(0.3, 0.0), 1.0);
        // (1+1)^2 + 2 (1-1)^2 - 3 = 1
        assert!(close(G::Stove.value(1.0, 1.0), 1.0));
        // (0.5+1)^2 + 2 (0.5)^2 - 3 = 2.25 + 0.5 - 3 = -0.25 -> 0
        assert_eq!(G::Stove.value(0.5, 0.5), 0.0);
        // (0.8+1)^2 + 2 (0.2)^2 - 3 = 3.24 + 0.08 - 3 = 0.32
        assert!(close(G::Stove.value(0.8, 0.8), 0.32));
    }

    #[test]
    fn table_by_hand() {
        // 1.8 (0.5-1)^2 + 1.5 (0.8-1)^2 = 0.45 + 0.06
        assert!(close(G::Table.value(0.5, 0.8), 0.51));
        assert_eq!(G::Table.value(0.0, 0.0), 1.0);
        assert_eq!(G::Table.value(1.0, 1.0), 0.0);
    }

    #[test]
    fn laptop_variants_by_hand_and_at_their_edges() {
        // weight: 2.5 * 0.36 + 2.5 * 0.04 - 1 = 0.9 + 0.1 - 1 = 0
        assert!(close(G::LaptopByWeight.value(0.6, 0.8), 0.0));
        // 2.5 * 0.64 + 2.5 * 0.09 - 1 = 1.6 + 0.225 - 1 = 0.825
        assert!(close(G::LaptopByWeight.value(0.8, 0.7), 0.825));
        assert_eq!(G::LaptopByWeight.value(0.1, 0.0), 1.0);
        assert_eq!(G::LaptopByWeight.value(1.0, 0.9), 1.0);
        assert_eq!(G::LaptopByWeight.value(1.2, 0.9), 1.0);
        // fullness: 2 * 0.64 + 1.5 * 0.04 - 1.5 = 1.28 + 0.06 - 1.5 < 0 -> 0
        assert_eq!(G::LaptopByFullness.value(0.8, 0.8), 0.0);
        // 2 * 0.81 + 1.5 * 0.25 - 1.5 = 1.62 + 0.375 - 1.5 = 0.495
        assert!(close(G::LaptopByFullness.value(0.9, 0.5), 0.495));
        assert_eq!(G::LaptopByFullness.value(0.2, 0.0), 1.0);
        assert_eq!(G::LaptopByFullness.value(1.0, 0.5), 1.0);
    }

    #[test]
    fn cup_angle_by_hand() {
        let e = 1.1f64.exp();
        // phi = 0.5, c = 0.01: X = -2 / (1 + e (0.5 - 2)) - 0.65; B = 0.5 (0.7)^2 + 1.2 (0.99)^2 - 1
        let x = -2.0 / (1.0 + e * (0.5 - 2.0)) - 0.65;
        let b = 0.5 * 0.49 + 1.2 * 0.99f64.powi(2) - 1.0;
        assert!(close(G::CupAngle.value(0.5, 0.01), x + b));
        assert!((x + b - 0.3415).abs() < 1e-3);
        assert_eq!(G::CupAngle.value(0.5, 0.0), 1.0);
        assert_eq!(G::CupAngle.value(1.0, 1.0), 1.0);
        // a full cup held sideways is not acceptable
        assert_eq!(G::CupAngle.value(0.5, 1.0), 0.0);
    }

    #[test]
    fn human_by_hand() {
        assert_eq!(G::Human.value(1.0, 1.0), 1.0);
        // far from the peak the Gaussian vanishes: value ~ X - 0.55 clamps to 0 at phi = 0
        assert_eq!(G::Human.value(0.0, 1.0), 0.0);
        let e = 1.1f64.exp();
        let phi = 0.9;
        let c = 0.1;
        let want =
            6.0 / (2.0 * PI * 0.04) * (-(0.01 + 0.01) / 0.08f64).exp() - 0.55 + (-2.0 / (1.0 + e * (phi - 2.0)) - 0.4);
        assert!(close(G::Human.value(phi, c), want.clamp(0.0, 1.0)));
    }

    #[test]
    fn point_by_hand_and_below_a_third() {
        assert_eq!(G::Point.value(0.0, 1.0), 1.0);
        assert_eq!(G::Point.value(0.33, 1.0), 1.0);
        let e = 1.0f64.exp();
        let (phi, c) = (0.6, 0.5);
        let want =
            0.2 / (1.0 + e * (phi - 0.5)) + 2.0 / (2.0 * PI * 0.25) * (-((0.2f64).powi(2) + 0.25) / 0.5).exp() - 0.5;
        assert!(close(G::Point.value(phi, c), want.clamp(0.0, 1.0)));
        assert!(want > 0.0 && want < 1.0);
        // pointing straight at the human with a sharp utensil is the worst case
        assert_eq!(G::Point.value(1.0, 1.0), 0.0);
    }

    #[test]
    fn every_function_stays_in_unit_range_on_the_unit_square() {
        for g in G::ALL {
            for i in 0..=100 {
                for j in 0..=100 {
                    let v = g.value(i as f64 / 100.0, j as f64 / 100.0);
                    assert!((0.0..=1.0).contains(&v) && v.is_finite(), "{g:?} at ({i}, {j}) = {v}");
                }
            }
        }
    }
}
