//! A representative scene, for the golden tests, `examples/bench.rs` and the app's bench
//! command; and, with the `bench` feature (for that command and the example only), a frame-time
//! benchmark, `frame_times`.

#[cfg(feature = "bench")]
use std::time::Instant;

#[cfg(feature = "bench")]
use crate::error::RenderError;
#[cfg(feature = "bench")]
use crate::renderer::Renderer;
#[cfg(feature = "bench")]
use crate::scene::{Camera, CameraPreset};
use crate::scene::{Frame, Legend, PointCloud, Shape};

const I3: [[f32; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// Rotation about world x by `deg` degrees, row-major.
fn rot_x(deg: f32) -> [[f32; 3]; 3] {
    let (s, c) = deg.to_radians().sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}

/// The study's tabletop as primitives (29 shapes): table, laptop, a hot stove, a standing human,
/// the arm holding a cup. Table top at z = -0.1, robot base at the origin.
pub fn tabletop_shapes() -> Vec<Shape> {
    let wood = [0.55, 0.38, 0.22];
    let mut s =
        vec![Shape::Box { center: [0.0, -0.3, -0.125], half_extents: [0.8, 0.7, 0.025], rotation: I3, color: wood }];
    for (x, y) in [(-0.74, -0.94), (0.74, -0.94), (-0.74, 0.34), (0.74, 0.34)] {
        s.push(Shape::Cylinder { a: [x, y, -0.85], b: [x, y, -0.15], radius: 0.03, color: [0.3, 0.22, 0.14] });
    }
    // Laptop: base and an open screen tilted back.
    s.push(Shape::Box {
        center: [-0.45, -0.25, -0.09],
        half_extents: [0.16, 0.11, 0.01],
        rotation: I3,
        color: [0.25, 0.26, 0.28],
    });
    s.push(Shape::Box {
        center: [-0.45, -0.15, 0.005],
        half_extents: [0.16, 0.006, 0.105],
        rotation: rot_x(-12.0),
        color: [0.12, 0.13, 0.16],
    });
    // Stove with two burners, the front one hot.
    s.push(Shape::Box {
        center: [0.45, -0.45, -0.07],
        half_extents: [0.16, 0.14, 0.03],
        rotation: I3,
        color: [0.82, 0.82, 0.8],
    });
    s.push(Shape::Cylinder { a: [0.40, -0.50, -0.04], b: [0.40, -0.50, -0.032], radius: 0.06, color: [0.1, 0.1, 0.1] });
    s.push(Shape::Cylinder { a: [0.50, -0.38, -0.04], b: [0.50, -0.38, -0.032], radius: 0.05, color: [0.1, 0.1, 0.1] });
    s.push(Shape::Glow { center: [0.40, -0.50, -0.02], radius: 0.14, intensity: 0.9 });
    // Human standing at the table's near edge.
    let skin = [0.8, 0.6, 0.48];
    let shirt = [0.15, 0.3, 0.6];
    s.push(Shape::Capsule { a: [0.10, -1.0, -0.45], b: [0.10, -1.0, 0.45], radius: 0.16, color: shirt });
    s.push(Shape::Sphere { center: [0.10, -1.0, 0.75], radius: 0.11, color: skin });
    s.push(Shape::Capsule { a: [-0.10, -1.0, 0.45], b: [-0.14, -0.85, 0.05], radius: 0.045, color: shirt });
    s.push(Shape::Capsule { a: [0.30, -1.0, 0.45], b: [0.34, -0.88, 0.05], radius: 0.045, color: shirt });
    // The arm: base, five links, joints, a two-finger gripper and the held cup.
    let grey = [0.2, 0.2, 0.22];
    let blue = [0.35, 0.4, 0.5];
    s.push(Shape::Cylinder { a: [0.0, 0.0, -0.1], b: [0.0, 0.0, 0.0], radius: 0.08, color: grey });
    let joints = [
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.28],
        [0.04, -0.22, 0.48],
        [0.09, -0.40, 0.36],
        [0.11, -0.50, 0.26],
        [0.12, -0.55, 0.18],
    ];
    for w in joints.windows(2) {
        s.push(Shape::Capsule { a: w[0], b: w[1], radius: 0.04, color: blue });
    }
    for j in &joints[1..] {
        s.push(Shape::Sphere { center: *j, radius: 0.048, color: grey });
    }
    s.push(Shape::Capsule { a: [0.10, -0.57, 0.16], b: [0.10, -0.60, 0.10], radius: 0.012, color: grey });
    s.push(Shape::Capsule { a: [0.16, -0.57, 0.16], b: [0.16, -0.60, 0.10], radius: 0.012, color: grey });
    s.push(Shape::Cylinder { a: [0.13, -0.60, 0.04], b: [0.13, -0.60, 0.14], radius: 0.03, color: [0.75, 0.12, 0.1] });
    s
}

/// `n` pseudo-random end-effector positions within the arm's reach over the table, valued by
/// closeness to the laptop: the kind of cloud a learned feature is shown as. Deterministic.
pub fn workspace_points(n: usize, seed: u64) -> PointCloud {
    let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    let mut next = move || {
        // xorshift64*: enough for scattering points, no dependency.
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        ((state.wrapping_mul(0x2545F4914F6CDD1D) >> 40) as f32) / (1u64 << 24) as f32
    };
    let (mut positions, mut values) = (Vec::with_capacity(n), Vec::with_capacity(n));
    while positions.len() < n {
        let p = [next() * 1.3 - 0.65, next() * 1.05 - 0.8, next() * 0.6 - 0.04];
        if (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() > 0.8 {
            continue;
        }
        let d = ((p[0] + 0.45).powi(2) + (p[1] + 0.25).powi(2) + (p[2] + 0.05).powi(2)).sqrt();
        positions.push(p);
        values.push((1.0 - d / 1.0).clamp(0.0, 1.0));
    }
    PointCloud { positions, values, radius: 0.012 }
}

/// The whole benchmark scene: [`tabletop_shapes`], `points` workspace points and a legend.
pub fn tabletop_frame(points: usize) -> Frame {
    Frame {
        shapes: tabletop_shapes(),
        points: (points > 0).then(|| workspace_points(points, 7)),
        legend: (points > 0).then(|| Legend {
            title: "Near the laptop".into(),
            min_label: "far".into(),
            max_label: "near".into(),
        }),
        ground_z: -0.10,
        background: [0.78, 0.8, 0.84],
    }
}

/// Median and 95th percentile of one stage, in milliseconds.
#[cfg(feature = "bench")]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageTimes {
    /// Median.
    pub median_ms: f64,
    /// 95th percentile.
    pub p95_ms: f64,
}

#[cfg(feature = "bench")]
impl StageTimes {
    fn of(mut ms: Vec<f64>) -> StageTimes {
        ms.sort_by(f64::total_cmp);
        let at = |q: f64| ms[((ms.len() - 1) as f64 * q).round() as usize];
        StageTimes { median_ms: at(0.5), p95_ms: at(0.95) }
    }
}

/// What [`frame_times`] measured.
#[cfg(feature = "bench")]
#[derive(Clone, Debug, PartialEq)]
pub struct FrameTimes {
    /// [`Renderer::adapter_info`].
    pub adapter: String,
    /// Frames timed (after one warm-up frame).
    pub frames: usize,
    /// Render, readback and legend: what [`Renderer::render`] takes.
    pub render: StageTimes,
    /// [`crate::Image::to_jpeg`] at quality 80.
    pub jpeg: StageTimes,
    /// [`crate::Image::to_png`].
    pub png: StageTimes,
    /// Mean JPEG size in bytes.
    pub jpeg_bytes: usize,
}

#[cfg(feature = "bench")]
impl std::fmt::Display for FrameTimes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "adapter: {} ({} frames)", self.adapter, self.frames)?;
        for (name, s) in [("render+readback", self.render), ("jpeg q80", self.jpeg), ("png", self.png)] {
            writeln!(f, "{name:>16}: median {:6.2} ms  p95 {:6.2} ms", s.median_ms, s.p95_ms)?;
        }
        write!(f, "{:>16}: {} bytes", "jpeg size", self.jpeg_bytes)
    }
}

/// Renders `frame` `n` times (plus one warm-up) from the front preset and times each stage.
///
/// # Panics
/// If `n` is 0.
#[cfg(feature = "bench")]
pub fn frame_times(
    renderer: &Renderer,
    frame: &Frame,
    width: u32,
    height: u32,
    n: usize,
) -> Result<FrameTimes, RenderError> {
    assert!(n > 0, "frame_times needs at least one frame");
    let base = CameraPreset::Front.camera();
    renderer.render(frame, &base, width, height)?;
    let (mut render, mut jpeg, mut png, mut bytes) = (Vec::new(), Vec::new(), Vec::new(), 0);
    for i in 0..n {
        // Orbit a little so each frame differs, as a participant dragging the view would.
        let camera = Camera { yaw: base.yaw + (i % 20) as f32, ..base };
        let t0 = Instant::now();
        let img = renderer.render(frame, &camera, width, height)?;
        let t1 = Instant::now();
        bytes += img.to_jpeg(80)?.len();
        let t2 = Instant::now();
        img.to_png()?;
        let t3 = Instant::now();
        render.push((t1 - t0).as_secs_f64() * 1e3);
        jpeg.push((t2 - t1).as_secs_f64() * 1e3);
        png.push((t3 - t2).as_secs_f64() * 1e3);
    }
    Ok(FrameTimes {
        adapter: renderer.adapter_info(),
        frames: n,
        render: StageTimes::of(render),
        jpeg: StageTimes::of(jpeg),
        png: StageTimes::of(png),
        jpeg_bytes: bytes / n,
    })
}
