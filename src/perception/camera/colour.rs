//! Colour spaces of the traversable-colour model: a pixel's 8-bit RGB becomes a 3-vector.
//!
//! The mixture has full covariances, so any *linear* change of RGB (YUV, opponent colours,
//! Ohta) scores exactly as RGB does; only non-linear spaces can change the result. The ones
//! offered are the classic candidates for outdoor terrain under shadows:
//! - [`ColourSpace::Rgb`]: `(R, G, B) / 255` — paper 001's choice.
//! - [`ColourSpace::ChromaLogI`]: normalised chromaticity `r = R/S`, `g = G/S` with
//!   `S = R + G + B`, plus `ln S`: a shadow (the light scaled down) moves a pixel along the
//!   `ln S` axis only, so one component with a long intensity axis covers lit and shaded road.
//! - [`ColourSpace::Chroma`]: `(r, g, 0)`, intensity dropped altogether (shadow-blind, but
//!   also blind to black against white).
//! - [`ColourSpace::HsvCone`]: the HSV cone `(S cos H, S sin H, V)` in its hexagonal
//!   approximation `(α / max, β / max, max / 255)` with `α = R − (G + B)/2`,
//!   `β = √3/2 (G − B)`: hue without the wrap-around at red, saturation from value.
//!
//! Divisions and logarithms come from tables of 766 entries (every possible `S`), so a
//! conversion is a few multiplications; [`ColourLut`] is built once and never allocates.

/// Which colour space the mixture runs in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColourSpace {
    /// `(R, G, B) / 255` (the default: best worst frame of the two KITTI frames, README).
    Rgb,
    /// `(R/S, G/S, ln S)`, `S = R + G + B`.
    ChromaLogI,
    /// `(R/S, G/S, 0)`.
    Chroma,
    /// `(α / max, β / max, max / 255)`: the HSV cone without the hue wrap.
    HsvCone,
}

impl ColourSpace {
    /// Every space, for measurement loops.
    pub const ALL: [ColourSpace; 4] = [
        ColourSpace::Rgb,
        ColourSpace::ChromaLogI,
        ColourSpace::Chroma,
        ColourSpace::HsvCone,
    ];

    /// Short name for tables and command lines.
    pub fn name(self) -> &'static str {
        match self {
            ColourSpace::Rgb => "rgb",
            ColourSpace::ChromaLogI => "chroma-logi",
            ColourSpace::Chroma => "chroma",
            ColourSpace::HsvCone => "hsv-cone",
        }
    }

    /// The space called `name` (as [`ColourSpace::name`] prints it).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }
}

/// Conversion tables for one colour space.
#[derive(Clone)]
pub struct ColourLut {
    space: ColourSpace,
    /// `1 / S` for `S = 0..=765` (`S = 0` maps as `S = 1`).
    inv_sum: [f32; 766],
    /// `ln S` (`ln 1` for `S = 0`).
    log_sum: [f32; 766],
    /// `1 / max` for `max = 0..=255` (`max = 0` maps as 1).
    inv_max: [f32; 256],
}

impl ColourLut {
    /// Bytes of one table set.
    pub const BYTES: usize = core::mem::size_of::<ColourLut>();

    /// The tables of `space`.
    pub fn new(space: ColourSpace) -> Self {
        let mut inv_sum = [0.0; 766];
        let mut log_sum = [0.0; 766];
        for (s, (i, l)) in inv_sum.iter_mut().zip(log_sum.iter_mut()).enumerate() {
            let s = s.max(1) as f32;
            *i = 1.0 / s;
            *l = libm::logf(s);
        }
        let mut inv_max = [0.0; 256];
        for (m, v) in inv_max.iter_mut().enumerate() {
            *v = 1.0 / m.max(1) as f32;
        }
        Self {
            space,
            inv_sum,
            log_sum,
            inv_max,
        }
    }

    /// The colour space.
    pub fn space(&self) -> ColourSpace {
        self.space
    }

    /// The feature vector of one pixel.
    #[inline]
    pub fn feature(&self, rgb: [u8; 3]) -> [f32; 3] {
        let [r, g, b] = rgb;
        match self.space {
            ColourSpace::Rgb => {
                let k = 1.0 / 255.0;
                [r as f32 * k, g as f32 * k, b as f32 * k]
            }
            ColourSpace::ChromaLogI | ColourSpace::Chroma => {
                let s = r as usize + g as usize + b as usize;
                let i = self.inv_sum[s];
                let third = if self.space == ColourSpace::Chroma {
                    0.0
                } else {
                    self.log_sum[s]
                };
                [r as f32 * i, g as f32 * i, third]
            }
            ColourSpace::HsvCone => {
                let m = r.max(g).max(b);
                let i = self.inv_max[m as usize];
                let (rf, gf, bf) = (r as f32, g as f32, b as f32);
                let alpha = rf - 0.5 * (gf + bf);
                let beta = 0.866_025_4 * (gf - bf);
                [alpha * i, beta * i, m as f32 * (1.0 / 255.0)]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shadow_moves_chroma_logi_along_intensity_only() {
        let lut = ColourLut::new(ColourSpace::ChromaLogI);
        let lit = lut.feature([120, 110, 100]);
        let shade = lut.feature([60, 55, 50]);
        assert!((lit[0] - shade[0]).abs() < 1e-6 && (lit[1] - shade[1]).abs() < 1e-6);
        assert!((lit[2] - shade[2] - libm::logf(2.0)).abs() < 1e-5);
    }

    #[test]
    fn grey_has_no_cone_chroma_and_black_is_finite() {
        for s in ColourSpace::ALL {
            let lut = ColourLut::new(s);
            for px in [[0, 0, 0], [255, 255, 255], [255, 0, 0]] {
                assert!(
                    lut.feature(px).iter().all(|v| v.is_finite()),
                    "{s:?} {px:?}"
                );
            }
            assert_eq!(ColourSpace::from_name(s.name()), Some(s));
        }
        let hsv = ColourLut::new(ColourSpace::HsvCone);
        let g = hsv.feature([90, 90, 90]);
        assert!(g[0].abs() < 1e-6 && g[1].abs() < 1e-6);
        // Pure red: saturation 1 along α.
        let r = hsv.feature([255, 0, 0]);
        assert!((r[0] - 1.0).abs() < 1e-6 && r[1].abs() < 1e-6 && (r[2] - 1.0).abs() < 1e-6);
    }
}
