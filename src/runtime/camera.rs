//! The camera's part of the perception cycle (paper 001 §3): the newest frame, each effective
//! obstacle's box projected into it, the three features measured on that patch and turned
//! into the camera's mass function for the classifier.
//!
//! - [`CameraStage::take_frame`] copies a YUYV frame into the stage's own slot (the reader
//!   thread's slot goes straight back to its pool); the cycle never waits for a frame.
//! - [`CameraStage::begin`] (once per cycle) decides whether the newest frame is fresh
//!   (`max_age`) and takes the poses at the cycle's and the frame's time from the pose
//!   filter, so a box found at the cycle's time is moved to where it was when the frame was
//!   taken (ego motion between the two).
//! - [`CameraStage::mass`] (per obstacle): the box's image rectangle
//!   ([`box_rect`]), its pixels converted from YUYV to RGB in place, an object mask inside
//!   the rectangle ([`object_mask`]), then over the mask [`sv_ratio_masked`], [`glcm_stats`]
//!   and [`chain_code_curvature`] ([`object_features`]) → [`camera_mass`]. A missing or stale frame, a box outside the image, or the urban profile
//!   (whose frame the camera's masses are not over) give `None`: the vacuous mass, so the
//!   decision degrades instead of failing.
//!
//! The object mask is [`object_mask`]'s two-means split of the rectangle's pixels (central half
//! against the one-pixel border). It needs no training and no scene-specific threshold; it is a
//! first method, not validated on real frames (none with off-road obstacles exist here).
//!
//! No allocation after [`CameraStage::new`], no panic on any frame or box.

use crate::config::budget;
use crate::decide::corridor::half_extents;
use crate::fusion::camera::{
    camera_mass, ground_water_mass, water_obstacle, CameraBpaConfig, CameraFeatures,
};
use crate::fusion::dst::Mass;
use crate::io::camera::{Frame as CameraFrame, PixelFormat, FRAME_SLOT_BYTES};
use crate::nn::Profile;
use crate::perception::camera::evidence::{
    box_rect, chain_code_curvature, glcm_stats, object_mask, sv_ratio, sv_ratio_masked, Rect,
};
use crate::perception::camera::registration::{Camera, Plane};
use crate::perception::camera::traversable::RgbImage;
use crate::perception::detect::Obstacle;
use crate::perception::pose::{Pose2, PoseFilter};
use crate::time::{Duration, Instant};

/// Tunables of the camera stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraParams {
    /// A frame older than this at the cycle's time is stale (vacuous evidence).
    pub max_age: Duration,
    /// The feature → mass breakpoints (`fusion::camera`).
    pub bpa: CameraBpaConfig,
    /// Slope of the S = ray · V line for [`sv_ratio`]'s below-ray share.
    pub sv_ray: f32,
}

impl Default for CameraParams {
    /// 500 ms, the default breakpoints, ray 0.45.
    fn default() -> Self {
        Self {
            max_age: Duration::from_millis(500),
            bpa: CameraBpaConfig::default(),
            sv_ray: 0.45,
        }
    }
}

/// What the camera stage did (last cycle, and totals).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CameraStats {
    /// Frames taken so far.
    pub frames: u64,
    /// Frames refused so far (size or format other than the calibration's).
    pub refused: u64,
    /// The last cycle had a fresh frame.
    pub fresh: bool,
    /// Obstacles of the last cycle that got a camera mass.
    pub measured: u32,
    /// Obstacles of the last cycle left vacuous (stale frame, outside the image, no feature).
    pub vacuous: u32,
    /// Water obstacles the last cycle reported (laser no-returns + camera water belief).
    pub water: u32,
    /// No-return regions left unexamined so far (more than the pipeline's `MAX_WATER` in
    /// one cycle).
    pub water_regions_dropped: u64,
    /// Of [`CameraStats::water`], those held from memory (`runtime::water_memory`): seen
    /// before, not seen this cycle, not passed or seen dry.
    pub water_held: u32,
    /// Water regions the memory lost so far: forgotten for newer ones (its table full) or
    /// refused (a non-finite box).
    pub water_memory_evicted: u64,
}

/// The camera stage (see the module documentation).
pub struct CameraStage {
    camera: Camera,
    params: CameraParams,
    applies: bool,
    width: usize,
    height: usize,
    yuyv: Box<[u8]>,
    rgb: Box<[u8]>,
    mask: Box<[u8]>,
    has_frame: bool,
    frame_at: Instant,
    fresh: bool,
    pose_now: Pose2,
    pose_frame: Pose2,
    stats: CameraStats,
}

impl CameraStage {
    /// A stage for `camera`'s image size, classifying in `profile` (the camera's masses are
    /// over the off-road frame; with the urban profile every mass is vacuous). `None` when
    /// the image exceeds `memory.toml [camera]` or `[camera_model] max_pixels`.
    pub fn new(camera: Camera, params: CameraParams, profile: Profile) -> Option<Self> {
        let (w, h) = (camera.width() as usize, camera.height() as usize);
        let px = w.checked_mul(h)?;
        if px == 0
            || px * 2 > FRAME_SLOT_BYTES
            || px > crate::config::budget::CAMERA_MODEL_MAX_PIXELS
        {
            return None;
        }
        Some(Self {
            camera,
            params,
            applies: profile == Profile::OffRoad,
            width: w,
            height: h,
            yuyv: vec![0u8; px * 2].into_boxed_slice(),
            rgb: vec![0u8; px * 3].into_boxed_slice(),
            mask: vec![0u8; px].into_boxed_slice(),
            has_frame: false,
            frame_at: Instant::default(),
            fresh: false,
            pose_now: Pose2::default(),
            pose_frame: Pose2::default(),
            stats: CameraStats::default(),
        })
    }

    /// Takes `frame` (captured at `at`, task clock) as the newest frame. A frame of another
    /// size or format than the calibration's is refused (counted; returns false).
    pub fn take_frame(&mut self, frame: &CameraFrame, at: Instant) -> bool {
        let g = frame.geometry;
        let px = frame.pixels();
        if usize::from(g.width) != self.width
            || usize::from(g.height) != self.height
            || g.format != PixelFormat::Yuyv
            || px.len() != self.yuyv.len()
        {
            self.stats.refused += 1;
            return false;
        }
        self.yuyv.copy_from_slice(px);
        self.has_frame = true;
        self.frame_at = at;
        self.stats.frames += 1;
        true
    }

    /// Starts a cycle at `now`: freshness of the newest frame and the two poses.
    pub fn begin(&mut self, now: Instant, pose: &PoseFilter) {
        let age = now.since(self.frame_at);
        self.fresh = self.has_frame
            && age <= self.params.max_age
            && age >= Duration::from_micros(-self.params.max_age.micros);
        self.pose_now = pose.pose_at(now);
        self.pose_frame = pose.pose_at(self.frame_at);
        self.stats.fresh = self.fresh;
        self.stats.measured = 0;
        self.stats.vacuous = 0;
    }

    /// Counts `n` no-return regions the cycle could not examine.
    pub fn count_water_dropped(&mut self, n: u64) {
        self.stats.water_regions_dropped += n;
    }

    /// The statistics (last cycle and totals).
    pub fn stats(&self) -> CameraStats {
        self.stats
    }

    /// The camera's mass function for obstacle `o` (vehicle frame at the cycle's time), or
    /// `None` for the vacuous mass.
    pub fn mass(&mut self, o: &Obstacle) -> Option<Mass> {
        let m = self.measure(o);
        if m.is_some() {
            self.stats.measured += 1;
        } else {
            self.stats.vacuous += 1;
        }
        m
    }

    /// The features of `o` in the newest frame (`None` when the frame is stale or the box
    /// misses the image).
    pub fn features(&mut self, o: &Obstacle) -> Option<CameraFeatures> {
        if !self.fresh {
            return None;
        }
        let b = &o.bbox;
        let (wx, wy) = self.pose_now.to_world(b.x, b.y);
        let (fx, fy) = self.pose_frame.to_vehicle(wx, wy);
        let yaw = b.yaw + self.pose_now.yaw - self.pose_frame.yaw;
        let rect = box_rect(
            &self.camera,
            [fx, fy, b.z],
            [b.length, b.width, b.height.max(0.05)],
            yaw,
        )?;
        let (x0, y0, x1, y1) = rect.clip(self.width, self.height);
        if x1 <= x0 + 1 || y1 <= y0 + 1 {
            return None;
        }
        self.convert(x0, y0, x1, y1);
        let img = RgbImage::new(&self.rgb, self.width, self.height).ok()?;
        Some(object_features(
            &img,
            rect,
            &mut self.mask,
            self.params.sv_ray,
        ))
    }

    fn measure(&mut self, o: &Obstacle) -> Option<Mass> {
        if !self.applies {
            return None;
        }
        let f = self.features(o)?;
        let m = camera_mass(&f, &self.params.bpa).ok()?;
        // All features missing is the vacuous mass: report it as such.
        (m.focal().count() > 1).then_some(m)
    }

    /// YUYV → RGB (BT.601 full range, as the frame file writer and the renderer use) of the
    /// pixels in `[x0, x1) × [y0, y1)`, in place in the RGB buffer.
    fn convert(&mut self, x0: usize, y0: usize, x1: usize, y1: usize) {
        let w = self.width;
        for y in y0..y1 {
            for x in x0..x1 {
                let at = (y * w + (x & !1)) * 2;
                let Some(q) = self.yuyv.get(at..at + 4) else {
                    continue;
                };
                let yy = f32::from(if x & 1 == 0 { q[0] } else { q[2] });
                let (u, v) = (f32::from(q[1]) - 128.0, f32::from(q[3]) - 128.0);
                let o = (y * w + x) * 3;
                if let Some(d) = self.rgb.get_mut(o..o + 3) {
                    d[0] = (yy + 1.402 * v).clamp(0.0, 255.0) as u8;
                    d[1] = (yy - 0.344_136 * u - 0.714_136 * v).clamp(0.0, 255.0) as u8;
                    d[2] = (yy + 1.772 * u).clamp(0.0, 255.0) as u8;
                }
            }
        }
    }

    /// The rectangle of `o` in the newest frame (for pictures and tests).
    pub fn rect_of(&self, o: &Obstacle) -> Option<Rect> {
        let b = &o.bbox;
        let (wx, wy) = self.pose_now.to_world(b.x, b.y);
        let (fx, fy) = self.pose_frame.to_vehicle(wx, wy);
        box_rect(
            &self.camera,
            [fx, fy, b.z],
            [b.length, b.width, b.height.max(0.05)],
            b.yaw + self.pose_now.yaw - self.pose_frame.yaw,
        )
    }
}

/// The features of an obstacle whose box covers `rect` of `img`, as the stage measures them:
/// the object mask ([`object_mask`], written into `mask`, `width × height` of `img`), then
/// over the mask's pixels the S/V ratio and value ([`sv_ratio_masked`]) and the grey-level
/// contrast ([`glcm_stats`]), and the mask's outline ([`chain_code_curvature`]), each with
/// its sample size. Fewer than 4 object pixels: S/V and contrast over the whole rectangle.
pub fn object_features(
    img: &RgbImage<'_>,
    rect: Rect,
    mask: &mut [u8],
    ray: f32,
) -> CameraFeatures {
    let on = object_mask(img, rect, mask);
    let curve = chain_code_curvature(mask, img.width(), img.height(), rect);
    CameraFeatures {
        excess_turn: curve.map(|c| c.excess_turn),
        parallel_share: curve.map(|c| c.parallel_share),
        outline_steps: curve.map_or(0, |c| c.steps),
        ..colour_features(img, rect, mask, on, ray)
    }
}

/// S/V ratio, value and texture contrast over the `on` pixels of `rect` marked in `mask`, or
/// over the whole rectangle when fewer than 4 are marked; no outline.
fn colour_features(
    img: &RgbImage<'_>,
    rect: Rect,
    mask: &[u8],
    on: u32,
    ray: f32,
) -> CameraFeatures {
    let own = on >= 4;
    let sv = if own {
        sv_ratio_masked(img, rect, mask, ray)
    } else {
        sv_ratio(img, rect, ray)
    };
    let tex = glcm_stats(img, rect, own.then_some(mask));
    CameraFeatures {
        sv_ratio: sv.map(|s| s.ratio),
        value: sv.map(|s| s.value),
        sv_pixels: sv.map_or(0, |s| s.pixels),
        glcm_contrast: tex.map(|t| t.contrast),
        texture_pairs: tex.map_or(0, |t| t.pairs),
        ..CameraFeatures::default()
    }
}

/// The features of a patch of ground (the water rule's region): S/V ratio, value and
/// contrast over the pixels of `rect` whose ray meets the ground plane `z = ground_z` (vehicle
/// frame of `camera`) at a point `inside` accepts — marked in `mask` (`width × height` of
/// `img`) — so the dry ground a flat region's bounding rectangle takes in around a trapezoid
/// (or around the region's own cells) does not count; no outline. Fewer than 4 such pixels:
/// over the whole rectangle. [`footprint`] is the `inside` of an axis-aligned rectangle.
pub fn region_features(
    img: &RgbImage<'_>,
    camera: &Camera,
    rect: Rect,
    inside: impl Fn([f32; 3]) -> bool,
    ground_z: f32,
    mask: &mut [u8],
    ray: f32,
) -> CameraFeatures {
    let (w, h) = (img.width(), img.height());
    let mut on = 0u32;
    if mask.len() >= w * h {
        let plane = Plane::horizontal(ground_z);
        let (x0, y0, x1, y1) = rect.clip(w, h);
        for y in y0..y1 {
            for x in x0..x1 {
                let keep = camera
                    .to_plane(x as f32 + 0.5, y as f32 + 0.5, &plane)
                    .is_some_and(&inside);
                mask[y * w + x] = u8::from(keep);
                on += u32::from(keep);
            }
        }
    }
    colour_features(img, rect, mask, on, ray)
}

/// The `inside` test of [`region_features`] for the axis-aligned footprint `[x_min, x_max,
/// y_min, y_max]` (m).
pub fn footprint(f: [f32; 4]) -> impl Fn([f32; 3]) -> bool {
    move |p| p[0] >= f[0] && p[0] <= f[1] && p[1] >= f[2] && p[1] <= f[3]
}

/// Cells per side of the [`WaterMap`] (1 m cells: `memory.toml [water] grid_cells`, 48 m × 48 m).
pub const WATER_GRID: usize = budget::WATER_GRID_CELLS;
/// Edge of a water-map cell (m).
pub const WATER_CELL_M: f32 = 1.0;
/// Fine cells per coarse cell side: the water map also counts beams per
/// `WATER_CELL_M / WATER_FINE` cell (0.25 m), so the camera measures only the pixels where the
/// laser itself found no return, not the dry part of a 1 m cell the puddle's edge crosses.
pub const WATER_FINE: usize = budget::WATER_FINE_PER_CELL;
const FINE_GRID: usize = WATER_GRID * WATER_FINE;

/// A cell needs at least this many no-return beams to be a water candidate.
pub const WATER_MIN_VOIDS: u16 = 6;
/// Share of no-return beams among a region's ground beams for `water_obstacle`.
pub const WATER_MIN_INVALID: f32 = 0.5;
/// Camera belief in water for `water_obstacle`.
pub const WATER_MIN_BELIEF: f64 = 0.5;

/// A connected region of water-candidate cells (vehicle frame at the cycle's time).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaterRegion {
    /// Rear edge (m).
    pub x_min: f32,
    /// Front edge (m).
    pub x_max: f32,
    /// Right edge (m).
    pub y_min: f32,
    /// Left edge (m).
    pub y_max: f32,
    /// No-return beams over all ground beams in the region.
    pub invalid_share: f32,
    /// No-return beams in the region.
    pub voids: u32,
    /// The region's label in its [`WaterMap`] ([`WaterMap::label_at`]), 1 and up.
    pub label: u16,
}

/// Where the laser's beams found no return on the ground (paper 001: water absorbs the beam
/// or mirrors it away): per 1 m cell over the region of interest, the beams that came back
/// from the ground (accumulated points near z = 0) and those that did not (invalid returns of
/// downward beams, placed where they would have met the ground plane). No allocation: fixed
/// arrays of [`WATER_GRID`]².
pub struct WaterMap {
    fine_valid: [u8; FINE_GRID * FINE_GRID],
    fine_void: [u8; FINE_GRID * FINE_GRID],
    valid: [u16; WATER_GRID * WATER_GRID],
    void: [u16; WATER_GRID * WATER_GRID],
    label: [u16; WATER_GRID * WATER_GRID],
    stack: [u16; WATER_GRID * WATER_GRID],
    x0: f32,
    y0: f32,
    nx: usize,
    ny: usize,
}

impl Default for WaterMap {
    fn default() -> Self {
        Self::new()
    }
}

impl WaterMap {
    /// Bytes of one map (`memory.toml [water]`).
    pub const BYTES: usize = core::mem::size_of::<Self>();

    /// An empty map.
    pub fn new() -> Self {
        Self {
            fine_valid: [0; FINE_GRID * FINE_GRID],
            fine_void: [0; FINE_GRID * FINE_GRID],
            valid: [0; WATER_GRID * WATER_GRID],
            void: [0; WATER_GRID * WATER_GRID],
            label: [0; WATER_GRID * WATER_GRID],
            stack: [0; WATER_GRID * WATER_GRID],
            x0: 0.0,
            y0: 0.0,
            nx: 0,
            ny: 0,
        }
    }

    /// Clears the map over `[x_min, x_max) × [y_min, y_max)` (clipped to the grid's size).
    pub fn reset(&mut self, x_min: f32, x_max: f32, y_min: f32, y_max: f32) {
        let cells = |a: f32, b: f32| {
            let n = ((b - a) / WATER_CELL_M).ceil();
            if n.is_finite() && n > 0.0 {
                (n as usize).min(WATER_GRID)
            } else {
                0
            }
        };
        self.x0 = x_min;
        self.y0 = y_min;
        self.nx = cells(x_min, x_max);
        self.ny = cells(y_min, y_max);
        self.valid.fill(0);
        self.void.fill(0);
        self.fine_valid.fill(0);
        self.fine_void.fill(0);
        self.label.fill(0);
    }

    fn cell(&self, x: f32, y: f32) -> Option<usize> {
        let cx = (x - self.x0) / WATER_CELL_M;
        let cy = (y - self.y0) / WATER_CELL_M;
        if !(cx >= 0.0 && cy >= 0.0) {
            return None;
        }
        let (cx, cy) = (cx as usize, cy as usize);
        (cx < self.nx && cy < self.ny).then_some(cy * WATER_GRID + cx)
    }

    fn fine(&self, x: f32, y: f32) -> Option<usize> {
        let k = WATER_FINE as f32 / WATER_CELL_M;
        let cx = (x - self.x0) * k;
        let cy = (y - self.y0) * k;
        if !(cx >= 0.0 && cy >= 0.0) {
            return None;
        }
        let (cx, cy) = (cx as usize, cy as usize);
        (cx < self.nx * WATER_FINE && cy < self.ny * WATER_FINE).then_some(cy * FINE_GRID + cx)
    }

    /// A ground return at `(x, y)`.
    pub fn add_valid(&mut self, x: f32, y: f32) {
        if let Some(i) = self.cell(x, y) {
            self.valid[i] = self.valid[i].saturating_add(1);
        }
        if let Some(j) = self.fine(x, y) {
            self.fine_valid[j] = self.fine_valid[j].saturating_add(1);
        }
    }

    /// A beam without return that would have met the ground at `(x, y)`.
    pub fn add_void(&mut self, x: f32, y: f32) {
        if let Some(i) = self.cell(x, y) {
            self.void[i] = self.void[i].saturating_add(1);
        }
        if let Some(j) = self.fine(x, y) {
            self.fine_void[j] = self.fine_void[j].saturating_add(1);
        }
    }

    /// Calls `f` with the ground returns and no-return beams (this cycle's map) of every cell
    /// that the box centred at `(x, y)` (`length` along `yaw`, `width` across; vehicle frame)
    /// touches, by its axis-aligned bounds, clipped to the map.
    pub fn cells_in_box(
        &self,
        (x, y): (f32, f32),
        (length, width, yaw): (f32, f32, f32),
        mut f: impl FnMut(u16, u16),
    ) {
        let (hx, hy) = half_extents(length, width, yaw);
        let span = |lo: f32, hi: f32, o: f32, n: usize| {
            let a = ((lo - o) / WATER_CELL_M).floor().max(0.0);
            let b = ((hi - o) / WATER_CELL_M).ceil().min(n as f32);
            if a.is_finite() && b.is_finite() && b > a {
                (a as usize, b as usize)
            } else {
                (0, 0)
            }
        };
        let (x0, x1) = span(x - hx, x + hx, self.x0, self.nx);
        let (y0, y1) = span(y - hy, y + hy, self.y0, self.ny);
        for cy in y0..y1 {
            for cx in x0..x1 {
                let i = cy * WATER_GRID + cx;
                f(self.valid[i], self.void[i]);
            }
        }
    }

    /// True when `(x, y)` lies in region `label` (after [`WaterMap::regions`]) **and** its
    /// fine cell ([`WATER_FINE`]) had more beams without a return than ground returns.
    pub fn no_return_at(&self, x: f32, y: f32, label: u16) -> bool {
        label != 0
            && self.label_at(x, y) == label
            && self
                .fine(x, y)
                .is_some_and(|j| self.fine_void[j] > self.fine_valid[j])
    }

    fn candidate(&self, i: usize) -> bool {
        let (v, n) = (u32::from(self.void[i]), u32::from(self.valid[i]));
        self.void[i] >= WATER_MIN_VOIDS && v as f32 >= WATER_MIN_INVALID * (v + n) as f32
    }

    /// The label of the candidate region the cell at `(x, y)` belongs to after
    /// [`WaterMap::regions`] (0: no region, outside the map).
    pub fn label_at(&self, x: f32, y: f32) -> u16 {
        self.cell(x, y).map_or(0, |i| self.label[i])
    }

    /// Calls `f` with every 4-connected region of candidate cells (at least
    /// [`WATER_MIN_VOIDS`] no-return beams and a no-return share of at least
    /// [`WATER_MIN_INVALID`]).
    pub fn regions(&mut self, mut f: impl FnMut(WaterRegion)) {
        let mut next = 0u16;
        for start in 0..WATER_GRID * WATER_GRID {
            let (sx, sy) = (start % WATER_GRID, start / WATER_GRID);
            if sx >= self.nx || sy >= self.ny || self.label[start] != 0 || !self.candidate(start) {
                continue;
            }
            next = next.saturating_add(1);
            self.label[start] = next;
            self.stack[0] = start as u16;
            let mut top = 1usize;
            let (mut x0, mut x1, mut y0, mut y1) = (sx, sx, sy, sy);
            let (mut voids, mut valid) = (0u32, 0u32);
            while top > 0 {
                top -= 1;
                let i = usize::from(self.stack[top]);
                let (x, y) = (i % WATER_GRID, i / WATER_GRID);
                (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
                voids += u32::from(self.void[i]);
                valid += u32::from(self.valid[i]);
                let nb = [
                    (x > 0).then(|| i - 1),
                    (x + 1 < self.nx).then_some(i + 1),
                    (y > 0).then(|| i - WATER_GRID),
                    (y + 1 < self.ny).then_some(i + WATER_GRID),
                ];
                for j in nb.into_iter().flatten() {
                    if self.label[j] == 0 && self.candidate(j) && top < self.stack.len() {
                        self.label[j] = next;
                        self.stack[top] = j as u16;
                        top += 1;
                    }
                }
            }
            f(WaterRegion {
                x_min: self.x0 + x0 as f32 * WATER_CELL_M,
                x_max: self.x0 + (x1 + 1) as f32 * WATER_CELL_M,
                y_min: self.y0 + y0 as f32 * WATER_CELL_M,
                y_max: self.y0 + (y1 + 1) as f32 * WATER_CELL_M,
                invalid_share: voids as f32 / (voids + valid).max(1) as f32,
                voids,
                label: next,
            });
        }
    }
}

impl CameraStage {
    /// Paper 001's water rule on `region` of `map` (after [`WaterMap::regions`]): its
    /// rectangle on the ground projected into the newest frame, the camera's mass
    /// ([`ground_water_mass`]) over the pixels whose ground point lies in one of the region's
    /// own cells, in a fine cell where the laser had no return ([`WaterMap::no_return_at`]), and [`water_obstacle`] with the region's no-return share. Returns the
    /// camera's Bel / Pl of water when it reports water.
    pub fn water(&mut self, region: &WaterRegion, map: &WaterMap) -> Option<(f32, f32)> {
        if !self.applies || !self.fresh {
            return None;
        }
        let cx = 0.5 * (region.x_min + region.x_max);
        let cy = 0.5 * (region.y_min + region.y_max);
        let (wx, wy) = self.pose_now.to_world(cx, cy);
        let (fx, fy) = self.pose_frame.to_vehicle(wx, wy);
        let size = [
            region.x_max - region.x_min,
            region.y_max - region.y_min,
            0.05,
        ];
        let rect = box_rect(
            &self.camera,
            [fx, fy, 0.0],
            size,
            self.pose_now.yaw - self.pose_frame.yaw,
        )?;
        let (x0, y0, x1, y1) = rect.clip(self.width, self.height);
        if x1 <= x0 + 1 || y1 <= y0 + 1 {
            return None;
        }
        self.convert(x0, y0, x1, y1);
        let img = RgbImage::new(&self.rgb, self.width, self.height).ok()?;
        // A pixel counts when its ground point (frame's vehicle frame), moved to the cycle's
        // vehicle frame by the ego motion, falls in one of the region's cells.
        let (pf, pn) = (self.pose_frame, self.pose_now);
        let inside = |p: [f32; 3]| {
            let (wx, wy) = pf.to_world(p[0], p[1]);
            let (nx, ny) = pn.to_vehicle(wx, wy);
            map.no_return_at(nx, ny, region.label)
        };
        let f = region_features(
            &img,
            &self.camera,
            rect,
            inside,
            0.0,
            &mut self.mask,
            self.params.sv_ray,
        );
        let m = ground_water_mass(&f, &self.params.bpa).ok()?;
        let w = crate::fusion::dst::singleton(crate::fusion::camera::WATER);
        water_obstacle(
            region.invalid_share,
            &m,
            WATER_MIN_INVALID,
            WATER_MIN_BELIEF,
        )
        .then(|| (m.bel(w) as f32, m.pl(w) as f32))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn water_map_finds_connected_no_return_regions_only() {
        let mut m = Box::new(WaterMap::new());
        m.reset(0.0, 25.0, -6.0, 6.0);
        // A 2 x 3 m patch of no-return beams at x 10-12, y -1..2, with a few ground returns.
        for ix in 0..20 {
            for iy in 0..30 {
                m.add_void(10.05 + ix as f32 * 0.1, -0.95 + iy as f32 * 0.1);
            }
        }
        for k in 0..30 {
            m.add_valid(10.5, -0.5 + k as f32 * 0.01);
        }
        // Ground seen well elsewhere, with a stray no-return or two.
        for ix in 0..25 {
            for iy in 0..12 {
                for _ in 0..10 {
                    m.add_valid(ix as f32 + 0.5, iy as f32 - 5.5);
                }
            }
        }
        m.add_void(20.5, 3.5);
        m.add_void(20.5, 3.5);
        // Outside the map: ignored, never a panic.
        m.add_void(-3.0, 0.0);
        m.add_void(f32::NAN, 0.0);
        let mut found = [None; 4];
        let mut n = 0;
        m.regions(|r| {
            if n < found.len() {
                found[n] = Some(r);
            }
            n += 1;
        });
        assert_eq!(n, 1, "{found:?}");
        let r = found[0].unwrap();
        assert_eq!(
            (r.x_min, r.x_max, r.y_min, r.y_max),
            (10.0, 12.0, -1.0, 2.0),
            "{r:?}"
        );
        // 600 voids against 30 + 6 * 10 ground returns.
        assert_eq!(r.voids, 600);
        assert_eq!(m.label_at(11.5, 0.5), r.label);
        assert_eq!(m.label_at(5.5, 0.5), 0, "a ground cell is in no region");
        assert_eq!(m.label_at(-30.0, 0.5), 0, "outside the map");
        assert!(m.no_return_at(11.2, 1.2, r.label));
        // The fine cell of the 30 ground returns at (10.5, -0.5..-0.2) is not a no-return one.
        assert!(!m.no_return_at(10.6, -0.4, r.label));
        assert!(!m.no_return_at(11.2, 1.2, 0));
        assert!((r.invalid_share - 600.0 / 690.0).abs() < 1e-4, "{r:?}");
    }
}
