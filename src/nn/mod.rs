//! The back-propagation network: int8-quantized inference without allocation.
//!
//! Architecture (paper 000 §3.2): `inputs → 50 → 30 → classes`, sigmoid hidden units, one
//! output per class of the [`Profile`]. The float32 network is trained by the `train` tool
//! (`tools::train`, std only) and exported after symmetric post-training quantization as a
//! versioned blob ([`blob`]) that the firmware embeds with `include_bytes!`
//! ([`URBAN_BLOB`], [`OFFROAD_BLOB`]).
//!
//! # Integer inference ([`QuantNet::infer`])
//! - Input: each selected feature is transformed (identity or `ln(1 + x)`), standardised with
//!   the training mean and standard deviation and quantized to int8 with scale `4/127`
//!   (±4 σ). These few float operations happen once per input, before the layers.
//! - Each layer: int8 weights (symmetric, one scale per output channel), int32 bias at the
//!   accumulator's scale, **int32 accumulation** of int8 × int8 products, then
//!   **requantization** by a fixed-point multiplier (`m0 · 2^-shift`, `m0 ∈ [2^30, 2^31)`,
//!   rounded, 64-bit intermediate) to the int8 pre-activation (scale 1/16, range ±8) and a
//!   256-entry lookup table for the sigmoid (output scale 1/127, values 0–127).
//! - Output: the last layer's accumulators are requantized to Q8 logits (`logit · 256`) on a
//!   common scale, so the arg-max and the soft-max see comparable values.
//!
//! The layer loops use integers only, no allocation, no panics (all indices are bounded by the
//! [`budget`](crate::config::budget) capacities `NN_*`, checked when the blob is parsed).

pub mod blob;

use crate::config::budget;
use crate::fusion::dst::{DstError, Mass};
use crate::perception::features::{FeatureVector, FEATURE_LEN};

/// Most network inputs (capacity from `memory.toml` [nn]).
pub const MAX_INPUTS: usize = budget::NN_MAX_INPUTS;
/// Units of the first hidden layer (capacity from `memory.toml` [nn]).
pub const HIDDEN1: usize = budget::NN_HIDDEN1;
/// Units of the second hidden layer (capacity from `memory.toml` [nn]).
pub const HIDDEN2: usize = budget::NN_HIDDEN2;
/// Most outputs (classes; capacity from `memory.toml` [nn]).
pub const MAX_OUTPUTS: usize = budget::NN_MAX_OUTPUTS;

/// Quantization scale of the standardised inputs (value per int8 step).
pub const INPUT_SCALE: f32 = 4.0 / 127.0;
/// Quantization scale of hidden pre-activations (value per int8 step): ±8 covers the sigmoid.
pub const PREACT_SCALE: f32 = 1.0 / 16.0;
/// Quantization scale of hidden activations (sigmoid outputs 0–1 as 0–127).
pub const ACT_SCALE: f32 = 1.0 / 127.0;
/// Fixed-point scale of the output logits (Q8: `logit · 256`).
pub const LOGIT_ONE: i32 = 256;

/// The embedded urban network (car, pedestrian, cyclist, other vehicle, other).
pub static URBAN_BLOB: &[u8] = include_bytes!("weights_urban.bin");
/// The embedded off-road network (rock, trunk, shrub, water, other).
pub static OFFROAD_BLOB: &[u8] = include_bytes!("weights_offroad.bin");

/// A class profile: the frame of discernment and the network's output layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Profile {
    /// Urban driving: car, pedestrian, cyclist, other vehicle, other.
    Urban,
    /// Off-road driving (paper 001): rock, trunk, shrub, water, other.
    OffRoad,
}

impl Profile {
    /// Class names in output order.
    pub const fn classes(self) -> &'static [&'static str] {
        match self {
            Profile::Urban => &["car", "pedestrian", "cyclist", "other_vehicle", "other"],
            Profile::OffRoad => &["rock", "trunk", "shrub", "water", "other"],
        }
    }

    /// Code stored in the blob.
    pub const fn code(self) -> u8 {
        match self {
            Profile::Urban => 0,
            Profile::OffRoad => 1,
        }
    }

    /// The profile of a blob code, `None` for an unknown code.
    pub const fn from_code(c: u8) -> Option<Self> {
        match c {
            0 => Some(Profile::Urban),
            1 => Some(Profile::OffRoad),
            _ => None,
        }
    }

    /// The profile named `urban` or `offroad` (configuration files, command line).
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "urban" => Some(Profile::Urban),
            "offroad" | "off-road" => Some(Profile::OffRoad),
            _ => None,
        }
    }

    /// The embedded blob of this profile.
    pub fn embedded_blob(self) -> &'static [u8] {
        match self {
            Profile::Urban => URBAN_BLOB,
            Profile::OffRoad => OFFROAD_BLOB,
        }
    }
}

/// How a feature is transformed before standardisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transform {
    /// Used as is.
    Identity,
    /// `ln(1 + max(x, 0))`, for sizes and counts spread over decades.
    Log1p,
}

impl Transform {
    /// Code stored in the blob.
    pub const fn code(self) -> u8 {
        match self {
            Transform::Identity => 0,
            Transform::Log1p => 1,
        }
    }
    /// The transform of a blob code.
    pub const fn from_code(c: u8) -> Option<Self> {
        match c {
            0 => Some(Transform::Identity),
            1 => Some(Transform::Log1p),
            _ => None,
        }
    }
    /// Apply to one value (NaN and infinities become 0 so a bad feature cannot poison the net).
    #[inline]
    pub fn apply(self, x: f32) -> f32 {
        if !x.is_finite() {
            return 0.0;
        }
        match self {
            Transform::Identity => x,
            Transform::Log1p => libm::log1pf(x.max(0.0)),
        }
    }
}

/// The transform the training program uses for each feature of [`FeatureVector::NAMES`]:
/// log for area, volume, the eigenvalues, the point count and the box's sides; identity
/// otherwise.
pub const fn default_transform(feature: usize) -> Transform {
    match feature {
        0 | 1 | 4 | 5 | 6 | 7 | 9 | 10 | 11 => Transform::Log1p,
        _ => Transform::Identity,
    }
}

/// One int8 layer with at most `O` outputs and `I` inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QLayer<const O: usize, const I: usize> {
    /// Outputs in use.
    pub n_out: usize,
    /// Inputs in use.
    pub n_in: usize,
    /// Weights, `w[o][i]`.
    pub w: [[i8; I]; O],
    /// Bias at the accumulator's scale.
    pub bias: [i32; O],
    /// Requantization multiplier `m0` per output.
    pub mult: [i32; O],
    /// Requantization right shift per output.
    pub shift: [u8; O],
}

impl<const O: usize, const I: usize> QLayer<O, I> {
    /// An all-zero layer.
    pub const ZERO: Self = Self {
        n_out: 0,
        n_in: 0,
        w: [[0; I]; O],
        bias: [0; O],
        mult: [0; O],
        shift: [0; O],
    };

    /// Integer forward pass: `acc = bias + Σ w·x` in int32, requantized by `mult`/`shift`.
    /// Weights at inputs `≥ n_in` must be zero (as [`blob::parse`] and the training program
    /// build them).
    #[inline]
    fn accumulate(&self, x: &[i8; I], out: &mut [i32; O]) {
        // The whole fixed-length row is summed: weights past `n_in` are zero (the parser
        // starts from an all-zero layer), and a constant length lets the compiler vectorize.
        for (o, out_o) in out.iter_mut().enumerate().take(self.n_out.min(O)) {
            let acc = self.w[o]
                .iter()
                .zip(x.iter())
                .fold(0i32, |a, (&w, &v)| a.wrapping_add(w as i32 * v as i32))
                .wrapping_add(self.bias[o]);
            *out_o = requantize(acc, self.mult[o], self.shift[o]);
        }
    }
}

/// `round(acc · m0 / 2^shift)`, saturated to i32 (64-bit intermediate, integers only).
#[inline]
pub fn requantize(acc: i32, m0: i32, shift: u8) -> i32 {
    let s = (shift as u32).min(62);
    let prod = acc as i64 * m0 as i64;
    let rounded = if s == 0 {
        prod
    } else {
        (prod + (1i64 << (s - 1))) >> s
    };
    rounded.clamp(i32::MIN as i64, i32::MAX as i64) as i32
}

/// The int8 network, parsed from a blob; `Copy`, fixed size ([`QuantNet::BYTES`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuantNet {
    /// The class profile of the outputs.
    pub profile: Profile,
    /// Which features of [`FeatureVector::NAMES`] are inputs (bit k ⇔ feature k), in order.
    pub feature_mask: u32,
    /// The held-out accuracy of this int8 network measured by the training program (0–1):
    /// the reliability used to discount its mass function.
    pub reliability: f32,
    /// Reliability of each class's output (0–1; entries `≥ n_out` unused): the share of the
    /// objects the network calls class `c` on data sets it was not trained on that are of
    /// class `c` (leave-one-dataset-out precision, blob version 2); each class's mass is
    /// discounted by its own ([`NetOutput::mass_by_class`]). A version-1 blob sets every
    /// entry to `reliability`.
    pub class_reliability: [f32; MAX_OUTPUTS],
    /// Inputs in use.
    pub n_in: usize,
    /// Per-input transform.
    pub transform: [Transform; MAX_INPUTS],
    /// Per-input training mean (after the transform).
    pub mean: [f32; MAX_INPUTS],
    /// Per-input 1 / standard deviation.
    pub inv_std: [f32; MAX_INPUTS],
    /// Sigmoid lookup: activation (0–127) of pre-activation `q` at index `q + 128`.
    pub lut: [i8; 256],
    /// First hidden layer.
    pub l1: QLayer<HIDDEN1, MAX_INPUTS>,
    /// Second hidden layer.
    pub l2: QLayer<HIDDEN2, HIDDEN1>,
    /// Output layer.
    pub l3: QLayer<MAX_OUTPUTS, HIDDEN2>,
}

/// The network's answer for one object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NetOutput {
    /// Index of the highest logit (ties: lowest index).
    pub class: u8,
    /// Number of classes in use.
    pub n: u8,
    /// Logits in Q8 (`logit · 256`); entries `≥ n` are 0.
    pub logits_q8: [i32; MAX_OUTPUTS],
}

impl NetOutput {
    /// Soft-max probabilities of the logits (float, after the integer network).
    pub fn probabilities(&self) -> [f64; MAX_OUTPUTS] {
        let n = (self.n as usize).min(MAX_OUTPUTS);
        let mut p = [0.0; MAX_OUTPUTS];
        let top = self.logits_q8[..n].iter().copied().max().unwrap_or(0);
        let mut sum = 0.0;
        for (pi, &l) in p.iter_mut().zip(&self.logits_q8[..n]) {
            // i64: two saturated logits may be 2^32 apart.
            *pi = libm::exp((l as i64 - top as i64) as f64 / LOGIT_ONE as f64);
            sum += *pi;
        }
        if sum > 0.0 {
            for pi in p.iter_mut().take(n) {
                *pi /= sum;
            }
        }
        p
    }

    /// The network's evidence as a Bayesian mass function (soft-max), discounted by
    /// `reliability` (Shafer): the mass `1 − reliability` goes to Θ.
    ///
    /// # Errors
    /// [`DstError::BadWeight`] unless `0 ≤ reliability ≤ 1`; [`DstError::BadFrameSize`] if
    /// the network has no output.
    pub fn mass(&self, reliability: f64) -> Result<Mass, DstError> {
        let p = self.probabilities();
        let n = (self.n as usize).min(MAX_OUTPUTS);
        Mass::from_scores(&p[..n])?.discount(reliability)
    }

    /// The soft-max mass function discounted per class ([`Mass::discount_by_class`]): the
    /// mass of class `c` is `reliability[c]·p_c`, Θ takes the rest.
    ///
    /// # Errors
    /// [`DstError::BadWeight`] unless every used entry is in `[0, 1]`;
    /// [`DstError::BadFrameSize`] if the network has no output.
    pub fn mass_by_class(&self, reliability: &[f32; MAX_OUTPUTS]) -> Result<Mass, DstError> {
        mass_by_class(&self.probabilities(), self.n, reliability)
    }
}

/// The mass function of the probabilities `p` of `n` classes discounted per class
/// ([`Mass::discount_by_class`]): the mass of class `c` is `reliability[c]·p_c`, Θ takes
/// the rest ([`NetOutput::mass_by_class`], or an ensemble's mean probabilities).
///
/// # Errors
/// As [`NetOutput::mass_by_class`].
pub fn mass_by_class(
    p: &[f64; MAX_OUTPUTS],
    n: u8,
    reliability: &[f32; MAX_OUTPUTS],
) -> Result<Mass, DstError> {
    let n = (n as usize).min(MAX_OUTPUTS);
    let mut r = [0.0f64; MAX_OUTPUTS];
    for (d, &s) in r.iter_mut().zip(reliability) {
        *d = f64::from(s);
    }
    Mass::from_scores(&p[..n])?.discount_by_class(&r[..n])
}

impl QuantNet {
    /// Size in bytes of one network (memory-map figure, region `nn`).
    pub const BYTES: usize = core::mem::size_of::<QuantNet>();

    /// Number of outputs (classes).
    pub fn n_out(&self) -> usize {
        self.l3.n_out
    }

    /// Quantize the selected features into int8 inputs.
    fn quantize_input(&self, features: &[f32; FEATURE_LEN], q: &mut [i8; MAX_INPUTS]) {
        let mut k = 0;
        for (f, &x) in features.iter().enumerate() {
            if self.feature_mask & (1 << f) == 0 || k >= self.n_in.min(MAX_INPUTS) {
                continue;
            }
            let s =
                (self.transform[k].apply(x) - self.mean[k]) * self.inv_std[k] * (1.0 / INPUT_SCALE);
            let r = libm::roundf(s);
            // NaN compares false and falls to 0.
            q[k] = if r >= 127.0 {
                127
            } else if r <= -127.0 {
                -127
            } else if r.is_nan() {
                0
            } else {
                r as i8
            };
            k += 1;
        }
    }

    /// Classify one feature vector (as [`FeatureVector::to_array`]). Integer layers, no
    /// allocation, no panic.
    pub fn infer_array(&self, features: &[f32; FEATURE_LEN]) -> NetOutput {
        let mut x0 = [0i8; MAX_INPUTS];
        self.quantize_input(features, &mut x0);
        let mut acc1 = [0i32; HIDDEN1];
        self.l1.accumulate(&x0, &mut acc1);
        let mut x1 = [0i8; HIDDEN1];
        for (a, x) in acc1.iter().zip(x1.iter_mut()) {
            *x = self.lut[((*a).clamp(-128, 127) + 128) as usize];
        }
        let mut acc2 = [0i32; HIDDEN2];
        self.l2.accumulate(&x1, &mut acc2);
        let mut x2 = [0i8; HIDDEN2];
        for (a, x) in acc2.iter().zip(x2.iter_mut()) {
            *x = self.lut[((*a).clamp(-128, 127) + 128) as usize];
        }
        let mut logits = [0i32; MAX_OUTPUTS];
        self.l3.accumulate(&x2, &mut logits);
        let n = self.l3.n_out.min(MAX_OUTPUTS);
        let mut best = 0;
        for c in 1..n {
            if logits[c] > logits[best] {
                best = c;
            }
        }
        NetOutput {
            class: best as u8,
            n: n as u8,
            logits_q8: logits,
        }
    }

    /// Classify one obstacle's feature vector.
    pub fn infer(&self, f: &FeatureVector) -> NetOutput {
        self.infer_array(&f.to_array())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_blobs_parse_and_follow_their_profile() {
        for p in [Profile::Urban, Profile::OffRoad] {
            let net = blob::parse(p.embedded_blob()).expect("embedded blob parses");
            assert_eq!(net.profile, p);
            assert_eq!(net.n_out(), p.classes().len());
            assert_eq!(
                (net.l1.n_out, net.l2.n_out),
                (HIDDEN1, HIDDEN2),
                "paper's 50 and 30 units"
            );
            assert!(net.reliability > 0.5 && net.reliability <= 1.0);
        }
    }

    #[test]
    fn inference_never_panics_and_is_deterministic() {
        let net = blob::parse(URBAN_BLOB).unwrap();
        let odd = [
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            -1e30,
            1e30,
            0.0,
            -0.0,
            1e-40,
        ];
        for (i, &v) in odd.iter().enumerate() {
            let mut f = [1.0f32; FEATURE_LEN];
            f[i % FEATURE_LEN] = v;
            let a = net.infer_array(&f);
            assert_eq!(a, net.infer_array(&f));
            assert!((a.class as usize) < net.n_out());
            let m = a.mass(0.9).unwrap();
            let total: f64 = m.focal().map(|(_, v)| v).sum();
            assert!((total - 1.0).abs() < 1e-9);
            assert!((m.get(m.theta()) - 0.1).abs() < 1e-9, "discounted by 0.9");
        }
    }

    #[test]
    fn a_car_sized_box_is_a_car_and_a_pole_is_not() {
        // Features the detector measured on a real KITTI car 13.4 m away (a 4.0 × 2.1 m box;
        // LiDAR returns come from surfaces, so the voxel density is low), and of a
        // 0.3 × 0.3 × 3 m pole.
        let net = blob::parse(URBAN_BLOB).unwrap();
        let car = FeatureVector {
            area: 8.48,
            volume: 12.96,
            density: 0.0237,
            reflectance_variance: 0.062,
            eigenvalues: [0.809, 0.220, 0.0304],
            points: 632,
            range: 13.45,
            length: 4.0,
            width: 2.12,
            height: 1.53,
            fill: 0.3,
            linearity: 0.728,
            planarity: 0.234,
            verticality: 0.1,
            z_centroid: 0.5,
            z_spread: 0.29,
            face_depth: 0.05,
            side_depth: 0.05,
            side_share: 0.9,
        };
        let pole = FeatureVector {
            area: 0.09,
            volume: 0.27,
            density: 0.5,
            reflectance_variance: 0.0,
            eigenvalues: [0.7, 0.005, 0.004],
            points: 200,
            range: 8.0,
            length: 0.3,
            width: 0.3,
            height: 3.0,
            fill: 1.0,
            linearity: 0.99,
            planarity: 0.001,
            verticality: 0.99,
            z_centroid: 0.5,
            z_spread: 0.29,
            face_depth: 0.0,
            side_depth: 0.0,
            side_share: 1.0,
        };
        assert_eq!(net.infer(&car).class, 0, "{:?}", net.infer(&car));
        assert_ne!(net.infer(&pole).class, 0);
    }

    #[test]
    fn requantize_rounds_and_saturates() {
        assert_eq!(requantize(3, 1 << 30, 31), 2); // 1.5 rounds up
        assert_eq!(requantize(i32::MAX, i32::MAX, 0), i32::MAX);
        assert_eq!(requantize(i32::MIN, i32::MAX, 0), i32::MIN);
        assert_eq!(requantize(100, 1 << 30, 200), 0); // shift clamped to 62
    }
}
