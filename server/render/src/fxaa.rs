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
    let copy = rgba.to_vec();
    if let Some(src) = Pixels::new(&copy, width, height, width * 4) {
        smooth_into(src, rgba);
    }
}

/// An RGBA8 image to read: `height` rows of `width` pixels, `stride` bytes apart (a GPU
/// readback pads its rows), checked once so the filter's fetches stay inside it.
#[derive(Clone, Copy, Debug)]
pub struct Pixels<'a> {
    bytes: &'a [u8],
    width: usize,
    height: usize,
    /// In pixels: the gathers index whole pixels.
    stride: usize,
}

impl<'a> Pixels<'a> {
    /// `None` unless the image has an inside (3 x 3 or more), `stride` is whole pixels and at
    /// least a row, and `bytes` holds every row.
    pub fn new(bytes: &'a [u8], width: usize, height: usize, stride: usize) -> Option<Pixels<'a>> {
        let fits = width >= 3
            && height >= 3
            && stride.is_multiple_of(4)
            && stride >= width * 4
            && bytes.len() >= stride * (height - 1) + width * 4
            // the gathers index pixels with 32-bit lanes
            && bytes.len() / 4 <= i32::MAX as usize;
        fits.then_some(Pixels { bytes, width, height, stride: stride / 4 })
    }

    fn row(&self, y: usize) -> &'a [u8] {
        &self.bytes[y * self.stride * 4..][..self.width * 4]
    }
}

/// Writes `src` with its edges smoothed into `dst` (`width * height * 4` bytes, unpadded rows;
/// every byte is written), the rows shared among the machine's cores (at most four): a CPU
/// rasteriser has just finished with them. Reading the source where it lies and writing each
/// pixel once saves the two frame-sized copies an in-place filter needs. A `dst` of another size
/// is left as it is.
pub fn smooth_into(src: Pixels, dst: &mut [u8]) {
    smooth_with(src, dst, Kernel::best());
}

/// How the edge pixels are found and blended: the same arithmetic in the same order either way,
/// so the same bytes (tested), eight pixels at a time where the CPU has AVX2.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kernel {
    Scalar,
    #[cfg(target_arch = "x86_64")]
    Avx2,
}

impl Kernel {
    fn best() -> Kernel {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            return Kernel::Avx2;
        }
        Kernel::Scalar
    }
}

fn smooth_with(src: Pixels, dst: &mut [u8], kernel: Kernel) {
    let (width, height) = (src.width, src.height);
    if dst.len() != width * height * 4 {
        return;
    }
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).clamp(1, 4);
    // Bands of rows dealt out in turn: a scene's edges crowd into some rows (a point cloud on
    // the table), so halves would leave one worker with most of them.
    let mut shares: Vec<Vec<(usize, &mut [u8])>> = (0..threads).map(|_| Vec::new()).collect();
    for (k, band) in dst.chunks_mut(BAND * width * 4).enumerate() {
        shares[k % threads].push((k * BAND, band));
    }
    std::thread::scope(|scope| {
        let mut shares = shares.into_iter();
        let mine = shares.next();
        for share in shares {
            scope.spawn(move || share.into_iter().for_each(|(first, band)| smooth_rows(src, band, first, kernel)));
        }
        // the calling thread takes a share too rather than wait
        mine.into_iter().flatten().for_each(|(first, band)| smooth_rows(src, band, first, kernel));
    });
}

/// Rows a worker smooths in one go: each band reads the luma of two rows beyond it again.
const BAND: usize = 16;

/// Rec. 601 weights on the encoded values, 0..1.
fn luma_of(c: [f32; 3]) -> f32 {
    (0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2]) / 255.0
}

/// [`luma_of`] for a run of RGBA pixels, one 32-bit word a pixel with its channels shifted out,
/// which the compiler vectorises (the same arithmetic, so the same values).
fn luma_of_pixels(rgba: &[u8], luma: &mut [f32]) {
    let (pixels, _) = rgba.as_chunks::<4>();
    for (l, p) in luma.iter_mut().zip(pixels) {
        let v = u32::from_le_bytes(*p);
        *l = luma_of([(v & 0xff) as f32, ((v >> 8) & 0xff) as f32, ((v >> 16) & 0xff) as f32]);
    }
}

/// Whether a pixel's neighbourhood has the contrast of an edge (FXAA's early exit), from the
/// luma of the pixel and of its four diagonal neighbours.
#[inline]
fn is_edge(l_m: f32, [l_nw, l_ne, l_sw, l_se]: [f32; 4]) -> bool {
    let l_min = l_m.min(l_nw.min(l_ne)).min(l_sw.min(l_se));
    let l_max = l_m.max(l_nw.max(l_ne)).max(l_sw.max(l_se));
    l_max - l_min >= EDGE_MIN.max(l_max * EDGE_RELATIVE)
}

/// Where along the edge the two near taps and the two wide taps sample, in units of the blend's
/// direction vector.
const NEAR_TAPS: [f32; 2] = [1.0 / 3.0 - 0.5, 2.0 / 3.0 - 0.5];
const WIDE_TAPS: [f32; 2] = [-0.5, 0.5];

impl Pixels<'_> {
    /// Bilinear sample at a pixel-space point (pixel centres at integer + 0.5).
    #[inline]
    fn sample(&self, px: f32, py: f32) -> [f32; 3] {
        let (w, h) = (self.width, self.height);
        let fx = (px - 0.5).clamp(0.0, (w - 1) as f32);
        let fy = (py - 0.5).clamp(0.0, (h - 1) as f32);
        let (x0, y0) = (fx as usize, fy as usize);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
        let texel = |x: usize, y: usize| -> &[u8] { &self.bytes[(y * self.stride + x) * 4..][..3] };
        let (a, b, c, d) = (texel(x0, y0), texel(x1, y0), texel(x0, y1), texel(x1, y1));
        let k = [(1.0 - tx) * (1.0 - ty), tx * (1.0 - ty), (1.0 - tx) * ty, tx * ty];
        [0, 1, 2].map(|i| a[i] as f32 * k[0] + b[i] as f32 * k[1] + c[i] as f32 * k[2] + d[i] as f32 * k[3])
    }

    /// The smoothed colour of the edge pixel at (`x`, `y`), given its luma and its diagonal
    /// neighbours'.
    fn blend(&self, x: usize, y: usize, l_m: f32, [l_nw, l_ne, l_sw, l_se]: [f32; 4]) -> [f32; 3] {
        let l_min = l_m.min(l_nw.min(l_ne)).min(l_sw.min(l_se));
        let l_max = l_m.max(l_nw.max(l_ne)).max(l_sw.max(l_se));
        let dir = [-((l_nw + l_ne) - (l_sw + l_se)), (l_nw + l_sw) - (l_ne + l_se)];
        let reduce = ((l_nw + l_ne + l_sw + l_se) * 0.25 * REDUCE_MUL).max(REDUCE_MIN);
        let scale = 1.0 / (dir[0].abs().min(dir[1].abs()) + reduce);
        let dir = dir.map(|d| (d * scale).clamp(-SPAN_MAX, SPAN_MAX));
        let (cx, cy) = (x as f32 + 0.5, y as f32 + 0.5);
        let tap = |k: f32| self.sample(cx + dir[0] * k, cy + dir[1] * k);
        let (a, b) = (tap(NEAR_TAPS[0]), tap(NEAR_TAPS[1]));
        let near = [0, 1, 2].map(|i| 0.5 * (a[i] + b[i]));
        let (c, d) = (tap(WIDE_TAPS[0]), tap(WIDE_TAPS[1]));
        let wide = [0, 1, 2].map(|i| near[i] * 0.5 + 0.25 * (c[i] + d[i]));
        let l_wide = luma_of(wide);
        if l_wide < l_min || l_wide > l_max { near } else { wide }
    }
}

/// Writes the rows `first..` of the smoothed image that `out` holds. Each worker keeps the luma
/// of three rows (above, at and below the one it writes), which stay in the L1 cache. The
/// contrast test, which most pixels fail, runs over a whole row's inside at once; the row's edge
/// pixels then blend, eight at a time with AVX2.
#[allow(unsafe_code)]
fn smooth_rows(src: Pixels, out: &mut [u8], first: usize, kernel: Kernel) {
    let (w, h) = (src.width, src.height);
    let inside = w - 2;
    let luma_row = |y: usize, l: &mut Vec<f32>| {
        l.resize(w, 0.0);
        luma_of_pixels(src.row(y), l);
    };
    let (mut l_up, mut l_row, mut l_down) = (Vec::new(), Vec::new(), Vec::new());
    luma_row(first.saturating_sub(1), &mut l_up);
    luma_row(first.min(h - 1), &mut l_row);
    let mut edges = match kernel {
        Kernel::Scalar => vec![false; inside],
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2 => Vec::new(),
    };
    let mut xs: Vec<u32> = Vec::with_capacity(inside);
    for (dy, row) in out.chunks_exact_mut(w * 4).enumerate() {
        let y = first + dy;
        if dy > 0 {
            std::mem::swap(&mut l_up, &mut l_row);
            std::mem::swap(&mut l_row, &mut l_down);
        }
        luma_row((y + 1).min(h - 1), &mut l_down);
        row.copy_from_slice(src.row(y));
        let (l_up, l_row, l_down) = (&l_up[..], &l_row[..], &l_down[..]);
        let diagonals = |x: usize| {
            let (left, right) = (x.saturating_sub(1), (x + 1).min(w - 1));
            [l_up[left], l_up[right], l_down[left], l_down[right]]
        };
        let mut write = |x: usize, c: [f32; 3]| {
            for (dst, v) in row[x * 4..][..3].iter_mut().zip(c) {
                *dst = (v + 0.5) as u8;
            }
        };
        for x in [0, w - 1] {
            if is_edge(l_row[x], diagonals(x)) {
                write(x, src.blend(x, y, l_row[x], diagonals(x)));
            }
        }
        xs.clear();
        match kernel {
            Kernel::Scalar => {
                let (nw, ne, m, sw, se) =
                    (&l_up[..inside], &l_up[2..], &l_row[1..w - 1], &l_down[..inside], &l_down[2..]);
                for (i, e) in edges.iter_mut().enumerate() {
                    *e = is_edge(m[i], [nw[i], ne[i], sw[i], se[i]]);
                }
                xs.extend(edges.iter().enumerate().filter(|(_, e)| **e).map(|(i, _)| (i + 1) as u32));
            }
            // SAFETY: `Kernel::Avx2` is only chosen where the CPU has AVX2 (`Kernel::best` checks at
            // run time); the three luma rows are all `w` long (`luma_row` sizes each).
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => unsafe { avx2::inside_edges([l_up, l_row, l_down], &mut xs) },
        }
        let mut rest = &xs[..];
        #[cfg(target_arch = "x86_64")]
        if kernel == Kernel::Avx2 {
            let (groups, tail) = xs.as_chunks::<8>();
            for group in groups {
                // SAFETY: `Kernel::Avx2` is only chosen where the CPU has AVX2 (`Kernel::best` checks
                // at run time); every x is an inside column (1..w-1) of row y, as `blend8` needs:
                // `inside_edges` pushes only such columns.
                let c = unsafe { avx2::blend8(src, y, [l_up, l_row, l_down], group) };
                for (lane, &x) in group.iter().enumerate() {
                    write(x as usize, [c[0][lane], c[1][lane], c[2][lane]]);
                }
            }
            rest = tail;
        }
        for &x in rest {
            let x = x as usize;
            write(x, src.blend(x, y, l_row[x], diagonals(x)));
        }
    }
}

/// [`Pixels::blend`] for eight pixels of a row at once: the same operations lane by lane and in
/// the same order (no fused multiply-adds), the texels fetched with gathers.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{EDGE_MIN, EDGE_RELATIVE, NEAR_TAPS, Pixels, REDUCE_MIN, REDUCE_MUL, SPAN_MAX, WIDE_TAPS};

    type Rgb = [__m256; 3];

    /// The chosen colours (red, green, blue rows, one lane a pixel) of the edge pixels at
    /// `xs` in row `y`; `rows` are the luma rows above, at and below `y`.
    ///
    /// # Safety
    /// The CPU must have AVX2, and every x must be an inside column (1..width-1) and `y` a row
    /// of `source`, so that every texel fetched lies in the image.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn blend8(source: Pixels, y: usize, rows: [&[f32]; 3], xs: &[u32; 8]) -> [[f32; 8]; 3] {
        let [l_up, l_row, l_down] = rows;
        let mut lumas = [[0f32; 8]; 5];
        for (lane, &x) in xs.iter().enumerate() {
            let x = x as usize;
            lumas[0][lane] = l_row[x];
            lumas[1][lane] = l_up[x - 1];
            lumas[2][lane] = l_up[x + 1];
            lumas[3][lane] = l_down[x - 1];
            lumas[4][lane] = l_down[x + 1];
        }
        // SAFETY: each of the five arrays holds eight floats, one register's worth (unaligned
        // loads).
        let [m, nw, ne, sw, se] = lumas.map(|l| unsafe { _mm256_loadu_ps(l.as_ptr()) });
        let l_min = _mm256_min_ps(m, _mm256_min_ps(_mm256_min_ps(nw, ne), _mm256_min_ps(sw, se)));
        let l_max = _mm256_max_ps(m, _mm256_max_ps(_mm256_max_ps(nw, ne), _mm256_max_ps(sw, se)));
        let sign = _mm256_set1_ps(-0.0);
        let d0 = _mm256_xor_ps(_mm256_sub_ps(_mm256_add_ps(nw, ne), _mm256_add_ps(sw, se)), sign);
        let d1 = _mm256_sub_ps(_mm256_add_ps(nw, sw), _mm256_add_ps(ne, se));
        let sum = _mm256_add_ps(_mm256_add_ps(_mm256_add_ps(nw, ne), sw), se);
        let reduce = _mm256_max_ps(
            _mm256_mul_ps(_mm256_mul_ps(sum, _mm256_set1_ps(0.25)), _mm256_set1_ps(REDUCE_MUL)),
            _mm256_set1_ps(REDUCE_MIN),
        );
        let smallest = _mm256_min_ps(_mm256_andnot_ps(sign, d0), _mm256_andnot_ps(sign, d1));
        let scale = _mm256_div_ps(_mm256_set1_ps(1.0), _mm256_add_ps(smallest, reduce));
        let span = |d: __m256| {
            _mm256_max_ps(_mm256_min_ps(_mm256_mul_ps(d, scale), _mm256_set1_ps(SPAN_MAX)), _mm256_set1_ps(-SPAN_MAX))
        };
        let (d0, d1) = (span(d0), span(d1));
        // SAFETY: `xs` is eight `u32`s, 32 bytes, one register's worth (an unaligned load).
        let x = unsafe { _mm256_loadu_si256(xs.as_ptr().cast()) };
        let cx = _mm256_add_ps(_mm256_cvtepi32_ps(x), _mm256_set1_ps(0.5));
        let cy = _mm256_set1_ps(y as f32 + 0.5);
        let tap = |k: f32| {
            let k = _mm256_set1_ps(k);
            // SAFETY: `sample` needs AVX2, which this function's caller guarantees (its `# Safety`);
            // its fetches are clamped to the image.
            unsafe { sample(source, _mm256_add_ps(cx, _mm256_mul_ps(d0, k)), _mm256_add_ps(cy, _mm256_mul_ps(d1, k))) }
        };
        let (a, b) = (tap(NEAR_TAPS[0]), tap(NEAR_TAPS[1]));
        let half = _mm256_set1_ps(0.5);
        let near = [0, 1, 2].map(|i| _mm256_mul_ps(half, _mm256_add_ps(a[i], b[i])));
        let (c, d) = (tap(WIDE_TAPS[0]), tap(WIDE_TAPS[1]));
        let quarter = _mm256_set1_ps(0.25);
        let wide = [0, 1, 2]
            .map(|i| _mm256_add_ps(_mm256_mul_ps(near[i], half), _mm256_mul_ps(quarter, _mm256_add_ps(c[i], d[i]))));
        let l_wide = _mm256_div_ps(
            _mm256_add_ps(
                _mm256_add_ps(
                    _mm256_mul_ps(_mm256_set1_ps(0.299), wide[0]),
                    _mm256_mul_ps(_mm256_set1_ps(0.587), wide[1]),
                ),
                _mm256_mul_ps(_mm256_set1_ps(0.114), wide[2]),
            ),
            _mm256_set1_ps(255.0),
        );
        let outside =
            _mm256_or_ps(_mm256_cmp_ps::<_CMP_LT_OQ>(l_wide, l_min), _mm256_cmp_ps::<_CMP_GT_OQ>(l_wide, l_max));
        let mut out = [[0f32; 8]; 3];
        for (o, (n, w)) in out.iter_mut().zip(near.into_iter().zip(wide)) {
            // SAFETY: `o` holds eight floats, one register's worth (an unaligned store).
            unsafe { _mm256_storeu_ps(o.as_mut_ptr(), _mm256_blendv_ps(w, n, outside)) };
        }
        out
    }

    /// Appends to `xs` the inside columns (1..width-1) of a row that [`super::is_edge`] holds
    /// for, eight at a time; `rows` are the luma rows above, at and below it.
    ///
    /// # Safety
    /// The CPU must have AVX2, and the three rows must be equally long.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn inside_edges(rows: [&[f32]; 3], xs: &mut Vec<u32>) {
        let [l_up, l_row, l_down] = rows;
        let w = l_row.len();
        assert!(l_up.len() == w && l_down.len() == w && w >= 2);
        let (edge_min, relative) = (_mm256_set1_ps(EDGE_MIN), _mm256_set1_ps(EDGE_RELATIVE));
        let mut x = 1;
        while x + 8 < w {
            // SAFETY: columns x-1 ..= x+8 are inside the rows (x + 8 < w).
            let at = |row: &[f32], dx: usize| unsafe { _mm256_loadu_ps(row.as_ptr().add(x + dx - 1)) };
            let (m, nw, ne, sw, se) = (at(l_row, 1), at(l_up, 0), at(l_up, 2), at(l_down, 0), at(l_down, 2));
            let l_min = _mm256_min_ps(m, _mm256_min_ps(_mm256_min_ps(nw, ne), _mm256_min_ps(sw, se)));
            let l_max = _mm256_max_ps(m, _mm256_max_ps(_mm256_max_ps(nw, ne), _mm256_max_ps(sw, se)));
            let threshold = _mm256_max_ps(edge_min, _mm256_mul_ps(l_max, relative));
            let edge = _mm256_cmp_ps::<_CMP_GE_OQ>(_mm256_sub_ps(l_max, l_min), threshold);
            let mut bits = _mm256_movemask_ps(edge) as u32;
            while bits != 0 {
                xs.push((x + bits.trailing_zeros() as usize) as u32);
                bits &= bits - 1;
            }
            x += 8;
        }
        for x in x..w - 1 {
            if super::is_edge(l_row[x], [l_up[x - 1], l_up[x + 1], l_down[x - 1], l_down[x + 1]]) {
                xs.push(x as u32);
            }
        }
    }

    /// [`Pixels::sample`] at eight points.
    ///
    /// # Safety
    /// The CPU must have AVX2. Any points will do: they are clamped to the image, and
    /// `Pixels::new` checked that every pixel of it can be fetched.
    #[target_feature(enable = "avx2")]
    unsafe fn sample(source: Pixels, px: __m256, py: __m256) -> Rgb {
        let (w, h) = (source.width as i32, source.height as i32);
        let half = _mm256_set1_ps(0.5);
        let zero = _mm256_setzero_ps();
        let fx = _mm256_max_ps(_mm256_min_ps(_mm256_sub_ps(px, half), _mm256_set1_ps((w - 1) as f32)), zero);
        let fy = _mm256_max_ps(_mm256_min_ps(_mm256_sub_ps(py, half), _mm256_set1_ps((h - 1) as f32)), zero);
        let (x0, y0) = (_mm256_cvttps_epi32(fx), _mm256_cvttps_epi32(fy));
        let one = _mm256_set1_epi32(1);
        let x1 = _mm256_min_epi32(_mm256_add_epi32(x0, one), _mm256_set1_epi32(w - 1));
        let y1 = _mm256_min_epi32(_mm256_add_epi32(y0, one), _mm256_set1_epi32(h - 1));
        let tx = _mm256_sub_ps(fx, _mm256_cvtepi32_ps(x0));
        let ty = _mm256_sub_ps(fy, _mm256_cvtepi32_ps(y0));
        let ones = _mm256_set1_ps(1.0);
        let (ux, uy) = (_mm256_sub_ps(ones, tx), _mm256_sub_ps(ones, ty));
        let k = [_mm256_mul_ps(ux, uy), _mm256_mul_ps(tx, uy), _mm256_mul_ps(ux, ty), _mm256_mul_ps(tx, ty)];
        let stride = _mm256_set1_epi32(source.stride as i32);
        let (r0, r1) = (_mm256_mullo_epi32(y0, stride), _mm256_mullo_epi32(y1, stride));
        let base: *const i32 = source.bytes.as_ptr().cast();
        let idx =
            [_mm256_add_epi32(r0, x0), _mm256_add_epi32(r0, x1), _mm256_add_epi32(r1, x0), _mm256_add_epi32(r1, x1)];
        // SAFETY: every index is a pixel of the image (x and y clamped to it above), and a pixel
        // is four bytes, the gather's element size.
        let texels = idx.map(|i| unsafe { _mm256_i32gather_epi32::<4>(base, i) });
        let byte = _mm256_set1_epi32(0xff);
        let mut rgb = [_mm256_setzero_ps(); 3];
        for (c, out) in rgb.iter_mut().enumerate() {
            let shift = _mm_cvtsi32_si128(8 * c as i32);
            let t = texels.map(|t| _mm256_cvtepi32_ps(_mm256_and_si256(_mm256_srl_epi32(t, shift), byte)));
            *out = _mm256_add_ps(
                _mm256_add_ps(
                    _mm256_add_ps(_mm256_mul_ps(t[0], k[0]), _mm256_mul_ps(t[1], k[1])),
                    _mm256_mul_ps(t[2], k[2]),
                ),
                _mm256_mul_ps(t[3], k[3]),
            );
        }
        rgb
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

    /// A busy test card (seeded): dots of random colours on a gradient, and hard diagonals,
    /// so that edges of every direction and contrast fall at every column modulo 8.
    fn busy(width: usize, height: usize, seed: u64) -> Vec<u8> {
        let mut state = seed;
        let mut next = move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 33) as u32
        };
        let mut v: Vec<u8> = (0..width * height)
            .flat_map(|i| {
                let (x, y) = (i % width, i / width);
                let g = ((x * 255) / width) as u8;
                if (x + 2 * y) % 37 < 3 { [255, 255 - g, 0, 255] } else { [g, (y % 256) as u8, 128, 255] }
            })
            .collect();
        for _ in 0..width * height / 40 {
            let (cx, cy, r) = (next() as usize % width, next() as usize % height, 1 + next() as usize % 4);
            let c = [next() as u8, next() as u8, next() as u8];
            for y in cy.saturating_sub(r)..(cy + r).min(height) {
                for x in cx.saturating_sub(r)..(cx + r).min(width) {
                    if (x.abs_diff(cx)).pow(2) + (y.abs_diff(cy)).pow(2) <= r * r {
                        v[(y * width + x) * 4..][..3].copy_from_slice(&c);
                    }
                }
            }
        }
        v
    }

    #[test]
    fn both_kernels_write_the_same_bytes() {
        // the kernel is passed in, so nothing is switched for the tests beside this one; what
        // the CPU lacks is said, not skipped in silence
        if Kernel::best() == Kernel::Scalar {
            eprintln!("both_kernels_write_the_same_bytes: AVX2 not on this CPU: not compared");
        }
        for (w, h, seed) in [(203, 77, 1), (64, 40, 2), (17, 3, 3), (3, 19, 4)] {
            let img = busy(w, h, seed);
            let src = Pixels::new(&img, w, h, w * 4).expect("a valid image");
            let mut scalar = vec![0; img.len()];
            smooth_with(src, &mut scalar, Kernel::Scalar);
            assert_ne!(scalar, img, "{w}x{h}: the card has edges to smooth");
            let best = Kernel::best();
            let mut fast = vec![7; img.len()];
            smooth_with(src, &mut fast, best);
            assert_eq!(fast, scalar, "{w}x{h}: {best:?} and the scalar kernel differ");
        }
    }

    #[test]
    fn a_padded_source_gives_the_unpadded_result_and_every_byte_is_written() {
        let (w, h) = (150, 61);
        let img = busy(w, h, 9);
        let mut in_place = img.clone();
        apply(&mut in_place, w, h);
        // rows padded to 640 bytes, as a GPU readback pads them, the padding garbage
        let stride = 640;
        let mut padded = vec![0xab; stride * h];
        for y in 0..h {
            padded[y * stride..][..w * 4].copy_from_slice(&img[y * w * 4..][..w * 4]);
        }
        let mut out = vec![0x55; w * h * 4];
        smooth_into(Pixels::new(&padded, w, h, stride).expect("valid"), &mut out);
        assert_eq!(out, in_place);
    }

    #[test]
    fn sources_the_filter_cannot_read_whole_are_refused() {
        let img = vec![0u8; 10 * 10 * 4];
        assert!(Pixels::new(&img, 10, 10, 40).is_some());
        assert!(Pixels::new(&img, 2, 10, 40).is_none(), "no inside");
        assert!(Pixels::new(&img, 10, 2, 40).is_none(), "no inside");
        assert!(Pixels::new(&img, 10, 10, 42).is_none(), "a stride of part pixels");
        assert!(Pixels::new(&img, 10, 10, 36).is_none(), "rows overlap");
        assert!(Pixels::new(&img, 10, 11, 40).is_none(), "a row missing");
        assert!(Pixels::new(&img[..img.len() - 1], 10, 10, 40).is_none(), "a byte missing");
        // a destination of the wrong size is left alone
        let mut small = vec![9u8; 10];
        smooth_into(Pixels::new(&img, 10, 10, 40).expect("valid"), &mut small);
        assert_eq!(small, vec![9u8; 10]);
    }

    #[test]
    fn images_without_an_inside_are_unchanged() {
        let mut tiny = vec![0, 0, 0, 255, 255, 255, 255, 255];
        let before = tiny.clone();
        apply(&mut tiny, 2, 1);
        assert_eq!(tiny, before);
    }
}
