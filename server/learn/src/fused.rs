//! A whole training step of a calibrated feature (or a reward head) in one pass: gather the
//! minibatch, forward, Bradley-Terry loss, backward and Adam, with no per-layer calls, no copies
//! between layers and no gradient clearing.
//!
//! The step does every floating-point operation of the reference path ([`crate::NetScorer`] with
//! [`crate::train`]) in the same order, element by element, so a network trained here is bit for
//! bit the network the reference trains (tested); what it saves is the work around the arithmetic.
//! It handles the networks the study trains thousands of: hidden layers all [`WIDE`] wide with
//! one activation, one output with no activation ([`FusedShape`]). Anything else, the multi-task
//! trunks among them, goes through the reference path ([`train_net`] picks).
//!
//! Multiplies and adds stay separate instructions (no FMA contraction): that is what keeps every
//! model identical across kernels and instruction sets. On Zen 3 the add pipes are separate from
//! the multiply pipes, so the peak rate is the same; FMA measured 1.1x faster all the same (half
//! the instructions to issue), a gain that would cost every result (BENCHMARKS.md). On a Sapphire
//! Rapids core multiplies and adds share AVX-512's two pipes, so separate instructions cap the
//! products at half its FMA peak; the AVX-512 build runs them at about that cap.

// Index loops over fixed widths are the form the vectoriser turns into whole-register operations.
#![allow(clippy::needless_range_loop)]

use crate::nn::{Activation, Adam, HALF_ROWS, Isa, Layer, Mlp, SupportedIsa, WHOLE_ROWS};
use crate::preference::{Pair, PreferenceLoss, TrainConfig};
use crate::scorers::NetScorer;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

/// Width of every hidden layer the fused step handles (the paper's 32).
pub const WIDE: usize = 32;

/// A network the fused step can train.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FusedShape {
    /// Input width.
    pub inputs: usize,
    /// Hidden layers, each [`WIDE`] wide (0 for a linear model).
    pub hidden_layers: usize,
    /// Their activation.
    pub activation: Activation,
}

impl FusedShape {
    /// The shape of `net`, or `None` when the fused step cannot train it.
    pub fn of(net: &Mlp) -> Option<FusedShape> {
        let (last, hidden) = net.layers.split_last()?;
        let activation = hidden.first().map_or(Activation::Identity, |l| l.activation);
        let widths_fit = hidden.iter().all(|l| l.outputs == WIDE && l.activation == activation)
            && hidden.iter().skip(1).all(|l| l.inputs == WIDE)
            && (hidden.is_empty() || last.inputs == WIDE);
        let fits = widths_fit && last.outputs == 1 && last.activation == Activation::Identity;
        fits.then_some(FusedShape { inputs: net.inputs(), hidden_layers: hidden.len(), activation })
    }

    /// Floating-point operations of one training step on `pairs` pairs (forward, weight and
    /// input gradients; the loss and Adam are not counted): what the bench divides by.
    pub fn flops_per_step(&self, pairs: usize) -> u64 {
        let rows = 2 * pairs as u64;
        let (inputs, wide, hidden) = (self.inputs as u64, WIDE as u64, self.hidden_layers as u64);
        let (forward, input_grads) = if hidden == 0 {
            (inputs, 0)
        } else {
            let inner = (hidden - 1) * wide * wide;
            (inputs * wide + inner + wide, inner + wide)
        };
        // a multiply and an add per weight and row: forward, weight gradient, input gradient
        2 * rows * (2 * forward + input_grads)
    }
}

/// Trains `net` on `pairs` over `rows` as [`crate::train`] trains a [`NetScorer`] (the same
/// batches from `seed`, the same result), through the fused step when the shape allows; returns
/// the trained network and the mean minibatch loss of every epoch.
pub fn train_net(net: Mlp, rows: &[f32], pairs: &[Pair], config: &TrainConfig, seed: u64) -> (Mlp, Vec<f32>) {
    match FusedTraining::new(net, config) {
        Ok(mut fused) => {
            let curve = fused.train(rows, pairs, seed);
            (fused.net, curve)
        }
        Err(net) => {
            let mut scorer = NetScorer::new(net, rows, config);
            let curve = crate::train(&mut scorer, pairs, config, seed);
            (scorer.net, curve)
        }
    }
}

/// The minibatch order of every epoch, drawn from `seed` as [`crate::train`] draws it (what an
/// outside implementation needs to train on the very same batches).
pub struct BatchOrder {
    rng: ChaCha8Rng,
    order: Vec<usize>,
}

impl BatchOrder {
    /// The orders of `pairs` answers from `seed`.
    pub fn new(pairs: usize, seed: u64) -> BatchOrder {
        BatchOrder { rng: ChaCha8Rng::seed_from_u64(seed), order: (0..pairs).collect() }
    }

    /// The next epoch's order: answer indices, cut into batches in turn.
    pub fn shuffle(&mut self) -> &[usize] {
        self.order.shuffle(&mut self.rng);
        &self.order
    }
}

/// A network in training with its optimiser state and every buffer a step needs.
pub struct FusedTraining {
    /// The network.
    pub net: Mlp,
    config: TrainConfig,
    adam: Adam,
    grads: Vec<f32>,
    scratch: Scratch,
}

/// Buffers of one step, sized once for the largest batch.
#[derive(Default)]
struct Scratch {
    /// The batch's input rows: first states, then second states.
    x: Vec<f32>,
    /// Each hidden layer's output, `rows x WIDE` (at least: the buffers only grow).
    hidden: Vec<Vec<f32>>,
    /// The logits.
    z: Vec<f32>,
    labels: Vec<f32>,
    /// The loss gradient with respect to the logits.
    dz: Vec<f32>,
    /// Gradients with respect to a hidden layer's pre-activation output, `rows x WIDE`.
    up: Vec<f32>,
    down: Vec<f32>,
    /// A hidden layer's weights transposed (output-major), for its input gradient.
    wt: Vec<f32>,
    loss: f32,
}

impl FusedTraining {
    /// Ready to train `net` with `config`'s optimiser; gives the network back when its shape is
    /// not one the fused step handles.
    pub fn new(net: Mlp, config: &TrainConfig) -> Result<FusedTraining, Mlp> {
        let Some(shape) = FusedShape::of(&net) else { return Err(net) };
        let rows = 2 * config.batch.max(1);
        let scratch = Scratch {
            x: Vec::with_capacity(rows * shape.inputs),
            hidden: vec![vec![0.0; rows * WIDE]; shape.hidden_layers],
            up: vec![0.0; rows * WIDE],
            down: vec![0.0; rows * WIDE],
            wt: vec![0.0; WIDE * WIDE],
            ..Scratch::default()
        };
        let n = net.len();
        Ok(FusedTraining {
            adam: Adam::new(n, config.lr, config.weight_decay),
            grads: vec![0.0; n],
            net,
            config: *config,
            scratch,
        })
    }

    /// All epochs on `pairs`, the batches drawn from `seed`; the mean minibatch loss per epoch.
    pub fn train(&mut self, rows: &[f32], pairs: &[Pair], seed: u64) -> Vec<f32> {
        self.train_on(SupportedIsa::chosen(), rows, pairs, seed)
    }

    /// [`FusedTraining::train`] on the instruction set `on`, whatever [`crate::nn::set_isa`]
    /// chose (the same network on every one).
    pub fn train_on(&mut self, on: SupportedIsa, rows: &[f32], pairs: &[Pair], seed: u64) -> Vec<f32> {
        crate::ftz::enable_flush_to_zero();
        let mut curve = Vec::with_capacity(self.config.epochs);
        if pairs.is_empty() {
            return curve;
        }
        let mut order = BatchOrder::new(pairs.len(), seed);
        let mut batch = Vec::with_capacity(self.config.batch);
        for _ in 0..self.config.epochs {
            let mut sum = 0.0;
            let mut batches = 0;
            for chunk in order.shuffle().chunks(self.config.batch) {
                batch.clear();
                batch.extend(chunk.iter().map(|&i| pairs[i]));
                sum += self.step_on(on, rows, &batch);
                batches += 1;
            }
            curve.push(sum / batches as f32);
        }
        curve
    }

    /// One step on `batch`; returns its loss.
    pub fn step(&mut self, rows: &[f32], batch: &[Pair]) -> f32 {
        self.step_on(SupportedIsa::chosen(), rows, batch)
    }

    fn step_on(&mut self, on: SupportedIsa, rows: &[f32], batch: &[Pair]) -> f32 {
        self.gradient(on, rows, batch);
        self.adam.step_on(on, &mut self.net.params, &self.grads);
        self.scratch.loss
    }

    /// The loss of `batch` and its gradient with respect to every parameter (no update).
    pub fn loss_and_gradient(&mut self, rows: &[f32], batch: &[Pair]) -> (f32, &[f32]) {
        self.gradient(SupportedIsa::chosen(), rows, batch);
        (self.scratch.loss, &self.grads)
    }

    fn gradient(&mut self, on: SupportedIsa, rows: &[f32], batch: &[Pair]) {
        let s = &mut self.scratch;
        let width = self.net.inputs();
        s.x.clear();
        for p in batch {
            s.x.extend_from_slice(&rows[p.first as usize * width..(p.first as usize + 1) * width]);
        }
        for p in batch {
            s.x.extend_from_slice(&rows[p.second as usize * width..(p.second as usize + 1) * width]);
        }
        s.labels.clear();
        s.labels.extend(batch.iter().map(|p| p.label));
        let r = 2 * batch.len();
        s.z.resize(r, 0.0);
        s.dz.resize(r, 0.0);
        // The wide buffers only grow: an epoch's short last batch would otherwise have them
        // cleared again for the next full one (1% of a training, by the profile).
        if s.up.len() < r * WIDE {
            for h in &mut s.hidden {
                h.resize(r * WIDE, 0.0);
            }
            s.up.resize(r * WIDE, 0.0);
            s.down.resize(r * WIDE, 0.0);
        }
        fused_gradient(on, &self.net.layers, &self.net.params, &mut self.grads, s, &self.config.loss);
    }
}

/// Forward, loss and backward of one minibatch, on the instruction set `on`.
#[allow(unsafe_code)]
fn fused_gradient(
    on: SupportedIsa,
    layers: &[Layer],
    params: &[f32],
    grads: &mut [f32],
    s: &mut Scratch,
    loss: &PreferenceLoss,
) {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2,fma")]
        fn avx2(layers: &[Layer], params: &[f32], grads: &mut [f32], s: &mut Scratch, loss: &PreferenceLoss) {
            gradient_impl::<Avx2Blocks>(layers, params, grads, s, loss)
        }
        #[target_feature(enable = "avx512f,avx2,fma")]
        fn avx512(layers: &[Layer], params: &[f32], grads: &mut [f32], s: &mut Scratch, loss: &PreferenceLoss) {
            gradient_impl::<Avx512Blocks>(layers, params, grads, s, loss)
        }
        match on.isa() {
            // SAFETY: a `SupportedIsa` is made only for an instruction set the CPU was checked at
            // run time to have (`Isa::supported`): here AVX-512 F, AVX2 and FMA.
            Isa::Avx512 => return unsafe { avx512(layers, params, grads, s, loss) },
            // SAFETY: as above, here AVX2 and FMA.
            Isa::Avx2 => return unsafe { avx2(layers, params, grads, s, loss) },
            Isa::Baseline => {}
        }
    }
    gradient_impl::<ScalarMoves>(layers, params, grads, s, loss)
}

/// The steps whose best form differs by instruction set (the arithmetic, and so every result, is
/// the same for all): how 8 x 8 blocks of floats are transposed, and how the three products of
/// a wide layer (forward, weight gradient, input gradient) are cut into blocks of registers.
/// Each form was measured against the others, M = 100 (BENCHMARKS.md).
trait StepForms {
    /// `dst[c * dst_stride + r] = src[r * src_stride + c]` for `r, c < 8`.
    fn transpose8(src: &[f32], src_stride: usize, dst: &mut [f32], dst_stride: usize);

    /// `y = act(x w + b)` into a `WIDE`-wide output.
    fn forward(x: &[f32], w: &[f32], b: &[f32], y: &mut [f32], n_in: usize, act: Activation);

    /// `gw[k, :] = sum_r x[r, k] up[r, :]`, each sum in row order from zero.
    fn weight_grad(x: &[f32], up: &[f32], gw: &mut [f32], n_in: usize);

    /// `down[r, :] = (sum_j up[r, j] wt[j, :])` times the activation's derivative at `y`.
    fn input_grad(wt: &[f32], up: &[f32], y: &[f32], down: &mut [f32], act: Activation);
}

/// Element by element, for any CPU.
struct ScalarMoves;

/// On the baseline's sixteen registers of four lanes: two rows (or inputs) of 32 sums at a time,
/// sixteen accumulators the compiler keeps in registers (AVX2's blocks measured slower here: the
/// step with weight gradients in blocks took 71-75 against 66-69 ms, M = 100).
impl StepForms for ScalarMoves {
    #[inline(always)]
    fn forward(x: &[f32], w: &[f32], b: &[f32], y: &mut [f32], n_in: usize, act: Activation) {
        forward_wide_indexed(x, w, b, y, n_in, act)
    }

    #[inline(always)]
    fn weight_grad(x: &[f32], up: &[f32], gw: &mut [f32], n_in: usize) {
        weight_grad_wide(x, up, gw, n_in)
    }

    #[inline(always)]
    fn input_grad(wt: &[f32], up: &[f32], y: &[f32], down: &mut [f32], act: Activation) {
        input_grad_wide(wt, up, y, down, act)
    }

    #[inline(always)]
    fn transpose8(src: &[f32], src_stride: usize, dst: &mut [f32], dst_stride: usize) {
        for r in 0..8 {
            for c in 0..8 {
                dst[c * dst_stride + r] = src[r * src_stride + c];
            }
        }
    }
}

/// Every product in blocks of `R` rows (weight gradients: `K` inputs) by `C` outputs, fed by two
/// loads and a broadcast per row and step of the sum (the reference path's kernels,
/// [`crate::nn::forward_blocks`]); 8 x 8 transposes in eight loads, 24 AVX2 shuffles and eight
/// stores. Only instantiated inside `avx2` and `avx512`.
struct Blocks<const R: usize, const K: usize, const C: usize>;

/// On AVX2's sixteen registers of eight lanes: four rows (six inputs) by 16 outputs; the step is
/// 1.11x faster than with two rows of 32 sums at a time (M = 100, BENCHMARKS.md).
type Avx2Blocks = Blocks<4, 6, HALF_ROWS>;

/// On AVX-512's 32 registers of sixteen lanes: eight rows (or inputs) a whole row wide, sixteen
/// accumulators, one pass over a layer's weights for all 32 outputs (the block kernel is written
/// in intrinsics: the compiler's own vectorisation went through gathers and scatters for blocks
/// of more than four). 23.6 ms against 30.3 for AVX2's blocks (M = 100, BENCHMARKS.md).
type Avx512Blocks = Blocks<8, 8, WHOLE_ROWS>;

impl<const R: usize, const K: usize, const C: usize> StepForms for Blocks<R, K, C> {
    #[inline(always)]
    fn forward(x: &[f32], w: &[f32], b: &[f32], y: &mut [f32], n_in: usize, act: Activation) {
        crate::nn::forward_blocks::<R, C>(x, w, b, y, n_in, act)
    }

    #[inline(always)]
    fn weight_grad(x: &[f32], up: &[f32], gw: &mut [f32], n_in: usize) {
        crate::nn::weight_grad_blocks::<K, false, C>(x, up, gw, n_in)
    }

    #[inline(always)]
    fn input_grad(wt: &[f32], up: &[f32], y: &[f32], down: &mut [f32], act: Activation) {
        crate::nn::input_grad_blocks::<R, C>(wt, up, down, Some((y, act)))
    }

    #[allow(unsafe_code)]
    #[inline(always)]
    fn transpose8(src: &[f32], src_stride: usize, dst: &mut [f32], dst_stride: usize) {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::*;
            assert!(src.len() >= 7 * src_stride + 8 && dst.len() >= 7 * dst_stride + 8, "8 x 8 blocks");
            // SAFETY: `Blocks` is instantiated only by the AVX2 and AVX-512 builds of the step,
            // which run only for a `SupportedIsa` of AVX2 or AVX-512, both checked to include
            // AVX2; the eight loads of eight floats, `src_stride` apart, and the eight stores,
            // `dst_stride` apart, lie inside the slices (asserted above).
            unsafe {
                let p = src.as_ptr();
                let r: [__m256; 8] = std::array::from_fn(|i| _mm256_loadu_ps(p.add(i * src_stride)));
                let t0 = _mm256_unpacklo_ps(r[0], r[1]);
                let t1 = _mm256_unpackhi_ps(r[0], r[1]);
                let t2 = _mm256_unpacklo_ps(r[2], r[3]);
                let t3 = _mm256_unpackhi_ps(r[2], r[3]);
                let t4 = _mm256_unpacklo_ps(r[4], r[5]);
                let t5 = _mm256_unpackhi_ps(r[4], r[5]);
                let t6 = _mm256_unpacklo_ps(r[6], r[7]);
                let t7 = _mm256_unpackhi_ps(r[6], r[7]);
                let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
                let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
                let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
                let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
                let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
                let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
                let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
                let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
                let out = [
                    _mm256_permute2f128_ps::<0x20>(u0, u4),
                    _mm256_permute2f128_ps::<0x20>(u1, u5),
                    _mm256_permute2f128_ps::<0x20>(u2, u6),
                    _mm256_permute2f128_ps::<0x20>(u3, u7),
                    _mm256_permute2f128_ps::<0x31>(u0, u4),
                    _mm256_permute2f128_ps::<0x31>(u1, u5),
                    _mm256_permute2f128_ps::<0x31>(u2, u6),
                    _mm256_permute2f128_ps::<0x31>(u3, u7),
                ];
                let q = dst.as_mut_ptr();
                for (i, v) in out.into_iter().enumerate() {
                    _mm256_storeu_ps(q.add(i * dst_stride), v);
                }
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        ScalarMoves::transpose8(src, src_stride, dst, dst_stride)
    }
}

#[inline(always)]
fn gradient_impl<T: StepForms>(
    layers: &[Layer],
    params: &[f32],
    grads: &mut [f32],
    s: &mut Scratch,
    loss: &PreferenceLoss,
) {
    let Some((last, hidden)) = layers.split_last() else { return };
    let act = hidden.first().map_or(Activation::Identity, |l| l.activation);
    let weights = |l: &Layer| &params[l.weight_offset..l.bias_offset];
    let biases = |l: &Layer| &params[l.bias_offset..l.bias_offset + l.outputs];

    // the batch's part of the wide buffers, which may be longer
    let n = s.z.len() * WIDE;
    for (l, layer) in hidden.iter().enumerate() {
        let (below, here) = s.hidden.split_at_mut(l);
        let input: &[f32] = if l == 0 { &s.x } else { &below[l - 1][..n] };
        T::forward(input, weights(layer), biases(layer), &mut here[0][..n], layer.inputs, act);
    }
    let top: &[f32] = hidden.len().checked_sub(1).map_or(&s.x, |l| &s.hidden[l][..n]);
    output_forward::<T>(top, weights(last), biases(last)[0], &mut s.z, last.inputs, &mut s.wt);

    s.loss = loss.evaluate(&s.z, &s.labels, &mut s.dz);

    let (gw, gb) = grads[last.weight_offset..last.bias_offset + 1].split_at_mut(last.inputs);
    gb[0] = s.dz.iter().fold(0.0, |acc, &d| acc + d);
    output_weight_grad(top, &s.dz, gw, last.inputs);
    if hidden.is_empty() {
        return;
    }
    output_input_grad(weights(last), &s.dz, top, &mut s.up[..n], act);
    for (l, layer) in hidden.iter().enumerate().rev() {
        let input: &[f32] = if l == 0 { &s.x } else { &s.hidden[l - 1][..n] };
        let (gw, gb) = grads[layer.weight_offset..layer.bias_offset + WIDE].split_at_mut(layer.inputs * WIDE);
        bias_grad(&s.up[..n], gb);
        T::weight_grad(input, &s.up[..n], gw, layer.inputs);
        if l > 0 {
            transpose_wide::<T>(weights(layer), &mut s.wt);
            T::input_grad(&s.wt, &s.up[..n], input, &mut s.down[..n], act);
            std::mem::swap(&mut s.up, &mut s.down);
        }
    }
}

type Row = [f32; WIDE];

#[inline(always)]
fn row(v: &[f32], r: usize) -> &Row {
    v[r * WIDE..(r + 1) * WIDE].try_into().expect("a WIDE row")
}

/// A row to write, as a fixed-size array so the stores vectorise without bounds checks.
#[inline(always)]
fn row_mut(v: &mut [f32], r: usize) -> &mut Row {
    (&mut v[r * WIDE..(r + 1) * WIDE]).try_into().expect("a WIDE row")
}

/// `y = act(x w + b)` into a `WIDE`-wide output, two rows per pass over the weights: the
/// baseline's form.
#[inline(always)]
fn forward_wide_indexed(x: &[f32], w: &[f32], b: &[f32], y: &mut [f32], n_in: usize, act: Activation) {
    let bias: Row = b.try_into().expect("bias width");
    let rows = x.len() / n_in;
    let mut r = 0;
    while r + 2 <= rows {
        let (x0, x1) = (&x[r * n_in..(r + 1) * n_in], &x[(r + 1) * n_in..(r + 2) * n_in]);
        let (mut a0, mut a1) = (bias, bias);
        for k in 0..n_in {
            let wr = row(w, k);
            let (u, v) = (x0[k], x1[k]);
            for j in 0..WIDE {
                a0[j] += u * wr[j];
                a1[j] += v * wr[j];
            }
        }
        let y0 = row_mut(y, r);
        for j in 0..WIDE {
            y0[j] = act.apply(a0[j]);
        }
        let y1 = row_mut(y, r + 1);
        for j in 0..WIDE {
            y1[j] = act.apply(a1[j]);
        }
        r += 2;
    }
    if r < rows {
        let x0 = &x[r * n_in..(r + 1) * n_in];
        let mut a0 = bias;
        for k in 0..n_in {
            let wr = row(w, k);
            for j in 0..WIDE {
                a0[j] += x0[k] * wr[j];
            }
        }
        let y0 = row_mut(y, r);
        for j in 0..WIDE {
            y0[j] = act.apply(a0[j]);
        }
    }
}

/// The single logit of each row. Over a `WIDE`-wide top layer, eight rows at a time: their
/// block is transposed (into `columns`) so the eight sums, each still in input order, are one
/// vector; otherwise (a linear model) row by row.
#[inline(always)]
fn output_forward<T: StepForms>(x: &[f32], w: &[f32], b: f32, z: &mut [f32], n_in: usize, columns: &mut [f32]) {
    let mut r = 0;
    if n_in == WIDE {
        let w: &Row = w.try_into().expect("output weights");
        while r + 8 <= z.len() {
            for k0 in (0..WIDE).step_by(8) {
                T::transpose8(&x[r * WIDE + k0..], WIDE, &mut columns[k0 * 8..], 8);
            }
            let mut acc = [b; 8];
            for k in 0..WIDE {
                let column: &[f32; 8] = columns[k * 8..(k + 1) * 8].try_into().expect("a column of 8");
                for i in 0..8 {
                    acc[i] += column[i] * w[k];
                }
            }
            z[r..r + 8].copy_from_slice(&acc);
            r += 8;
        }
    }
    for (zr, xr) in z[r..].iter_mut().zip(x[r * n_in..].chunks_exact(n_in)) {
        let mut acc = b;
        for (&xk, &wk) in xr.iter().zip(w) {
            acc += xk * wk;
        }
        *zr = acc;
    }
}

/// `gw[k] = sum_r x[r, k] dz[r]` for the output layer.
#[inline(always)]
fn output_weight_grad(x: &[f32], dz: &[f32], gw: &mut [f32], n_in: usize) {
    if n_in == WIDE {
        let mut acc = [0.0f32; WIDE];
        for (r, &d) in dz.iter().enumerate() {
            let xr = row(x, r);
            for k in 0..WIDE {
                acc[k] += xr[k] * d;
            }
        }
        gw.copy_from_slice(&acc);
        return;
    }
    gw.fill(0.0);
    for (xr, &d) in x.chunks_exact(n_in).zip(dz) {
        for (g, &xk) in gw.iter_mut().zip(xr) {
            *g += xk * d;
        }
    }
}

/// The gradient at the top hidden layer's pre-activation: `dz[r] w[k]` times the activation's
/// derivative there.
#[inline(always)]
fn output_input_grad(w: &[f32], dz: &[f32], top: &[f32], up: &mut [f32], act: Activation) {
    let w: &Row = w.try_into().expect("output weights");
    for (r, &d) in dz.iter().enumerate() {
        let (y, u) = (row(top, r), row_mut(up, r));
        for k in 0..WIDE {
            u[k] = (0.0 + d * w[k]) * act.derivative_from_output(y[k]);
        }
    }
}

#[inline(always)]
fn bias_grad(up: &[f32], gb: &mut [f32]) {
    let mut acc = [0.0f32; WIDE];
    for r in 0..up.len() / WIDE {
        let u = row(up, r);
        for j in 0..WIDE {
            acc[j] += u[j];
        }
    }
    gb.copy_from_slice(&acc);
}

/// `gw[k, :] = sum_r x[r, k] up[r, :]`, two input columns per pass over the rows.
#[inline(always)]
fn weight_grad_wide(x: &[f32], up: &[f32], gw: &mut [f32], n_in: usize) {
    let rows = up.len() / WIDE;
    let mut k = 0;
    while k + 2 <= n_in {
        let (mut a0, mut a1) = ([0.0f32; WIDE], [0.0f32; WIDE]);
        for r in 0..rows {
            let (u, v) = (x[r * n_in + k], x[r * n_in + k + 1]);
            let d = row(up, r);
            for j in 0..WIDE {
                a0[j] += u * d[j];
                a1[j] += v * d[j];
            }
        }
        gw[k * WIDE..(k + 1) * WIDE].copy_from_slice(&a0);
        gw[(k + 1) * WIDE..(k + 2) * WIDE].copy_from_slice(&a1);
        k += 2;
    }
    if k < n_in {
        let mut a0 = [0.0f32; WIDE];
        for r in 0..rows {
            let u = x[r * n_in + k];
            let d = row(up, r);
            for j in 0..WIDE {
                a0[j] += u * d[j];
            }
        }
        gw[k * WIDE..(k + 1) * WIDE].copy_from_slice(&a0);
    }
}

#[inline(always)]
fn transpose_wide<T: StepForms>(w: &[f32], wt: &mut [f32]) {
    for k0 in (0..WIDE).step_by(8) {
        for j0 in (0..WIDE).step_by(8) {
            T::transpose8(&w[k0 * WIDE + j0..], WIDE, &mut wt[j0 * WIDE + k0..], WIDE);
        }
    }
}

/// `down[r, :] = (sum_j up[r, j] wt[j, :])` times the activation's derivative at the layer
/// below's output `y`, two rows per pass over the weights.
#[inline(always)]
fn input_grad_wide(wt: &[f32], up: &[f32], y: &[f32], down: &mut [f32], act: Activation) {
    let rows = up.len() / WIDE;
    let mut r = 0;
    while r + 2 <= rows {
        let (u0, u1) = (row(up, r), row(up, r + 1));
        let (mut a0, mut a1) = ([0.0f32; WIDE], [0.0f32; WIDE]);
        for j in 0..WIDE {
            let wr = row(wt, j);
            let (p, q) = (u0[j], u1[j]);
            for i in 0..WIDE {
                a0[i] += p * wr[i];
                a1[i] += q * wr[i];
            }
        }
        let (y0, d0) = (row(y, r), row_mut(down, r));
        for i in 0..WIDE {
            d0[i] = a0[i] * act.derivative_from_output(y0[i]);
        }
        let (y1, d1) = (row(y, r + 1), row_mut(down, r + 1));
        for i in 0..WIDE {
            d1[i] = a1[i] * act.derivative_from_output(y1[i]);
        }
        r += 2;
    }
    if r < rows {
        let u0 = row(up, r);
        let mut a0 = [0.0f32; WIDE];
        for j in 0..WIDE {
            let wr = row(wt, j);
            for i in 0..WIDE {
                a0[i] += u0[j] * wr[i];
            }
        }
        let (y0, d0) = (row(y, r), row_mut(down, r));
        for i in 0..WIDE {
            d0[i] = a0[i] * act.derivative_from_output(y0[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{Activations, Init, IsaCoverage};
    use crate::preference::{PairScorer, train};
    use rand::RngExt;

    fn problem(inputs: usize, n_rows: usize, m: usize, seed: u64) -> (Vec<f32>, Vec<Pair>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let rows: Vec<f32> = (0..n_rows * inputs).map(|_| rng.random_range(0.0..1.0)).collect();
        let pairs = (0..m)
            .map(|_| Pair {
                first: rng.random_range(0..n_rows as u32),
                second: rng.random_range(0..n_rows as u32),
                label: [0.0, 0.5, 1.0][rng.random_range(0..3)],
                head: 0,
            })
            .collect();
        (rows, pairs)
    }

    fn reference(net: Mlp, rows: &[f32], pairs: &[Pair], config: &TrainConfig, seed: u64) -> (Mlp, Vec<f32>) {
        let mut scorer = NetScorer::new(net, rows, config);
        let curve = train(&mut scorer, pairs, config, seed);
        (scorer.net, curve)
    }

    /// [`NetScorer`] on a named instruction set, for networks of one output (the logits are the
    /// outputs and their gradient is `dz`, where `NetScorer` picks and spreads heads).
    struct ReferenceOn<'a> {
        on: SupportedIsa,
        net: Mlp,
        rows: &'a [f32],
        adam: Adam,
        grads: Vec<f32>,
        acts: Activations,
        x: Vec<f32>,
    }

    impl PairScorer for ReferenceOn<'_> {
        fn logits(&mut self, batch: &[Pair], z: &mut Vec<f32>) {
            let width = self.net.inputs();
            self.x.clear();
            for r in batch.iter().map(|p| p.first).chain(batch.iter().map(|p| p.second)) {
                self.x.extend_from_slice(&self.rows[r as usize * width..(r as usize + 1) * width]);
            }
            z.clear();
            z.extend_from_slice(self.net.forward_on(self.on, &self.x, &mut self.acts));
        }
        fn backward(&mut self, _: &[Pair], dz: &[f32]) {
            self.net.backward_on(self.on, &mut self.acts, dz, &mut self.grads, None);
        }
        fn step(&mut self) {
            self.adam.step_on(self.on, &mut self.net.params, &self.grads);
            self.grads.fill(0.0);
        }
    }

    /// [`reference`] on the instruction set `on`.
    fn reference_on(
        on: SupportedIsa,
        net: Mlp,
        rows: &[f32],
        pairs: &[Pair],
        config: &TrainConfig,
        seed: u64,
    ) -> (Mlp, Vec<f32>) {
        assert_eq!(net.outputs(), 1, "one output");
        let n = net.len();
        let adam = Adam::new(n, config.lr, config.weight_decay);
        let (acts, x) = (Activations::default(), Vec::new());
        let mut scorer = ReferenceOn { on, net, rows, adam, grads: vec![0.0; n], acts, x };
        let curve = train(&mut scorer, pairs, config, seed);
        (scorer.net, curve)
    }

    #[test]
    fn trains_the_very_networks_the_reference_path_trains() {
        // a calibrated feature, a reward head (ReLU) and a linear reward; M not a multiple of
        // the batch, so the last batch of each epoch is short (and odd-sized in rows / 4)
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let cases = [
            (
                Mlp::new(
                    &[24, 32, 32, 32, 1],
                    Activation::LeakyRelu,
                    Activation::Identity,
                    Init::XavierLeakyRelu,
                    &mut rng,
                ),
                37,
            ),
            (Mlp::new(&[7, 32, 1], Activation::Relu, Activation::Identity, Init::TorchDefault, &mut rng), 45),
            (Mlp::new(&[3, 1], Activation::Identity, Activation::Identity, Init::TorchDefault, &mut rng), 29),
        ];
        let mut coverage = IsaCoverage::new("trains_the_very_networks_the_reference_path_trains");
        for (net, m) in &cases {
            let (rows, pairs) = problem(net.inputs(), 300, *m, 9);
            let config = TrainConfig { epochs: 40, ..TrainConfig::CALIBRATED_FEATURE };
            assert!(FusedShape::of(net).is_some());
            // the reference path itself, on the process-wide choice; then each instruction set
            // by name, the reference path's kernels and the fused step
            let (want, want_curve) = reference(net.clone(), &rows, &pairs, &config, 5);
            let (got, got_curve) = train_net(net.clone(), &rows, &pairs, &config, 5);
            assert_eq!(got_curve, want_curve, "{} layers: loss curves", net.layers.len());
            assert!(got.params == want.params, "{} layers: parameters differ", net.layers.len());
            assert_ne!(got.params, net.params, "it trained");
            for on in IsaCoverage::on_this_cpu() {
                let (layered, layered_curve) = reference_on(on, net.clone(), &rows, &pairs, &config, 5);
                assert_eq!(layered_curve, want_curve, "{on:?}, {} layers: the reference's curves", net.layers.len());
                assert!(layered.params == want.params, "{on:?}, {} layers: the reference differs", net.layers.len());
                let mut fused = FusedTraining::new(net.clone(), &config).unwrap_or_else(|_| panic!("a fused shape"));
                let fused_curve = fused.train_on(on, &rows, &pairs, 5);
                assert_eq!(fused_curve, want_curve, "{on:?}, {} layers: loss curves", net.layers.len());
                assert!(fused.net.params == want.params, "{on:?}, {} layers: parameters differ", net.layers.len());
                coverage.compared(on);
            }
        }
        coverage.report();
    }

    #[test]
    fn the_fused_gradient_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let net = Mlp::new(
            &[24, 32, 32, 32, 1],
            Activation::LeakyRelu,
            Activation::Identity,
            Init::XavierLeakyRelu,
            &mut rng,
        );
        let (rows, pairs) = problem(24, 50, 9, 2);
        let config = TrainConfig::CALIBRATED_FEATURE;
        let mut fused = FusedTraining::new(net.clone(), &config).unwrap_or_else(|_| panic!("a fused shape"));
        let grads = fused.loss_and_gradient(&rows, &pairs).1.to_vec();
        let loss_at = |params: &[f32]| -> f64 {
            let mut probe = FusedTraining::new(Mlp { params: params.to_vec(), ..net.clone() }, &config)
                .unwrap_or_else(|_| panic!("a fused shape"));
            probe.loss_and_gradient(&rows, &pairs).0 as f64
        };
        let (mut checked, mut kinks) = (0, 0);
        for i in (0..net.len()).step_by(5) {
            let fd = |h: f32| {
                let (mut plus, mut minus) = (net.params.clone(), net.params.clone());
                plus[i] += h;
                minus[i] -= h;
                (loss_at(&plus) - loss_at(&minus)) / (2.0 * h as f64)
            };
            let (coarse, fine) = (fd(1e-2), fd(2.5e-3));
            // a LeakyReLU kink within h of some unit's input: the quotient depends on h
            if (coarse - fine).abs() > 1e-2 * (1.0 + coarse.abs()) {
                kinks += 1;
                continue;
            }
            checked += 1;
            assert!((fine - grads[i] as f64).abs() < 1e-2 * (1.0 + fine.abs()), "param {i}: fd {fine} vs {}", grads[i]);
        }
        assert!(kinks * 10 < checked, "{kinks} kinks among {checked}");
    }

    #[test]
    fn other_shapes_go_through_the_reference_path() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let trunk = Mlp::new(
            &[26, 32, 32, 32, 8],
            Activation::LeakyRelu,
            Activation::Identity,
            Init::XavierLeakyRelu,
            &mut rng,
        );
        let narrow =
            Mlp::new(&[24, 16, 1], Activation::LeakyRelu, Activation::Identity, Init::XavierLeakyRelu, &mut rng);
        assert_eq!(FusedShape::of(&trunk), None);
        assert_eq!(FusedShape::of(&narrow), None);
        let (rows, pairs) = problem(24, 100, 20, 1);
        let config = TrainConfig { epochs: 5, ..TrainConfig::CALIBRATED_FEATURE };
        let (got, _) = train_net(narrow.clone(), &rows, &pairs, &config, 2);
        assert!(got.params == reference(narrow, &rows, &pairs, &config, 2).0.params);
    }

    #[test]
    fn counts_the_flops_of_a_calibrated_feature_step() {
        let shape = FusedShape { inputs: 24, hidden_layers: 3, activation: Activation::LeakyRelu };
        // per row: forward 24*32 + 2*32*32 + 32 = 2848 weights, input gradients 2*32*32 + 32
        assert_eq!(shape.flops_per_step(32), 2 * 64 * (2 * 2848 + 2080));
    }
}
