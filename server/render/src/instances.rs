//! Turns a [`Frame`] into the per-frame instance arrays the pipelines draw.
//!
//! Plain CPU work, kept apart from wgpu so it can be tested on its own.

use crate::math::{Vec3, add, cross, length, normalize_or, scale, sub};
use crate::scene::{Frame, Shape, viridis};

/// Floats per mesh instance: R columns with scales in w (12), translation (4), colour (4).
pub(crate) const MESH_FLOATS: usize = 20;
/// Floats per shadow instance: centre and axis (4), extents (4), strength (4).
pub(crate) const SHADOW_FLOATS: usize = 12;
/// Floats per glow instance: centre and radius (4), intensity (4).
pub(crate) const GLOW_FLOATS: usize = 8;
/// Bytes per point vertex: position (12), linear colour as unorm16 x 4 (8); three per point.
pub(crate) const POINT_BYTES: usize = 20;

/// Spheres below this radius (metres) use the coarse mesh: at the scene's distances they are a few
/// dozen pixels across, where 12 x 8 facets cannot be told from 20 x 12.
const SMALL_SPHERE: f32 = 0.06;
/// Smallest scale along any axis: keeps `n / s` in the shader finite for degenerate shapes.
const MIN_SCALE: f32 = 1e-5;

/// Instance data for one frame. Mesh instances are grouped by mesh so each group is one draw.
#[derive(Default)]
pub(crate) struct Instances {
    pub spheres: Vec<f32>,
    /// Small spheres (joints, capsule ends) on a coarser mesh: most of the scene's triangles.
    pub small_spheres: Vec<f32>,
    pub cylinders: Vec<f32>,
    /// Thin cylinders (links, fingers) on the coarse mesh matching `small_spheres`.
    pub small_cylinders: Vec<f32>,
    pub cubes: Vec<f32>,
    pub shadows: Vec<f32>,
    pub glows: Vec<f32>,
    pub points: Vec<u8>,
}

impl Instances {
    /// Instances per unit mesh, in the renderer's order: sphere, small sphere, cylinder, small
    /// cylinder, cube.
    pub(crate) fn counts(&self) -> [u32; 5] {
        self.groups().map(|v| (v.len() / MESH_FLOATS) as u32)
    }
    /// The mesh groups in draw order; `counts` and `mesh_floats` must agree on it.
    fn groups(&self) -> [&[f32]; 5] {
        [&self.spheres, &self.small_spheres, &self.cylinders, &self.small_cylinders, &self.cubes]
    }
    pub(crate) fn mesh_floats(&self) -> Vec<f32> {
        self.groups().concat()
    }
    fn sphere_list(&mut self, radius: f32) -> &mut Vec<f32> {
        if radius < SMALL_SPHERE { &mut self.small_spheres } else { &mut self.spheres }
    }
    fn cylinder_list(&mut self, radius: f32) -> &mut Vec<f32> {
        if radius < SMALL_SPHERE { &mut self.small_cylinders } else { &mut self.cylinders }
    }
    pub(crate) fn point_count(&self) -> u32 {
        (self.points.len() / (3 * POINT_BYTES)) as u32
    }
}

fn finite(v: &[f32]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn push_mesh(out: &mut Vec<f32>, cols: [Vec3; 3], scales: Vec3, t: Vec3, color: [f32; 3]) {
    for (c, s) in cols.iter().zip(scales) {
        out.extend_from_slice(&[c[0], c[1], c[2], s.max(MIN_SCALE)]);
    }
    out.extend_from_slice(&[t[0], t[1], t[2], 1.0]);
    let c = color.map(|v| if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 });
    out.extend_from_slice(&[c[0], c[1], c[2], 1.0]);
}

/// An orthonormal basis whose third column is `w`.
fn basis_with_z(w: Vec3) -> [Vec3; 3] {
    let helper = if w[2].abs() < 0.9 { [0.0, 0.0, 1.0] } else { [1.0, 0.0, 0.0] };
    let u = normalize_or(cross(helper, w), [1.0, 0.0, 0.0]);
    let v = cross(w, u);
    [u, v, w]
}

const IDENTITY: [Vec3; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// A soft shadow footprint on the ground: an oriented rounded rectangle.
struct Footprint {
    center: [f32; 2],
    axis: [f32; 2],
    half: [f32; 2],
    corner: f32,
    lowest_z: f32,
}

/// How dark and how blurred a shadow is for a caster `height` metres above the ground: contact
/// shadows are dark and crisp, high ones faint and wide, which is what makes height readable.
pub(crate) fn shadow_look(height: f32) -> (f32, f32) {
    let h = height.max(0.0);
    (0.65 * (-h / 0.6).exp(), 0.006 + 0.1 * h)
}

fn push_shadow(out: &mut Vec<f32>, f: &Footprint, ground_z: f32) {
    // A shape that reaches through the table (the table itself, a standing human) casts nothing:
    // a shadow on the plane would float in front of it.
    if f.lowest_z < ground_z - 0.01 {
        return;
    }
    let (strength, blur) = shadow_look(f.lowest_z - ground_z);
    let corner = f.corner.min(f.half[0]).min(f.half[1]).max(0.0);
    out.extend_from_slice(&[
        f.center[0],
        f.center[1],
        f.axis[0],
        f.axis[1],
        f.half[0],
        f.half[1],
        corner,
        blur,
        strength,
        0.0,
        0.0,
        0.0,
    ]);
}

fn segment_footprint(a: Vec3, b: Vec3, radius: f32, rounded: bool) -> Footprint {
    let d = sub(b, a);
    let w = normalize_or(d, [0.0, 0.0, 1.0]);
    let dxy = [d[0], d[1]];
    let lxy = (dxy[0] * dxy[0] + dxy[1] * dxy[1]).sqrt();
    let axis = if lxy > 1e-6 { [dxy[0] / lxy, dxy[1] / lxy] } else { [1.0, 0.0] };
    let mid = scale(add(a, b), 0.5);
    // A capsule's ends are discs of the radius; a cylinder's caps project to ellipses that are
    // `radius * |w.z|` deep along the axis.
    let end = if rounded { radius } else { radius * w[2].abs() };
    let lowest =
        if rounded { a[2].min(b[2]) - radius } else { a[2].min(b[2]) - radius * (1.0 - w[2] * w[2]).max(0.0).sqrt() };
    Footprint {
        center: [mid[0], mid[1]],
        axis,
        half: [lxy * 0.5 + end, radius],
        corner: end.min(radius),
        lowest_z: lowest,
    }
}

fn box_footprint(center: Vec3, half: Vec3, rot: [[f32; 3]; 3]) -> Footprint {
    let cols: [Vec3; 3] = [0, 1, 2].map(|j| [rot[0][j], rot[1][j], rot[2][j]]);
    let corners: Vec<Vec3> = (0..8)
        .map(|k| {
            let s = [
                if k & 1 == 0 { -1.0 } else { 1.0 },
                if k & 2 == 0 { -1.0 } else { 1.0 },
                if k & 4 == 0 { -1.0 } else { 1.0 },
            ];
            (0..3).fold(center, |p, j| add(p, scale(cols[j], s[j] * half[j])))
        })
        .collect();
    // Long axis: the box axis with the largest horizontal extent, flattened onto the ground.
    let axis = (0..3)
        .map(|j| [cols[j][0] * half[j], cols[j][1] * half[j]])
        .max_by(|p, q| (p[0].hypot(p[1])).total_cmp(&q[0].hypot(q[1])))
        .map(|p| {
            let l = p[0].hypot(p[1]);
            if l > 1e-6 { [p[0] / l, p[1] / l] } else { [1.0, 0.0] }
        })
        .unwrap_or([1.0, 0.0]);
    let perp = [-axis[1], axis[0]];
    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for c in &corners {
        let p = [c[0] * axis[0] + c[1] * axis[1], c[0] * perp[0] + c[1] * perp[1]];
        for i in 0..2 {
            lo[i] = lo[i].min(p[i]);
            hi[i] = hi[i].max(p[i]);
        }
    }
    let (mu, mv) = ((lo[0] + hi[0]) * 0.5, (lo[1] + hi[1]) * 0.5);
    Footprint {
        center: [axis[0] * mu + perp[0] * mv, axis[1] * mu + perp[1] * mv],
        axis,
        half: [(hi[0] - lo[0]) * 0.5, (hi[1] - lo[1]) * 0.5],
        corner: 0.01,
        lowest_z: corners.iter().map(|c| c[2]).fold(f32::MAX, f32::min),
    }
}

/// Entries in the viridis table used for points.
const LUT_SIZE: usize = 1024;

/// Linear viridis as unorm16 RGBA, tabulated once: three `powf` per point would be a third of the
/// CPU time of a frame. 1024 steps are closer together than one 8-bit output level.
fn viridis_lut(t: f32) -> [u16; 4] {
    static LUT: std::sync::OnceLock<Vec<[u16; 4]>> = std::sync::OnceLock::new();
    let lut = LUT.get_or_init(|| {
        (0..LUT_SIZE)
            .map(|i| {
                let c = viridis(i as f32 / (LUT_SIZE - 1) as f32);
                let q = |x: f32| (x * 65535.0 + 0.5) as u16;
                [q(c[0]), q(c[1]), q(c[2]), u16::MAX]
            })
            .collect()
    });
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    lut[(t * (LUT_SIZE - 1) as f32 + 0.5) as usize]
}

/// Builds every instance array for `frame`. Shapes or points with non-finite numbers are skipped
/// rather than drawn as garbage.
pub(crate) fn build(frame: &Frame) -> Instances {
    let mut out = Instances::default();
    let gz = frame.ground_z;
    for shape in &frame.shapes {
        match *shape {
            Shape::Sphere { center, radius, color } => {
                if !finite(&center) || !radius.is_finite() {
                    continue;
                }
                push_mesh(out.sphere_list(radius), IDENTITY, [radius; 3], center, color);
                let f = Footprint {
                    center: [center[0], center[1]],
                    axis: [1.0, 0.0],
                    half: [radius; 2],
                    corner: radius,
                    lowest_z: center[2] - radius,
                };
                push_shadow(&mut out.shadows, &f, gz);
            }
            Shape::Capsule { a, b, radius, color } | Shape::Cylinder { a, b, radius, color } => {
                if !finite(&a) || !finite(&b) || !radius.is_finite() {
                    continue;
                }
                let capsule = matches!(shape, Shape::Capsule { .. });
                let d = sub(b, a);
                let cols = basis_with_z(normalize_or(d, [0.0, 0.0, 1.0]));
                push_mesh(out.cylinder_list(radius), cols, [radius, radius, length(d)], a, color);
                if capsule {
                    // In the cylinder's frame, so the spheres' equators meet its rims exactly.
                    push_mesh(out.sphere_list(radius), cols, [radius; 3], a, color);
                    push_mesh(out.sphere_list(radius), cols, [radius; 3], b, color);
                }
                push_shadow(&mut out.shadows, &segment_footprint(a, b, radius, capsule), gz);
            }
            Shape::Box { center, half_extents, rotation, color } => {
                if !finite(&center) || !finite(&half_extents) || !rotation.iter().all(|r| finite(r)) {
                    continue;
                }
                let cols: [Vec3; 3] = [0, 1, 2].map(|j| [rotation[0][j], rotation[1][j], rotation[2][j]]);
                push_mesh(&mut out.cubes, cols, half_extents, center, color);
                push_shadow(&mut out.shadows, &box_footprint(center, half_extents, rotation), gz);
            }
            Shape::Glow { center, radius, intensity } => {
                if !finite(&center) || !radius.is_finite() || !intensity.is_finite() || intensity <= 0.0 {
                    continue;
                }
                out.glows.extend_from_slice(&[
                    center[0],
                    center[1],
                    center[2],
                    radius,
                    intensity.min(1.0),
                    0.0,
                    0.0,
                    0.0,
                ]);
            }
        }
    }
    if let Some(cloud) = &frame.points {
        out.points.reserve(cloud.positions.len() * POINT_BYTES * 3);
        for (p, v) in cloud.positions.iter().zip(&cloud.values) {
            if !finite(p) {
                continue;
            }
            let c = viridis_lut(*v);
            let mut vertex = [0u8; POINT_BYTES];
            for (k, x) in p.iter().enumerate() {
                vertex[4 * k..4 * k + 4].copy_from_slice(&x.to_ne_bytes());
            }
            for (k, x) in c.iter().enumerate() {
                vertex[12 + 2 * k..14 + 2 * k].copy_from_slice(&x.to_ne_bytes());
            }
            for _ in 0..3 {
                out.points.extend_from_slice(&vertex);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::PointCloud;

    #[test]
    fn capsule_is_a_cylinder_and_two_spheres_with_one_shadow() {
        let frame = Frame {
            shapes: vec![Shape::Capsule {
                a: [0.0, 0.0, 0.2],
                b: [0.3, 0.0, 0.2],
                radius: 0.04,
                color: [1.0, 0.0, 0.0],
            }],
            ..Frame::default()
        };
        let i = build(&frame);
        assert_eq!(i.counts(), [0, 2, 0, 1, 0]);
        assert_eq!(i.shadows.len(), SHADOW_FLOATS);
        // Centre, axis along x, half length 0.15 + 0.04.
        assert!((i.shadows[0] - 0.15).abs() < 1e-6 && (i.shadows[2] - 1.0).abs() < 1e-6);
        assert!((i.shadows[4] - 0.19).abs() < 1e-6);
    }

    #[test]
    fn shapes_through_the_table_cast_no_shadow_and_higher_is_fainter() {
        let table = Shape::Box {
            center: [0.0, 0.0, -0.5],
            half_extents: [0.8, 0.7, 0.5],
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            color: [0.5; 3],
        };
        let low = Shape::Sphere { center: [0.0, 0.0, 0.05], radius: 0.05, color: [1.0; 3] };
        let high = Shape::Sphere { center: [0.0, 0.0, 0.55], radius: 0.05, color: [1.0; 3] };
        let i = build(&Frame { shapes: vec![table, low, high], ..Frame::default() });
        assert_eq!(i.shadows.len(), 2 * SHADOW_FLOATS);
        assert!(i.shadows[8] > i.shadows[SHADOW_FLOATS + 8]);
        assert!(i.shadows[7] < i.shadows[SHADOW_FLOATS + 7]);
    }

    #[test]
    fn non_finite_input_is_skipped() {
        let frame = Frame {
            shapes: vec![Shape::Sphere { center: [f32::NAN, 0.0, 0.0], radius: 0.1, color: [1.0; 3] }],
            points: Some(PointCloud {
                positions: vec![[0.0, f32::INFINITY, 0.0], [0.0, 0.0, 0.1]],
                values: vec![0.5, f32::NAN],
                radius: 0.01,
            }),
            ..Frame::default()
        };
        let i = build(&frame);
        assert_eq!(i.counts(), [0, 0, 0, 0, 0]);
        assert_eq!(i.point_count(), 1);
    }

    #[test]
    fn rotated_box_footprint_follows_its_long_axis() {
        let (c, s) = (0.5f32.cos(), 0.5f32.sin());
        let f = box_footprint([0.0; 3], [0.3, 0.1, 0.05], [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]);
        assert!((f.axis[0].abs() - c).abs() < 1e-5 && (f.axis[1].abs() - s).abs() < 1e-5, "{:?}", f.axis);
        assert!((f.half[0] - 0.3).abs() < 1e-5 && (f.half[1] - 0.1).abs() < 1e-5, "{:?}", f.half);
        assert!((f.lowest_z + 0.05).abs() < 1e-6);
    }
}
