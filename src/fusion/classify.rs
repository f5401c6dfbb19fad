//! The class decision of one obstacle: the int8 network's output, the feature evidence of
//! paper 001 and the camera's evidence fused by Dempster's rule, with the [Bel, Pl] interval
//! and an *unknown* answer when the evidence is too weak or too conflicting.
//!
//! Sources, all over the profile's frame (5 classes):
//! 1. the network ([`crate::nn::QuantNet`]): soft-max of its logits as a Bayesian mass
//!    function, each class's mass discounted by that class's measured reliability on data
//!    sets the network was not trained on ([`crate::nn::QuantNet::class_reliability`], stored
//!    in its blob); its overall reliability weighs it against the feature evidence;
//! 2. the covariance shape (linear / planar / scattered, [`bpa::shape_correlation`]) and
//! 3. the laser penetration rate (fuzzy interpolation, [`bpa::FuzzyFeature`]), both turned
//!    into masses together by paper 001's equations 1–3 ([`bpa::assign`]);
//! 4. the camera, when the camera path provides a mass function.
//!
//! A missing source is the vacuous mass function, so the decision degrades instead of
//! failing. When Dempster's conflict `K` exceeds [`ClassifierConfig::high_conflict`], the
//! sources are combined by Murphy's weighted average instead (weights from the Jousselme
//! distance, paper 001's "weight coefficient under high conflict"); the reported conflict is
//! always Dempster's `K` of the raw sources (1 when they conflict totally).
//!
//! No allocation, no panic: [`Classifier::classify`] always returns a [`Classification`].
//!
//! The shape affinities and penetration prototypes of [`ClassifierConfig::for_profile`] are
//! engineering defaults (the papers give no numbers), documented per class below.

use super::bpa::{self, BpaError, FuzzyFeature, ShapeAffinity, SourceEvidence};
use super::dst::{self, Decision, DecisionRule, DstError, Mass, MAX_CLASSES};
use crate::nn::blob::{self, BlobError};
use crate::nn::{mass_by_class, NetOutput, Profile, QuantNet, MAX_OUTPUTS};
use crate::perception::features::FeatureVector;

/// How the fused mass function was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Combination {
    /// Dempster's rule over all sources.
    Dempster,
    /// Murphy's weighted average (the conflict was high).
    Murphy,
}

/// Tunable parts of the decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassifierConfig {
    /// Per class affinity to (linear, planar, scattered) point distributions.
    pub shape_affinity: ShapeAffinity,
    /// Penetration-rate universe and prototypes per class.
    pub penetration: FuzzyFeature,
    /// Weight coefficient λ of the shape evidence in equation 1.
    pub shape_weight: f64,
    /// Weight coefficient λ of the penetration evidence in equation 1.
    pub penetration_weight: f64,
    /// Above this Dempster conflict, Murphy's rule is used.
    pub high_conflict: f64,
    /// The decision thresholds.
    pub rule: DecisionRule,
}

impl ClassifierConfig {
    /// Defaults per profile.
    ///
    /// Urban (car, pedestrian, cyclist, other vehicle, other): pedestrians and cyclists are
    /// linear (tall and thin), cars and other vehicles planar boxes, other (vegetation, poles,
    /// clutter) mixed; vehicles and pedestrians stop the beam (penetration 0–0.2), cyclists let
    /// some through (0.2–0.4), vegetation much (0.4–1).
    ///
    /// Off-road (rock, trunk, shrub, water, other), after paper 001 §3: rock planar
    /// (λ0 ≈ λ1 ≥ λ2), trunk linear (λ0 ≥ λ1 ≈ λ2), shrub scattered (λ0 ≈ λ1 ≈ λ2); rock and
    /// trunk stop the beam, shrub lets 40–80 % through, water returns almost nothing (1).
    ///
    /// # Errors
    /// Never for the built-in tables (a unit test builds both); the `Result` keeps an edited
    /// table from panicking.
    pub fn for_profile(profile: Profile) -> Result<Self, BpaError> {
        let mut a = [[0.0; 3]; MAX_CLASSES];
        let u = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0];
        let normal: [u32; 5] = match profile {
            Profile::Urban => {
                a[0] = [0.4, 0.6, 0.1];
                a[1] = [0.8, 0.1, 0.2];
                a[2] = [0.6, 0.4, 0.1];
                a[3] = [0.3, 0.7, 0.1];
                a[4] = [0.3, 0.3, 0.5];
                [0b000011, 0b000011, 0b000110, 0b000001, 0b111100]
            }
            Profile::OffRoad => {
                a[0] = [0.1, 0.8, 0.3];
                a[1] = [0.9, 0.1, 0.1];
                a[2] = [0.1, 0.3, 0.9];
                a[3] = [0.0, 0.5, 0.0];
                a[4] = [0.3, 0.3, 0.3];
                [0b000001, 0b000011, 0b011100, 0b100000, 0b000111]
            }
        };
        let penetration = FuzzyFeature::new(&u, &normal, 0.2)?;
        Ok(ClassifierConfig {
            shape_affinity: a,
            penetration,
            shape_weight: 0.6,
            penetration_weight: 0.5,
            high_conflict: 0.7,
            // Urban: the best class is named whatever its BetP and its margin over the
            // second (conflict and ignorance still give unknown). Measured on the left-out
            // data sets (seeds 2026 / 7 / 11, README *Naming the best class…*): road users
            // 87.8 → 89.2 %, every left-out set equal or better on every seed; the 0.4 /
            // 0.05 thresholds mostly turned far sparse pedestrians into unknown. Off-road
            // keeps them: its classes are not measured across sensors.
            rule: match profile {
                Profile::Urban => DecisionRule {
                    min_betp: 0.0,
                    min_margin: 0.0,
                    ..DecisionRule::default()
                },
                Profile::OffRoad => DecisionRule::default(),
            },
        })
    }
}

/// Evidence besides the feature vector; `None` means the source is missing (vacuous).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Evidence {
    /// Laser penetration rate 0–1 ([`bpa::penetration_rate`]).
    pub penetration: Option<f64>,
    /// The camera's mass function over the profile's frame.
    pub camera: Option<Mass>,
}

/// One obstacle's class decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Classification {
    /// The decision: class or unknown, with Bel, Pl and BetP of the best class.
    pub decision: Decision,
    /// The fused mass function.
    pub fused: Mass,
    /// Dempster's conflict `K` of the raw sources.
    pub conflict: f64,
    /// How `fused` was combined.
    pub combination: Combination,
    /// The network's own answer.
    pub net: NetOutput,
    /// Sources replaced by the vacuous mass because they were invalid (e.g. a camera mass
    /// over another frame, a NaN penetration rate).
    pub dropped: u8,
}

/// The classifier of one profile: the parsed network and the evidence configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Classifier {
    /// The int8 network.
    pub net: QuantNet,
    /// The evidence configuration.
    pub config: ClassifierConfig,
    /// The vacuous mass over the network's frame (stand-in for missing sources).
    vacuous: Mass,
}

/// Why a classifier could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClassifierError {
    /// The network blob was refused.
    Blob(BlobError),
    /// The evidence configuration is invalid.
    Bpa(BpaError),
    /// The network's frame is not a valid frame of discernment.
    Frame(DstError),
}

impl core::fmt::Display for ClassifierError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ClassifierError::Blob(e) => write!(f, "network refused: {e}"),
            ClassifierError::Bpa(e) => write!(f, "evidence configuration invalid: {e}"),
            ClassifierError::Frame(e) => write!(f, "network classes are not a valid frame: {e}"),
        }
    }
}

impl core::error::Error for ClassifierError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            ClassifierError::Blob(e) => Some(e),
            ClassifierError::Bpa(e) => Some(e),
            ClassifierError::Frame(e) => Some(e),
        }
    }
}

/// Number of fused sources (network, shape, penetration, camera).
pub const SOURCES: usize = 4;

impl Classifier {
    /// Size in bytes (memory-map figure, region `nn`).
    pub const BYTES: usize = core::mem::size_of::<Classifier>();

    /// The classifier of a profile with its embedded network and default configuration.
    ///
    /// # Errors
    /// The embedded blob does not parse or the configuration is invalid (a build problem,
    /// caught by the unit tests).
    pub fn new(profile: Profile) -> Result<Self, ClassifierError> {
        let net = blob::parse(profile.embedded_blob()).map_err(ClassifierError::Blob)?;
        let config = ClassifierConfig::for_profile(profile).map_err(ClassifierError::Bpa)?;
        Self::with(net, config)
    }

    /// A classifier from a parsed network and a configuration.
    ///
    /// # Errors
    /// [`ClassifierError::Frame`] when the network's output count is not a valid frame.
    pub fn with(net: QuantNet, config: ClassifierConfig) -> Result<Self, ClassifierError> {
        let vacuous = Mass::vacuous(net.n_out() as u8).map_err(ClassifierError::Frame)?;
        Ok(Classifier {
            net,
            config,
            vacuous,
        })
    }

    /// Classes in output order.
    pub fn classes(&self) -> &'static [&'static str] {
        self.net.profile.classes()
    }

    /// Classify one obstacle.
    pub fn classify(&self, f: &FeatureVector, ev: &Evidence) -> Classification {
        let net = self.net.infer(f);
        self.decide(f, net, &net.probabilities(), ev)
    }

    /// Classify one obstacle by a seed ensemble: this classifier's network and `members`
    /// (networks of the same profile and inputs trained with other seeds, each calibrated
    /// by its own temperature). The network source is the mean of the members' soft-max
    /// probabilities, discounted by this network's reliabilities (set to the ensemble's);
    /// [`Classification::net`] is this network's own answer. Without members it is
    /// [`Classifier::classify`]. Cost: one inference per member.
    pub fn classify_ensemble(
        &self,
        members: &[QuantNet],
        f: &FeatureVector,
        ev: &Evidence,
    ) -> Classification {
        let net = self.net.infer(f);
        let mut probs = net.probabilities();
        if !members.is_empty() {
            for m in members {
                for (p, q) in probs.iter_mut().zip(m.infer(f).probabilities()) {
                    *p += q;
                }
            }
            let k = (members.len() + 1) as f64;
            probs.iter_mut().for_each(|p| *p /= k);
        }
        self.decide(f, net, &probs, ev)
    }

    /// The fused decision from the network's answer `net` and the soft-max probabilities
    /// `probs` the network source reads (its own, or an ensemble's mean).
    fn decide(
        &self,
        f: &FeatureVector,
        net: NetOutput,
        probs: &[f64; MAX_OUTPUTS],
        ev: &Evidence,
    ) -> Classification {
        let n = self.net.n_out() as u8;
        let vac = self.vacuous;
        let mut dropped = 0u8;
        let reliability = (self.net.reliability as f64).clamp(0.0, 1.0);
        let m_net = mass_by_class(probs, net.n, &self.net.class_reliability).unwrap_or_else(|_| {
            dropped += 1;
            vac
        });
        // Feature evidence by equations 1–3. The network's probabilities take part as a
        // source (weight = its reliability) so that R_i weighs each feature against the
        // network; its own mass stays the discounted soft-max. A missing feature is left out
        // of the assignment (a lone source would get R = 1 and no ignorance at all) and is
        // vacuous.
        let mut p_net = [0.0; MAX_CLASSES];
        p_net[..probs.len().min(MAX_CLASSES)]
            .copy_from_slice(&probs[..probs.len().min(MAX_CLASSES)]);
        let p_shape = bpa::shape_correlation(f.eigenvalues, &self.config.shape_affinity, n);
        let p_pen = match ev.penetration {
            Some(r) if r.is_finite() => {
                Some(self.config.penetration.correlation(r.clamp(0.0, 1.0)))
            }
            Some(_) => {
                dropped += 1;
                None
            }
            None => None,
        };
        let mut evidence = [SourceEvidence {
            p: p_net,
            weight: reliability,
        }; 3];
        evidence[1] = SourceEvidence {
            p: p_shape,
            weight: self.config.shape_weight,
        };
        let mut count = 2;
        if let Some(p) = p_pen {
            evidence[2] = SourceEvidence {
                p,
                weight: self.config.penetration_weight,
            };
            count = 3;
        }
        let mut assigned = [vac; 3];
        let mut feat = [vac; 2];
        if bpa::assign(n, &evidence[..count], &mut assigned).is_ok() {
            feat[0] = assigned[1];
            if count == 3 {
                feat[1] = assigned[2];
            }
        } else {
            dropped += 1;
        }
        let m_cam = match ev.camera {
            Some(c) if c.n() == n => c,
            Some(_) => {
                dropped += 1;
                vac
            }
            None => vac,
        };
        let sources = [m_net, feat[0], feat[1], m_cam];
        let (fused, conflict, combination) = match dst::dempster_n(&sources) {
            Ok((m, k)) if k <= self.config.high_conflict => (m, k, Combination::Dempster),
            other => {
                let k = match other {
                    Ok((_, k)) => k,
                    Err(_) => 1.0,
                };
                let mut w = [0.0; SOURCES];
                let m = match dst::credibility_weights(&sources, &mut w) {
                    Ok(()) => dst::murphy(&sources, Some(&w)),
                    Err(_) => dst::murphy(&sources, None),
                };
                match m {
                    Ok((m, _)) => (m, k, Combination::Murphy),
                    Err(_) => (m_net, k, Combination::Murphy),
                }
            }
        };
        if dropped > 0 {
            log::debug!(
                "classify: {dropped} evidence sources invalid, replaced by the vacuous mass"
            );
        }
        if combination == Combination::Murphy {
            log::debug!("classify: conflict K = {conflict:.3} above the Dempster limit, Murphy averaging used");
        }
        let decision = dst::decide(&fused, conflict, &self.config.rule);
        Classification {
            decision,
            fused,
            conflict,
            combination,
            net,
            dropped,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Features the detector measured on a real KITTI car 13.4 m away.
    fn car() -> FeatureVector {
        FeatureVector {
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
        }
    }

    #[test]
    fn fits_the_nn_region() {
        // Two classifiers (urban and off-road) live in the `nn` region of memory.toml.
        let used = 2 * Classifier::BYTES;
        assert!(
            used <= crate::config::budget::NN_BUDGET_BYTES,
            "{used} bytes"
        );
    }

    #[test]
    fn an_ensemble_of_one_or_of_copies_decides_as_its_network() {
        let c = Classifier::new(Profile::Urban).unwrap();
        let f = car();
        let alone = c.classify(&f, &Evidence::default());
        assert_eq!(c.classify_ensemble(&[], &f, &Evidence::default()), alone);
        let copies = c.classify_ensemble(&[c.net, c.net], &f, &Evidence::default());
        assert_eq!(copies.decision, alone.decision);
        // A member whose car and other outputs are swapped calls the car *other*: the
        // mean of the two probabilities lowers the car's belief (or changes the class).
        let mut swapped = c.net;
        swapped.l3.w.swap(0, 4);
        swapped.l3.bias.swap(0, 4);
        swapped.l3.mult.swap(0, 4);
        swapped.l3.shift.swap(0, 4);
        assert_eq!(swapped.infer(&f).class, 4);
        let mixed = c.classify_ensemble(&[swapped], &f, &Evidence::default());
        assert_eq!(alone.decision.best, 0);
        assert!(
            mixed.decision.best != 0 || mixed.decision.bel < alone.decision.bel,
            "{mixed:?} vs {alone:?}"
        );
    }

    #[test]
    fn car_is_classified_with_an_interval() {
        let c = Classifier::new(Profile::Urban).unwrap();
        let r = c.classify(&car(), &Evidence::default());
        assert_eq!(r.net.class, 0);
        assert_eq!(r.decision.best, 0);
        assert!(r.decision.bel <= r.decision.betp && r.decision.betp <= r.decision.pl);
        assert!(r.conflict >= 0.0 && r.conflict < 1.0);
        assert_eq!(r.dropped, 0);
        let total: f64 = r.fused.focal().map(|(_, v)| v).sum();
        assert!((total - 1.0).abs() < 1e-9);
    }

    #[test]
    fn a_contradicting_camera_raises_conflict_and_can_make_it_unknown() {
        let c = Classifier::new(Profile::Urban).unwrap();
        let base = c.classify(&car(), &Evidence::default());
        let cam = Mass::from_focal(5, &[(dst::singleton(1), 0.95), (dst::theta(5), 0.05)]).unwrap();
        let r = c.classify(
            &car(),
            &Evidence {
                penetration: Some(0.0),
                camera: Some(cam),
            },
        );
        assert!(
            r.conflict > base.conflict,
            "{} vs {}",
            r.conflict,
            base.conflict
        );
        assert!(r.decision.bel < base.decision.bel || r.decision.best != 0);
        // A camera certain of a class the network all but rules out: K ≈ 1 − Pl(cyclist) of
        // the rest (≈ 0.8 with the temperature-calibrated network, ≈ 0.95 before it), above
        // the Dempster limit, so Murphy's rule is used and the decision reports the conflict
        // as unknown when it stays high, or keeps the class the other three sources agree on
        // (Murphy's credibility weights discount the lone dissenter) — never the camera's.
        let sure = Mass::categorical(5, dst::singleton(2)).unwrap();
        let r = c.classify(
            &car(),
            &Evidence {
                penetration: None,
                camera: Some(sure),
            },
        );
        let limit = ClassifierConfig::for_profile(Profile::Urban)
            .unwrap()
            .high_conflict;
        assert!(
            r.conflict > limit,
            "conflict {} vs limit {limit}",
            r.conflict
        );
        assert_eq!(r.combination, Combination::Murphy);
        assert!(
            matches!(r.decision.verdict, Ok(0) | Err(dst::Unknown::Conflict)),
            "verdict {:?}",
            r.decision.verdict
        );
        assert_ne!(r.decision.best, 2, "the lone categorical camera took over");
    }

    #[test]
    fn bad_evidence_is_dropped_not_fatal() {
        let c = Classifier::new(Profile::OffRoad).unwrap();
        let wrong_frame = Mass::vacuous(3).unwrap();
        let r = c.classify(
            &car(),
            &Evidence {
                penetration: Some(f64::NAN),
                camera: Some(wrong_frame),
            },
        );
        assert_eq!(r.dropped, 2);
        let mut f = car();
        f.eigenvalues = [f32::NAN; 3];
        f.area = f32::INFINITY;
        let r = c.classify(&f, &Evidence::default());
        assert!((r.decision.best as usize) < 5);
    }

    #[test]
    fn shrub_evidence_points_to_shrub_offroad() {
        // Scattered cloud that lets 60 % of the beams through.
        let c = Classifier::new(Profile::OffRoad).unwrap();
        let mut f = car();
        f.eigenvalues = [0.5, 0.45, 0.4];
        let r = c.classify(
            &f,
            &Evidence {
                penetration: Some(0.6),
                camera: None,
            },
        );
        let p_shrub = r.fused.betp(2);
        let no_feat = c
            .net
            .infer(&f)
            .mass_by_class(&c.net.class_reliability)
            .unwrap()
            .betp(2);
        assert!(
            p_shrub > no_feat,
            "feature evidence must raise shrub: {p_shrub} vs {no_feat}"
        );
    }
}
