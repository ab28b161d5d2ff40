//! The Kinova Jaco 7-DoF arm (j2s7s300): forward kinematics and the geometric Jacobian.
//!
//! The model is the URDF chain of Kinova's description: every joint rotates about its own local
//! z axis after a fixed origin transform (translation, then URDF roll-pitch-yaw). The state's
//! end-effector frame is the link-7 frame (after joint 7, before the fixed hand offset), as in
//! earlier feature-learning work on this robot: its x axis is the cup's upright axis and the
//! utensil's pointing direction. The fixed 0.16 m hand offset locates the grasp point of the held
//! object.

use crate::geometry::{Frame, Vec3};
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Number of actuated joints.
pub const JOINTS: usize = 7;

/// One joint's fixed origin relative to the previous link frame.
#[derive(Clone, Copy, Debug)]
struct JointOrigin {
    xyz: [f64; 3],
    rpy: [f64; 3],
}

const ORIGINS: [JointOrigin; JOINTS] = [
    JointOrigin { xyz: [0.0, 0.0, 0.15675], rpy: [0.0, PI, 0.0] },
    JointOrigin { xyz: [0.0, 0.0016, -0.11875], rpy: [-FRAC_PI_2, 0.0, PI] },
    JointOrigin { xyz: [0.0, -0.205, 0.0], rpy: [-FRAC_PI_2, 0.0, 0.0] },
    JointOrigin { xyz: [0.0, 0.0, -0.205], rpy: [FRAC_PI_2, 0.0, PI] },
    JointOrigin { xyz: [0.0, 0.2073, -0.0114], rpy: [-FRAC_PI_2, 0.0, PI] },
    JointOrigin { xyz: [0.0, 0.0, -0.10375], rpy: [FRAC_PI_2, 0.0, PI] },
    JointOrigin { xyz: [0.0, 0.10375, 0.0], rpy: [-FRAC_PI_2, 0.0, PI] },
];

/// The fixed transform from the link-7 frame to the hand's grasp frame.
const HAND: JointOrigin = JointOrigin { xyz: [0.0, 0.0, -0.16], rpy: [PI, 0.0, FRAC_PI_2] };

/// Length of the hand, from the link-7 origin to the grasp point (m).
pub const HAND_LENGTH: f64 = 0.16;

/// Joint limits of the real robot (rad); `None` for continuous joints.
pub const JOINT_LIMITS: [Option<(f64, f64)>; JOINTS] = [
    None,
    Some((47.0 * PI / 180.0, 313.0 * PI / 180.0)),
    None,
    Some((30.0 * PI / 180.0, 330.0 * PI / 180.0)),
    None,
    Some((65.0 * PI / 180.0, 295.0 * PI / 180.0)),
    None,
];

fn origin_frame(o: &JointOrigin) -> Frame {
    Frame {
        rotation: crate::geometry::from_rpy(o.rpy[0], o.rpy[1], o.rpy[2]),
        origin: Vec3::new(o.xyz[0], o.xyz[1], o.xyz[2]),
    }
}

/// Joint angles in radians, `q1..q7`.
///
/// Continuous joints are kept in `[0, 2pi)` and limited joints inside their limits, the
/// convention of the robot's own driver (the reference pose is given in it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointAngles(pub [f64; JOINTS]);

impl JointAngles {
    /// Wraps continuous joints into `[0, 2pi)` and clamps limited joints into their limits.
    pub fn normalized(mut self) -> JointAngles {
        for (q, lim) in self.0.iter_mut().zip(JOINT_LIMITS) {
            *q = match lim {
                Some((lo, hi)) => q.clamp(lo, hi),
                None => q.rem_euclid(TAU),
            };
        }
        self
    }
    /// Whether every limited joint is inside its limits.
    pub fn within_limits(&self) -> bool {
        self.0.iter().zip(JOINT_LIMITS).all(|(q, lim)| match lim {
            Some((lo, hi)) => (lo..=hi).contains(q),
            None => q.is_finite(),
        })
    }
    /// Angles from degrees (the unit of the robot's driver and the facts file).
    pub fn from_degrees(deg: [f64; JOINTS]) -> JointAngles {
        JointAngles(deg.map(f64::to_radians))
    }
}

/// Every frame of the posed arm, in the robot base frame (= the world frame of the scene).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmPose {
    /// The link frames 1..7 (index 0 is link 1). Joint `i+1` rotates about `links[i]`'s z axis,
    /// and `links[i].origin` is that joint's position.
    pub links: [Frame; JOINTS],
    /// The grasp frame at the end of the hand, where the held object sits.
    pub grasp: Frame,
}

impl ArmPose {
    /// The state's end-effector frame (the link-7 frame).
    pub fn end_effector(&self) -> Frame {
        self.links[JOINTS - 1]
    }
}

/// Precomputed fixed transforms of the chain; build once and reuse.
#[derive(Clone, Debug)]
pub struct Jaco {
    origins: [Frame; JOINTS],
    hand: Frame,
}

impl Default for Jaco {
    fn default() -> Self {
        Jaco::new()
    }
}

impl Jaco {
    /// The arm model.
    pub fn new() -> Jaco {
        Jaco { origins: ORIGINS.map(|o| origin_frame(&o)), hand: origin_frame(&HAND) }
    }

    /// Forward kinematics for every link frame and the grasp frame.
    pub fn forward(&self, q: &JointAngles) -> ArmPose {
        let mut links = [Frame::IDENTITY; JOINTS];
        let mut parent = Frame::IDENTITY;
        for (i, link) in links.iter_mut().enumerate() {
            let fixed = parent.then(&self.origins[i]);
            *link = Frame { rotation: fixed.rotation * crate::geometry::rot_z(q.0[i]), origin: fixed.origin };
            parent = *link;
        }
        ArmPose { links, grasp: parent.then(&self.hand) }
    }

    /// The end-effector (link-7 origin) position only; what position IK needs.
    pub fn end_effector_position(&self, q: &JointAngles) -> Vec3 {
        self.forward(q).end_effector().origin
    }

    /// The 3x7 positional Jacobian of the end-effector origin, as seven columns
    /// `z_i x (p_ee - o_i)`.
    pub fn position_jacobian(pose: &ArmPose) -> [Vec3; JOINTS] {
        let p = pose.end_effector().origin;
        let mut cols = [Vec3::ZERO; JOINTS];
        for (c, link) in cols.iter_mut().zip(&pose.links) {
            *c = link.rotation.col(2).cross(p - link.origin);
        }
        cols
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference pose of the facts file.
    fn reference() -> JointAngles {
        JointAngles::from_degrees([104.2, 151.6, 183.8, 101.8, 224.2, 216.9, 310.8])
    }

    #[test]
    fn reference_pose_matches_the_published_link7_frame() {
        let pose = Jaco::new().forward(&reference());
        let ee = pose.end_effector();
        let expected = Vec3::new(-0.114, -0.578, 0.565);
        assert!((ee.origin - expected).length() < 0.005, "link-7 origin {:?}", ee.origin);
        let x = ee.rotation.col(0);
        let expected_x = Vec3::new(-0.105, 0.158, 0.982);
        assert!((x - expected_x).length() < 0.01, "link-7 x axis {:?}", x);
    }

    #[test]
    fn grasp_point_is_one_hand_length_from_link7() {
        let pose = Jaco::new().forward(&reference());
        let d = (pose.grasp.origin - pose.end_effector().origin).length();
        assert!((d - HAND_LENGTH).abs() < 1e-12);
    }

    #[test]
    fn rotations_stay_orthonormal() {
        let pose = Jaco::new().forward(&reference());
        for f in pose.links.iter().chain([&pose.grasp]) {
            let rtr = f.rotation.transpose() * f.rotation;
            for i in 0..3 {
                for j in 0..3 {
                    let want = if i == j { 1.0 } else { 0.0 };
                    assert!((rtr.col(j)[i] - want).abs() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let jaco = Jaco::new();
        let q = reference();
        let cols = Jaco::position_jacobian(&jaco.forward(&q));
        let h = 1e-6;
        for (i, col) in cols.iter().enumerate().take(JOINTS) {
            let mut plus = q;
            plus.0[i] += h;
            let mut minus = q;
            minus.0[i] -= h;
            let fd = (jaco.end_effector_position(&plus) - jaco.end_effector_position(&minus)) * (0.5 / h);
            assert!((fd - *col).length() < 1e-6, "column {i}: {fd:?} vs {col:?}");
        }
    }

    #[test]
    fn normalization_wraps_continuous_and_clamps_limited_joints() {
        let q = JointAngles([-0.5, 0.1, 7.0, 6.0, 0.0, 0.5, TAU]).normalized();
        assert!((q.0[0] - (TAU - 0.5)).abs() < 1e-12);
        assert_eq!(q.0[1], 47f64.to_radians());
        assert!((q.0[2] - (7.0 - TAU)).abs() < 1e-12);
        assert_eq!(q.0[3], 330f64.to_radians());
        assert_eq!(q.0[5], 65f64.to_radians());
        assert!(q.0[6].abs() < 1e-12);
        assert!(q.within_limits());
    }
}
