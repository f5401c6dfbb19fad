//! The adaptive Gaussian mixture of the traversable colour (paper 001 §3), fitted by EM.
//!
//! Each frame a bounded, subsampled [`TrainSet`] is drawn from the pixels the laser found
//! traversable (stratified sampling when the caller announces how many samples it will
//! offer — [`TrainSet::clear_stratified`]: the offers are cut into [`MAX_TRAIN`] consecutive
//! strata and one sample is drawn from each, so every part of the seed order, i.e. every part
//! of the near road, is represented whatever the draw — else reservoir sampling; both with a
//! fixed-seed generator: the same frame always gives the same set). [`Gmm::update`] then adapts the model the two ways the paper names:
//! - **light changes**: EM warm-started from the previous frame's components, the result
//!   blended into them with [`GmmConfig::learning_rate`], so the components follow a slow
//!   change of illumination;
//! - **material changes** (asphalt to dirt): when more than [`GmmConfig::novelty_share`] of
//!   the training pixels lie outside every component (squared Mahalanobis distance over
//!   [`GmmConfig::novelty_d2`]), a component is added from those pixels — replacing the
//!   lightest one when the model is full — and EM runs again.
//!
//! Components lighter than [`GmmConfig::min_weight`] are dropped, so the count stays within
//! `1..=`[`MAX_COMPONENTS`] (`memory.toml` `[camera_model] max_components`).
//!
//! Promises: no allocation (the training set and EM scratch come from the caller and are
//! sized by `memory.toml`), no panic on any input, deterministic, every parameter finite
//! (a degenerate covariance is regularised, never inverted singular).

use crate::config::budget::{CAMERA_MODEL_MAX_COMPONENTS, CAMERA_MODEL_MAX_TRAIN_SAMPLES};

/// Most mixture components (`memory.toml` `[camera_model] max_components`).
pub const MAX_COMPONENTS: usize = CAMERA_MODEL_MAX_COMPONENTS;
/// Most training samples per frame (`memory.toml` `[camera_model] max_train_samples`).
pub const MAX_TRAIN: usize = CAMERA_MODEL_MAX_TRAIN_SAMPLES;

const LN_2PI: f32 = 1.837_877_1;

/// EM and adaptation parameters. [`Default`] gives the values used by `traversable`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GmmConfig {
    /// Components of a fresh model. Default 3 (lit surface, shadow, markings / second material).
    pub k_init: usize,
    /// Largest component count (clamped to [`MAX_COMPONENTS`]). Default [`MAX_COMPONENTS`].
    pub max_components: usize,
    /// EM iterations per fit of a fresh model (and after a component was added). Default 10.
    pub iterations: usize,
    /// EM iterations when warm-started from the previous frame's model (a light change:
    /// the components are already near their place). Default 10.
    pub warm_iterations: usize,
    /// Samples EM runs on: every `⌈n / em_samples⌉`-th training sample (a stride over the
    /// reservoir, so spread over the whole seed set). The thresholds still use every sample.
    /// Default [`MAX_TRAIN`] (all).
    pub em_samples: usize,
    /// Added to each covariance diagonal (feature units squared). Default 1e-5.
    pub regularise: f32,
    /// Components lighter than this are dropped. Default 0.02.
    pub min_weight: f32,
    /// Squared Mahalanobis distance beyond which a sample is outside a component. Default
    /// 11.34 (χ² with 3 degrees of freedom at 99 %).
    pub novelty_d2: f32,
    /// Share of novel samples that adds a component. Default 0.15.
    pub novelty_share: f32,
    /// Weight of this frame's EM result when blended into the previous model (1 = forget the
    /// past). Default 0.5.
    pub learning_rate: f32,
}

impl Default for GmmConfig {
    fn default() -> Self {
        Self {
            k_init: 3,
            max_components: MAX_COMPONENTS,
            iterations: 10,
            warm_iterations: 10,
            em_samples: MAX_TRAIN,
            regularise: 1e-5,
            min_weight: 0.02,
            novelty_d2: 11.34,
            novelty_share: 0.15,
            learning_rate: 0.5,
        }
    }
}

/// One Gaussian component.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Component {
    /// Mixture weight.
    pub weight: f32,
    /// Mean.
    pub mean: [f32; 3],
    /// Covariance (symmetric positive definite).
    pub cov: [[f32; 3]; 3],
    inv: [[f32; 3]; 3],
    /// `ln |Σ|`.
    log_det: f32,
    /// `ln w − ½ ln |Σ| − 3/2 ln 2π`.
    log_c: f32,
}

impl Component {
    const EMPTY: Component = Component {
        weight: 0.0,
        mean: [0.0; 3],
        cov: [[0.0; 3]; 3],
        inv: [[0.0; 3]; 3],
        log_det: 0.0,
        log_c: f32::NEG_INFINITY,
    };

    /// Set the weight and refresh the log constant (covariance unchanged).
    fn set_weight(&mut self, w: f32) {
        self.weight = if w.is_finite() { w.max(0.0) } else { 0.0 };
        self.log_c = if self.weight > 0.0 {
            libm::logf(self.weight) - 0.5 * self.log_det - 1.5 * LN_2PI
        } else {
            f32::NEG_INFINITY
        };
    }

    /// Squared Mahalanobis distance of `x`.
    #[inline]
    pub fn d2(&self, x: &[f32; 3]) -> f32 {
        let d = [
            x[0] - self.mean[0],
            x[1] - self.mean[1],
            x[2] - self.mean[2],
        ];
        let i = &self.inv;
        i[0][0] * d[0] * d[0]
            + i[1][1] * d[1] * d[1]
            + i[2][2] * d[2] * d[2]
            + 2.0 * (i[0][1] * d[0] * d[1] + i[0][2] * d[0] * d[2] + i[1][2] * d[1] * d[2])
    }

    /// Regularise a raw covariance (`+ reg` on the diagonal), then refresh the inverse and the
    /// log constant from weight, mean and covariance; repairs
    /// a non-positive-definite covariance to its regularised diagonal.
    fn finish(&mut self, reg: f32) {
        let reg = if reg.is_finite() && reg > 0.0 {
            reg
        } else {
            1e-5
        };
        for (i, row) in self.cov.iter_mut().enumerate() {
            row[i] += reg;
        }
        let mut inv = inv_sym3(&self.cov);
        if inv.is_none() || self.cov.iter().flatten().any(|v| !v.is_finite()) {
            let mut diag = [[0.0f32; 3]; 3];
            for (i, row) in diag.iter_mut().enumerate() {
                let v = self.cov[i][i];
                row[i] = if v.is_finite() && v > reg { v } else { reg };
            }
            self.cov = diag;
            inv = inv_sym3(&self.cov);
        }
        match inv {
            Some((inv, det)) => {
                self.inv = inv;
                self.log_det = libm::logf(det);
                self.set_weight(self.weight);
            }
            None => {
                self.inv = [[0.0; 3]; 3];
                self.weight = 0.0;
                self.log_c = f32::NEG_INFINITY;
            }
        }
        if !self.mean.iter().all(|v| v.is_finite()) {
            self.mean = [0.0; 3];
            self.weight = 0.0;
            self.log_c = f32::NEG_INFINITY;
        }
    }
}

/// Inverse and determinant of a symmetric 3 × 3 matrix; `None` unless positive definite.
fn inv_sym3(a: &[[f32; 3]; 3]) -> Option<([[f32; 3]; 3], f32)> {
    let a = a.map(|r| r.map(|v| v as f64));
    let c00 = a[1][1] * a[2][2] - a[1][2] * a[2][1];
    let c01 = a[1][2] * a[2][0] - a[1][0] * a[2][2];
    let c02 = a[1][0] * a[2][1] - a[1][1] * a[2][0];
    let det = a[0][0] * c00 + a[0][1] * c01 + a[0][2] * c02;
    let minor2 = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    // Sylvester's criterion (NaN fails every comparison, so it is refused too).
    let positive = det > 0.0 && a[0][0] > 0.0 && minor2 > 0.0 && det.is_finite();
    if !positive {
        return None;
    }
    let inv = [
        [
            c00,
            a[0][2] * a[2][1] - a[0][1] * a[2][2],
            a[0][1] * a[1][2] - a[0][2] * a[1][1],
        ],
        [
            c01,
            a[0][0] * a[2][2] - a[0][2] * a[2][0],
            a[0][2] * a[1][0] - a[0][0] * a[1][2],
        ],
        [c02, a[0][1] * a[2][0] - a[0][0] * a[2][1], minor2],
    ];
    let inv = inv.map(|r| r.map(|v| (v / det) as f32));
    Some((inv, det as f32))
}

/// A bounded, subsampled training set of feature vectors.
pub struct TrainSet {
    x: [[f32; 3]; MAX_TRAIN],
    n: usize,
    offered: u64,
    rng: u64,
    /// Stratified mode: offers announced (0 = reservoir mode).
    expected: u64,
    /// Stratified mode: first offer index of the next stratum.
    next_start: u64,
    /// Stratified mode: offers seen in the current stratum.
    in_stratum: u64,
}

impl TrainSet {
    /// Bytes of one set.
    pub const BYTES: usize = core::mem::size_of::<TrainSet>();

    /// An empty set (large: keep it in a static or a box, not on a small stack).
    pub const fn new() -> Self {
        Self {
            x: [[0.0; 3]; MAX_TRAIN],
            n: 0,
            offered: 0,
            rng: 0x9e37_79b9_7f4a_7c15,
            expected: 0,
            next_start: 0,
            in_stratum: 0,
        }
    }

    /// Empty the set and reseed the sampler (same seed ⇒ same subsample); reservoir mode.
    pub fn clear(&mut self, seed: u64) {
        self.n = 0;
        self.offered = 0;
        self.expected = 0;
        self.next_start = 0;
        self.in_stratum = 0;
        self.rng = seed ^ 0x9e37_79b9_7f4a_7c15;
        if self.rng == 0 {
            self.rng = 1;
        }
    }

    /// [`TrainSet::clear`], then stratified mode for `expected` offers: offer `i` belongs to
    /// stratum `⌊i · M / expected⌋` (`M` = [`MAX_TRAIN`]) and each stratum keeps one of its
    /// offers, uniformly at random (a size-1 reservoir). With `expected ≤ M` every offer is
    /// kept. Offers beyond `expected` join the last stratum (a wrong count costs
    /// representativeness, never memory); fewer leave the later strata empty.
    pub fn clear_stratified(&mut self, seed: u64, expected: u64) {
        self.clear(seed);
        self.expected = expected;
    }

    /// First offer index of stratum `j` (stratified mode).
    fn stratum_start(&self, j: u64) -> u64 {
        ((j as u128 * self.expected as u128) / MAX_TRAIN as u128) as u64
    }

    fn next(&mut self) -> u64 {
        // xorshift64*
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        self.rng.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// Offer one sample; reservoir sampling keeps a uniform subsample of at most
    /// [`MAX_TRAIN`]. Non-finite samples are refused (returns false).
    pub fn offer(&mut self, x: [f32; 3]) -> bool {
        if !x.iter().all(|v| v.is_finite()) {
            return false;
        }
        self.offered += 1;
        if self.expected > MAX_TRAIN as u64 {
            let i = self.offered - 1;
            if i >= self.next_start && self.n < MAX_TRAIN {
                // A new stratum: its first offer is kept until a later one replaces it.
                self.x[self.n] = x;
                self.n += 1;
                self.in_stratum = 1;
                self.next_start = if self.n < MAX_TRAIN {
                    self.stratum_start(self.n as u64).max(i + 1)
                } else {
                    u64::MAX
                };
            } else if self.n > 0 {
                self.in_stratum += 1;
                let j = ((self.next() >> 32) * self.in_stratum) >> 32;
                if j == 0 {
                    self.x[self.n - 1] = x;
                }
            }
            return true;
        }
        if self.n < MAX_TRAIN {
            self.x[self.n] = x;
            self.n += 1;
        } else {
            // Uniform in 0..offered by a multiply-shift (no division: this runs for every
            // offered pixel); the bias is below 2^-32 · offered.
            let j = ((self.next() >> 32) * self.offered) >> 32;
            if (j as usize) < MAX_TRAIN {
                self.x[j as usize] = x;
            }
        }
        true
    }

    /// The samples kept.
    pub fn samples(&self) -> &[[f32; 3]] {
        &self.x[..self.n]
    }

    /// Samples offered since the last clear (kept or not).
    pub fn offered(&self) -> u64 {
        self.offered
    }
}

impl Default for TrainSet {
    fn default() -> Self {
        Self::new()
    }
}

/// EM working memory: one responsibility per sample and component.
pub struct EmScratch {
    resp: [[f32; MAX_COMPONENTS]; MAX_TRAIN],
}

impl EmScratch {
    /// Bytes of the scratch.
    pub const BYTES: usize = core::mem::size_of::<EmScratch>();

    /// Zeroed scratch (large: keep it in a static or a box).
    pub const fn new() -> Self {
        Self {
            resp: [[0.0; MAX_COMPONENTS]; MAX_TRAIN],
        }
    }
}

impl Default for EmScratch {
    fn default() -> Self {
        Self::new()
    }
}

/// What one [`Gmm::update`] did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FitStats {
    /// Training samples used.
    pub samples: u32,
    /// Components after the update.
    pub components: u32,
    /// Components added for a new material.
    pub added: u32,
    /// Components dropped as too light.
    pub dropped: u32,
    /// Share of samples outside every component of the previous frame's model.
    pub novel_share: f32,
    /// Mean log-likelihood of the samples under the final model.
    pub mean_log_lik: f32,
}

/// The mixture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gmm {
    comps: [Component; MAX_COMPONENTS],
    k: usize,
}

impl Default for Gmm {
    fn default() -> Self {
        Self::new()
    }
}

impl Gmm {
    /// Bytes of one model.
    pub const BYTES: usize = core::mem::size_of::<Gmm>();

    /// An empty model (scores every pixel −∞ until trained).
    pub const fn new() -> Self {
        Self {
            comps: [Component::EMPTY; MAX_COMPONENTS],
            k: 0,
        }
    }

    /// The components.
    pub fn components(&self) -> &[Component] {
        &self.comps[..self.k]
    }

    /// True before the first successful fit.
    pub fn is_empty(&self) -> bool {
        self.k == 0
    }

    /// Forget everything.
    pub fn reset(&mut self) {
        self.k = 0;
    }

    /// The classification score of `x`: `max_k (ln w_k + ln N(x; μ_k, Σ_k))` (the best
    /// component's log-density; no `exp` per pixel). −∞ for an empty model.
    #[inline]
    pub fn score(&self, x: &[f32; 3]) -> f32 {
        let mut best = f32::NEG_INFINITY;
        for c in &self.comps[..self.k] {
            let s = c.log_c - 0.5 * c.d2(x);
            if s > best {
                best = s;
            }
        }
        best
    }

    /// The score without the components' volume term: `max_k (ln w_k − ½ d²_k(x))`. The
    /// density score favours tight components (a narrow shadow component's tail out-scores
    /// a broad component's core by `½ ln(|Σ_broad| / |Σ_tight|)`); this one measures every
    /// component in its own standard deviations.
    #[inline]
    pub fn score_scaled(&self, x: &[f32; 3]) -> f32 {
        let mut best = f32::NEG_INFINITY;
        for c in &self.comps[..self.k] {
            let s = c.log_c + 0.5 * c.log_det - 0.5 * c.d2(x);
            if s > best {
                best = s;
            }
        }
        best
    }

    /// Smallest squared Mahalanobis distance of `x` to a component (∞ for an empty model).
    #[inline]
    pub fn min_d2(&self, x: &[f32; 3]) -> f32 {
        self.comps[..self.k]
            .iter()
            .map(|c| c.d2(x))
            .fold(f32::INFINITY, f32::min)
    }

    /// Adapt the model to this frame's training set (see the module text). With fewer than
    /// 16 samples the model is left as it was and the stats say `samples < 16`.
    pub fn update(&mut self, set: &TrainSet, cfg: &GmmConfig, scratch: &mut EmScratch) -> FitStats {
        let xs = set.samples();
        let mut st = FitStats {
            samples: xs.len() as u32,
            ..FitStats::default()
        };
        let kmax = cfg.max_components.clamp(1, MAX_COMPONENTS);
        if xs.len() < 16 {
            st.components = self.k as u32;
            return st;
        }
        let stride = xs.len().div_ceil(cfg.em_samples.max(16)).max(1);
        if self.k == 0 {
            self.init(xs, cfg.k_init.clamp(1, kmax), cfg.regularise);
            self.em(xs, stride, cfg.iterations, cfg, scratch);
        } else {
            // Material change, judged against the model as it came from the last frame
            // (EM first would stretch the old components over the new material).
            let novel = xs
                .iter()
                .filter(|x| self.min_d2(x) > cfg.novelty_d2)
                .count();
            st.novel_share = novel as f32 / xs.len() as f32;
            if st.novel_share > cfg.novelty_share && self.add_from_novel(xs, cfg, kmax) {
                st.added = 1;
                self.em(xs, stride, cfg.iterations, cfg, scratch);
            } else {
                // Light change: warm-started EM blended into the previous model.
                let old = *self;
                self.em(xs, stride, cfg.warm_iterations, cfg, scratch);
                self.blend(&old, cfg.learning_rate, cfg.regularise);
            }
        }
        st.dropped = self.prune(cfg.min_weight);
        st.components = self.k as u32;
        let sum: f64 = xs.iter().map(|x| self.score(x) as f64).sum();
        st.mean_log_lik = (sum / xs.len() as f64) as f32;
        st
    }

    /// Hard k-means start: the samples cut into `k` bands of equal count by their coordinate
    /// sum (brightness), each band's mean a seed — averages over many samples, so the start
    /// hardly depends on which pixels the sampler drew — three assignment rounds, then each
    /// cluster's weight, mean and covariance.
    fn init(&mut self, xs: &[[f32; 3]], k: usize, reg: f32) {
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for x in xs {
            let s = x[0] + x[1] + x[2];
            lo = lo.min(s);
            hi = hi.max(s);
        }
        // Histogram of the coordinate sum, its k-quantile cuts, each band's mean.
        const BINS: usize = 256;
        let span = (hi - lo).max(f32::MIN_POSITIVE);
        let bin = |x: &[f32; 3]| -> usize {
            let t = (x[0] + x[1] + x[2] - lo) / span * BINS as f32;
            if t.is_finite() {
                (t.max(0.0) as usize).min(BINS - 1)
            } else {
                0
            }
        };
        let mut hist = [0u32; BINS];
        for x in xs {
            hist[bin(x)] += 1;
        }
        // band_of[b]: the band of histogram bin b (bands of about xs.len() / k samples).
        let mut band_of = [0u8; BINS];
        let mut below = 0u64;
        for (b, &n) in hist.iter().enumerate() {
            // The band of the bin's middle sample.
            let mid = below + n as u64 / 2;
            band_of[b] = ((mid * k as u64) / xs.len().max(1) as u64).min(k as u64 - 1) as u8;
            below += n as u64;
        }
        let mut means = [[0.0f32; 3]; MAX_COMPONENTS];
        let mut band = [([0.0f64; 3], 0u32); MAX_COMPONENTS];
        for x in xs {
            let j = band_of[bin(x)] as usize;
            for (a, v) in band[j].0.iter_mut().zip(x) {
                *a += *v as f64;
            }
            band[j].1 += 1;
        }
        // An empty band (a sum histogram with few distinct values) takes the level's sample.
        for (j, m) in means.iter_mut().enumerate().take(k) {
            if band[j].1 > 0 {
                *m = band[j].0.map(|v| (v / band[j].1 as f64) as f32);
            } else {
                let level = lo + span * (j as f32 + 0.5) / k as f32;
                let mut best = (f32::INFINITY, [0.0; 3]);
                for x in xs {
                    let d = (x[0] + x[1] + x[2] - level).abs();
                    if d < best.0 {
                        best = (d, *x);
                    }
                }
                *m = best.1;
            }
        }
        let mut acc = [([0.0f64; 3], 0u32); MAX_COMPONENTS];
        for _ in 0..3 {
            acc = [([0.0f64; 3], 0u32); MAX_COMPONENTS];
            for x in xs {
                let j = nearest(&means[..k], x);
                for (a, v) in acc[j].0.iter_mut().zip(x) {
                    *a += *v as f64;
                }
                acc[j].1 += 1;
            }
            for j in 0..k {
                if acc[j].1 > 0 {
                    means[j] = acc[j].0.map(|v| (v / acc[j].1 as f64) as f32);
                }
            }
        }
        self.k = 0;
        for j in 0..k {
            if acc[j].1 == 0 {
                continue;
            }
            let mut cov = [[0.0f64; 3]; 3];
            for x in xs {
                if nearest(&means[..k], x) != j {
                    continue;
                }
                outer_add(&mut cov, x, &means[j], 1.0);
            }
            let n = acc[j].1 as f64;
            let mut c = Component {
                weight: (n / xs.len() as f64) as f32,
                mean: means[j],
                cov: cov.map(|r| r.map(|v| (v / n) as f32)),
                ..Component::EMPTY
            };
            c.finish(reg);
            self.comps[self.k] = c;
            self.k += 1;
        }
    }

    /// `iterations` EM iterations on every `stride`-th sample of `xs` from the current
    /// components.
    fn em(
        &mut self,
        xs: &[[f32; 3]],
        stride: usize,
        iterations: usize,
        cfg: &GmmConfig,
        scratch: &mut EmScratch,
    ) {
        let k = self.k;
        if k == 0 {
            return;
        }
        let stride = stride.max(1);
        let used = xs.len().div_ceil(stride);
        for _ in 0..iterations.max(1) {
            // E step.
            let mut nk = [0.0f64; MAX_COMPONENTS];
            for (x, r) in xs.iter().step_by(stride).zip(scratch.resp.iter_mut()) {
                let mut best = f32::NEG_INFINITY;
                for (rj, c) in r.iter_mut().zip(&self.comps[..k]) {
                    *rj = c.log_c - 0.5 * c.d2(x);
                    best = best.max(*rj);
                }
                let mut sum = 0.0f32;
                for rj in r[..k].iter_mut() {
                    *rj = if best.is_finite() {
                        libm::expf(*rj - best)
                    } else {
                        0.0
                    };
                    sum += *rj;
                }
                let inv = if sum > 0.0 { 1.0 / sum } else { 0.0 };
                for (j, rj) in r[..k].iter_mut().enumerate() {
                    *rj *= inv;
                    nk[j] += *rj as f64;
                }
            }
            // M step.
            let mut mean = [[0.0f64; 3]; MAX_COMPONENTS];
            for (x, r) in xs.iter().step_by(stride).zip(scratch.resp.iter()) {
                for j in 0..k {
                    for d in 0..3 {
                        mean[j][d] += r[j] as f64 * x[d] as f64;
                    }
                }
            }
            let mut cov = [[[0.0f64; 3]; 3]; MAX_COMPONENTS];
            for j in 0..k {
                if nk[j] > 0.0 {
                    mean[j] = mean[j].map(|v| v / nk[j]);
                }
            }
            let means32 = mean.map(|m| m.map(|v| v as f32));
            for (x, r) in xs.iter().step_by(stride).zip(scratch.resp.iter()) {
                for j in 0..k {
                    outer_add(&mut cov[j], x, &means32[j], r[j] as f64);
                }
            }
            for j in 0..k {
                let c = &mut self.comps[j];
                if nk[j] < 1.0 {
                    c.weight = 0.0;
                    c.log_c = f32::NEG_INFINITY;
                    continue;
                }
                c.weight = (nk[j] / used as f64) as f32;
                c.mean = means32[j];
                c.cov = cov[j].map(|r| r.map(|v| (v / nk[j]) as f32));
                c.finish(cfg.regularise);
            }
        }
    }

    /// Blend this frame's fit into the previous model component by component.
    fn blend(&mut self, old: &Gmm, rate: f32, reg: f32) {
        let a = if rate.is_finite() {
            rate.clamp(0.0, 1.0)
        } else {
            1.0
        };
        for (c, o) in self.comps[..self.k].iter_mut().zip(old.components()) {
            if c.weight <= 0.0 {
                continue;
            }
            c.weight = a * c.weight + (1.0 - a) * o.weight;
            for d in 0..3 {
                c.mean[d] = a * c.mean[d] + (1.0 - a) * o.mean[d];
                for e in 0..3 {
                    // The regulariser was added once to each already; take it out of the old.
                    let ov = o.cov[d][e] - if d == e { reg } else { 0.0 };
                    let cv = c.cov[d][e] - if d == e { reg } else { 0.0 };
                    c.cov[d][e] = a * cv + (1.0 - a) * ov;
                }
            }
        }
        let total: f32 = self.comps[..self.k].iter().map(|c| c.weight).sum();
        if total > 0.0 {
            for c in self.comps[..self.k].iter_mut() {
                c.weight /= total;
                c.finish(reg);
            }
        }
    }

    /// Add one component fitted to the samples outside every component.
    fn add_from_novel(&mut self, xs: &[[f32; 3]], cfg: &GmmConfig, kmax: usize) -> bool {
        let mut sum = [0.0f64; 3];
        let mut n = 0u32;
        for x in xs.iter().filter(|x| self.min_d2(x) > cfg.novelty_d2) {
            for d in 0..3 {
                sum[d] += x[d] as f64;
            }
            n += 1;
        }
        if n < 8 {
            return false;
        }
        let mean = sum.map(|v| (v / n as f64) as f32);
        let mut cov = [[0.0f64; 3]; 3];
        for x in xs.iter().filter(|x| self.min_d2(x) > cfg.novelty_d2) {
            outer_add(&mut cov, x, &mean, 1.0);
        }
        let w = n as f32 / xs.len() as f32;
        let mut c = Component {
            weight: w,
            mean,
            cov: cov.map(|r| r.map(|v| (v / n as f64) as f32)),
            ..Component::EMPTY
        };
        c.finish(cfg.regularise);
        let slot = if self.k < kmax {
            self.k += 1;
            self.k - 1
        } else {
            // Replace the lightest component.
            let mut j = 0;
            for i in 1..self.k {
                if self.comps[i].weight < self.comps[j].weight {
                    j = i;
                }
            }
            j
        };
        self.comps[slot] = c;
        self.renormalise();
        true
    }

    /// Drop components lighter than `min_weight` (keeping at least the heaviest).
    fn prune(&mut self, min_weight: f32) -> u32 {
        let mut kept = 0;
        let heaviest = (0..self.k)
            .max_by(|&a, &b| self.comps[a].weight.total_cmp(&self.comps[b].weight))
            .unwrap_or(0);
        for i in 0..self.k {
            if self.comps[i].weight >= min_weight || i == heaviest {
                self.comps[kept] = self.comps[i];
                kept += 1;
            }
        }
        let dropped = (self.k - kept) as u32;
        self.k = kept;
        if dropped > 0 {
            self.renormalise();
        }
        dropped
    }

    /// Scale the weights to sum to one.
    fn renormalise(&mut self) {
        let k = self.k;
        let total: f32 = self.comps[..k].iter().map(|c| c.weight).sum();
        for c in self.comps[..k].iter_mut() {
            let w = if total > 0.0 {
                c.weight / total
            } else {
                1.0 / k as f32
            };
            c.set_weight(w);
        }
    }
}

fn nearest(means: &[[f32; 3]], x: &[f32; 3]) -> usize {
    let mut best = (f32::INFINITY, 0);
    for (j, m) in means.iter().enumerate() {
        let d = (x[0] - m[0]) * (x[0] - m[0])
            + (x[1] - m[1]) * (x[1] - m[1])
            + (x[2] - m[2]) * (x[2] - m[2]);
        if d < best.0 {
            best = (d, j);
        }
    }
    best.1
}

fn outer_add(cov: &mut [[f64; 3]; 3], x: &[f32; 3], m: &[f32; 3], w: f64) {
    let d = [
        (x[0] - m[0]) as f64,
        (x[1] - m[1]) as f64,
        (x[2] - m[2]) as f64,
    ];
    for a in 0..3 {
        for b in 0..3 {
            cov[a][b] += w * d[a] * d[b];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    extern crate std;
    use std::boxed::Box;

    /// Deterministic pseudo-Gaussian noise (sum of 4 uniforms, variance 1/3 scaled to 1).
    struct Noise(u64);
    impl Noise {
        fn u(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 40) as f32) / (1u64 << 24) as f32
        }
        fn g(&mut self) -> f32 {
            (self.u() + self.u() + self.u() + self.u() - 2.0) * 1.732
        }
    }

    fn fill(set: &mut TrainSet, noise: &mut Noise, centres: &[([f32; 3], f32, usize)]) {
        set.clear(1);
        for &(c, s, n) in centres {
            for _ in 0..n {
                set.offer([
                    c[0] + s * noise.g(),
                    c[1] + s * noise.g(),
                    c[2] + s * noise.g(),
                ]);
            }
        }
    }

    #[test]
    fn em_recovers_two_separated_clusters() {
        let mut set = Box::new(TrainSet::new());
        let mut scratch = Box::new(EmScratch::new());
        let mut noise = Noise(7);
        fill(
            &mut set,
            &mut noise,
            &[([0.2, 0.2, 0.2], 0.02, 1500), ([0.7, 0.5, 0.3], 0.02, 500)],
        );
        let mut g = Gmm::new();
        let cfg = GmmConfig {
            k_init: 2,
            ..GmmConfig::default()
        };
        let st = g.update(&set, &cfg, &mut scratch);
        assert_eq!(st.components, 2, "{st:?}");
        let mut w: std::vec::Vec<_> = g.components().iter().map(|c| (c.weight, c.mean)).collect();
        w.sort_by(|a, b| a.0.total_cmp(&b.0));
        assert!(
            (w[0].0 - 0.25).abs() < 0.03 && (w[1].0 - 0.75).abs() < 0.03,
            "{w:?}"
        );
        assert!(
            (w[1].1[0] - 0.2).abs() < 0.01 && (w[0].1[0] - 0.7).abs() < 0.01,
            "{w:?}"
        );
        // Inside scores above outside.
        assert!(g.score(&[0.2, 0.2, 0.2]) > g.score(&[0.2, 0.9, 0.9]));
        assert!(g.min_d2(&[0.2, 0.2, 0.2]) < 3.0);
    }

    #[test]
    fn light_change_moves_components_and_new_material_adds_one() {
        let mut set = Box::new(TrainSet::new());
        let mut scratch = Box::new(EmScratch::new());
        let mut noise = Noise(11);
        let cfg = GmmConfig {
            k_init: 1,
            ..GmmConfig::default()
        };
        let mut g = Gmm::new();
        fill(&mut set, &mut noise, &[([0.30, 0.30, 0.30], 0.02, 2000)]);
        g.update(&set, &cfg, &mut scratch);
        assert_eq!(g.components().len(), 1);
        // Slow light change: the mean follows, no component is added.
        for step in 1..=5 {
            let v = 0.30 + 0.01 * step as f32;
            fill(&mut set, &mut noise, &[([v, v, v], 0.02, 2000)]);
            let st = g.update(&set, &cfg, &mut scratch);
            assert_eq!(st.added, 0, "step {step}: {st:?}");
        }
        let m = g.components()[0].mean[0];
        assert!(m > 0.33 && m < 0.36, "mean followed the light: {m}");
        // Asphalt to dirt: half the pixels are a new colour → one component added.
        fill(
            &mut set,
            &mut noise,
            &[
                ([0.35, 0.35, 0.35], 0.02, 1000),
                ([0.6, 0.45, 0.25], 0.02, 1000),
            ],
        );
        let st = g.update(&set, &cfg, &mut scratch);
        assert_eq!(st.added, 1, "{st:?}");
        assert!(g.min_d2(&[0.6, 0.45, 0.25]) < 5.0);
        // The count stays bounded however many materials come.
        for i in 0..3 * MAX_COMPONENTS {
            let c = 0.05 + 0.9 * (i as f32 / (3 * MAX_COMPONENTS) as f32);
            fill(&mut set, &mut noise, &[([c, 1.0 - c, 0.5], 0.01, 2000)]);
            g.update(&set, &cfg, &mut scratch);
            assert!(g.components().len() <= MAX_COMPONENTS);
            assert!(g
                .components()
                .iter()
                .all(|c| c.weight.is_finite() && c.mean.iter().all(|v| v.is_finite())));
        }
    }

    #[test]
    fn degenerate_and_tiny_sets_do_not_break_the_model() {
        let mut set = Box::new(TrainSet::new());
        let mut scratch = Box::new(EmScratch::new());
        let mut g = Gmm::new();
        set.clear(0);
        for _ in 0..5 {
            set.offer([0.5, 0.5, 0.5]);
        }
        assert_eq!(
            g.update(&set, &GmmConfig::default(), &mut scratch).samples,
            5
        );
        assert!(g.is_empty());
        assert_eq!(g.score(&[0.5; 3]), f32::NEG_INFINITY);
        // All samples identical: regularised, finite.
        for _ in 0..1000 {
            set.offer([0.5, 0.5, 0.5]);
        }
        assert!(!set.offer([f32::NAN, 0.0, 0.0]));
        g.update(&set, &GmmConfig::default(), &mut scratch);
        assert!(!g.is_empty());
        assert!(g.score(&[0.5; 3]).is_finite());
        assert!(g.score(&[0.5; 3]) > g.score(&[0.6; 3]));
    }

    #[test]
    fn reservoir_is_bounded_and_deterministic() {
        let mut a = Box::new(TrainSet::new());
        let mut b = Box::new(TrainSet::new());
        for s in [&mut a, &mut b] {
            s.clear(42);
            for i in 0..(3 * MAX_TRAIN) {
                s.offer([i as f32, 0.0, 0.0]);
            }
        }
        assert_eq!(a.samples().len(), MAX_TRAIN);
        assert_eq!(a.offered(), 3 * MAX_TRAIN as u64);
        assert_eq!(a.samples(), b.samples());
        // Uniform-ish: the kept samples' mean is near the middle of the stream.
        let mean: f64 = a.samples().iter().map(|x| x[0] as f64).sum::<f64>() / MAX_TRAIN as f64;
        let mid = 1.5 * MAX_TRAIN as f64;
        assert!((mean - mid).abs() < 0.1 * mid, "{mean} vs {mid}");
    }

    #[test]
    fn stratified_set_keeps_one_sample_per_stratum() {
        let total = 3 * MAX_TRAIN as u64 + 7;
        let mut a = Box::new(TrainSet::new());
        let mut b = Box::new(TrainSet::new());
        for (s, seed) in [(&mut a, 1u64), (&mut b, 2)] {
            s.clear_stratified(seed, total);
            for i in 0..total {
                s.offer([i as f32, 0.0, 0.0]);
            }
        }
        assert_eq!(a.samples().len(), MAX_TRAIN);
        assert_eq!(a.offered(), total);
        // Sample j lies in stratum j: [⌊j·total/M⌋, ⌊(j+1)·total/M⌋).
        for (j, x) in a.samples().iter().enumerate() {
            let lo = (j as u64 * total / MAX_TRAIN as u64) as f32;
            let hi = ((j as u64 + 1) * total / MAX_TRAIN as u64) as f32;
            assert!(
                x[0] >= lo && x[0] < hi,
                "sample {j}: {} not in [{lo}, {hi})",
                x[0]
            );
        }
        // The draw within the strata still depends on the seed, and is not always the first.
        assert_ne!(a.samples(), b.samples());
        let first = a
            .samples()
            .iter()
            .enumerate()
            .filter(|(j, x)| x[0] == (*j as u64 * total / MAX_TRAIN as u64) as f32)
            .count();
        assert!(
            first < MAX_TRAIN / 2,
            "{first} strata kept their first offer"
        );
        // Fewer offers than announced: bounded, in order; more: bounded, no panic.
        a.clear_stratified(3, total);
        for i in 0..100 {
            a.offer([i as f32, 0.0, 0.0]);
        }
        assert!(a.samples().len() <= 100 && !a.samples().is_empty());
        a.clear_stratified(3, MAX_TRAIN as u64 + 1);
        for i in 0..(4 * MAX_TRAIN) {
            a.offer([i as f32, 0.0, 0.0]);
        }
        assert_eq!(a.samples().len(), MAX_TRAIN);
        // Announced at most MAX_TRAIN: every offer kept, as in reservoir mode.
        a.clear_stratified(3, 10);
        for i in 0..10 {
            a.offer([i as f32, 0.0, 0.0]);
        }
        assert_eq!(a.samples().len(), 10);
    }
}
