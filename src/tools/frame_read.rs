//! One `x y z reflectance` frame file read into the frame budget, however many points the
//! sensor sent.
//!
//! A 128-beam sensor turns 262 144 returns a sweep (2048 columns) and a 64-beam one up to
//! about 180 000; the frame budget (`memory.toml [frame] max_points`) may hold fewer. The
//! records are read in blocks and only those the detector can use are stored: `keep` is the
//! detector's own crop (its grid's region of interest and margin, [`crate::perception::grid::
//! Binner::cell`]), so a point refused here is one the detector would have counted outside
//! its region anyway. When the kept points still outgrow the storage, the frame is thinned
//! evenly — every second stored point dropped and from then on one in twice as many kept —
//! instead of cut at the budget (which would lose a whole sector of the sweep). Every point
//! not stored is counted: non-finite, cropped, thinned.
//!
//! The file itself is bounded: more than [`READ_LIMIT_FRAMES`] × the budget in records is
//! refused as not one frame, so `/dev/zero` or an endless pipe ends with an error after a
//! bounded read.

use crate::point::{Point, XYZR_RECORD_LEN};
use anyhow::{bail, Context};
use std::io::Read;

/// A file may hold at most this many times the budget's points (records).
pub const READ_LIMIT_FRAMES: usize = 4;

/// Records read per block.
const BLOCK_RECORDS: usize = 4096;

/// What reading one frame did with its records.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameRead {
    /// Points stored (the frame to detect in is `storage[..stored]`).
    pub stored: usize,
    /// Records with a NaN or infinite value, dropped.
    pub non_finite: u32,
    /// Finite points `keep` refused (outside the detector's region), dropped.
    pub cropped: u32,
    /// Kept points dropped by the even thinning because the storage was full.
    pub thinned: u32,
    /// One in this many kept points was stored (1: none thinned).
    pub stride: u32,
}

/// Store the points of `reader`'s records that `keep` accepts in `storage`, thinning evenly
/// when they outgrow it ([module docs](self)). `name` is for messages.
///
/// # Errors
/// A read error, more than [`READ_LIMIT_FRAMES`] × `storage.len()` records, or a length that
/// is not a multiple of 16 bytes.
pub fn read_into(
    mut reader: impl Read,
    name: &str,
    reflectance_scale: f32,
    storage: &mut [Point],
    keep: impl Fn(&Point) -> bool,
) -> anyhow::Result<FrameRead> {
    let cap = storage.len();
    let limit = cap.max(1).saturating_mul(READ_LIMIT_FRAMES);
    let mut out = FrameRead {
        stride: 1,
        ..FrameRead::default()
    };
    let mut block = vec![0u8; BLOCK_RECORDS * XYZR_RECORD_LEN];
    let (mut filled, mut records, mut accepted) = (0usize, 0usize, 0u64);
    loop {
        let n = reader
            .read(&mut block[filled..])
            .with_context(|| format!("reading {name}"))?;
        filled += n;
        let whole = filled / XYZR_RECORD_LEN;
        if records + whole > limit {
            bail!(
                "{name}: more than {limit} records ({READ_LIMIT_FRAMES} × the frame budget, \
                 memory.toml [frame] max_points = {cap}): not one frame; refused after reading \
                 {} bytes",
                (records + whole) * XYZR_RECORD_LEN
            );
        }
        for r in block[..whole * XYZR_RECORD_LEN].chunks_exact(XYZR_RECORD_LEN) {
            let p = Point::from_xyzr_le(r, reflectance_scale);
            if !p.is_finite() {
                out.non_finite += 1;
                continue;
            }
            if !keep(&p) {
                out.cropped += 1;
                continue;
            }
            let k = accepted;
            accepted += 1;
            if k % u64::from(out.stride) != 0 {
                continue;
            }
            if out.stored == cap {
                if cap < 2 {
                    continue;
                }
                // Keep the even positions: the points kept one in `2 · stride`.
                for i in 1..cap.div_ceil(2) {
                    storage[i] = storage[2 * i];
                }
                out.stored = cap.div_ceil(2);
                out.stride *= 2;
                if k % u64::from(out.stride) != 0 {
                    continue;
                }
            }
            if let Some(s) = storage.get_mut(out.stored) {
                *s = p;
                out.stored += 1;
            }
        }
        records += whole;
        let rest = filled - whole * XYZR_RECORD_LEN;
        block.copy_within(whole * XYZR_RECORD_LEN..filled, 0);
        filled = rest;
        if n == 0 {
            break;
        }
    }
    if filled != 0 {
        bail!(
            "{name}: length {} is not a multiple of {XYZR_RECORD_LEN} bytes (x y z reflectance \
             float32)",
            records * XYZR_RECORD_LEN + filled
        );
    }
    out.thinned = u32::try_from(accepted - out.stored as u64).unwrap_or(u32::MAX);
    Ok(out)
}

/// [`read_into`] from a file, or from standard input when `path` is `-`.
///
/// # Errors
/// As [`read_into`], or the file cannot be opened.
pub fn read_path(
    path: &std::path::Path,
    reflectance_scale: f32,
    storage: &mut [Point],
    keep: impl Fn(&Point) -> bool,
) -> anyhow::Result<FrameRead> {
    if path.as_os_str() == "-" {
        read_into(
            std::io::stdin().lock(),
            "standard input",
            reflectance_scale,
            storage,
            keep,
        )
    } else {
        let f = std::fs::File::open(path).with_context(|| format!("reading {}", path.display()))?;
        read_into(
            std::io::BufReader::with_capacity(1 << 16, f),
            &path.display().to_string(),
            reflectance_scale,
            storage,
            keep,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bytes(points: &[[f32; 4]]) -> Vec<u8> {
        points
            .iter()
            .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
            .collect()
    }

    #[test]
    fn a_frame_within_the_budget_is_stored_whole_and_drops_are_counted() {
        let b = bytes(&[
            [1.0, 0.0, 0.0, 0.5],
            [f32::NAN, 0.0, 0.0, 0.5],
            [-5.0, 0.0, 0.0, 0.5],
            [2.0, 1.0, 0.0, 0.2],
        ]);
        let mut s = [Point::default(); 8];
        let r = read_into(&b[..], "t", 2.0, &mut s, |p| p.x >= 0.0).unwrap();
        assert_eq!(
            r,
            FrameRead {
                stored: 2,
                non_finite: 1,
                cropped: 1,
                thinned: 0,
                stride: 1
            }
        );
        assert_eq!(s[1], Point::new(2.0, 1.0, 0.0, 0.4));
    }

    #[test]
    fn an_oversized_frame_is_thinned_evenly_not_cut_at_the_budget() {
        // 60 kept points into 16 slots: one in four kept, spread over the whole sweep.
        let pts: Vec<[f32; 4]> = (0..60).map(|i| [i as f32, 0.0, 0.0, 0.0]).collect();
        let mut s = [Point::default(); 16];
        let r = read_into(&bytes(&pts)[..], "t", 1.0, &mut s, |_| true).unwrap();
        assert_eq!((r.stride, r.stored, r.thinned), (4, 15, 45));
        let xs: Vec<f32> = s[..r.stored].iter().map(|p| p.x).collect();
        let want: Vec<f32> = (0..60).step_by(4).map(|i| i as f32).collect();
        assert_eq!(xs, want);
        // An odd storage keeps its last even position too.
        let mut s = [Point::default(); 5];
        let r = read_into(&bytes(&pts[..7])[..], "t", 1.0, &mut s, |_| true).unwrap();
        let xs: Vec<f32> = s[..r.stored].iter().map(|p| p.x).collect();
        assert_eq!((r.stride, xs), (2, vec![0.0, 2.0, 4.0, 6.0]));
    }

    #[test]
    fn records_split_across_reads_are_joined_and_a_partial_record_is_an_error() {
        struct Trickle<'a>(&'a [u8]);
        impl Read for Trickle<'_> {
            fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
                let n = self.0.len().min(buf.len()).min(7);
                buf[..n].copy_from_slice(&self.0[..n]);
                self.0 = &self.0[n..];
                Ok(n)
            }
        }
        let pts: Vec<[f32; 4]> = (0..5).map(|i| [i as f32, 1.0, 2.0, 0.5]).collect();
        let b = bytes(&pts);
        let mut s = [Point::default(); 8];
        let r = read_into(Trickle(&b), "t", 1.0, &mut s, |_| true).unwrap();
        assert_eq!(r.stored, 5);
        assert_eq!(s[4], Point::new(4.0, 1.0, 2.0, 0.5));
        let e = read_into(Trickle(&b[..b.len() - 3]), "t", 1.0, &mut s, |_| true).unwrap_err();
        assert!(e.to_string().contains("not a multiple of 16"), "{e}");
    }

    #[test]
    fn more_records_than_the_read_limit_are_refused() {
        let pts = vec![[1.0f32, 0.0, 0.0, 0.0]; 4 * READ_LIMIT_FRAMES + 1];
        let mut s = [Point::default(); 4];
        let e = read_into(&bytes(&pts)[..], "t", 1.0, &mut s, |_| true).unwrap_err();
        assert!(e.to_string().contains("not one frame"), "{e}");
        let ok = vec![[1.0f32, 0.0, 0.0, 0.0]; 4 * READ_LIMIT_FRAMES];
        assert!(read_into(&bytes(&ok)[..], "t", 1.0, &mut s, |_| true).is_ok());
    }
}
