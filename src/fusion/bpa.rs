//! Basic probability assignment by fuzzy interpolation (paper 001 §4.2, its equations 1–6),
//! and feature evidence (laser penetration rate, covariance shape) turned into mass functions.
//!
//! Fixed size, no allocation, no panic: every array is bounded by [`MAX_CLASSES`] classes,
//! [`MAX_SOURCES`] sources and [`MAX_UNIVERSE`] universe elements.
//!
//! # Fuzzy interpolation (equations 4–6 and the text after them)
//! A feature's universe of discourse `U = {u_1 < … < u_n}` is a set of feature values. Each
//! class `i` (fuzzy concept `FC_i`) has a *normalised set* `E_i ⊆ U`, the values that belong to
//! it completely (`e_ij = 1`, eq. 4–5). The average subordinate degree of `u_j` is
//! `m̄_ij = 1` if `u_j ∈ E_i`, else `m̄_ij = (1/t) Σ_{u_k ∈ E_i} S(u_j, u_k)` with
//! `t = |E_i|` and the resemblance `S(u_j, u_k) = 1 − d(u_j, u_k) / d_max`, `d = |u_j − u_k|`.
//! It is then filtered by squaring, `m_ij = m̄_ij²` (eq. 6 and step ii), and the correlation
//! coefficient of the observation with class `i` is `P(i) = m_ij`.
//!
//! Reading of the points the paper leaves open:
//! - `d_max` is "the distance maximum between any two elements of `E_i`"; for a single-element
//!   set that is 0, so `d_max` is floored at [`FuzzyFeature::min_dmax`]. `S` is clamped to
//!   `[0, 1]`, so values farther than `d_max` from a prototype get no support from it.
//! - An observation `x` between two universe elements gets the membership interpolated
//!   linearly between their columns (this is what makes the method an interpolation for
//!   continuous features); `x` outside `[u_1, u_n]` takes the end column.
//!
//! # Mass assignment (equations 1–3)
//! With `M` sources (features) and `N` classes, `P_i(j)` the correlation coefficient of source
//! `i` with class `j` and `λ_i ∈ [0, 1]` the source's weight coefficient:
//! ```text
//! α_i = max_j P_i(j)
//! ζ_i = N α_i / Σ_j P_i(j)
//! β_i = (ζ_i − 1) / (N − 1)                                  N ≥ 2
//! R_i = λ_i α_i β_i / Σ_k λ_k α_k β_k
//! m_i(j) = P_i(j) / (Σ_j P_i(j) + N (1 − R_i)(1 − λ_i α_i β_i))
//! m_i(Θ) = N (1 − R_i)(1 − λ_i α_i β_i) / (Σ_j P_i(j) + N (1 − R_i)(1 − λ_i α_i β_i))
//! ```
//! **The printed equation 1 has typos; this is the reading implemented.** It prints
//! `ζ_i = N λ_i / Σ P_i(j)` and `β_i = (ζ_i − 1)/(M − 1), M ≥ 2`. With `α_i` in place of `λ_i`,
//! `ζ_i` is the peak-to-mean ratio of source `i`'s coefficients, in `[1, N]`, and dividing
//! `ζ_i − 1` by `N − 1` (not `M − 1`) puts `β_i` in `[0, 1]`: 0 for a flat source that
//! cannot tell the classes apart, 1 for a source that supports one class only. With the
//! printed form `β` is neither bounded nor scale-free (doubling every `P_i(j)` would change it,
//! and `λ_i` would enter `R_i` twice). Equation 2 prints `Σ_{i=1}^N P_i(j)`; the sum runs over
//! the classes, `Σ_{j=1}^N P_i(j)`, which is what makes `Σ_j m_i(j) + m_i(Θ) = 1`.
//! When every source is flat (`Σ_k λ_k α_k β_k = 0`), `R_i = 1/M`. A source whose
//! coefficients are all zero is vacuous.

use super::dst::{self, DstError, Mass, MAX_CLASSES};

/// Most sources (features) combined in one assignment.
pub const MAX_SOURCES: usize = 8;

/// Most elements of a feature's universe of discourse.
pub const MAX_UNIVERSE: usize = 32;

/// Why an assignment or a fuzzy feature could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BpaError {
    /// No source, or more than [`MAX_SOURCES`].
    BadSourceCount,
    /// Fewer than 2 or more than [`MAX_CLASSES`] classes (equation 1 needs `N ≥ 2`).
    BadClassCount,
    /// A correlation coefficient is negative or not finite.
    BadCoefficient,
    /// A weight coefficient is outside `[0, 1]`.
    BadWeight,
    /// The universe is empty, too long, not strictly increasing or not finite.
    BadUniverse,
    /// A normalised set is empty or names an element outside the universe.
    BadNormalisedSet,
    /// The output slice is shorter than the sources.
    OutputTooShort,
    /// Building the mass function failed (should not happen for valid input).
    Mass(DstError),
}

impl core::fmt::Display for BpaError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            BpaError::BadSourceCount => write!(f, "no evidence source, or more than {MAX_SOURCES}"),
            BpaError::BadClassCount => write!(f, "fewer than 2 or more than {MAX_CLASSES} classes"),
            BpaError::BadCoefficient => {
                f.write_str("a correlation coefficient is negative or not finite")
            }
            BpaError::BadWeight => f.write_str("a weight coefficient is outside [0, 1]"),
            BpaError::BadUniverse => f.write_str(
                "the fuzzy universe is empty, too long, not strictly increasing or not finite",
            ),
            BpaError::BadNormalisedSet => {
                f.write_str("a normalised set is empty or names an element outside the universe")
            }
            BpaError::OutputTooShort => f.write_str("output slice shorter than the sources"),
            BpaError::Mass(e) => write!(f, "building the mass function failed: {e}"),
        }
    }
}

impl core::error::Error for BpaError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            BpaError::Mass(e) => Some(e),
            _ => None,
        }
    }
}

/// One source's evidence for the assignment: its correlation coefficients and weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SourceEvidence {
    /// `P_i(j)` for the classes `j < n` (entries beyond are ignored).
    pub p: [f64; MAX_CLASSES],
    /// The weight coefficient `λ_i ∈ [0, 1]`.
    pub weight: f64,
}

/// The intermediate quantities of equation 1 for one source (for inspection and tests).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Coefficients {
    /// `α_i`.
    pub alpha: f64,
    /// `ζ_i`.
    pub zeta: f64,
    /// `β_i`.
    pub beta: f64,
    /// `R_i`.
    pub r: f64,
}

/// Equations 1–3: one mass function per source (singletons and Θ) over `n` classes, written
/// into `out[..sources.len()]`; returns the coefficients of equation 1 per source.
///
/// # Errors
/// [`BpaError::BadSourceCount`], [`BpaError::BadClassCount`], [`BpaError::BadCoefficient`],
/// [`BpaError::BadWeight`], [`BpaError::OutputTooShort`].
pub fn assign(
    n: u8,
    sources: &[SourceEvidence],
    out: &mut [Mass],
) -> Result<[Coefficients; MAX_SOURCES], BpaError> {
    let m = sources.len();
    if m == 0 || m > MAX_SOURCES {
        return Err(BpaError::BadSourceCount);
    }
    let nc = n as usize;
    if !(2..=MAX_CLASSES).contains(&nc) {
        return Err(BpaError::BadClassCount);
    }
    if out.len() < m {
        return Err(BpaError::OutputTooShort);
    }
    let mut co = [Coefficients::default(); MAX_SOURCES];
    let mut sums = [0.0f64; MAX_SOURCES];
    let mut lab_total = 0.0;
    for (i, s) in sources.iter().enumerate() {
        if !(0.0..=1.0).contains(&s.weight) {
            return Err(BpaError::BadWeight);
        }
        let mut sum = 0.0;
        let mut alpha = 0.0f64;
        for &p in &s.p[..nc] {
            if !p.is_finite() || p < 0.0 {
                return Err(BpaError::BadCoefficient);
            }
            sum += p;
            alpha = alpha.max(p);
        }
        sums[i] = sum;
        let (zeta, beta) = if sum > 0.0 {
            let z = nc as f64 * alpha / sum;
            (z, ((z - 1.0) / (nc as f64 - 1.0)).clamp(0.0, 1.0))
        } else {
            (0.0, 0.0)
        };
        co[i] = Coefficients {
            alpha,
            zeta,
            beta,
            r: 0.0,
        };
        lab_total += s.weight * alpha * beta;
    }
    for (i, s) in sources.iter().enumerate() {
        let lab = s.weight * co[i].alpha * co[i].beta;
        co[i].r = if lab_total > 0.0 {
            lab / lab_total
        } else {
            1.0 / m as f64
        };
        let unc = nc as f64 * (1.0 - co[i].r) * (1.0 - lab);
        let denom = sums[i] + unc;
        let mass = if sums[i] > 0.0 && denom > 0.0 {
            let mut focal = [(0u8, 0.0f64); MAX_CLASSES + 1];
            for (j, f) in focal.iter_mut().enumerate().take(nc) {
                *f = (dst::singleton(j as u8), s.p[j] / denom);
            }
            focal[nc] = (dst::theta(n), unc / denom);
            Mass::from_focal(n, &focal[..=nc]).map_err(BpaError::Mass)?
        } else {
            Mass::vacuous(n).map_err(BpaError::Mass)?
        };
        out[i] = mass;
    }
    Ok(co)
}

/// A feature's universe of discourse with the normalised set of each class (equations 4–6).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FuzzyFeature {
    universe: [f64; MAX_UNIVERSE],
    len: usize,
    /// Filtered subordinate matrix `MBS`: `mbs[class][j] = m_ij = m̄_ij²`.
    mbs: [[f64; MAX_UNIVERSE]; MAX_CLASSES],
    n: u8,
    /// Smallest `d_max` used (keeps single-element normalised sets meaningful).
    pub min_dmax: f64,
}

impl FuzzyFeature {
    /// Build from a strictly increasing universe and, per class, the bitmask of universe
    /// indices in its normalised set `E_i` (bit `j` ⇔ `u_j ∈ E_i`). `min_dmax > 0` floors
    /// `d_max`.
    ///
    /// # Errors
    /// [`BpaError::BadUniverse`], [`BpaError::BadClassCount`] (`normal.len()` must be 2–8),
    /// [`BpaError::BadNormalisedSet`].
    pub fn new(universe: &[f64], normal: &[u32], min_dmax: f64) -> Result<Self, BpaError> {
        let len = universe.len();
        if len == 0 || len > MAX_UNIVERSE || !(min_dmax > 0.0 && min_dmax.is_finite()) {
            return Err(BpaError::BadUniverse);
        }
        if universe.iter().any(|u| !u.is_finite()) || universe.windows(2).any(|w| w[1] <= w[0]) {
            return Err(BpaError::BadUniverse);
        }
        if !(2..=MAX_CLASSES).contains(&normal.len()) {
            return Err(BpaError::BadClassCount);
        }
        let valid = if len == 32 {
            u32::MAX
        } else {
            (1u32 << len) - 1
        };
        let mut f = FuzzyFeature {
            universe: [0.0; MAX_UNIVERSE],
            len,
            mbs: [[0.0; MAX_UNIVERSE]; MAX_CLASSES],
            n: normal.len() as u8,
            min_dmax,
        };
        f.universe[..len].copy_from_slice(universe);
        for (i, &e) in normal.iter().enumerate() {
            if e == 0 || e & !valid != 0 {
                return Err(BpaError::BadNormalisedSet);
            }
            let members = || (0..len).filter(move |k| e & (1 << k) != 0);
            let mut dmax = 0.0f64;
            for a in members() {
                for b in members() {
                    dmax = dmax.max(libm::fabs(universe[a] - universe[b]));
                }
            }
            let dmax = dmax.max(min_dmax);
            let t = e.count_ones() as f64;
            for j in 0..len {
                let avg = if e & (1 << j) != 0 {
                    1.0
                } else {
                    members()
                        .map(|k| {
                            (1.0 - libm::fabs(universe[j] - universe[k]) / dmax).clamp(0.0, 1.0)
                        })
                        .sum::<f64>()
                        / t
                };
                f.mbs[i][j] = avg * avg;
            }
        }
        Ok(f)
    }

    /// Number of classes.
    pub fn n(&self) -> u8 {
        self.n
    }

    /// The filtered subordinate degree `m_ij` of universe element `j` for class `i` (0 out of
    /// range).
    pub fn subordinate(&self, class: usize, j: usize) -> f64 {
        if class < self.n as usize && j < self.len {
            self.mbs[class][j]
        } else {
            0.0
        }
    }

    /// Correlation coefficients `P(i)` of an observed value `x` with every class: the
    /// subordinate column of `x`, interpolated linearly between universe elements and clamped
    /// at the ends. A NaN observation gives all zeros (a vacuous source after [`assign`]).
    pub fn correlation(&self, x: f64) -> [f64; MAX_CLASSES] {
        let mut p = [0.0; MAX_CLASSES];
        if x.is_nan() {
            return p;
        }
        let u = &self.universe[..self.len];
        let (j0, j1, t) = if x <= u[0] {
            (0, 0, 0.0)
        } else if x >= u[self.len - 1] {
            (self.len - 1, self.len - 1, 0.0)
        } else {
            let mut j = 0;
            while j + 1 < self.len && u[j + 1] <= x {
                j += 1;
            }
            let j1 = (j + 1).min(self.len - 1);
            let span = u[j1] - u[j];
            (j, j1, if span > 0.0 { (x - u[j]) / span } else { 0.0 })
        };
        for (i, pi) in p.iter_mut().enumerate().take(self.n as usize) {
            *pi = self.mbs[i][j0] * (1.0 - t) + self.mbs[i][j1] * t;
        }
        p
    }
}

/// Shape of a point distribution from its covariance eigenvalues `λ0 ≥ λ1 ≥ λ2`
/// (paper 001 §3: scattered ≈ shrub, linear ≈ trunk, planar ≈ rock): linearity
/// `(λ0 − λ1)/λ0`, planarity `(λ1 − λ2)/λ0`, scattering `λ2/λ0`, which sum to 1.
/// Degenerate input (λ0 ≤ 0 or not finite) gives `None`.
pub fn shape(eigenvalues: [f32; 3]) -> Option<[f64; 3]> {
    let mut e = [
        eigenvalues[0] as f64,
        eigenvalues[1] as f64,
        eigenvalues[2] as f64,
    ];
    if e.iter().any(|v| !v.is_finite()) {
        return None;
    }
    // Sort descending by hand (no panics on equal values).
    for i in 0..3 {
        for j in i + 1..3 {
            if e[j] > e[i] {
                e.swap(i, j);
            }
        }
    }
    let l0 = e[0];
    if l0 <= 0.0 {
        return None;
    }
    let e2 = e[2].max(0.0);
    Some([(l0 - e[1]) / l0, (e[1] - e2) / l0, e2 / l0])
}

/// Per-class affinity to the three shapes (linear, planar, scattered) of [`shape`]; the
/// covariance-shape evidence's correlation coefficient for class `c` is
/// `P(c) = affinity[c] · shape`.
pub type ShapeAffinity = [[f64; 3]; MAX_CLASSES];

/// Correlation coefficients of the covariance-shape evidence: `P(c) = affinity[c] · shape`
/// for the first `n` classes; zeros (a vacuous source) when the shape is degenerate.
pub fn shape_correlation(
    eigenvalues: [f32; 3],
    affinity: &ShapeAffinity,
    n: u8,
) -> [f64; MAX_CLASSES] {
    let mut p = [0.0; MAX_CLASSES];
    if let Some(s) = shape(eigenvalues) {
        for (c, pc) in p.iter_mut().enumerate().take((n as usize).min(MAX_CLASSES)) {
            let a = affinity[c];
            *pc = (a[0] * s[0] + a[1] * s[1] + a[2] * s[2]).max(0.0);
        }
    }
    p
}

/// Laser penetration rate of an obstacle: the share of beams that crossed its box and came
/// back from behind it (`behind / (behind + hits)`), 0–1; `None` when no beam was seen.
pub fn penetration_rate(hits: u32, behind: u32) -> Option<f64> {
    let total = hits as u64 + behind as u64;
    if total == 0 {
        None
    } else {
        Some(behind as f64 / total as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(p: &[f64], w: f64) -> SourceEvidence {
        let mut a = [0.0; MAX_CLASSES];
        a[..p.len()].copy_from_slice(p);
        SourceEvidence { p: a, weight: w }
    }

    #[test]
    fn equations_1_to_3_worked_example() {
        // N = 3 classes, M = 2 sources.
        // Source 0: P = (0.8, 0.1, 0.1), λ = 0.9: Σ = 1, α = 0.8, ζ = 3·0.8/1 = 2.4,
        //   β = 1.4/2 = 0.7, λαβ = 0.504.
        // Source 1: P = (0.3, 0.3, 0.4), λ = 0.6: Σ = 1, α = 0.4, ζ = 1.2, β = 0.1,
        //   λαβ = 0.024.
        // R0 = 0.504/0.528, R1 = 0.024/0.528.
        let s = [ev(&[0.8, 0.1, 0.1], 0.9), ev(&[0.3, 0.3, 0.4], 0.6)];
        let mut out = [Mass::vacuous(3).unwrap(); 2];
        let co = assign(3, &s, &mut out).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(co[0].alpha, 0.8) && close(co[0].zeta, 2.4) && close(co[0].beta, 0.7));
        assert!(close(co[1].alpha, 0.4) && close(co[1].zeta, 1.2) && close(co[1].beta, 0.1));
        let (r0, r1) = (0.504 / 0.528, 0.024 / 0.528);
        assert!(close(co[0].r, r0) && close(co[1].r, r1));
        let u0 = 3.0 * (1.0 - r0) * (1.0 - 0.504);
        assert!(close(out[0].get(0b001), 0.8 / (1.0 + u0)));
        assert!(close(out[0].get(0b111), u0 / (1.0 + u0)));
        let u1 = 3.0 * (1.0 - r1) * (1.0 - 0.024);
        assert!(close(out[1].get(0b100), 0.4 / (1.0 + u1)));
        assert!(close(out[1].get(0b111), u1 / (1.0 + u1)));
        // The discriminating, reliable source keeps little ignorance, the flat one a lot.
        assert!(out[0].get(0b111) < 0.1 && out[1].get(0b111) > 0.6);
        for m in &out {
            let t: f64 = m.focal().map(|(_, v)| v).sum();
            assert!(close(t, 1.0));
        }
    }

    #[test]
    fn flat_and_zero_sources() {
        let s = [ev(&[0.5, 0.5], 1.0), ev(&[0.0, 0.0], 1.0)];
        let mut out = [Mass::vacuous(2).unwrap(); 2];
        let co = assign(2, &s, &mut out).unwrap();
        assert_eq!(co[0].beta, 0.0);
        assert_eq!(co[0].r, 0.5);
        // Flat source: Σ = 1, uncertainty 2·0.5·1 = 1 → m(a) = m(b) = 0.25, m(Θ) = 0.5.
        assert!((out[0].get(0b01) - 0.25).abs() < 1e-12);
        assert!((out[0].get(0b11) - 0.5).abs() < 1e-12);
        assert_eq!(out[1], Mass::vacuous(2).unwrap());
    }

    #[test]
    fn assign_rejects_bad_input() {
        let mut out = [Mass::vacuous(2).unwrap(); 1];
        assert_eq!(assign(2, &[], &mut out), Err(BpaError::BadSourceCount));
        assert_eq!(
            assign(1, &[ev(&[1.0], 1.0)], &mut out),
            Err(BpaError::BadClassCount)
        );
        assert_eq!(
            assign(2, &[ev(&[-1.0, 1.0], 1.0)], &mut out),
            Err(BpaError::BadCoefficient)
        );
        assert_eq!(
            assign(2, &[ev(&[f64::NAN, 1.0], 1.0)], &mut out),
            Err(BpaError::BadCoefficient)
        );
        assert_eq!(
            assign(2, &[ev(&[1.0, 1.0], 1.2)], &mut out),
            Err(BpaError::BadWeight)
        );
        let two = [ev(&[1.0, 0.0], 1.0); 2];
        assert_eq!(assign(2, &two, &mut out), Err(BpaError::OutputTooShort));
    }

    #[test]
    fn fuzzy_interpolation_worked_example() {
        // Universe {0, 0.25, 0.5, 0.75, 1}; class 0 has E = {0, 0.25}, class 1 has E = {0.75, 1}.
        // Class 0: d_max = 0.25. u = 0.5: S to 0 = 1 − 0.5/0.25 → 0 (clamped), S to 0.25 = 0,
        //   so m̄ = 0; u = 0.75, 1: 0. Members: 1.
        // With min_dmax = 0.5 instead: d_max = 0.5; u = 0.5: S(0.5, 0) = 0, S(0.5, 0.25) = 0.5,
        //   m̄ = 0.25, m = 0.0625; u = 0.75: S = 0, 0 → 0.
        let u = [0.0, 0.25, 0.5, 0.75, 1.0];
        let f = FuzzyFeature::new(&u, &[0b00011, 0b11000], 0.1).unwrap();
        assert_eq!(f.subordinate(0, 0), 1.0);
        assert_eq!(f.subordinate(0, 1), 1.0);
        assert_eq!(f.subordinate(0, 2), 0.0);
        assert_eq!(f.subordinate(1, 2), 0.0);
        let g = FuzzyFeature::new(&u, &[0b00011, 0b11000], 0.5).unwrap();
        assert!((g.subordinate(0, 2) - 0.0625).abs() < 1e-12);
        assert!((g.subordinate(1, 2) - 0.0625).abs() < 1e-12);
        assert_eq!(g.subordinate(0, 3), 0.0);
        // Interpolation: x = 0.375 is half-way between u1 (1.0) and u2 (0.0625).
        let p = g.correlation(0.375);
        assert!((p[0] - (0.5 + 0.5 * 0.0625)).abs() < 1e-12);
        assert!((p[1] - 0.5 * 0.0625).abs() < 1e-12);
        // Clamped at the ends; NaN gives nothing.
        assert_eq!(g.correlation(-3.0)[0], 1.0);
        assert_eq!(g.correlation(7.0)[1], 1.0);
        assert_eq!(g.correlation(f64::NAN), [0.0; MAX_CLASSES]);
    }

    #[test]
    fn fuzzy_three_member_set() {
        // E_0 = {0, 1, 2} in universe {0, 1, 2, 3}: d_max = 2. u = 3: S(3, 0) = −0.5 → 0,
        // S(3, 1) = 0, S(3, 2) = 0.5, so m̄ = 0.5/3 = 1/6 and m = 1/36.
        let f = FuzzyFeature::new(&[0.0, 1.0, 2.0, 3.0], &[0b0111, 0b1000], 0.1).unwrap();
        assert!((f.subordinate(0, 3) - 1.0 / 36.0).abs() < 1e-12);
        // E_1 = {3}: d_max floored to 0.1, everything else is farther → 0.
        assert_eq!(f.subordinate(1, 2), 0.0);
    }

    #[test]
    fn fuzzy_feature_rejects_bad_input() {
        assert_eq!(
            FuzzyFeature::new(&[], &[1, 1], 0.1),
            Err(BpaError::BadUniverse)
        );
        assert_eq!(
            FuzzyFeature::new(&[1.0, 0.0], &[1, 2], 0.1),
            Err(BpaError::BadUniverse)
        );
        assert_eq!(
            FuzzyFeature::new(&[0.0, 1.0], &[1, 2], 0.0),
            Err(BpaError::BadUniverse)
        );
        assert_eq!(
            FuzzyFeature::new(&[0.0, 1.0], &[1], 0.1),
            Err(BpaError::BadClassCount)
        );
        assert_eq!(
            FuzzyFeature::new(&[0.0, 1.0], &[1, 0], 0.1),
            Err(BpaError::BadNormalisedSet)
        );
        assert_eq!(
            FuzzyFeature::new(&[0.0, 1.0], &[1, 4], 0.1),
            Err(BpaError::BadNormalisedSet)
        );
    }

    #[test]
    fn covariance_shape() {
        let lin = shape([4.0, 0.5, 0.5]).unwrap();
        assert!((lin[0] - 0.875).abs() < 1e-12 && lin[1].abs() < 1e-12);
        let pla = shape([1.0, 0.9, 0.05]).unwrap();
        assert!(pla[1] > pla[0] && pla[1] > pla[2]);
        let sca = shape([1.0, 1.0, 1.0]).unwrap();
        assert_eq!(sca, [0.0, 0.0, 1.0]);
        assert_eq!(shape([0.0; 3]), None);
        assert_eq!(shape([f32::NAN, 1.0, 1.0]), None);
        // Unsorted input is sorted first.
        assert_eq!(shape([0.5, 4.0, 0.5]), Some(lin));
        for s in [lin, pla, sca] {
            assert!((s.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn feature_evidence_to_masses_and_fusion() {
        // Off-road frame: rock, trunk, shrub, water, other.
        let affinity: ShapeAffinity = {
            let mut a = [[0.0; 3]; MAX_CLASSES];
            a[0] = [0.1, 0.9, 0.2]; // rock: planar
            a[1] = [0.9, 0.1, 0.1]; // trunk: linear
            a[2] = [0.1, 0.2, 0.9]; // shrub: scattered
            a[3] = [0.0, 0.3, 0.0]; // water: flat if anything
            a[4] = [0.2, 0.2, 0.2]; // other
            a
        };
        // A trunk-like cloud.
        let p_shape = shape_correlation([2.0, 0.1, 0.08], &affinity, 5);
        assert!(p_shape[1] > p_shape[0] && p_shape[1] > p_shape[2]);
        // Penetration: universe 0..1 step 0.25; solid classes at 0, shrub at 0.5–0.75, water 1.
        let pen = FuzzyFeature::new(
            &[0.0, 0.25, 0.5, 0.75, 1.0],
            &[0b00001, 0b00001, 0b01100, 0b10000, 0b00011],
            0.25,
        )
        .unwrap();
        let p_pen = pen.correlation(penetration_rate(95, 5).unwrap());
        assert!(p_pen[0] > 0.5 && p_pen[1] > 0.5 && p_pen[2] < 0.1);
        let mut out = [Mass::vacuous(5).unwrap(); 2];
        assign(5, &[ev(&p_shape[..5], 0.9), ev(&p_pen[..5], 0.7)], &mut out).unwrap();
        let (m, k) = dst::dempster(&out[0], &out[1]).unwrap();
        assert!(k < 0.5);
        let d = dst::decide(
            &m,
            k,
            &dst::DecisionRule {
                max_ignorance: 0.9,
                ..Default::default()
            },
        );
        assert_eq!(d.best, 1, "trunk wins: {m:?}");
        assert_eq!(penetration_rate(0, 0), None);
    }
}
