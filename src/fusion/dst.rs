//! Mass functions over a frame of at most 8 classes and the rules that combine them.
//!
//! A frame of discernment Θ holds `n ≤ 8` classes numbered `0..n`. A subset of Θ is a
//! [`Set`], a bitmask (bit `c` set ⇔ class `c` is in the subset), so a mass function is a
//! fixed array over the `2^n` subsets: [`Mass`] is `Copy`, lives on the stack and never
//! allocates ([`Mass::BYTES`] bytes).
//!
//! # Invariants and promises
//! - A [`Mass`] handed out by this module is always *normalised*: every mass is finite and
//!   non-negative, `m(∅) = 0` and the masses sum to 1 (to rounding). Constructors check their
//!   input and return a [`DstError`] instead of building anything else.
//! - No function panics on any input; no function reads a clock or allocates.
//! - Combinations report the conflict `K` (the mass the unnormalised conjunctive combination
//!   puts on ∅). Total conflict (`K = 1`, nothing to normalise) is
//!   [`DstError::TotalConflict`], never a NaN.
//!
//! # Rules
//! - [`dempster`] / [`dempster_n`]: Dempster's rule, conjunctive combination then
//!   normalisation by `1 − K`. It is commutative and associative, so the n-ary rule equals the
//!   pairwise rule applied in any order; `dempster_n` reports the total conflict
//!   `K = 1 − Π(1 − K_i)` of the whole combination.
//! - [`yager`] (pairwise) and [`yager_n`] (n-ary): the conflict is moved to Θ instead of being
//!   normalised away. Yager's rule is **not associative**: `yager(yager(a, b), c)` differs in
//!   general from `yager(a, yager(b, c))` and from `yager_n(&[a, b, c])`. The n-ary rule used
//!   by the `dst` tool is the unnormalised conjunctive combination of *all* sources followed by
//!   moving the total conflict to Θ.
//! - [`Mass::discount`]: Shafer's discounting by a reliability `r ∈ [0, 1]`;
//!   [`Mass::discount_by_class`]: the same with one reliability per class.
//! - [`murphy`]: Murphy's averaging rule (weighted average of the sources, then the average
//!   combined with itself `n − 1` times by Dempster's rule) — paper 001's "weight coefficient
//!   under high conflict". [`credibility_weights`] gives Deng-style weights from the Jousselme
//!   distance between sources.
//! - [`Mass::bel`], [`Mass::pl`], [`Mass::betp`] (pignistic), and [`decide`], which answers
//!   *unknown* when conflict or ignorance is high.

use heapless::vec::VecView;

/// A subset of the frame as a bitmask: bit `c` set means class `c` is in the subset.
pub type Set = u8;

/// The largest frame this module handles.
pub const MAX_CLASSES: usize = 8;

/// Number of subsets of the largest frame (`2^MAX_CLASSES`).
pub const MAX_SUBSETS: usize = 1 << MAX_CLASSES;

/// How far the masses given to a constructor may sum away from 1 before they are refused.
pub const SUM_TOLERANCE: f64 = 1e-6;

/// When `1 − K` is at most this, the sources are treated as totally conflicting.
pub const TOTAL_CONFLICT_EPS: f64 = 1e-12;

/// Why a mass function could not be built or combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DstError {
    /// The frame has 0 classes or more than [`MAX_CLASSES`].
    BadFrameSize,
    /// A focal set names a class outside the frame.
    SetOutOfFrame,
    /// A focal set is empty (mass on ∅ is not accepted as input).
    EmptySet,
    /// A mass is negative, NaN or infinite.
    BadMass,
    /// The masses do not sum to 1 within [`SUM_TOLERANCE`].
    NotNormalised,
    /// Two mass functions are over frames of different sizes.
    FrameMismatch,
    /// The sources conflict totally (`K = 1`): Dempster's rule is undefined.
    TotalConflict,
    /// A reliability or weight is outside `[0, 1]` (reliability) / negative, or not finite.
    BadWeight,
    /// The weights sum to zero, or a weight slice is shorter than the sources.
    NoWeight,
    /// No source was given.
    NoSources,
}

impl core::fmt::Display for DstError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DstError::BadFrameSize => write!(
                f,
                "frame of discernment has 0 classes or more than {MAX_CLASSES}"
            ),
            DstError::SetOutOfFrame => f.write_str("a focal set names a class outside the frame"),
            DstError::EmptySet => {
                f.write_str("a focal set is empty (mass on the empty set is not accepted as input)")
            }
            DstError::BadMass => f.write_str("a mass is negative, NaN or infinite"),
            DstError::NotNormalised => write!(f, "masses do not sum to 1 within {SUM_TOLERANCE}"),
            DstError::FrameMismatch => f.write_str("mass functions over frames of different sizes"),
            DstError::TotalConflict => f.write_str(
                "total conflict between the sources (K = 1): Dempster's rule is undefined",
            ),
            DstError::BadWeight => f.write_str(
                "a reliability is outside [0, 1], or a weight is negative or not finite",
            ),
            DstError::NoWeight => {
                f.write_str("the weights sum to zero, or fewer weights than sources")
            }
            DstError::NoSources => f.write_str("no source was given"),
        }
    }
}

impl core::error::Error for DstError {}

/// The set holding only class `c` (empty when `c ≥ 8`).
#[inline]
pub const fn singleton(c: u8) -> Set {
    if c < 8 {
        1 << c
    } else {
        0
    }
}

/// The whole frame Θ of `n` classes (`n` clamped to 8).
#[inline]
pub const fn theta(n: u8) -> Set {
    if n >= 8 {
        0xFF
    } else {
        ((1u16 << n) - 1) as u8
    }
}

/// Number of classes in a set.
#[inline]
pub const fn card(s: Set) -> u32 {
    s.count_ones()
}

/// A mass function (basic probability assignment) over a frame of `n ≤ 8` classes.
///
/// `m[s]` is the mass of subset `s`; entries at or above `2^n` are always zero.
#[derive(Clone, Copy, PartialEq)]
pub struct Mass {
    m: [f64; MAX_SUBSETS],
    n: u8,
}

impl core::fmt::Debug for Mass {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let mut l = f.debug_map();
        for (s, v) in self.focal() {
            l.entry(&format_args!("{s:#010b}"), &v);
        }
        l.finish()
    }
}

/// Gathers the focal elements of `m` (its non-zero masses on subsets of Θ) into `out`, so a
/// combination loops only over them. `out` is a view of a `heapless::Vec` whose capacity (a
/// type parameter at the caller) holds every subset of the frame.
fn focal_elements(m: &[f64; MAX_SUBSETS], n: u8, out: &mut VecView<(Set, f64)>) {
    out.clear();
    let top = theta(n) as usize;
    debug_assert!(top < out.capacity(), "focal storage smaller than 2^n");
    for (s, &v) in m.iter().enumerate().take(top + 1) {
        if v != 0.0 && out.push((s as Set, v)).is_err() {
            break; // unreachable: the capacity holds all 2^n subsets
        }
    }
}

/// `N` is at least the number of subsets of the frame (32 for up to 5 classes, else 256).
fn conjunctive_with<const N: usize>(
    a: &[f64; MAX_SUBSETS],
    b: &[f64; MAX_SUBSETS],
    n: u8,
) -> [f64; MAX_SUBSETS] {
    let mut fb = heapless::Vec::<(Set, f64), N>::new();
    focal_elements(b, n, fb.as_mut_view());
    let mut out = [0.0; MAX_SUBSETS];
    let top = theta(n) as usize;
    for (sa, &ma) in a.iter().enumerate().take(top + 1) {
        if ma == 0.0 {
            continue;
        }
        let sa = sa as Set;
        for &(sb, mb) in &fb {
            out[(sa & sb) as usize] += ma * mb;
        }
    }
    out
}

/// Unnormalised conjunctive combination of two arrays (mass on ∅ included and propagated).
fn conjunctive(a: &[f64; MAX_SUBSETS], b: &[f64; MAX_SUBSETS], n: u8) -> [f64; MAX_SUBSETS] {
    if n <= 5 {
        conjunctive_with::<32>(a, b, n)
    } else {
        conjunctive_with::<MAX_SUBSETS>(a, b, n)
    }
}

impl Mass {
    /// Size in bytes of one mass function (memory-map figure).
    pub const BYTES: usize = core::mem::size_of::<Mass>();

    /// The vacuous mass function (`m(Θ) = 1`): total ignorance, the stand-in for a missing
    /// source.
    ///
    /// # Errors
    /// [`DstError::BadFrameSize`] unless `1 ≤ n ≤ 8`.
    pub fn vacuous(n: u8) -> Result<Self, DstError> {
        if n == 0 || n as usize > MAX_CLASSES {
            return Err(DstError::BadFrameSize);
        }
        let mut m = [0.0; MAX_SUBSETS];
        m[theta(n) as usize] = 1.0;
        Ok(Mass { m, n })
    }

    /// A mass function from its focal elements `(set, mass)`. A set listed twice gets the sum
    /// of its masses; zero masses are allowed and ignored. The masses are rescaled to sum to
    /// exactly 1 (they must already be within [`SUM_TOLERANCE`] of it).
    ///
    /// # Errors
    /// [`DstError::BadFrameSize`], [`DstError::EmptySet`], [`DstError::SetOutOfFrame`],
    /// [`DstError::BadMass`], [`DstError::NotNormalised`].
    pub fn from_focal(n: u8, focal: &[(Set, f64)]) -> Result<Self, DstError> {
        let mut out = Self::vacuous(n)?;
        out.m[theta(n) as usize] = 0.0;
        let th = theta(n);
        let mut sum = 0.0;
        for &(s, v) in focal {
            if s == 0 {
                return Err(DstError::EmptySet);
            }
            if s & !th != 0 {
                return Err(DstError::SetOutOfFrame);
            }
            if !v.is_finite() || v < 0.0 {
                return Err(DstError::BadMass);
            }
            out.m[s as usize] += v;
            sum += v;
        }
        let dev = libm::fabs(sum - 1.0);
        if dev.is_nan() || dev > SUM_TOLERANCE {
            return Err(DstError::NotNormalised);
        }
        if sum != 1.0 {
            for v in out.m.iter_mut() {
                *v /= sum;
            }
        }
        Ok(out)
    }

    /// All the mass on one set (a categorical mass function; `Θ` gives the vacuous one).
    ///
    /// # Errors
    /// As [`Mass::from_focal`].
    pub fn categorical(n: u8, s: Set) -> Result<Self, DstError> {
        Self::from_focal(n, &[(s, 1.0)])
    }

    /// A Bayesian mass function from class scores (e.g. network outputs): negative scores
    /// count as 0, the rest are normalised to sum to 1. With all scores zero the result is
    /// vacuous.
    ///
    /// # Errors
    /// [`DstError::BadFrameSize`] unless `1 ≤ scores.len() ≤ 8`; [`DstError::BadMass`] when
    /// a score is not finite.
    pub fn from_scores(scores: &[f64]) -> Result<Self, DstError> {
        let n = scores.len();
        if n == 0 || n > MAX_CLASSES {
            return Err(DstError::BadFrameSize);
        }
        let mut out = Self::vacuous(n as u8)?;
        let mut sum = 0.0;
        for &s in scores {
            if !s.is_finite() {
                return Err(DstError::BadMass);
            }
            sum += if s > 0.0 { s } else { 0.0 };
        }
        if sum <= 0.0 {
            return Ok(out);
        }
        out.m[theta(n as u8) as usize] = 0.0;
        for (c, &s) in scores.iter().enumerate() {
            out.m[1usize << c] = if s > 0.0 { s / sum } else { 0.0 };
        }
        Ok(out)
    }

    /// Number of classes in the frame.
    #[inline]
    pub fn n(&self) -> u8 {
        self.n
    }

    /// The whole frame Θ as a set.
    #[inline]
    pub fn theta(&self) -> Set {
        theta(self.n)
    }

    /// The mass of subset `s` (0 for sets outside the frame).
    #[inline]
    pub fn get(&self, s: Set) -> f64 {
        if s & !self.theta() != 0 {
            0.0
        } else {
            self.m[s as usize]
        }
    }

    /// The focal elements `(set, mass)` with non-zero mass, in increasing bitmask order.
    pub fn focal(&self) -> impl Iterator<Item = (Set, f64)> + '_ {
        let top = self.theta() as usize;
        self.m
            .iter()
            .enumerate()
            .take(top + 1)
            .filter(|(_, &v)| v != 0.0)
            .map(|(s, &v)| (s as Set, v))
    }

    /// Belief `Bel(A) = Σ_{∅ ≠ B ⊆ A} m(B)`.
    pub fn bel(&self, a: Set) -> f64 {
        let a = a & self.theta();
        self.focal()
            .filter(|&(b, _)| b & !a == 0)
            .map(|(_, v)| v)
            .sum()
    }

    /// Plausibility `Pl(A) = Σ_{B ∩ A ≠ ∅} m(B)`.
    pub fn pl(&self, a: Set) -> f64 {
        self.focal()
            .filter(|&(b, _)| b & a != 0)
            .map(|(_, v)| v)
            .sum()
    }

    /// Pignistic probability of class `c`: `BetP(c) = Σ_{A ∋ c} m(A) / |A|`.
    pub fn betp(&self, c: u8) -> f64 {
        let bit = singleton(c);
        self.focal()
            .filter(|&(a, _)| a & bit != 0)
            .map(|(a, v)| v / card(a) as f64)
            .sum()
    }

    /// The pignistic distribution over all classes (entries `≥ n` are 0).
    pub fn pignistic(&self) -> [f64; MAX_CLASSES] {
        let mut p = [0.0; MAX_CLASSES];
        for (a, v) in self.focal() {
            let share = v / card(a) as f64;
            for (c, pc) in p.iter_mut().enumerate() {
                if a & (1 << c) != 0 {
                    *pc += share;
                }
            }
        }
        p
    }

    /// Shafer's discounting by reliability `r`: `m'(A) = r·m(A)` for `A ≠ Θ`,
    /// `m'(Θ) = r·m(Θ) + 1 − r`. `r = 1` keeps the source, `r = 0` makes it vacuous.
    ///
    /// # Errors
    /// [`DstError::BadWeight`] unless `0 ≤ r ≤ 1`.
    pub fn discount(&self, r: f64) -> Result<Self, DstError> {
        if !(0.0..=1.0).contains(&r) {
            return Err(DstError::BadWeight);
        }
        let mut out = *self;
        for v in out.m.iter_mut() {
            *v *= r;
        }
        out.m[self.theta() as usize] += 1.0 - r;
        Ok(out)
    }

    /// Discounting by a reliability per class (a class-dependent Shafer discount): a focal
    /// set `A ≠ Θ` keeps `r_A·m(A)`, where `r_A` is the smallest `r_c` over the classes `c`
    /// of `A` (for a Bayesian source, its singletons: `m'({c}) = r_c·m({c})`), and Θ takes
    /// what the discount removed. All `r_c` equal to `r` is [`Mass::discount`]`(r)`; a class
    /// whose `r_c` is low carries less belief than the source gives it. `r` holds one entry
    /// per class of the frame (extra entries are ignored).
    ///
    /// # Errors
    /// [`DstError::BadWeight`] unless every `r_c` of the frame is in `[0, 1]`;
    /// [`DstError::BadFrameSize`] when `r` is shorter than the frame.
    pub fn discount_by_class(&self, r: &[f64]) -> Result<Self, DstError> {
        let n = self.n as usize;
        if r.len() < n {
            return Err(DstError::BadFrameSize);
        }
        if r[..n].iter().any(|v| !(0.0..=1.0).contains(v)) {
            return Err(DstError::BadWeight);
        }
        let top = self.theta() as usize;
        let mut out = *self;
        let mut removed = 0.0;
        for (s, v) in out.m.iter_mut().enumerate().take(top).skip(1) {
            if *v == 0.0 {
                continue;
            }
            let mut r_a = 1.0f64;
            for (c, &rc) in r[..n].iter().enumerate() {
                if s & (1 << c) != 0 && rc < r_a {
                    r_a = rc;
                }
            }
            removed += (1.0 - r_a) * *v;
            *v *= r_a;
        }
        out.m[top] += removed;
        Ok(out)
    }

    /// Jousselme's distance to `other`: `sqrt(½ (m1 − m2)ᵀ D (m1 − m2))` with
    /// `D(A, B) = |A ∩ B| / |A ∪ B|`; 0 for equal, 1 for opposite categorical functions.
    ///
    /// # Errors
    /// [`DstError::FrameMismatch`].
    pub fn jousselme(&self, other: &Mass) -> Result<f64, DstError> {
        if self.n != other.n {
            return Err(DstError::FrameMismatch);
        }
        let mut diff = [0.0; MAX_SUBSETS];
        let mut idx = [0 as Set; MAX_SUBSETS];
        let mut len = 0;
        for s in 1..=self.theta() as usize {
            let d = self.m[s] - other.m[s];
            if d != 0.0 {
                diff[len] = d;
                idx[len] = s as Set;
                len += 1;
            }
        }
        let mut q = 0.0;
        for i in 0..len {
            for j in 0..len {
                let jac = card(idx[i] & idx[j]) as f64 / card(idx[i] | idx[j]) as f64;
                q += diff[i] * jac * diff[j];
            }
        }
        let q = 0.5 * q;
        Ok(libm::sqrt(if q > 0.0 { q } else { 0.0 }))
    }
}

fn check_same_frame(sources: &[Mass]) -> Result<u8, DstError> {
    let first = sources.first().ok_or(DstError::NoSources)?;
    if sources.iter().any(|s| s.n != first.n) {
        return Err(DstError::FrameMismatch);
    }
    Ok(first.n)
}

/// The unnormalised conjunctive combination of all sources: `(array, K)` with `K = m∩(∅)`.
fn conjunctive_all(sources: &[Mass]) -> Result<([f64; MAX_SUBSETS], u8), DstError> {
    let n = check_same_frame(sources)?;
    let mut acc = sources[0].m;
    for s in &sources[1..] {
        acc = conjunctive(&acc, &s.m, n);
    }
    Ok((acc, n))
}

/// Normalise a conjunctive result by the mass on non-empty sets; `(mass, K)`.
fn normalise(mut acc: [f64; MAX_SUBSETS], n: u8) -> Result<(Mass, f64), DstError> {
    let nonempty: f64 = acc[1..=theta(n) as usize].iter().sum();
    if nonempty.is_nan() || nonempty <= TOTAL_CONFLICT_EPS {
        return Err(DstError::TotalConflict);
    }
    let k = acc[0];
    acc[0] = 0.0;
    for v in acc.iter_mut().take(theta(n) as usize + 1) {
        *v /= nonempty;
    }
    Ok((Mass { m: acc, n }, k))
}

/// Dempster's rule for two sources: `(m1 ⊕ m2, K)`.
///
/// # Errors
/// [`DstError::FrameMismatch`]; [`DstError::TotalConflict`] when `1 − K ≤`
/// [`TOTAL_CONFLICT_EPS`].
pub fn dempster(a: &Mass, b: &Mass) -> Result<(Mass, f64), DstError> {
    if a.n != b.n {
        return Err(DstError::FrameMismatch);
    }
    normalise(conjunctive(&a.m, &b.m, a.n), a.n)
}

/// Dempster's rule for any number of sources: `(⊕ m_i, K)`, where `K` is the mass the
/// unnormalised conjunctive combination of all sources puts on ∅ (`1 − Π(1 − K_i)` over the
/// pairwise steps). One source is returned unchanged with `K = 0`.
///
/// # Errors
/// [`DstError::NoSources`], [`DstError::FrameMismatch`], [`DstError::TotalConflict`].
pub fn dempster_n(sources: &[Mass]) -> Result<(Mass, f64), DstError> {
    let (acc, n) = conjunctive_all(sources)?;
    normalise(acc, n)
}

/// Yager's rule for two sources: the conjunctive combination with the conflict `K` moved to
/// Θ; returns `(m, K)`. Not associative: for three or more sources use [`yager_n`].
///
/// # Errors
/// [`DstError::FrameMismatch`].
pub fn yager(a: &Mass, b: &Mass) -> Result<(Mass, f64), DstError> {
    yager_n(&[*a, *b])
}

/// Yager's n-ary rule: the unnormalised conjunctive combination of all sources, then the
/// total conflict `K` moved to Θ; returns `(m, K)`. Never fails for total conflict (the
/// result is then vacuous).
///
/// # Errors
/// [`DstError::NoSources`], [`DstError::FrameMismatch`].
pub fn yager_n(sources: &[Mass]) -> Result<(Mass, f64), DstError> {
    let (mut acc, n) = conjunctive_all(sources)?;
    let k = acc[0];
    acc[0] = 0.0;
    acc[theta(n) as usize] += k;
    Ok((Mass { m: acc, n }, k))
}

/// Weighted average `Σ w_i m_i / Σ w_i` of the sources (`weights = None`: equal weights).
///
/// # Errors
/// [`DstError::NoSources`], [`DstError::FrameMismatch`]; [`DstError::BadWeight`] for a
/// negative or non-finite weight; [`DstError::NoWeight`] when the weights are fewer than the
/// sources or sum to 0.
pub fn weighted_average(sources: &[Mass], weights: Option<&[f64]>) -> Result<Mass, DstError> {
    let n = check_same_frame(sources)?;
    if let Some(w) = weights {
        if w.len() < sources.len() {
            return Err(DstError::NoWeight);
        }
    }
    let mut acc = [0.0; MAX_SUBSETS];
    let mut wsum = 0.0;
    for (i, s) in sources.iter().enumerate() {
        let w = match weights {
            Some(w) => w[i],
            None => 1.0,
        };
        if !w.is_finite() || w < 0.0 {
            return Err(DstError::BadWeight);
        }
        wsum += w;
        for (a, v) in acc.iter_mut().zip(s.m.iter()) {
            *a += w * v;
        }
    }
    if !wsum.is_finite() || wsum <= 0.0 {
        return Err(DstError::NoWeight);
    }
    for a in acc.iter_mut() {
        *a /= wsum;
    }
    Ok(Mass { m: acc, n })
}

/// Murphy's rule for conflicting evidence: the (weighted) average of the `k` sources is
/// combined with itself `k − 1` times by Dempster's rule. Returns the result and the conflict
/// of that final combination (`K` of the averaged evidence, far smaller than the raw
/// conflict when one source disagrees with the rest).
///
/// # Errors
/// As [`weighted_average`]. [`DstError::TotalConflict`] cannot happen: combining the average
/// with itself keeps every focal element's self-intersection, so `1 − K ≥ Σ m(A)^k > 0`.
pub fn murphy(sources: &[Mass], weights: Option<&[f64]>) -> Result<(Mass, f64), DstError> {
    let avg = weighted_average(sources, weights)?;
    let mut acc = avg.m;
    for _ in 1..sources.len() {
        acc = conjunctive(&acc, &avg.m, avg.n);
    }
    normalise(acc, avg.n)
}

/// Deng-style credibility weights from the Jousselme distances between sources: the
/// support of source `i` is `Σ_{j≠i} (1 − d(m_i, m_j))`, normalised to sum to 1. Writes one
/// weight per source into `out` (a source that agrees with the others gets more weight).
/// With one source, or when every pair is at distance 1, the weights are equal.
///
/// # Errors
/// [`DstError::NoSources`], [`DstError::FrameMismatch`]; [`DstError::NoWeight`] when `out`
/// is shorter than `sources`.
pub fn credibility_weights(sources: &[Mass], out: &mut [f64]) -> Result<(), DstError> {
    check_same_frame(sources)?;
    let k = sources.len();
    if out.len() < k {
        return Err(DstError::NoWeight);
    }
    let mut total = 0.0;
    for i in 0..k {
        let mut sup = 0.0;
        for j in 0..k {
            if i != j {
                sup += 1.0 - sources[i].jousselme(&sources[j])?;
            }
        }
        out[i] = sup;
        total += sup;
    }
    for w in out.iter_mut().take(k) {
        *w = if total > 0.0 {
            *w / total
        } else {
            1.0 / k as f64
        };
    }
    Ok(())
}

/// Thresholds of the decision rule ([`decide`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecisionRule {
    /// Above this conflict `K` the answer is unknown.
    pub max_conflict: f64,
    /// Above this ignorance (`Pl − Bel` of the best class) the answer is unknown.
    pub max_ignorance: f64,
    /// Below this pignistic probability of the best class the answer is unknown.
    pub min_betp: f64,
    /// Below this gap between the best and second-best pignistic probabilities the answer is
    /// unknown (ambiguous).
    pub min_margin: f64,
}

impl Default for DecisionRule {
    /// K ≤ 0.8, Pl − Bel ≤ 0.5, BetP ≥ 0.4, margin ≥ 0.05.
    fn default() -> Self {
        Self {
            max_conflict: 0.8,
            max_ignorance: 0.5,
            min_betp: 0.4,
            min_margin: 0.05,
        }
    }
}

/// Why a decision came out unknown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unknown {
    /// The sources conflicted more than [`DecisionRule::max_conflict`].
    Conflict,
    /// `Pl − Bel` of the best class exceeded [`DecisionRule::max_ignorance`].
    Ignorance,
    /// The best class's BetP was under [`DecisionRule::min_betp`] or too close to the
    /// second best.
    Ambiguous,
}

impl core::fmt::Display for Unknown {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Unknown::Conflict => {
                f.write_str("undecided: the sources conflict more than the decision rule allows")
            }
            Unknown::Ignorance => {
                f.write_str("undecided: the ignorance Pl - Bel of the best class is too high")
            }
            Unknown::Ambiguous => {
                f.write_str("undecided: the best class is not clearly ahead of the second")
            }
        }
    }
}

impl core::error::Error for Unknown {}

/// A class decision with its evidence interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// `Ok(class)` or `Err(reason)` when the evidence does not allow a decision.
    pub verdict: Result<u8, Unknown>,
    /// The class with the highest pignistic probability (reported even when unknown).
    pub best: u8,
    /// `Bel({best})`.
    pub bel: f64,
    /// `Pl({best})`.
    pub pl: f64,
    /// `BetP(best)`.
    pub betp: f64,
    /// The conflict `K` passed in.
    pub conflict: f64,
    /// `m(Θ)`, the mass left on total ignorance.
    pub m_theta: f64,
}

/// The decision rule: the class of highest pignistic probability, unless the conflict, the
/// ignorance `Pl − Bel` of that class, or its BetP / margin over the runner-up says *unknown*.
/// Ties go to the lower class index (deterministic). Checks in order: conflict, ignorance,
/// ambiguity.
pub fn decide(m: &Mass, conflict: f64, rule: &DecisionRule) -> Decision {
    let p = m.pignistic();
    let n = m.n() as usize;
    let mut best = 0usize;
    for c in 1..n {
        if p[c] > p[best] {
            best = c;
        }
    }
    let mut second = 0.0f64;
    for (c, &pc) in p.iter().enumerate().take(n) {
        if c != best && pc > second {
            second = pc;
        }
    }
    let s = singleton(best as u8);
    let (bel, pl) = (m.bel(s), m.pl(s));
    // A NaN conflict counts as conflicting.
    let verdict = if conflict.is_nan() || conflict > rule.max_conflict {
        Err(Unknown::Conflict)
    } else if pl - bel > rule.max_ignorance {
        Err(Unknown::Ignorance)
    } else if p[best] < rule.min_betp || p[best] - second < rule.min_margin {
        Err(Unknown::Ambiguous)
    } else {
        Ok(best as u8)
    };
    Decision {
        verdict,
        best: best as u8,
        bel,
        pl,
        betp: p[best],
        conflict,
        m_theta: m.get(m.theta()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPS: f64 = 1e-12;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < EPS
    }

    // Frame of 3: bit 0 = a, bit 1 = b, bit 2 = c.
    const A: Set = 0b001;
    const B: Set = 0b010;
    const C: Set = 0b100;
    const TH: Set = 0b111;

    #[test]
    fn vacuous_and_bounds() {
        let v = Mass::vacuous(3).unwrap();
        assert_eq!(v.get(TH), 1.0);
        assert_eq!(v.bel(A), 0.0);
        assert_eq!(v.pl(A), 1.0);
        assert!(close(v.betp(0), 1.0 / 3.0));
        assert_eq!(Mass::vacuous(0), Err(DstError::BadFrameSize));
        assert_eq!(Mass::vacuous(9), Err(DstError::BadFrameSize));
        assert_eq!(Mass::vacuous(8).unwrap().get(0xFF), 1.0);
    }

    #[test]
    fn from_focal_validates() {
        assert_eq!(
            Mass::from_focal(3, &[(A, 0.5)]),
            Err(DstError::NotNormalised)
        );
        assert_eq!(Mass::from_focal(3, &[(0, 1.0)]), Err(DstError::EmptySet));
        assert_eq!(
            Mass::from_focal(3, &[(0b1000, 1.0)]),
            Err(DstError::SetOutOfFrame)
        );
        assert_eq!(
            Mass::from_focal(3, &[(A, -0.1), (B, 1.1)]),
            Err(DstError::BadMass)
        );
        assert_eq!(
            Mass::from_focal(3, &[(A, f64::NAN)]),
            Err(DstError::BadMass)
        );
        let m = Mass::from_focal(3, &[(A, 0.3), (A, 0.3), (TH, 0.4)]).unwrap();
        assert!(close(m.get(A), 0.6));
        assert_eq!(m.focal().count(), 2);
    }

    #[test]
    fn dempster_worked_example() {
        // m1: a 0.6, Θ 0.4; m2: b 0.5, Θ 0.5.
        // Products: a∩b = ∅ 0.30; a∩Θ = a 0.30; Θ∩b = b 0.20; Θ∩Θ = Θ 0.20.
        // K = 0.3; normalised: a 0.3/0.7, b 0.2/0.7, Θ 0.2/0.7.
        let m1 = Mass::from_focal(3, &[(A, 0.6), (TH, 0.4)]).unwrap();
        let m2 = Mass::from_focal(3, &[(B, 0.5), (TH, 0.5)]).unwrap();
        let (m, k) = dempster(&m1, &m2).unwrap();
        assert!(close(k, 0.3));
        assert!(close(m.get(A), 3.0 / 7.0));
        assert!(close(m.get(B), 2.0 / 7.0));
        assert!(close(m.get(TH), 2.0 / 7.0));
        assert!(close(m.bel(A | B), 5.0 / 7.0));
        assert!(close(m.pl(A), 5.0 / 7.0));
        assert!(close(m.betp(0), 3.0 / 7.0 + 2.0 / 21.0));
        assert!(close(m.betp(2), 2.0 / 21.0));
        let p = m.pignistic();
        assert!(close(p.iter().sum::<f64>(), 1.0));
    }

    #[test]
    fn zadeh_example_dempster_vs_yager_vs_murphy() {
        // Zadeh's classic: m1 = {a: 0.99, b: 0.01}, m2 = {c: 0.99, b: 0.01}.
        // Dempster: K = 0.9999, result is b with certainty. Yager: b 0.0001, Θ 0.9999.
        let m1 = Mass::from_focal(3, &[(A, 0.99), (B, 0.01)]).unwrap();
        let m2 = Mass::from_focal(3, &[(C, 0.99), (B, 0.01)]).unwrap();
        let (d, k) = dempster(&m1, &m2).unwrap();
        assert!((k - 0.9999).abs() < 1e-12);
        assert!((d.get(B) - 1.0).abs() < 1e-9);
        let (y, ky) = yager(&m1, &m2).unwrap();
        assert!((ky - 0.9999).abs() < 1e-12);
        assert!((y.get(B) - 0.0001).abs() < 1e-12);
        assert!((y.get(TH) - 0.9999).abs() < 1e-12);
        // Murphy: average a 0.495, b 0.01, c 0.495; squared: a 0.245025, b 0.0001,
        // c 0.245025, K = 1 − 0.49015 → a = c = 0.245025 / 0.49015.
        let (mu, km) = murphy(&[m1, m2], None).unwrap();
        let norm = 2.0 * 0.495 * 0.495 + 0.01 * 0.01;
        assert!((km - (1.0 - norm)).abs() < 1e-12);
        assert!((mu.get(A) - 0.495 * 0.495 / norm).abs() < 1e-12);
        assert!((mu.get(B) - 0.0001 / norm).abs() < 1e-12);
        // The decision on Dempster's answer must flag the conflict.
        let dec = decide(&d, k, &DecisionRule::default());
        assert_eq!(dec.verdict, Err(Unknown::Conflict));
        assert_eq!(dec.best, 1);
    }

    #[test]
    fn total_conflict_is_an_error() {
        let m1 = Mass::categorical(3, A).unwrap();
        let m2 = Mass::categorical(3, B).unwrap();
        assert_eq!(dempster(&m1, &m2), Err(DstError::TotalConflict));
        assert_eq!(dempster_n(&[m1, m2]), Err(DstError::TotalConflict));
        let (y, k) = yager_n(&[m1, m2]).unwrap();
        assert_eq!(k, 1.0);
        assert_eq!(y.get(TH), 1.0);
    }

    #[test]
    fn dempster_n_matches_pairwise_and_total_conflict() {
        let m1 = Mass::from_focal(3, &[(A, 0.5), (A | B, 0.3), (TH, 0.2)]).unwrap();
        let m2 = Mass::from_focal(3, &[(B, 0.4), (C, 0.1), (TH, 0.5)]).unwrap();
        let m3 = Mass::from_focal(3, &[(A, 0.2), (B | C, 0.6), (TH, 0.2)]).unwrap();
        let (m12, k12) = dempster(&m1, &m2).unwrap();
        let (m123, k3) = dempster(&m12, &m3).unwrap();
        let (mn, kn) = dempster_n(&[m1, m2, m3]).unwrap();
        for s in 1..=TH {
            assert!((m123.get(s) - mn.get(s)).abs() < 1e-12);
        }
        assert!((kn - (1.0 - (1.0 - k12) * (1.0 - k3))).abs() < 1e-12);
        // Associativity of Dempster: other grouping gives the same answer.
        let (m23, _) = dempster(&m2, &m3).unwrap();
        let (m1_23, _) = dempster(&m1, &m23).unwrap();
        for s in 1..=TH {
            assert!((m1_23.get(s) - mn.get(s)).abs() < 1e-12);
        }
        // Vacuous is the neutral element.
        let (same, k0) = dempster(&m1, &Mass::vacuous(3).unwrap()).unwrap();
        assert_eq!(k0, 0.0);
        assert_eq!(same, m1);
    }

    #[test]
    fn yager_is_not_associative() {
        let m1 = Mass::from_focal(3, &[(A, 0.7), (TH, 0.3)]).unwrap();
        let m2 = Mass::from_focal(3, &[(B, 0.6), (TH, 0.4)]).unwrap();
        let m3 = Mass::from_focal(3, &[(A, 0.5), (C, 0.3), (TH, 0.2)]).unwrap();
        let (l, _) = yager(&yager(&m1, &m2).unwrap().0, &m3).unwrap();
        let (r, _) = yager(&m1, &yager(&m2, &m3).unwrap().0).unwrap();
        let (nary, k) = yager_n(&[m1, m2, m3]).unwrap();
        assert!(
            (l.get(A) - r.get(A)).abs() > 1e-3,
            "pairwise groupings differ"
        );
        assert!((l.get(A) - nary.get(A)).abs() > 1e-3);
        // n-ary worked value: m∩(a) = 0.7·0.4·0.5 + 0.7·0.4·0.2 + 0.3·0.4·0.5 = 0.256.
        assert!((nary.get(A) - 0.256).abs() < 1e-12);
        assert!((nary.get(TH) - (0.3 * 0.4 * 0.2 + k)).abs() < 1e-12);
        let total: f64 = nary.focal().map(|(_, v)| v).sum();
        assert!((total - 1.0).abs() < 1e-12);
    }

    #[test]
    fn discounting() {
        let m = Mass::from_focal(3, &[(A, 0.8), (B, 0.2)]).unwrap();
        let d = m.discount(0.9).unwrap();
        assert!(close(d.get(A), 0.72));
        assert!(close(d.get(B), 0.18));
        assert!(close(d.get(TH), 0.1));
        assert_eq!(m.discount(0.0).unwrap(), Mass::vacuous(3).unwrap());
        assert_eq!(m.discount(1.0).unwrap(), m);
        assert_eq!(m.discount(1.5), Err(DstError::BadWeight));
        assert_eq!(m.discount(f64::NAN), Err(DstError::BadWeight));
    }

    #[test]
    fn discounting_by_class() {
        // Equal reliabilities are Shafer's discount.
        let m = Mass::from_focal(3, &[(A, 0.6), (B, 0.3), (A | B, 0.1)]).unwrap();
        let same = m.discount_by_class(&[0.9, 0.9, 0.9]).unwrap();
        let d = m.discount(0.9).unwrap();
        for s in [A, B, A | B, TH] {
            assert!(close(same.get(s), d.get(s)), "set {s:#b}");
        }
        // Per class: A keeps 0.4 of its mass, B all of it, {A, B} the smaller share (0.4);
        // Θ takes the rest, so the total stays 1.
        let c = m.discount_by_class(&[0.4, 1.0, 0.2]).unwrap();
        assert!(close(c.get(A), 0.24));
        assert!(close(c.get(B), 0.3));
        assert!(close(c.get(A | B), 0.04));
        assert!(close(c.get(TH), 0.42));
        // B now carries the most belief, though the source gave A twice as much.
        assert!(c.betp(1) > c.betp(0));
        assert_eq!(m.discount_by_class(&[1.0; 3]).unwrap(), m);
        let v = m.discount_by_class(&[0.0; 3]).unwrap();
        assert!(close(v.get(TH), 1.0) && v.focal().count() == 1);
        assert_eq!(
            m.discount_by_class(&[0.5, 1.5, 0.5]),
            Err(DstError::BadWeight)
        );
        assert_eq!(
            m.discount_by_class(&[0.5, f64::NAN, 0.5]),
            Err(DstError::BadWeight)
        );
        assert_eq!(
            m.discount_by_class(&[0.5, 0.5]),
            Err(DstError::BadFrameSize)
        );
    }

    #[test]
    fn jousselme_and_credibility() {
        let a = Mass::categorical(3, A).unwrap();
        let b = Mass::categorical(3, B).unwrap();
        assert!(close(a.jousselme(&a).unwrap(), 0.0));
        assert!(close(a.jousselme(&b).unwrap(), 1.0));
        // a vs Θ: diff (+1 on a, −1 on Θ); D(a,a)=1, D(Θ,Θ)=1, D(a,Θ)=1/3 →
        // ½ (1 + 1 − 2/3) = 2/3.
        let v = Mass::vacuous(3).unwrap();
        assert!(close(a.jousselme(&v).unwrap(), libm::sqrt(2.0 / 3.0)));
        // Two agreeing sources and one outlier: the outlier gets the smallest weight.
        let s = [a, a, b];
        let mut w = [0.0; 3];
        credibility_weights(&s, &mut w).unwrap();
        assert!(close(w.iter().sum::<f64>(), 1.0));
        assert!(close(w[0], 0.5) && close(w[1], 0.5) && close(w[2], 0.0));
        let (m, _) = murphy(&s, Some(&w)).unwrap();
        assert!(close(m.get(A), 1.0));
        assert_eq!(
            credibility_weights(&s, &mut [0.0; 2]),
            Err(DstError::NoWeight)
        );
    }

    #[test]
    fn decision_rule() {
        let rule = DecisionRule::default();
        let sure = Mass::from_focal(3, &[(A, 0.8), (TH, 0.2)]).unwrap();
        let d = decide(&sure, 0.1, &rule);
        assert_eq!(d.verdict, Ok(0));
        assert!(close(d.bel, 0.8) && close(d.pl, 1.0));
        let ignorant = Mass::from_focal(3, &[(A, 0.3), (TH, 0.7)]).unwrap();
        assert_eq!(
            decide(&ignorant, 0.0, &rule).verdict,
            Err(Unknown::Ignorance)
        );
        let tie = Mass::from_focal(3, &[(A, 0.45), (B, 0.45), (TH, 0.1)]).unwrap();
        let d = decide(&tie, 0.0, &rule);
        assert_eq!(d.verdict, Err(Unknown::Ambiguous));
        assert_eq!(d.best, 0, "ties go to the lower class");
        assert_eq!(
            decide(&sure, f64::NAN, &rule).verdict,
            Err(Unknown::Conflict)
        );
    }

    #[test]
    fn from_scores_and_mismatch() {
        let m = Mass::from_scores(&[2.0, -1.0, 2.0]).unwrap();
        assert!(close(m.get(A), 0.5) && close(m.get(C), 0.5) && m.get(B) == 0.0);
        assert_eq!(
            Mass::from_scores(&[0.0, 0.0]).unwrap(),
            Mass::vacuous(2).unwrap()
        );
        assert_eq!(Mass::from_scores(&[f64::INFINITY]), Err(DstError::BadMass));
        let two = Mass::vacuous(2).unwrap();
        assert_eq!(dempster(&m, &two), Err(DstError::FrameMismatch));
        assert_eq!(dempster_n(&[]), Err(DstError::NoSources));
        assert_eq!(weighted_average(&[m], Some(&[])), Err(DstError::NoWeight));
        assert_eq!(
            weighted_average(&[m], Some(&[-1.0])),
            Err(DstError::BadWeight)
        );
    }

    #[test]
    fn two_class_obstacle_frame() {
        // The detector's frame {effective obstacle, not an obstacle}: front view says
        // obstacle 0.7 / Θ 0.3, top view says obstacle 0.6 / not 0.2 / Θ 0.2.
        // Products: o·o .42, o·not .14 (∅), o·Θ .14, Θ·o .18, Θ·not .06, Θ·Θ .06.
        // K = .14; obstacle = .74/.86, not = .06/.86, Θ = .06/.86.
        let front = Mass::from_focal(2, &[(0b01, 0.7), (0b11, 0.3)]).unwrap();
        let top = Mass::from_focal(2, &[(0b01, 0.6), (0b10, 0.2), (0b11, 0.2)]).unwrap();
        let (m, k) = dempster(&front, &top).unwrap();
        assert!(close(k, 0.14));
        assert!(close(m.get(0b01), 0.74 / 0.86));
        assert!(close(m.get(0b10), 0.06 / 0.86));
        assert!(close(m.bel(0b01), 0.74 / 0.86));
        assert!(close(m.pl(0b01), 0.80 / 0.86));
        assert_eq!(decide(&m, k, &DecisionRule::default()).verdict, Ok(0));
    }

    #[test]
    fn eight_class_frame_no_panic() {
        let mut f = [(0u8, 0.0); 255];
        for (i, e) in f.iter_mut().enumerate() {
            *e = ((i + 1) as Set, 1.0 / 255.0);
        }
        let m = Mass::from_focal(8, &f).unwrap();
        let (c, k) = dempster(&m, &m).unwrap();
        assert!(k > 0.0 && k < 1.0);
        let s: f64 = c.focal().map(|(_, v)| v).sum();
        assert!((s - 1.0).abs() < 1e-12);
        assert!((c.pignistic().iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert_eq!(Mass::BYTES, 2056);
    }
}
