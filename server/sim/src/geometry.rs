//! Small fixed-size linear algebra in `f64`: glam's [`DVec3`](glam::DVec3) and
//! [`DMat3`](glam::DMat3), the rotations the Jaco's URDF is written in, and the rigid [`Frame`]
//! the kinematics composes.
//!
//! The kinematics runs millions of 3x3 products per second; glam's `Copy` types keep that
//! allocation-free, and the collision boundary converts to parry's `f32` types in one place
//! ([`crate::collision`]). Rotations are built here from the standard library's `sin_cos` rather
//! than glam's (which may use the `libm` crate, as its other users in this build ask for), so a
//! state sampled from a seed is the same to the bit whoever else links glam.

/// A point or direction in 3-D space, metres where it is a position.
pub type Vec3 = glam::DVec3;

/// A 3x3 matrix; used for rotations.
pub type Mat3 = glam::DMat3;

/// Rotation about x by `a` radians.
pub fn rot_x(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    Mat3::from_cols(Vec3::X, Vec3::new(0.0, c, s), Vec3::new(0.0, -s, c))
}

/// Rotation about y by `a` radians.
pub fn rot_y(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    Mat3::from_cols(Vec3::new(c, 0.0, -s), Vec3::Y, Vec3::new(s, 0.0, c))
}

/// Rotation about z by `a` radians.
pub fn rot_z(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    Mat3::from_cols(Vec3::new(c, s, 0.0), Vec3::new(-s, c, 0.0), Vec3::Z)
}

/// URDF fixed-axis roll-pitch-yaw: `Rz(yaw) * Ry(pitch) * Rx(roll)`.
pub fn from_rpy(roll: f64, pitch: f64, yaw: f64) -> Mat3 {
    rot_z(yaw) * rot_y(pitch) * rot_x(roll)
}

/// Row-major flattening: `[r00, r01, r02, r10, ...]` (the state's end-effector rotation).
pub fn to_row_major(m: &Mat3) -> [f64; 9] {
    m.transpose().to_cols_array()
}

/// Length of the projection onto the world XY plane.
pub fn norm_xy(v: Vec3) -> f64 {
    (v.x * v.x + v.y * v.y).sqrt()
}

/// A rigid transform: a rotation then a translation, mapping local coordinates to the parent's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// Orientation of the frame's axes in the parent.
    pub rotation: Mat3,
    /// Origin of the frame in the parent, metres.
    pub origin: Vec3,
}

impl Frame {
    /// The identity transform.
    pub const IDENTITY: Frame = Frame { rotation: Mat3::IDENTITY, origin: Vec3::ZERO };

    /// Composition `self * child`: the child frame expressed in this frame's parent.
    pub fn then(&self, child: &Frame) -> Frame {
        Frame { rotation: self.rotation * child.rotation, origin: self.origin + self.rotation * child.origin }
    }
    /// A point given in this frame, expressed in the parent.
    pub fn transform_point(&self, p: Vec3) -> Vec3 {
        self.origin + self.rotation * p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotations_turn_each_axis_the_right_way() {
        let q = std::f64::consts::FRAC_PI_2;
        let close = |a: Vec3, b: Vec3| (a - b).length() < 1e-12;
        assert!(close(rot_z(q) * Vec3::X, Vec3::Y));
        assert!(close(rot_x(q) * Vec3::Y, Vec3::Z));
        assert!(close(rot_y(q) * Vec3::Z, Vec3::X));
        let r = from_rpy(0.3, -0.7, 1.1);
        assert!(close(r * Vec3::X, rot_z(1.1) * (rot_y(-0.7) * (rot_x(0.3) * Vec3::X))));
        let rows = to_row_major(&r);
        assert_eq!([rows[1], rows[3]], [r.col(1).x, r.col(0).y], "row-major: r01 then ... r10");
    }
}
