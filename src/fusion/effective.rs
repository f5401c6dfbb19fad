//! Effective-obstacle evidence: the main (front) view and the top view of a candidate each
//! give a mass function over {effective obstacle, not an obstacle}, combined with Dempster's
//! rule (paper 000 §3.1, Fig. 4).
//!
//! The frame has two classes: [`EFFECTIVE`] (class 0) and [`NOT_OBSTACLE`] (class 1). Each view
//! turns its measurements into a membership `μ ∈ [0, 1]` of "looks like a road user" with
//! trapezoids and commits `m(E) = c_E·μ`, `m(N) = c_N·(1 − μ)`, the rest to Θ (the ignorance a
//! single view keeps). The commitments are asymmetric: a view that *refutes* (too long for a
//! vehicle, too low, floating above the ground) is surer than a view that merely finds the
//! size plausible, so one clear refutation outweighs one plausible view.
//!
//! - **Top view** (footprint): width and length of the oriented box against three size
//!   templates of road users — person or bicycle (≤ 1.2 m wide, ≤ 2.2 m long), vehicle
//!   (≤ 7 m long; any width down to a broadside view, which shows a thin line) and large
//!   vehicle (bus, truck: 2–3 m wide, 6–14 m long); `μ` is the best template's
//!   `min(μ_width, μ_length)`. Walls, hedges and building fronts are longer than a vehicle
//!   and thinner than a bus; debris and noise specks are smaller than a person.
//! - **Front view** (height profile seen from the vehicle): height above the ground 0.5–3 m
//!   and contact with the ground (an overhanging branch or a sign board floats).
//!
//! The candidate is kept when the pignistic probability of [`EFFECTIVE`] reaches
//! [`EffectiveConfig::keep_betp`]; its [Bel, Pl] interval is reported with it.

use super::dst::{dempster, singleton, theta, DstError, Mass};
use crate::perception::features::BoxModel;

/// Class index of "effective obstacle" in the two-class frame.
pub const EFFECTIVE: u8 = 0;
/// Class index of "not an obstacle" in the two-class frame.
pub const NOT_OBSTACLE: u8 = 1;

/// A trapezoid membership: 0 below `a`, rising to 1 at `b`, 1 up to `c`, 0 again at `d`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trapezoid {
    /// Start of the rise.
    pub a: f32,
    /// End of the rise.
    pub b: f32,
    /// Start of the fall.
    pub c: f32,
    /// End of the fall.
    pub d: f32,
}

impl Trapezoid {
    /// Membership of `v` (0 for NaN).
    pub fn eval(&self, v: f32) -> f32 {
        if !(v > self.a && v < self.d) {
            return 0.0;
        }
        if v < self.b {
            (v - self.a) / (self.b - self.a)
        } else if v <= self.c {
            1.0
        } else {
            (self.d - v) / (self.d - self.c)
        }
    }
}

/// A footprint size template: (width, length) memberships.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// Width membership (m).
    pub width: Trapezoid,
    /// Length membership (m).
    pub length: Trapezoid,
}

/// How much of a view's mass goes to E (scaled by `μ`) and to N (scaled by `1 − μ`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Commitment {
    /// Mass on E at `μ = 1`.
    pub effective: f64,
    /// Mass on N at `μ = 0`.
    pub not: f64,
}

/// Parameters of the two views' evidence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EffectiveConfig {
    /// Footprint templates of road users (person/bicycle, vehicle, large vehicle).
    pub footprints: [Footprint; 3],
    /// Height of a road user above the ground (m).
    pub height: Trapezoid,
    /// Gap between the ground and the lowest point beyond which the candidate floats (m):
    /// full contact up to `.0`, none from `.1`.
    pub ground_gap: (f32, f32),
    /// Top view's commitment (to E when plausible, to N when refuted).
    pub top: Commitment,
    /// Front view's commitment.
    pub front: Commitment,
    /// Keep a candidate when BetP(effective) reaches this.
    pub keep_betp: f64,
}

impl Default for EffectiveConfig {
    fn default() -> Self {
        Self {
            footprints: [
                Footprint {
                    width: Trapezoid {
                        a: 0.05,
                        b: 0.2,
                        c: 1.2,
                        d: 1.6,
                    },
                    length: Trapezoid {
                        a: 0.05,
                        b: 0.2,
                        c: 2.2,
                        d: 3.0,
                    },
                },
                Footprint {
                    width: Trapezoid {
                        a: 0.05,
                        b: 0.2,
                        c: 3.0,
                        d: 4.0,
                    },
                    length: Trapezoid {
                        a: 1.0,
                        b: 1.5,
                        c: 7.0,
                        d: 10.0,
                    },
                },
                Footprint {
                    width: Trapezoid {
                        a: 1.5,
                        b: 2.0,
                        c: 3.0,
                        d: 4.0,
                    },
                    length: Trapezoid {
                        a: 5.0,
                        b: 6.0,
                        c: 14.0,
                        d: 19.0,
                    },
                },
            ],
            height: Trapezoid {
                a: 0.25,
                b: 0.5,
                c: 3.0,
                d: 4.5,
            },
            ground_gap: (1.2, 2.2),
            top: Commitment {
                effective: 0.7,
                not: 0.9,
            },
            front: Commitment {
                effective: 0.7,
                not: 0.95,
            },
            keep_betp: 0.5,
        }
    }
}

/// Front-view measurements of a candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrontView {
    /// Height from the ground (or lowest point) to the top (m).
    pub height: f32,
    /// Lowest point above the ground (m); 0 when the ground is unknown.
    pub ground_gap: f32,
}

/// The fused verdict on one candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// Belief that the candidate is an effective obstacle.
    pub bel: f64,
    /// Plausibility that it is.
    pub pl: f64,
    /// Conflict K between the two views.
    pub conflict: f64,
    /// True when BetP(effective) ≥ `keep_betp`.
    pub keep: bool,
}

fn view_mass(mu: f32, c: Commitment) -> Result<Mass, DstError> {
    // NaN measurements give μ = NaN: no support for E, full refutation.
    let mu = if mu.is_nan() {
        0.0
    } else {
        (mu as f64).clamp(0.0, 1.0)
    };
    let e = c.effective.clamp(0.0, 1.0) * mu;
    let n = c.not.clamp(0.0, 1.0) * (1.0 - mu);
    // e + n ≤ max(c_E, c_N) ≤ 1, so Θ keeps a non-negative rest.
    Mass::from_focal(
        2,
        &[
            (singleton(EFFECTIVE), e),
            (singleton(NOT_OBSTACLE), n),
            (theta(2), (1.0 - e - n).max(0.0)),
        ],
    )
}

/// Top-view mass function of a candidate from its box.
///
/// # Errors
/// [`DstError`] only if the commitments make an invalid mass (they are clamped to 0–1, so
/// this cannot happen).
pub fn top_view(b: &BoxModel, cfg: &EffectiveConfig) -> Result<Mass, DstError> {
    let mu = cfg
        .footprints
        .iter()
        .map(|f| f.width.eval(b.width).min(f.length.eval(b.length)))
        .fold(0.0f32, f32::max);
    view_mass(mu, cfg.top)
}

/// Front-view mass function of a candidate.
///
/// # Errors
/// As [`top_view`].
pub fn front_view(v: &FrontView, cfg: &EffectiveConfig) -> Result<Mass, DstError> {
    let (lo, hi) = cfg.ground_gap;
    let contact = ((hi - v.ground_gap) / (hi - lo)).clamp(0.0, 1.0);
    let contact = if contact.is_nan() { 0.0 } else { contact };
    view_mass(cfg.height.eval(v.height).min(contact), cfg.front)
}

/// Fuse the two views with Dempster's rule and decide.
///
/// Total conflict (one view certain of E, the other certain of N) cannot arise with
/// commitments below 1; should it arise, the candidate is kept with the vacuous interval
/// [0, 1] — a safety system does not drop an obstacle because its evidence disagrees.
pub fn fuse(b: &BoxModel, front: &FrontView, cfg: &EffectiveConfig) -> Verdict {
    let masses = top_view(b, cfg).and_then(|t| front_view(front, cfg).map(|f| (t, f)));
    match masses.and_then(|(t, f)| dempster(&t, &f)) {
        Ok((m, k)) => {
            let e = singleton(EFFECTIVE);
            Verdict {
                bel: m.bel(e),
                pl: m.pl(e),
                conflict: k,
                keep: m.betp(EFFECTIVE) >= cfg.keep_betp,
            }
        }
        Err(_) => Verdict {
            bel: 0.0,
            pl: 1.0,
            conflict: 1.0,
            keep: true,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxm(length: f32, width: f32, height: f32) -> BoxModel {
        BoxModel {
            x: 10.0,
            y: 0.0,
            z: 0.0,
            length,
            width,
            height,
            yaw: 0.0,
        }
    }

    #[test]
    fn trapezoid_shape() {
        let t = Trapezoid {
            a: 0.0,
            b: 1.0,
            c: 2.0,
            d: 4.0,
        };
        assert_eq!(t.eval(-1.0), 0.0);
        assert_eq!(t.eval(0.5), 0.5);
        assert_eq!(t.eval(1.5), 1.0);
        assert_eq!(t.eval(3.0), 0.5);
        assert_eq!(t.eval(4.0), 0.0);
        assert_eq!(t.eval(f32::NAN), 0.0);
    }

    #[test]
    fn road_users_are_kept_walls_and_specks_are_not() {
        let cfg = EffectiveConfig::default();
        let standing = FrontView {
            height: 1.6,
            ground_gap: 0.1,
        };
        let car = fuse(&boxm(4.2, 1.8, 1.5), &standing, &cfg);
        assert!(car.keep && car.bel > 0.85 && car.pl > 0.99, "{car:?}");
        let ped = fuse(&boxm(0.6, 0.5, 1.7), &standing, &cfg);
        assert!(ped.keep, "{ped:?}");
        let wall = fuse(&boxm(25.0, 0.4, 2.5), &standing, &cfg);
        assert!(!wall.keep, "{wall:?}");
        let short_wall = fuse(&boxm(14.0, 0.25, 2.0), &standing, &cfg);
        assert!(!short_wall.keep, "{short_wall:?}");
        let bus = fuse(&boxm(12.0, 2.5, 3.0), &standing, &cfg);
        assert!(bus.keep, "{bus:?}");
        let broadside_car = fuse(&boxm(4.4, 0.25, 1.5), &standing, &cfg);
        assert!(broadside_car.keep, "{broadside_car:?}");
        let kerb = fuse(
            &boxm(3.0, 0.3, 0.15),
            &FrontView {
                height: 0.15,
                ..standing
            },
            &cfg,
        );
        assert!(!kerb.keep, "{kerb:?}");
        let branch = fuse(
            &boxm(1.5, 1.0, 0.8),
            &FrontView {
                ground_gap: 2.0,
                ..standing
            },
            &cfg,
        );
        assert!(!branch.keep, "{branch:?}");
        for v in [car, ped, wall, kerb, branch] {
            assert!(v.bel <= v.pl && (0.0..=1.0).contains(&v.bel) && v.pl <= 1.0 + 1e-12);
            assert!((0.0..1.0).contains(&v.conflict));
        }
    }

    #[test]
    fn conflicting_views_widen_the_interval() {
        let cfg = EffectiveConfig::default();
        // The footprint says road user, the front view says floating: the views conflict.
        let v = fuse(
            &boxm(0.6, 0.5, 1.7),
            &FrontView {
                height: 1.7,
                ground_gap: 3.0,
            },
            &cfg,
        );
        assert!(v.conflict > 0.5, "{v:?}");
        let nan = fuse(
            &boxm(f32::NAN, 0.5, 1.7),
            &FrontView {
                height: f32::NAN,
                ground_gap: 0.0,
            },
            &cfg,
        );
        assert!(!nan.keep && nan.bel == 0.0, "{nan:?}");
    }
}
