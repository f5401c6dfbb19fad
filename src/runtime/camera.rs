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
//!   the rectangle, then [`sv_ratio`], [`glcm_contrast`], [`chain_code_curvature`] →
//!   [`camera_mass`]. A missing or stale frame, a box outside the image, or the urban profile
//!   (whose frame the camera's masses are not over) give `None`: the vacuous mass, so the
//!   decision degrades instead of failing.
//!
//! The object mask is a two-means split of the rectangle's pixels: one mean seeded from the
//! rectangle's central half (the object), one from its one-pixel border (the background the
//! box's bounding rectangle always takes in), two assignment rounds; pixels nearer the object
//! mean are the object. It needs no training and no scene-specific threshold; it is a first
//! method, not validated on real frames (none with off-road obstacles exist here).
//!
//! No allocation after [`CameraStage::new`], no panic on any frame or box.

use crate::fusion::camera::{camera_mass, CameraBpaConfig, CameraFeatures};
use crate::fusion::dst::Mass;
use crate::io::camera::{Frame as CameraFrame, PixelFormat, FRAME_SLOT_BYTES};
use crate::nn::Profile;
use crate::perception::camera::evidence::{
    box_rect, chain_code_curvature, glcm_contrast, sv_ratio, Rect,
};
use crate::perception::camera::registration::Camera;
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
        let (x0, y0) = (rect.x.min(self.width), rect.y.min(self.height));
        let (x1, y1) = (
            rect.x.saturating_add(rect.w).min(self.width),
            rect.y.saturating_add(rect.h).min(self.height),
        );
        if x1 <= x0 + 1 || y1 <= y0 + 1 {
            return None;
        }
        self.convert(x0, y0, x1, y1);
        self.object_mask(x0, y0, x1, y1);
        let img = RgbImage::new(&self.rgb, self.width, self.height).ok()?;
        let sv = sv_ratio(&img, rect, self.params.sv_ray).map(|s| s.ratio);
        let contrast = glcm_contrast(&img, rect);
        let curve = chain_code_curvature(&self.mask, self.width, self.height, rect);
        let f = CameraFeatures {
            sv_ratio: sv,
            glcm_contrast: contrast,
            mean_turn: curve.map(|c| c.mean_turn),
            parallel_share: curve.map(|c| c.parallel_share),
        };
        Some(f)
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

    /// The two-means object mask of `[x0, x1) × [y0, y1)` (see the module documentation).
    fn object_mask(&mut self, x0: usize, y0: usize, x1: usize, y1: usize) {
        let w = self.width;
        let px = |rgb: &[u8], x: usize, y: usize| -> [f32; 3] {
            let o = (y * w + x) * 3;
            match rgb.get(o..o + 3) {
                Some(p) => [f32::from(p[0]), f32::from(p[1]), f32::from(p[2])],
                None => [0.0; 3],
            }
        };
        let (cw, ch) = (x1 - x0, y1 - y0);
        let mut obj = [0.0f32; 4];
        let mut bg = [0.0f32; 4];
        for y in y0..y1 {
            for x in x0..x1 {
                let p = px(&self.rgb, x, y);
                let border = x == x0 || y == y0 || x + 1 == x1 || y + 1 == y1;
                let (dx, dy) = (x - x0, y - y0);
                let central = dx * 4 >= cw && dx * 4 < cw * 3 && dy * 4 >= ch && dy * 4 < ch * 3;
                let acc = if border {
                    &mut bg
                } else if central {
                    &mut obj
                } else {
                    continue;
                };
                for k in 0..3 {
                    acc[k] += p[k];
                }
                acc[3] += 1.0;
            }
        }
        let mean = |a: &[f32; 4]| {
            let n = a[3].max(1.0);
            [a[0] / n, a[1] / n, a[2] / n]
        };
        let (mut mo, mut mb) = (mean(&obj), mean(&bg));
        let d2 = |p: [f32; 3], m: [f32; 3]| {
            (p[0] - m[0]).powi(2) + (p[1] - m[1]).powi(2) + (p[2] - m[2]).powi(2)
        };
        for round in 0..2 {
            let mut so = [0.0f32; 4];
            let mut sb = [0.0f32; 4];
            for y in y0..y1 {
                for x in x0..x1 {
                    let p = px(&self.rgb, x, y);
                    let is_obj = d2(p, mo) < d2(p, mb);
                    if round == 1 {
                        self.mask[y * w + x] = u8::from(is_obj);
                    }
                    let s = if is_obj { &mut so } else { &mut sb };
                    for k in 0..3 {
                        s[k] += p[k];
                    }
                    s[3] += 1.0;
                }
            }
            if so[3] > 0.0 {
                mo = mean(&so);
            }
            if sb[3] > 0.0 {
                mb = mean(&sb);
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
