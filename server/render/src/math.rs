//! The little linear algebra the renderer needs: column-major 4x4 matrices, 3-vectors.

pub(crate) type Vec3 = [f32; 3];
/// Column-major: `m[col][row]`, as WGSL's `mat4x4<f32>` expects.
pub(crate) type Mat4 = [[f32; 4]; 4];

pub(crate) fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub(crate) fn scale(a: Vec3, s: f32) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub(crate) fn dot(a: Vec3, b: Vec3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
pub(crate) fn length(a: Vec3) -> f32 {
    dot(a, a).sqrt()
}
/// Unit vector along `a`, or `fallback` when `a` is (nearly) zero.
pub(crate) fn normalize_or(a: Vec3, fallback: Vec3) -> Vec3 {
    let l = length(a);
    if l > 1e-9 && l.is_finite() { scale(a, 1.0 / l) } else { fallback }
}

pub(crate) fn mul(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut out = [[0.0; 4]; 4];
    for c in 0..4 {
        for r in 0..4 {
            out[c][r] = (0..4).map(|k| a[k][r] * b[c][k]).sum();
        }
    }
    out
}

/// Right-handed view matrix; returns it with the camera's right and up vectors (world).
pub(crate) fn look_at(eye: Vec3, target: Vec3, up: Vec3) -> (Mat4, Vec3, Vec3) {
    let f = normalize_or(sub(target, eye), [0.0, 1.0, 0.0]);
    let s = normalize_or(cross(f, up), [1.0, 0.0, 0.0]);
    let u = cross(s, f);
    let m = [
        [s[0], u[0], -f[0], 0.0],
        [s[1], u[1], -f[1], 0.0],
        [s[2], u[2], -f[2], 0.0],
        [-dot(s, eye), -dot(u, eye), dot(f, eye), 1.0],
    ];
    (m, s, u)
}

/// Right-handed perspective with WebGPU's 0..1 clip depth.
pub(crate) fn perspective(fov_y_rad: f32, aspect: f32, near: f32, far: f32) -> Mat4 {
    let f = 1.0 / (fov_y_rad * 0.5).tan();
    let nf = 1.0 / (near - far);
    [[f / aspect, 0.0, 0.0, 0.0], [0.0, f, 0.0, 0.0], [0.0, 0.0, far * nf, -1.0], [0.0, 0.0, near * far * nf, 0.0]]
}

/// Applies `m` to the point `p` and divides by w.
#[cfg(test)]
pub(crate) fn project(m: &Mat4, p: Vec3) -> [f32; 3] {
    let v: Vec<f32> = (0..4).map(|r| m[0][r] * p[0] + m[1][r] * p[1] + m[2][r] * p[2] + m[3][r]).collect();
    [v[0] / v[3], v[1] / v[3], v[2] / v[3]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn target_projects_to_the_centre_and_depth_in_range() {
        let (view, _, _) = look_at([0.0, -2.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]);
        let vp = mul(&perspective(45f32.to_radians(), 16.0 / 9.0, 0.05, 20.0), &view);
        let p = project(&vp, [0.0, 0.0, 0.0]);
        assert!(p[0].abs() < 1e-5 && p[1].abs() < 1e-5, "{p:?}");
        assert!(p[2] > 0.0 && p[2] < 1.0);
        // +z in the world is up on the screen.
        assert!(project(&vp, [0.0, 0.0, 0.3])[1] > 0.0);
        // +x is to the right when looking towards +y.
        assert!(project(&vp, [0.3, 0.0, 0.0])[0] > 0.0);
    }
}
