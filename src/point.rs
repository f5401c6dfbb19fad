//! Points and the fixed-capacity frame they arrive in.
//!
//! A [`Frame`] runs on a slice the caller provides (capacity
//! [`crate::config::budget::FRAME_MAX_POINTS`] in the product). Pushing never panics: a point
//! with a NaN or infinite coordinate, or one past the capacity, is refused and counted.

/// One LiDAR return in the vehicle frame (x forward, y left, z up, metres; reflectance 0–1).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct Point {
    /// Forward (m).
    pub x: f32,
    /// Left (m).
    pub y: f32,
    /// Up (m).
    pub z: f32,
    /// Reflectance, KITTI scale 0–1.
    pub reflectance: f32,
}

impl Point {
    /// A point from its four components.
    pub const fn new(x: f32, y: f32, z: f32, reflectance: f32) -> Self {
        Self {
            x,
            y,
            z,
            reflectance,
        }
    }

    /// The point of one little-endian float32 `x y z reflectance` record (KITTI velodyne
    /// layout), reflectance multiplied by `reflectance_scale`; bytes past the first 16 are
    /// ignored and missing ones read as zero, so no slice length can make it panic.
    #[inline]
    pub fn from_xyzr_le(record: &[u8], reflectance_scale: f32) -> Self {
        let f = |i: usize| {
            let mut b = [0u8; 4];
            for (k, v) in b.iter_mut().enumerate() {
                *v = record.get(i + k).copied().unwrap_or(0);
            }
            f32::from_le_bytes(b)
        };
        Point::new(f(0), f(4), f(8), f(12) * reflectance_scale)
    }

    /// True when all four components are finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.x.is_finite()
            && self.y.is_finite()
            && self.z.is_finite()
            && self.reflectance.is_finite()
    }

    /// Horizontal range from the vehicle-frame origin (m).
    #[inline]
    pub fn range_xy(&self) -> f32 {
        libm::sqrtf(self.x * self.x + self.y * self.y)
    }
}

/// Why a point was not stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Drop {
    /// A coordinate or the reflectance was NaN or infinite.
    NonFinite,
    /// The frame was already full.
    Overflow,
}

impl core::fmt::Display for Drop {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Drop::NonFinite => {
                f.write_str("point refused: a coordinate or the reflectance is NaN or infinite")
            }
            Drop::Overflow => {
                f.write_str("point refused: the frame is full (memory.toml [frame] max_points)")
            }
        }
    }
}

impl core::error::Error for Drop {}

/// Counts of points refused by a [`Frame`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameDrops {
    /// Points with a NaN or infinite component.
    pub non_finite: u32,
    /// Points past the frame's capacity (the frame is truncated).
    pub overflow: u32,
}

/// A frame of points on caller-provided storage.
pub struct Frame<'a> {
    points: &'a mut [Point],
    len: usize,
    drops: FrameDrops,
}

/// Size of one little-endian `x y z reflectance` float32 record (KITTI velodyne layout).
pub const XYZR_RECORD_LEN: usize = 16;

impl<'a> Frame<'a> {
    /// An empty frame whose capacity is `storage.len()`.
    pub fn new(storage: &'a mut [Point]) -> Self {
        Self {
            points: storage,
            len: 0,
            drops: FrameDrops::default(),
        }
    }

    /// Empty the frame and its drop counters, keeping the storage.
    pub fn clear(&mut self) {
        self.len = 0;
        self.drops = FrameDrops::default();
    }

    /// Capacity in points.
    pub fn capacity(&self) -> usize {
        self.points.len()
    }

    /// Number of stored points.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no point is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Points refused since the last [`Frame::clear`].
    pub fn drops(&self) -> FrameDrops {
        self.drops
    }

    /// The stored points.
    pub fn points(&self) -> &[Point] {
        &self.points[..self.len]
    }

    /// Store a point.
    ///
    /// # Errors
    /// [`Drop::NonFinite`] or [`Drop::Overflow`]; either is also counted in [`Frame::drops`].
    pub fn push(&mut self, p: Point) -> Result<(), Drop> {
        if !p.is_finite() {
            self.drops.non_finite += 1;
            return Err(Drop::NonFinite);
        }
        match self.points.get_mut(self.len) {
            Some(slot) => {
                *slot = p;
                self.len += 1;
                Ok(())
            }
            None => {
                self.drops.overflow += 1;
                Err(Drop::Overflow)
            }
        }
    }

    /// Append little-endian float32 `x y z reflectance` records (KITTI velodyne layout),
    /// multiplying reflectance by `reflectance_scale`. Refused points are counted; a
    /// trailing partial record is ignored and its byte count returned.
    pub fn extend_from_xyzr_le(&mut self, bytes: &[u8], reflectance_scale: f32) -> usize {
        let mut records = bytes.chunks_exact(XYZR_RECORD_LEN);
        for r in &mut records {
            let _ = self.push(Point::from_xyzr_le(r, reflectance_scale));
        }
        records.remainder().len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn push_counts_non_finite_and_overflow() {
        let mut storage = [Point::default(); 2];
        let mut f = Frame::new(&mut storage);
        assert_eq!(
            f.push(Point::new(f32::NAN, 0.0, 0.0, 0.0)),
            Err(Drop::NonFinite)
        );
        assert_eq!(
            f.push(Point::new(0.0, f32::INFINITY, 0.0, 0.0)),
            Err(Drop::NonFinite)
        );
        assert!(f.push(Point::new(1.0, 2.0, 3.0, 0.5)).is_ok());
        assert!(f.push(Point::new(1.0, 2.0, 3.0, 0.5)).is_ok());
        assert_eq!(f.push(Point::new(1.0, 2.0, 3.0, 0.5)), Err(Drop::Overflow));
        assert_eq!(f.len(), 2);
        assert_eq!(
            f.drops(),
            FrameDrops {
                non_finite: 2,
                overflow: 1
            }
        );
        f.clear();
        assert!(f.is_empty());
        assert_eq!(f.drops(), FrameDrops::default());
    }

    #[test]
    fn xyzr_records_decode_and_remainder_is_reported() {
        let mut bytes = [0u8; 35];
        for (i, v) in [1.0f32, -2.0, 0.5, 200.0].iter().enumerate() {
            bytes[i * 4..i * 4 + 4].copy_from_slice(&v.to_le_bytes());
        }
        bytes[16..20].copy_from_slice(&f32::NAN.to_le_bytes());
        let mut storage = [Point::default(); 4];
        let mut f = Frame::new(&mut storage);
        let rest = f.extend_from_xyzr_le(&bytes, 1.0 / 255.0);
        assert_eq!(rest, 3);
        assert_eq!(f.len(), 1);
        assert_eq!(f.drops().non_finite, 1);
        let p = f.points()[0];
        assert_eq!((p.x, p.y, p.z), (1.0, -2.0, 0.5));
        assert!((p.reflectance - 200.0 / 255.0).abs() < 1e-6);
    }
}
