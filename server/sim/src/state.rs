//! The 23-dimensional state of the paper, with a fixed, documented order.

/// Number of values in a state.
pub const STATE_DIM: usize = 23;

/// Names of the state's values in their fixed order; the two context values are named by the
/// environment (see [`crate::Environment::context_elements`]), generically `context_0/1` here.
pub const STATE_LAYOUT: [&str; STATE_DIM] = [
    "ee_x",
    "ee_y",
    "ee_z",
    "r00",
    "r01",
    "r02",
    "r10",
    "r11",
    "r12",
    "r20",
    "r21",
    "r22",
    "laptop_x",
    "laptop_y",
    "laptop_z",
    "stove_x",
    "stove_y",
    "stove_z",
    "human_x",
    "human_y",
    "human_z",
    "context_0",
    "context_1",
];

/// A robot state: what every feature, calibrated feature and learned model sees.
///
/// Order of [`State::to_array`]: end-effector position (3, m), end-effector rotation matrix (9,
/// row-major, columns are the EE axes in the world), laptop, stove and human positions (3 each, m),
/// then the environment's two context values (in `[0, 1]`; the first is always stove heat).
/// Positions are in the robot base frame.
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct State {
    /// End-effector (link-7 frame) origin.
    pub ee_position: [f32; 3],
    /// End-effector rotation, row-major.
    pub ee_rotation: [f32; 9],
    /// Laptop position.
    pub laptop: [f32; 3],
    /// Stove position.
    pub stove: [f32; 3],
    /// Human position.
    pub human: [f32; 3],
    /// The two context values of the environment.
    pub context: [f32; 2],
}

impl State {
    /// The state as its 23 values in the documented order.
    pub fn to_array(&self) -> [f32; STATE_DIM] {
        let mut a = [0.0; STATE_DIM];
        a[0..3].copy_from_slice(&self.ee_position);
        a[3..12].copy_from_slice(&self.ee_rotation);
        a[12..15].copy_from_slice(&self.laptop);
        a[15..18].copy_from_slice(&self.stove);
        a[18..21].copy_from_slice(&self.human);
        a[21..23].copy_from_slice(&self.context);
        a
    }

    /// The state from its 23 values in the documented order.
    pub fn from_array(a: &[f32; STATE_DIM]) -> State {
        let take = |r: std::ops::Range<usize>| -> [f32; 3] { [a[r.start], a[r.start + 1], a[r.start + 2]] };
        let mut ee_rotation = [0.0; 9];
        ee_rotation.copy_from_slice(&a[3..12]);
        State {
            ee_position: take(0..3),
            ee_rotation,
            laptop: take(12..15),
            stove: take(15..18),
            human: take(18..21),
            context: [a[21], a[22]],
        }
    }

    /// Element `(r, c)` of the end-effector rotation.
    pub fn rotation(&self, r: usize, c: usize) -> f64 {
        self.ee_rotation[3 * r + c] as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_round_trips_every_slot() {
        let a: [f32; STATE_DIM] = std::array::from_fn(|i| i as f32 * 0.5 - 3.0);
        let s = State::from_array(&a);
        assert_eq!(s.to_array(), a);
        assert_eq!(s.ee_position, [-3.0, -2.5, -2.0]);
        assert_eq!(s.ee_rotation[8], a[11]);
        assert_eq!(s.laptop[0], a[12]);
        assert_eq!(s.stove[2], a[17]);
        assert_eq!(s.human[0], a[18]);
        assert_eq!(s.context, [a[21], a[22]]);
        assert_eq!(State::from_array(&s.to_array()), s);
        assert_eq!(s.rotation(2, 0), a[9] as f64);
    }

    #[test]
    fn layout_names_are_unique() {
        let mut names = STATE_LAYOUT.to_vec();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), STATE_DIM);
    }
}
