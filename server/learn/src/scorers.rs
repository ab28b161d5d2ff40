//! [`PairScorer`]s for the network shapes the paper trains.

use crate::nn::{Activations, Adam, Mlp};
use crate::preference::{Pair, PairScorer, TrainConfig};

/// Gathers the rows of a batch's first states, then its second states, into `x`.
fn gather(rows: &[f32], width: usize, batch: &[Pair], x: &mut Vec<f32>) {
    x.clear();
    for p in batch {
        let r = p.first as usize * width;
        x.extend_from_slice(&rows[r..r + width]);
    }
    for p in batch {
        let r = p.second as usize * width;
        x.extend_from_slice(&rows[r..r + width]);
    }
}

/// Picks each pair's head from a `2B x heads` output into `z`.
fn select(out: &[f32], heads: usize, batch: &[Pair], z: &mut Vec<f32>) {
    let b = batch.len();
    z.clear();
    z.extend((0..2 * b).map(|i| out[i * heads + batch[i % b].head as usize]));
}

/// Spreads `dz` back onto the selected heads of a `2B x heads` output gradient.
fn spread(dz: &[f32], heads: usize, batch: &[Pair], d_out: &mut Vec<f32>) {
    let b = batch.len();
    d_out.clear();
    d_out.resize(2 * b * heads, 0.0);
    for (i, &g) in dz.iter().enumerate() {
        d_out[i * heads + batch[i % b].head as usize] = g;
    }
}

/// One network over fixed input rows (a calibrated feature, a linear reward over frozen
/// features, or a reward head over frozen embeddings).
pub struct NetScorer<'a> {
    /// The network being trained.
    pub net: Mlp,
    rows: &'a [f32],
    adam: Adam,
    grads: Vec<f32>,
    acts: Activations,
    x: Vec<f32>,
    d_out: Vec<f32>,
}

impl<'a> NetScorer<'a> {
    /// Trains `net` on `rows` (`n x net.inputs()`, row-major) with `config`'s optimiser.
    pub fn new(net: Mlp, rows: &'a [f32], config: &TrainConfig) -> NetScorer<'a> {
        let n = net.len();
        NetScorer {
            net,
            rows,
            adam: Adam::new(n, config.lr, config.weight_decay),
            grads: vec![0.0; n],
            acts: Activations::default(),
            x: Vec::new(),
            d_out: Vec::new(),
        }
    }
}

impl PairScorer for NetScorer<'_> {
    fn logits(&mut self, batch: &[Pair], z: &mut Vec<f32>) {
        gather(self.rows, self.net.inputs(), batch, &mut self.x);
        let out = self.net.forward(&self.x, &mut self.acts);
        select(out, self.net.outputs(), batch, z);
    }
    fn backward(&mut self, batch: &[Pair], dz: &[f32]) {
        spread(dz, self.net.outputs(), batch, &mut self.d_out);
        self.net.backward(&mut self.acts, &self.d_out, &mut self.grads, None);
    }
    fn step(&mut self) {
        self.adam.step(&mut self.net.params, &self.grads);
        self.grads.fill(0.0);
    }
}

/// Two networks stacked, `upper(lower(x))`: a multi-task trunk with its training heads, or a
/// trunk with a reward head being fine-tuned together. With `train_lower = false` the trunk
/// stays fixed (but then precomputing its embeddings and using [`NetScorer`] is faster).
pub struct StackedScorer<'a> {
    /// The trunk.
    pub lower: Mlp,
    /// The head(s).
    pub upper: Mlp,
    train_lower: bool,
    rows: &'a [f32],
    adam_lower: Adam,
    adam_upper: Adam,
    grads_lower: Vec<f32>,
    grads_upper: Vec<f32>,
    acts_lower: Activations,
    acts_upper: Activations,
    x: Vec<f32>,
    d_out: Vec<f32>,
    d_mid: Vec<f32>,
}

impl<'a> StackedScorer<'a> {
    /// Trains `upper` (and `lower` if `train_lower`) on `rows` (`n x lower.inputs()`).
    pub fn new(lower: Mlp, upper: Mlp, train_lower: bool, rows: &'a [f32], config: &TrainConfig) -> StackedScorer<'a> {
        let (nl, nu) = (lower.len(), upper.len());
        StackedScorer {
            lower,
            upper,
            train_lower,
            rows,
            adam_lower: Adam::new(nl, config.lr, config.weight_decay),
            adam_upper: Adam::new(nu, config.lr, config.weight_decay),
            grads_lower: vec![0.0; nl],
            grads_upper: vec![0.0; nu],
            acts_lower: Activations::default(),
            acts_upper: Activations::default(),
            x: Vec::new(),
            d_out: Vec::new(),
            d_mid: Vec::new(),
        }
    }
}

impl PairScorer for StackedScorer<'_> {
    fn logits(&mut self, batch: &[Pair], z: &mut Vec<f32>) {
        gather(self.rows, self.lower.inputs(), batch, &mut self.x);
        let mid = self.lower.forward(&self.x, &mut self.acts_lower);
        let out = self.upper.forward(mid, &mut self.acts_upper);
        select(out, self.upper.outputs(), batch, z);
    }
    fn backward(&mut self, batch: &[Pair], dz: &[f32]) {
        spread(dz, self.upper.outputs(), batch, &mut self.d_out);
        let d_mid = if self.train_lower { Some(&mut self.d_mid) } else { None };
        self.upper.backward(&mut self.acts_upper, &self.d_out, &mut self.grads_upper, d_mid);
        if self.train_lower {
            self.lower.backward(&mut self.acts_lower, &self.d_mid, &mut self.grads_lower, None);
        }
    }
    fn step(&mut self) {
        self.adam_upper.step(&mut self.upper.params, &self.grads_upper);
        self.grads_upper.fill(0.0);
        if self.train_lower {
            self.adam_lower.step(&mut self.lower.params, &self.grads_lower);
            self.grads_lower.fill(0.0);
        }
    }
}
