//! The traversable region in the camera image: train the colour mixture on the pixels the
//! laser found traversable, classify every pixel, apply the geometric priors, and write the
//! result into the 2-D lattice map beyond the laser's range.
//!
//! One frame runs in three calls, all on caller storage, none allocating:
//! 1. [`CameraModel::train`] — seed pixels (laser ground points projected into the image,
//!    each with its `(2r+1)²` neighbourhood) feed the bounded [`TrainSet`]; the mixture is
//!    updated ([`Gmm::update`]); the acceptance thresholds are read off the training pixels'
//!    own scores (quantiles [`TraversableConfig::accept_quantile`] and
//!    [`TraversableConfig::reject_quantile`]), so no threshold depends on the colour space's
//!    units or on the frame scored.
//! 2. [`CameraModel::classify`] — every pixel below the ground plane's horizon is
//!    [`TRAVERSABLE`] when its score reaches the acceptance threshold, [`NOT_TRAVERSABLE`]
//!    below the rejection threshold, [`UNDECIDED`] between; above the horizon it gets
//!    [`TraversableConfig::above_horizon`].
//! 3. [`connect`] — a traversable pixel counts only when it is 4-connected through
//!    traversable pixels to a seed (the laser's road): road-coloured walls and roofs that do
//!    not touch the road are turned to [`TraversableConfig::disconnected`].
//!
//! [`to_lattice`] then projects each grid cell's centre on the ground plane into the mask.

use super::colour::{ColourLut, ColourSpace};
use super::gmm::{EmScratch, FitStats, Gmm, GmmConfig, TrainSet, MAX_TRAIN};
use super::registration::{Camera, Plane};
use crate::perception::grid::GridGeometry;

/// Mask value of a traversable pixel.
pub const TRAVERSABLE: u8 = 255;
/// Mask value of a pixel that is not traversable.
pub const NOT_TRAVERSABLE: u8 = 0;
/// Mask value of a pixel the camera cannot decide.
pub const UNDECIDED: u8 = 128;
/// Bytes of the per-pixel buffers of one image at `memory.toml` `[camera_model] max_pixels`:
/// the mask (1 byte) and the flood-fill stack (4 bytes) per pixel.
pub const PIXEL_BYTES: usize = crate::config::budget::CAMERA_MODEL_MAX_PIXELS * (1 + 4);

const _: () = assert!(
    CameraModel::BYTES + PIXEL_BYTES <= crate::config::budget::CAMERA_MODEL_BUDGET_BYTES,
    "camera path over its memory.toml [camera_model] budget_bytes"
);

/// Internal mark of a traversable pixel reached by the flood fill.
const REACHED: u8 = 254;
/// Internal decision of a pixel vetoed by the not-traversable mixture (counted, then 0).
const VETOED: u8 = 2;

/// Parameters of the camera's traversable classification. [`Default`] is what the
/// `traversable` command runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraversableConfig {
    /// Colour space of the mixture. Default [`ColourSpace::Rgb`]: of the four spaces it has
    /// the best worst frame on the two KITTI dev frames (README, `traversable-eval`).
    pub space: ColourSpace,
    /// EM / adaptation parameters. Default [`GmmConfig::default`] with 4 starting
    /// components and EM on 1024 of the training samples (README, `traversable-eval`).
    pub gmm: GmmConfig,
    /// Half-width of the pixel neighbourhood taken around each seed point. Default 1 (3 × 3).
    pub seed_radius: u32,
    /// Share of the training pixels the acceptance threshold leaves out. Default 0.10: 90 %
    /// of the known road would be called road.
    pub accept_quantile: f32,
    /// Share of the training pixels below the rejection threshold. Default 0.02.
    pub reject_quantile: f32,
    /// Label of pixels above the horizon of the ground plane (they look at no ground in
    /// front: sky, or things higher than the camera). Default [`NOT_TRAVERSABLE`].
    pub above_horizon: u8,
    /// Rows below the horizon that still count as above it (camera pitch, ground slope).
    /// Default 2.
    pub horizon_margin_rows: u32,
    /// Require connection to the laser's road ([`connect`]). Default true.
    pub connect: bool,
    /// Label of traversable-coloured pixels not connected to the road. Default
    /// [`NOT_TRAVERSABLE`].
    pub disconnected: u8,
    /// Contrast the traversable mixture with a second mixture of what is known *not* to be
    /// traversable (the laser's near obstacles and pixels above the horizon): a pixel is then
    /// traversable when its log-likelihood ratio reaches [`TraversableConfig::ratio_margin`].
    /// Default false: measured, it loses recall on the far road (README).
    pub contrast: bool,
    /// Log-likelihood ratio (nats) a decision needs either way; between `−margin` and
    /// `+margin` the pixel is undecided. Default ln 3 (one hypothesis three times as likely).
    pub ratio_margin: f32,
    /// Pixels whose brightest channel is below this are [`UNDECIDED`] (under-exposed: sensor
    /// noise dominates their colour). Default 0 (off: measured, README).
    pub dark_undecided: u8,
    /// Classify through a decision cache over colour cells instead of scoring every pixel:
    /// 64 levels per channel, finer where sensor noise is smaller (2 levels wide below 64,
    /// 4 below 128, 8 above; 262 144 cells), each cell's decision computed at its centre the
    /// first time a pixel of the frame falls in it. An image holds a few tens of thousands
    /// of distinct cells, so the mixture is evaluated several times less often. Default true.
    pub colour_table: bool,
    /// Veto by the not-traversable mixture (trained on the laser's near obstacles and, with
    /// [`TraversableConfig::horizon_sample_stride`], above-horizon pixels): a pixel the
    /// traversable mixture accepts becomes [`NOT_TRAVERSABLE`] when the obstacle mixture is
    /// more likely by this log-likelihood ratio (nats). It only ever removes traversable
    /// pixels, where the obstacle colours are confidently more likely. Infinite = off.
    pub veto_margin: f32,
    /// Radius (pixels) of a morphological opening of the traversable pixels before
    /// [`connect`]: traversable pixels not covered by a `(2r+1)²` square of traversable
    /// pixels become [`NOT_TRAVERSABLE`] (thin, speckled road-coloured structures: foliage,
    /// spokes, window frames; it also cuts thin bridges to the road). 0 = off.
    pub open_radius: u32,
    /// Weight the laser seeds by their distance: a seed at horizontal range `d` is kept with
    /// probability `min(1, (d / laser_range)^p)` (the far seeds look most like the region
    /// beyond the laser; near rings are denser in the image). 0 = every seed. Default 1.
    pub seed_range_power: f32,
    /// Score pixels by [`Gmm::score_scaled`] (each component in its own standard deviations)
    /// instead of the mixture density [`Gmm::score`]. Default true: with the density, dark
    /// bushes in the tail of a narrow shadow component out-score the broad lit pavement's
    /// core (README).
    pub scaled_score: bool,
    /// Seed of the training set's reservoir sampler (mixed with the frame count). Default 0;
    /// `traversable-eval` varies it to show how much the figures depend on the subsample.
    pub sample_seed: u64,
    /// Texture gate: a pixel whose local grey gradient ([`RgbImage::texture`]) exceeds this
    /// quantile of the seed pixels' gradients is not traversable; 1 or more turns the gate
    /// off. Default 1 (off: measured, README).
    pub texture_quantile: f32,
    /// Stride (pixels, both directions) of the above-horizon samples of the second mixture;
    /// 0 trains it on the laser's near obstacles only. Default 7.
    pub horizon_sample_stride: u32,
}

impl Default for TraversableConfig {
    fn default() -> Self {
        Self {
            space: ColourSpace::Rgb,
            gmm: GmmConfig {
                k_init: 4,
                em_samples: 1024,
                ..GmmConfig::default()
            },
            seed_radius: 1,
            accept_quantile: 0.10,
            reject_quantile: 0.02,
            above_horizon: NOT_TRAVERSABLE,
            horizon_margin_rows: 2,
            connect: true,
            disconnected: NOT_TRAVERSABLE,
            contrast: false,
            ratio_margin: 1.098_612_3,
            horizon_sample_stride: 7,
            texture_quantile: 1.0,
            colour_table: true,
            dark_undecided: 0,
            veto_margin: f32::INFINITY,
            open_radius: 0,
            seed_range_power: 1.0,
            scaled_score: true,
            sample_seed: 0,
        }
    }
}

/// An 8-bit RGB image, row-major, 3 bytes per pixel.
#[derive(Debug, Clone, Copy)]
pub struct RgbImage<'a> {
    rgb: &'a [u8],
    width: usize,
    height: usize,
}

/// Why an image, a mask or a buffer was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraError {
    /// The RGB buffer is shorter than `width × height × 3`.
    ImageTooShort,
    /// The image has more pixels than `memory.toml` `[camera_model] max_pixels`.
    ImageTooLarge,
    /// The mask or the flood-fill stack is shorter than the image.
    BufferTooShort,
    /// The camera's image size differs from the image's.
    SizeMismatch,
}

impl core::fmt::Display for CameraError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            CameraError::ImageTooShort => "RGB buffer shorter than width x height x 3",
            CameraError::ImageTooLarge => {
                "image larger than memory.toml [camera_model] max_pixels: raise it"
            }
            CameraError::BufferTooShort => "mask or flood-fill buffer shorter than the image",
            CameraError::SizeMismatch => "calibration image size differs from the image",
        })
    }
}

impl core::error::Error for CameraError {}

impl<'a> RgbImage<'a> {
    /// A view of `rgb` as `width × height` pixels.
    ///
    /// # Errors
    /// [`CameraError::ImageTooShort`], [`CameraError::ImageTooLarge`].
    pub fn new(rgb: &'a [u8], width: usize, height: usize) -> Result<Self, CameraError> {
        let n = width
            .checked_mul(height)
            .ok_or(CameraError::ImageTooLarge)?;
        if n > crate::config::budget::CAMERA_MODEL_MAX_PIXELS {
            return Err(CameraError::ImageTooLarge);
        }
        if rgb.len() < n * 3 {
            return Err(CameraError::ImageTooShort);
        }
        Ok(Self { rgb, width, height })
    }

    /// Width (pixels).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height (pixels).
    pub fn height(&self) -> usize {
        self.height
    }

    /// Pixel count.
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    /// True for an image without pixels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Grey level `(R + G + B) / 3` at `(x, y)`, clamped to the image.
    #[inline]
    fn grey(&self, x: usize, y: usize) -> i32 {
        let x = x.min(self.width.saturating_sub(1));
        let y = y.min(self.height.saturating_sub(1));
        let [r, g, b] = self.px(y * self.width + x);
        (r as i32 + g as i32 + b as i32) / 3
    }

    /// Local texture at `(x, y)`: `|g(x+1) − g(x−1)| + |g(y+1) − g(y−1)|` of the grey level
    /// (0–510), edges clamped.
    #[inline]
    pub fn texture(&self, x: usize, y: usize) -> u16 {
        let gx = self.grey(x + 1, y) - self.grey(x.saturating_sub(1), y);
        let gy = self.grey(x, y + 1) - self.grey(x, y.saturating_sub(1));
        (gx.unsigned_abs() + gy.unsigned_abs()).min(510) as u16
    }

    /// The pixel at row-major index `i` (black outside).
    #[inline]
    pub fn px(&self, i: usize) -> [u8; 3] {
        match self.rgb.get(i * 3..i * 3 + 3) {
            Some(p) => [p[0], p[1], p[2]],
            None => [0; 3],
        }
    }
}

/// What [`CameraModel::train`] did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrainStats {
    /// Seed pixels offered (inside the image).
    pub seeds: u32,
    /// The mixture update.
    pub fit: FitStats,
    /// Pixels offered to the not-traversable mixture.
    pub other_seeds: u32,
    /// The not-traversable mixture's update.
    pub other_fit: FitStats,
    /// Acceptance threshold (score).
    pub accept: f32,
    /// Rejection threshold (score).
    pub reject: f32,
}

/// Pixel counts of one classified mask.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MaskCounts {
    /// Traversable pixels.
    pub traversable: u32,
    /// Not traversable pixels.
    pub not_traversable: u32,
    /// Undecided pixels.
    pub undecided: u32,
    /// Pixels above the horizon.
    pub above_horizon: u32,
    /// Traversable-coloured pixels cut off from the road by [`connect`].
    pub disconnected: u32,
    /// Traversable-coloured pixels vetoed by the not-traversable mixture.
    pub vetoed: u32,
    /// Traversable pixels removed by the opening ([`open_traversable`]).
    pub opened: u32,
    /// Colour cells whose decision was computed (with [`TraversableConfig::colour_table`]).
    pub cells: u32,
}

/// The camera's traversable model, kept from frame to frame.
pub struct CameraModel {
    lut: ColourLut,
    gmm: Gmm,
    other: Gmm,
    train: TrainSet,
    other_train: TrainSet,
    scratch: EmScratch,
    scores: [f32; MAX_TRAIN],
    frame: u64,
    accept: f32,
    reject: f32,
    texture_hist: [u32; 511],
    texture_max: u16,
    table: [u8; TABLE_LEN],
    last_fit: FitStats,
    veto: f32,
    scaled: bool,
}

/// Cells of the colour decision cache (64 codes per channel).
const TABLE_LEN: usize = 1 << 18;
/// Cache entry of a cell not computed yet this frame (no mask value).
const CELL_EMPTY: u8 = 1;

/// Cell code (0–63) of a channel value: 2 levels wide below 64, 4 below 128, 8 above.
const fn cell_code(v: u8) -> u8 {
    if v < 64 {
        v / 2
    } else if v < 128 {
        32 + (v - 64) / 4
    } else {
        48 + (v - 128) / 8
    }
}

/// The centre value of a cell code.
const fn cell_centre(c: u8) -> u8 {
    if c < 32 {
        c * 2
    } else if c < 48 {
        64 + (c - 32) * 4 + 2
    } else {
        128 + (c - 48) * 8 + 4
    }
}

const CODES: [u8; 256] = {
    let mut t = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        t[i] = cell_code(i as u8);
        i += 1;
    }
    t
};

#[inline]
fn table_index(px: [u8; 3]) -> usize {
    ((CODES[px[0] as usize] as usize) << 12)
        | ((CODES[px[1] as usize] as usize) << 6)
        | CODES[px[2] as usize] as usize
}

/// Keep decision of a seed pixel for [`TraversableConfig::seed_range_power`]: a fixed hash of
/// the pixel index against `p` (deterministic).
#[inline]
fn keep_seed(index: usize, p: f32) -> bool {
    if p >= 1.0 {
        return true;
    }
    let mut h = (index as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    h ^= h >> 29;
    h = h.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    h ^= h >> 32;
    ((h & 0xffff_ffff) as f32) < p.max(0.0) * 4_294_967_296.0
}

/// Keep probability of a seed at horizontal range `range_m` ([`TraversableConfig::seed_range_power`]).
pub fn seed_keep_probability(range_m: f32, laser_range_m: f32, power: f32) -> f32 {
    if power.is_nan()
        || power <= 0.0
        || laser_range_m.is_nan()
        || laser_range_m <= 0.0
        || !range_m.is_finite()
    {
        return 1.0;
    }
    libm::powf((range_m / laser_range_m).clamp(0.0, 1.0), power).min(1.0)
}

fn margin_of(cfg: &TraversableConfig) -> f32 {
    if cfg.ratio_margin.is_finite() {
        cfg.ratio_margin.max(0.0)
    } else {
        0.0
    }
}

impl CameraModel {
    /// Bytes of one model (region `camera_model`).
    pub const BYTES: usize = core::mem::size_of::<CameraModel>();

    /// An untrained model in `space` (large: keep it in a static or a box).
    pub fn new(space: ColourSpace) -> Self {
        Self {
            lut: ColourLut::new(space),
            gmm: Gmm::new(),
            other: Gmm::new(),
            train: TrainSet::new(),
            other_train: TrainSet::new(),
            scratch: EmScratch::new(),
            scores: [0.0; MAX_TRAIN],
            frame: 0,
            accept: f32::INFINITY,
            reject: f32::INFINITY,
            texture_hist: [0; 511],
            texture_max: u16::MAX,
            table: [CELL_EMPTY; TABLE_LEN],
            last_fit: FitStats::default(),
            veto: f32::INFINITY,
            scaled: false,
        }
    }

    /// The mixture.
    pub fn gmm(&self) -> &Gmm {
        &self.gmm
    }

    /// What the last [`CameraModel::train`] did to the traversable mixture.
    pub fn last_fit(&self) -> FitStats {
        self.last_fit
    }

    /// The not-traversable mixture.
    pub fn other_gmm(&self) -> &Gmm {
        &self.other
    }

    /// Pixel score (higher is more like the traversable colour).
    #[inline]
    pub fn score(&self, rgb: [u8; 3]) -> f32 {
        self.score_of(&self.lut.feature(rgb))
    }

    #[inline]
    fn score_of(&self, f: &[f32; 3]) -> f32 {
        if self.scaled {
            self.gmm.score_scaled(f)
        } else {
            self.gmm.score(f)
        }
    }

    /// The colour decision of `px`'s colour cell, from the cache or decided at the cell's
    /// centre and cached (counted in `c.cells`).
    #[inline]
    fn cached_colour(
        &mut self,
        px: [u8; 3],
        contrast: bool,
        margin: f32,
        c: &mut MaskCounts,
    ) -> u8 {
        let i = table_index(px);
        let mut d = self.table[i];
        if d == CELL_EMPTY {
            let centre = [
                cell_centre(CODES[px[0] as usize]),
                cell_centre(CODES[px[1] as usize]),
                cell_centre(CODES[px[2] as usize]),
            ];
            d = self.decide_colour(centre, contrast, margin);
            self.table[i] = d;
            c.cells += 1;
        }
        d
    }

    /// The colour decision for one pixel (no texture gate).
    #[inline]
    fn decide_colour(&self, px: [u8; 3], contrast: bool, margin: f32) -> u8 {
        let f = self.lut.feature(px);
        let s = self.score_of(&f);
        if self.veto.is_finite() && s >= self.accept && s - self.other.score(&f) < -self.veto {
            VETOED
        } else if contrast {
            let r = s - self.other.score(&f);
            if s < self.reject || r <= -margin {
                NOT_TRAVERSABLE
            } else if r >= margin {
                TRAVERSABLE
            } else {
                UNDECIDED
            }
        } else if s >= self.accept {
            TRAVERSABLE
        } else if s < self.reject {
            NOT_TRAVERSABLE
        } else {
            UNDECIDED
        }
    }

    /// Update the model from the seed pixels (row-major indices into `img`) the laser found
    /// traversable, and — when [`TraversableConfig::contrast`] or
    /// [`TraversableConfig::veto_margin`] is on — the second mixture from `others`, pixels
    /// known not to be traversable.
    pub fn train(
        &mut self,
        img: &RgbImage<'_>,
        seeds: impl Iterator<Item = usize> + Clone,
        others: impl Iterator<Item = usize>,
        cfg: &TraversableConfig,
    ) -> TrainStats {
        self.train_weighted(img, seeds.map(|s| (s, 1.0)), others, cfg)
    }

    /// [`CameraModel::train`] with a keep probability per seed (`(index, p)`, e.g.
    /// [`seed_keep_probability`]); a seed is dropped by a fixed hash of its index, so the
    /// same input always keeps the same seeds. The seeds are walked twice: once to count
    /// the pixels they offer, so the training set is a stratified sample over the seed order
    /// ([`TrainSet::clear_stratified`]: every part of the near road represented, whatever
    /// [`TraversableConfig::sample_seed`]), then to draw it.
    pub fn train_weighted(
        &mut self,
        img: &RgbImage<'_>,
        seeds: impl Iterator<Item = (usize, f32)> + Clone,
        others: impl Iterator<Item = usize>,
        cfg: &TraversableConfig,
    ) -> TrainStats {
        if self.lut.space() != cfg.space {
            self.lut = ColourLut::new(cfg.space);
            self.gmm.reset();
            self.other.reset();
        }
        self.frame += 1;
        self.scaled = cfg.scaled_score;
        let (w, h) = (img.width as i64, img.height as i64);
        let r = cfg.seed_radius.min(8) as i64;
        let mut offers = 0u64;
        for (s, p) in seeds.clone() {
            if s >= img.len() || !keep_seed(s, p) {
                continue;
            }
            let (y0, x0) = ((s / img.width) as i64, (s % img.width) as i64);
            let rows = (y0 + r).min(h - 1) - (y0 - r).max(0) + 1;
            let cols = (x0 + r).min(w - 1) - (x0 - r).max(0) + 1;
            offers += (rows.max(0) * cols.max(0)) as u64;
        }
        self.train.clear_stratified(
            self.frame ^ cfg.sample_seed.wrapping_mul(0x9e37_79b9_7f4a_7c15),
            offers,
        );
        let mut st = TrainStats::default();
        let gate = cfg.texture_quantile < 1.0;
        if gate {
            self.texture_hist = [0; 511];
        }
        for (s, p) in seeds {
            if s >= img.len() || !keep_seed(s, p) {
                continue;
            }
            st.seeds += 1;
            let (y0, x0) = ((s / img.width) as i64, (s % img.width) as i64);
            if gate {
                self.texture_hist[img.texture(x0 as usize, y0 as usize) as usize] += 1;
            }
            for y in (y0 - r).max(0)..=(y0 + r).min(h - 1) {
                for x in (x0 - r).max(0)..=(x0 + r).min(w - 1) {
                    let f = self.lut.feature(img.px((y * w + x) as usize));
                    self.train.offer(f);
                }
            }
        }
        st.fit = self.gmm.update(&self.train, &cfg.gmm, &mut self.scratch);
        self.last_fit = st.fit;
        self.texture_max = u16::MAX;
        if cfg.texture_quantile < 1.0 && st.seeds > 0 {
            let want = (cfg.texture_quantile.max(0.0) * st.seeds as f32) as u64;
            let mut acc = 0u64;
            for (t, &n) in self.texture_hist.iter().enumerate() {
                acc += n as u64;
                if acc > want {
                    self.texture_max = t as u16;
                    break;
                }
            }
        }
        let veto_on = cfg.veto_margin.is_finite();
        if cfg.contrast || veto_on {
            self.other_train.clear(self.frame ^ 0x5555);
            for s in others {
                if s < img.len() {
                    st.other_seeds += 1;
                    self.other_train.offer(self.lut.feature(img.px(s)));
                }
            }
            st.other_fit = self
                .other
                .update(&self.other_train, &cfg.gmm, &mut self.scratch);
        }
        let xs = self.train.samples();
        let n = xs.len();
        if n > 0 && !self.gmm.is_empty() {
            let (gmm, scaled) = (&self.gmm, self.scaled);
            for (s, x) in self.scores.iter_mut().zip(xs) {
                *s = if scaled {
                    gmm.score_scaled(x)
                } else {
                    gmm.score(x)
                };
            }
            let sc = &mut self.scores[..n];
            let mut q = |p: f32| {
                let k = ((p.clamp(0.0, 1.0) * n as f32) as usize).min(n - 1);
                *sc.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1
            };
            self.accept = q(cfg.accept_quantile);
            self.reject = q(cfg.reject_quantile).min(self.accept);
        }
        st.accept = self.accept;
        st.reject = self.reject;
        self.veto = if veto_on && !self.other.is_empty() {
            cfg.veto_margin.max(0.0)
        } else {
            f32::INFINITY
        };
        // The cache of cell decisions is for this model only.
        if cfg.colour_table {
            self.table.fill(CELL_EMPTY);
        }
        st
    }

    /// Classify every pixel of `img` into `mask` (see the module text); connectivity is a
    /// separate step ([`connect`]).
    ///
    /// # Errors
    /// [`CameraError::BufferTooShort`], [`CameraError::SizeMismatch`].
    pub fn classify(
        &mut self,
        img: &RgbImage<'_>,
        camera: &Camera,
        ground: &Plane,
        cfg: &TraversableConfig,
        mask: &mut [u8],
    ) -> Result<MaskCounts, CameraError> {
        if mask.len() < img.len() {
            return Err(CameraError::BufferTooShort);
        }
        if camera.width() as usize != img.width || camera.height() as usize != img.height {
            return Err(CameraError::SizeMismatch);
        }
        let mut c = MaskCounts::default();
        let untrained = self.gmm.is_empty();
        let contrast = cfg.contrast && !self.other.is_empty();
        let margin = margin_of(cfg);
        let use_table = cfg.colour_table;
        // Ground side of the horizon: a u + b v + c > 0; the margin shifts it down.
        let [ha, hb, hc] = camera.horizon(ground).unwrap_or([0.0, 0.0, -1.0]);
        let rows = cfg.horizon_margin_rows as f32;
        let fast = use_table
            && !untrained
            && self.texture_max == u16::MAX
            && cfg.dark_undecided == 0
            && img.rgb.len() >= img.len() * 3;
        for y in 0..img.height {
            let row = &mut mask[y * img.width..(y + 1) * img.width];
            let yv = y as f32 - rows;
            if fast {
                // The default path: horizon test and cached cell decision only.
                let rgb_row = &img.rgb[y * img.width * 3..(y + 1) * img.width * 3];
                let base = hb * yv + hc;
                for (x, (m, p)) in row.iter_mut().zip(rgb_row.chunks_exact(3)).enumerate() {
                    if ha * x as f32 + base <= 0.0 {
                        *m = cfg.above_horizon;
                        c.above_horizon += 1;
                        continue;
                    }
                    let mut d = self.cached_colour([p[0], p[1], p[2]], contrast, margin, &mut c);
                    if d == VETOED {
                        d = NOT_TRAVERSABLE;
                        c.vetoed += 1;
                    }
                    *m = d;
                }
                continue;
            }
            for (x, m) in row.iter_mut().enumerate() {
                let looks_at_ground = ha * x as f32 + hb * yv + hc > 0.0;
                if !looks_at_ground {
                    *m = cfg.above_horizon;
                    c.above_horizon += 1;
                    continue;
                }
                *m = if untrained {
                    UNDECIDED
                } else if self.texture_max < u16::MAX && img.texture(x, y) > self.texture_max {
                    NOT_TRAVERSABLE
                } else {
                    let px = img.px(y * img.width + x);
                    if px[0].max(px[1]).max(px[2]) < cfg.dark_undecided {
                        UNDECIDED
                    } else if use_table {
                        self.cached_colour(px, contrast, margin, &mut c)
                    } else {
                        self.decide_colour(px, contrast, margin)
                    }
                };
                if *m == VETOED {
                    *m = NOT_TRAVERSABLE;
                    c.vetoed += 1;
                }
            }
        }
        count(&mask[..img.len()], &mut c);
        Ok(c)
    }
}

/// Row-major indices of every `stride`-th pixel (in both directions) that lies above the
/// horizon of `ground` — pixels that look at no ground in front of the camera, samples of
/// what is not traversable.
pub fn above_horizon_samples<'c>(
    camera: &'c Camera,
    ground: &Plane,
    stride: u32,
) -> impl Iterator<Item = usize> + 'c {
    let [a, b, c] = camera.horizon(ground).unwrap_or([0.0, 0.0, -1.0]);
    let (w, h) = (camera.width() as usize, camera.height() as usize);
    let st = stride.max(1) as usize;
    (0..h).step_by(st).flat_map(move |y| {
        (0..w)
            .step_by(st)
            .filter(move |&x| a * x as f32 + b * y as f32 + c <= 0.0)
            .map(move |x| y * w + x)
    })
}

fn count(mask: &[u8], c: &mut MaskCounts) {
    c.traversable = 0;
    c.not_traversable = 0;
    c.undecided = 0;
    for &m in mask {
        match m {
            TRAVERSABLE => c.traversable += 1,
            NOT_TRAVERSABLE => c.not_traversable += 1,
            _ => c.undecided += 1,
        }
    }
}

/// Keep only the traversable pixels 4-connected to a seed (the laser's road); the others
/// become `disconnected`. `stack` needs one slot per pixel (`memory.toml`
/// `[camera_model] max_pixels`); every pixel is pushed at most once.
///
/// # Errors
/// [`CameraError::BufferTooShort`] when `mask` or `stack` is shorter than `width × height`.
pub fn connect(
    mask: &mut [u8],
    width: usize,
    height: usize,
    seeds: impl Iterator<Item = usize>,
    stack: &mut [u32],
    disconnected: u8,
    counts: &mut MaskCounts,
) -> Result<(), CameraError> {
    let n = width * height;
    if mask.len() < n || stack.len() < n {
        return Err(CameraError::BufferTooShort);
    }
    let mask = &mut mask[..n];
    let mut top = 0usize;
    fn push(mask: &mut [u8], stack: &mut [u32], i: usize, top: &mut usize) {
        if mask[i] == TRAVERSABLE && *top < stack.len() {
            mask[i] = REACHED;
            stack[*top] = i as u32;
            *top += 1;
        }
    }
    for s in seeds {
        if s < n {
            push(mask, stack, s, &mut top);
        }
        while top > 0 {
            top -= 1;
            let i = stack[top] as usize;
            let (y, x) = (i / width, i % width);
            if x > 0 {
                push(mask, stack, i - 1, &mut top);
            }
            if x + 1 < width {
                push(mask, stack, i + 1, &mut top);
            }
            if y > 0 {
                push(mask, stack, i - width, &mut top);
            }
            if y + 1 < height {
                push(mask, stack, i + width, &mut top);
            }
        }
    }
    let (mut reached, mut cut, mut not, mut other) = (0u32, 0u32, 0u32, 0u32);
    for m in mask.iter_mut() {
        match *m {
            REACHED => {
                *m = TRAVERSABLE;
                reached += 1;
            }
            TRAVERSABLE => {
                *m = disconnected;
                cut += 1;
            }
            NOT_TRAVERSABLE => not += 1,
            _ => other += 1,
        }
    }
    counts.disconnected = cut;
    counts.traversable = reached;
    counts.not_traversable = not;
    counts.undecided = other;
    match disconnected {
        TRAVERSABLE => counts.traversable += cut,
        NOT_TRAVERSABLE => counts.not_traversable += cut,
        _ => counts.undecided += cut,
    }
    Ok(())
}

/// Morphological opening of the traversable pixels with a `(2r+1)²` square (erosion, then
/// dilation; the image border counts as traversable so the road is not eaten where it
/// leaves the picture): traversable pixels outside the opening become [`NOT_TRAVERSABLE`].
/// `scratch` needs one slot per pixel (the flood-fill stack can serve). Returns the pixels
/// removed; `r = 0` removes nothing.
///
/// # Errors
/// [`CameraError::BufferTooShort`] when `mask` or `scratch` is shorter than `width × height`.
pub fn open_traversable(
    mask: &mut [u8],
    width: usize,
    height: usize,
    r: u32,
    scratch: &mut [u32],
) -> Result<u32, CameraError> {
    let n = width * height;
    if mask.len() < n || scratch.len() < n {
        return Err(CameraError::BufferTooShort);
    }
    if r == 0 || n == 0 {
        return Ok(0);
    }
    let r = r as usize;
    let (mask, s) = (&mut mask[..n], &mut scratch[..n]);
    // Bits: 1 traversable; 2 eroded along rows; 4 eroded; 8 dilated along rows; 16 opened.
    for (v, m) in s.iter_mut().zip(mask.iter()) {
        *v = u32::from(*m == TRAVERSABLE);
    }
    for y in 0..height {
        line_pass(s, y * width, 1, width, r, 1, 2, true);
    }
    for x in 0..width {
        line_pass(s, x, width, height, r, 2, 4, true);
    }
    for y in 0..height {
        line_pass(s, y * width, 1, width, r, 4, 8, false);
    }
    for x in 0..width {
        line_pass(s, x, width, height, r, 8, 16, false);
    }
    let mut removed = 0u32;
    for (m, v) in mask.iter_mut().zip(s.iter()) {
        if *m == TRAVERSABLE && *v & 16 == 0 {
            *m = NOT_TRAVERSABLE;
            removed += 1;
        }
    }
    Ok(removed)
}

/// One line of [`open_traversable`]: over the `len` slots `start + i·step`, set bit `dst`
/// where every (`all`, erosion) or any (dilation) slot within `r` along the line has bit
/// `src`. Beyond the line's ends counts as set for erosion (the window is clipped).
#[allow(clippy::too_many_arguments)]
fn line_pass(
    s: &mut [u32],
    start: usize,
    step: usize,
    len: usize,
    r: usize,
    src: u32,
    dst: u32,
    all: bool,
) {
    let at = |i: usize| start + i * step;
    let mut cnt = 0usize;
    for j in 0..r.min(len) {
        cnt += usize::from(s[at(j)] & src != 0);
    }
    for i in 0..len {
        if i + r < len {
            cnt += usize::from(s[at(i + r)] & src != 0);
        }
        if i > r {
            cnt -= usize::from(s[at(i - r - 1)] & src != 0);
        }
        let window = (i + r).min(len - 1) - i.saturating_sub(r) + 1;
        if (all && cnt == window) || (!all && cnt > 0) {
            s[at(i)] |= dst;
        }
    }
}

/// Least-squares ground plane `z = a x + b y + c` through `points`; `None` with fewer than
/// 16 points or a degenerate (collinear) set.
pub fn fit_ground_plane(points: impl Iterator<Item = [f32; 3]>) -> Option<Plane> {
    let mut s = [[0.0f64; 3]; 3];
    let mut t = [0.0f64; 3];
    let mut n = 0u32;
    for p in points {
        if !p.iter().all(|v| v.is_finite()) {
            continue;
        }
        let v = [p[0] as f64, p[1] as f64, 1.0];
        for a in 0..3 {
            for b in 0..3 {
                s[a][b] += v[a] * v[b];
            }
            t[a] += v[a] * p[2] as f64;
        }
        n += 1;
    }
    if n < 16 {
        return None;
    }
    // Solve s · [a b c] = t by Cramer's rule.
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&s);
    if d.is_nan() || d.abs() <= 1e-9 {
        return None;
    }
    let mut sol = [0.0f64; 3];
    for (k, out) in sol.iter_mut().enumerate() {
        let mut m = s;
        for r in 0..3 {
            m[r][k] = t[r];
        }
        *out = det(&m) / d;
    }
    // z = a x + b y + c  ⇔  (−a, −b, 1) · X = c.
    let plane = Plane {
        n: [-sol[0] as f32, -sol[1] as f32, 1.0],
        d: sol[2] as f32,
    };
    (plane.n.iter().all(|v| v.is_finite()) && plane.d.is_finite()).then_some(plane)
}

/// Write the camera's verdict into the lattice map: for each cell of `geom`, the mask value
/// at the pixel its centre on `ground` projects to, [`UNDECIDED`] where it falls outside the
/// image or behind the camera. Cells nearer than `min_range_m` (the laser's own reach) are
/// left as they are. Returns the cells written.
pub fn to_lattice(
    mask: &[u8],
    camera: &Camera,
    ground: &Plane,
    geom: &GridGeometry,
    min_range_m: f32,
    out: &mut [u8],
) -> u32 {
    let mut written = 0;
    for (i, o) in out.iter_mut().enumerate().take(geom.len()) {
        let (x, y) = geom.cell_center(i);
        if libm::sqrtf(x * x + y * y) < min_range_m {
            continue;
        }
        // Height of the plane under (x, y): n·X = d solved for z.
        let z = if ground.n[2] != 0.0 {
            (ground.d - ground.n[0] * x - ground.n[1] * y) / ground.n[2]
        } else {
            0.0
        };
        *o = camera
            .project([x, y, z])
            .and_then(|q| camera.pixel_index(q.u, q.v))
            .and_then(|p| mask.get(p).copied())
            .unwrap_or(UNDECIDED);
        written += 1;
    }
    written
}

#[cfg(test)]
mod tests {
    use super::*;
    extern crate std;
    use std::boxed::Box;
    use std::vec;

    /// A 60 × 40 synthetic scene: grey road in the lower middle, green verge either side,
    /// a grey wall patch not touching the road above it, sky above the horizon (row 20).
    fn scene() -> (std::vec::Vec<u8>, Camera) {
        let (w, h) = (60usize, 40usize);
        let mut rgb = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 0..w {
                let px: [u8; 3] = if y < 20 {
                    [150, 180, 230]
                } else if (22..26).contains(&y) && (5..15).contains(&x) {
                    [100, 100, 100] // wall: road colour, cut off by verge
                } else if (20..40).contains(&x) && y >= 27 {
                    let shade = if x < 30 { 50 } else { 100 }; // road with a shadow half
                    [shade, shade, shade]
                } else {
                    [40, 120, 30]
                };
                rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&px);
            }
        }
        // Level camera 1.5 m up, f = 40, principal point (30, 20): horizon at row 20.
        let cam =
            Camera::from_mount(40.0, 40.0, 30.0, 20.0, [0.0, 0.0, 1.5], [0.0; 3], 60, 40).unwrap();
        (rgb, cam)
    }

    #[test]
    fn road_is_learnt_shadow_included_and_priors_apply() {
        let (rgb, cam) = scene();
        let img = RgbImage::new(&rgb, 60, 40).unwrap();
        let seeds = || (35..40).flat_map(|y| (22..38).map(move |x| y * 60 + x));
        // Exact scoring: the scene's colours are noise-free, so its components are as narrow as
        // the regulariser, narrower than a colour-cache cell (the cache is tested below).
        let cfg = TraversableConfig {
            horizon_margin_rows: 0,
            colour_table: false,
            ..TraversableConfig::default()
        };
        let mut model = Box::new(CameraModel::new(cfg.space));
        let st = model.train(&img, seeds(), core::iter::empty(), &cfg);
        assert!(st.fit.samples > 50 && st.fit.components >= 1, "{st:?}");
        let mut mask = vec![0xa5u8; 60 * 40];
        let ground = Plane::horizontal(0.0);
        let mut c = model
            .classify(&img, &cam, &ground, &cfg, &mut mask)
            .unwrap();
        assert_eq!(c.above_horizon, 60 * 21, "rows 0..=20 look at no ground");
        assert_eq!(mask[5 * 60 + 5], NOT_TRAVERSABLE);
        // Road (lit and shaded) traversable, verge not.
        assert_eq!(mask[30 * 60 + 25], TRAVERSABLE);
        assert_eq!(mask[30 * 60 + 35], TRAVERSABLE);
        assert_eq!(mask[30 * 60 + 2], NOT_TRAVERSABLE);
        // The wall has the road's colour …
        assert_eq!(mask[23 * 60 + 8], TRAVERSABLE);
        connect(
            &mut mask,
            60,
            40,
            seeds(),
            &mut vec![0u32; 2400],
            NOT_TRAVERSABLE,
            &mut c,
        )
        .unwrap();
        // … but is not connected to the road.
        assert_eq!(mask[23 * 60 + 8], NOT_TRAVERSABLE);
        assert_eq!(mask[30 * 60 + 25], TRAVERSABLE);
        assert_eq!(c.disconnected, 40);
        assert!(mask.iter().all(|m| [0u8, 128, 255].contains(m)));
        // The lattice: a cell 10 m ahead is on the road's image column range.
        let geom = GridGeometry::new(
            crate::config::Roi {
                x_min: 0.0,
                x_max: 20.0,
                y_min: -5.0,
                y_max: 5.0,
                z_min: -1.0,
                z_max: 3.0,
            },
            1.0,
            0.1,
        )
        .unwrap();
        let mut lat = vec![7u8; geom.len()];
        let n = to_lattice(&mask, &cam, &ground, &geom, 3.0, &mut lat);
        assert!(n > 0);
        let i = geom.cell_index(4.5, 0.5).unwrap();
        assert_eq!(lat[i], TRAVERSABLE);
        assert_eq!(
            lat[geom.cell_index(1.5, 0.5).unwrap()],
            7,
            "inside the laser's range: untouched"
        );
    }

    #[test]
    fn colour_cache_agrees_with_exact_scoring_on_a_noisy_image() {
        // The 60 × 40 scene with sensor noise (±6 levels), classified exactly and through the
        // cache of cell decisions: the decisions agree on nearly every pixel.
        let (mut rgb, cam) = scene();
        let mut n = 7u32;
        for v in rgb.iter_mut() {
            n = n.wrapping_mul(1_103_515_245).wrapping_add(12_345);
            *v = (*v as i32 + ((n >> 16) % 13) as i32 - 6).clamp(0, 255) as u8;
        }
        let img = RgbImage::new(&rgb, 60, 40).unwrap();
        let seeds = || (35..40).flat_map(|y| (22..38).map(move |x| y * 60 + x));
        let ground = Plane::horizontal(0.0);
        let mut masks = [vec![0u8; 2400], vec![0u8; 2400]];
        let mut cells = 0;
        for (table, mask) in [false, true].into_iter().zip(masks.iter_mut()) {
            let cfg = TraversableConfig {
                colour_table: table,
                ..TraversableConfig::default()
            };
            let mut model = Box::new(CameraModel::new(cfg.space));
            model.train(&img, seeds(), core::iter::empty(), &cfg);
            let c = model.classify(&img, &cam, &ground, &cfg, mask).unwrap();
            if table {
                cells = c.cells;
            }
        }
        let same = masks[0]
            .iter()
            .zip(&masks[1])
            .filter(|(a, b)| a == b)
            .count();
        assert!(same >= 2400 * 97 / 100, "{same} of 2400 agree");
        assert!(
            cells > 0 && (cells as usize) < 1300,
            "cells computed {cells}"
        );
        assert_eq!(masks[1][30 * 60 + 35], TRAVERSABLE);
    }

    #[test]
    fn opening_removes_thin_traversable_structures_only() {
        // 30 × 20: a traversable 10 × 10 block, a 1-pixel line and a lone pixel.
        let (w, h) = (30usize, 20usize);
        let mut mask = vec![NOT_TRAVERSABLE; w * h];
        for y in 5..15 {
            for x in 2..12 {
                mask[y * w + x] = TRAVERSABLE;
            }
            mask[y * w + 20] = TRAVERSABLE;
        }
        mask[2 * w + 26] = TRAVERSABLE;
        mask[18 * w + 26] = UNDECIDED;
        let mut scratch = vec![0u32; w * h];
        let removed = open_traversable(&mut mask, w, h, 1, &mut scratch).unwrap();
        assert_eq!(removed, 10 + 1);
        assert!((5..15).all(|y| (2..12).all(|x| mask[y * w + x] == TRAVERSABLE)));
        assert_eq!(mask[10 * w + 20], NOT_TRAVERSABLE);
        assert_eq!(mask[2 * w + 26], NOT_TRAVERSABLE);
        assert_eq!(
            mask[18 * w + 26],
            UNDECIDED,
            "only traversable pixels change"
        );
        // r = 0 changes nothing; short buffers are refused.
        assert_eq!(open_traversable(&mut mask, w, h, 0, &mut scratch), Ok(0));
        assert_eq!(
            open_traversable(&mut mask, w, h, 1, &mut [0u32; 5]),
            Err(CameraError::BufferTooShort)
        );
    }

    #[test]
    fn seeds_are_kept_in_proportion_to_their_distance() {
        assert_eq!(seed_keep_probability(7.0, 14.0, 0.0), 1.0);
        assert!((seed_keep_probability(7.0, 14.0, 1.0) - 0.5).abs() < 1e-6);
        assert!((seed_keep_probability(7.0, 14.0, 2.0) - 0.25).abs() < 1e-6);
        assert_eq!(seed_keep_probability(20.0, 14.0, 1.0), 1.0);
        assert_eq!(seed_keep_probability(f32::NAN, 14.0, 1.0), 1.0);
        // The hash keeps about that share, and the same ones every time.
        let kept = (0..10_000).filter(|&i| keep_seed(i, 0.3)).count();
        assert!((2700..3300).contains(&kept), "{kept}");
        assert!((0..1000).all(|i| keep_seed(i, 0.3) == keep_seed(i, 0.3)));
        assert!((0..1000).all(|i| keep_seed(i, 1.0)) && (0..1000).all(|i| !keep_seed(i, 0.0)));
    }

    #[test]
    fn connect_reaches_exactly_the_pixels_a_reference_fill_reaches() {
        let (w, h) = (37usize, 23usize);
        for seed in 0..20u32 {
            // A random mask (traversable share 40-80 %, some undecided) and a few seeds.
            let mut s = seed.wrapping_mul(0x9e37_79b9) | 1;
            let mut next = || {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                s
            };
            let share = 40 + seed % 5 * 10;
            let mask: std::vec::Vec<u8> = (0..w * h)
                .map(|_| match next() % 100 {
                    v if v < share => TRAVERSABLE,
                    v if v < share + 5 => UNDECIDED,
                    _ => NOT_TRAVERSABLE,
                })
                .collect();
            let seeds: std::vec::Vec<usize> =
                (0..4).map(|_| next() as usize % (w * h + 3)).collect();
            // Reference: a plain 4-neighbour fill.
            let mut want = mask.clone();
            let mut todo: std::vec::Vec<usize> = seeds
                .iter()
                .copied()
                .filter(|&i| i < w * h && want[i] == TRAVERSABLE)
                .collect();
            let mut reached = std::vec![false; w * h];
            while let Some(i) = todo.pop() {
                if reached[i] || want[i] != TRAVERSABLE {
                    continue;
                }
                reached[i] = true;
                let (x, y) = (i % w, i / w);
                if x > 0 {
                    todo.push(i - 1);
                }
                if x + 1 < w {
                    todo.push(i + 1);
                }
                if y > 0 {
                    todo.push(i - w);
                }
                if y + 1 < h {
                    todo.push(i + w);
                }
            }
            for (m, r) in want.iter_mut().zip(&reached) {
                if *m == TRAVERSABLE && !r {
                    *m = 77;
                }
            }
            let mut got = mask.clone();
            let mut stack = std::vec![0u32; w * h];
            let mut c = MaskCounts::default();
            connect(
                &mut got,
                w,
                h,
                seeds.iter().copied(),
                &mut stack,
                77,
                &mut c,
            )
            .unwrap();
            assert_eq!(got, want, "seed {seed}");
            let t = want.iter().filter(|&&m| m == TRAVERSABLE).count() as u32;
            assert_eq!(c.traversable, t, "seed {seed}");
        }
    }

    #[test]
    fn bad_buffers_are_refused() {
        let (rgb, cam) = scene();
        assert_eq!(
            RgbImage::new(&rgb[..10], 60, 40).unwrap_err(),
            CameraError::ImageTooShort
        );
        assert_eq!(
            RgbImage::new(&rgb, usize::MAX, 3).unwrap_err(),
            CameraError::ImageTooLarge
        );
        let img = RgbImage::new(&rgb, 60, 40).unwrap();
        let mut model = Box::new(CameraModel::new(ColourSpace::Rgb));
        let cfg = TraversableConfig::default();
        let g = Plane::horizontal(0.0);
        assert_eq!(
            model.classify(&img, &cam, &g, &cfg, &mut [0u8; 10]),
            Err(CameraError::BufferTooShort)
        );
        // Untrained: everything below the horizon undecided.
        let mut mask = vec![0u8; 2400];
        let c = model.classify(&img, &cam, &g, &cfg, &mut mask).unwrap();
        assert_eq!(c.undecided as usize + c.above_horizon as usize, 2400);
        let mut c2 = c;
        assert_eq!(
            connect(&mut mask, 60, 40, 0..1, &mut [0u32; 5], 0, &mut c2),
            Err(CameraError::BufferTooShort)
        );
    }

    #[test]
    fn plane_fit_recovers_a_tilted_ground() {
        let pts = (0..400).map(|i| {
            let (x, y) = ((i % 20) as f32, (i / 20) as f32 - 10.0);
            [x, y, 0.02 * x - 0.01 * y - 1.7]
        });
        let p = fit_ground_plane(pts).unwrap();
        assert!(
            (p.n[0] + 0.02).abs() < 1e-4
                && (p.n[1] - 0.01).abs() < 1e-4
                && (p.d + 1.7).abs() < 1e-4,
            "{p:?}"
        );
        assert!(fit_ground_plane((0..10).map(|i| [i as f32, 0.0, 0.0])).is_none());
    }
}
