//! Float32 training of the BP network, post-training int8 quantization, evaluation and the
//! logistic-regression baseline (std; used by `ugv-perception train` and the blob test).
//!
//! Training: on-line back-propagation (one sample at a time, shuffled each epoch with a
//! seeded generator), learning rate 0.1 and 2000 epochs by default (paper 000), sigmoid hidden
//! units, soft-max outputs with the cross-entropy loss (its gradient at the output is
//! `p − y`), Xavier-uniform initial weights. Everything is deterministic for a seed: the same
//! data and seed give the same weights, bit for bit, on one build.

use indicatif::{ProgressBar, ProgressStyle};

use crate::nn::Profile;
use crate::nn::{
    blob, default_transform, QLayer, QuantNet, Transform, ACT_SCALE, HIDDEN1, HIDDEN2, INPUT_SCALE,
    LOGIT_ONE, MAX_INPUTS, MAX_OUTPUTS, PREACT_SCALE,
};
use crate::perception::features::{
    FeatureVector, FACE_MIN_LENGTH_M, FACE_VALUES_MASK, FEATURE_LEN,
};
use crate::tools::train::data::{self, Sample};

/// Small deterministic generator (splitmix64).
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    /// Standard normal (Box–Muller).
    pub fn gauss(&mut self) -> f32 {
        let u1 = self.unit().max(1e-7);
        let u2 = self.unit();
        libm::sqrtf(-2.0 * libm::logf(u1)) * libm::cosf(core::f32::consts::TAU * u2)
    }
    /// Fisher–Yates shuffle.
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = (self.next_u64() % (i as u64 + 1)) as usize;
            v.swap(i, j);
        }
    }
}

/// Feature subsets of paper 000's Table 6 (bit k ⇔ `FeatureVector::NAMES[k]`).
pub const FEATURE_SETS: [(&str, &str, u32); 11] = [
    ("A", "area + volume", 0b11),
    ("B", "A + voxel density", 0b111),
    ("C", "B + reflectance variance", 0b1111),
    ("D", "C + covariance eigenvalues", 0b111_1111),
    ("E", "D + point count + range", 0b1_1111_1111),
    ("F", "E without reflectance variance", 0b1_1111_0111),
    ("G", "F without point count", 0b1_0111_0111),
    (
        "H",
        "shape only: eigenvalues, length, width, height, fill, linearity, planarity, verticality",
        0b1111_1110_0111_0000,
    ),
    // (Until now described as "H without range": H's mask never held the range, bit 8, and
    // this one leaves out the length, bit 9.)
    ("I", "H without length", 0b1111_1100_0111_0000),
    ("J", "H + area + volume + density", 0b1111_1110_0111_0111),
    (
        "K",
        "H + face shape: face depth, side depth, side share",
        0b1_1100_1111_1110_0111_0000,
    ),
];

/// The feature set the embedded networks use: H, the shape alone — the covariance's
/// eigenvalues, the box's sides, the footprint fill, linearity, planarity, verticality; not
/// the range (its distribution is the data set's: LiDARNet's objects lie at 5–12 m, the
/// others' at 15–25 m). No reflectance (sensors scale it differently and some report none; it stays
/// optional evidence outside the network), no point count and no voxel density (both grow
/// with the sensor's beams, 32 to 128, and fall with the range): a network that leans on
/// them learns the sensor, not the object. Leave-one-dataset-out, H beats G (the same
/// without the sides, fill and ratios, with area, volume and density) on every data set.
pub const DEPLOYED_FEATURES: u32 = 0b1111_1110_0111_0000;

/// Training parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainConfig {
    /// Learning rate (paper: 0.1).
    pub lr: f32,
    /// Epochs (paper: 2000).
    pub epochs: usize,
    /// Seed of the initial weights, the shuffles and the split.
    pub seed: u64,
    /// First hidden layer width (paper: 50).
    pub hidden1: usize,
    /// Second hidden layer width (paper: 30).
    pub hidden2: usize,
    /// Input features (bit mask over `FeatureVector::NAMES`).
    pub feature_mask: u32,
    /// Draw each epoch's samples so that every data set and, within it, every class weighs
    /// alike (with replacement, as many draws as samples) instead of visiting each sample
    /// once: the big data set (LiDARNet, 724 cut-outs of one sensor) and the big class
    /// (*other*) no longer decide what the network learns.
    pub balance: bool,
    /// Soften the soft-max by the temperature that makes it honest on held-out objects
    /// (folded into the output layer before quantization).
    pub calibrate: bool,
    /// L2 weight decay per step (0: none): each weight shrinks by `lr · weight_decay · w`.
    pub weight_decay: f32,
    /// Discount each class's mass by that class's leave-one-dataset-out precision
    /// ([`class_precision`]) instead of one reliability for every class.
    pub class_reliability: bool,
    /// Fit the temperature to the soft-max *after* its Shafer discount
    /// ([`fit_temperature_discounted`]) instead of before it ([`fit_temperature`]).
    pub calibrate_discounted: bool,
    /// Share of the last epochs whose end-of-epoch weights are averaged into the returned
    /// network ([`train_mlp`]; stochastic weight averaging, Izmailov et al. 2018); 0 returns
    /// the last epoch's weights.
    pub average_last: f32,
    /// Standard deviation of the Gaussian noise added to every standardised input of every
    /// training step (0: none): the boundary between classes is learned for a neighbourhood
    /// of each object, not for its exact measurements.
    pub input_noise: f32,
    /// Total draw weight of the simulator's clusters relative to one real data set (with
    /// [`TrainConfig::balance`]; 1: alike).
    pub sim_share: f32,
    /// Per class of the profile (in [`Profile::classes`] order), a factor on the draw weight
    /// of the simulator's clusters of that class, after [`TrainConfig::sim_share`] (1: as
    /// the balance gives; below 1, the simulator teaches that class less than the real data
    /// sets do).
    pub sim_class_share: [f32; MAX_OUTPUTS],
    /// The face values of objects whose box is shorter than this (m) are set to 0 before
    /// training and scoring ([`FeatureVector::with_faces_from`]; the detector does the same
    /// with `DetectConfig::face_min_length_m`); 0 keeps them everywhere. Changes nothing
    /// for a feature set without them (H).
    pub face_min_length_m: f32,
    /// Class-prior correction of the trained network (logit adjustment, Menon et al. 2021):
    /// each output's bias is lowered by `prior_correction · ln π_c`, π_c the share of class
    /// `c` in the training draws ([`draw_prior`]: the balanced draw's class mix, an artefact
    /// of which data sets were pooled — LiDARNet's bushes, the simulator's streets — not of
    /// the scenes a sensor meets); 1 gives the prior-free (balanced) decision, 0 none.
    pub prior_correction: f32,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            lr: 0.1,
            epochs: 2000,
            seed: 2026,
            hidden1: HIDDEN1,
            hidden2: HIDDEN2,
            feature_mask: DEPLOYED_FEATURES,
            balance: true,
            calibrate: true,
            weight_decay: 0.0,
            class_reliability: false,
            calibrate_discounted: true,
            average_last: AVERAGE_LAST_EPOCHS,
            input_noise: INPUT_NOISE,
            sim_share: 1.0,
            sim_class_share: [1.0; MAX_OUTPUTS],
            face_min_length_m: FACE_MIN_LENGTH_M,
            prior_correction: 0.0,
        }
    }
}

impl TrainConfig {
    /// A sample's features as this configuration's network reads them: the face values set
    /// to 0 below [`TrainConfig::face_min_length_m`] when the feature set selects one of them
    /// ([`FeatureVector::with_faces_from`]); otherwise unchanged.
    pub fn inputs(&self, f: &[f32; FEATURE_LEN]) -> [f32; FEATURE_LEN] {
        if self.feature_mask & FACE_VALUES_MASK == 0 {
            return *f;
        }
        FeatureVector::from_array(f)
            .with_faces_from(self.face_min_length_m)
            .to_array()
    }
}

/// Standard deviation of the Gaussian noise on the standardised inputs while training (the
/// default of [`TrainConfig::input_noise`]; in units of each input's spread over the
/// training objects). A sensor never seen measures the same object with other extents,
/// fill and eigenvalue ratios than the data sets trained on (its beams, range, mount and
/// the detector's cut differ); 2000 epochs on noise-free inputs draw the class boundaries
/// tight around the training objects' exact values, and the left-out data sets fall just
/// beside them. Noise on the inputs (equivalent to a penalty on the network's slope,
/// Bishop 1995) keeps each boundary a few tenths of a spread away from every training
/// object.
pub const INPUT_NOISE: f32 = 0.3;

/// Share of the epochs at the end of training whose weights are averaged (the default of
/// [`TrainConfig::average_last`]). On-line steps at a constant learning rate of 0.1 leave
/// the weights wandering about a minimum to the last sample drawn: where the network ends
/// up, and so where the boundary between car and bush falls, is the seed's; the mean of
/// the weights over the last quarter of the epochs lies nearer the middle of the region the
/// steps visit (a flatter, wider solution).
pub const AVERAGE_LAST_EPOCHS: f32 = 0.25;

/// Input preprocessing: feature selection, transform, standardisation.
#[derive(Debug, Clone, PartialEq)]
pub struct Standardizer {
    /// Selected features.
    pub mask: u32,
    /// Per input: transform.
    pub transform: Vec<Transform>,
    /// Per input: mean after the transform.
    pub mean: Vec<f32>,
    /// Per input: 1 / standard deviation (1 when the deviation is 0).
    pub inv_std: Vec<f32>,
}

impl Standardizer {
    /// Fit on training feature vectors.
    pub fn fit(samples: &[&[f32; FEATURE_LEN]], mask: u32) -> Self {
        let feats: Vec<usize> = (0..FEATURE_LEN).filter(|k| mask & (1 << k) != 0).collect();
        let transform: Vec<Transform> = feats.iter().map(|&k| default_transform(k)).collect();
        let n = samples.len().max(1) as f64;
        let mut mean = Vec::new();
        let mut inv_std = Vec::new();
        for (j, &k) in feats.iter().enumerate() {
            let vals: Vec<f64> = samples
                .iter()
                .map(|s| transform[j].apply(s[k]) as f64)
                .collect();
            let m = vals.iter().sum::<f64>() / n;
            let var = vals.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n;
            mean.push(m as f32);
            inv_std.push(if var > 1e-12 {
                (1.0 / var.sqrt()) as f32
            } else {
                1.0
            });
        }
        Standardizer {
            mask,
            transform,
            mean,
            inv_std,
        }
    }

    /// Number of inputs.
    pub fn len(&self) -> usize {
        self.mean.len()
    }

    /// True when no feature is selected.
    pub fn is_empty(&self) -> bool {
        self.mean.is_empty()
    }

    /// Standardised inputs of one feature vector (same arithmetic as the int8 input stage).
    pub fn apply(&self, f: &[f32; FEATURE_LEN]) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.len());
        let mut j = 0;
        for (k, &x) in f.iter().enumerate() {
            if self.mask & (1 << k) != 0 {
                out.push((self.transform[j].apply(x) - self.mean[j]) * self.inv_std[j]);
                j += 1;
            }
        }
        out
    }
}

fn sigmoid(z: f32) -> f32 {
    1.0 / (1.0 + (-z).exp())
}

/// A float32 multi-layer perceptron `in → h1 → h2 → out`.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    /// Layer widths.
    pub sizes: [usize; 4],
    /// Weights per layer, row-major `[out][in]`.
    pub w: [Vec<f32>; 3],
    /// Biases per layer.
    pub b: [Vec<f32>; 3],
}

impl Mlp {
    /// Xavier-uniform initial weights, zero biases.
    pub fn new(sizes: [usize; 4], rng: &mut Rng) -> Self {
        let mk = |o: usize, i: usize, rng: &mut Rng| {
            let a = (6.0 / (o + i) as f32).sqrt();
            (0..o * i)
                .map(|_| (rng.unit() * 2.0 - 1.0) * a)
                .collect::<Vec<f32>>()
        };
        let w = [
            mk(sizes[1], sizes[0], rng),
            mk(sizes[2], sizes[1], rng),
            mk(sizes[3], sizes[2], rng),
        ];
        let b = [
            vec![0.0; sizes[1]],
            vec![0.0; sizes[2]],
            vec![0.0; sizes[3]],
        ];
        Mlp { sizes, w, b }
    }

    fn layer(&self, l: usize, x: &[f32], out: &mut [f32]) {
        let n_in = self.sizes[l];
        for (o, v) in out.iter_mut().enumerate() {
            let row = &self.w[l][o * n_in..(o + 1) * n_in];
            *v = self.b[l][o] + row.iter().zip(x).map(|(w, x)| w * x).sum::<f32>();
        }
    }

    /// Forward pass: (hidden 1, hidden 2, logits).
    pub fn forward(&self, x: &[f32]) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let mut h1 = vec![0.0; self.sizes[1]];
        self.layer(0, x, &mut h1);
        h1.iter_mut().for_each(|v| *v = sigmoid(*v));
        let mut h2 = vec![0.0; self.sizes[2]];
        self.layer(1, &h1, &mut h2);
        h2.iter_mut().for_each(|v| *v = sigmoid(*v));
        let mut z = vec![0.0; self.sizes[3]];
        self.layer(2, &h2, &mut z);
        (h1, h2, z)
    }

    /// Predicted class (arg-max of the logits, ties to the lowest index).
    pub fn predict(&self, x: &[f32]) -> usize {
        argmax(&self.forward(x).2)
    }

    /// One on-line back-propagation step on sample `(x, y)` with learning rate `lr`.
    pub fn step(&mut self, x: &[f32], y: usize, lr: f32) {
        self.step_decay(x, y, lr, 0.0);
    }

    /// [`Mlp::step`] with L2 weight decay `wd` (biases are not decayed).
    pub fn step_decay(&mut self, x: &[f32], y: usize, lr: f32, wd: f32) {
        let (h1, h2, z) = self.forward(x);
        let p = softmax(&z);
        let d3: Vec<f32> = p
            .iter()
            .enumerate()
            .map(|(c, &pc)| pc - if c == y { 1.0 } else { 0.0 })
            .collect();
        let mut d2 = vec![0.0; self.sizes[2]];
        for (o, &d) in d3.iter().enumerate() {
            for (i, di) in d2.iter_mut().enumerate() {
                *di += d * self.w[2][o * self.sizes[2] + i];
            }
        }
        for (di, &h) in d2.iter_mut().zip(&h2) {
            *di *= h * (1.0 - h);
        }
        let mut d1 = vec![0.0; self.sizes[1]];
        for (o, &d) in d2.iter().enumerate() {
            for (i, di) in d1.iter_mut().enumerate() {
                *di += d * self.w[1][o * self.sizes[1] + i];
            }
        }
        for (di, &h) in d1.iter_mut().zip(&h1) {
            *di *= h * (1.0 - h);
        }
        for (l, (d, inp)) in [(&d1, x), (&d2, &h1[..]), (&d3, &h2[..])]
            .into_iter()
            .enumerate()
        {
            let n_in = self.sizes[l];
            for (o, &g) in d.iter().enumerate() {
                let row = &mut self.w[l][o * n_in..(o + 1) * n_in];
                for (w, &xi) in row.iter_mut().zip(inp) {
                    *w -= lr * g * xi + lr * wd * *w;
                }
                self.b[l][o] -= lr * g;
            }
        }
    }
}

/// Index of the largest value (ties: lowest index).
pub fn argmax(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}

/// Soft-max.
pub fn softmax(z: &[f32]) -> Vec<f32> {
    let m = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = z.iter().map(|v| (v - m).exp()).collect();
    let s: f32 = e.iter().sum();
    e.iter().map(|v| v / s).collect()
}

/// Train a network on standardised inputs; `progress` ticks once per epoch. With `weights`
/// (one per sample, not all zero) each epoch draws `x.len()` samples with replacement, each
/// with probability proportional to its weight; without, each epoch visits every sample once
/// in a shuffled order. With `cfg.average_last` > 0 the returned weights are the mean of the
/// weights at the end of each of the last `average_last · epochs` epochs (at least one).
pub fn train_mlp(
    x: &[Vec<f32>],
    y: &[usize],
    n_out: usize,
    cfg: &TrainConfig,
    weights: Option<&[f32]>,
    progress: Option<&ProgressBar>,
) -> Mlp {
    let mut rng = Rng::new(cfg.seed);
    let n_in = x.first().map_or(0, Vec::len);
    let mut net = Mlp::new([n_in, cfg.hidden1, cfg.hidden2, n_out], &mut rng);
    let mut order: Vec<usize> = (0..x.len()).collect();
    // Cumulative weights for the draws.
    let cumulative: Option<Vec<f64>> = weights.and_then(|w| {
        let mut acc = 0.0f64;
        let c: Vec<f64> = w
            .iter()
            .map(|&v| {
                acc += f64::from(v.max(0.0));
                acc
            })
            .collect();
        (c.len() == x.len() && acc > 0.0).then_some(c)
    });
    // Epochs from which the weights are averaged (`epochs`: none).
    let share = f64::from(cfg.average_last.clamp(0.0, 1.0));
    let average_from = if share > 0.0 {
        cfg.epochs
            .saturating_sub(((cfg.epochs as f64 * share).round() as usize).max(1))
    } else {
        cfg.epochs
    };
    let mut average: Option<Mlp> = None;
    let mut averaged = 0usize;
    // The input noise has its own generator: without noise the draws are as before.
    let mut noise = Rng::new(cfg.seed ^ 0x6E6F_6973_6521);
    let mut noisy: Vec<f32> = Vec::with_capacity(n_in);
    for epoch in 0..cfg.epochs {
        match &cumulative {
            Some(c) => {
                let total = c.last().copied().unwrap_or(1.0);
                for o in order.iter_mut() {
                    let u = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * total;
                    *o = c.partition_point(|&v| v <= u).min(x.len() - 1);
                }
            }
            None => rng.shuffle(&mut order),
        }
        for &i in &order {
            if cfg.input_noise > 0.0 {
                noisy.clear();
                noisy.extend(x[i].iter().map(|v| v + cfg.input_noise * noise.gauss()));
                net.step_decay(&noisy, y[i], cfg.lr, cfg.weight_decay);
            } else {
                net.step_decay(&x[i], y[i], cfg.lr, cfg.weight_decay);
            }
        }
        if epoch >= average_from {
            let sum = average.get_or_insert_with(|| net.scaled(0.0));
            sum.add_scaled(&net, 1.0);
            averaged += 1;
        }
        if let Some(p) = progress {
            p.inc(1);
        }
    }
    match average {
        Some(mut sum) if averaged > 1 => {
            sum.scale(1.0 / averaged as f32);
            sum
        }
        _ => net,
    }
}

impl Mlp {
    /// The same network with every weight and bias multiplied by `k`.
    fn scaled(&self, k: f32) -> Mlp {
        let mut m = self.clone();
        m.scale(k);
        m
    }

    /// Multiply every weight and bias by `k`.
    fn scale(&mut self, k: f32) {
        for v in self.w.iter_mut().chain(self.b.iter_mut()) {
            v.iter_mut().for_each(|x| *x *= k);
        }
    }

    /// Add `k` times the weights and biases of `other` (same sizes).
    fn add_scaled(&mut self, other: &Mlp, k: f32) {
        for (a, b) in self
            .w
            .iter_mut()
            .chain(self.b.iter_mut())
            .zip(other.w.iter().chain(other.b.iter()))
        {
            a.iter_mut().zip(b).for_each(|(x, y)| *x += k * y);
        }
    }
}

/// `M = m0 · 2^-shift` with `m0 ∈ [2^30, 2^31)` (`(0, 0)` for `M ≤ 0`).
pub fn quantize_multiplier(m: f64) -> (i32, u8) {
    if !(m > 0.0 && m.is_finite()) {
        return (0, 0);
    }
    let mut e: i32 = 0;
    let mut f = m;
    while f < 0.5 && e < 62 {
        f *= 2.0;
        e += 1;
    }
    while f >= 1.0 && e > -31 {
        f /= 2.0;
        e -= 1;
    }
    let mut m0 = (f * 2f64.powi(31)).round() as i64;
    let mut shift = 31 + e;
    if m0 >= 1i64 << 31 {
        m0 >>= 1;
        shift -= 1;
    }
    (m0 as i32, shift.clamp(0, 62) as u8)
}

fn quantize_layer<const O: usize, const I: usize>(
    w: &[f32],
    b: &[f32],
    n_out: usize,
    n_in: usize,
    in_scale: f64,
    out_scale: f64,
) -> QLayer<O, I> {
    let mut l = QLayer::<O, I>::ZERO;
    l.n_out = n_out;
    l.n_in = n_in;
    for o in 0..n_out {
        let row = &w[o * n_in..(o + 1) * n_in];
        let max = row.iter().fold(0.0f32, |m, v| m.max(v.abs())) as f64;
        let sw = if max > 0.0 { max / 127.0 } else { 1.0 };
        for (i, &v) in row.iter().enumerate() {
            l.w[o][i] = (v as f64 / sw).round().clamp(-127.0, 127.0) as i8;
        }
        let acc_scale = in_scale * sw;
        l.bias[o] = (b[o] as f64 / acc_scale)
            .round()
            .clamp(i32::MIN as f64, i32::MAX as f64) as i32;
        let (m0, s) = quantize_multiplier(acc_scale / out_scale);
        l.mult[o] = m0;
        l.shift[o] = s;
    }
    l
}

/// Post-training symmetric int8 quantization (per-output-channel weight scales).
pub fn quantize(net: &Mlp, st: &Standardizer, profile: Profile, reliability: f32) -> QuantNet {
    let [n_in, h1, h2, n_out] = net.sizes;
    let mut q = QuantNet {
        profile,
        feature_mask: st.mask,
        reliability: reliability.clamp(0.0, 1.0),
        class_reliability: core::array::from_fn(|c| {
            if c < n_out {
                reliability.clamp(0.0, 1.0)
            } else {
                0.0
            }
        }),
        n_in,
        transform: [Transform::Identity; MAX_INPUTS],
        mean: [0.0; MAX_INPUTS],
        inv_std: [0.0; MAX_INPUTS],
        lut: [0; 256],
        l1: quantize_layer(
            &net.w[0],
            &net.b[0],
            h1,
            n_in,
            INPUT_SCALE as f64,
            PREACT_SCALE as f64,
        ),
        l2: quantize_layer(
            &net.w[1],
            &net.b[1],
            h2,
            h1,
            ACT_SCALE as f64,
            PREACT_SCALE as f64,
        ),
        l3: quantize_layer(
            &net.w[2],
            &net.b[2],
            n_out,
            h2,
            ACT_SCALE as f64,
            1.0 / LOGIT_ONE as f64,
        ),
    };
    for k in 0..n_in.min(MAX_INPUTS) {
        q.transform[k] = st.transform[k];
        q.mean[k] = st.mean[k];
        q.inv_std[k] = st.inv_std[k];
    }
    for (i, v) in q.lut.iter_mut().enumerate() {
        let z = (i as f32 - 128.0) * PREACT_SCALE;
        *v = (sigmoid(z) / ACT_SCALE).round().clamp(0.0, 127.0) as i8;
    }
    q
}

/// Multinomial logistic regression (the paper's linear baseline, Fig. 11 / Method 5):
/// full-batch gradient descent on the soft-max cross-entropy with a small L2 penalty.
#[derive(Debug, Clone, PartialEq)]
pub struct LogReg {
    /// Weights `[class][input]`.
    pub w: Vec<Vec<f32>>,
    /// Biases per class.
    pub b: Vec<f32>,
}

impl LogReg {
    /// Fit with learning rate `lr` for `epochs` full-batch steps.
    pub fn fit(x: &[Vec<f32>], y: &[usize], n_out: usize, lr: f32, epochs: usize) -> Self {
        let n_in = x.first().map_or(0, Vec::len);
        let mut m = LogReg {
            w: vec![vec![0.0; n_in]; n_out],
            b: vec![0.0; n_out],
        };
        let l2 = 1e-4f32;
        let n = x.len().max(1) as f32;
        for _ in 0..epochs {
            let mut gw = vec![vec![0.0f32; n_in]; n_out];
            let mut gb = vec![0.0f32; n_out];
            for (xi, &yi) in x.iter().zip(y) {
                let p = softmax(&m.logits(xi));
                for c in 0..n_out {
                    let d = p[c] - if c == yi { 1.0 } else { 0.0 };
                    gb[c] += d;
                    for (g, &v) in gw[c].iter_mut().zip(xi) {
                        *g += d * v;
                    }
                }
            }
            for c in 0..n_out {
                m.b[c] -= lr * gb[c] / n;
                for (w, g) in m.w[c].iter_mut().zip(&gw[c]) {
                    *w -= lr * (g / n + l2 * *w);
                }
            }
        }
        m
    }
    /// Logits of one input.
    pub fn logits(&self, x: &[f32]) -> Vec<f32> {
        self.w
            .iter()
            .zip(&self.b)
            .map(|(w, b)| b + w.iter().zip(x).map(|(a, v)| a * v).sum::<f32>())
            .collect()
    }
    /// Predicted class.
    pub fn predict(&self, x: &[f32]) -> usize {
        argmax(&self.logits(x))
    }
}

/// A confusion matrix `m[truth][predicted]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Confusion {
    /// Counts.
    pub m: Vec<Vec<usize>>,
}

impl Confusion {
    /// From pairs (truth, predicted) over `n` classes.
    pub fn new(n: usize, pairs: impl Iterator<Item = (usize, usize)>) -> Self {
        let mut m = vec![vec![0; n]; n];
        for (t, p) in pairs {
            if t < n && p < n {
                m[t][p] += 1;
            }
        }
        Confusion { m }
    }
    /// Share of correct answers (0 when empty).
    pub fn accuracy(&self) -> f64 {
        let total: usize = self.m.iter().flatten().sum();
        let ok: usize = (0..self.m.len()).map(|i| self.m[i][i]).sum();
        if total == 0 {
            0.0
        } else {
            ok as f64 / total as f64
        }
    }
    /// The matrix as text, rows = truth, columns = prediction.
    pub fn render(&self, names: &[&str]) -> String {
        let mut s = format!("{:>14}", "truth \\ pred");
        for n in names {
            s.push_str(&format!(" {:>8}", &n[..n.len().min(8)]));
        }
        s.push('\n');
        for (i, row) in self.m.iter().enumerate() {
            s.push_str(&format!("{:>14}", names.get(i).copied().unwrap_or("?")));
            for v in row {
                s.push_str(&format!(" {v:>8}"));
            }
            s.push('\n');
        }
        s
    }
}

/// Everything one training run produces.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The float network.
    pub mlp: Mlp,
    /// Its preprocessing.
    pub standardizer: Standardizer,
    /// The quantized network (reliability = held-out int8 accuracy).
    pub quant: QuantNet,
    /// The blob of `quant`.
    pub blob: Vec<u8>,
    /// Held-out confusion, float network.
    pub float_confusion: Confusion,
    /// Held-out confusion, int8 network.
    pub int8_confusion: Confusion,
    /// Held-out confusion, logistic regression on the same inputs.
    pub logreg_confusion: Confusion,
    /// Held-out objects whose int8 class differs from the float class.
    pub int8_disagreements: usize,
    /// Training and held-out sample counts per class.
    pub counts: (Vec<usize>, Vec<usize>),
    /// The held-out objects (features, class).
    pub test: Vec<([f32; FEATURE_LEN], usize)>,
    /// The float network's logits of the held-out objects (same order as `test`).
    pub test_logits: Vec<Vec<f32>>,
}

/// Samples labelled for `profile`: (features, class).
pub fn labelled(samples: &[Sample], profile: Profile) -> Vec<([f32; FEATURE_LEN], usize)> {
    samples
        .iter()
        .filter_map(|s| data::class_of(profile, &s.label).map(|c| (s.features, c)))
        .collect()
}

/// Exponent of the class balance within a data set: a class of `n` samples weighs `n^0.5`
/// in total (between as found, 1, and equal shares, 0: a class of 2 objects is not drawn as
/// often as one of 200).
pub const CLASS_BALANCE_EXPONENT: f64 = 0.5;

/// Draw weights of training samples `(source, class)`: every data set weighs the same in
/// total, and within one, class `c` with `n_c` samples weighs `n_c^CLASS_BALANCE_EXPONENT`.
pub fn balance_weights(items: &[(&str, usize)]) -> Vec<f32> {
    balance_weights_with(items, 1.0)
}

/// [`balance_weights`] with the simulator's clusters (source [`super::sim_data::SOURCE`])
/// weighing `sim_share` times as much in total as one real data set.
pub fn balance_weights_with(items: &[(&str, usize)], sim_share: f64) -> Vec<f32> {
    use std::collections::BTreeMap;
    let mut cell: BTreeMap<(&str, usize), usize> = BTreeMap::new();
    for &(s, c) in items {
        *cell.entry((s, c)).or_default() += 1;
    }
    let mut per_source: BTreeMap<&str, f64> = BTreeMap::new();
    for (&(s, _), &n) in &cell {
        *per_source.entry(s).or_default() += (n as f64).powf(CLASS_BALANCE_EXPONENT);
    }
    let share = |s: &str| {
        if s == super::sim_data::SOURCE {
            sim_share.max(0.0)
        } else {
            1.0
        }
    };
    let sources: f64 = per_source.keys().map(|s| share(s)).sum::<f64>();
    let sources = if sources > 0.0 { sources } else { 1.0 };
    let n = items.len() as f64;
    items
        .iter()
        .map(|&(s, c)| {
            let nc = cell.get(&(s, c)).copied().unwrap_or(1) as f64;
            let z = per_source.get(s).copied().unwrap_or(1.0);
            // Share of the cell / its samples, scaled so the mean weight is 1.
            (n * share(s) * nc.powf(CLASS_BALANCE_EXPONENT) / (z * sources) / nc) as f32
        })
        .collect()
}

/// The class shares of the training draws: per class, the summed draw weight of its samples
/// (1 each without `weights`) over the total; 0 for a class without samples.
pub fn draw_prior(y: &[usize], weights: Option<&[f32]>, n_out: usize) -> Vec<f32> {
    let mut w = vec![0.0f64; n_out];
    for (i, &c) in y.iter().enumerate() {
        if let Some(slot) = w.get_mut(c) {
            *slot += weights.map_or(1.0, |v| {
                f64::from(v.get(i).copied().unwrap_or(0.0).max(0.0))
            });
        }
    }
    let total: f64 = w.iter().sum();
    w.iter()
        .map(|&v| if total > 0.0 { (v / total) as f32 } else { 0.0 })
        .collect()
}

/// Mean negative log-likelihood of the true classes under `softmax(z / t)`.
pub fn nll(logits: &[Vec<f32>], y: &[usize], t: f32) -> f64 {
    let n = logits.len().max(1) as f64;
    logits
        .iter()
        .zip(y)
        .map(|(z, &c)| {
            let zt: Vec<f32> = z.iter().map(|v| v / t).collect();
            -f64::from(softmax(&zt).get(c).copied().unwrap_or(0.0).max(1e-12)).ln()
        })
        .sum::<f64>()
        / n
}

/// Expected calibration error of `softmax(z / t)` over 10 equal-width confidence bins: the
/// mean |accuracy − confidence| weighted by the bins' shares.
pub fn ece(logits: &[Vec<f32>], y: &[usize], t: f32) -> f64 {
    let mut bins = [(0usize, 0usize, 0.0f64); 10];
    for (z, &c) in logits.iter().zip(y) {
        let zt: Vec<f32> = z.iter().map(|v| v / t).collect();
        let p = softmax(&zt);
        let k = argmax(&p);
        let conf = f64::from(p[k]);
        let b = ((conf * 10.0) as usize).min(9);
        bins[b].0 += 1;
        bins[b].1 += usize::from(k == c);
        bins[b].2 += conf;
    }
    let n = logits.len().max(1) as f64;
    bins.iter()
        .filter(|b| b.0 > 0)
        .map(|&(_, ok, conf)| (ok as f64 - conf).abs() / n)
        .sum()
}

/// The temperature in [0.25, 20] that minimises [`nll`] (golden-section search on ln t);
/// 1 without objects.
pub fn fit_temperature(logits: &[Vec<f32>], y: &[usize]) -> f32 {
    fit_temperature_discounted(logits, y, 1.0)
}

/// Mean negative log-likelihood of the true classes under the pignistic probabilities of
/// `softmax(z / t)` discounted by `r` (what the decision reads of the network alone):
/// `r·p_c + (1 − r)/n`.
pub fn nll_discounted(logits: &[Vec<f32>], y: &[usize], t: f32, r: f32) -> f64 {
    let n = logits.len().max(1) as f64;
    let r = f64::from(r.clamp(0.0, 1.0));
    logits
        .iter()
        .zip(y)
        .map(|(z, &c)| {
            let zt: Vec<f32> = z.iter().map(|v| v / t).collect();
            let p = f64::from(softmax(&zt).get(c).copied().unwrap_or(0.0));
            let k = z.len().max(1) as f64;
            -(r * p + (1.0 - r) / k).max(1e-12).ln()
        })
        .sum::<f64>()
        / n
}

/// The temperature (0.25–20) of minimum [`nll_discounted`] for reliability `r`: the soft-max
/// made honest *after* the discount of its mass, so the discount and the temperature do not
/// both flatten it for the same uncertainty (`r = 1`: [`fit_temperature`]).
pub fn fit_temperature_discounted(logits: &[Vec<f32>], y: &[usize], r: f32) -> f32 {
    if logits.is_empty() {
        return 1.0;
    }
    let f = |u: f64| nll_discounted(logits, y, u.exp() as f32, r);
    let (mut a, mut b) = (0.25f64.ln(), 20f64.ln());
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..60 {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    (((a + b) / 2.0).exp()) as f32
}

impl Mlp {
    /// The same network with its logits divided by `t` (output layer scaled).
    pub fn with_temperature(&self, t: f32) -> Mlp {
        let mut m = self.clone();
        if t > 0.0 && t.is_finite() {
            m.w[2].iter_mut().for_each(|w| *w /= t);
            m.b[2].iter_mut().for_each(|b| *b /= t);
        }
        m
    }
}

/// Train, quantize and evaluate on the group split of `samples` (held-out objects never
/// trained on, nor used for the standardisation).
pub fn run(
    samples: &[Sample],
    profile: Profile,
    cfg: &TrainConfig,
    progress: Option<&ProgressBar>,
) -> Outcome {
    let (tr, te) = data::split(samples, cfg.seed);
    run_split(samples, &tr, &te, profile, cfg, progress)
}

/// [`run`] on a given split: train on `samples[tr]`, measure on `samples[te]` (augmented
/// samples in `te` are left out: only real objects are scored). The network is not
/// calibrated here ([`deploy`] does it).
pub fn run_split(
    samples: &[Sample],
    tr: &[usize],
    te: &[usize],
    profile: Profile,
    cfg: &TrainConfig,
    progress: Option<&ProgressBar>,
) -> Outcome {
    let n_out = profile.classes().len();
    let pick = |idx: &[usize], real_only: bool| -> Vec<([f32; FEATURE_LEN], usize, &'static str)> {
        idx.iter()
            .filter(|&&i| !(real_only && samples[i].augmented))
            .filter_map(|&i| {
                data::class_of(profile, &samples[i].label)
                    .map(|c| (cfg.inputs(&samples[i].features), c, samples[i].source))
            })
            .collect()
    };
    let (train, test) = (pick(tr, false), pick(te, true));
    let st = Standardizer::fit(
        &train.iter().map(|s| &s.0).collect::<Vec<_>>(),
        cfg.feature_mask,
    );
    let xtr: Vec<Vec<f32>> = train.iter().map(|s| st.apply(&s.0)).collect();
    let ytr: Vec<usize> = train.iter().map(|s| s.1).collect();
    let weights = cfg.balance.then(|| {
        let mut w = balance_weights_with(
            &train.iter().map(|s| (s.2, s.1)).collect::<Vec<_>>(),
            f64::from(cfg.sim_share),
        );
        for (w, s) in w.iter_mut().zip(&train) {
            if s.2 == super::sim_data::SOURCE {
                *w *= cfg
                    .sim_class_share
                    .get(s.1)
                    .copied()
                    .unwrap_or(1.0)
                    .max(0.0);
            }
        }
        w
    });
    let mut mlp = train_mlp(&xtr, &ytr, n_out, cfg, weights.as_deref(), progress);
    if cfg.prior_correction != 0.0 {
        let prior = draw_prior(&ytr, weights.as_deref(), n_out);
        for (b, p) in mlp.b[2].iter_mut().zip(&prior) {
            if *p > 0.0 {
                *b -= cfg.prior_correction * p.ln();
            }
        }
    }
    let xte: Vec<Vec<f32>> = test.iter().map(|s| st.apply(&s.0)).collect();
    let float_pred: Vec<usize> = xte.iter().map(|x| mlp.predict(x)).collect();
    let float_confusion =
        Confusion::new(n_out, test.iter().zip(&float_pred).map(|(s, &p)| (s.1, p)));
    // Quantize once to measure, then again with the measured reliability.
    let q0 = quantize(&mlp, &st, profile, 1.0);
    let int8_pred: Vec<usize> = test
        .iter()
        .map(|s| q0.infer_array(&s.0).class as usize)
        .collect();
    let int8_confusion = Confusion::new(n_out, test.iter().zip(&int8_pred).map(|(s, &p)| (s.1, p)));
    let quant = quantize(&mlp, &st, profile, int8_confusion.accuracy() as f32);
    let blob = emit_blob(&quant);
    let lr = LogReg::fit(&xtr, &ytr, n_out, cfg.lr, cfg.epochs);
    let logreg_confusion = Confusion::new(
        n_out,
        test.iter().zip(&xte).map(|(s, x)| (s.1, lr.predict(x))),
    );
    let mut ctr = vec![0; n_out];
    let mut cte = vec![0; n_out];
    train.iter().for_each(|s| ctr[s.1] += 1);
    test.iter().for_each(|s| cte[s.1] += 1);
    let test_logits = xte.iter().map(|x| mlp.forward(x).2).collect();
    Outcome {
        int8_disagreements: float_pred
            .iter()
            .zip(&int8_pred)
            .filter(|(a, b)| a != b)
            .count(),
        mlp,
        standardizer: st,
        quant,
        blob,
        float_confusion,
        int8_confusion,
        logreg_confusion,
        counts: (ctr, cte),
        test: test.iter().map(|s| (s.0, s.1)).collect(),
        test_logits,
    }
}

fn emit_blob(q: &QuantNet) -> Vec<u8> {
    let mut buf = vec![0u8; blob::MAX_BLOB_BYTES];
    let len = blob::emit(q, &mut buf).unwrap_or(0);
    buf.truncate(len);
    buf
}

/// The deployed network of a profile and how it was measured: the network trained on the
/// pooled split, its soft-max calibrated and its reliability set from leave-one-dataset-out
/// runs (the estimate for a sensor never seen).
#[derive(Debug, Clone)]
pub struct Deployment {
    /// The pooled split's run (trained on 75 % of the groups of every data set).
    pub pooled: Outcome,
    /// One run per data set: trained on all the others, measured on it.
    pub lodo: Vec<(&'static str, Outcome)>,
    /// Temperature that makes the soft-max honest (minimum NLL over the left-out objects of
    /// [`calibration_set`], or the pooled held-out objects, per
    /// [`calibrates_across_sensors`]), fitted to the soft-max after its discount by
    /// `reliability` ([`fit_temperature_discounted`]) unless
    /// [`TrainConfig::calibrate_discounted`] is off; 1 when calibration is off.
    pub temperature: f32,
    /// Mean over the data sets of the leave-one-out int8 accuracy on the objects of classes
    /// the run was trained on ([`calibration_set`]; the discount of the network's mass);
    /// the pooled held-out accuracy when there is a single data set or the profile is not
    /// calibrated across sensors ([`calibrates_across_sensors`]).
    pub reliability: f32,
    /// The deployed int8 network (pooled network, calibrated, with that reliability).
    pub quant: QuantNet,
    /// Its blob.
    pub blob: Vec<u8>,
}

/// Whether the profile's network is calibrated on the leave-one-dataset-out runs (urban:
/// three real sensors that share the classes, so leaving one out is a sensor never seen)
/// or on the pooled held-out split (off-road: rock and water come only from the simulator,
/// trunk and shrub from LiDARNet and the simulator, so leaving a data set out removes
/// classes or swaps real for simulated objects — it measures the simulator-to-real gap, not
/// how confident the network should be on a new sensor).
pub fn calibrates_across_sensors(profile: Profile) -> bool {
    profile == Profile::Urban
}

/// Whether `source` gets a leave-one-dataset-out run: every data set, but for a profile
/// calibrated across sensors not the simulator (its clusters train every run; a left-out
/// run measures and calibrates for a real sensor never seen).
pub fn is_left_out(profile: Profile, source: &str) -> bool {
    !(calibrates_across_sensors(profile) && source == super::sim_data::SOURCE)
}

/// The pooled split's held-out objects: float logits and classes.
pub fn pooled_calibration_set(pooled: &Outcome) -> (Vec<Vec<f32>>, Vec<usize>) {
    pooled
        .test_logits
        .iter()
        .cloned()
        .zip(pooled.test.iter().map(|t| t.1))
        .unzip()
}

/// The left-out objects of leave-one-dataset-out runs whose class the run was trained on
/// (an object of a class the other data sets never show — a rock when the simulator is left
/// out — says nothing about how confident the network should be): their float logits and
/// classes.
pub fn calibration_set(lodo: &[(&'static str, Outcome)]) -> (Vec<Vec<f32>>, Vec<usize>) {
    calibration_set_of(lodo)
}

/// [`calibration_set`] over any runs.
fn calibration_set_of<'a>(
    runs: impl IntoIterator<Item = &'a (&'static str, Outcome)>,
) -> (Vec<Vec<f32>>, Vec<usize>) {
    runs.into_iter()
        .flat_map(|(_, o)| {
            o.test_logits
                .iter()
                .zip(&o.test)
                .filter(|(_, t)| o.counts.0.get(t.1).copied().unwrap_or(0) > 0)
                .map(|(z, t)| (z.clone(), t.1))
        })
        .unzip()
}

/// Train the deployed network of `profile` on `samples` (those `trainable` accepts are
/// trained on): the pooled split, one leave-one-dataset-out run per data set holding
/// objects of the profile, the reliability from the left-out objects' accuracy, the
/// temperature fitted to their soft-max as discounted by that reliability (both over [`calibration_set`], or over the pooled
/// held-out objects for a profile not calibrated across sensors).
pub fn deploy(
    samples: &[Sample],
    profile: Profile,
    cfg: &TrainConfig,
    trainable: &dyn Fn(&Sample) -> bool,
    progress: Option<&ProgressBar>,
) -> Deployment {
    let (tr, te) = data::split(samples, cfg.seed);
    let tr: Vec<usize> = tr.into_iter().filter(|&i| trainable(&samples[i])).collect();
    let pooled = run_split(samples, &tr, &te, profile, cfg, progress);
    let lodo = lodo_runs(samples, profile, cfg, trainable);
    let across = calibrates_across_sensors(profile) && !lodo.is_empty();
    let (logits, y) = if across {
        calibration_set(&lodo)
    } else {
        pooled_calibration_set(&pooled)
    };
    let runs: Vec<&(&'static str, Outcome)> = lodo.iter().collect();
    let reliability = if !across {
        pooled.int8_confusion.accuracy() as f32
    } else {
        mean_lodo_accuracy(&runs)
    };
    let temperature = match (cfg.calibrate, cfg.calibrate_discounted) {
        (false, _) => 1.0,
        (true, false) => fit_temperature(&logits, &y),
        (true, true) => fit_temperature_discounted(&logits, &y, reliability),
    };
    let mut quant = quantize(
        &pooled.mlp.with_temperature(temperature),
        &pooled.standardizer,
        profile,
        reliability,
    );
    if across && cfg.class_reliability {
        quant.class_reliability = class_precision(&runs, profile.classes().len(), reliability);
    }
    let blob = emit_blob(&quant);
    Deployment {
        pooled,
        lodo,
        temperature,
        reliability,
        quant,
        blob,
    }
}

/// One leave-one-dataset-out run per data set holding objects of `profile` (and left out
/// per [`is_left_out`]): trained on the others' samples that `trainable` accepts, measured
/// on it; none with a single data set.
pub fn lodo_runs(
    samples: &[Sample],
    profile: Profile,
    cfg: &TrainConfig,
    trainable: &dyn Fn(&Sample) -> bool,
) -> Vec<(&'static str, Outcome)> {
    let mut sources: Vec<&'static str> = samples
        .iter()
        .filter(|s| data::class_of(profile, &s.label).is_some())
        .map(|s| s.source)
        .collect();
    sources.sort_unstable();
    sources.dedup();
    sources.retain(|s| is_left_out(profile, s));
    let mut lodo = Vec::new();
    if sources.len() > 1 {
        for &left in &sources {
            let (tr, te): (Vec<usize>, Vec<usize>) =
                (0..samples.len()).partition(|&i| samples[i].source != left);
            let tr: Vec<usize> = tr.into_iter().filter(|&i| trainable(&samples[i])).collect();
            let o = run_split(samples, &tr, &te, profile, cfg, None);
            if !o.test.is_empty() {
                lodo.push((left, o));
            }
        }
    }
    lodo
}

/// The left-out objects of a leave-one-dataset-out run whose class it was trained on, with
/// the int8 network's class: (features, true class, predicted class).
fn scored_left_out(o: &Outcome) -> impl Iterator<Item = (&[f32; FEATURE_LEN], usize, usize)> {
    o.test
        .iter()
        .filter(|t| o.counts.0.get(t.1).copied().unwrap_or(0) > 0)
        .map(|t| (&t.0, t.1, o.quant.infer_array(&t.0).class as usize))
}

/// Mean over `runs` of the int8 accuracy on their left-out objects of trained classes (the
/// network's overall reliability on a sensor never seen).
pub fn mean_lodo_accuracy(runs: &[&(&'static str, Outcome)]) -> f32 {
    let acc: Vec<f64> = runs
        .iter()
        .filter_map(|(_, o)| {
            let (ok, n) = scored_left_out(o).fold((0usize, 0usize), |(ok, n), (_, y, p)| {
                (ok + usize::from(y == p), n + 1)
            });
            (n > 0).then(|| ok as f64 / n as f64)
        })
        .collect();
    (acc.iter().sum::<f64>() / acc.len().max(1) as f64) as f32
}

/// Weight (in objects) of the prior `overall` in [`class_precision`]: a class the runs
/// predicted a few times keeps a reliability near the network's overall one.
pub const CLASS_PRECISION_PRIOR: f64 = 4.0;

/// Reliability of each class's output: of the left-out objects the runs' int8 networks call
/// class `c` (data sets they were not trained on), the share that are of class `c`, each run
/// weighing alike (its counts scaled to one mean object count), smoothed towards `overall`
/// by [`CLASS_PRECISION_PRIOR`] objects: `(tp + k·overall) / (called + k)`. Entries `≥ n_out`
/// are 0.
pub fn class_precision(
    runs: &[&(&'static str, Outcome)],
    n_out: usize,
    overall: f32,
) -> [f32; MAX_OUTPUTS] {
    let mut tp = [0.0f64; MAX_OUTPUTS];
    let mut called = [0.0f64; MAX_OUTPUTS];
    let sizes: Vec<usize> = runs
        .iter()
        .map(|(_, o)| scored_left_out(o).count())
        .collect();
    let mean = sizes.iter().sum::<usize>() as f64 / sizes.len().max(1) as f64;
    for ((_, o), &n) in runs.iter().zip(&sizes) {
        let w = if n > 0 { mean / n as f64 } else { 0.0 };
        for (_, y, p) in scored_left_out(o) {
            if p < MAX_OUTPUTS {
                called[p] += w;
                tp[p] += w * f64::from(u8::from(y == p));
            }
        }
    }
    let k = CLASS_PRECISION_PRIOR;
    let prior = f64::from(overall.clamp(0.0, 1.0));
    core::array::from_fn(|c| {
        if c < n_out {
            ((tp[c] + k * prior) / (called[c] + k)).clamp(0.0, 1.0) as f32
        } else {
            0.0
        }
    })
}

/// The fused decision (network + shape evidence, no penetration or camera) on one
/// left-out data set, by a deployment measured without it.
#[derive(Debug, Clone, PartialEq)]
pub struct FusedLodo {
    /// The data set left out.
    pub left: &'static str,
    /// Temperature fitted on the other runs' left-out objects (of the first member of an
    /// ensemble).
    pub temperature: f32,
    /// Class reliabilities from the other runs (all equal to their mean accuracy when one
    /// reliability serves every class).
    pub class_reliability: [f32; MAX_OUTPUTS],
    /// Rows truth, columns the decision; the last column is *unknown*.
    pub confusion: Vec<Vec<usize>>,
    /// Every scored object: (range m, points, true class, decision column as in
    /// `confusion`).
    pub answers: Vec<(f32, u32, usize, usize)>,
}

impl FusedLodo {
    /// (correct, total) over the objects of `classes`; unknown counts as wrong.
    pub fn recognised(&self, classes: &[usize]) -> (usize, usize) {
        classes.iter().fold((0, 0), |(ok, n), &c| {
            let row = self.confusion.get(c).map_or(&[][..], |r| &r[..]);
            (
                ok + row.get(c).copied().unwrap_or(0),
                n + row.iter().sum::<usize>(),
            )
        })
    }

    /// Objects answered *unknown*.
    pub fn unknown(&self) -> usize {
        self.confusion
            .iter()
            .map(|r| r.last().copied().unwrap_or(0))
            .sum()
    }

    /// (recognised, total) of the objects of class `c` that `keep` accepts by (range,
    /// points).
    pub fn recognised_where(&self, c: usize, keep: impl Fn(f32, u32) -> bool) -> (usize, usize) {
        self.answers
            .iter()
            .filter(|a| a.2 == c && keep(a.0, a.1))
            .fold((0, 0), |(ok, n), a| (ok + usize::from(a.3 == c), n + 1))
    }
}

/// The network of the leave-one-dataset-out run `o` (data set `left` left out) as it would
/// be deployed on that data set's sensor: calibrated (temperature, fitted after the discount
/// with `discounted_t`) and discounted (one reliability, or one per class with `per_class`)
/// from the *other* runs only. `None` when there are no other runs. Also its temperature.
pub fn lodo_network(
    lodo: &[(&'static str, Outcome)],
    left: &str,
    o: &Outcome,
    profile: Profile,
    per_class: bool,
    discounted_t: bool,
) -> Option<(QuantNet, f32)> {
    let others: Vec<&(&'static str, Outcome)> = lodo.iter().filter(|(l, _)| *l != left).collect();
    if others.is_empty() {
        return None;
    }
    let (logits, y) = calibration_set_of(others.iter().copied());
    let overall = mean_lodo_accuracy(&others);
    let temperature = if discounted_t {
        fit_temperature_discounted(&logits, &y, overall)
    } else {
        fit_temperature(&logits, &y)
    };
    let mut q = quantize(
        &o.mlp.with_temperature(temperature),
        &o.standardizer,
        profile,
        overall,
    );
    if per_class {
        q.class_reliability = class_precision(&others, profile.classes().len(), overall);
    }
    Some((q, temperature))
}

/// The blob of [`lodo_network`]'s network (for `eval --urban-weights`).
pub fn lodo_blob(
    lodo: &[(&'static str, Outcome)],
    left: &str,
    o: &Outcome,
    profile: Profile,
    discounted_t: bool,
) -> Option<Vec<u8>> {
    lodo_network(lodo, left, o, profile, false, discounted_t).map(|(q, _)| emit_blob(&q))
}

/// The deployed decision measured as on a sensor never seen: for each left-out data set,
/// its run's network calibrated (temperature; fitted after the discount with
/// `discounted_t`) and discounted (one reliability, or one per class with `per_class`)
/// from the *other* runs only, then the fused decision of
/// [`crate::fusion::classify::Classifier`] on its left-out objects of trained classes.
/// With more than one member (the leave-one-dataset-out runs of deployments trained with
/// other seeds, all on the same data), each member's network is calibrated so from its
/// own other runs and the decision reads the mean of the members' calibrated soft-max
/// probabilities ([`Classifier::classify_ensemble`](crate::fusion::classify::Classifier::classify_ensemble)),
/// discounted by the mean of their reliabilities.
pub fn lodo_fused(
    members: &[&[(&'static str, Outcome)]],
    profile: Profile,
    per_class: bool,
    discounted_t: bool,
    rule: Option<crate::fusion::dst::DecisionRule>,
) -> Vec<FusedLodo> {
    use crate::fusion::classify::{Classifier, ClassifierConfig, Evidence};
    let n_out = profile.classes().len();
    let Ok(mut config) = ClassifierConfig::for_profile(profile) else {
        return Vec::new();
    };
    if let Some(r) = rule {
        config.rule = r;
    }
    let Some(lodo) = members.first() else {
        return Vec::new();
    };
    // One member's network for left-out set `left`, calibrated and discounted from its
    // other runs: (network, temperature).
    let calibrated = |runs: &[(&'static str, Outcome)], left: &str| -> Option<(QuantNet, f32)> {
        let (_, o) = runs.iter().find(|(l, _)| *l == left)?;
        lodo_network(runs, left, o, profile, per_class, discounted_t)
    };
    lodo.iter()
        .filter_map(|(left, o)| {
            let nets: Vec<(QuantNet, f32)> =
                members.iter().filter_map(|m| calibrated(m, left)).collect();
            let (first, temperature) = *nets.first()?;
            let mut q = first;
            // The ensemble's discount: the mean of its members' (one member: its own).
            let k = nets.len() as f32;
            q.reliability = nets.iter().map(|(n, _)| n.reliability).sum::<f32>() / k;
            for c in 0..n_out {
                q.class_reliability[c] = nets
                    .iter()
                    .map(|(n, _)| n.class_reliability[c])
                    .sum::<f32>()
                    / k;
            }
            let rest: Vec<QuantNet> = nets[1..].iter().map(|(n, _)| *n).collect();
            let c = Classifier::with(q, config).ok()?;
            let mut confusion = vec![vec![0usize; n_out + 1]; n_out];
            let mut answers = Vec::new();
            for (f, t, _) in scored_left_out(o) {
                let fv = FeatureVector::from_array(f);
                let r = c.classify_ensemble(&rest, &fv, &Evidence::default());
                let col = r
                    .decision
                    .verdict
                    .map_or(n_out, |k| (k as usize).min(n_out));
                confusion[t][col] += 1;
                answers.push((fv.range, fv.points, t, col));
            }
            Some(FusedLodo {
                left,
                temperature,
                class_reliability: q.class_reliability,
                confusion,
                answers,
            })
        })
        .collect()
}

/// A progress bar over `epochs` (hidden when standard error is not a terminal).
pub fn progress_bar(epochs: usize, label: &str) -> ProgressBar {
    let p = ProgressBar::new(epochs as u64);
    p.set_style(
        ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} epochs {elapsed_precise}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    p.set_prefix(label.to_string());
    p
}

/// The sizes the blob format and capacities allow (for checks).
pub const fn fits(n_in: usize, n_out: usize) -> bool {
    n_in <= MAX_INPUTS && n_out <= MAX_OUTPUTS
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn multiplier_roundtrip() {
        for m in [1e-6, 0.0123, 0.5, 0.99999, 1.0, 3.75, 1234.5] {
            let (m0, s) = quantize_multiplier(m);
            assert!((1 << 30..=i32::MAX).contains(&m0), "{m}: {m0}");
            let back = m0 as f64 / 2f64.powi(s as i32);
            assert!((back - m).abs() / m < 1e-8, "{m} → {back}");
        }
        assert_eq!(quantize_multiplier(0.0), (0, 0));
        assert_eq!(crate::nn::requantize(1000, 1 << 30, 31), 500);
        assert_eq!(crate::nn::requantize(-1000, 1 << 30, 31), -500);
    }

    /// Two well separated blobs in 2-D: the network must learn them and the int8 network must
    /// agree with the float one.
    #[test]
    fn learns_a_separable_problem_and_int8_agrees() {
        let mut rng = Rng::new(7);
        let mut x = Vec::new();
        let mut y = Vec::new();
        let mut raw = Vec::new();
        for i in 0..200 {
            let c = i % 2;
            let cx = if c == 0 { -1.5 } else { 1.5 };
            let p = [cx + rng.unit() - 0.5, rng.unit() * 2.0 - 1.0];
            let mut f = [0.0f32; FEATURE_LEN];
            f[2] = p[0];
            f[3] = p[1];
            raw.push(f);
            y.push(c);
        }
        let st = Standardizer::fit(&raw.iter().collect::<Vec<_>>(), 0b1100);
        for f in &raw {
            x.push(st.apply(f));
        }
        let cfg = TrainConfig {
            epochs: 30,
            hidden1: 8,
            hidden2: 6,
            ..Default::default()
        };
        let net = train_mlp(&x, &y, 2, &cfg, None, None);
        // Training objects a float network classifies right.
        let correct = |m: &Mlp| {
            x.iter()
                .zip(&y)
                .filter(|(xi, &yi)| m.predict(xi) == yi)
                .count()
        };
        let acc = correct(&net);
        assert!(acc >= 196, "float accuracy {acc}/200");
        let q = quantize(&net, &st, Profile::Urban, 0.9);
        let agree = raw
            .iter()
            .zip(&x)
            .filter(|(f, xi)| q.infer_array(f).class as usize == net.predict(xi))
            .count();
        assert!(agree >= 196, "int8 agrees on {agree}/200");
        // Same seed, same weights.
        assert_eq!(train_mlp(&x, &y, 2, &cfg, None, None), net);
        // Weighted draws: deterministic, and a class drawn 20 times as often is still learned
        // together with the other.
        let w: Vec<f32> = y.iter().map(|&c| if c == 0 { 20.0 } else { 1.0 }).collect();
        let wnet = train_mlp(&x, &y, 2, &cfg, Some(&w), None);
        assert_eq!(train_mlp(&x, &y, 2, &cfg, Some(&w), None), wnet);
        let wacc = correct(&wnet);
        assert!(wacc >= 190, "weighted float accuracy {wacc}/200");
        // Weight decay keeps the weights smaller and still learns the problem.
        let norm = |m: &Mlp| m.w.iter().flatten().map(|w| w * w).sum::<f32>();
        let dnet = train_mlp(
            &x,
            &y,
            2,
            &TrainConfig {
                weight_decay: 1e-3,
                ..cfg
            },
            None,
            None,
        );
        assert!(
            norm(&dnet) < 0.9 * norm(&net),
            "{} vs {}",
            norm(&dnet),
            norm(&net)
        );
        let dacc = correct(&dnet);
        assert!(dacc >= 190, "decayed float accuracy {dacc}/200");
        // The averaged weights (the default: the last quarter of the epochs) are not the
        // last epoch's, the default noisy inputs not the clean ones; all learn the problem.
        assert!(cfg.average_last > 0.0);
        let last = train_mlp(
            &x,
            &y,
            2,
            &TrainConfig {
                average_last: 0.0,
                ..cfg
            },
            None,
            None,
        );
        assert_ne!(last, net);
        assert!(cfg.input_noise > 0.0);
        let clean_cfg = TrainConfig {
            input_noise: 0.0,
            ..cfg
        };
        let clean = train_mlp(&x, &y, 2, &clean_cfg, None, None);
        assert_ne!(clean, net);
        assert_eq!(train_mlp(&x, &y, 2, &clean_cfg, None, None), clean);
        for m in [&last, &clean] {
            let ok = correct(m);
            assert!(ok >= 194, "{ok}/200");
        }
        let mut rng = Rng::new(11);
        let g: Vec<f32> = (0..4000).map(|_| rng.gauss()).collect();
        let mean = g.iter().sum::<f32>() / g.len() as f32;
        let var = g.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / g.len() as f32;
        assert!(
            mean.abs() < 0.05 && (var - 1.0).abs() < 0.08,
            "{mean} {var}"
        );
        let lr = LogReg::fit(&x, &y, 2, 0.5, 200);
        assert!(
            x.iter()
                .zip(&y)
                .filter(|(xi, &yi)| lr.predict(xi) == yi)
                .count()
                >= 196
        );
    }

    #[test]
    fn balance_weights_share_alike_between_data_sets() {
        // Data set a: 90 of class 0, 10 of class 1; data set b: 4 of class 0.
        let mut items = vec![("a", 0usize); 90];
        items.extend(vec![("a", 1); 10]);
        items.extend(vec![("b", 0); 4]);
        let w = balance_weights(&items);
        let total = |f: &dyn Fn(&(&str, usize)) -> bool| -> f64 {
            items
                .iter()
                .zip(&w)
                .filter(|(i, _)| f(i))
                .map(|(_, &v)| f64::from(v))
                .sum()
        };
        let all = total(&|_| true);
        assert!(
            (all - items.len() as f64).abs() < 1e-3,
            "mean weight 1: {all}"
        );
        assert!((total(&|i| i.0 == "a") - total(&|i| i.0 == "b")).abs() < 1e-3);
        // Within a: class totals 90^0.5 : 10^0.5 = 3 : 1.
        let ratio = total(&|i| *i == ("a", 0)) / total(&|i| *i == ("a", 1));
        assert!((ratio - 3.0).abs() < 1e-3, "{ratio}");
        // The simulator at half a data set's share: a third of the draws beside one data set.
        let mut items = vec![("a", 0usize); 30];
        items.extend(vec![("sim", 0); 70]);
        let w = balance_weights_with(&items, 0.5);
        let sim: f64 = items
            .iter()
            .zip(&w)
            .filter(|(i, _)| i.0 == "sim")
            .map(|(_, &v)| f64::from(v))
            .sum();
        assert!((sim - 100.0 / 3.0).abs() < 1e-3, "{sim}");
    }

    #[test]
    fn temperature_undoes_overconfidence() {
        // Labels drawn from softmax(z); the network reports 3 z: the fitted temperature is
        // about 3 and lowers the NLL and the calibration error.
        let mut rng = Rng::new(3);
        let (mut logits, mut y) = (Vec::new(), Vec::new());
        for _ in 0..4000 {
            let z: Vec<f32> = (0..3).map(|_| rng.unit() * 3.0 - 1.5).collect();
            let p = softmax(&z);
            let u = rng.unit();
            let c = if u < p[0] {
                0
            } else if u < p[0] + p[1] {
                1
            } else {
                2
            };
            logits.push(z.iter().map(|v| v * 3.0).collect::<Vec<f32>>());
            y.push(c);
        }
        let t = fit_temperature(&logits, &y);
        assert!((t - 3.0).abs() < 0.3, "temperature {t}");
        assert!(nll(&logits, &y, t) < nll(&logits, &y, 1.0));
        assert!(ece(&logits, &y, t) < 0.5 * ece(&logits, &y, 1.0));
        // The soft-max that the decision reads is discounted by a reliability: its floor
        // (1 − r)/n already tempers the confident mistakes, so the temperature fitted after
        // the discount flattens less, and the discounted likelihood is best there.
        let r = 0.7;
        let td = fit_temperature_discounted(&logits, &y, r);
        assert!(td > 1.0 && td < t, "{td} vs {t}");
        assert!(nll_discounted(&logits, &y, td, r) < nll_discounted(&logits, &y, t, r));
        assert!(nll_discounted(&logits, &y, td, r) < nll_discounted(&logits, &y, 1.0, r));
        assert!((nll_discounted(&logits, &y, t, 1.0) - nll(&logits, &y, t)).abs() < 1e-9);
        // Folding it into the output layer divides the logits.
        let mut rng = Rng::new(5);
        let net = Mlp::new([2, 4, 3, 3], &mut rng);
        let x = [0.3f32, -0.7];
        let (z, zt) = (net.forward(&x).2, net.with_temperature(2.0).forward(&x).2);
        for (a, b) in z.iter().zip(&zt) {
            assert!((a / 2.0 - b).abs() < 1e-6);
        }
    }

    #[test]
    fn confusion_accuracy() {
        let c = Confusion::new(2, [(0, 0), (0, 1), (1, 1), (1, 1)].into_iter());
        assert_eq!(c.m, vec![vec![1, 1], vec![0, 2]]);
        assert!((c.accuracy() - 0.75).abs() < 1e-12);
        assert!(c.render(&["a", "b"]).contains('2'));
    }

    #[test]
    fn draw_prior_is_the_weighted_class_mix() {
        let y = [0usize, 0, 1, 4];
        let p = super::draw_prior(&y, None, 5);
        assert_eq!(p, vec![0.5, 0.25, 0.0, 0.0, 0.25]);
        let w = [1.0f32, 1.0, 2.0, 0.0];
        let p = super::draw_prior(&y, Some(&w), 5);
        assert_eq!(p, vec![0.5, 0.5, 0.0, 0.0, 0.0]);
        assert_eq!(super::draw_prior(&[], None, 2), vec![0.0, 0.0]);
    }
}
