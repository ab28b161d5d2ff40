//! The tabletop scene: where the table, laptop, stove, human and the robot's mount are.
//!
//! The paper fixes these positions but does not publish them. They are chosen, in the robot base
//! frame (x to the robot's right, y away from the front of the table is negative, z up), so that
//! every capped distance feature varies over the sampled workspace:
//!
//! | object | position (m) | shape |
//! |---|---|---|
//! | table top | z = -0.10, x in [-1.0, 1.0], y in [-0.85, 0.15] | 4 cm slab; the robot stands near its back edge |
//! | laptop | (-0.45, -0.25, -0.10) | 0.34 x 0.24 x 0.02 base, 0.23 m screen at its far edge |
//! | stove | (0.45, -0.45, -0.10) | 0.32 x 0.32 x 0.06 box |
//! | human | (0.10, -1.00, 0.35) | standing at the table's front edge; body capsule r = 0.18 from the floor (z = -0.85) to 0.55, head ball r = 0.11 at 0.75 |
//! | mount | (0, 0, -0.10) to (0, 0, 0.15675) | capsule r = 0.06 under joint 1 |
//!
//! The laptop and stove positions are the centres of their footprints on the table top; the
//! human's position is a point on the torso axis at chest height, which is what the `point` feature
//! aims at. Every state carries these positions (they are constant across states).

use crate::geometry::Vec3;

/// Height of the table surface in the robot base frame (m). Not part of the state.
pub const TABLE_TOP_Z: f64 = -0.10;
/// Height of the floor under the table (m), for the human's body.
pub const FLOOR_Z: f64 = -0.85;

/// An axis-aligned box given by its centre and half extents (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Block {
    /// Centre of the box.
    pub center: Vec3,
    /// Half extents along x, y, z.
    pub half_extents: Vec3,
}

/// A capsule: the points within `radius` of the segment `a`-`b`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capsule {
    /// One end of the core segment.
    pub a: Vec3,
    /// The other end.
    pub b: Vec3,
    /// Radius (m).
    pub radius: f64,
}

/// The fixed scene. One value, [`Scene::TABLETOP`], is used everywhere; it is a type so that the
/// renderer and the collision checker read the same numbers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scene {
    /// The table's top slab.
    pub table: Block,
    /// Laptop position (footprint centre on the table).
    pub laptop: Vec3,
    /// The laptop's base.
    pub laptop_base: Block,
    /// The laptop's open screen.
    pub laptop_screen: Block,
    /// Stove position (footprint centre on the table).
    pub stove: Vec3,
    /// The stove's body.
    pub stove_body: Block,
    /// Human position (torso axis, chest height).
    pub human: Vec3,
    /// The human's body from the floor to the shoulders.
    pub human_body: Capsule,
    /// The human's head: centre and radius.
    pub human_head: (Vec3, f64),
    /// The pedestal and base of the robot, from the table to joint 1.
    pub mount: Capsule,
}

impl Scene {
    /// The scene of every environment.
    pub const TABLETOP: Scene = {
        let laptop = Vec3::new(-0.45, -0.25, TABLE_TOP_Z);
        let stove = Vec3::new(0.45, -0.45, TABLE_TOP_Z);
        let human = Vec3::new(0.10, -1.00, 0.35);
        Scene {
            table: Block { center: Vec3::new(0.0, -0.35, TABLE_TOP_Z - 0.02), half_extents: Vec3::new(1.0, 0.5, 0.02) },
            laptop,
            laptop_base: Block {
                center: Vec3::new(laptop.x, laptop.y, TABLE_TOP_Z + 0.01),
                half_extents: Vec3::new(0.17, 0.12, 0.01),
            },
            laptop_screen: Block {
                center: Vec3::new(laptop.x, laptop.y + 0.115, TABLE_TOP_Z + 0.02 + 0.115),
                half_extents: Vec3::new(0.17, 0.006, 0.115),
            },
            stove,
            stove_body: Block {
                center: Vec3::new(stove.x, stove.y, TABLE_TOP_Z + 0.03),
                half_extents: Vec3::new(0.16, 0.16, 0.03),
            },
            human,
            human_body: Capsule {
                a: Vec3::new(human.x, human.y, FLOOR_Z + 0.18),
                b: Vec3::new(human.x, human.y, 0.55),
                radius: 0.18,
            },
            human_head: (Vec3::new(human.x, human.y, 0.75), 0.11),
            mount: Capsule { a: Vec3::new(0.0, 0.0, TABLE_TOP_Z), b: Vec3::new(0.0, 0.0, 0.15675), radius: 0.06 },
        }
    };

    /// A one-line-per-object description, printed with every dataset.
    pub fn describe(&self) -> String {
        let p = |v: Vec3| format!("({:.3}, {:.3}, {:.3})", v.x, v.y, v.z);
        format!(
            "table top z = {:.3} m; laptop {}; stove {}; human {}; robot base (0, 0, 0) on a mount from the table top",
            TABLE_TOP_Z,
            p(self.laptop),
            p(self.stove),
            p(self.human)
        )
    }
}

/// An object of the scene a study round can leave undrawn (Appendix D: "the irrelevant laptop
/// was not visualized" while the Utensil features were taught). Hiding is a matter of display
/// only: the collision model and every feature still see the object where it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum SceneObject {
    /// The laptop (base and screen).
    Laptop,
    /// The stove (body and hob, with its glow).
    Stove,
    /// The standing human (body and head).
    Human,
}

impl SceneObject {
    /// Every object that can be hidden.
    pub const ALL: [SceneObject; 3] = [SceneObject::Laptop, SceneObject::Stove, SceneObject::Human];

    /// As protocols write it.
    pub fn name(self) -> &'static str {
        match self {
            SceneObject::Laptop => "laptop",
            SceneObject::Stove => "stove",
            SceneObject::Human => "human",
        }
    }
}

/// A name that is not one of the scene's objects.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not an object of the scene (laptop, stove, human)")]
pub struct UnknownObject(pub String);

impl std::str::FromStr for SceneObject {
    type Err = UnknownObject;
    fn from_str(s: &str) -> Result<SceneObject, UnknownObject> {
        SceneObject::ALL.into_iter().find(|o| o.name() == s).ok_or_else(|| UnknownObject(s.to_string()))
    }
}
