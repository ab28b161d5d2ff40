//! A small dense-network core sized for calibrated features and reward heads.
//!
//! General frameworks lose at this size to per-operation overhead (a 3 x 32 network on a batch
//! of 64 is a few microseconds of arithmetic), so this is a hand-written MLP: all parameters in
//! one flat `Vec<f32>` (what Adam walks), weights stored input-major (`w[k * out + j]`) so the
//! inner loops run over contiguous outputs and vectorise, and kernels compiled twice, for the
//! x86-64 baseline and for AVX2 + FMA, chosen at run time (the release binary stays portable).

use rand::{Rng, RngExt};

/// Slope of LeakyReLU for negative inputs (PyTorch's default).
pub const LEAKY_SLOPE: f32 = 0.01;

/// A layer's nonlinearity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Activation {
    /// `y = z`.
    Identity,
    /// `y = max(z, 0)`.
    Relu,
    /// `y = z` for `z > 0`, else `0.01 z`.
    LeakyRelu,
}

impl Activation {
    #[inline(always)]
    pub(crate) fn apply(self, z: f32) -> f32 {
        match self {
            Activation::Identity => z,
            Activation::Relu => z.max(0.0),
            Activation::LeakyRelu => {
                if z > 0.0 {
                    z
                } else {
                    LEAKY_SLOPE * z
                }
            }
        }
    }

    /// The derivative, from the layer's *output* (the sign of the output equals the sign of the
    /// input for all three, so no pre-activation needs storing).
    #[inline(always)]
    pub(crate) fn derivative_from_output(self, y: f32) -> f32 {
        match self {
            Activation::Identity => 1.0,
            Activation::Relu => {
                if y > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
            Activation::LeakyRelu => {
                if y > 0.0 {
                    1.0
                } else {
                    LEAKY_SLOPE
                }
            }
        }
    }
}

/// How a layer's weights are drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    /// Xavier (Glorot) uniform with the gain for LeakyReLU, `sqrt(2 / (1 + 0.01^2))`; biases as
    /// PyTorch's default. The calibrated features' and multi-task trunks' initialisation.
    XavierLeakyRelu,
    /// PyTorch's default for `nn.Linear`: weights and biases uniform in `+-1/sqrt(fan_in)`.
    TorchDefault,
}

/// One dense layer's shape and where its parameters sit in the flat vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Layer {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// Its nonlinearity.
    pub activation: Activation,
    /// Offset of the `inputs x outputs` weights (input-major).
    pub weight_offset: usize,
    /// Offset of the `outputs` biases.
    pub bias_offset: usize,
}

/// A multi-layer perceptron.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Mlp {
    /// The layers, input to output.
    pub layers: Vec<Layer>,
    /// Every parameter, layer by layer: weights then biases.
    pub params: Vec<f32>,
}

/// Per-layer outputs of a forward pass, kept for the backward pass; reuse one across steps.
#[derive(Clone, Debug, Default)]
pub struct Activations {
    /// `outputs[0]` is the input batch; `outputs[l + 1]` the output of layer `l`.
    outputs: Vec<Vec<f32>>,
    batch: usize,
    /// Scratch for the backward pass.
    grad_a: Vec<f32>,
    grad_b: Vec<f32>,
}

impl Activations {
    /// The network's output for the last forward pass, `batch x outputs`.
    pub fn output(&self) -> &[f32] {
        self.outputs.last().map(|v| v.as_slice()).unwrap_or(&[])
    }
}

impl Mlp {
    /// A network with layer widths `sizes` (input first), `hidden` after every layer but the
    /// last and `output` after the last, weights drawn by `init` from `rng`.
    ///
    /// # Panics
    /// If `sizes` has fewer than two entries or a zero width: a programming error.
    pub fn new(sizes: &[usize], hidden: Activation, output: Activation, init: Init, rng: &mut impl Rng) -> Mlp {
        assert!(sizes.len() >= 2 && sizes.iter().all(|&s| s > 0), "an MLP needs an input and an output width");
        let mut layers = Vec::new();
        let mut offset = 0;
        for (l, pair) in sizes.windows(2).enumerate() {
            let (inputs, outputs) = (pair[0], pair[1]);
            let activation = if l + 2 == sizes.len() { output } else { hidden };
            layers.push(Layer {
                inputs,
                outputs,
                activation,
                weight_offset: offset,
                bias_offset: offset + inputs * outputs,
            });
            offset += inputs * outputs + outputs;
        }
        let mut params = vec![0.0; offset];
        for layer in &layers {
            let fan_in = layer.inputs as f32;
            let bound_bias = 1.0 / fan_in.sqrt();
            let bound_w = match init {
                Init::XavierLeakyRelu => {
                    let gain = (2.0 / (1.0 + LEAKY_SLOPE * LEAKY_SLOPE)).sqrt();
                    gain * (6.0 / (layer.inputs + layer.outputs) as f32).sqrt()
                }
                Init::TorchDefault => bound_bias,
            };
            for p in &mut params[layer.weight_offset..layer.bias_offset] {
                *p = rng.random_range(-bound_w..=bound_w);
            }
            for p in &mut params[layer.bias_offset..layer.bias_offset + layer.outputs] {
                *p = rng.random_range(-bound_bias..=bound_bias);
            }
        }
        Mlp { layers, params }
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.layers[0].inputs
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        self.layers[self.layers.len() - 1].outputs
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.params.len()
    }

    /// Whether the network has no parameters (never, for one built by [`Mlp::new`]).
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    /// Forward pass over `x` (`batch x inputs`, row-major), keeping every layer's output in
    /// `acts`; returns the output, `batch x outputs`.
    pub fn forward<'a>(&self, x: &[f32], acts: &'a mut Activations) -> &'a [f32] {
        self.forward_on(SupportedIsa::chosen(), x, acts)
    }

    /// [`Mlp::forward`] on the instruction set `on`, whatever [`set_isa`] chose (the same bits
    /// on every one).
    pub fn forward_on<'a>(&self, on: SupportedIsa, x: &[f32], acts: &'a mut Activations) -> &'a [f32] {
        let batch = x.len() / self.inputs();
        acts.batch = batch;
        acts.outputs.resize_with(self.layers.len() + 1, Vec::new);
        acts.outputs[0].clear();
        acts.outputs[0].extend_from_slice(x);
        for (l, layer) in self.layers.iter().enumerate() {
            let (before, after) = acts.outputs.split_at_mut(l + 1);
            let input = &before[l];
            let out = &mut after[0];
            out.resize(batch * layer.outputs, 0.0);
            let w = &self.params[layer.weight_offset..layer.bias_offset];
            let b = &self.params[layer.bias_offset..layer.bias_offset + layer.outputs];
            kernels::forward(on, input, w, b, out, layer.inputs, layer.outputs, layer.activation);
        }
        acts.output()
    }

    /// The outputs for a batch, without keeping activations for a backward pass.
    ///
    /// Evaluations run over tens of thousands of rows (every state of a trajectory set), so the
    /// rows go through the whole network a block at a time, in two cache-sized buffers, rather
    /// than layer by layer over the whole batch (which kept every layer's output, tens of
    /// megabytes, for nothing). Each row's arithmetic is the same either way.
    pub fn predict(&self, x: &[f32]) -> Vec<f32> {
        self.predict_on(SupportedIsa::chosen(), x)
    }

    /// [`Mlp::predict`] on the instruction set `on`, whatever [`set_isa`] chose (the same bits
    /// on every one).
    pub fn predict_on(&self, on: SupportedIsa, x: &[f32]) -> Vec<f32> {
        /// 256 rows of 32 floats: 32 KB a buffer.
        const BLOCK: usize = 256;
        let n_in = self.inputs();
        let rows = x.len().checked_div(n_in).unwrap_or(0);
        let mut out = Vec::with_capacity(rows * self.outputs());
        let (mut here, mut there) = (Vec::new(), Vec::new());
        for block in x[..rows * n_in].chunks(BLOCK * n_in.max(1)) {
            let r = block.len() / n_in;
            for (l, layer) in self.layers.iter().enumerate() {
                let w = &self.params[layer.weight_offset..layer.bias_offset];
                let b = &self.params[layer.bias_offset..layer.bias_offset + layer.outputs];
                there.resize(r * layer.outputs, 0.0);
                let input: &[f32] = if l == 0 { block } else { &here };
                kernels::forward(on, input, w, b, &mut there, layer.inputs, layer.outputs, layer.activation);
                std::mem::swap(&mut here, &mut there);
            }
            out.extend_from_slice(&here);
        }
        out
    }

    /// Backward pass for the last [`Mlp::forward`] on `acts`: adds the gradient of the loss with
    /// respect to every parameter to `grads` (same layout as `params`), given `d_out`, the
    /// gradient with respect to the outputs. If `d_input` is given, it receives the gradient with
    /// respect to the input batch (for a network stacked on another).
    pub fn backward(&self, acts: &mut Activations, d_out: &[f32], grads: &mut [f32], d_input: Option<&mut Vec<f32>>) {
        self.backward_on(SupportedIsa::chosen(), acts, d_out, grads, d_input)
    }

    /// [`Mlp::backward`] on the instruction set `on`, whatever [`set_isa`] chose (the same bits
    /// on every one).
    pub fn backward_on(
        &self,
        on: SupportedIsa,
        acts: &mut Activations,
        d_out: &[f32],
        grads: &mut [f32],
        d_input: Option<&mut Vec<f32>>,
    ) {
        let batch = acts.batch;
        let mut upstream = std::mem::take(&mut acts.grad_a);
        let mut downstream = std::mem::take(&mut acts.grad_b);
        upstream.clear();
        upstream.extend_from_slice(d_out);
        let want_input = d_input.is_some();
        for (l, layer) in self.layers.iter().enumerate().rev() {
            let input = &acts.outputs[l];
            let output = &acts.outputs[l + 1];
            let (gw, gb) = grads[layer.weight_offset..layer.bias_offset + layer.outputs]
                .split_at_mut(layer.inputs * layer.outputs);
            let w = &self.params[layer.weight_offset..layer.bias_offset];
            let need_dx = l > 0 || want_input;
            downstream.resize(if need_dx { batch * layer.inputs } else { 0 }, 0.0);
            kernels::backward(
                on,
                input,
                output,
                w,
                &mut upstream,
                gw,
                gb,
                if need_dx { Some(&mut downstream) } else { None },
                layer.inputs,
                layer.outputs,
                layer.activation,
            );
            std::mem::swap(&mut upstream, &mut downstream);
        }
        if let Some(d) = d_input {
            d.clear();
            d.extend_from_slice(&upstream);
        }
        acts.grad_a = upstream;
        acts.grad_b = downstream;
    }
}

/// The dense kernels, compiled for the baseline target and for AVX2 + FMA.
mod kernels {
    use super::Activation;

    /// Width specialised so the accumulators live in registers.
    const WIDE: usize = 32;

    /// One row of `y = act(x w + b)`: the blocked kernels' leftover rows.
    #[inline(always)]
    fn forward_row<const OUT: usize>(x0: &[f32], w: &[f32], bias: [f32; OUT], y: &mut [f32], act: Activation) {
        let mut a0 = bias;
        for (wr, &u) in w.as_chunks::<OUT>().0.iter().zip(x0) {
            for j in 0..OUT {
                a0[j] += u * wr[j];
            }
        }
        for (yj, &a) in y.iter_mut().zip(&a0) {
            *yj = act.apply(a);
        }
    }

    #[inline(always)]
    fn forward_fixed<const OUT: usize>(x: &[f32], w: &[f32], b: &[f32], y: &mut [f32], n_in: usize, act: Activation) {
        let bias: [f32; OUT] = b.try_into().expect("bias width");
        // rows and weights walked as whole rows in step: no index to check in the inner loop
        let wr_all = w[..n_in * OUT].as_chunks::<OUT>().0;
        let pairs = x.chunks_exact(2 * n_in);
        let last = pairs.remainder();
        let rows = x.len() / n_in;
        let mut y_pairs = y[..rows * OUT].as_chunks_mut::<OUT>().0.chunks_exact_mut(2);
        // two rows at a time: each weight row is loaded once for both
        for (xp, yp) in pairs.zip(&mut y_pairs) {
            let (x0, x1) = xp.split_at(n_in);
            let mut a0 = bias;
            let mut a1 = bias;
            for ((wr, &u), &v) in wr_all.iter().zip(x0).zip(x1) {
                for j in 0..OUT {
                    a0[j] += u * wr[j];
                    a1[j] += v * wr[j];
                }
            }
            for (yr, a) in yp.iter_mut().zip([a0, a1]) {
                for j in 0..OUT {
                    yr[j] = act.apply(a[j]);
                }
            }
        }
        if let Some(y0) = y_pairs.into_remainder().first_mut() {
            forward_row(last, w, bias, y0, act);
        }
    }

    /// A narrow layer (a reward's one output, the baselines' 7-wide embedding, a few training
    /// heads): one row's outputs are too few independent sums to hide the adds' latency, so
    /// `ROWS` rows go at once. Each output is still summed over the inputs in order.
    #[inline(always)]
    fn forward_narrow<const OUT: usize, const ROWS: usize>(
        x: &[f32],
        w: &[f32],
        b: &[f32],
        y: &mut [f32],
        n_in: usize,
        act: Activation,
    ) {
        let bias: [f32; OUT] = b.try_into().expect("bias width");
        let rows = x.len() / n_in;
        let mut r = 0;
        while r + ROWS <= rows {
            let xs = &x[r * n_in..(r + ROWS) * n_in];
            let mut acc = [bias; ROWS];
            for k in 0..n_in {
                let wr: &[f32; OUT] = w[k * OUT..(k + 1) * OUT].try_into().expect("weight row");
                for (i, a) in acc.iter_mut().enumerate() {
                    let u = xs[i * n_in + k];
                    for j in 0..OUT {
                        a[j] += u * wr[j];
                    }
                }
            }
            for (i, a) in acc.iter().enumerate() {
                for j in 0..OUT {
                    y[(r + i) * OUT + j] = act.apply(a[j]);
                }
            }
            r += ROWS;
        }
        for r in r..rows {
            forward_row(&x[r * n_in..(r + 1) * n_in], w, bias, &mut y[r * OUT..(r + 1) * OUT], act);
        }
    }

    /// Most inputs a padded narrow layer copies onto the stack (the trunks' 32, with room).
    const PADDED_INPUTS: usize = 64;

    /// A layer of five to eight outputs (the baselines' 7-wide embedding): its weight rows are
    /// copied once into rows of eight, the lanes past `OUT` zero, so that every row of the batch
    /// is one whole-register multiply and add per input, eight rows at a time. Each output is
    /// still the bias plus the inputs' products in input order; the padding lanes are dropped.
    #[inline(always)]
    fn forward_padded<const OUT: usize>(x: &[f32], w: &[f32], b: &[f32], y: &mut [f32], n_in: usize, act: Activation) {
        let mut wp = [[0.0f32; 8]; PADDED_INPUTS];
        for (row, wk) in wp.iter_mut().zip(w.chunks_exact(OUT)) {
            row[..OUT].copy_from_slice(wk);
        }
        let wp = &wp[..n_in];
        let mut bias = [0.0f32; 8];
        bias[..OUT].copy_from_slice(&b[..OUT]);
        let rows = x.len() / n_in;
        let mut r = 0;
        while r + 8 <= rows {
            let xs = &x[r * n_in..(r + 8) * n_in];
            let mut acc = [bias; 8];
            for (k, wr) in wp.iter().enumerate() {
                for (i, a) in acc.iter_mut().enumerate() {
                    let u = xs[i * n_in + k];
                    for j in 0..8 {
                        a[j] += u * wr[j];
                    }
                }
            }
            for (i, a) in acc.iter().enumerate() {
                for j in 0..OUT {
                    y[(r + i) * OUT + j] = act.apply(a[j]);
                }
            }
            r += 8;
        }
        for r in r..rows {
            let x0 = &x[r * n_in..(r + 1) * n_in];
            let mut a = bias;
            for (&u, wr) in x0.iter().zip(wp) {
                for j in 0..8 {
                    a[j] += u * wr[j];
                }
            }
            for j in 0..OUT {
                y[r * OUT + j] = act.apply(a[j]);
            }
        }
    }

    /// The two-row forms of the wide products: the baseline's (blocks measured slower on its
    /// four-lane registers).
    pub(crate) const TWO_ROWS: usize = 0;

    /// Blocks half a row (16 outputs) wide: two of AVX2's eight-lane registers per row.
    pub(crate) const HALF_ROWS: usize = WIDE / 2;

    /// Blocks a whole row (32 outputs) wide: two of AVX-512's sixteen-lane registers per row.
    /// Only for the AVX-512 builds: [`block_sums`] makes these blocks with AVX-512 instructions.
    pub(crate) const WHOLE_ROWS: usize = WIDE;

    type Row = [f32; WIDE];

    /// `R x C` sums `init[i][c] + sum_t l[(a0 + i) * a_stride + t * t_stride] m[t][c0 + c]`,
    /// each in `t` order, for `i < R`, `c < C`: the one product a wide layer's forward and
    /// backward passes are all made of, cut so that its accumulators stay in registers (eight of
    /// AVX2's sixteen for `4 x 16`, sixteen of AVX-512's 32 for `8 x 32`) while `m`'s rows stream
    /// by, two loads and `R` broadcasts a step. The sums' order does not depend on `R` or `C`,
    /// so every block shape gives the same bits.
    // The index loop is the form measured (the kernel of the tables in BENCHMARKS.md).
    #[allow(unsafe_code, clippy::needless_range_loop)]
    #[inline(always)]
    fn block_sums<const R: usize, const C: usize>(
        l: &[f32],
        a_stride: usize,
        t_stride: usize,
        m: &[Row],
        a0: usize,
        c0: usize,
        init: [[f32; C]; R],
    ) -> [[f32; C]; R] {
        #[cfg(target_arch = "x86_64")]
        if C == WHOLE_ROWS {
            debug_assert_eq!(c0, 0, "a block a whole row wide starts at the row's start");
            // SAFETY: C == WIDE, so `[[f32; C]; R]` and `[Row; R]` are one type (the copies read
            // and write exactly its size); and blocks a whole row wide are made only by the
            // AVX-512 builds (the dispatch's and `fused::Avx512Blocks`), which run only for a
            // `SupportedIsa` of `Isa::Avx512`, that is on CPUs checked to have AVX-512 F.
            unsafe {
                let init = std::mem::transmute_copy::<[[f32; C]; R], [Row; R]>(&init);
                let acc = block_sums_avx512::<R>(l, a_stride, t_stride, m, a0, init);
                return std::mem::transmute_copy::<[Row; R], [[f32; C]; R]>(&acc);
            }
        }
        let mut acc = init;
        let Some(last_t) = m.len().checked_sub(1) else { return acc };
        let base = a0 * a_stride;
        assert!(base + (R - 1) * a_stride + last_t * t_stride < l.len(), "the block's left-hand values");
        for (t, mt) in m.iter().enumerate() {
            let mh: &[f32; C] = mt[c0..c0 + C].try_into().expect("a block's columns");
            for i in 0..R {
                // SAFETY: i < R and t <= last_t, so the index is at most the one asserted above.
                let u = unsafe { *l.get_unchecked(base + i * a_stride + t * t_stride) };
                for c in 0..C {
                    acc[i][c] += u * mh[c];
                }
            }
        }
        acc
    }

    /// [`block_sums`] a whole row wide, in AVX-512's registers: two per row of the block, the
    /// same multiplies and adds in the same order. Written with intrinsics because the compiler,
    /// left to vectorise the index loop itself with AVX-512, went across the block's rows with
    /// gathers and scatters for blocks of more than four inputs (4x slower, measured); with
    /// intrinsics eight rows a block hold sixteen accumulators of AVX-512's 32 registers.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    #[allow(unsafe_code)]
    #[inline]
    fn block_sums_avx512<const R: usize>(
        l: &[f32],
        a_stride: usize,
        t_stride: usize,
        m: &[Row],
        a0: usize,
        init: [Row; R],
    ) -> [Row; R] {
        use std::arch::x86_64::*;
        let Some(last_t) = m.len().checked_sub(1) else { return init };
        let base = a0 * a_stride;
        assert!(base + (R - 1) * a_stride + last_t * t_stride < l.len(), "the block's left-hand values");
        let mut lo = [_mm512_setzero_ps(); R];
        let mut hi = [_mm512_setzero_ps(); R];
        for (i, r) in init.iter().enumerate() {
            // SAFETY: `r` is a `Row` of 32 floats: floats 0..16 and 16..32, one register each
            // (unaligned loads).
            unsafe {
                lo[i] = _mm512_loadu_ps(r.as_ptr());
                hi[i] = _mm512_loadu_ps(r.as_ptr().add(16));
            }
        }
        for (t, mt) in m.iter().enumerate() {
            // SAFETY: `mt` is a `Row` of 32 floats, two registers' worth, as above.
            let (m0, m1) = unsafe { (_mm512_loadu_ps(mt.as_ptr()), _mm512_loadu_ps(mt.as_ptr().add(16))) };
            for i in 0..R {
                // SAFETY: i < R and t <= last_t, so the index is at most the one asserted above.
                let u = _mm512_set1_ps(unsafe { *l.get_unchecked(base + i * a_stride + t * t_stride) });
                lo[i] = _mm512_add_ps(lo[i], _mm512_mul_ps(u, m0));
                hi[i] = _mm512_add_ps(hi[i], _mm512_mul_ps(u, m1));
            }
        }
        let mut acc = [[0.0; WIDE]; R];
        for (row, (first, second)) in acc.iter_mut().zip(lo.iter().zip(&hi)) {
            let (left, right) = row.split_at_mut(16);
            // SAFETY: each half of a row holds sixteen floats, one register's worth (unaligned
            // stores).
            unsafe {
                _mm512_storeu_ps(left.as_mut_ptr(), *first);
                _mm512_storeu_ps(right.as_mut_ptr(), *second);
            }
        }
        acc
    }

    /// `y = act(a)` for a block's row. Callers match `act` and call this with a constant: a loop
    /// that matches it per element falls apart into single lanes and branches (measured), and a
    /// closure the compiler leaves out of line loses the caller's instruction set.
    #[inline(always)]
    fn activate<const C: usize>(act: Activation, a: &[f32; C], y: &mut [f32; C]) {
        for c in 0..C {
            y[c] = act.apply(a[c]);
        }
    }

    /// `d = a act'(y)` for a block's row; matched by its callers as [`activate`] is.
    #[inline(always)]
    fn through_derivative<const C: usize>(act: Activation, a: &[f32; C], y: &[f32; C], d: &mut [f32; C]) {
        for c in 0..C {
            d[c] = a[c] * act.derivative_from_output(y[c]);
        }
    }

    /// Columns `c0..c0 + C` of row `r` of a `WIDE`-wide matrix.
    #[inline(always)]
    fn part<const C: usize>(v: &[f32], r: usize, c0: usize) -> &[f32; C] {
        v[r * WIDE + c0..r * WIDE + c0 + C].try_into().expect("a block's columns")
    }

    #[inline(always)]
    fn part_mut<const C: usize>(v: &mut [f32], r: usize, c0: usize) -> &mut [f32; C] {
        (&mut v[r * WIDE + c0..r * WIDE + c0 + C]).try_into().expect("a block's columns")
    }

    /// `y = act(x w + b)` for a [`WIDE`] output in blocks of `R` rows by `C` outputs (then one
    /// row at a time), each sum over the inputs in order from the bias, as [`forward_fixed`]
    /// adds them. On the kernel alone (a throwaway bench, 64-96 rows): 71-72 GFLOP/s with AVX2
    /// (`4 x 16`) on Zen 3 against 43-47 for [`forward_fixed`]; on a Sapphire Rapids core 64-66
    /// with AVX2 and 92.6 with AVX-512 (`8 x 32`). On the baseline's four-lane registers it is
    /// the slower.
    #[inline(always)]
    pub(crate) fn forward_blocks<const R: usize, const C: usize>(
        x: &[f32],
        w: &[f32],
        b: &[f32],
        y: &mut [f32],
        n_in: usize,
        act: Activation,
    ) {
        let rows = x.len() / n_in;
        let w = w[..n_in * WIDE].as_chunks::<WIDE>().0;
        let bias: &Row = b.try_into().expect("bias width");
        let mut r = 0;
        while r + R <= rows {
            forward_block::<R, C>(x, w, bias, y, n_in, act, r);
            r += R;
        }
        for r in r..rows {
            forward_block::<1, C>(x, w, bias, y, n_in, act, r);
        }
    }

    /// Rows `r0..r0 + R` of [`forward_blocks`].
    #[inline(always)]
    fn forward_block<const R: usize, const C: usize>(
        x: &[f32],
        w: &[Row],
        bias: &Row,
        y: &mut [f32],
        n_in: usize,
        act: Activation,
        r0: usize,
    ) {
        for c0 in (0..WIDE).step_by(C) {
            let init = [*part::<C>(bias, 0, c0); R];
            let acc = block_sums::<R, C>(x, n_in, 1, w, r0, c0, init);
            for (i, a) in acc.iter().enumerate() {
                let yr = part_mut::<C>(y, r0 + i, c0);
                match act {
                    Activation::Identity => activate(Activation::Identity, a, yr),
                    Activation::Relu => activate(Activation::Relu, a, yr),
                    Activation::LeakyRelu => activate(Activation::LeakyRelu, a, yr),
                }
            }
        }
    }

    /// `gw[k, :] = sum_r x[r, k] dz[r, :]` for a [`WIDE`] output (added to `gw` when
    /// `ACCUMULATE`, as the reference path adds every head's gradient), in blocks of `K` inputs
    /// by `C` outputs, then two inputs, then one; each sum over the rows in order. With AVX2,
    /// six at a time (twelve accumulators) measured 1-4% faster than four; a leftover input
    /// alone is latency-bound (two chains of dependent adds), so two go together where they can.
    #[inline(always)]
    pub(crate) fn weight_grad_blocks<const K: usize, const ACCUMULATE: bool, const C: usize>(
        x: &[f32],
        dz: &[f32],
        gw: &mut [f32],
        n_in: usize,
    ) {
        let dz = dz.as_chunks::<WIDE>().0;
        let mut k = 0;
        while k + K <= n_in {
            weight_grad_block::<K, ACCUMULATE, C>(x, dz, gw, n_in, k);
            k += K;
        }
        while k + 2 <= n_in {
            weight_grad_block::<2, ACCUMULATE, C>(x, dz, gw, n_in, k);
            k += 2;
        }
        for k in k..n_in {
            weight_grad_block::<1, ACCUMULATE, C>(x, dz, gw, n_in, k);
        }
    }

    /// Inputs `k0..k0 + K` of [`weight_grad_blocks`].
    #[inline(always)]
    fn weight_grad_block<const K: usize, const ACCUMULATE: bool, const C: usize>(
        x: &[f32],
        dz: &[Row],
        gw: &mut [f32],
        n_in: usize,
        k0: usize,
    ) {
        for c0 in (0..WIDE).step_by(C) {
            let init = std::array::from_fn(|i| if ACCUMULATE { *part::<C>(gw, k0 + i, c0) } else { [0.0; C] });
            let acc = block_sums::<K, C>(x, 1, n_in, dz, k0, c0, init);
            for (i, a) in acc.iter().enumerate() {
                part_mut::<C>(gw, k0 + i, c0).copy_from_slice(a);
            }
        }
    }

    /// `dx[r, :] = sum_j dz[r, j] wt[j, :]` into a [`WIDE`] input over the transposed weights
    /// (`n_out` rows of `wt`), each sum over `j` in order from zero, in blocks of `R` rows by `C`
    /// columns (then one row at a time); times the activation's derivative at the layer below's
    /// output `y` when one is given (the fused step folds it in here).
    #[inline(always)]
    pub(crate) fn input_grad_blocks<const R: usize, const C: usize>(
        wt: &[f32],
        dz: &[f32],
        dx: &mut [f32],
        below: Option<(&[f32], Activation)>,
    ) {
        let wt = wt.as_chunks::<WIDE>().0;
        let n_out = wt.len();
        let rows = dx.len() / WIDE;
        let mut r = 0;
        while r + R <= rows {
            input_grad_block::<R, C>(wt, dz, dx, below, n_out, r);
            r += R;
        }
        for r in r..rows {
            input_grad_block::<1, C>(wt, dz, dx, below, n_out, r);
        }
    }

    /// Rows `r0..r0 + R` of [`input_grad_blocks`].
    #[inline(always)]
    fn input_grad_block<const R: usize, const C: usize>(
        wt: &[Row],
        dz: &[f32],
        dx: &mut [f32],
        below: Option<(&[f32], Activation)>,
        n_out: usize,
        r0: usize,
    ) {
        for c0 in (0..WIDE).step_by(C) {
            let acc = block_sums::<R, C>(dz, n_out, 1, wt, r0, c0, [[0.0; C]; R]);
            for (i, a) in acc.iter().enumerate() {
                let d = part_mut::<C>(dx, r0 + i, c0);
                match below {
                    None => d.copy_from_slice(a),
                    Some((y, act)) => {
                        let y = part::<C>(y, r0 + i, c0);
                        match act {
                            Activation::Identity => through_derivative(Activation::Identity, a, y, d),
                            Activation::Relu => through_derivative(Activation::Relu, a, y, d),
                            Activation::LeakyRelu => through_derivative(Activation::LeakyRelu, a, y, d),
                        }
                    }
                }
            }
        }
    }

    #[inline(always)]
    fn forward_impl<const COLS: usize>(
        x: &[f32],
        w: &[f32],
        b: &[f32],
        y: &mut [f32],
        n_in: usize,
        n_out: usize,
        act: Activation,
    ) {
        let padded = n_in <= PADDED_INPUTS;
        match n_out {
            WIDE => {
                return match COLS {
                    HALF_ROWS => forward_blocks::<4, HALF_ROWS>(x, w, b, y, n_in, act),
                    WHOLE_ROWS => forward_blocks::<8, WHOLE_ROWS>(x, w, b, y, n_in, act),
                    _ => forward_fixed::<WIDE>(x, w, b, y, n_in, act),
                };
            }
            1 => return forward_narrow::<1, 8>(x, w, b, y, n_in, act),
            2 => return forward_narrow::<2, 4>(x, w, b, y, n_in, act),
            3 => return forward_narrow::<3, 4>(x, w, b, y, n_in, act),
            4 => return forward_narrow::<4, 4>(x, w, b, y, n_in, act),
            5 if padded => return forward_padded::<5>(x, w, b, y, n_in, act),
            6 if padded => return forward_padded::<6>(x, w, b, y, n_in, act),
            7 if padded => return forward_padded::<7>(x, w, b, y, n_in, act),
            8 if padded => return forward_padded::<8>(x, w, b, y, n_in, act),
            5 => return forward_narrow::<5, 2>(x, w, b, y, n_in, act),
            6 => return forward_narrow::<6, 2>(x, w, b, y, n_in, act),
            7 => return forward_narrow::<7, 2>(x, w, b, y, n_in, act),
            8 => return forward_narrow::<8, 2>(x, w, b, y, n_in, act),
            _ => {}
        }
        for (xr, yr) in x.chunks_exact(n_in).zip(y.chunks_exact_mut(n_out)) {
            yr.copy_from_slice(b);
            for (k, &xk) in xr.iter().enumerate() {
                let wr = &w[k * n_out..(k + 1) * n_out];
                for (yj, &wj) in yr.iter_mut().zip(wr) {
                    *yj += xk * wj;
                }
            }
            for yj in yr.iter_mut() {
                *yj = act.apply(*yj);
            }
        }
    }

    /// `gw[k, :] += sum_b x[b, k] dz[b, :]`, `KB` rows of `gw` held in registers at once (two for a
    /// wide layer, four or eight for a narrow one), so that there are enough independent sums to
    /// hide the adds' latency; each element still adds the batch's rows in order.
    #[inline(always)]
    fn weight_grad_blocked<const OUT: usize, const KB: usize>(x: &[f32], dz: &[f32], gw: &mut [f32], n_in: usize) {
        let rows = dz.len() / OUT;
        let mut k0 = 0;
        while k0 + KB <= n_in {
            let block = &mut gw[k0 * OUT..(k0 + KB) * OUT];
            let mut acc = [[0.0f32; OUT]; KB];
            for (a, g) in acc.iter_mut().zip(block.chunks_exact(OUT)) {
                a.copy_from_slice(g);
            }
            for r in 0..rows {
                let d: &[f32; OUT] = dz[r * OUT..(r + 1) * OUT].try_into().expect("dz row");
                let xs: &[f32; KB] = x[r * n_in + k0..r * n_in + k0 + KB].try_into().expect("x block");
                for (a, &u) in acc.iter_mut().zip(xs) {
                    for j in 0..OUT {
                        a[j] += u * d[j];
                    }
                }
            }
            for (a, g) in acc.iter().zip(block.chunks_exact_mut(OUT)) {
                g.copy_from_slice(a);
            }
            k0 += KB;
        }
        if k0 < n_in {
            weight_grad_any(&x[k0..], dz, &mut gw[k0 * OUT..], n_in, OUT);
        }
    }

    /// `gw[k, :] += sum_b x[b, k] dz[b, :]` for five to eight outputs: the batch's gradient rows
    /// are copied (64 at a time) into rows of eight, padding lanes zero, and eight rows of `gw`
    /// are held in registers, one whole register each. Each element still adds the batch's rows
    /// in order (a block's sums are stored and picked up again, which changes no bit).
    #[inline(always)]
    fn weight_grad_padded<const OUT: usize>(x: &[f32], dz: &[f32], gw: &mut [f32], n_in: usize) {
        const BLOCK: usize = 64;
        let rows = dz.len() / OUT;
        let mut dp = [[0.0f32; 8]; BLOCK];
        let whole = n_in / 8 * 8;
        for r0 in (0..rows).step_by(BLOCK) {
            let n = BLOCK.min(rows - r0);
            for (row, d) in dp.iter_mut().zip(dz[r0 * OUT..(r0 + n) * OUT].chunks_exact(OUT)) {
                row[..OUT].copy_from_slice(d);
            }
            for k0 in (0..whole).step_by(8) {
                let mut acc = [[0.0f32; 8]; 8];
                for (a, g) in acc.iter_mut().zip(gw[k0 * OUT..(k0 + 8) * OUT].chunks_exact(OUT)) {
                    a[..OUT].copy_from_slice(g);
                }
                for (i, d) in dp[..n].iter().enumerate() {
                    let r = r0 + i;
                    let xs: &[f32; 8] = x[r * n_in + k0..r * n_in + k0 + 8].try_into().expect("x block");
                    for (a, &u) in acc.iter_mut().zip(xs) {
                        for j in 0..8 {
                            a[j] += u * d[j];
                        }
                    }
                }
                for (a, g) in acc.iter().zip(gw[k0 * OUT..(k0 + 8) * OUT].chunks_exact_mut(OUT)) {
                    g.copy_from_slice(&a[..OUT]);
                }
            }
        }
        if whole < n_in {
            weight_grad_any(&x[whole..], dz, &mut gw[whole * OUT..], n_in, OUT);
        }
    }

    /// `gw[k, :] += sum_b x[b, k] dz[b, :]` for any width, rows of the batch in order; `x` may
    /// start part-way into its first row (the columns `gw` covers), rows `n_in` apart.
    #[inline(always)]
    fn weight_grad_any(x: &[f32], dz: &[f32], gw: &mut [f32], n_in: usize, n_out: usize) {
        let cols = gw.len() / n_out;
        for (r, dr) in dz.chunks_exact(n_out).enumerate() {
            let xr = &x[r * n_in..r * n_in + cols];
            for (k, &xk) in xr.iter().enumerate() {
                let gr = &mut gw[k * n_out..(k + 1) * n_out];
                for (g, &dj) in gr.iter_mut().zip(dr) {
                    *g += xk * dj;
                }
            }
        }
    }

    /// `dx[b, :] = sum_j dz[b, j] wt[j, :]` over the transposed weights, `IN` wide in registers.
    #[inline(always)]
    /// Two rows at a time, each weight column loaded once for both (and twice the independent
    /// sums); each element still sums over `j` in order.
    fn input_grad_fixed<const IN: usize>(wt: &[f32], dz: &[f32], dx: &mut [f32], n_out: usize) {
        let pairs = dz.len() / n_out / 2;
        let (dz_pairs, dz_rest) = dz.split_at(pairs * 2 * n_out);
        let (dx_pairs, dx_rest) = dx.split_at_mut(pairs * 2 * IN);
        for (dr, xr) in dz_pairs.chunks_exact(2 * n_out).zip(dx_pairs.chunks_exact_mut(2 * IN)) {
            let (d0, d1) = dr.split_at(n_out);
            let (mut a0, mut a1) = ([0.0f32; IN], [0.0f32; IN]);
            for j in 0..n_out {
                let wr: &[f32; IN] = wt[j * IN..(j + 1) * IN].try_into().expect("weight column");
                let (u, v) = (d0[j], d1[j]);
                for i in 0..IN {
                    a0[i] += u * wr[i];
                    a1[i] += v * wr[i];
                }
            }
            xr[..IN].copy_from_slice(&a0);
            xr[IN..].copy_from_slice(&a1);
        }
        for (dr, xr) in dz_rest.chunks_exact(n_out).zip(dx_rest.chunks_exact_mut(IN)) {
            let mut acc = [0.0f32; IN];
            for (j, &dj) in dr.iter().enumerate() {
                let wr: &[f32; IN] = wt[j * IN..(j + 1) * IN].try_into().expect("weight column");
                for i in 0..IN {
                    acc[i] += dj * wr[i];
                }
            }
            xr.copy_from_slice(&acc);
        }
    }

    /// Dot product with eight accumulators so that it vectorises (floats do not reassociate).
    /// The tests take its order as the definition of a narrow layer's input gradients.
    #[inline(always)]
    pub(super) fn dot(a: &[f32], b: &[f32]) -> f32 {
        let mut acc = [0.0f32; 8];
        let chunks = a.len() / 8;
        for c in 0..chunks {
            for l in 0..8 {
                acc[l] += a[c * 8 + l] * b[c * 8 + l];
            }
        }
        let mut s = 0.0;
        for i in chunks * 8..a.len() {
            s += a[i] * b[i];
        }
        s + acc.iter().sum::<f32>()
    }

    /// `dx[b, k] = dot(w[k, :], dz[b, :])` for a layer of at most eight inputs (the heads over
    /// the 7-wide embedding), `k` in the lanes of one register: [`dot`]'s very sums (eight
    /// partial sums over the outputs by `j % 8`, added in lane order, then the leftover
    /// outputs'), computed for all inputs at once instead of reduced across lanes input by input.
    #[inline(always)]
    fn input_grad_dot_lanes(w: &[f32], dz: &[f32], dx: &mut [f32], n_in: usize, n_out: usize) {
        // the weights transposed, output-major, padding lanes zero
        let mut wt = [[0.0f32; 8]; PADDED_INPUTS];
        for (k, wk) in w.chunks_exact(n_out).enumerate() {
            for (row, &v) in wt.iter_mut().zip(wk) {
                row[k] = v;
            }
        }
        let wt = &wt[..n_out];
        let chunks = n_out / 8;
        // what `Iterator::sum` starts from, so that the sum of the partial sums is `dot`'s
        let neutral: f32 = std::iter::empty::<f32>().sum();
        for (dr, xr) in dz.chunks_exact(n_out).zip(dx.chunks_exact_mut(n_in)) {
            let mut partial = [[0.0f32; 8]; 8];
            for c in 0..chunks {
                for (l, p) in partial.iter_mut().enumerate() {
                    let j = c * 8 + l;
                    let (d, wj) = (dr[j], &wt[j]);
                    for k in 0..8 {
                        p[k] += wj[k] * d;
                    }
                }
            }
            let mut rest = [0.0f32; 8];
            for j in chunks * 8..n_out {
                let (d, wj) = (dr[j], &wt[j]);
                for k in 0..8 {
                    rest[k] += wj[k] * d;
                }
            }
            let mut sum = [neutral; 8];
            for p in &partial {
                for k in 0..8 {
                    sum[k] += p[k];
                }
            }
            for (k, v) in xr.iter_mut().enumerate() {
                *v = rest[k] + sum[k];
            }
        }
    }

    #[allow(clippy::too_many_arguments, unsafe_code)]
    #[inline(always)]
    fn backward_impl<const COLS: usize>(
        x: &[f32],
        y: &[f32],
        w: &[f32],
        dy: &mut [f32],
        gw: &mut [f32],
        gb: &mut [f32],
        dx: Option<&mut Vec<f32>>,
        n_in: usize,
        n_out: usize,
        act: Activation,
    ) {
        if act != Activation::Identity {
            for (d, &yv) in dy.iter_mut().zip(y) {
                *d *= act.derivative_from_output(yv);
            }
        }
        for dr in dy.chunks_exact(n_out) {
            for (gbj, &dj) in gb.iter_mut().zip(dr) {
                *gbj += dj;
            }
        }
        match n_out {
            WIDE => match COLS {
                HALF_ROWS => weight_grad_blocks::<6, true, HALF_ROWS>(x, dy, gw, n_in),
                WHOLE_ROWS => weight_grad_blocks::<8, true, WHOLE_ROWS>(x, dy, gw, n_in),
                _ => weight_grad_blocked::<WIDE, 2>(x, dy, gw, n_in),
            },
            1 => weight_grad_blocked::<1, 8>(x, dy, gw, n_in),
            2 => weight_grad_blocked::<2, 4>(x, dy, gw, n_in),
            3 => weight_grad_blocked::<3, 4>(x, dy, gw, n_in),
            4 => weight_grad_blocked::<4, 4>(x, dy, gw, n_in),
            5 => weight_grad_padded::<5>(x, dy, gw, n_in),
            6 => weight_grad_padded::<6>(x, dy, gw, n_in),
            7 => weight_grad_padded::<7>(x, dy, gw, n_in),
            8 => weight_grad_padded::<8>(x, dy, gw, n_in),
            _ => weight_grad_any(x, dy, gw, n_in, n_out),
        }
        if let Some(dx) = dx {
            if n_in == WIDE && n_out <= 64 {
                // The transposed weights, on the stack; every element is written before use.
                let mut wt = std::mem::MaybeUninit::<[f32; 32 * 64]>::uninit();
                let wt = wt.as_mut_ptr() as *mut f32;
                for k in 0..WIDE {
                    for j in 0..n_out {
                        // SAFETY: j * WIDE + k < n_out * WIDE <= 32 * 64, inside the buffer.
                        unsafe { wt.add(j * WIDE + k).write(w[k * n_out + j]) };
                    }
                }
                // SAFETY: the first n_out * WIDE elements were all written just above.
                let wt = unsafe { std::slice::from_raw_parts(wt, n_out * WIDE) };
                return match COLS {
                    HALF_ROWS => input_grad_blocks::<4, HALF_ROWS>(wt, dy, dx, None),
                    WHOLE_ROWS => input_grad_blocks::<8, WHOLE_ROWS>(wt, dy, dx, None),
                    _ => input_grad_fixed::<WIDE>(wt, dy, dx, n_out),
                };
            }
            if n_in <= 8 && n_out <= PADDED_INPUTS {
                return input_grad_dot_lanes(w, dy, dx, n_in, n_out);
            }
            for (dxr, dr) in dx.chunks_exact_mut(n_in).zip(dy.chunks_exact(n_out)) {
                for (k, v) in dxr.iter_mut().enumerate() {
                    *v = dot(&w[k * n_out..(k + 1) * n_out], dr);
                }
            }
        }
    }

    /// Scalars of one Adam step.
    pub struct AdamStep {
        pub step: f32,
        pub inv_bc2_sqrt: f32,
        pub beta1: f32,
        pub beta2: f32,
        pub eps: f32,
        pub weight_decay: f32,
    }

    #[inline(always)]
    fn adam_impl<const COLS: usize>(h: &AdamStep, params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32]) {
        for (((p, &g), m), v) in params.iter_mut().zip(grads).zip(m.iter_mut()).zip(v.iter_mut()) {
            let g = g + h.weight_decay * *p;
            *m = h.beta1 * *m + (1.0 - h.beta1) * g;
            *v = h.beta2 * *v + (1.0 - h.beta2) * g * g;
            *p -= h.step * *m / ((*v).sqrt() * h.inv_bc2_sqrt + h.eps);
        }
    }

    /// The instruction sets the kernels are compiled for, best first. Every one computes the
    /// same sums in the same order, so a network comes out bit for bit the same on each (tested).
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub enum Isa {
        /// AVX-512 (F), with AVX2 and FMA: sixteen-lane registers, 32 of them.
        Avx512,
        /// AVX2 with FMA.
        Avx2,
        /// The x86-64 baseline (SSE2), or another architecture.
        Baseline,
    }

    impl Isa {
        /// Every instruction set, best first.
        pub const ALL: [Isa; 3] = [Isa::Avx512, Isa::Avx2, Isa::Baseline];

        /// Whether this CPU runs it.
        pub fn supported(self) -> bool {
            match self {
                Isa::Baseline => true,
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
                #[cfg(target_arch = "x86_64")]
                Isa::Avx512 => Isa::Avx2.supported() && is_x86_feature_detected!("avx512f"),
                #[cfg(not(target_arch = "x86_64"))]
                Isa::Avx2 | Isa::Avx512 => false,
            }
        }
    }

    /// An instruction set this CPU was checked to run: what the dispatched kernels and the
    /// `_on` entry points ([`super::Mlp::forward_on`], [`super::Adam::step_on`],
    /// [`crate::fused::FusedTraining::train_on`]) take, so that a caller names the one it wants
    /// (a test comparing them, each on its own) without touching the process-wide choice. Only
    /// [`SupportedIsa::new`], [`SupportedIsa::best`] and the process-wide choice (checked when it
    /// is made) make one, so holding one is the proof that the kernels' `unsafe` calls into
    /// their AVX2 and AVX-512 builds rely on.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub struct SupportedIsa(Isa);

    impl SupportedIsa {
        /// `isa`, if this CPU runs it.
        pub fn new(isa: Isa) -> Option<SupportedIsa> {
            isa.supported().then_some(SupportedIsa(isa))
        }

        /// The best instruction set this CPU runs.
        pub fn best() -> SupportedIsa {
            SupportedIsa(best_isa())
        }

        /// The process-wide choice, [`isa`]: the best unless [`set_isa`] chose another. One
        /// atomic load, what the kernels' dispatch read on every call before the choice was
        /// passed down (the normal entry points read it once and hand it to every layer).
        #[inline]
        pub(crate) fn chosen() -> SupportedIsa {
            // `CHOSEN` only ever holds an instruction set that was checked (`set_isa`,
            // `best_isa`).
            SupportedIsa(isa())
        }

        /// Which one it is.
        pub fn isa(self) -> Isa {
            self.0
        }
    }

    /// The best instruction set this CPU supports.
    pub fn best_isa() -> Isa {
        Isa::ALL.into_iter().find(|i| i.supported()).unwrap_or(Isa::Baseline)
    }

    /// 0 = not chosen yet, else [`encode`]'s number of an instruction set this CPU supports.
    static CHOSEN: std::sync::atomic::AtomicU8 = std::sync::atomic::AtomicU8::new(0);

    fn encode(i: Isa) -> u8 {
        match i {
            Isa::Avx2 => 1,
            Isa::Baseline => 2,
            Isa::Avx512 => 3,
        }
    }

    /// The instruction set the kernels use wherever no [`SupportedIsa`] is passed: the best one
    /// unless [`set_isa`] chose another.
    pub fn isa() -> Isa {
        use std::sync::atomic::Ordering;
        match CHOSEN.load(Ordering::Relaxed) {
            1 => Isa::Avx2,
            2 => Isa::Baseline,
            3 => Isa::Avx512,
            _ => {
                let best = best_isa();
                CHOSEN.store(encode(best), Ordering::Relaxed);
                best
            }
        }
    }

    /// Makes the kernels use `wanted` wherever no [`SupportedIsa`] is passed (for the benchmark,
    /// which times whole trainings on each; tests pass theirs instead, since this choice is the
    /// whole process's); refused, and `false` returned, when the CPU lacks it.
    pub fn set_isa(wanted: Isa) -> bool {
        let supported = wanted.supported();
        if supported {
            CHOSEN.store(encode(wanted), std::sync::atomic::Ordering::Relaxed);
        }
        supported
    }

    /// Compiles `$body` (an `#[inline(always)]` kernel) once per instruction set and runs the
    /// build for the [`SupportedIsa`] passed first (a match on it, no other check); its `COLS`
    /// parameter says how the wide products are cut: [`TWO_ROWS`] on the baseline (where blocks
    /// measured slower), blocks of [`HALF_ROWS`] with AVX2 and of [`WHOLE_ROWS`] with AVX-512, a
    /// block's row filling two registers either way.
    macro_rules! dispatch {
        ($(#[$m:meta])* pub fn $name:ident($($arg:ident: $ty:ty),* $(,)?) => $body:ident) => {
            $(#[$m])*
            #[allow(clippy::too_many_arguments, unsafe_code)]
            pub fn $name(on: SupportedIsa, $($arg: $ty),*) {
                #[cfg(target_arch = "x86_64")]
                {
                    #[allow(clippy::too_many_arguments)]
                    #[target_feature(enable = "avx2,fma")]
                    fn avx2($($arg: $ty),*) { $body::<HALF_ROWS>($($arg),*) }
                    #[allow(clippy::too_many_arguments)]
                    #[target_feature(enable = "avx512f,avx2,fma")]
                    fn avx512($($arg: $ty),*) { $body::<WHOLE_ROWS>($($arg),*) }
                    match on.isa() {
                        // SAFETY: a `SupportedIsa` is made only for an instruction set the CPU was
                        // checked at run time to have (`Isa::supported`): here AVX-512 F, AVX2 and FMA.
                        Isa::Avx512 => return unsafe { avx512($($arg),*) },
                        // SAFETY: as above, here AVX2 and FMA.
                        Isa::Avx2 => return unsafe { avx2($($arg),*) },
                        Isa::Baseline => {}
                    }
                }
                $body::<TWO_ROWS>($($arg),*)
            }
        };
    }

    dispatch! {
        /// One dense layer forward.
        pub fn forward(x: &[f32], w: &[f32], b: &[f32], y: &mut [f32], n_in: usize, n_out: usize, act: Activation) => forward_impl
    }

    dispatch! {
        /// One dense layer backward.
        pub fn backward(
            x: &[f32],
            y: &[f32],
            w: &[f32],
            dy: &mut [f32],
            gw: &mut [f32],
            gb: &mut [f32],
            dx: Option<&mut Vec<f32>>,
            n_in: usize,
            n_out: usize,
            act: Activation,
        ) => backward_impl
    }

    dispatch! {
        /// One Adam update.
        pub fn adam(h: &AdamStep, params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32]) => adam_impl
    }
}

/// The wide layers' block kernels, for the fused step to inline into its own AVX2 and AVX-512 builds.
pub(crate) use kernels::{HALF_ROWS, WHOLE_ROWS, forward_blocks, input_grad_blocks, weight_grad_blocks};
pub use kernels::{Isa, SupportedIsa, best_isa, isa, set_isa};

/// Which instruction sets a test that compares them has run its comparison on. Tests name each
/// one with a [`SupportedIsa`] (never through [`set_isa`], which the tests running beside them
/// would see), and report what this CPU lacks rather than skip it in silence.
#[cfg(test)]
pub(crate) struct IsaCoverage {
    test: &'static str,
    compared: Vec<Isa>,
}

#[cfg(test)]
impl IsaCoverage {
    pub(crate) fn new(test: &'static str) -> IsaCoverage {
        IsaCoverage { test, compared: Vec::new() }
    }

    /// Every instruction set this CPU runs, best first.
    pub(crate) fn on_this_cpu() -> Vec<SupportedIsa> {
        Isa::ALL.into_iter().filter_map(SupportedIsa::new).collect()
    }

    /// Records that the comparison ran (and held) on `on`.
    pub(crate) fn compared(&mut self, on: SupportedIsa) {
        if !self.compared.contains(&on.isa()) {
            self.compared.push(on.isa());
        }
    }

    /// Prints one line naming the instruction sets this CPU lacks, if any, and asserts that at
    /// least the baseline and the best this CPU has were compared.
    pub(crate) fn report(self) {
        let name = |i: Isa| match i {
            Isa::Avx512 => "AVX-512",
            Isa::Avx2 => "AVX2 + FMA",
            Isa::Baseline => "the baseline",
        };
        let missing: Vec<&str> = Isa::ALL.into_iter().filter(|i| !i.supported()).map(name).collect();
        if !missing.is_empty() {
            eprintln!("{}: {} not on this CPU: not compared", self.test, missing.join(", "));
        }
        for needed in [Isa::Baseline, best_isa()] {
            assert!(self.compared.contains(&needed), "{}: {} was not compared", self.test, name(needed));
        }
    }
}

/// Adam with PyTorch-style (L2, coupled) weight decay: the decay is added to the gradient
/// before the moment estimates, as `torch.optim.Adam(weight_decay=..)` does.
#[derive(Clone, Debug, PartialEq)]
pub struct Adam {
    /// Learning rate.
    pub lr: f32,
    /// First-moment decay.
    pub beta1: f32,
    /// Second-moment decay.
    pub beta2: f32,
    /// Added to the denominator.
    pub eps: f32,
    /// L2 coefficient added to the gradient.
    pub weight_decay: f32,
    m: Vec<f32>,
    v: Vec<f32>,
    t: i32,
}

impl Adam {
    /// An optimiser for `n` parameters with PyTorch's default betas and epsilon.
    pub fn new(n: usize, lr: f32, weight_decay: f32) -> Adam {
        Adam { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay, m: vec![0.0; n], v: vec![0.0; n], t: 0 }
    }

    /// One step on `params` with gradient `grads`.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) {
        self.step_on(SupportedIsa::chosen(), params, grads)
    }

    /// [`Adam::step`] on the instruction set `on`, whatever [`set_isa`] chose (the same bits on
    /// every one).
    pub fn step_on(&mut self, on: SupportedIsa, params: &mut [f32], grads: &[f32]) {
        self.t += 1;
        let bc1 = 1.0 - self.beta1.powi(self.t);
        let bc2 = 1.0 - self.beta2.powi(self.t);
        let h = kernels::AdamStep {
            step: self.lr / bc1,
            inv_bc2_sqrt: 1.0 / bc2.sqrt(),
            beta1: self.beta1,
            beta2: self.beta2,
            eps: self.eps,
            weight_decay: self.weight_decay,
        };
        kernels::adam(on, &h, params, grads, &mut self.m, &mut self.v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn net(rng: &mut ChaCha8Rng) -> Mlp {
        Mlp::new(&[5, 11, 9, 3], Activation::LeakyRelu, Activation::Identity, Init::XavierLeakyRelu, rng)
    }

    #[test]
    fn forward_matches_a_hand_computed_network() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut m = Mlp::new(&[2, 2, 1], Activation::LeakyRelu, Activation::Identity, Init::TorchDefault, &mut rng);
        // layer 0: w[k*2 + j], b[j]; layer 1: w[k], b
        m.params.copy_from_slice(&[1.0, -1.0, 2.0, 0.5, 0.1, -0.2, 3.0, -2.0, 0.25]);
        // x = (1, 2): z0 = 1*1 + 2*2 + 0.1 = 5.1; z1 = 1*-1 + 2*0.5 - 0.2 = -0.2 -> leaky -0.002
        // out = 3*5.1 - 2*(-0.002) + 0.25 = 15.554
        let out = m.predict(&[1.0, 2.0]);
        assert!((out[0] - 15.554).abs() < 1e-5, "{out:?}");
    }

    #[test]
    fn every_layer_width_sums_each_output_in_input_order() {
        // The narrow and wide kernels block rows differently; each output must still be the
        // plain in-order sum, bit for bit, whatever the batch's remainder after the blocks.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut coverage = IsaCoverage::new("every_layer_width_sums_each_output_in_input_order");
        for n_out in [1, 2, 3, 4, 5, 6, 7, 8, 9, 32] {
            for (n_in, batch) in [(32, 19), (7, 9), (26, 1), (3, 8)] {
                let layer = Mlp::new(
                    &[n_in, n_out],
                    Activation::LeakyRelu,
                    Activation::LeakyRelu,
                    Init::XavierLeakyRelu,
                    &mut rng,
                );
                let x: Vec<f32> = (0..batch * n_in).map(|_| rng.random_range(-1.0..1.0)).collect();
                let (w, b) = layer.params.split_at(n_in * n_out);
                let expected: Vec<f32> = (0..batch * n_out)
                    .map(|i| {
                        let (r, j) = (i / n_out, i % n_out);
                        let mut z = b[j];
                        for k in 0..n_in {
                            z += x[r * n_in + k] * w[k * n_out + j];
                        }
                        Activation::LeakyRelu.apply(z)
                    })
                    .collect();
                for on in IsaCoverage::on_this_cpu() {
                    let got = layer.predict_on(on, &x);
                    let same = got.iter().zip(&expected).all(|(a, e)| a.to_bits() == e.to_bits());
                    assert!(same, "{n_in} -> {n_out}, batch {batch}, {on:?}: {got:?} against {expected:?}");
                    coverage.compared(on);
                }
            }
        }
        coverage.report();
    }

    #[test]
    fn every_layer_width_accumulates_gradients_in_a_fixed_order() {
        // Weight gradients add the batch's rows in order onto what the gradient held; input
        // gradients of a 32-input layer sum the outputs in order, of any other layer in the
        // eight-lane order of `dot`. Every blocking of rows, inputs and lanes must keep these.
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let mut coverage = IsaCoverage::new("every_layer_width_accumulates_gradients_in_a_fixed_order");
        for n_out in [1, 2, 3, 4, 5, 6, 7, 8, 9, 13, 32] {
            for (n_in, batch) in [(32, 19), (7, 70), (26, 70), (3, 8), (1, 65)] {
                let layer =
                    Mlp::new(&[n_in, n_out], Activation::Identity, Activation::Identity, Init::TorchDefault, &mut rng);
                let x: Vec<f32> = (0..batch * n_in).map(|_| rng.random_range(-1.0..1.0)).collect();
                let dy: Vec<f32> = (0..batch * n_out).map(|_| rng.random_range(-1.0..1.0)).collect();
                let before: Vec<f32> = (0..layer.len()).map(|_| rng.random_range(-1.0..1.0)).collect();
                let w = &layer.params[..n_in * n_out];
                let mut expected_gw = before[..n_in * n_out].to_vec();
                for r in 0..batch {
                    for k in 0..n_in {
                        for j in 0..n_out {
                            expected_gw[k * n_out + j] += x[r * n_in + k] * dy[r * n_out + j];
                        }
                    }
                }
                let expected_dx: Vec<f32> = (0..batch * n_in)
                    .map(|i| {
                        let (r, k) = (i / n_in, i % n_in);
                        let (wk, dr) = (&w[k * n_out..(k + 1) * n_out], &dy[r * n_out..(r + 1) * n_out]);
                        if n_in == 32 {
                            wk.iter().zip(dr).fold(0.0, |acc, (&a, &b)| acc + b * a)
                        } else {
                            super::kernels::dot(wk, dr)
                        }
                    })
                    .collect();
                for on in IsaCoverage::on_this_cpu() {
                    let mut acts = Activations::default();
                    layer.forward_on(on, &x, &mut acts);
                    let mut grads = before.clone();
                    let mut dx = Vec::new();
                    layer.backward_on(on, &mut acts, &dy, &mut grads, Some(&mut dx));
                    let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&grads[..n_in * n_out]), bits(&expected_gw), "{n_in} -> {n_out}, {on:?}: weights");
                    assert_eq!(bits(&dx), bits(&expected_dx), "{n_in} -> {n_out}, batch {batch}, {on:?}: inputs");
                    coverage.compared(on);
                }
            }
        }
        coverage.report();
    }

    #[test]
    fn predict_in_blocks_is_the_forward_pass_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let m =
            Mlp::new(&[26, 32, 32, 7, 1], Activation::LeakyRelu, Activation::Identity, Init::XavierLeakyRelu, &mut rng);
        for rows in [1, 255, 256, 257, 600] {
            let x: Vec<f32> = (0..rows * 26).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut acts = Activations::default();
            let whole = m.forward(&x, &mut acts).to_vec();
            let blocked = m.predict(&x);
            assert_eq!(blocked.len(), rows);
            assert!(whole.iter().zip(&blocked).all(|(a, b)| a.to_bits() == b.to_bits()), "{rows} rows");
        }
        assert!(m.predict(&[]).is_empty());
    }

    #[test]
    fn gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let m = net(&mut rng);
        let batch = 4;
        let x: Vec<f32> = (0..batch * 5).map(|_| rng.random_range(-1.0..1.0)).collect();
        let target: Vec<f32> = (0..batch * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
        // loss = 0.5 * sum (y - t)^2
        let loss = |m: &Mlp, x: &[f32]| -> f64 {
            m.predict(x).iter().zip(&target).map(|(y, t)| 0.5 * ((y - t) as f64).powi(2)).sum()
        };
        let mut acts = Activations::default();
        let y = m.forward(&x, &mut acts).to_vec();
        let d_out: Vec<f32> = y.iter().zip(&target).map(|(y, t)| y - t).collect();
        let mut grads = vec![0.0; m.len()];
        let mut d_input = Vec::new();
        m.backward(&mut acts, &d_out, &mut grads, Some(&mut d_input));
        let h = 1e-3f32;
        for (i, &g) in grads.iter().enumerate() {
            let mut plus = m.clone();
            plus.params[i] += h;
            let mut minus = m.clone();
            minus.params[i] -= h;
            let fd = (loss(&plus, &x) - loss(&minus, &x)) / (2.0 * h as f64);
            assert!((fd - g as f64).abs() < 2e-3 * (1.0 + fd.abs()), "param {i}: fd {fd} vs {g}");
        }
        for i in 0..x.len() {
            let mut xp = x.clone();
            xp[i] += h;
            let mut xm = x.clone();
            xm[i] -= h;
            let fd = (loss(&m, &xp) - loss(&m, &xm)) / (2.0 * h as f64);
            assert!((fd - d_input[i] as f64).abs() < 2e-3 * (1.0 + fd.abs()), "input {i}: fd {fd} vs {}", d_input[i]);
        }
    }

    /// Checks `analytic[i]` against central differences `fd(i, h)` for each `i`. A LeakyReLU kink
    /// within `h` of a unit's input makes the difference quotient depend on `h`; such entries are
    /// skipped (and counted: fewer than one in ten may be), the rest must match.
    fn assert_matches_differences(
        indices: impl Iterator<Item = usize>,
        fd: impl Fn(usize, f32) -> f64,
        analytic: &[f32],
        what: &str,
    ) {
        let h = 1e-3f32;
        let (mut checked, mut kinks) = (0, 0);
        for i in indices {
            let (coarse, fine) = (fd(i, h), fd(i, h / 4.0));
            if (coarse - fine).abs() > 1e-3 * (1.0 + coarse.abs()) {
                kinks += 1;
                continue;
            }
            checked += 1;
            assert!(
                (coarse - analytic[i] as f64).abs() < 2e-3 * (1.0 + coarse.abs()),
                "{what} {i}: fd {coarse} vs {}",
                analytic[i]
            );
        }
        assert!(kinks * 10 < checked, "{kinks} kinks among {checked} {what}s");
    }

    #[test]
    fn gradients_of_the_width_32_kernels_match_finite_differences() {
        // 32-wide layers as in the calibrated features' hidden layers, an odd batch (the two-row
        // forward loop's remainder), and the input gradient of 32-wide layers.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let m =
            Mlp::new(&[32, 32, 32, 1], Activation::LeakyRelu, Activation::Identity, Init::XavierLeakyRelu, &mut rng);
        let batch = 5;
        let x: Vec<f32> = (0..batch * 32).map(|_| rng.random_range(-1.0..1.0)).collect();
        let loss = |m: &Mlp, x: &[f32]| -> f64 { m.predict(x).iter().map(|&y| (y as f64).powi(2) * 0.5).sum() };
        let mut acts = Activations::default();
        let y = m.forward(&x, &mut acts).to_vec();
        let mut grads = vec![0.0; m.len()];
        let mut d_input = Vec::new();
        m.backward(&mut acts, &y, &mut grads, Some(&mut d_input));
        let fd_at = |i: usize, h: f32| {
            let mut plus = m.clone();
            plus.params[i] += h;
            let mut minus = m.clone();
            minus.params[i] -= h;
            (loss(&plus, &x) - loss(&minus, &x)) / (2.0 * h as f64)
        };
        assert_matches_differences((0..m.len()).step_by(7), fd_at, &grads, "param");
        let fd_x = |i: usize, h: f32| {
            let mut xp = x.clone();
            xp[i] += h;
            let mut xm = x.clone();
            xm[i] -= h;
            (loss(&m, &xp) - loss(&m, &xm)) / (2.0 * h as f64)
        };
        assert_matches_differences(0..x.len(), fd_x, &d_input, "input");
        // the specialised forward agrees with a plain per-row evaluation
        for r in 0..batch {
            assert_eq!(m.predict(&x[r * 32..(r + 1) * 32])[0], y[r]);
        }
    }

    #[test]
    fn backward_accumulates_and_relu_blocks_negative_inputs() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut m = Mlp::new(&[1, 1], Activation::Relu, Activation::Relu, Init::TorchDefault, &mut rng);
        m.params.copy_from_slice(&[2.0, 0.0]);
        let mut acts = Activations::default();
        let mut grads = vec![0.0; 2];
        m.forward(&[3.0], &mut acts);
        m.backward(&mut acts, &[1.0], &mut grads, None);
        assert_eq!(grads, vec![3.0, 1.0]);
        m.forward(&[3.0], &mut acts);
        m.backward(&mut acts, &[1.0], &mut grads, None);
        assert_eq!(grads, vec![6.0, 2.0], "gradients add up across calls");
        let mut g2 = vec![0.0; 2];
        m.forward(&[-3.0], &mut acts);
        m.backward(&mut acts, &[1.0], &mut g2, None);
        assert_eq!(g2, vec![0.0, 0.0]);
    }

    #[test]
    fn xavier_bounds_follow_fan_in_and_out() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let m = Mlp::new(&[24, 32, 1], Activation::LeakyRelu, Activation::Identity, Init::XavierLeakyRelu, &mut rng);
        let gain = (2.0f32 / (1.0 + 1e-4)).sqrt();
        let bound = gain * (6.0f32 / 56.0).sqrt();
        let w = &m.params[..24 * 32];
        assert!(w.iter().all(|v| v.abs() <= bound));
        assert!(w.iter().any(|v| v.abs() > 0.9 * bound), "uses the whole range");
        let b = &m.params[24 * 32..24 * 32 + 32];
        assert!(b.iter().all(|v| v.abs() <= 1.0 / 24f32.sqrt()));
    }

    #[test]
    fn adam_first_step_moves_each_parameter_by_lr_against_the_gradient_sign() {
        // With bias correction, step 1 is lr * g / (|g| + eps) = lr * sign(g).
        let mut adam = Adam::new(3, 0.1, 0.0);
        let mut p = vec![1.0, -2.0, 0.5];
        adam.step(&mut p, &[0.3, -4.0, 0.0]);
        assert!((p[0] - 0.9).abs() < 1e-6);
        assert!((p[1] + 1.9).abs() < 1e-6);
        assert_eq!(p[2], 0.5);
        // weight decay is added to the gradient (coupled L2): a zero gradient still decays
        let mut adam = Adam::new(1, 0.1, 0.01);
        let mut p = vec![2.0];
        adam.step(&mut p, &[0.0]);
        assert!((p[0] - 1.9).abs() < 1e-6);
    }

    #[test]
    fn adam_minimises_a_quadratic() {
        let mut adam = Adam::new(2, 0.05, 0.0);
        let mut p = vec![3.0, -2.0];
        for _ in 0..2000 {
            let g = [2.0 * (p[0] - 1.0), 2.0 * (p[1] + 0.5)];
            adam.step(&mut p, &g);
        }
        assert!((p[0] - 1.0).abs() < 1e-3 && (p[1] + 0.5).abs() < 1e-3, "{p:?}");
    }
}
