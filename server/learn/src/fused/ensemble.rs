//! Ensembles for free: `K` networks of one shape trained together, each on its own minibatches
//! (its own seed, its own bootstrap of the answers), as lanes of the same vectors.
//!
//! Every parameter, activation and gradient is stored as `K` consecutive values, one per network,
//! so each multiply and add of a single network's step becomes one `K`-wide vector instruction for
//! all of them: the loops, the loads of the batch's structure and the loop overhead are shared,
//! no weights need transposing and the one-output layer, a sequential sum per row for a single
//! network, is as vectorised as the rest. Each lane does exactly the operations of the fused step
//! ([`super::FusedTraining`]) in the same order, so each network is bit for bit the network
//! trained alone with its seed (tested).

use super::{BatchOrder, FusedShape, WIDE};
use crate::nn::kernels::dispatch;
use crate::nn::{Activation, Adam, Isa, Layer, Mlp, isa};
use crate::preference::{Pair, PreferenceLoss, TrainConfig};

/// Why networks cannot be trained together.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum EnsembleError {
    /// The networks, answer sets and seeds are not equally many.
    #[error("{nets} networks, {answers} answer sets and {seeds} seeds: one of each per member")]
    Counts {
        /// Networks given.
        nets: usize,
        /// Answer sets given.
        answers: usize,
        /// Seeds given.
        seeds: usize,
    },
}

/// One member of an ensemble: its initial network, its answers and its seed (the minibatch order).
pub struct Member<'a> {
    /// The initial network.
    pub net: Mlp,
    /// Its answers (a bootstrap, or all of them).
    pub pairs: &'a [Pair],
    /// Seed of its minibatch order.
    pub seed: u64,
}

/// Trains every member as [`super::train_net`] would train it alone, in groups of 8 (then 4)
/// that share one vectorised step when their shapes match and their answer sets are equally
/// large; the rest alone. Returns each member's network and loss curve, in order.
pub fn train_ensemble(members: Vec<Member<'_>>, rows: &[f32], config: &TrainConfig) -> Vec<(Mlp, Vec<f32>)> {
    let mut out: Vec<Option<(Mlp, Vec<f32>)>> = (0..members.len()).map(|_| None).collect();
    // members that can share a step: same shape, same number of answers
    let mut groups: Vec<(Option<FusedShape>, usize, Vec<usize>)> = Vec::new();
    for (i, m) in members.iter().enumerate() {
        let key = (FusedShape::of(&m.net), m.pairs.len());
        match groups.iter_mut().find(|g| (g.0, g.1) == key) {
            Some(g) => g.2.push(i),
            None => groups.push((key.0, key.1, vec![i])),
        }
    }
    let mut members: Vec<Option<Member<'_>>> = members.into_iter().map(Some).collect();
    for (shape, _, indices) in groups {
        let mut rest = indices.as_slice();
        while shape.is_some() && !rest.is_empty() {
            let take = if rest.len() >= 8 {
                8
            } else if rest.len() >= 4 {
                4
            } else {
                break;
            };
            let (group, tail) = rest.split_at(take);
            let taken: Vec<Member<'_>> = group.iter().filter_map(|&i| members[i].take()).collect();
            let trained =
                if take == 8 { train_lanes::<8>(taken, rows, config) } else { train_lanes::<4>(taken, rows, config) };
            for (&i, result) in group.iter().zip(trained) {
                out[i] = Some(result);
            }
            rest = tail;
        }
        for &i in rest {
            if let Some(m) = members[i].take() {
                out[i] = Some(super::train_net(m.net, rows, m.pairs, config, m.seed));
            }
        }
    }
    out.into_iter().flatten().collect()
}

/// The same, with each member's network, answers and seed given as three lists.
pub fn train_members(
    nets: Vec<Mlp>,
    answers: &[&[Pair]],
    seeds: &[u64],
    rows: &[f32],
    config: &TrainConfig,
) -> Result<Vec<(Mlp, Vec<f32>)>, EnsembleError> {
    if nets.len() != answers.len() || nets.len() != seeds.len() {
        return Err(EnsembleError::Counts { nets: nets.len(), answers: answers.len(), seeds: seeds.len() });
    }
    let members =
        nets.into_iter().zip(answers).zip(seeds).map(|((net, &pairs), &seed)| Member { net, pairs, seed }).collect();
    Ok(train_ensemble(members, rows, config))
}

/// `K` lanes: one value per network.
type Lane<const K: usize> = [f32; K];

/// Buffers of a `K`-lane step; every array is `[... ][lane]`.
struct LaneScratch<const K: usize> {
    x: Vec<Lane<K>>,
    hidden: Vec<Vec<Lane<K>>>,
    z: Vec<Lane<K>>,
    dz: Vec<Lane<K>>,
    up: Vec<Lane<K>>,
    down: Vec<Lane<K>>,
    labels: Vec<Lane<K>>,
    /// One lane's logits, labels and loss gradient, for the shared loss.
    lane_z: Vec<f32>,
    lane_labels: Vec<f32>,
    lane_dz: Vec<f32>,
    loss: Lane<K>,
}

fn train_lanes<const K: usize>(members: Vec<Member<'_>>, rows: &[f32], config: &TrainConfig) -> Vec<(Mlp, Vec<f32>)>
where
    LaneScratch<K>: LaneGradient<K>,
{
    crate::ftz::enable_flush_to_zero();
    let template = members[0].net.clone();
    let (layers, n) = (template.layers.clone(), template.len());
    let m = members[0].pairs.len();
    let width = template.inputs();
    let mut params = vec![[0.0f32; K]; n];
    for (lane, member) in members.iter().enumerate() {
        for (p, &v) in params.iter_mut().zip(&member.net.params) {
            p[lane] = v;
        }
    }
    let mut adam = Adam::new(n * K, config.lr, config.weight_decay);
    let mut grads = vec![[0.0f32; K]; n];
    let hidden = layers.len() - 1;
    let rows_max = 2 * config.batch.max(1);
    let mut s = LaneScratch::<K> {
        x: Vec::with_capacity(rows_max * width),
        hidden: vec![Vec::with_capacity(rows_max * WIDE); hidden],
        z: Vec::new(),
        dz: Vec::new(),
        up: Vec::new(),
        down: Vec::new(),
        labels: Vec::new(),
        lane_z: Vec::new(),
        lane_labels: Vec::new(),
        lane_dz: Vec::new(),
        loss: [0.0; K],
    };
    let mut orders: Vec<BatchOrder> = members.iter().map(|mb| BatchOrder::new(m, mb.seed)).collect();
    let mut curves = vec![Vec::with_capacity(config.epochs); K];
    if m > 0 {
        for _ in 0..config.epochs {
            let epoch: Vec<Vec<usize>> = orders.iter_mut().map(|o| o.shuffle().to_vec()).collect();
            let mut sums = [0.0f32; K];
            let mut batches = 0;
            for start in (0..m).step_by(config.batch.max(1)) {
                let b = config.batch.max(1).min(m - start);
                let r = 2 * b;
                s.x.clear();
                s.x.resize(r * width, [0.0; K]);
                s.labels.clear();
                s.labels.resize(b, [0.0; K]);
                for (lane, member) in members.iter().enumerate() {
                    for (i, &pi) in epoch[lane][start..start + b].iter().enumerate() {
                        let p = member.pairs[pi];
                        s.labels[i][lane] = p.label;
                        for (half, row) in [(0, p.first), (b, p.second)] {
                            let src = &rows[row as usize * width..(row as usize + 1) * width];
                            for (k, &v) in src.iter().enumerate() {
                                s.x[(half + i) * width + k][lane] = v;
                            }
                        }
                    }
                }
                s.z.resize(r, [0.0; K]);
                s.dz.resize(r, [0.0; K]);
                for h in &mut s.hidden {
                    h.resize(r * WIDE, [0.0; K]);
                }
                s.up.resize(r * WIDE, [0.0; K]);
                s.down.resize(r * WIDE, [0.0; K]);
                s.gradient(&layers, &params, &mut grads, &config.loss);
                adam.step(params.as_flattened_mut(), grads.as_flattened());
                for (sum, l) in sums.iter_mut().zip(s.loss) {
                    *sum += l;
                }
                batches += 1;
            }
            for (curve, sum) in curves.iter_mut().zip(sums) {
                curve.push(sum / batches as f32);
            }
        }
    }
    members
        .into_iter()
        .zip(curves)
        .enumerate()
        .map(|(lane, (member, curve))| {
            let mut net = member.net;
            for (v, p) in net.params.iter_mut().zip(&params) {
                *v = p[lane];
            }
            (net, curve)
        })
        .collect()
}

/// The lane step for one `K`, compiled for each instruction set.
trait LaneGradient<const K: usize> {
    fn gradient(&mut self, layers: &[Layer], params: &[Lane<K>], grads: &mut [Lane<K>], loss: &PreferenceLoss);
}

dispatch! {
    fn lanes_gradient_8(layers: &[Layer], params: &[Lane<8>], grads: &mut [Lane<8>], s: &mut LaneScratch<8>, loss: &PreferenceLoss) => lanes_gradient
}

dispatch! {
    fn lanes_gradient_4(layers: &[Layer], params: &[Lane<4>], grads: &mut [Lane<4>], s: &mut LaneScratch<4>, loss: &PreferenceLoss) => lanes_gradient
}

impl LaneGradient<8> for LaneScratch<8> {
    fn gradient(&mut self, layers: &[Layer], params: &[Lane<8>], grads: &mut [Lane<8>], loss: &PreferenceLoss) {
        lanes_gradient_8(layers, params, grads, self, loss)
    }
}

impl LaneGradient<4> for LaneScratch<4> {
    fn gradient(&mut self, layers: &[Layer], params: &[Lane<4>], grads: &mut [Lane<4>], loss: &PreferenceLoss) {
        lanes_gradient_4(layers, params, grads, self, loss)
    }
}

#[inline(always)]
fn lanes_gradient<const K: usize>(
    layers: &[Layer],
    params: &[Lane<K>],
    grads: &mut [Lane<K>],
    s: &mut LaneScratch<K>,
    loss: &PreferenceLoss,
) {
    let Some((last, hidden)) = layers.split_last() else { return };
    let act = hidden.first().map_or(Activation::Identity, |l| l.activation);
    let weights = |l: &Layer| &params[l.weight_offset..l.bias_offset];
    let biases = |l: &Layer| &params[l.bias_offset..l.bias_offset + l.outputs];
    for (l, layer) in hidden.iter().enumerate() {
        let (below, here) = s.hidden.split_at_mut(l);
        let input: &[Lane<K>] = if l == 0 { &s.x } else { &below[l - 1] };
        forward_wide(input, weights(layer), biases(layer), &mut here[0], layer.inputs, act);
    }
    let top: &[Lane<K>] = hidden.len().checked_sub(1).map_or(&s.x, |l| &s.hidden[l]);
    output_forward(top, weights(last), biases(last)[0], &mut s.z, last.inputs);

    // the loss, lane by lane, through the one implementation of it
    let r = s.z.len();
    for lane in 0..K {
        s.lane_z.clear();
        s.lane_z.extend(s.z.iter().map(|z| z[lane]));
        s.lane_labels.clear();
        s.lane_labels.extend(s.labels.iter().map(|y| y[lane]));
        s.lane_dz.resize(r, 0.0);
        s.loss[lane] = loss.evaluate(&s.lane_z, &s.lane_labels, &mut s.lane_dz);
        for (d, &v) in s.dz.iter_mut().zip(&s.lane_dz) {
            d[lane] = v;
        }
    }

    let (gw, gb) = grads[last.weight_offset..last.bias_offset + 1].split_at_mut(last.inputs);
    let mut bias = [0.0f32; K];
    for d in &s.dz {
        add(&mut bias, d);
    }
    gb[0] = bias;
    output_weight_grad(top, &s.dz, gw, last.inputs);
    if hidden.is_empty() {
        return;
    }
    output_input_grad(weights(last), &s.dz, top, &mut s.up, act);
    for (l, layer) in hidden.iter().enumerate().rev() {
        let input: &[Lane<K>] = if l == 0 { &s.x } else { &s.hidden[l - 1] };
        let (gw, gb) = grads[layer.weight_offset..layer.bias_offset + WIDE].split_at_mut(layer.inputs * WIDE);
        bias_grad(&s.up, gb);
        weight_grad_wide(input, &s.up, gw, layer.inputs);
        if l > 0 {
            input_grad_wide(weights(layer), &s.up, input, &mut s.down, act);
            std::mem::swap(&mut s.up, &mut s.down);
        }
    }
}

/// `acc += a * b`, lane by lane.
#[inline(always)]
fn mul_add<const K: usize>(acc: &mut Lane<K>, a: &Lane<K>, b: &Lane<K>) {
    for n in 0..K {
        acc[n] += a[n] * b[n];
    }
}

#[inline(always)]
fn add<const K: usize>(acc: &mut Lane<K>, a: &Lane<K>) {
    for n in 0..K {
        acc[n] += a[n];
    }
}

#[inline(always)]
fn activate<const K: usize>(v: &Lane<K>, act: Activation) -> Lane<K> {
    let mut out = *v;
    for o in &mut out {
        *o = act.apply(*o);
    }
    out
}

/// `v` times the activation's derivative at the outputs `y`.
#[inline(always)]
fn times_derivative<const K: usize>(v: &Lane<K>, y: &Lane<K>, act: Activation) -> Lane<K> {
    let mut out = *v;
    for n in 0..K {
        out[n] *= act.derivative_from_output(y[n]);
    }
    out
}

/// Output units per block: four rows' worth of lane accumulators stay in registers.
const UNITS: usize = 4;

/// `y = act(x w + b)` into `WIDE` outputs: blocks of two rows and `UNITS` outputs.
#[inline(always)]
fn forward_wide<const K: usize>(
    x: &[Lane<K>],
    w: &[Lane<K>],
    b: &[Lane<K>],
    y: &mut [Lane<K>],
    n_in: usize,
    act: Activation,
) {
    let rows = x.len() / n_in;
    let mut r = 0;
    while r < rows {
        let two = r + 1 < rows;
        for j0 in (0..WIDE).step_by(UNITS) {
            let mut a0: [Lane<K>; UNITS] = b[j0..j0 + UNITS].try_into().expect("bias block");
            let mut a1 = a0;
            for k in 0..n_in {
                let wk = &w[k * WIDE + j0..k * WIDE + j0 + UNITS];
                let u = &x[r * n_in + k];
                for (a, wj) in a0.iter_mut().zip(wk) {
                    mul_add(a, u, wj);
                }
                if two {
                    let v = &x[(r + 1) * n_in + k];
                    for (a, wj) in a1.iter_mut().zip(wk) {
                        mul_add(a, v, wj);
                    }
                }
            }
            for u in 0..UNITS {
                y[r * WIDE + j0 + u] = activate(&a0[u], act);
                if two {
                    y[(r + 1) * WIDE + j0 + u] = activate(&a1[u], act);
                }
            }
        }
        r += 2;
    }
}

/// The single logit of each row.
#[inline(always)]
fn output_forward<const K: usize>(x: &[Lane<K>], w: &[Lane<K>], b: Lane<K>, z: &mut [Lane<K>], n_in: usize) {
    for (r, zr) in z.iter_mut().enumerate() {
        let mut acc = b;
        for k in 0..n_in {
            mul_add(&mut acc, &x[r * n_in + k], &w[k]);
        }
        *zr = acc;
    }
}

/// `gw[k] = sum_r x[r, k] dz[r]` for the output layer.
#[inline(always)]
fn output_weight_grad<const K: usize>(x: &[Lane<K>], dz: &[Lane<K>], gw: &mut [Lane<K>], n_in: usize) {
    for k0 in (0..n_in).step_by(8) {
        let k1 = (k0 + 8).min(n_in);
        let mut acc = [[0.0f32; K]; 8];
        for (r, d) in dz.iter().enumerate() {
            for (a, xk) in acc.iter_mut().zip(&x[r * n_in + k0..r * n_in + k1]) {
                mul_add(a, xk, d);
            }
        }
        gw[k0..k1].copy_from_slice(&acc[..k1 - k0]);
    }
}

#[inline(always)]
fn output_input_grad<const K: usize>(
    w: &[Lane<K>],
    dz: &[Lane<K>],
    top: &[Lane<K>],
    up: &mut [Lane<K>],
    act: Activation,
) {
    for (r, d) in dz.iter().enumerate() {
        for k in 0..WIDE {
            let mut v = [0.0f32; K];
            mul_add(&mut v, d, &w[k]);
            up[r * WIDE + k] = times_derivative(&v, &top[r * WIDE + k], act);
        }
    }
}

#[inline(always)]
fn bias_grad<const K: usize>(up: &[Lane<K>], gb: &mut [Lane<K>]) {
    for j0 in (0..WIDE).step_by(8) {
        let mut acc = [[0.0f32; K]; 8];
        for r in 0..up.len() / WIDE {
            for (a, u) in acc.iter_mut().zip(&up[r * WIDE + j0..r * WIDE + j0 + 8]) {
                add(a, u);
            }
        }
        gb[j0..j0 + 8].copy_from_slice(&acc);
    }
}

/// `gw[k, :] = sum_r x[r, k] up[r, :]`: blocks of two inputs and `UNITS` outputs.
#[inline(always)]
fn weight_grad_wide<const K: usize>(x: &[Lane<K>], up: &[Lane<K>], gw: &mut [Lane<K>], n_in: usize) {
    let rows = up.len() / WIDE;
    let mut k = 0;
    while k < n_in {
        let two = k + 1 < n_in;
        for j0 in (0..WIDE).step_by(UNITS) {
            let mut a0 = [[0.0f32; K]; UNITS];
            let mut a1 = a0;
            for r in 0..rows {
                let d = &up[r * WIDE + j0..r * WIDE + j0 + UNITS];
                let u = &x[r * n_in + k];
                for (a, dj) in a0.iter_mut().zip(d) {
                    mul_add(a, u, dj);
                }
                if two {
                    let v = &x[r * n_in + k + 1];
                    for (a, dj) in a1.iter_mut().zip(d) {
                        mul_add(a, v, dj);
                    }
                }
            }
            gw[k * WIDE + j0..k * WIDE + j0 + UNITS].copy_from_slice(&a0);
            if two {
                gw[(k + 1) * WIDE + j0..(k + 1) * WIDE + j0 + UNITS].copy_from_slice(&a1);
            }
        }
        k += 2;
    }
}

/// `down[r, i] = (sum_j up[r, j] w[i, j])` times the derivative at the layer below's output `y`:
/// blocks of two rows and `UNITS` inputs, the weights read in place (no transpose).
#[inline(always)]
fn input_grad_wide<const K: usize>(
    w: &[Lane<K>],
    up: &[Lane<K>],
    y: &[Lane<K>],
    down: &mut [Lane<K>],
    act: Activation,
) {
    let rows = up.len() / WIDE;
    let mut r = 0;
    while r < rows {
        let two = r + 1 < rows;
        for i0 in (0..WIDE).step_by(UNITS) {
            let mut a0 = [[0.0f32; K]; UNITS];
            let mut a1 = a0;
            for j in 0..WIDE {
                let p = &up[r * WIDE + j];
                for (u, a) in a0.iter_mut().enumerate() {
                    mul_add(a, p, &w[(i0 + u) * WIDE + j]);
                }
                if two {
                    let q = &up[(r + 1) * WIDE + j];
                    for (u, a) in a1.iter_mut().enumerate() {
                        mul_add(a, q, &w[(i0 + u) * WIDE + j]);
                    }
                }
            }
            for u in 0..UNITS {
                down[r * WIDE + i0 + u] = times_derivative(&a0[u], &y[r * WIDE + i0 + u], act);
                if two {
                    down[(r + 1) * WIDE + i0 + u] = times_derivative(&a1[u], &y[(r + 1) * WIDE + i0 + u], act);
                }
            }
        }
        r += 2;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{Init, set_isa};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn answers(n_rows: usize, m: usize, seed: u64) -> Vec<Pair> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..m)
            .map(|_| Pair {
                first: rng.random_range(0..n_rows as u32),
                second: rng.random_range(0..n_rows as u32),
                label: [0.0, 0.5, 1.0][rng.random_range(0..3)],
                head: 0,
            })
            .collect()
    }

    #[test]
    fn each_member_is_the_network_trained_alone_with_its_seed() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let rows: Vec<f32> = (0..200 * 24).map(|_| rng.random_range(0.0..1.0)).collect();
        // 13 members: a group of 8, a group of 4 and one alone; each its own bootstrap
        let sets: Vec<Vec<Pair>> = (0..13).map(|k| answers(200, 37, 100 + k)).collect();
        let config = TrainConfig { epochs: 30, ..TrainConfig::CALIBRATED_FEATURE };
        for isa in [Isa::Baseline, Isa::Avx2] {
            if !set_isa(isa) {
                continue;
            }
            let nets: Vec<Mlp> = (0..13).map(crate::CalibratedFeature::init_net).collect();
            let seeds: Vec<u64> = (0..13).map(|k| 1000 + k).collect();
            let refs: Vec<&[Pair]> = sets.iter().map(|s| s.as_slice()).collect();
            let together = train_members(nets.clone(), &refs, &seeds, &rows, &config).expect("equal counts");
            assert_eq!(together.len(), 13);
            for (k, (net, curve)) in together.iter().enumerate() {
                let (alone, alone_curve) = super::super::train_net(nets[k].clone(), &rows, &sets[k], &config, seeds[k]);
                assert_eq!(curve, &alone_curve, "{isa:?}, member {k}: loss curve");
                assert!(net.params == alone.params, "{isa:?}, member {k}: parameters differ");
            }
        }
        set_isa(crate::nn::best_isa());
    }

    #[test]
    fn reward_heads_and_odd_shapes_train_together_or_alone_alike() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let rows: Vec<f32> = (0..100 * 7).map(|_| rng.random_range(0.0..1.0)).collect();
        let set = answers(100, 21, 3);
        let config = TrainConfig { epochs: 20, ..TrainConfig::CALIBRATED_FEATURE };
        let nets: Vec<Mlp> = (0..4)
            .map(|k| {
                let mut rng = ChaCha8Rng::seed_from_u64(k);
                Mlp::new(&[7, 32, 1], Activation::Relu, Activation::Identity, Init::TorchDefault, &mut rng)
            })
            .collect();
        let refs = vec![set.as_slice(); 4];
        let together = train_members(nets.clone(), &refs, &[1, 2, 3, 4], &rows, &config).expect("equal counts");
        for (k, (net, _)) in together.iter().enumerate() {
            let alone = super::super::train_net(nets[k].clone(), &rows, &set, &config, k as u64 + 1).0;
            assert!(net.params == alone.params, "member {k}");
        }
        assert_eq!(
            train_members(nets, &refs[..3], &[1, 2, 3, 4], &rows, &config).err(),
            Some(EnsembleError::Counts { nets: 4, answers: 3, seeds: 4 })
        );
    }
}
