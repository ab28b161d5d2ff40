//! Turns a [`Frame`] into the per-frame instance arrays the pipelines draw.
//!
//! Plain CPU work, kept apart from wgpu so it can be tested on its own.

use crate::scene::{Frame, Shape, viridis};
use bytemuck::{Pod, Zeroable};
use glam::{Vec2, Vec3};

/// One mesh instance as the mesh pipeline reads it: the rotation's columns with the scale along
/// each in w, the translation, the colour.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub(crate) struct MeshInstance {
    /// Rotation columns, scale in w.
    pub axes: [[f32; 4]; 3],
    /// Translation (w = 1).
    pub translation: [f32; 4],
    /// Linear RGB (a = 1).
    pub color: [f32; 4],
}

/// One soft shadow footprint on the ground.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub(crate) struct ShadowInstance {
    /// Centre (xy) and long axis (zw) on the ground.
    pub center_axis: [f32; 4],
    /// Half extents along and across the axis, corner radius, blur.
    pub extents: [f32; 4],
    /// Strength in x.
    pub strength: [f32; 4],
}

/// One glow (the stove's heat).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub(crate) struct GlowInstance {
    /// Centre and radius.
    pub center_radius: [f32; 4],
    /// Intensity in x.
    pub intensity: [f32; 4],
}

/// One vertex of a point sprite (three per point): position and linear colour as unorm16.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub(crate) struct PointVertex {
    /// World position.
    pub position: [f32; 3],
    /// Linear RGBA, unorm16.
    pub color: [u16; 4],
}

/// Spheres below this radius (metres) use the coarse mesh: at the scene's distances they are a few
/// dozen pixels across, where 12 x 8 facets cannot be told from 20 x 12.
const SMALL_SPHERE: f32 = 0.06;
/// Smallest scale along any axis: keeps `n / s` in the shader finite for degenerate shapes.
const MIN_SCALE: f32 = 1e-5;

/// Instance data for one frame. Mesh instances are grouped by mesh so each group is one draw.
#[derive(Default)]
pub(crate) struct Instances {
    pub spheres: Vec<MeshInstance>,
    /// Small spheres (joints, capsule ends) on a coarser mesh: most of the scene's triangles.
    pub small_spheres: Vec<MeshInstance>,
    pub cylinders: Vec<MeshInstance>,
    /// Thin cylinders (links, fingers) on the coarse mesh matching `small_spheres`.
    pub small_cylinders: Vec<MeshInstance>,
    pub cubes: Vec<MeshInstance>,
    pub shadows: Vec<ShadowInstance>,
    pub glows: Vec<GlowInstance>,
    pub points: Vec<PointVertex>,
}

impl Instances {
    /// Instances per unit mesh, in the renderer's order: sphere, small sphere, cylinder, small
    /// cylinder, cube.
    pub(crate) fn counts(&self) -> [u32; 5] {
        self.groups().map(|v| v.len() as u32)
    }
    /// The mesh groups in draw order; `counts` and `meshes` must agree on it.
    fn groups(&self) -> [&[MeshInstance]; 5] {
        [&self.spheres, &self.small_spheres, &self.cylinders, &self.small_cylinders, &self.cubes]
    }
    /// Every mesh instance, group after group.
    pub(crate) fn meshes(&self) -> Vec<MeshInstance> {
        self.groups().concat()
    }
    fn sphere_list(&mut self, radius: f32) -> &mut Vec<MeshInstance> {
        if radius < SMALL_SPHERE { &mut self.small_spheres } else { &mut self.spheres }
    }
    fn cylinder_list(&mut self, radius: f32) -> &mut Vec<MeshInstance> {
        if radius < SMALL_SPHERE { &mut self.small_cylinders } else { &mut self.cylinders }
    }
    pub(crate) fn point_count(&self) -> u32 {
        (self.points.len() / 3) as u32
    }
}

fn finite(v: &[f32]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn push_mesh(out: &mut Vec<MeshInstance>, cols: [Vec3; 3], scales: Vec3, t: Vec3, color: [f32; 3]) {
    let s = scales.max(Vec3::splat(MIN_SCALE));
    let c = color.map(|v| if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 });
    out.push(MeshInstance {
        axes: [0, 1, 2].map(|k| cols[k].extend(s[k]).to_array()),
        translation: t.extend(1.0).to_array(),
        color: [c[0], c[1], c[2], 1.0],
    });
}

/// An orthonormal basis whose third column is `w`.
fn basis_with_z(w: Vec3) -> [Vec3; 3] {
    let helper = if w.z.abs() < 0.9 { Vec3::Z } else { Vec3::X };
    let u = helper.cross(w).try_normalize().unwrap_or(Vec3::X);
    let v = w.cross(u);
    [u, v, w]
}

const IDENTITY: [Vec3; 3] = [Vec3::X, Vec3::Y, Vec3::Z];

/// The unit vector along `d`, or up for a zero-length segment.
fn direction(d: Vec3) -> Vec3 {
    d.try_normalize().unwrap_or(Vec3::Z)
}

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

fn push_shadow(out: &mut Vec<ShadowInstance>, f: &Footprint, ground_z: f32) {
    // A shape that reaches through the table (the table itself, a standing human) casts nothing:
    // a shadow on the plane would float in front of it.
    if f.lowest_z < ground_z - 0.01 {
        return;
    }
    let (strength, blur) = shadow_look(f.lowest_z - ground_z);
    let corner = f.corner.min(f.half[0]).min(f.half[1]).max(0.0);
    out.push(ShadowInstance {
        center_axis: [f.center[0], f.center[1], f.axis[0], f.axis[1]],
        extents: [f.half[0], f.half[1], corner, blur],
        strength: [strength, 0.0, 0.0, 0.0],
    });
}

fn segment_footprint(a: Vec3, b: Vec3, radius: f32, rounded: bool) -> Footprint {
    let d = b - a;
    let w = direction(d);
    let lxy = d.truncate().length();
    let axis = if lxy > 1e-6 { (d.truncate() / lxy).to_array() } else { [1.0, 0.0] };
    let mid = (a + b) * 0.5;
    // A capsule's ends are discs of the radius; a cylinder's caps project to ellipses that are
    // `radius * |w.z|` deep along the axis.
    let end = if rounded { radius } else { radius * w.z.abs() };
    let lowest =
        if rounded { a.z.min(b.z) - radius } else { a.z.min(b.z) - radius * (1.0 - w.z * w.z).max(0.0).sqrt() };
    Footprint {
        center: [mid.x, mid.y],
        axis,
        half: [lxy * 0.5 + end, radius],
        corner: end.min(radius),
        lowest_z: lowest,
    }
}

fn box_footprint(center: Vec3, half: Vec3, rot: [[f32; 3]; 3]) -> Footprint {
    let cols: [Vec3; 3] = [0, 1, 2].map(|j| Vec3::new(rot[0][j], rot[1][j], rot[2][j]));
    let corners: Vec<Vec3> = (0..8)
        .map(|k| {
            let s = Vec3::new(
                if k & 1 == 0 { -1.0 } else { 1.0 },
                if k & 2 == 0 { -1.0 } else { 1.0 },
                if k & 4 == 0 { -1.0 } else { 1.0 },
            );
            (0..3).fold(center, |p, j| p + cols[j] * (s[j] * half[j]))
        })
        .collect();
    // Long axis: the box axis with the largest horizontal extent, flattened onto the ground.
    let axis = (0..3)
        .map(|j| cols[j].truncate() * half[j])
        .max_by(|p, q| p.length().total_cmp(&q.length()))
        .map(|p| if p.length() > 1e-6 { p.normalize().to_array() } else { [1.0, 0.0] })
        .unwrap_or([1.0, 0.0]);
    let perp = [-axis[1], axis[0]];
    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for c in &corners {
        let p = [c.truncate().dot(Vec2::from(axis)), c.truncate().dot(Vec2::from(perp))];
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
        lowest_z: corners.iter().map(|c| c.z).fold(f32::MAX, f32::min),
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
                push_mesh(out.sphere_list(radius), IDENTITY, Vec3::splat(radius), center.into(), color);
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
                let (a, b) = (Vec3::from(a), Vec3::from(b));
                let d = b - a;
                let cols = basis_with_z(direction(d));
                push_mesh(out.cylinder_list(radius), cols, Vec3::new(radius, radius, d.length()), a, color);
                if capsule {
                    // In the cylinder's frame, so the spheres' equators meet its rims exactly.
                    push_mesh(out.sphere_list(radius), cols, Vec3::splat(radius), a, color);
                    push_mesh(out.sphere_list(radius), cols, Vec3::splat(radius), b, color);
                }
                push_shadow(&mut out.shadows, &segment_footprint(a, b, radius, capsule), gz);
            }
            Shape::Box { center, half_extents, rotation, color } => {
                if !finite(&center) || !finite(&half_extents) || !rotation.iter().all(|r| finite(r)) {
                    continue;
                }
                let cols: [Vec3; 3] = [0, 1, 2].map(|j| Vec3::new(rotation[0][j], rotation[1][j], rotation[2][j]));
                let (center, half_extents) = (Vec3::from(center), Vec3::from(half_extents));
                push_mesh(&mut out.cubes, cols, half_extents, center, color);
                push_shadow(&mut out.shadows, &box_footprint(center, half_extents, rotation), gz);
            }
            Shape::Glow { center, radius, intensity } => {
                if !finite(&center) || !radius.is_finite() || !intensity.is_finite() || intensity <= 0.0 {
                    continue;
                }
                out.glows.push(GlowInstance {
                    center_radius: [center[0], center[1], center[2], radius],
                    intensity: [intensity.min(1.0), 0.0, 0.0, 0.0],
                });
            }
        }
    }
    if let Some(cloud) = &frame.points {
        out.points.reserve(cloud.positions.len() * 3);
        for (p, v) in cloud.positions.iter().zip(&cloud.values) {
            if !finite(p) {
                continue;
            }
            let vertex = PointVertex { position: *p, color: viridis_lut(*v) };
            out.points.extend_from_slice(&[vertex; 3]);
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
        assert_eq!(i.shadows.len(), 1);
        // Centre, axis along x, half length 0.15 + 0.04.
        let s = i.shadows[0];
        assert!((s.center_axis[0] - 0.15).abs() < 1e-6 && (s.center_axis[2] - 1.0).abs() < 1e-6);
        assert!((s.extents[0] - 0.19).abs() < 1e-6);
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
        assert_eq!(i.shadows.len(), 2);
        assert!(i.shadows[0].strength[0] > i.shadows[1].strength[0], "higher is fainter");
        assert!(i.shadows[0].extents[3] < i.shadows[1].extents[3], "and blurred more");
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
        let f = box_footprint(Vec3::ZERO, Vec3::new(0.3, 0.1, 0.05), [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]);
        assert!((f.axis[0].abs() - c).abs() < 1e-5 && (f.axis[1].abs() - s).abs() < 1e-5, "{:?}", f.axis);
        assert!((f.half[0] - 0.3).abs() < 1e-5 && (f.half[1] - 0.1).abs() < 1e-5, "{:?}", f.half);
        assert!((f.lowest_z + 0.05).abs() < 1e-6);
    }
}
