//! Camera–laser registration: the 3 × 4 projection from the laser (or vehicle) frame into
//! the image, its inverse onto a ground plane, the horizon, and a round-trip check.
//!
//! A [`Camera`] holds `M = K · [R | t]` (3 × 4) that maps a point `X` of the sensor frame to
//! the homogeneous pixel `(u w, v w, w) = M · (X, 1)`; the point is in front of the camera when
//! `w > 0`. It is built from a KITTI calibration file ([`Camera::from_kitti`]:
//! `M = P2 · R0_rect · Tr_velo_to_cam`, the two right factors padded to 4 × 4) or from
//! intrinsics and a mount pose ([`Camera::from_mount`], the vehicle configuration's camera
//! section). The left 3 × 3 block `A` of `M` must be invertible (any real camera); then the
//! camera centre is `C = −A⁻¹ b` and the ray through pixel `(u, v)` is `C + t A⁻¹ (u, v, 1)`,
//! `t > 0` in front, with `t` equal to the `w` of the points on it.
//!
//! Promises: no allocation, no panic on any input (non-finite or degenerate input gives
//! `None` or a [`CalibError`]), no clock.

/// A plane `n · X = d` in the sensor frame (`n` need not be unit length; `n` points up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Normal (pointing away from the ground, "up").
    pub n: [f32; 3],
    /// Offset: points on the plane satisfy `n · X = d`.
    pub d: f32,
}

impl Plane {
    /// The horizontal plane `z = height`.
    pub const fn horizontal(height: f32) -> Self {
        Self {
            n: [0.0, 0.0, 1.0],
            d: height,
        }
    }

    /// Signed height of `p` over the plane, in units of `|n|` (metres for a unit normal).
    #[inline]
    pub fn height_of(&self, p: [f32; 3]) -> f32 {
        self.n[0] * p[0] + self.n[1] * p[1] + self.n[2] * p[2] - self.d
    }
}

/// Why a calibration could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalibError {
    /// The KITTI file has no line with this key and enough numbers (`P2`, `R0_rect`,
    /// `Tr_velo_to_cam`).
    MissingKey(&'static str),
    /// A matrix entry or an intrinsic is not a finite number.
    NotFinite,
    /// The left 3 × 3 block of the projection is singular: no camera looks like this.
    Singular,
}

impl core::fmt::Display for CalibError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CalibError::MissingKey(k) => write!(
                f,
                "calibration has no `{k}` line with enough numbers (KITTI layout: `{k}: a b c ...`)"
            ),
            CalibError::NotFinite => f.write_str("calibration holds a NaN or infinite number"),
            CalibError::Singular => {
                f.write_str("the projection's 3x3 block is singular: not a pinhole camera")
            }
        }
    }
}

impl core::error::Error for CalibError {}

/// One pixel a point projects to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projected {
    /// Column (pixels, 0 at the left edge of the first pixel's centre).
    pub u: f32,
    /// Row (pixels, down).
    pub v: f32,
    /// Depth along the optical axis in the projection's units (`w`, > 0 in front).
    pub w: f32,
}

/// A calibrated pinhole camera seen from the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    m: [[f64; 4]; 3],
    a_inv: [[f64; 3]; 3],
    centre: [f64; 3],
    width: u32,
    height: u32,
}

fn det3(a: &[[f64; 3]; 3]) -> f64 {
    a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
}

fn inv3(a: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let det = det3(a);
    let scale = a.iter().flatten().fold(0.0f64, |s, v| s.max(v.abs()));
    if !det.is_finite() || scale == 0.0 || det.abs() <= 1e-12 * scale * scale * scale {
        return None;
    }
    let c =
        |r0: usize, c0: usize, r1: usize, c1: usize| a[r0][c0] * a[r1][c1] - a[r0][c1] * a[r1][c0];
    let inv = [
        [c(1, 1, 2, 2), -c(0, 1, 2, 2), c(0, 1, 1, 2)],
        [-c(1, 0, 2, 2), c(0, 0, 2, 2), -c(0, 0, 1, 2)],
        [c(1, 0, 2, 1), -c(0, 0, 2, 1), c(0, 0, 1, 1)],
    ];
    let mut out = [[0.0; 3]; 3];
    for (o, i) in out.iter_mut().zip(inv.iter()) {
        for (ov, iv) in o.iter_mut().zip(i.iter()) {
            *ov = iv / det;
        }
    }
    Some(out)
}

fn mul3(a: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [
        a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
        a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
        a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2],
    ]
}

/// Product of two 4 × 4 matrices.
fn mul4(a: &[[f64; 4]; 4], b: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut o = [[0.0; 4]; 4];
    for (r, row) in o.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = (0..4).map(|k| a[r][k] * b[k][c]).sum();
        }
    }
    o
}

/// The first `N` numbers after `key:` on a line of `text`, or `None`.
fn kitti_row<const N: usize>(text: &str, key: &str) -> Option<[f64; N]> {
    for line in text.lines() {
        let Some(rest) = line.trim_start().strip_prefix(key) else {
            continue;
        };
        let Some(rest) = rest.trim_start().strip_prefix(':') else {
            continue;
        };
        let mut out = [0.0f64; N];
        let mut n = 0;
        for tok in rest.split_whitespace() {
            if n == N {
                break;
            }
            out[n] = tok.parse::<f64>().ok()?;
            n += 1;
        }
        if n == N {
            return Some(out);
        }
    }
    None
}

impl Camera {
    /// A camera from its 3 × 4 projection and image size.
    ///
    /// # Errors
    /// [`CalibError::NotFinite`] for a NaN / infinite entry, [`CalibError::Singular`] when the
    /// left 3 × 3 block cannot be inverted.
    pub fn from_matrix(m: [[f64; 4]; 3], width: u32, height: u32) -> Result<Self, CalibError> {
        if m.iter().flatten().any(|v| !v.is_finite()) {
            return Err(CalibError::NotFinite);
        }
        let a = [
            [m[0][0], m[0][1], m[0][2]],
            [m[1][0], m[1][1], m[1][2]],
            [m[2][0], m[2][1], m[2][2]],
        ];
        let a_inv = inv3(&a).ok_or(CalibError::Singular)?;
        let b = [m[0][3], m[1][3], m[2][3]];
        let cb = mul3(&a_inv, b);
        Ok(Self {
            m,
            a_inv,
            centre: [-cb[0], -cb[1], -cb[2]],
            width,
            height,
        })
    }

    /// The left colour camera of a KITTI calibration file (`P2 · R0_rect · Tr_velo_to_cam`),
    /// mapping velodyne coordinates to pixels.
    ///
    /// # Errors
    /// [`CalibError::MissingKey`] when a line is missing or short, else as [`Camera::from_matrix`].
    pub fn from_kitti(text: &str, width: u32, height: u32) -> Result<Self, CalibError> {
        let p2: [f64; 12] = kitti_row(text, "P2").ok_or(CalibError::MissingKey("P2"))?;
        let r0: [f64; 9] = kitti_row(text, "R0_rect").ok_or(CalibError::MissingKey("R0_rect"))?;
        let tr: [f64; 12] =
            kitti_row(text, "Tr_velo_to_cam").ok_or(CalibError::MissingKey("Tr_velo_to_cam"))?;
        let mut p4 = [[0.0; 4]; 4];
        let mut r4 = [[0.0; 4]; 4];
        let mut t4 = [[0.0; 4]; 4];
        for r in 0..3 {
            for c in 0..4 {
                p4[r][c] = p2[r * 4 + c];
                t4[r][c] = tr[r * 4 + c];
            }
            for c in 0..3 {
                r4[r][c] = r0[r * 3 + c];
            }
        }
        r4[3][3] = 1.0;
        t4[3][3] = 1.0;
        let full = mul4(&mul4(&p4, &r4), &t4);
        Self::from_matrix([full[0], full[1], full[2]], width, height)
    }

    /// A camera from pinhole intrinsics (focal lengths and principal point in pixels) and its
    /// mount in the sensor (vehicle) frame: position `xyz` (m) and roll, pitch, yaw (degrees,
    /// about x, then y, then z; positive pitch tilts the view down) — the convention of the
    /// vehicle configuration. The camera looks along the mount's +x, image right is the
    /// mount's −y and image down its −z.
    ///
    /// # Errors
    /// As [`Camera::from_matrix`] (non-finite values, zero focal length).
    #[allow(clippy::too_many_arguments)]
    pub fn from_mount(
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        xyz: [f64; 3],
        rpy_deg: [f64; 3],
        width: u32,
        height: u32,
    ) -> Result<Self, CalibError> {
        let [r, p, y] = rpy_deg.map(|d| d.to_radians());
        let (sr, cr) = (libm::sin(r), libm::cos(r));
        let (sp, cp) = (libm::sin(p), libm::cos(p));
        let (sy, cy_) = (libm::sin(y), libm::cos(y));
        // Mount-to-vehicle rotation R = Rz(yaw) · Ry(pitch) · Rx(roll).
        let rot = [
            [cy_ * cp, cy_ * sp * sr - sy * cr, cy_ * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy_ * cr, sy * sp * cr - cy_ * sr],
            [-sp, cp * sr, cp * cr],
        ];
        // Optical frame (x right, y down, z forward) from the mount frame (x fwd, y left, z up).
        let opt_from_mount = [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]];
        // Vehicle-to-optical: opt_from_mount · Rᵀ, translation −(that) · xyz.
        let mut r_vo = [[0.0f64; 3]; 3];
        for (i, row) in r_vo.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| opt_from_mount[i][k] * rot[j][k]).sum();
            }
        }
        let t = mul3(&r_vo, xyz).map(|v| -v);
        let k = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]];
        let mut m = [[0.0f64; 4]; 3];
        for (i, row) in m.iter_mut().enumerate() {
            for j in 0..3 {
                row[j] = (0..3).map(|q| k[i][q] * r_vo[q][j]).sum();
            }
            row[3] = (0..3).map(|q| k[i][q] * t[q]).sum();
        }
        Self::from_matrix(m, width, height)
    }

    /// Image width (pixels).
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Image height (pixels).
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The camera centre in the sensor frame.
    pub fn centre(&self) -> [f32; 3] {
        self.centre.map(|v| v as f32)
    }

    /// The 3 × 4 projection.
    pub fn matrix(&self) -> &[[f64; 4]; 3] {
        &self.m
    }

    /// Project a sensor-frame point; `None` behind the camera (`w ≤ 0`) or for non-finite input.
    /// The pixel may lie outside the image ([`Camera::pixel_index`] checks).
    #[inline]
    pub fn project(&self, p: [f32; 3]) -> Option<Projected> {
        let x = [p[0] as f64, p[1] as f64, p[2] as f64];
        let h = |r: &[f64; 4]| r[0] * x[0] + r[1] * x[1] + r[2] * x[2] + r[3];
        let w = h(&self.m[2]);
        let in_front = w > 1e-6 && w.is_finite();
        if !in_front {
            return None;
        }
        let u = h(&self.m[0]) / w;
        let v = h(&self.m[1]) / w;
        (u.is_finite() && v.is_finite()).then_some(Projected {
            u: u as f32,
            v: v as f32,
            w: w as f32,
        })
    }

    /// Row-major index of the pixel holding `(u, v)` (nearest pixel centre), `None` outside.
    #[inline]
    pub fn pixel_index(&self, u: f32, v: f32) -> Option<usize> {
        let (c, r) = (libm::floorf(u + 0.5), libm::floorf(v + 0.5));
        if c >= 0.0 && r >= 0.0 && c < self.width as f32 && r < self.height as f32 {
            Some(r as usize * self.width as usize + c as usize)
        } else {
            None
        }
    }

    /// The direction of the ray through pixel `(u, v)` (`A⁻¹ (u, v, 1)`, not unit length:
    /// the point at parameter `t` has depth `w = t`).
    #[inline]
    pub fn ray(&self, u: f32, v: f32) -> [f32; 3] {
        mul3(&self.a_inv, [u as f64, v as f64, 1.0]).map(|x| x as f32)
    }

    /// The point at depth `w` on the ray through `(u, v)`.
    pub fn unproject(&self, u: f32, v: f32, w: f32) -> [f32; 3] {
        let d = mul3(&self.a_inv, [u as f64, v as f64, 1.0]);
        let w = w as f64;
        [
            (self.centre[0] + w * d[0]) as f32,
            (self.centre[1] + w * d[1]) as f32,
            (self.centre[2] + w * d[2]) as f32,
        ]
    }

    /// Where the ray through `(u, v)` meets `plane` in front of the camera, `None` when it
    /// runs parallel to it or meets it behind (pixels above the horizon).
    pub fn to_plane(&self, u: f32, v: f32, plane: &Plane) -> Option<[f32; 3]> {
        let d = mul3(&self.a_inv, [u as f64, v as f64, 1.0]);
        let n = plane.n.map(|x| x as f64);
        let nd = n[0] * d[0] + n[1] * d[1] + n[2] * d[2];
        let nc = n[0] * self.centre[0] + n[1] * self.centre[1] + n[2] * self.centre[2];
        let t = (plane.d as f64 - nc) / nd;
        if !t.is_finite() || t <= 0.0 {
            return None;
        }
        Some([
            (self.centre[0] + t * d[0]) as f32,
            (self.centre[1] + t * d[1]) as f32,
            (self.centre[2] + t * d[2]) as f32,
        ])
    }

    /// The horizon of `plane`: coefficients `(a, b, c)` such that a pixel `(u, v)` looks at
    /// the plane in front of the camera exactly when `a u + b v + c > 0` (the camera above
    /// the plane; for a camera below it the sides swap, as they should). `None` for a
    /// degenerate plane (zero normal) or a camera on the plane.
    pub fn horizon(&self, plane: &Plane) -> Option<[f32; 3]> {
        let n = plane.n.map(|x| x as f64);
        // l = A⁻ᵀ n: n · A⁻¹ p = l · p.
        let l = [
            self.a_inv[0][0] * n[0] + self.a_inv[1][0] * n[1] + self.a_inv[2][0] * n[2],
            self.a_inv[0][1] * n[0] + self.a_inv[1][1] * n[1] + self.a_inv[2][1] * n[2],
            self.a_inv[0][2] * n[0] + self.a_inv[1][2] * n[1] + self.a_inv[2][2] * n[2],
        ];
        let nc = n[0] * self.centre[0] + n[1] * self.centre[1] + n[2] * self.centre[2];
        // A ray meets the plane in front when (d − n·C) / (n·d) > 0, i.e. sign(l·p) = sign(d − n·C).
        let s = plane.d as f64 - nc;
        if s == 0.0 || !s.is_finite() || l.iter().all(|v| *v == 0.0) {
            return None;
        }
        let sign = if s > 0.0 { 1.0 } else { -1.0 };
        Some([
            (l[0] * sign) as f32,
            (l[1] * sign) as f32,
            (l[2] * sign) as f32,
        ])
    }

    /// The first row at column `u` whose pixels look at `plane` in front of the camera
    /// (rows below it all do, for an upright camera), clamped to `0..=height`.
    pub fn horizon_row(&self, plane: &Plane, u: f32) -> u32 {
        let Some([a, b, c]) = self.horizon(plane) else {
            return self.height;
        };
        if b <= 0.0 {
            // Not an upright camera: ground is not "below" in rows; report no ground rows.
            return self.height;
        }
        let v = -(a * u + c) / b;
        let r = libm::floorf(v) + 1.0;
        if r.is_nan() || r <= 0.0 {
            0
        } else if r >= self.height as f32 {
            self.height
        } else {
            r as u32
        }
    }
}

/// The result of a registration round trip.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reprojection {
    /// Points / cells that projected into the image and were checked.
    pub checked: u32,
    /// Mean 3-D error of point → pixel → back onto its ray at its depth (m).
    pub mean_point_m: f32,
    /// Largest such error (m).
    pub max_point_m: f32,
    /// Mean pixel error of cell centre → plane pixel → plane → pixel again.
    pub mean_px: f32,
    /// Largest such pixel error.
    pub max_px: f32,
}

/// Round-trip check of a registration: every point of `points` in front of the camera and
/// inside the image is projected, lifted back at its depth and compared (metres), and every
/// point is then dropped onto `plane` along its ray and projected again (pixels). A correct,
/// well-conditioned calibration gives errors at float rounding; a singular or corrupted
/// matrix, a wrong inverse or a plane the rays cannot meet shows up here.
pub fn reprojection_error(
    camera: &Camera,
    points: impl Iterator<Item = [f32; 3]>,
    plane: &Plane,
) -> Reprojection {
    let mut r = Reprojection::default();
    let (mut sum_m, mut sum_px, mut n_px) = (0.0f64, 0.0f64, 0u32);
    for p in points {
        let Some(q) = camera.project(p) else { continue };
        if camera.pixel_index(q.u, q.v).is_none() {
            continue;
        }
        let back = camera.unproject(q.u, q.v, q.w);
        let e = libm::sqrtf(
            (back[0] - p[0]) * (back[0] - p[0])
                + (back[1] - p[1]) * (back[1] - p[1])
                + (back[2] - p[2]) * (back[2] - p[2]),
        );
        r.checked += 1;
        sum_m += e as f64;
        r.max_point_m = r.max_point_m.max(e);
        if let Some(g) = camera.to_plane(q.u, q.v, plane) {
            if let Some(q2) = camera.project(g) {
                let e = libm::sqrtf((q2.u - q.u) * (q2.u - q.u) + (q2.v - q.v) * (q2.v - q.v));
                sum_px += e as f64;
                n_px += 1;
                r.max_px = r.max_px.max(e);
            }
        }
    }
    if r.checked > 0 {
        r.mean_point_m = (sum_m / r.checked as f64) as f32;
    }
    if n_px > 0 {
        r.mean_px = (sum_px / n_px as f64) as f32;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    /// f = 100, principal point (50, 40), camera at the origin looking along +x, 1.5 m up.
    fn simple() -> Camera {
        Camera::from_mount(100.0, 100.0, 50.0, 40.0, [0.0, 0.0, 1.5], [0.0; 3], 100, 80).unwrap()
    }

    #[test]
    fn hand_computed_projection() {
        let c = simple();
        // Point 10 m ahead, 1 m left, on the ground (z = 0): optical (x, y, z) = (-1, 1.5, 10)
        // → u = 100 · (−1)/10 + 50 = 40, v = 100 · 1.5/10 + 40 = 55, w = 10.
        let q = c.project([10.0, 1.0, 0.0]).unwrap();
        assert!(
            (q.u - 40.0).abs() < 1e-4 && (q.v - 55.0).abs() < 1e-4 && (q.w - 10.0).abs() < 1e-4,
            "{q:?}"
        );
        // Behind the camera: no pixel.
        assert!(c.project([-1.0, 0.0, 0.0]).is_none());
        assert_eq!(c.pixel_index(40.0, 55.0), Some(55 * 100 + 40));
        assert_eq!(c.pixel_index(-0.6, 3.0), None);
        assert_eq!(c.pixel_index(99.6, 3.0), None);
    }

    #[test]
    fn ground_plane_round_trip_and_horizon() {
        let c = simple();
        let g = Plane::horizontal(0.0);
        // Pixel (40, 55) looks at (10, 1, 0).
        let p = c.to_plane(40.0, 55.0, &g).unwrap();
        assert!(
            (p[0] - 10.0).abs() < 1e-4 && (p[1] - 1.0).abs() < 1e-4 && p[2].abs() < 1e-4,
            "{p:?}"
        );
        // The horizon of a level camera is the principal row 40: row 41 is the first ground row.
        assert_eq!(c.horizon_row(&g, 10.0), 41);
        assert!(
            c.to_plane(50.0, 39.0, &g).is_none(),
            "above the horizon meets no ground"
        );
        // A 10° down-tilt lowers... raises the horizon in the image: v_h = 40 − 100 tan 10°.
        let t = Camera::from_mount(
            100.0,
            100.0,
            50.0,
            40.0,
            [0.0, 0.0, 1.5],
            [0.0, 10.0, 0.0],
            100,
            80,
        )
        .unwrap();
        let vh = 40.0 - 100.0 * libm::tan(10f64.to_radians());
        assert_eq!(t.horizon_row(&g, 50.0), (libm::floor(vh) + 1.0) as u32);
    }

    #[test]
    fn round_trip_check_reports_rounding_only() {
        let c = simple();
        let g = Plane::horizontal(0.0);
        let pts = (0..200).map(|i| [5.0 + i as f32 * 0.2, (i % 7) as f32 - 3.0, 0.0]);
        let r = reprojection_error(&c, pts, &g);
        assert!(r.checked > 100);
        assert!(r.max_point_m < 1e-3 && r.max_px < 1e-2, "{r:?}");
    }

    #[test]
    fn kitti_file_parses_and_bad_files_are_refused() {
        let text = "P2: 700 0 600 45 0 700 180 -0.3 0 0 1 0.005\nR0_rect: 1 0 0 0 1 0 0 0 1\n\
                    Tr_velo_to_cam: 0 -1 0 0 0 0 -1 0 1 0 0 0\n";
        let c = Camera::from_kitti(text, 1242, 375).unwrap();
        // Velodyne (10, 0, 0) → camera (0, 0, 10) → u = (600·10 + 45)/(10 + 0.005).
        let q = c.project([10.0, 0.0, 0.0]).unwrap();
        assert!((q.u - 6045.0 / 10.005).abs() < 1e-3, "{q:?}");
        assert_eq!(
            Camera::from_kitti("R0_rect: 1 0 0 0 1 0 0 0 1\n", 10, 10),
            Err(CalibError::MissingKey("P2"))
        );
        let short = text.replace(
            "Tr_velo_to_cam: 0 -1 0 0 0 0 -1 0 1 0 0 0",
            "Tr_velo_to_cam: 0 -1",
        );
        assert_eq!(
            Camera::from_kitti(&short, 10, 10),
            Err(CalibError::MissingKey("Tr_velo_to_cam"))
        );
        let nan = text.replace("P2: 700", "P2: NaN");
        assert_eq!(Camera::from_kitti(&nan, 10, 10), Err(CalibError::NotFinite));
        assert_eq!(
            Camera::from_matrix([[0.0; 4]; 3], 10, 10),
            Err(CalibError::Singular)
        );
    }
}
