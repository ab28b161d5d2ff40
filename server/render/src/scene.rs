//! The plain data a frame is made of: shapes, point clouds, a legend, a camera.

/// Everything drawn in one picture. Plain data: the caller (the app) turns robot states and learned
/// models into it; the renderer knows nothing else about the scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Solid primitives and glows, in world metres, z up.
    pub shapes: Vec<Shape>,
    /// A coloured point cloud (e.g. end-effector positions coloured by a learned feature).
    pub points: Option<PointCloud>,
    /// A viridis colour bar explaining the point colours, drawn over the picture.
    pub legend: Option<Legend>,
    /// Height of the table top: soft shadows fall on this plane, so height above it is legible.
    pub ground_z: f32,
    /// Background colour, linear RGB in 0..1 (like shape colours).
    pub background: [f32; 3],
}

impl Default for Frame {
    fn default() -> Self {
        Frame { shapes: Vec::new(), points: None, legend: None, ground_z: 0.0, background: [0.85, 0.87, 0.9] }
    }
}

/// One primitive. World metres, z up; colours linear RGB in 0..1 (the output image is sRGB).
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// A box: `rotation` is a row-major 3x3 matrix taking box axes to world axes.
    Box {
        /// Centre of the box.
        center: [f32; 3],
        /// Half the size along each box axis.
        half_extents: [f32; 3],
        /// Row-major rotation, box frame to world frame; identity is `[[1,0,0],[0,1,0],[0,0,1]]`.
        rotation: [[f32; 3]; 3],
        /// Linear RGB.
        color: [f32; 3],
    },
    /// A segment `a`-`b` swept by a sphere of `radius` (robot links).
    Capsule {
        /// One end of the axis.
        a: [f32; 3],
        /// The other end of the axis.
        b: [f32; 3],
        /// Radius of the swept sphere.
        radius: f32,
        /// Linear RGB.
        color: [f32; 3],
    },
    /// A flat-capped cylinder with axis `a`-`b`.
    Cylinder {
        /// Centre of one cap.
        a: [f32; 3],
        /// Centre of the other cap.
        b: [f32; 3],
        /// Radius.
        radius: f32,
        /// Linear RGB.
        color: [f32; 3],
    },
    /// A sphere.
    Sphere {
        /// Centre.
        center: [f32; 3],
        /// Radius.
        radius: f32,
        /// Linear RGB.
        color: [f32; 3],
    },
    /// Stove heat: an additive warm glow of the given radius; `intensity` in 0..1. Casts no shadow.
    Glow {
        /// Centre of the glow.
        center: [f32; 3],
        /// Radius at which the glow fades out.
        radius: f32,
        /// Brightness, 0 (off) to 1 (full).
        intensity: f32,
    },
}

/// Points drawn as small shaded spheres coloured by `viridis(value)`.
#[derive(Clone, Debug, PartialEq)]
pub struct PointCloud {
    /// World positions.
    pub positions: Vec<[f32; 3]>,
    /// One value in 0..1 per position (clamped); must be as long as `positions`.
    pub values: Vec<f32>,
    /// Radius of every point in metres.
    pub radius: f32,
}

/// The colour bar for a point cloud: viridis from `min_label` (bottom) to `max_label` (top).
#[derive(Clone, Debug, PartialEq)]
pub struct Legend {
    /// Shown above the bar, e.g. the feature's name.
    pub title: String,
    /// Label at the low (dark purple) end.
    pub min_label: String,
    /// Label at the high (yellow) end.
    pub max_label: String,
}

/// An orbit camera around `target`. Angles are in degrees because they come straight from the
/// browser's drag controls and the study protocol files.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// The point the camera looks at and orbits around.
    pub target: [f32; 3],
    /// Degrees about world z. 0 looks from -y towards +y; 90 looks from +x towards -x.
    pub yaw: f32,
    /// Degrees above the horizontal; 90 would look straight down (kept below by [`Camera::clamped`]).
    pub pitch: f32,
    /// Metres from the target.
    pub distance: f32,
    /// Vertical field of view in degrees of an image at least [`Camera::REFERENCE_ASPECT`] wide;
    /// narrower images widen it (see [`Camera::vertical_fov`]).
    pub fov_y: f32,
}

const PITCH_RANGE: (f32, f32) = (-30.0, 89.0);
const DISTANCE_RANGE: (f32, f32) = (0.3, 10.0);
const FOV_RANGE: (f32, f32) = (10.0, 100.0);

/// A named view of the tabletop scene (robot base at the origin, table top at z = -0.1, human
/// at y = -1), as the browser's Front / Side / Top buttons, `attune render --camera` and the
/// stream's `preset` name them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CameraPreset {
    /// Over the robot's shoulder towards the human.
    Front,
    /// From +x.
    Side,
    /// From above.
    Top,
}

impl CameraPreset {
    /// Every preset, in the order the browser offers them.
    pub const ALL: [CameraPreset; 3] = [CameraPreset::Front, CameraPreset::Side, CameraPreset::Top];

    /// The name in the API, the CLI and the browser.
    pub fn name(self) -> &'static str {
        match self {
            CameraPreset::Front => "front",
            CameraPreset::Side => "side",
            CameraPreset::Top => "top",
        }
    }

    /// The camera of this view.
    pub fn camera(self) -> Camera {
        let target = [0.0, -0.4, 0.12];
        match self {
            // Over the robot's shoulder, facing the human across the table: from the human's side
            // the human's body (a 0.36 m wide column) hides the arm; from here the laptop, the
            // stove, the arm and the human are all in sight, the human behind what is judged.
            CameraPreset::Front => Camera { target, yaw: 150.0, pitch: 32.0, distance: 2.6, fov_y: 45.0 },
            CameraPreset::Side => Camera { target, yaw: 90.0, pitch: 24.0, distance: 2.5, fov_y: 45.0 },
            // 89 rather than 90 degrees: straight down makes "up" parallel to the view direction.
            CameraPreset::Top => Camera { target, yaw: 0.0, pitch: 89.0, distance: 2.6, fov_y: 45.0 },
        }
    }
}

impl std::fmt::Display for CameraPreset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not one of the camera presets.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("no camera `{0}` (use {names})", names = CameraPreset::ALL.map(CameraPreset::name).join(", "))]
pub struct UnknownCamera(pub String);

impl std::str::FromStr for CameraPreset {
    type Err = UnknownCamera;
    fn from_str(s: &str) -> Result<CameraPreset, UnknownCamera> {
        CameraPreset::ALL.into_iter().find(|p| p.name() == s).ok_or_else(|| UnknownCamera(s.to_string()))
    }
}

impl From<CameraPreset> for Camera {
    fn from(p: CameraPreset) -> Camera {
        p.camera()
    }
}

impl Camera {
    /// Keeps pitch in -30..89 degrees (never straight down, where the view is undefined), distance
    /// in 0.3..10 m, the field of view in 10..100 degrees, yaw in -180..180; non-finite values take
    /// the front preset's. Use on every camera that comes from a client.
    pub fn clamped(self) -> Camera {
        let front = CameraPreset::Front.camera();
        let fix = |v: f32, d: f32| if v.is_finite() { v } else { d };
        let yaw = fix(self.yaw, front.yaw);
        let yaw = (yaw + 180.0).rem_euclid(360.0) - 180.0;
        Camera {
            target: [
                fix(self.target[0], front.target[0]),
                fix(self.target[1], front.target[1]),
                fix(self.target[2], front.target[2]),
            ],
            yaw,
            pitch: fix(self.pitch, front.pitch).clamp(PITCH_RANGE.0, PITCH_RANGE.1),
            distance: fix(self.distance, front.distance).clamp(DISTANCE_RANGE.0, DISTANCE_RANGE.1),
            fov_y: fix(self.fov_y, front.fov_y).clamp(FOV_RANGE.0, FOV_RANGE.1),
        }
    }

    /// The widest aspect (width / height) at which `fov_y` is the vertical field of view as
    /// given: 16:9, the shape the presets were framed for.
    pub const REFERENCE_ASPECT: f32 = 16.0 / 9.0;

    /// The vertical field of view (degrees) of an image of `aspect` (width / height).
    ///
    /// At [`Camera::REFERENCE_ASPECT`] and wider it is `fov_y`. A narrower image (a portrait
    /// tablet, a phone) keeps the horizontal field of a 16:9 image instead, so it shows the whole
    /// table, robot and person with room above and below, rather than a crop of the middle that
    /// would hide the stove or the person.
    pub fn vertical_fov(&self, aspect: f32) -> f32 {
        if !(aspect.is_finite() && aspect > 0.0) || aspect >= Self::REFERENCE_ASPECT {
            return self.fov_y;
        }
        let half = (self.fov_y.to_radians() / 2.0).tan() * Self::REFERENCE_ASPECT / aspect;
        (2.0 * half.atan()).to_degrees()
    }

    /// The camera position in world coordinates.
    pub fn eye(&self) -> [f32; 3] {
        let (yaw, pitch) = (self.yaw.to_radians(), self.pitch.to_radians());
        let dir = [yaw.sin() * pitch.cos(), -yaw.cos() * pitch.cos(), pitch.sin()];
        [
            self.target[0] + self.distance * dir[0],
            self.target[1] + self.distance * dir[1],
            self.target[2] + self.distance * dir[2],
        ]
    }
}

/// Viridis control points (sRGB, from matplotlib's table at t = 0, 1/16, ..., 1).
const VIRIDIS_SRGB: [[f32; 3]; 17] = [
    [0.267004, 0.004874, 0.329415],
    [0.282327, 0.094955, 0.417331],
    [0.278826, 0.175490, 0.483397],
    [0.258965, 0.251537, 0.524736],
    [0.229739, 0.322361, 0.545706],
    [0.199430, 0.387607, 0.554642],
    [0.172719, 0.448791, 0.557885],
    [0.149039, 0.508051, 0.557250],
    [0.127568, 0.566949, 0.550556],
    [0.120638, 0.625828, 0.533488],
    [0.157851, 0.683765, 0.501686],
    [0.246070, 0.738910, 0.452024],
    [0.369214, 0.788888, 0.382914],
    [0.515992, 0.831158, 0.294279],
    [0.678489, 0.863742, 0.189503],
    [0.845561, 0.887322, 0.099702],
    [0.993248, 0.906157, 0.143936],
];

/// Viridis in sRGB (what a viewer sees), `t` clamped to 0..1 (NaN counts as 0).
pub fn viridis_srgb(t: f32) -> [f32; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let x = t * (VIRIDIS_SRGB.len() - 1) as f32;
    let i = (x.floor() as usize).min(VIRIDIS_SRGB.len() - 2);
    let f = x - i as f32;
    let (a, b) = (VIRIDIS_SRGB[i], VIRIDIS_SRGB[i + 1]);
    [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f, a[2] + (b[2] - a[2]) * f]
}

/// Viridis as linear RGB, the colour space of [`Shape`] colours, so a shape given `viridis(t)` and a
/// point of value `t` look the same. `t` clamped to 0..1.
pub fn viridis(t: f32) -> [f32; 3] {
    viridis_srgb(t).map(srgb_to_linear)
}

/// sRGB transfer function, decoding.
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }
}

/// sRGB transfer function, encoding: what the renderer's output bytes hold, divided by 255.
pub fn linear_to_srgb(c: f32) -> f32 {
    let c = c.clamp(0.0, 1.0);
    if c <= 0.0031308 { c * 12.92 } else { 1.055 * c.powf(1.0 / 2.4) - 0.055 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_exist_and_are_clamped_already() {
        for p in CameraPreset::ALL {
            let c = p.camera();
            assert_eq!(c, c.clamped(), "{p}");
            assert_eq!(p.name().parse::<CameraPreset>(), Ok(p));
        }
        assert!(
            "below"
                .parse::<CameraPreset>()
                .unwrap_err()
                .to_string()
                .contains("no camera `below` (use front, side, top)")
        );
    }

    #[test]
    fn narrow_images_keep_the_horizontal_field_of_a_16_9_image() {
        let c = CameraPreset::Front.camera();
        assert_eq!(c.vertical_fov(16.0 / 9.0), c.fov_y);
        assert_eq!(c.vertical_fov(21.0 / 9.0), c.fov_y, "wider images keep fov_y");
        assert_eq!(c.vertical_fov(0.0), c.fov_y, "a degenerate aspect changes nothing");
        let horizontal = |aspect: f32| 2.0 * ((c.vertical_fov(aspect).to_radians() / 2.0).tan() * aspect).atan();
        for aspect in [1.5, 1.0, 0.75, 390.0 / 600.0] {
            assert!((horizontal(aspect) - horizontal(16.0 / 9.0)).abs() < 1e-4, "aspect {aspect}");
            assert!(c.vertical_fov(aspect) > c.fov_y);
        }
    }

    #[test]
    fn clamped_keeps_pitch_below_vertical_and_fixes_nan() {
        let c = Camera { target: [f32::NAN, 0.0, 0.0], yaw: 540.0, pitch: 95.0, distance: 0.0, fov_y: f32::INFINITY };
        let c = c.clamped();
        assert_eq!(c.pitch, 89.0);
        assert_eq!(c.distance, 0.3);
        assert!((c.yaw - 180.0).abs() < 1e-3 || (c.yaw + 180.0).abs() < 1e-3);
        assert!(c.target.iter().all(|v| v.is_finite()));
        assert!(c.fov_y <= 100.0);
    }

    #[test]
    fn front_looks_from_minus_y_and_side_from_plus_x() {
        let f = Camera { yaw: 0.0, ..CameraPreset::Front.camera() };
        assert!(f.eye()[1] < f.target[1] - 1.0);
        let s = CameraPreset::Side.camera();
        assert!(s.eye()[0] > 1.0);
        let t = CameraPreset::Top.camera();
        assert!(t.eye()[2] > 2.0);
    }

    #[test]
    fn viridis_ends_and_clamps() {
        assert_eq!(viridis_srgb(0.0), VIRIDIS_SRGB[0]);
        assert_eq!(viridis_srgb(1.0), VIRIDIS_SRGB[16]);
        assert_eq!(viridis_srgb(-3.0), viridis_srgb(0.0));
        assert_eq!(viridis_srgb(f32::NAN), viridis_srgb(0.0));
        for (i, c) in viridis(0.5).iter().enumerate() {
            assert!((linear_to_srgb(*c) - VIRIDIS_SRGB[8][i]).abs() < 1e-4);
        }
    }
}
