//! Adapter from the camera's per-obstacle features (`perception::camera::evidence`) to mass
//! functions over the off-road frame (rock 0, trunk 1, shrub 2, water 3, other 4), and the
//! water-obstacle rule of paper 001 §3.
//!
//! Each feature supports a *set* of classes with a mass that ramps linearly between two
//! breakpoints; the rest goes to Θ, so a feature never claims more than it knows:
//! - S/V ratio and value (Fig. 3(b)): low saturation for its value **and** a high value (a
//!   mirror of the sky is brighter than diffuse terrain; a grey rock is unsaturated too, but
//!   dark) → {water}; otherwise → {rock, trunk, shrub, other}.
//! - Grey-level contrast of the object's own pixels: smooth → {water, rock}; rough → {shrub}.
//! - Chain-code curvature (turn beyond the closed-outline minimum): ragged outline → {shrub};
//!   straight, near-parallel edges → {trunk}.
//!
//! Each feature's mass is discounted by its sample size `n` (pixels, pixel pairs, outline
//! steps): reliability `n / (n + n½)`, so a patch a few pixels across — where texture is
//! noise and every outline is pixel corners — says little, and a large patch says up to
//! `max_mass`. A missing feature is the vacuous mass function. No allocation, no panic.

use super::dst::{dempster, singleton, theta, DstError, Mass, Set};

/// Classes of the off-road frame, as `nn::Profile::OffRoad` numbers them.
pub const ROCK: u8 = 0;
/// Trunk.
pub const TRUNK: u8 = 1;
/// Shrub.
pub const SHRUB: u8 = 2;
/// Water.
pub const WATER: u8 = 3;
/// Other.
pub const OTHER: u8 = 4;
/// Size of the off-road frame.
pub const N: u8 = 5;

/// The camera's features of one obstacle; `None` where not measured.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CameraFeatures {
    /// Mean saturation / mean value of the obstacle's patch.
    pub sv_ratio: Option<f32>,
    /// Grey-level co-occurrence contrast (squared levels of 16).
    pub glcm_contrast: Option<f32>,
    /// Mean chain-code turn (45° units) of the outline beyond the closed-outline minimum
    /// (`evidence::Curvature::excess_turn`).
    pub excess_turn: Option<f32>,
    /// Share of outline steps along the dominant axis.
    pub parallel_share: Option<f32>,
    /// Mean HSV value (0–1) of the pixels the S/V ratio was measured on.
    pub value: Option<f32>,
    /// Pixels the S/V ratio and value were measured on.
    pub sv_pixels: u32,
    /// Neighbour pairs the contrast was measured on.
    pub texture_pairs: u32,
    /// Steps of the outline the curvature was measured on.
    pub outline_steps: u32,
}

/// Breakpoints of the ramps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraBpaConfig {
    /// S/V at or below which the water support is full, and at or above which it is zero.
    pub sv_water: [f32; 2],
    /// Value at or below which the water support is zero / at or above which it is full
    /// (multiplies the S/V ramp; without a value the S/V ramp alone).
    pub water_value: [f32; 2],
    /// Sample size at which a feature keeps half of `max_mass`: S/V pixels, contrast pairs,
    /// outline steps.
    pub half_reliability: [f32; 3],
    /// Largest mass any one feature gives (the rest stays on Θ). Default 0.8.
    pub max_mass: f32,
    /// Contrast at or below which "smooth" is full / at or above which it is zero.
    pub smooth: [f32; 2],
    /// Contrast at or below which "rough" is zero / at or above which it is full.
    pub rough: [f32; 2],
    /// Mean turn at or below which "irregular" is zero / at or above which it is full.
    pub irregular: [f32; 2],
    /// Parallel share at or below which "trunk-like" is zero / at or above which it is full.
    pub parallel: [f32; 2],
}

impl Default for CameraBpaConfig {
    fn default() -> Self {
        Self {
            // Fitted (`camera-eval --fit-seed 7 --fit-jitter 1`, a scene rendered in memory,
            // not a committed one), rounded; the other ramps stay a first reading.
            sv_water: [0.45, 0.5],
            water_value: [0.55, 0.61],
            half_reliability: [16.0, 32.0, 32.0],
            max_mass: 0.8,
            smooth: [0.5, 2.0],
            rough: [2.0, 6.0],
            irregular: [0.3, 0.6],
            parallel: [0.7, 0.85],
        }
    }
}

/// 1 at or past `full`, 0 at or before `zero`, linear between (either order).
fn ramp(x: f32, zero: f32, full: f32) -> f32 {
    if !x.is_finite() || zero == full {
        return 0.0;
    }
    ((x - zero) / (full - zero)).clamp(0.0, 1.0)
}

fn simple(support: &[(Set, f32)], max_mass: f32) -> Result<Mass, DstError> {
    // Split the supports (each already ≤ 1) so the total stays ≤ max_mass.
    let total: f32 = support.iter().map(|(_, m)| m.max(0.0)).sum();
    let cap = max_mass.clamp(0.0, 1.0);
    let scale = if total > 1.0 { cap / total } else { cap };
    let mut focal = [(0u8, 0.0f64); 3];
    let mut used = 0.0f64;
    for (f, (s, m)) in focal.iter_mut().zip(support) {
        let v = (m.max(0.0) * scale) as f64;
        *f = (*s, v);
        used += v;
    }
    let k = support.len().min(2);
    focal[k] = (theta(N), (1.0 - used).max(0.0));
    Mass::from_focal(N, &focal[..k + 1])
}

/// Reliability `n / (n + half)` of a feature measured on `n` samples (1 when `half` is not
/// positive).
fn reliability(n: u32, half: f32) -> f32 {
    if half.is_nan() || half <= 0.0 {
        return 1.0;
    }
    let n = n as f32;
    n / (n + half)
}

/// The S/V-ratio mass function (vacuous without the feature).
///
/// # Errors
/// Never in practice (the masses are built normalised); passes on [`DstError`].
pub fn sv_mass(f: &CameraFeatures, cfg: &CameraBpaConfig) -> Result<Mass, DstError> {
    let Some(r) = f.sv_ratio.filter(|v| v.is_finite()) else {
        return Mass::vacuous(N);
    };
    let bright = f
        .value
        .filter(|v| v.is_finite())
        .map_or(1.0, |v| ramp(v, cfg.water_value[0], cfg.water_value[1]));
    let water = ramp(r, cfg.sv_water[1], cfg.sv_water[0]) * bright;
    let not_water = theta(N) & !singleton(WATER);
    simple(
        &[(singleton(WATER), water), (not_water, 1.0 - water)],
        cfg.max_mass * reliability(f.sv_pixels, cfg.half_reliability[0]),
    )
}

/// The texture-contrast mass function.
///
/// # Errors
/// As [`sv_mass`].
pub fn contrast_mass(f: &CameraFeatures, cfg: &CameraBpaConfig) -> Result<Mass, DstError> {
    let Some(c) = f.glcm_contrast.filter(|v| v.is_finite()) else {
        return Mass::vacuous(N);
    };
    let smooth = ramp(c, cfg.smooth[1], cfg.smooth[0]);
    let rough = ramp(c, cfg.rough[0], cfg.rough[1]);
    simple(
        &[
            (singleton(WATER) | singleton(ROCK), smooth),
            (singleton(SHRUB), rough),
        ],
        cfg.max_mass * reliability(f.texture_pairs, cfg.half_reliability[1]),
    )
}

/// The outline (chain-code) mass function.
///
/// # Errors
/// As [`sv_mass`].
pub fn outline_mass(f: &CameraFeatures, cfg: &CameraBpaConfig) -> Result<Mass, DstError> {
    let finite = |v: Option<f32>| v.filter(|x| x.is_finite());
    let (Some(t), Some(p)) = (finite(f.excess_turn), finite(f.parallel_share)) else {
        return Mass::vacuous(N);
    };
    let irregular = ramp(t, cfg.irregular[0], cfg.irregular[1]);
    let parallel = ramp(p, cfg.parallel[0], cfg.parallel[1]) * (1.0 - irregular);
    simple(
        &[(singleton(SHRUB), irregular), (singleton(TRUNK), parallel)],
        cfg.max_mass * reliability(f.outline_steps, cfg.half_reliability[2]),
    )
}

/// The camera's mass function for one obstacle: the three feature masses combined by
/// Dempster's rule (for `fusion::classify::Evidence::camera`). All features missing gives
/// the vacuous mass function.
///
/// # Errors
/// [`DstError::TotalConflict`] when the features contradict each other completely (cannot
/// happen with `max_mass < 1`, since every feature keeps mass on Θ).
pub fn camera_mass(f: &CameraFeatures, cfg: &CameraBpaConfig) -> Result<Mass, DstError> {
    let (a, _) = dempster(&sv_mass(f, cfg)?, &contrast_mass(f, cfg)?)?;
    let (b, _) = dempster(&a, &outline_mass(f, cfg)?)?;
    Ok(b)
}

/// The camera's mass function for a patch of **ground where the laser got no return** (the
/// water rule's region): [`camera_mass`] without the value gate. The value gate separates the
/// sky's mirror from a grey rock, which is as unsaturated but dark; a rock (or anything
/// standing) returns the laser's beams, so it cannot be the alternative here — only dry
/// terrain is, and that is saturated. The gate would also reject near water: the Fresnel
/// reflectance falls from most of the light at grazing angles to about 15 % at the 15–20°
/// a vehicle camera looks down at a puddle a few metres ahead, so near water shows the dark
/// water body, as dark as the rock the gate excludes.
///
/// # Errors
/// As [`camera_mass`].
pub fn ground_water_mass(f: &CameraFeatures, cfg: &CameraBpaConfig) -> Result<Mass, DstError> {
    camera_mass(&CameraFeatures { value: None, ..*f }, cfg)
}

/// Paper 001's water rule: where the laser got no valid return (water absorbs or mirrors the
/// beam away) and the camera believes water, report a water obstacle. True when the share of
/// invalid laser returns over the region is at least `min_invalid` and `Bel({water}) ≥
/// min_belief`.
pub fn water_obstacle(
    invalid_share: f32,
    camera: &Mass,
    min_invalid: f32,
    min_belief: f64,
) -> bool {
    invalid_share.is_finite()
        && invalid_share >= min_invalid
        && camera.n() == N
        && camera.bel(singleton(WATER)) >= min_belief
}

#[cfg(test)]
mod tests {
    use super::*;

    /// No feature, but the sample sizes of a patch of about 20 x 20 pixels.
    const MEASURED: CameraFeatures = CameraFeatures {
        sv_ratio: None,
        glcm_contrast: None,
        excess_turn: None,
        parallel_share: None,
        value: None,
        sv_pixels: 400,
        texture_pairs: 760,
        outline_steps: 200,
    };

    #[test]
    fn water_features_give_water_belief_and_a_water_obstacle() {
        let cfg = CameraBpaConfig::default();
        let water = CameraFeatures {
            sv_ratio: Some(0.2),
            value: Some(0.85),
            glcm_contrast: Some(0.3),
            ..MEASURED
        };
        let m = camera_mass(&water, &cfg).unwrap();
        assert!(m.bel(singleton(WATER)) > 0.7, "{m:?}");
        assert!(water_obstacle(0.8, &m, 0.5, 0.5));
        assert!(
            !water_obstacle(0.1, &m, 0.5, 0.5),
            "the laser saw a surface: no water obstacle"
        );
        // Saturated terrain: no water.
        let soil = CameraFeatures {
            sv_ratio: Some(1.2),
            ..MEASURED
        };
        let m = camera_mass(&soil, &cfg).unwrap();
        assert!(m.pl(singleton(WATER)) < 0.25, "{m:?}");
        assert!(!water_obstacle(0.9, &m, 0.5, 0.5));
        // A grey rock is as unsaturated as the sky's mirror, but dark: no water.
        let rock = CameraFeatures {
            value: Some(0.4),
            ..water
        };
        let m = camera_mass(&rock, &cfg).unwrap();
        assert!(m.bel(singleton(WATER)) < 0.05, "{m:?}");
        // The same water measured on 4 pixels: a weak belief, not a water obstacle.
        let tiny = CameraFeatures {
            sv_pixels: 4,
            texture_pairs: 4,
            ..water
        };
        let m = camera_mass(&tiny, &cfg).unwrap();
        assert!(m.bel(singleton(WATER)) < 0.3, "{m:?}");
        assert!(!water_obstacle(0.9, &m, 0.5, 0.5));
    }

    #[test]
    fn dark_water_on_no_return_ground_is_water_but_a_dark_grey_obstacle_is_not() {
        let cfg = CameraBpaConfig::default();
        // Unsaturated and dark: near water (weak Fresnel mirror) or a grey rock.
        let dark = CameraFeatures {
            sv_ratio: Some(0.35),
            value: Some(0.3),
            glcm_contrast: Some(0.2),
            ..MEASURED
        };
        let on_ground = ground_water_mass(&dark, &cfg).unwrap();
        assert!(on_ground.bel(singleton(WATER)) > 0.7, "{on_ground:?}");
        assert!(water_obstacle(0.9, &on_ground, 0.5, 0.5));
        let obstacle = camera_mass(&dark, &cfg).unwrap();
        assert!(obstacle.bel(singleton(WATER)) < 0.05, "{obstacle:?}");
        // Dry, saturated terrain is no water on the ground either.
        let soil = CameraFeatures {
            sv_ratio: Some(0.7),
            ..dark
        };
        let m = ground_water_mass(&soil, &cfg).unwrap();
        assert!(m.pl(singleton(WATER)) < 0.25, "{m:?}");
        assert!(!water_obstacle(0.9, &m, 0.5, 0.5));
        assert_eq!(
            ground_water_mass(&CameraFeatures::default(), &cfg).unwrap(),
            Mass::vacuous(N).unwrap()
        );
    }

    #[test]
    fn outline_separates_shrub_from_trunk_and_missing_is_vacuous() {
        let cfg = CameraBpaConfig::default();
        let shrub = CameraFeatures {
            excess_turn: Some(0.8),
            parallel_share: Some(0.5),
            glcm_contrast: Some(8.0),
            ..MEASURED
        };
        let trunk = CameraFeatures {
            excess_turn: Some(0.14),
            parallel_share: Some(0.9),
            ..MEASURED
        };
        let ms = camera_mass(&shrub, &cfg).unwrap();
        let mt = camera_mass(&trunk, &cfg).unwrap();
        assert!(
            ms.betp(SHRUB) > 0.8 && mt.betp(TRUNK) > 0.6,
            "{ms:?} {mt:?}"
        );
        let none = camera_mass(&CameraFeatures::default(), &cfg).unwrap();
        assert_eq!(none, Mass::vacuous(N).unwrap());
        // Non-finite features are no evidence, never a panic.
        let bad = CameraFeatures {
            sv_ratio: Some(f32::NAN),
            glcm_contrast: Some(f32::INFINITY),
            excess_turn: Some(f32::NAN),
            parallel_share: Some(0.9),
            value: Some(f32::NAN),
            ..MEASURED
        };
        assert_eq!(camera_mass(&bad, &cfg).unwrap(), Mass::vacuous(N).unwrap());
    }
}
