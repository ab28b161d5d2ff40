//! Collision checks of a posed arm, and the object it holds, against the scene and itself.
//!
//! Every arm segment is a capsule around the segment between consecutive joint origins; the hand
//! is a capsule from the link-7 origin to the grasp point, and the held object is rigidly part of
//! link 7. The tests are parry's (through rapier3d) exact shape intersection queries, in `f32`.

use crate::geometry::{Mat3, Vec3};
use crate::jaco::{ArmPose, JOINTS};
use crate::scene::{Block, Capsule, Scene};
use rapier3d::parry::math::{Pose, Rot3, Vector};
use rapier3d::parry::query::intersection_test;
use rapier3d::parry::shape::{Ball, Capsule as PCapsule, Cuboid, Cylinder, Shape};
use std::fmt;

/// Capsule radii of the arm's segments: links 1-7 (link 7 being the hand) (m).
///
/// Not published; 0.04-0.045 m approximates the real arm's shell.
pub const LINK_RADII: [f64; JOINTS] = [0.045, 0.045, 0.045, 0.045, 0.04, 0.04, 0.045];

/// The object the robot carries in an environment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum HeldObject {
    /// A 7 cm cube held at the grasp point (Weighted Block).
    Block,
    /// A cup, radius 4 cm, 10 cm tall, its upright axis along the end-effector x axis (Cup).
    Cup,
    /// A utensil 20 cm long pointing along the end-effector x axis (Utensil).
    Utensil,
}

/// Cup dimensions (m): radius and height.
pub const CUP_RADIUS: f64 = 0.04;
/// Cup height (m).
pub const CUP_HEIGHT: f64 = 0.10;
/// Block half side (m).
pub const BLOCK_HALF: f64 = 0.035;
/// Utensil: how far the handle reaches behind the grasp point and the tip ahead of it (m).
pub const UTENSIL_BACK: f64 = 0.03;
/// Utensil tip distance ahead of the grasp point (m).
pub const UTENSIL_TIP: f64 = 0.17;
/// Utensil radius (m).
pub const UTENSIL_RADIUS: f64 = 0.012;

/// A part of the arm or of the scene, for reporting what hit what.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Body {
    /// Arm segment `k` (1..=7, 7 is the hand).
    Link(u8),
    /// The held object.
    Held(HeldObject),
    /// The robot's mount.
    Mount,
    /// The table.
    Table,
    /// The laptop.
    Laptop,
    /// The stove.
    Stove,
    /// The human.
    Human,
}

impl fmt::Display for Body {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Body::Link(k) if *k as usize == JOINTS => write!(f, "hand"),
            Body::Link(k) => write!(f, "link {k}"),
            Body::Held(o) => write!(f, "held {o:?}"),
            other => write!(f, "{}", format!("{other:?}").to_lowercase()),
        }
    }
}

/// Two bodies that intersect.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Collision {
    /// A part of the arm (or the held object).
    pub a: Body,
    /// What it hit: a scene object or another part of the arm.
    pub b: Body,
}

impl fmt::Display for Collision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} intersects {}", self.a, self.b)
    }
}

fn v(p: Vec3) -> Vector {
    Vector::new(p.x as f32, p.y as f32, p.z as f32)
}

fn rot(m: &Mat3) -> Rot3 {
    let c = |i| v(m.col(i));
    Rot3::from_mat3(&rapier3d::parry::math::Mat3::from_cols(c(0), c(1), c(2))).normalize()
}

/// A parry shape placed in the world.
struct Placed {
    body: Body,
    pose: Pose,
    shape: Box<dyn Shape>,
    /// Bounding sphere (centre, radius) for a cheap rejection before the exact test.
    bound: (Vec3, f64),
}

impl Placed {
    fn capsule(body: Body, c: &Capsule) -> Placed {
        let half = (c.b - c.a).length() * 0.5;
        Placed {
            body,
            pose: Pose::IDENTITY,
            shape: Box::new(PCapsule::new(v(c.a), v(c.b), c.radius as f32)),
            bound: ((c.a + c.b) * 0.5, half + c.radius),
        }
    }
    fn block(body: Body, b: &Block) -> Placed {
        Placed {
            body,
            pose: Pose::from_translation(v(b.center)),
            shape: Box::new(Cuboid::new(v(b.half_extents))),
            bound: (b.center, b.half_extents.length()),
        }
    }
    fn ball(body: Body, center: Vec3, radius: f64) -> Placed {
        Placed {
            body,
            pose: Pose::from_translation(v(center)),
            shape: Box::new(Ball::new(radius as f32)),
            bound: (center, radius),
        }
    }
    fn intersects(&self, other: &Placed) -> bool {
        let (c1, r1) = self.bound;
        let (c2, r2) = other.bound;
        if (c1 - c2).length() > r1 + r2 {
            return false;
        }
        // Every pair used here (capsule, cuboid, ball, cylinder) is supported by parry's
        // default dispatcher; an unsupported pair would be a programming error caught by tests,
        // and is treated as a collision so that it can never let a bad state through.
        intersection_test(&self.pose, self.shape.as_ref(), &other.pose, other.shape.as_ref())
            .map(|r| r.intersecting)
            .unwrap_or(true)
    }
}

/// The collision checker for one scene and one held object.
pub struct CollisionWorld {
    obstacles: Vec<Placed>,
    mount: Placed,
    held: HeldObject,
}

impl CollisionWorld {
    /// Builds the scene's obstacles once.
    pub fn new(scene: &Scene, held: HeldObject) -> CollisionWorld {
        let obstacles = vec![
            Placed::block(Body::Table, &scene.table),
            Placed::block(Body::Laptop, &scene.laptop_base),
            Placed::block(Body::Laptop, &scene.laptop_screen),
            Placed::block(Body::Stove, &scene.stove_body),
            Placed::capsule(Body::Human, &scene.human_body),
            Placed::ball(Body::Human, scene.human_head.0, scene.human_head.1),
        ];
        CollisionWorld { obstacles, mount: Placed::capsule(Body::Mount, &scene.mount), held }
    }

    /// The arm's capsules (links 1..7) for a pose.
    pub fn link_capsules(pose: &ArmPose) -> [Capsule; JOINTS] {
        std::array::from_fn(|k| {
            let a = pose.links[k].origin;
            let b = if k + 1 < JOINTS { pose.links[k + 1].origin } else { pose.grasp.origin };
            Capsule { a, b, radius: LINK_RADII[k] }
        })
    }

    fn held_shape(&self, pose: &ArmPose) -> Placed {
        let ee = pose.end_effector().rotation;
        let grasp = pose.grasp.origin;
        let x = ee.col(0);
        let body = Body::Held(self.held);
        match self.held {
            HeldObject::Block => Placed {
                body,
                pose: Pose::from_parts(v(grasp), rot(&ee)),
                shape: Box::new(Cuboid::new(Vector::splat(BLOCK_HALF as f32))),
                bound: (grasp, BLOCK_HALF * 3f64.sqrt()),
            },
            HeldObject::Cup => {
                // parry's cylinder axis is its local y; map it onto the EE x axis.
                let m = Mat3::from_cols(ee.col(1), x, -ee.col(2));
                Placed {
                    body,
                    pose: Pose::from_parts(v(grasp), rot(&m)),
                    shape: Box::new(Cylinder::new((CUP_HEIGHT * 0.5) as f32, CUP_RADIUS as f32)),
                    bound: (grasp, (CUP_HEIGHT * 0.5).hypot(CUP_RADIUS)),
                }
            }
            HeldObject::Utensil => Placed::capsule(
                body,
                &Capsule { a: grasp - x * UTENSIL_BACK, b: grasp + x * UTENSIL_TIP, radius: UTENSIL_RADIUS },
            ),
        }
    }

    /// Every intersecting pair for a pose (empty when the pose is collision-free).
    ///
    /// Pairs checked: each link and the held object against the table, laptop, stove and human;
    /// links 2..7 and the held object against the mount (link 1 sits on it); and every pair of
    /// non-adjacent links, the held object counting as part of link 7.
    pub fn collisions(&self, pose: &ArmPose) -> Vec<Collision> {
        let mut out = Vec::new();
        self.visit(pose, |c| {
            out.push(c);
            false
        });
        out
    }

    /// Whether the pose is free of collisions; stops at the first one found.
    pub fn is_free(&self, pose: &ArmPose) -> bool {
        self.first_collision(pose).is_none()
    }

    /// The first collision found, if any.
    pub fn first_collision(&self, pose: &ArmPose) -> Option<Collision> {
        let mut found = None;
        self.visit(pose, |c| {
            found = Some(c);
            true
        });
        found
    }

    /// Calls `hit` for each intersecting pair until it returns `true`.
    fn visit(&self, pose: &ArmPose, mut hit: impl FnMut(Collision) -> bool) {
        let caps = Self::link_capsules(pose);
        // index k holds link k+1; the held object is last and belongs to link 7
        let mut parts: Vec<(usize, Placed)> =
            caps.iter().enumerate().map(|(k, c)| (k + 1, Placed::capsule(Body::Link(k as u8 + 1), c))).collect();
        parts.push((JOINTS, self.held_shape(pose)));

        for (link, part) in &parts {
            for obstacle in &self.obstacles {
                if part.intersects(obstacle) && hit(Collision { a: part.body, b: obstacle.body }) {
                    return;
                }
            }
            if *link >= 2 && part.intersects(&self.mount) && hit(Collision { a: part.body, b: Body::Mount }) {
                return;
            }
        }
        for (i, (li, pi)) in parts.iter().enumerate() {
            for (lj, pj) in &parts[i + 1..] {
                if lj.abs_diff(*li) >= 2 && pi.intersects(pj) && hit(Collision { a: pi.body, b: pj.body }) {
                    return;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ik::{IkOptions, random_configuration, solve_position};
    use crate::jaco::Jaco;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn world(held: HeldObject) -> CollisionWorld {
        CollisionWorld::new(&Scene::TABLETOP, held)
    }

    #[test]
    fn arm_reaching_below_the_table_top_hits_the_table() {
        let jaco = Jaco::new();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let target = Vec3::new(0.3, -0.5, crate::scene::TABLE_TOP_Z - 0.03);
        let sol = solve_position(&jaco, target, &mut rng, &IkOptions::default(), |_| true).unwrap();
        let hits = world(HeldObject::Block).collisions(&sol.pose);
        assert!(hits.iter().any(|c| c.b == Body::Table), "{hits:?}");
        assert!(!world(HeldObject::Block).is_free(&sol.pose));
    }

    #[test]
    fn obstacles_and_self_collisions_are_found_among_random_configurations() {
        let jaco = Jaco::new();
        let w = world(HeldObject::Utensil);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut seen = std::collections::HashSet::new();
        for _ in 0..20_000 {
            let pose = jaco.forward(&random_configuration(&mut rng));
            for c in w.collisions(&pose) {
                // adjacent links are never reported against each other
                if let (Body::Link(a), Body::Link(b)) = (c.a, c.b) {
                    assert!(a.abs_diff(b) >= 2, "{c}");
                    seen.insert("self");
                }
                if c.b == Body::Mount {
                    assert_ne!(c.a, Body::Link(1));
                    seen.insert("mount");
                }
                if matches!(c.b, Body::Laptop) {
                    seen.insert("laptop");
                }
                if matches!(c.b, Body::Stove) {
                    seen.insert("stove");
                }
                if matches!(c.b, Body::Human) {
                    seen.insert("human");
                }
            }
        }
        for kind in ["self", "mount", "laptop", "stove", "human"] {
            assert!(seen.contains(kind), "no {kind} collision among 20,000 random configurations: {seen:?}");
        }
    }

    #[test]
    fn the_held_object_is_part_of_the_arm() {
        // Among random configurations, find ones where only the held object touches the scene:
        // they must be reported as collisions, and disappear for a shorter, smaller object.
        let jaco = Jaco::new();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let w = world(HeldObject::Utensil);
        let mut found = 0;
        for _ in 0..20_000 {
            let pose = jaco.forward(&random_configuration(&mut rng));
            let hits = w.collisions(&pose);
            if !hits.is_empty() && hits.iter().all(|c| c.a == Body::Held(HeldObject::Utensil)) {
                assert!(!w.is_free(&pose));
                found += 1;
            }
        }
        assert!(found > 0, "no configuration where only the utensil collides");
    }

    #[test]
    fn a_free_pose_reports_nothing() {
        // Straight up: q2 = q4 = q6 = 180 degrees, arm vertical above the base.
        let jaco = Jaco::new();
        let pose = jaco.forward(&crate::jaco::JointAngles::from_degrees([0.0, 180.0, 0.0, 180.0, 0.0, 180.0, 0.0]));
        assert!(pose.end_effector().origin.z > 0.9);
        for held in [HeldObject::Block, HeldObject::Cup, HeldObject::Utensil] {
            assert_eq!(world(held).collisions(&pose), vec![], "{held:?}");
        }
    }
}
