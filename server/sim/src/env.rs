//! The three environments of the paper and their context elements.

use crate::collision::HeldObject;
use crate::features::BaseFeature;
use crate::ground_truth::GroundTruthFeature;
use std::fmt;
use std::str::FromStr;

/// A contextual element of the state: a value in `[0, 1]` that reshapes some features.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum ContextElement {
    /// Stove heat (every environment's first context value).
    Heat,
    /// Weight of the carried block.
    Weight,
    /// Fullness of the carried cup.
    Fullness,
    /// Sharpness of the carried utensil.
    Sharpness,
}

impl ContextElement {
    /// Name as CSV columns write it (`ctx_<name>`).
    pub fn name(self) -> &'static str {
        match self {
            ContextElement::Heat => "heat",
            ContextElement::Weight => "weight",
            ContextElement::Fullness => "fullness",
            ContextElement::Sharpness => "sharpness",
        }
    }

    /// How many discrete values visualisation uses (Appendix B): heat 8, weight 16, fullness 6,
    /// sharpness 4.
    pub fn discrete_count(self) -> usize {
        match self {
            ContextElement::Heat => 8,
            ContextElement::Weight => 16,
            ContextElement::Fullness => 6,
            ContextElement::Sharpness => 4,
        }
    }

    /// The discrete values, evenly spaced in `[0, 1]` with both ends included.
    pub fn discrete_values(self) -> Vec<f64> {
        let n = self.discrete_count();
        (0..n).map(|k| k as f64 / (n - 1) as f64).collect()
    }
}

impl fmt::Display for ContextElement {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One of the paper's three manipulation environments.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Environment {
    /// The robot carries a block of variable weight.
    Block,
    /// The robot carries a cup of variable fullness.
    Cup,
    /// The robot carries a utensil of variable sharpness.
    Utensil,
}

impl Environment {
    /// All three.
    pub const ALL: [Environment; 3] = [Environment::Block, Environment::Cup, Environment::Utensil];

    /// Short name (`block`, `cup`, `utensil`).
    pub fn name(self) -> &'static str {
        match self {
            Environment::Block => "block",
            Environment::Cup => "cup",
            Environment::Utensil => "utensil",
        }
    }

    /// The paper's title for it.
    pub fn title(self) -> &'static str {
        match self {
            Environment::Block => "Weighted Block",
            Environment::Cup => "Cup",
            Environment::Utensil => "Utensil",
        }
    }

    /// The three task-relevant base features, in the order of the paper.
    pub fn features(self) -> [BaseFeature; 3] {
        match self {
            Environment::Block => [BaseFeature::Stove, BaseFeature::Laptop, BaseFeature::Table],
            Environment::Cup => [BaseFeature::Stove, BaseFeature::Laptop, BaseFeature::CupAngle],
            Environment::Utensil => [BaseFeature::Stove, BaseFeature::Human, BaseFeature::Point],
        }
    }

    /// The two context elements, in state order: stove heat, then the held object's property.
    pub fn context_elements(self) -> [ContextElement; 2] {
        match self {
            Environment::Block => [ContextElement::Heat, ContextElement::Weight],
            Environment::Cup => [ContextElement::Heat, ContextElement::Fullness],
            Environment::Utensil => [ContextElement::Heat, ContextElement::Sharpness],
        }
    }

    /// Index (0 or 1) of a context element in this environment's state, if it has it.
    pub fn context_index(self, element: ContextElement) -> Option<usize> {
        self.context_elements().iter().position(|&e| e == element)
    }

    /// The ground-truth calibrated feature for each of [`Environment::features`], same order.
    pub fn ground_truth(self) -> [GroundTruthFeature; 3] {
        use GroundTruthFeature as G;
        match self {
            Environment::Block => [G::Stove, G::LaptopByWeight, G::Table],
            Environment::Cup => [G::Stove, G::LaptopByFullness, G::CupAngle],
            Environment::Utensil => [G::Stove, G::Human, G::Point],
        }
    }

    /// The object the robot holds.
    pub fn held_object(self) -> HeldObject {
        match self {
            Environment::Block => HeldObject::Block,
            Environment::Cup => HeldObject::Cup,
            Environment::Utensil => HeldObject::Utensil,
        }
    }
}

impl fmt::Display for Environment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not one of the three environments.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown environment `{0}` (expected block, cup or utensil)")]
pub struct UnknownEnvironment(pub String);

impl FromStr for Environment {
    type Err = UnknownEnvironment;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Environment::ALL.into_iter().find(|e| e.name() == s).ok_or_else(|| UnknownEnvironment(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discrete_contexts_are_evenly_spaced_with_both_ends() {
        let heat = ContextElement::Heat.discrete_values();
        assert_eq!(heat.len(), 8);
        assert_eq!(heat[0], 0.0);
        assert_eq!(heat[7], 1.0);
        assert!((heat[1] - 1.0 / 7.0).abs() < 1e-15);
        assert_eq!(ContextElement::Weight.discrete_values().len(), 16);
        assert_eq!(ContextElement::Fullness.discrete_values().len(), 6);
        assert_eq!(ContextElement::Sharpness.discrete_values(), vec![0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0]);
    }

    #[test]
    fn each_ground_truth_matches_its_feature_and_an_own_context() {
        let mut seen = std::collections::HashSet::new();
        for env in Environment::ALL {
            for (f, g) in env.features().iter().zip(env.ground_truth()) {
                assert_eq!(g.base_feature(), *f);
                assert!(env.context_index(g.context()).is_some(), "{env}: {g:?}");
                seen.insert(g);
            }
            assert_eq!(env.context_elements()[0], ContextElement::Heat);
            assert_eq!(env.name().parse::<Environment>(), Ok(env));
        }
        assert_eq!(seen.len(), 7, "the seven ground-truth functions of Appendix C.1.2");
        assert!("kitchen".parse::<Environment>().is_err());
    }
}
