//! Unit meshes built once and drawn instanced: a sphere, a capped cylinder, a cube.

use std::f32::consts::PI;

/// Position and normal, interleaved as the mesh pipeline reads them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Vertex {
    pub position: [f32; 3],
    pub normal: [f32; 3],
}

/// Triangle list with u16 indices, counter-clockwise when seen from outside.
pub(crate) struct Mesh {
    pub vertices: Vec<Vertex>,
    pub indices: Vec<u16>,
}

impl Mesh {
    pub(crate) fn vertex_floats(&self) -> Vec<f32> {
        self.vertices.iter().flat_map(|v| v.position.into_iter().chain(v.normal)).collect()
    }
}

/// Unit sphere at the origin with `seg` segments around and `rings` from pole to pole: 20 x 12 is
/// round enough for a head; 12 x 8 for joints. Few triangles keep a CPU rasteriser's setup cheap.
pub(crate) fn sphere(seg: u16, rings: u16) -> Mesh {
    let mut vertices = Vec::new();
    for r in 0..=rings {
        let phi = PI * r as f32 / rings as f32; // 0 at +z
        for s in 0..=seg {
            let theta = 2.0 * PI * s as f32 / seg as f32;
            let n = [phi.sin() * theta.cos(), phi.sin() * theta.sin(), phi.cos()];
            vertices.push(Vertex { position: n, normal: n });
        }
    }
    let mut indices = Vec::new();
    let row = seg + 1;
    for r in 0..rings {
        for s in 0..seg {
            let a = r * row + s;
            let b = a + row;
            indices.extend_from_slice(&[a, b, a + 1, a + 1, b, b + 1]);
        }
    }
    Mesh { vertices, indices }
}

/// Unit cylinder: radius 1, axis along +z from z = 0 to z = 1, with flat caps, `seg` segments.
/// A capsule is this plus two spheres with the same `seg` in the same frame, so the rims coincide
/// vertex for vertex and the joint shows no z-fighting seam.
pub(crate) fn cylinder(seg: u16) -> Mesh {
    let mut vertices = Vec::new();
    let mut indices = Vec::new();
    for s in 0..=seg {
        let t = 2.0 * PI * s as f32 / seg as f32;
        let n = [t.cos(), t.sin(), 0.0];
        vertices.push(Vertex { position: [n[0], n[1], 0.0], normal: n });
        vertices.push(Vertex { position: [n[0], n[1], 1.0], normal: n });
    }
    for s in 0..seg {
        let a = 2 * s;
        indices.extend_from_slice(&[a, a + 2, a + 1, a + 1, a + 2, a + 3]);
    }
    for (z, nz) in [(0.0f32, -1.0f32), (1.0, 1.0)] {
        let centre = vertices.len() as u16;
        vertices.push(Vertex { position: [0.0, 0.0, z], normal: [0.0, 0.0, nz] });
        for s in 0..=seg {
            let t = 2.0 * PI * s as f32 / seg as f32;
            vertices.push(Vertex { position: [t.cos(), t.sin(), z], normal: [0.0, 0.0, nz] });
        }
        for s in 0..seg {
            let (a, b) = (centre + 1 + s, centre + 2 + s);
            if nz > 0.0 {
                indices.extend_from_slice(&[centre, a, b]);
            } else {
                indices.extend_from_slice(&[centre, b, a]);
            }
        }
    }
    Mesh { vertices, indices }
}

/// Unit cube from -1 to 1 on each axis, flat normals.
pub(crate) fn cube() -> Mesh {
    let mut vertices = Vec::new();
    let mut indices = Vec::new();
    for axis in 0..3 {
        for sign in [-1.0f32, 1.0] {
            let mut n = [0.0; 3];
            n[axis] = sign;
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let base = vertices.len() as u16;
            for (du, dv) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let mut p = [0.0; 3];
                p[axis] = sign;
                p[u] = du;
                p[v] = dv;
                vertices.push(Vertex { position: p, normal: n });
            }
            // u x v = +axis, so (0,1,2) is counter-clockwise seen from +axis.
            if sign > 0.0 {
                indices.extend_from_slice(&[base, base + 1, base + 2, base, base + 2, base + 3]);
            } else {
                indices.extend_from_slice(&[base, base + 2, base + 1, base, base + 3, base + 2]);
            }
        }
    }
    Mesh { vertices, indices }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// Every triangle's winding normal points the same way as its vertex normals (outwards), so
    /// back-face culling keeps the visible side.
    fn assert_outward(m: &Mesh) {
        for t in m.indices.chunks(3) {
            let [a, b, c] = [t[0], t[1], t[2]].map(|i| m.vertices[i as usize]);
            let [pa, pb, pc] = [a, b, c].map(|v| Vec3::from(v.position));
            let n = (pb - pa).cross(pc - pa);
            if n.length_squared() < 1e-12 {
                continue; // degenerate at the sphere's poles
            }
            let vn = Vec3::from(a.normal) + Vec3::from(b.normal) + Vec3::from(c.normal);
            assert!(n.dot(vn) > 0.0, "inward triangle {t:?}");
        }
    }

    #[test]
    fn meshes_wind_outwards() {
        assert_outward(&sphere(20, 12));
        assert_outward(&sphere(12, 8));
        assert_outward(&cylinder(20));
        assert_outward(&cylinder(12));
        assert_outward(&cube());
    }
}
