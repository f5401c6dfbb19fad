//! The beam geometry of a spinning sensor read from the frame itself: the vertical angle
//! between neighbouring rings near the horizon and the azimuth step between neighbouring
//! returns of one ring (issue 12: the hidden frames come from 32-, 40- and 64-beam sensors
//! the detector has never seen, and several of its rules depend on that spacing).
//!
//! **Vertical.** A ring of elevation `e` is a cone about the sensor: its returns satisfy
//! `(z − h) / ρ = tan e` whatever they hit, with `h` the sensor's height in the frame and
//! `ρ` the horizontal range. So a histogram of the slope `(z − h) / ρ` of the returns has one
//! narrow peak per ring — when `h` is right. The frame's origin need not be the sensor's
//! (Argoverse 2 is in the ego frame, the sensor ~1.6 m above it), so `h` is searched:
//! the candidate heights of the height band (−3.2 … +3.2 m, every 0.1 m, then every 0.02 m
//! about the best) are scored by the histogram's sharpness (Σ count², the peaks are
//! narrowest at the true height). The returns fed are the detector's *obstacle* points
//! (ground removed): with the road in, the height of the road itself wins (every ground
//! return then has slope 0). The peaks are found per 45° sector of azimuth (a thinned or
//! mixed frame may hold other rings in other directions), the gaps between neighbouring
//! peaks in the elevation band a pedestrian 10–25 m away occupies (−10° … +1° from the
//! sensor: feet to head) are pooled over the sectors, and their median is the vertical
//! step: robust to a missing ring (one double gap) and to uneven spacing (the HDL-64E's two
//! blocks, the VLP-32C's dense middle: the typical gap there).
//!
//! **Azimuth.** On the strongest ring (the highest peak), every return's azimuth is marked
//! in a bitmap of 0.01° cells; the median gap between neighbouring marks (up to 2°) is the
//! azimuth step. This needs every return of the ring, so it is a second pass over all the
//! points (only those on the ring compute an arctangent).
//!
//! "Unknown" (`None`) rather than garbage: fewer than [`MIN_SAMPLES`] returns in the band
//! and range, fewer than [`MIN_GAPS`] ring gaps, or a median outside 0.1–3°; the azimuth
//! step alone is `None` with fewer than [`MIN_GAPS`] gaps on its ring.
//!
//! Cost: an even stride subsample of at most [`SAMPLES`] returns (height, inverse range,
//! sector) into a caller's scratch; the height search runs on it (coarse to fine on 512,
//! 1024 and all samples); only when the azimuth step is asked for, one more pass over every
//! point marks the ring's azimuths (the detector's gates do not ask). No allocation; the histograms (8 × 264 `u16`)
//! and the azimuth bitmap (4.5 KB) live on the stack.

use crate::point::Point;

/// Most returns the height search and the histograms run on (an even stride subsample).
pub const SAMPLES: usize = 2048;
/// `u32` words of scratch [`estimate`] needs: three per sample.
pub const SCRATCH_LEN: usize = 3 * SAMPLES;
/// Fewest returns (in the range band and the slope band) for an estimate.
pub const MIN_SAMPLES: usize = 300;
/// Fewest ring gaps (pooled over the sectors) for a vertical estimate, and azimuth gaps for
/// an azimuth estimate.
pub const MIN_GAPS: u32 = 6;

/// Horizontal range band of the returns used (m): nearer, a few centimetres of a ring's
/// own thickness are a large slope; farther, few obstacle returns.
const RANGE_M: (f32, f32) = (4.0, 40.0);
/// Slope histogram: bins of 0.05° (in `tan`, near the horizon the same), from −11° to +2°.
const BIN: f32 = 0.000_872_67;
const SLOPE_LO: f32 = -0.194_38; // tan(−11°)
const BINS: usize = 264;
/// The band whose ring gaps count: −10° … +1° from the sensor.
const BAND: (f32, f32) = (-0.176_33, 0.017_455);
const SECTORS: usize = 8;
/// Azimuth bitmap: 0.01° cells over the full turn.
const AZ_CELLS: usize = 36_000;
const AZ_WORDS: usize = AZ_CELLS.div_ceil(64);
/// Widest azimuth gap counted (0.01° cells): 2°.
const AZ_MAX_GAP: usize = 200;

/// What [`estimate`] read from a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamGeometry {
    /// Height of the sensor (the rings' common apex) in the frame's coordinates (m).
    pub sensor_z_m: f32,
    /// Median vertical angle between neighbouring rings, −10° … +1° (degrees).
    pub vertical_step_deg: f32,
    /// Ring gaps the median was taken over.
    pub ring_gaps: u32,
    /// Median azimuth step between neighbouring returns of the strongest ring (degrees),
    /// `None` when too few were seen.
    pub azimuth_step_deg: Option<f32>,
    /// Returns the histograms held.
    pub samples: u32,
}

/// The sector (0–7, 45° each, counter-clockwise from +x) of a horizontal direction.
#[inline]
fn sector(x: f32, y: f32) -> u32 {
    let (ax, ay) = (libm::fabsf(x), libm::fabsf(y));
    let o = u32::from(ay > ax);
    match (x >= 0.0, y >= 0.0) {
        (true, true) => o,
        (false, true) => 3 - o,
        (false, false) => 4 + o,
        (true, false) => 7 - o,
    }
}

#[inline]
fn bin_of(z: f32, inv_r: f32, h: f32) -> Option<usize> {
    let f = ((z - h) * inv_r - SLOPE_LO) * (1.0 / BIN);
    (f >= 0.0 && f < BINS as f32).then_some(f as usize)
}

/// Σ count² of the slope histogram at sensor height `h` over every `stride`-th sample.
fn sharpness(samples: &[u32], h: f32, stride: usize) -> u64 {
    let mut hist = [0u16; BINS];
    for s in samples.chunks_exact(3).step_by(stride) {
        if let Some(b) = bin_of(f32::from_bits(s[0]), f32::from_bits(s[1]), h) {
            hist[b] = hist[b].saturating_add(1);
        }
    }
    hist.iter().map(|&c| u64::from(c) * u64::from(c)).sum()
}

/// Median of a histogram of `total` counts (index of the middle count).
fn median_index(hist: &[u16], total: u32) -> Option<usize> {
    if total == 0 {
        return None;
    }
    let half = total.div_ceil(2);
    let mut acc = 0u32;
    for (i, &c) in hist.iter().enumerate() {
        acc += u32::from(c);
        if acc >= half {
            return Some(i);
        }
    }
    None
}

/// The frame's beam geometry from `points` (any order; the caller passes the returns that
/// are not ground), `scratch` at least [`SCRATCH_LEN`] words; with `azimuth`, also the
/// azimuth step (one more pass over every point). `None`: too few returns or rings to tell.
pub fn estimate(points: &[Point], scratch: &mut [u32], azimuth: bool) -> Option<BeamGeometry> {
    run(points.len(), |k| points.get(k), scratch, azimuth)
}

/// [`estimate`] over `points[order[k]]` (the detector's obstacle-point list; an index out
/// of `points` is skipped).
pub fn estimate_indexed(
    points: &[Point],
    order: &[u32],
    scratch: &mut [u32],
    azimuth: bool,
) -> Option<BeamGeometry> {
    run(
        order.len(),
        |k| order.get(k).and_then(|&i| points.get(i as usize)),
        scratch,
        azimuth,
    )
}

fn run<'p>(
    count: usize,
    at: impl Fn(usize) -> Option<&'p Point>,
    scratch: &mut [u32],
    azimuth: bool,
) -> Option<BeamGeometry> {
    if scratch.len() < SCRATCH_LEN || count == 0 {
        return None;
    }
    // Pass 1: an even stride subsample of the returns in the range band.
    let stride = count.div_ceil(SAMPLES).max(1);
    let mut n = 0usize;
    for p in (0..count).step_by(stride).filter_map(&at) {
        if n == SAMPLES {
            break;
        }
        let r2 = p.x * p.x + p.y * p.y;
        if !(r2 >= RANGE_M.0 * RANGE_M.0 && r2 <= RANGE_M.1 * RANGE_M.1 && p.z.is_finite()) {
            continue;
        }
        let inv_r = 1.0 / libm::sqrtf(r2);
        scratch[3 * n] = p.z.to_bits();
        scratch[3 * n + 1] = inv_r.to_bits();
        scratch[3 * n + 2] = sector(p.x, p.y);
        n += 1;
    }
    if n < MIN_SAMPLES {
        return None;
    }
    let samples = &scratch[..3 * n];
    // The sensor's height: every 0.2 m over the height band on 512 samples, every 0.05 m
    // within 0.2 m of the best on 1024, every 0.01 m within 0.04 m of that on all.
    let mut h = 0.0f32;
    for (from, step, steps, take) in [
        (-3.2f32, 0.2f32, 32i32, 512usize),
        (-0.2, 0.05, 8, 1024),
        (-0.04, 0.01, 8, SAMPLES),
    ] {
        let stride = (n / take).max(1);
        let base = if steps == 32 { from } else { h + from };
        let mut best = (0u64, base);
        for k in 0..=steps {
            let c = base + step * k as f32;
            let s = sharpness(samples, c, stride);
            if s > best.0 {
                best = (s, c);
            }
        }
        h = best.1;
    }
    // Per-sector histograms at that height.
    let mut hist = [[0u16; BINS]; SECTORS];
    let mut in_band = 0usize;
    for s in samples.chunks_exact(3) {
        if let Some(b) = bin_of(f32::from_bits(s[0]), f32::from_bits(s[1]), h) {
            let row = &mut hist[(s[2] as usize) % SECTORS];
            row[b] = row[b].saturating_add(1);
            in_band += 1;
        }
    }
    if in_band < MIN_SAMPLES {
        return None;
    }
    // Peaks per sector (smoothed 1-2-1, sub-bin centroid); gaps between neighbours in the
    // band, pooled, in 0.01° cells up to 3°.
    let band = (
        ((BAND.0 - SLOPE_LO) / BIN) as usize,
        ((BAND.1 - SLOPE_LO) / BIN) as usize,
    );
    let mut gaps = [0u16; 301];
    let mut n_gaps = 0u32;
    let mut strongest = (0u32, 0.0f32);
    for row in &hist {
        let sm = |i: usize| u32::from(row[i - 1]) + 2 * u32::from(row[i]) + u32::from(row[i + 1]);
        let top = (band.0.max(1)..band.1.min(BINS - 1))
            .map(sm)
            .max()
            .unwrap_or(0);
        let floor = (top / 10).max(6);
        let mut prev: Option<f32> = None;
        for i in band.0.max(2)..band.1.min(BINS - 2) {
            let v = sm(i);
            if v < floor || v <= sm(i - 1) || v < sm(i + 1) {
                continue;
            }
            let (a, b, c) = (
                f32::from(row[i - 1]),
                f32::from(row[i]),
                f32::from(row[i + 1]),
            );
            let centre = i as f32 + (c - a) / (a + b + c).max(1.0) + 0.5;
            let e = libm::atanf(SLOPE_LO + centre * BIN).to_degrees();
            if v > strongest.0 {
                strongest = (v, centre);
            }
            if let Some(pe) = prev {
                let g = libm::roundf((e - pe) * 100.0) as usize;
                if g < gaps.len() {
                    gaps[g] += 1;
                    n_gaps += 1;
                }
            }
            prev = Some(e);
        }
    }
    if n_gaps < MIN_GAPS {
        return None;
    }
    let step = median_index(&gaps, n_gaps)? as f32 * 0.01;
    if !(0.1..=3.0).contains(&step) {
        return None;
    }
    if !azimuth {
        return Some(BeamGeometry {
            sensor_z_m: h,
            vertical_step_deg: step,
            ring_gaps: n_gaps,
            azimuth_step_deg: None,
            samples: in_band as u32,
        });
    }
    // Pass 2: the azimuths of the strongest ring's returns.
    let (lo, hi) = (
        SLOPE_LO + (strongest.1 - 1.0) * BIN,
        SLOPE_LO + (strongest.1 + 1.0) * BIN,
    );
    let mut bits = [0u64; AZ_WORDS];
    for p in (0..count).filter_map(&at) {
        let r2 = p.x * p.x + p.y * p.y;
        if !(r2 >= RANGE_M.0 * RANGE_M.0 && r2 <= RANGE_M.1 * RANGE_M.1) {
            continue;
        }
        let s = (p.z - h) / libm::sqrtf(r2);
        if !(s >= lo && s <= hi) {
            continue;
        }
        let a = (libm::atan2f(p.y, p.x).to_degrees() + 180.0) * 100.0;
        if a >= 0.0 {
            let c = (a as usize).min(AZ_CELLS - 1);
            bits[c / 64] |= 1 << (c % 64);
        }
    }
    let mut az_gaps = [0u16; AZ_MAX_GAP + 1];
    let mut n_az = 0u32;
    let mut last: Option<usize> = None;
    for (w, &word) in bits.iter().enumerate() {
        let mut b = word;
        while b != 0 {
            let c = w * 64 + b.trailing_zeros() as usize;
            b &= b - 1;
            if let Some(l) = last {
                let g = c - l;
                if g <= AZ_MAX_GAP {
                    az_gaps[g] += 1;
                    n_az += 1;
                }
            }
            last = Some(c);
        }
    }
    let azimuth_step_deg = (n_az >= MIN_GAPS)
        .then(|| median_index(&az_gaps, n_az))
        .flatten()
        .map(|g| g as f32 * 0.01);
    Some(BeamGeometry {
        sensor_z_m: h,
        vertical_step_deg: step,
        ring_gaps: n_gaps,
        azimuth_step_deg,
        samples: in_band as u32,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic spinning sensor at height `h` in the frame: `beams` rings evenly spaced by
    /// `step` degrees from `top` down, azimuth step `az` degrees, returns from walls at
    /// ranges that vary with azimuth (5–35 m), every `keep`-th return kept by a hash, range
    /// noise `noise` m.
    fn rings(
        h: f32,
        beams: usize,
        step: f32,
        top: f32,
        az: f32,
        keep: u32,
        noise: f32,
    ) -> Vec<Point> {
        let mut out = Vec::new();
        let mut seed = 12345u32;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            seed
        };
        let n_az = (360.0 / az) as usize;
        for b in 0..beams {
            let e = (top - step * b as f32).to_radians();
            for k in 0..n_az {
                if rnd() % keep != 0 {
                    continue;
                }
                let a = (k as f32 * az).to_radians();
                // A wall whose range steps with azimuth; the ground below it is not returned.
                let wall = 5.0 + 30.0 * ((k * 7 / n_az.max(1)) as f32 / 7.0);
                let r = wall + noise * ((rnd() % 2001) as f32 / 1000.0 - 1.0);
                let z = h + r * e.tan();
                if z < h - 1.8 {
                    continue; // would be below the ground 1.8 m under the sensor
                }
                out.push(Point::new(r * a.cos(), r * a.sin(), z, 0.0));
            }
        }
        out
    }

    fn est(pts: &[Point]) -> Option<BeamGeometry> {
        let mut scratch = vec![0u32; SCRATCH_LEN];
        estimate(pts, &mut scratch, true)
    }

    #[test]
    fn a_32_beam_sensor_at_1_33_degrees_in_the_sensor_frame() {
        let pts = rings(0.0, 32, 1.33, 10.67, 0.16, 2, 0.02);
        let g = est(&pts).expect("an estimate");
        assert!((g.vertical_step_deg - 1.33).abs() <= 0.15 * 1.33, "{g:?}");
        assert!(g.sensor_z_m.abs() <= 0.2, "{g:?}");
    }

    #[test]
    fn a_64_beam_sensor_at_0_4_degrees_in_an_ego_frame() {
        // Sensor 1.9 m above the frame's origin, 30 % of returns missing, 2 cm noise.
        let pts = rings(1.9, 64, 0.4, 2.0, 0.17, 3, 0.02);
        let g = est(&pts).expect("an estimate");
        assert!((g.vertical_step_deg - 0.4).abs() <= 0.15 * 0.4, "{g:?}");
        assert!((g.sensor_z_m - 1.9).abs() <= 0.2, "{g:?}");
    }

    #[test]
    fn the_azimuth_step_of_a_dense_ring() {
        let pts = rings(0.0, 32, 1.33, 10.67, 0.16, 1, 0.01);
        let g = est(&pts).expect("an estimate");
        let a = g.azimuth_step_deg.expect("an azimuth step");
        assert!((a - 0.16).abs() <= 0.15 * 0.16, "{g:?}");
    }

    #[test]
    fn too_few_points_are_unknown() {
        let pts = rings(0.0, 32, 1.33, 10.67, 0.16, 1, 0.01);
        let few: Vec<Point> = pts
            .iter()
            .step_by(pts.len() / 50)
            .take(50)
            .copied()
            .collect();
        assert_eq!(few.len(), 50);
        assert!(est(&few).is_none());
        assert!(est(&[]).is_none());
        // Scratch too short: unknown, no panic.
        assert!(estimate(&pts, &mut [0u32; 10], true).is_none());
    }

    #[test]
    fn non_finite_points_do_not_panic() {
        let mut pts = rings(0.0, 32, 1.33, 10.67, 0.16, 2, 0.02);
        for p in pts.iter_mut().step_by(7) {
            p.z = f32::NAN;
        }
        pts.push(Point::new(f32::INFINITY, 0.0, 0.0, 0.0));
        let g = est(&pts).expect("an estimate");
        assert!((g.vertical_step_deg - 1.33).abs() <= 0.2, "{g:?}");
    }
}
