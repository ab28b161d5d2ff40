//! FXAA on a read-back frame: smooth edges where MSAA costs too much, on CPU rasterisers.
//!
//! The compact FXAA (Lottes, "FXAA", NVIDIA 2009, the "PC console" variant): where the luma
//! contrast among a pixel and its four diagonal neighbours is high, blend along the edge's
//! direction with bilinear taps, and keep the wider blend only if it stays within the local luma
//! range, so thin lines do not ring. On llvmpipe the same filter as a full-screen shader pass
//! took 12 ms a 960x540 frame (its filtered texture reads are slow); here, on the bytes the
//! frame is read back into anyway, it costs a fraction of that (BENCHMARKS.md, "Smooth edges on
//! a CPU"). The frame is sRGB-encoded, which is the perceptual scale FXAA's thresholds are for.

/// Ignore contrast below this (dark noise) ...
const EDGE_MIN: f32 = 0.0312;
/// ... or below this share of the local maximum.
const EDGE_RELATIVE: f32 = 0.125;
const REDUCE_MUL: f32 = 0.125;
const REDUCE_MIN: f32 = 1.0 / 128.0;
/// The longest blend along an edge, in pixels.
const SPAN_MAX: f32 = 8.0;

/// Smooths the edges of an RGBA8 image (`width * height * 4` bytes, rows top to bottom) in
/// place; alpha is left as it is. Images that are too small to have an inside are unchanged.
pub fn apply(rgba: &mut [u8], width: usize, height: usize) {
    apply_with(rgba, width, height, &mut Buffers::default());
}

/// The filter's working memory, kept between frames by a renderer: allocating (and faulting in)
/// two frame-sized buffers each frame costs about as much as the edge test.
#[derive(Debug, Default)]
pub struct Buffers {
    luma: Vec<f32>,
    src: Vec<u8>,
}

/// [`apply`] with working memory that outlives the call. The rows are shared among the
/// machine's cores (at most four): a CPU rasteriser has just finished with them.
pub fn apply_with(rgba: &mut [u8], width: usize, height: usize, buffers: &mut Buffers) {
    if width < 3 || height < 3 || rgba.len() != width * height * 4 {
        return;
    }
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).clamp(1, 4);
    let rows = height.div_ceil(threads);
    let Buffers { luma, src } = buffers;
    luma.resize(width * height, 0.0);
    src.clear();
    src.extend_from_slice(rgba);
    // Luma of the source (Rec. 601 weights on the encoded values), 0..1, rows in parallel.
    std::thread::scope(|scope| {
        for (l, p) in luma.chunks_mut(rows * width).zip(src.chunks(rows * width * 4)) {
            scope.spawn(move || {
                for (l, p) in l.iter_mut().zip(p.chunks_exact(4)) {
                    *l = luma_of([p[0] as f32, p[1] as f32, p[2] as f32]);
                }
            });
        }
    });
    let source = Source { rgba: src, luma, width, height };
    std::thread::scope(|scope| {
        for (k, chunk) in rgba.chunks_mut(rows * width * 4).enumerate() {
            scope.spawn(move || source.smooth_rows(chunk, k * rows));
        }
    });
}

fn luma_of(c: [f32; 3]) -> f32 {
    (0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2]) / 255.0
}

/// The unfiltered frame the filter reads, whichever rows it writes.
#[derive(Clone, Copy)]
struct Source<'a> {
    rgba: &'a [u8],
    luma: &'a [f32],
    width: usize,
    height: usize,
}

impl Source<'_> {
    /// Bilinear sample at a pixel-space point (pixel centres at integer + 0.5).
    #[inline]
    fn sample(&self, px: f32, py: f32) -> [f32; 3] {
        let (w, h) = (self.width, self.height);
        let fx = (px - 0.5).clamp(0.0, (w - 1) as f32);
        let fy = (py - 0.5).clamp(0.0, (h - 1) as f32);
        let (x0, y0) = (fx as usize, fy as usize);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
        let texel = |x: usize, y: usize| -> &[u8] { &self.rgba[(y * w + x) * 4..][..3] };
        let (a, b, c, d) = (texel(x0, y0), texel(x1, y0), texel(x0, y1), texel(x1, y1));
        let k = [(1.0 - tx) * (1.0 - ty), tx * (1.0 - ty), (1.0 - tx) * ty, tx * ty];
        [0, 1, 2].map(|i| a[i] as f32 * k[0] + b[i] as f32 * k[1] + c[i] as f32 * k[2] + d[i] as f32 * k[3])
    }

    /// Filters the rows `first..` that `out` holds.
    fn smooth_rows(&self, out: &mut [u8], first: usize) {
        let w = self.width;
        for (dy, row) in out.chunks_exact_mut(w * 4).enumerate() {
            let y = first + dy;
            let (up, down) = (y.saturating_sub(1), (y + 1).min(self.height - 1));
            let (l_up, l_row, l_down) =
                (&self.luma[up * w..][..w], &self.luma[y * w..][..w], &self.luma[down * w..][..w]);
            for x in 0..w {
                let (left, right) = (x.saturating_sub(1), (x + 1).min(w - 1));
                let l_m = l_row[x];
                let (l_nw, l_ne, l_sw, l_se) = (l_up[left], l_up[right], l_down[left], l_down[right]);
                let l_min = l_m.min(l_nw.min(l_ne)).min(l_sw.min(l_se));
                let l_max = l_m.max(l_nw.max(l_ne)).max(l_sw.max(l_se));
                if l_max - l_min < EDGE_MIN.max(l_max * EDGE_RELATIVE) {
                    continue;
                }
                let dir = [-((l_nw + l_ne) - (l_sw + l_se)), (l_nw + l_sw) - (l_ne + l_se)];
                let reduce = ((l_nw + l_ne + l_sw + l_se) * 0.25 * REDUCE_MUL).max(REDUCE_MIN);
                let scale = 1.0 / (dir[0].abs().min(dir[1].abs()) + reduce);
                let dir = dir.map(|d| (d * scale).clamp(-SPAN_MAX, SPAN_MAX));
                let (cx, cy) = (x as f32 + 0.5, y as f32 + 0.5);
                let tap = |k: f32| self.sample(cx + dir[0] * k, cy + dir[1] * k);
                let (a, b) = (tap(1.0 / 3.0 - 0.5), tap(2.0 / 3.0 - 0.5));
                let near = [0, 1, 2].map(|i| 0.5 * (a[i] + b[i]));
                let (c, d) = (tap(-0.5), tap(0.5));
                let wide = [0, 1, 2].map(|i| near[i] * 0.5 + 0.25 * (c[i] + d[i]));
                let l_wide = luma_of(wide);
                let chosen = if l_wide < l_min || l_wide > l_max { near } else { wide };
                for (dst, v) in row[x * 4..][..3].iter_mut().zip(chosen) {
                    *dst = (v + 0.5) as u8;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(width: usize, height: usize, f: impl Fn(usize, usize) -> u8) -> Vec<u8> {
        let mut v = Vec::with_capacity(width * height * 4);
        for y in 0..height {
            for x in 0..width {
                let g = f(x, y);
                v.extend_from_slice(&[g, g, g, 255]);
            }
        }
        v
    }

    #[test]
    fn flat_and_gently_shaded_images_are_left_alone() {
        let flat = image(16, 16, |_, _| 120);
        let mut out = flat.clone();
        apply(&mut out, 16, 16);
        assert_eq!(out, flat);
        let ramp = image(64, 8, |x, _| (x * 4) as u8);
        let mut out = ramp.clone();
        apply(&mut out, 64, 8);
        assert_eq!(out, ramp, "a gradient of 4/255 a pixel is below the contrast threshold");
    }

    #[test]
    fn a_stair_stepped_edge_is_blended_and_stays_within_its_colours() {
        // a diagonal edge drawn without anti-aliasing: black below y = x / 2, white above
        let (w, h) = (32, 16);
        let jagged = image(w, h, |x, y| if 2 * y < x { 0 } else { 255 });
        let mut out = jagged.clone();
        apply(&mut out, w, h);
        let grey = out.chunks(4).filter(|p| p[0] > 20 && p[0] < 235).count();
        let before = jagged.chunks(4).filter(|p| p[0] > 20 && p[0] < 235).count();
        assert_eq!(before, 0);
        assert!(grey >= w / 2, "the edge's pixels take intermediate shades: {grey}");
        // far from the edge nothing changes, and alpha never does
        for (i, (a, b)) in jagged.chunks(4).zip(out.chunks(4)).enumerate() {
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            if (2 * y - x).abs() > 6 {
                assert_eq!(a, b, "pixel ({x}, {y}) is away from the edge");
            }
            assert_eq!(b[3], 255);
        }
    }

    #[test]
    fn a_one_pixel_line_is_not_washed_out() {
        // a thin dark horizontal line on white: softened at most, never gone
        let (w, h) = (24, 9);
        let line = image(w, h, |_, y| if y == 4 { 0 } else { 255 });
        let mut out = line.clone();
        apply(&mut out, w, h);
        for x in 0..w {
            assert!(out[(4 * w + x) * 4] < 128, "the line's pixel at x = {x} stays dark: {}", out[(4 * w + x) * 4]);
        }
    }

    #[test]
    fn images_without_an_inside_are_unchanged() {
        let mut tiny = vec![0, 0, 0, 255, 255, 255, 255, 255];
        let before = tiny.clone();
        apply(&mut tiny, 2, 1);
        assert_eq!(tiny, before);
    }
}
