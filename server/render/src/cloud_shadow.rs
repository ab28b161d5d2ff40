//! The shadow of a point cloud as one small texture on the ground, splatted and blurred on the CPU.
//!
//! Thousands of per-point shadow quads, each as wide as its blur, overdraw the ground dozens of
//! times: on a software rasteriser that cost more than the rest of the frame. A 128 x 128 grid per
//! height band, blurred by box passes, costs well under a millisecond and looks the same.

use crate::instances::shadow_look;
use crate::scene::PointCloud;

/// Texture side in cells.
pub(crate) const SIDE: usize = 128;
/// Height bands (metres above the ground, upper bounds): each is blurred by its own radius.
const BANDS: [f32; 3] = [0.08, 0.25, f32::INFINITY];
const BAND_HEIGHT: [f32; 3] = [0.04, 0.16, 0.4];
/// Smallest cell side in metres.
const MIN_CELL: f32 = 0.008;
/// Points shade the table less than solid shapes: the cloud is a picture of a function over the
/// workspace and must not black out the objects under it.
const POINT_SHADE: f32 = 0.7;

/// A grid of darkness (0 = none, 255 = black) covering `min`..`max` in world x, y.
pub(crate) struct CloudShadow {
    pub min: [f32; 2],
    pub max: [f32; 2],
    pub texels: Vec<u8>,
}

/// Two box blurs give a soft tent-like falloff (three would be closer to a Gaussian, unseen here); `r` cells each side, along rows then columns.
fn blur(grid: &mut [f32], r: usize) {
    if r == 0 {
        return;
    }
    let mut tmp = vec![0.0f32; SIDE];
    for _ in 0..2 {
        for pass in 0..2 {
            for line in 0..SIDE {
                let at = |i: usize| if pass == 0 { line * SIDE + i } else { i * SIDE + line };
                let mut sum = 0.0;
                // Running sum over [i - r, i + r], zero outside.
                for i in 0..=r.min(SIDE - 1) {
                    sum += grid[at(i)];
                }
                let norm = 1.0 / (2 * r + 1) as f32;
                for i in 0..SIDE {
                    tmp[i] = sum * norm;
                    if i + r + 1 < SIDE {
                        sum += grid[at(i + r + 1)];
                    }
                    if i >= r {
                        sum -= grid[at(i - r)];
                    }
                }
                for i in 0..SIDE {
                    grid[at(i)] = tmp[i];
                }
            }
        }
    }
}

/// The shadow of `cloud` on the plane `ground_z`, or None when no point is above it.
pub(crate) fn build(cloud: &PointCloud, ground_z: f32) -> Option<CloudShadow> {
    let above = |p: &[f32; 3]| p.iter().all(|v| v.is_finite()) && p[2] - cloud.radius >= ground_z - 0.01;
    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for p in cloud.positions.iter().filter(|p| above(p)) {
        for i in 0..2 {
            lo[i] = lo[i].min(p[i]);
            hi[i] = hi[i].max(p[i]);
        }
    }
    if lo[0] > hi[0] {
        return None;
    }
    // Room for the widest blur around the cloud.
    let margin = shadow_look(BAND_HEIGHT[2]).1 * 1.5 + cloud.radius;
    // Cells no smaller than MIN_CELL, so a point covers about one cell and small clouds blur right.
    let half_span = |i: usize| ((hi[i] - lo[i]) * 0.5 + margin).max(MIN_CELL * SIDE as f32 * 0.5);
    let mid = [(lo[0] + hi[0]) * 0.5, (lo[1] + hi[1]) * 0.5];
    let (min, max) = ([mid[0] - half_span(0), mid[1] - half_span(1)], [mid[0] + half_span(0), mid[1] + half_span(1)]);
    let cell = [(max[0] - min[0]) / SIDE as f32, (max[1] - min[1]) / SIDE as f32];
    // The share of a cell one point's disc covers: a cloud adds up to full shade where its points
    // cover the ground, a lone point stays a faint smudge, as a small ball's shadow would.
    let coverage = (std::f32::consts::PI * cloud.radius * cloud.radius / (cell[0] * cell[1])).min(1.0);
    let mut bands = vec![vec![0.0f32; SIDE * SIDE]; BANDS.len()];
    for p in cloud.positions.iter().filter(|p| above(p)) {
        let h = (p[2] - cloud.radius - ground_z).max(0.0);
        let band = BANDS.iter().position(|&b| h < b).unwrap_or(BANDS.len() - 1);
        let (strength, _) = shadow_look(h);
        let x = (((p[0] - min[0]) / cell[0]) as usize).min(SIDE - 1);
        let y = (((p[1] - min[1]) / cell[1]) as usize).min(SIDE - 1);
        bands[band][y * SIDE + x] += strength * coverage * POINT_SHADE;
    }
    let mut out = vec![0.0f32; SIDE * SIDE];
    for (band, grid) in bands.iter_mut().enumerate() {
        let blur_m = shadow_look(BAND_HEIGHT[band]).1 + cloud.radius;
        // A box of radius r has standard deviation ~ r / sqrt(3); two passes ~ 0.8 r.
        let r = (blur_m / cell[0].max(cell[1]) * 0.7).round() as usize;
        blur(grid, r);
        for (o, v) in out.iter_mut().zip(grid.iter()) {
            *o += v;
        }
    }
    let darkest = shadow_look(0.0).0 * POINT_SHADE;
    for o in &mut out {
        *o = o.min(darkest);
    }
    Some(CloudShadow { min, max, texels: out.iter().map(|v| (v * 255.0 + 0.5) as u8).collect() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shadow_sits_under_the_points_and_not_elsewhere() {
        let cloud = PointCloud { positions: vec![[0.0, 0.0, 0.05]; 50], values: vec![0.5; 50], radius: 0.01 };
        let s = build(&cloud, 0.0).unwrap();
        let at = |x: f32, y: f32| {
            let i = ((x - s.min[0]) / (s.max[0] - s.min[0]) * SIDE as f32) as usize;
            let j = ((y - s.min[1]) / (s.max[1] - s.min[1]) * SIDE as f32) as usize;
            s.texels[j.min(SIDE - 1) * SIDE + i.min(SIDE - 1)]
        };
        assert!(at(0.0, 0.0) > 40, "{}", at(0.0, 0.0));
        assert_eq!(at(s.min[0] + 0.001, s.min[1] + 0.001), 0);
        let below = PointCloud { positions: vec![[0.0, 0.0, -1.0]], values: vec![0.5], radius: 0.01 };
        assert!(build(&below, 0.0).is_none());
    }
}
