//! Paper 001's probability test and first-order Markov chain over the patch lattice
//! (forward–backward along rows and columns), alone or smoothing the lower envelope.

use super::{finite_or, fmax, fmin, GroundConfig, GroundPatch, Lattice, LINE_MAX};
use crate::perception::grid::GridGeometry;

/// Smoothing of the lower-envelope labels with paper 001's first-order Markov chain:
/// P(obstacle) = Φ((low − opened − dh)/σ) per occupied patch (at most 0.4 where accepted, at
/// least 0.6 where a window rejected it), 0.5 where empty, then forward–backward along rows
/// and columns; an accepted patch whose posterior exceeds 0.5 is rejected.
pub(super) fn markov_smooth(p: &mut [GroundPatch], lat: Lattice, dh: f32, cfg: &GroundConfig) {
    let sigma = finite_or(cfg.sigma0_m, 0.03).max(1e-3) * 2.0;
    for q in p.iter_mut() {
        q.s = if q.n == 0 {
            0.5
        } else {
            let e = if q.s.is_finite() { q.low - q.s } else { 0.0 };
            let pr = phi_fast((e - dh) / sigma).clamp(1e-4, 1.0 - 1e-4);
            if q.ground {
                pr.min(0.4)
            } else {
                pr.max(0.6)
            }
        };
    }
    let stay = finite_or(cfg.markov_stay, 0.8).clamp(0.5, 0.999);
    smooth_rows_cols(p, lat, stay);
    // One way only: the opening's rejection is geometric fact (a point stands out of the
    // lower envelope); the chain may only take back a marginal acceptance. (Letting it also
    // accept rejected patches smoothed a 0.8 m wide box face away in the slope test.)
    for q in p.iter_mut() {
        q.ground = q.ground && q.s <= 0.5;
    }
}

/// Forward–backward over every row, then every column, of the `s` field.
pub(super) fn smooth_rows_cols(p: &mut [GroundPatch], lat: Lattice, stay: f32) {
    let mut buf = [0.0f32; LINE_MAX];
    for row in 0..lat.nx {
        let l = &mut buf[..lat.ny];
        for (c, v) in l.iter_mut().enumerate() {
            *v = p[row * lat.ny + c].s;
        }
        forward_backward(l, stay);
        for (c, v) in l.iter().enumerate() {
            p[row * lat.ny + c].s = *v;
        }
    }
    for col in 0..lat.ny {
        let l = &mut buf[..lat.nx];
        for (r, v) in l.iter_mut().enumerate() {
            *v = p[r * lat.ny + col].s;
        }
        forward_backward(l, stay);
        for (r, v) in l.iter().enumerate() {
            p[r * lat.ny + col].s = *v;
        }
    }
}

/// Standard normal CDF, logistic approximation (|error| < 0.01; one `expf`, against `erfcf`'s
/// several): ample for a Markov chain's emission.
#[inline]
pub(super) fn phi_fast(x: f32) -> f32 {
    if x < -8.0 {
        return 0.0;
    }
    if x > 8.0 {
        return 1.0;
    }
    1.0 / (1.0 + libm::expf(-1.702 * x))
}

/// Standard normal CDF via the complementary error function.
pub(super) fn phi(x: f32) -> f32 {
    0.5 * libm::erfcf(-x * core::f32::consts::FRAC_1_SQRT_2)
}

/// Paper 001: probability test of each patch against its neighbourhood, then a first-order
/// Markov chain along rows and columns (forward–backward) to smooth the labels.
pub(super) fn probability_markov(
    p: &mut [GroundPatch],
    lat: Lattice,
    geom: &GridGeometry,
    pk: usize,
    cfg: &GroundConfig,
) {
    let delta = finite_or(cfg.barrier_m, 0.25);
    let s0 = finite_or(cfg.sigma0_m, 0.03).max(1e-3);
    let sk = finite_or(cfg.sigma_per_m, 0.002).max(0.0);
    // s = P(obstacle) per patch; empty patches are uninformative (0.5).
    for r in 0..lat.nx {
        for c in 0..lat.ny {
            let i = r * lat.ny + c;
            if p[i].n == 0 {
                p[i].s = 0.5;
                continue;
            }
            // Step over the lowest neighbour ("the target point within adjacent areas").
            let mut low = p[i].low;
            for dr in -1i32..=1 {
                for dc in -1i32..=1 {
                    let (rr, cc) = (r as i32 + dr, c as i32 + dc);
                    if rr >= 0 && cc >= 0 && (rr as usize) < lat.nx && (cc as usize) < lat.ny {
                        low = fmin(low, p[rr as usize * lat.ny + cc as usize].low);
                    }
                }
            }
            let (x, y) = geom.rc_center(
                (r * pk) as f32 + 0.5 * (pk as f32 - 1.0),
                (c * pk) as f32 + 0.5 * (pk as f32 - 1.0),
            );
            let range = libm::sqrtf(x * x + y * y);
            let sigma = core::f32::consts::SQRT_2 * (s0 + sk * range);
            // Δz: the larger of the patch's own height spread and its step over the lowest
            // neighbour (their sum would call a plain 12 % grade an obstacle at 0.8 m patches).
            let dz = fmax(p[i].top - p[i].low, p[i].low - low);
            p[i].s = phi((dz - delta) / sigma).clamp(1e-4, 1.0 - 1e-4);
        }
    }
    let stay = finite_or(cfg.markov_stay, 0.8).clamp(0.5, 0.999);
    let mut buf = [0.0f32; LINE_MAX];
    for row in 0..lat.nx {
        let l = &mut buf[..lat.ny];
        for (c, v) in l.iter_mut().enumerate() {
            *v = p[row * lat.ny + c].s;
        }
        forward_backward(l, stay);
        for (c, v) in l.iter().enumerate() {
            p[row * lat.ny + c].s = *v;
        }
    }
    for col in 0..lat.ny {
        let l = &mut buf[..lat.nx];
        for (r, v) in l.iter_mut().enumerate() {
            *v = p[r * lat.ny + col].s;
        }
        forward_backward(l, stay);
        for (r, v) in l.iter().enumerate() {
            p[r * lat.ny + col].s = *v;
        }
    }
    let thr = finite_or(cfg.prob_threshold, 0.5);
    for q in p.iter_mut() {
        q.ground = q.n > 0 && q.s <= thr;
        q.g = q.low;
    }
}

/// Posterior P(obstacle) of a two-state chain with emissions `e[t] = P(obstacle | data_t)`
/// (used as likelihood ratios) and stay probability `a`, written back into `e`.
pub(super) fn forward_backward(e: &mut [f32], a: f32) {
    let n = e.len();
    if n == 0 || n > LINE_MAX {
        return;
    }
    // alpha[t] = P(obstacle at t | e[..=t]) (normalised two-state forward message).
    let mut alpha = [0.0f32; LINE_MAX];
    let mut prev = 0.5f32;
    for t in 0..n {
        let pred = prev * a + (1.0 - prev) * (1.0 - a);
        let o = pred * e[t];
        let f = (1.0 - pred) * (1.0 - e[t]);
        prev = if o + f > 0.0 { o / (o + f) } else { 0.5 };
        alpha[t] = prev;
    }
    // beta message as P-form: b = P(e[t+1..] | obstacle) / (sum), normalised.
    let mut b = 0.5f32;
    for t in (0..n).rev() {
        let o = alpha[t] * b;
        let f = (1.0 - alpha[t]) * (1.0 - b);
        let post = if o + f > 0.0 { o / (o + f) } else { 0.5 };
        // Message to t − 1: include e[t] and the transition.
        let lo = e[t] * b;
        let lf = (1.0 - e[t]) * (1.0 - b);
        let (mo, mf) = (a * lo + (1.0 - a) * lf, (1.0 - a) * lo + a * lf);
        b = if mo + mf > 0.0 { mo / (mo + mf) } else { 0.5 };
        e[t] = post;
    }
}
