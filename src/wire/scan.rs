//! The fixed-size scan record every SICK decoder fills, and its conversion to points.
//!
//! A [`Scan`] holds one scan (one layer of one revolution) of any SICK scanner this crate
//! reads: LMS2xx `B0` replies ([`crate::wire::lms2xx`]) and `LMDscandata` telegrams in CoLa-A or
//! CoLa-B ([`crate::wire::cola`]). Its capacity comes from `memory.toml` `[scan]`:
//! [`MAX_POINTS`] points per echo, [`MAX_ECHOES`] echoes, [`MAX_ENCODERS`] encoder blocks and
//! [`MAX_LABEL_BYTES`] bytes of device name / comment. It is a plain value (no pointers), so a
//! reader thread can fill one in a queue slot and hand the slot over.
//!
//! Units: ranges in millimetres (`0` = no return), angles in 1/10000 degree in SICK's
//! convention (90° straight ahead, counter-clockwise seen from above), frequencies in 1/100 Hz
//! or Hz as named, device times in microseconds of the device's own clock.
//!
//! Promise: no accessor panics whatever the field values; slices are cut to
//! `min(len, MAX_POINTS)`. [`Scan::clear`] resets every counter and length so a reused slot
//! never shows the previous scan's points.
#![deny(unsafe_code)]

use crate::config::budget;
use crate::point::{Drop, Frame, Point};

/// Points per echo a scan holds (`memory.toml` `[scan] max_scan_points`).
pub const MAX_POINTS: usize = budget::SCAN_MAX_SCAN_POINTS;
/// Echoes per point a scan holds (`memory.toml` `[scan] max_echoes`).
pub const MAX_ECHOES: usize = budget::SCAN_MAX_ECHOES;
/// Encoder blocks a scan keeps (`memory.toml` `[scan] max_encoders`).
pub const MAX_ENCODERS: usize = budget::SCAN_MAX_ENCODERS;
/// Bytes kept of a trailer name or comment (`memory.toml` `[scan] max_label_bytes`).
pub const MAX_LABEL_BYTES: usize = budget::SCAN_MAX_LABEL_BYTES;

/// Size in bytes of one [`Scan`] (region `scan` of `memory.toml`).
pub const SCAN_BYTES: usize = core::mem::size_of::<Scan>();

// A scan record must fit its memory.toml region.
const _: () = assert!(SCAN_BYTES <= budget::SCAN_BUDGET_BYTES);

/// One degree in the angle unit of a scan (1/10000°).
pub const ANGLE_UNITS_PER_DEG: i32 = 10_000;

/// Per-point flags of the first echo (LMS2xx measured-value bits and special values).
pub mod flags {
    /// No echo / measurement invalid (LMS2xx 0x1FFF).
    pub const NO_ECHO: u16 = 1 << 0;
    /// The receiver was dazzled (LMS2xx 0x1FFE, or the dazzle bit).
    pub const DAZZLED: u16 = 1 << 1;
    /// Operand overflow (LMS2xx 0x1FFD).
    pub const OVERFLOW: u16 = 1 << 2;
    /// Signal-to-noise ratio too low (LMS2xx 0x1FFB).
    pub const LOW_SNR: u16 = 1 << 3;
    /// Error reading the channel (LMS2xx 0x1FFA).
    pub const CHANNEL_ERROR: u16 = 1 << 4;
    /// Value above the maximum range (LMS2xx 0x1FF7).
    pub const ABOVE_MAX: u16 = 1 << 5;
    /// The point lies in protective field A.
    pub const FIELD_A: u16 = 1 << 8;
    /// The point lies in field B.
    pub const FIELD_B: u16 = 1 << 9;
    /// The point lies in field C.
    pub const FIELD_C: u16 = 1 << 10;
    /// Any of these flags means the range is not a measurement (it is stored as 0).
    pub const INVALID: u16 = NO_ECHO | DAZZLED | OVERFLOW | LOW_SNR | CHANNEL_ERROR | ABOVE_MAX;
}

/// Which wire format a scan came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Source {
    /// No scan decoded into this record yet.
    #[default]
    None,
    /// LMS2xx `B0` reply over RS-232/RS-422.
    Lms2xx,
    /// `LMDscandata` in CoLa-A (ASCII).
    ColaA,
    /// `LMDscandata` in CoLa-B (binary).
    ColaB,
}

/// One encoder block of `LMDscandata`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Encoder {
    /// Encoder position in ticks.
    pub position: u32,
    /// Encoder speed in ticks per millimetre.
    pub speed: u16,
}

/// The optional time block of the `LMDscandata` trailer (the device's real-time clock).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DeviceTime {
    /// Year (e.g. 1970 on a device whose clock was never set).
    pub year: u16,
    /// Month 1–12.
    pub month: u8,
    /// Day 1–31.
    pub day: u8,
    /// Hour 0–23.
    pub hour: u8,
    /// Minute 0–59.
    pub minute: u8,
    /// Second 0–59.
    pub second: u8,
    /// Microseconds within the second.
    pub micros: u32,
}

/// The optional position block of the `LMDscandata` trailer.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Position {
    /// X, Y, Z position of the device.
    pub xyz: [f32; 3],
    /// Rotation about X, Y, Z.
    pub rotation: [f32; 3],
    /// Rotation type code.
    pub rotation_type: u8,
    /// Whether the device transmits its name (flag as sent).
    pub transmits_name: u8,
}

/// The optional event block of the `LMDscandata` trailer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ScanEvent {
    /// Event type, 4 ASCII characters (e.g. `FDIN`).
    pub kind: [u8; 4],
    /// Encoder position at the event.
    pub encoder_position: u32,
    /// Time of the event (µs, device clock).
    pub time_us: u32,
    /// Angle of the event (1/10000°).
    pub angle: i32,
}

/// A short byte string from the trailer (device name, comment), truncated to
/// [`MAX_LABEL_BYTES`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Label {
    bytes: [u8; MAX_LABEL_BYTES],
    len: u8,
    truncated: bool,
}

impl Default for Label {
    fn default() -> Self {
        Self::EMPTY
    }
}

impl Label {
    /// The empty label.
    pub const EMPTY: Label = Label {
        bytes: [0; MAX_LABEL_BYTES],
        len: 0,
        truncated: false,
    };

    /// A label holding the first [`MAX_LABEL_BYTES`] bytes of `src`.
    pub fn new(src: &[u8]) -> Self {
        let mut l = Self::EMPTY;
        let n = src.len().min(MAX_LABEL_BYTES);
        if let (Some(dst), Some(s)) = (l.bytes.get_mut(..n), src.get(..n)) {
            dst.copy_from_slice(s);
        }
        l.len = n as u8;
        l.truncated = src.len() > MAX_LABEL_BYTES;
        l
    }

    /// The stored bytes.
    pub fn as_bytes(&self) -> &[u8] {
        self.bytes.get(..self.len as usize).unwrap_or(&[])
    }

    /// True when the device sent more bytes than were kept.
    pub fn is_truncated(&self) -> bool {
        self.truncated
    }

    /// True when no byte is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// Everything about a scan except its per-point arrays. Small and `Copy`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ScanHeader {
    /// Wire format the scan came from.
    pub source: Source,
    /// `LMDscandata` version number (LMS2xx: 0).
    pub version: u16,
    /// Device number (CoLa; LMS2xx: the reply address without bit 7).
    pub device_number: u16,
    /// Serial number (CoLa; LMS2xx: 0).
    pub serial: u32,
    /// Device status bytes (CoLa: as sent, `00 00` ok; LMS2xx: `[0, status byte]`).
    pub device_status: [u8; 2],
    /// Telegram counter (CoLa; LMS2xx: telegram index when the device sends one).
    pub telegram_counter: u16,
    /// Scan counter (CoLa; LMS2xx: scan index when the device sends one).
    pub scan_counter: u16,
    /// Device time since start-up when the scan began (µs).
    pub time_since_startup_us: u32,
    /// Device time when the scan was transmitted (µs).
    pub transmission_time_us: u32,
    /// Digital input status bytes.
    pub input_status: [u8; 2],
    /// Digital output status bytes.
    pub output_status: [u8; 2],
    /// Layer (elevation) angle in 1/100° (MRS1xxx; 0 on single-layer devices).
    pub layer_angle_cdeg: i16,
    /// Scan frequency in 1/100 Hz.
    pub scan_frequency_chz: u32,
    /// Measurement (shot) frequency in Hz, normalised (firmware that sends ×100 is divided).
    pub measurement_frequency_hz: u32,
    /// Number of encoder blocks the device announced (only [`MAX_ENCODERS`] are kept).
    pub encoder_count: u16,
    /// The first encoder blocks.
    pub encoders: [Encoder; MAX_ENCODERS],
    /// Angle of the first point (1/10000°).
    pub start_angle: i32,
    /// Angular step between points (1/10000°).
    pub angle_step: i32,
    /// Channel scale factor of the first distance channel as sent.
    pub range_scale: f32,
    /// Full-scale reflectivity value (255 for 8-bit RSSI, 65535 for 16-bit, 7 for LMS2xx
    /// reflector levels); 0 when no reflectivity was sent.
    pub reflectivity_full_scale: u16,
    /// Channels the decoder did not store (unknown names, `VANG`, excess echoes).
    pub ignored_channels: u8,
    /// LMS2xx partial-scan offset in quarter degrees (`None` for a full scan).
    pub partial_offset_qdeg: Option<u8>,
    /// Optional position block.
    pub position: Option<Position>,
    /// Optional device name (may contain spaces).
    pub name: Label,
    /// Optional comment.
    pub comment: Label,
    /// Optional device real-time clock stamp.
    pub time: Option<DeviceTime>,
    /// Optional event block.
    pub event: Option<ScanEvent>,
}

impl ScanHeader {
    /// The header of an empty scan (all zero, no optional blocks).
    pub const EMPTY: ScanHeader = ScanHeader {
        source: Source::None,
        version: 0,
        device_number: 0,
        serial: 0,
        device_status: [0; 2],
        telegram_counter: 0,
        scan_counter: 0,
        time_since_startup_us: 0,
        transmission_time_us: 0,
        input_status: [0; 2],
        output_status: [0; 2],
        layer_angle_cdeg: 0,
        scan_frequency_chz: 0,
        measurement_frequency_hz: 0,
        encoder_count: 0,
        encoders: [Encoder {
            position: 0,
            speed: 0,
        }; MAX_ENCODERS],
        start_angle: 0,
        angle_step: 0,
        range_scale: 0.0,
        reflectivity_full_scale: 0,
        ignored_channels: 0,
        partial_offset_qdeg: None,
        position: None,
        name: Label::EMPTY,
        comment: Label::EMPTY,
        time: None,
        event: None,
    };
}

/// One scan: header plus per-point ranges, reflectivity, angle and flags.
///
/// Layout (row per echo): `range_mm[echo][i]`, `reflectivity[echo][i]`; `angle[i]` and
/// `flags[i]` are per point (flags describe the first echo; the LMS2xx has only one).
#[derive(Clone)]
pub struct Scan {
    /// Header fields.
    pub header: ScanHeader,
    len: u16,
    echoes: u8,
    reflectivity_echoes: u8,
    range_mm: [[u32; MAX_POINTS]; MAX_ECHOES],
    reflectivity: [[u16; MAX_POINTS]; MAX_ECHOES],
    angle: [i32; MAX_POINTS],
    flags: [u16; MAX_POINTS],
}

impl Default for Scan {
    fn default() -> Self {
        Self::new()
    }
}

impl core::fmt::Debug for Scan {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Scan")
            .field("header", &self.header)
            .field("len", &self.len)
            .field("echoes", &self.echoes)
            .field("reflectivity_echoes", &self.reflectivity_echoes)
            .finish_non_exhaustive()
    }
}

impl Scan {
    /// An empty scan (all zero).
    pub const fn new() -> Self {
        Self {
            header: ScanHeader::EMPTY,
            len: 0,
            echoes: 0,
            reflectivity_echoes: 0,
            range_mm: [[0; MAX_POINTS]; MAX_ECHOES],
            reflectivity: [[0; MAX_POINTS]; MAX_ECHOES],
            angle: [0; MAX_POINTS],
            flags: [0; MAX_POINTS],
        }
    }

    /// Forget the previous scan: header reset, no points, no echoes. The arrays are not
    /// wiped (every decoder writes each element it exposes).
    pub fn clear(&mut self) {
        self.header = ScanHeader::EMPTY;
        self.len = 0;
        self.echoes = 0;
        self.reflectivity_echoes = 0;
    }

    /// Points per echo.
    pub fn len(&self) -> usize {
        (self.len as usize).min(MAX_POINTS)
    }

    /// True when the scan has no point.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Echoes with ranges (distance channels).
    pub fn echoes(&self) -> usize {
        (self.echoes as usize).min(MAX_ECHOES)
    }

    /// Echoes with reflectivity (RSSI channels).
    pub fn reflectivity_echoes(&self) -> usize {
        (self.reflectivity_echoes as usize).min(MAX_ECHOES)
    }

    /// Ranges of one echo in mm (`0` = no return); empty for an absent echo.
    pub fn ranges_mm(&self, echo: usize) -> &[u32] {
        if echo >= self.echoes() {
            return &[];
        }
        self.range_mm
            .get(echo)
            .and_then(|r| r.get(..self.len()))
            .unwrap_or(&[])
    }

    /// Reflectivity of one echo (raw device scale, see
    /// [`ScanHeader::reflectivity_full_scale`]); empty for an absent echo.
    pub fn reflectivity(&self, echo: usize) -> &[u16] {
        if echo >= self.reflectivity_echoes() {
            return &[];
        }
        self.reflectivity
            .get(echo)
            .and_then(|r| r.get(..self.len()))
            .unwrap_or(&[])
    }

    /// Angle of every point in 1/10000° (SICK convention, 90° straight ahead).
    pub fn angles(&self) -> &[i32] {
        self.angle.get(..self.len()).unwrap_or(&[])
    }

    /// Per-point flags of the first echo (see [`flags`]).
    pub fn flags(&self) -> &[u16] {
        self.flags.get(..self.len()).unwrap_or(&[])
    }

    /// Scan frequency in Hz.
    pub fn frequency_hz(&self) -> f32 {
        self.header.scan_frequency_chz as f32 / 100.0
    }

    /// Start a new point layout: `len` points per echo at `start + i * step`, flags clear,
    /// no echo rows yet (add them with [`Scan::claim_range_row`] and
    /// [`Scan::claim_reflectivity_row`]).
    ///
    /// # Errors
    /// [`LayoutError::TooManyPoints`] when `len > MAX_POINTS`; the scan is then left empty.
    pub fn set_layout(&mut self, len: usize, start: i32, step: i32) -> Result<(), LayoutError> {
        self.len = 0;
        self.echoes = 0;
        self.reflectivity_echoes = 0;
        if len > MAX_POINTS {
            return Err(LayoutError::TooManyPoints);
        }
        self.header.start_angle = start;
        self.header.angle_step = step;
        let mut a = start;
        for slot in self.angle.iter_mut().take(len) {
            *slot = a;
            a = a.wrapping_add(step);
        }
        for f in self.flags.iter_mut().take(len) {
            *f = 0;
        }
        self.len = len as u16;
        Ok(())
    }

    /// The range row of `echo` for writing, making the scan have at least `echo + 1` echoes
    /// (rows added in between are zeroed; the returned row keeps its old contents, so the
    /// caller writes every element).
    ///
    /// # Errors
    /// [`LayoutError::TooManyEchoes`] when `echo >= MAX_ECHOES`.
    pub fn claim_range_row(&mut self, echo: usize) -> Result<&mut [u32], LayoutError> {
        if echo >= MAX_ECHOES {
            return Err(LayoutError::TooManyEchoes);
        }
        let len = self.len();
        for e in self.echoes()..echo {
            if let Some(row) = self.range_mm.get_mut(e) {
                row.iter_mut().take(len).for_each(|v| *v = 0);
            }
        }
        self.echoes = self.echoes.max(echo as u8 + 1);
        match self.range_mm.get_mut(echo) {
            Some(r) => Ok(r.get_mut(..len).unwrap_or(&mut [])),
            None => Err(LayoutError::TooManyEchoes),
        }
    }

    /// The reflectivity row of `echo` for writing (as [`Scan::claim_range_row`]).
    ///
    /// # Errors
    /// [`LayoutError::TooManyEchoes`] when `echo >= MAX_ECHOES`.
    pub fn claim_reflectivity_row(&mut self, echo: usize) -> Result<&mut [u16], LayoutError> {
        if echo >= MAX_ECHOES {
            return Err(LayoutError::TooManyEchoes);
        }
        let len = self.len();
        for e in self.reflectivity_echoes()..echo {
            if let Some(row) = self.reflectivity.get_mut(e) {
                row.iter_mut().take(len).for_each(|v| *v = 0);
            }
        }
        self.reflectivity_echoes = self.reflectivity_echoes.max(echo as u8 + 1);
        match self.reflectivity.get_mut(echo) {
            Some(r) => Ok(r.get_mut(..len).unwrap_or(&mut [])),
            None => Err(LayoutError::TooManyEchoes),
        }
    }

    /// Mutable ranges of one echo already claimed (empty otherwise).
    pub fn ranges_mm_mut(&mut self, echo: usize) -> &mut [u32] {
        let len = self.len();
        if echo >= self.echoes() {
            return &mut [];
        }
        match self.range_mm.get_mut(echo) {
            Some(r) => r.get_mut(..len).unwrap_or(&mut []),
            None => &mut [],
        }
    }

    /// Mutable reflectivity of one echo already claimed (empty otherwise).
    pub fn reflectivity_mut(&mut self, echo: usize) -> &mut [u16] {
        let len = self.len();
        if echo >= self.reflectivity_echoes() {
            return &mut [];
        }
        match self.reflectivity.get_mut(echo) {
            Some(r) => r.get_mut(..len).unwrap_or(&mut []),
            None => &mut [],
        }
    }

    /// Mutable per-point angles (within the layout).
    pub fn angles_mut(&mut self) -> &mut [i32] {
        let len = self.len();
        self.angle.get_mut(..len).unwrap_or(&mut [])
    }

    /// Mutable per-point flags (within the layout).
    pub fn flags_mut(&mut self) -> &mut [u16] {
        let len = self.len();
        self.flags.get_mut(..len).unwrap_or(&mut [])
    }

    /// The point `i` of `echo` in the sensor frame (x forward, y left, z up, metres), or
    /// `None` when there is no such point, no return (range 0) or the point is flagged invalid.
    ///
    /// The azimuth is the SICK angle minus 90°; the elevation is the layer angle as sent
    /// (positive up). Reflectance is reflectivity / full scale, 0 when none was sent.
    pub fn point(&self, echo: usize, i: usize) -> Option<Point> {
        let r = *self.ranges_mm(echo).get(i)?;
        if r == 0 {
            return None;
        }
        if echo == 0 && self.flags().get(i).is_some_and(|f| f & flags::INVALID != 0) {
            return None;
        }
        let angle = *self.angles().get(i)?;
        let az =
            ((angle - 90 * ANGLE_UNITS_PER_DEG) as f32 / ANGLE_UNITS_PER_DEG as f32).to_radians();
        let el = (self.header.layer_angle_cdeg as f32 / 100.0).to_radians();
        let r_m = r as f32 / 1000.0;
        let horiz = r_m * libm::cosf(el);
        let refl = match (
            self.reflectivity(echo).get(i),
            self.header.reflectivity_full_scale,
        ) {
            (Some(&v), fs) if fs > 0 => (v as f32 / fs as f32).min(1.0),
            _ => 0.0,
        };
        Some(Point::new(
            horiz * libm::cosf(az),
            horiz * libm::sinf(az),
            r_m * libm::sinf(el),
            refl,
        ))
    }

    /// Append every valid point of `echo` to `frame` in the sensor frame (see
    /// [`Scan::point`]).
    pub fn to_points(&self, echo: usize, frame: &mut Frame<'_>) -> PointsReport {
        let mut rep = PointsReport::default();
        for i in 0..self.ranges_mm(echo).len() {
            match self.point(echo, i) {
                Some(p) => match frame.push(p) {
                    Ok(()) => rep.pushed += 1,
                    Err(Drop::Overflow) => rep.overflow += 1,
                    Err(Drop::NonFinite) => rep.invalid += 1,
                },
                None => rep.invalid += 1,
            }
        }
        rep
    }
}

/// What [`Scan::to_points`] did with the points of one echo.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PointsReport {
    /// Points stored in the frame.
    pub pushed: u32,
    /// Points without a return or flagged invalid (not stored).
    pub invalid: u32,
    /// Points refused because the frame was full (also counted by the frame).
    pub overflow: u32,
}

/// Why a point layout does not fit a [`Scan`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LayoutError {
    /// More points than [`MAX_POINTS`].
    TooManyPoints,
    /// More echoes than [`MAX_ECHOES`].
    TooManyEchoes,
}

impl core::fmt::Display for LayoutError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            LayoutError::TooManyPoints => write!(
                f,
                "scan has more than {MAX_POINTS} points (memory.toml [scan] max_scan_points)"
            ),
            LayoutError::TooManyEchoes => write!(
                f,
                "scan has more than {MAX_ECHOES} echoes (memory.toml [scan] max_echoes)"
            ),
        }
    }
}

impl core::error::Error for LayoutError {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_fills_angles_and_clear_hides_points() {
        let mut s = Scan::new();
        s.set_layout(5, -450_000, 5_000).unwrap();
        s.claim_range_row(1).unwrap().fill(7);
        s.claim_range_row(0).unwrap().fill(9);
        s.claim_reflectivity_row(0).unwrap().fill(1);
        s.claim_range_row(2).unwrap().fill(3);
        assert_eq!(s.echoes(), 3);
        assert_eq!(
            s.angles(),
            &[-450_000, -445_000, -440_000, -435_000, -430_000]
        );
        assert_eq!(s.ranges_mm(0), &[9; 5]);
        assert_eq!(s.ranges_mm(1), &[7; 5]);
        assert_eq!(s.ranges_mm(2), &[3; 5]);
        assert_eq!(s.reflectivity(0), &[1; 5]);
        assert!(s.reflectivity(1).is_empty());
        s.header.scan_counter = 7;
        s.clear();
        assert!(s.is_empty());
        assert_eq!(s.header.scan_counter, 0);
        assert!(s.ranges_mm(0).is_empty());
        // A new layout shows no rows until claimed; skipped rows are zeroed.
        s.set_layout(5, 0, 1).unwrap();
        assert!(s.ranges_mm(0).is_empty());
        assert_eq!(s.claim_range_row(2).unwrap().len(), 5);
        assert_eq!(s.ranges_mm(0), &[0; 5]);
        assert_eq!(s.ranges_mm(1), &[0; 5]);
        assert_eq!(s.flags(), &[0; 5]);
    }

    #[test]
    fn layout_refuses_over_capacity() {
        let mut s = Scan::new();
        assert_eq!(
            s.set_layout(MAX_POINTS + 1, 0, 1),
            Err(LayoutError::TooManyPoints)
        );
        assert!(s.is_empty());
        assert!(s.set_layout(MAX_POINTS, 0, 1).is_ok());
        assert_eq!(
            s.claim_range_row(MAX_ECHOES).err(),
            Some(LayoutError::TooManyEchoes)
        );
        assert_eq!(
            s.claim_reflectivity_row(MAX_ECHOES).err(),
            Some(LayoutError::TooManyEchoes)
        );
        assert_eq!(s.claim_range_row(MAX_ECHOES - 1).unwrap().len(), MAX_POINTS);
        assert_eq!(s.len(), MAX_POINTS);
    }

    #[test]
    fn points_in_sensor_frame() {
        let mut s = Scan::new();
        // 0° (right), 90° (ahead), 180° (left), one flagged, one without return.
        s.set_layout(5, 0, 900_000).unwrap();
        s.claim_range_row(0).unwrap();
        s.claim_reflectivity_row(0).unwrap();
        s.angles_mut()[3] = 900_000;
        s.angles_mut()[4] = 900_000;
        s.ranges_mm_mut(0)
            .copy_from_slice(&[1000, 2000, 3000, 500, 0]);
        s.reflectivity_mut(0).copy_from_slice(&[255, 0, 51, 0, 0]);
        s.flags_mut()[3] = flags::DAZZLED;
        s.header.reflectivity_full_scale = 255;
        let right = s.point(0, 0).unwrap();
        assert!(
            (right.x).abs() < 1e-6 && (right.y + 1.0).abs() < 1e-6,
            "{right:?}"
        );
        assert!((right.reflectance - 1.0).abs() < 1e-6);
        let ahead = s.point(0, 1).unwrap();
        assert!((ahead.x - 2.0).abs() < 1e-6 && ahead.y.abs() < 1e-6 && ahead.z == 0.0);
        let left = s.point(0, 2).unwrap();
        assert!(
            left.x.abs() < 1e-5 && (left.y - 3.0).abs() < 1e-5,
            "{left:?}"
        );
        assert!((left.reflectance - 0.2).abs() < 1e-6);
        assert_eq!(s.point(0, 3), None);
        assert_eq!(s.point(0, 4), None);
        assert_eq!(s.point(0, 99), None);
        assert_eq!(s.point(1, 0), None);
        let mut storage = [Point::default(); 2];
        let mut frame = Frame::new(&mut storage);
        let rep = s.to_points(0, &mut frame);
        assert_eq!(
            rep,
            PointsReport {
                pushed: 2,
                invalid: 2,
                overflow: 1
            }
        );
    }

    #[test]
    fn layer_angle_tilts_points() {
        let mut s = Scan::new();
        s.set_layout(1, 900_000, 0).unwrap();
        s.claim_range_row(0).unwrap();
        s.ranges_mm_mut(0)[0] = 10_000;
        s.header.layer_angle_cdeg = -500;
        let p = s.point(0, 0).unwrap();
        let el = (-5.0f32).to_radians();
        assert!((p.x - 10.0 * el.cos()).abs() < 1e-4);
        assert!((p.z - 10.0 * el.sin()).abs() < 1e-4 && p.z < 0.0);
    }

    #[test]
    fn label_truncates_and_flags() {
        let l = Label::new(b"front left");
        assert_eq!(l.as_bytes(), b"front left");
        assert!(!l.is_truncated());
        let long = [b'x'; MAX_LABEL_BYTES + 3];
        let t = Label::new(&long);
        assert_eq!(t.as_bytes().len(), MAX_LABEL_BYTES);
        assert!(t.is_truncated());
    }

    #[test]
    fn scan_bytes_is_the_record_size() {
        assert_eq!(SCAN_BYTES, core::mem::size_of_val(&Scan::new()));
        let arrays = MAX_POINTS * (MAX_ECHOES * 6 + 6);
        assert!(
            SCAN_BYTES >= arrays && SCAN_BYTES < arrays + 1024,
            "{SCAN_BYTES}"
        );
    }
}
