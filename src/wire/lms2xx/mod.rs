//! SICK LMS2xx (LMS200/211/221/291) binary telegrams over RS-232 / RS-422.
//!
//! ```text
//! offset  size  field
//! 0       1     STX 0x02
//! 1       1     address: 0x00 host → device, 0x80 | device address in replies
//! 2       2     len, u16 LE: bytes of command + data (+ status in replies)
//! 4       1     command (reply = request + 0x80; 0x90/0x91/0x92 unsolicited)
//! 5       len-1 data (replies: last byte is the status byte)
//! 4+len   2     CRC-16, u16 LE, over offsets 0 .. 4+len (see [`crc16`])
//! ```
//! A frame is `len + 6` bytes, at most [`MAX_FRAME_LEN`]. Before a reply the device sends one
//! byte, [`ACK`] or [`NAK`].
//!
//! Layers: [`Telegram`] is a view over bytes (no accessor panics once
//! [`Telegram::check_len`] succeeds, and none panics at all, returning zeros on short
//! buffers); [`TelegramRepr`] holds a parsed telegram; [`Lms2xx`] is the stream [`Format`]
//! for [`crate::wire::framer::Framer`] (resynchronises after garbage, tells "need more" from
//! "malformed", returns the lone ACK/NAK bytes); [`decode_scan`] turns a `B0` reply into a
//! [`Scan`](crate::wire::scan::Scan); [`Request`] builds what a driver sends and [`ScanReply`] what an emulated device
//! answers.
#![deny(unsafe_code)]

mod request;
mod scan;
mod telegram;

pub use request::*;
pub use scan::*;
pub use telegram::*;

/// Start of a telegram.
pub const STX: u8 = 0x02;
/// Acknowledge byte sent before a reply.
pub const ACK: u8 = 0x06;
/// Not-acknowledge byte sent instead of a reply.
pub const NAK: u8 = 0x15;
/// Header bytes before the command: STX, address, length.
pub const HEADER_LEN: usize = 4;
/// CRC bytes at the end.
pub const CRC_LEN: usize = 2;
/// Longest frame (a 401-value `B0` reply with indices is 812 bytes).
pub const MAX_FRAME_LEN: usize = 812;
/// Largest value of the length field.
pub const MAX_LEN_FIELD: usize = MAX_FRAME_LEN - HEADER_LEN - CRC_LEN;
/// Shortest frame: length field 1 (command only).
pub const MIN_FRAME_LEN: usize = HEADER_LEN + 1 + CRC_LEN;
/// Address of the host (requests).
pub const HOST_ADDRESS: u8 = 0x00;
/// Offset of the measuring-mode byte in the configuration block (the data of a `F4` reply
/// before its status byte, and of a `77` request): blanking u16, peak threshold u16,
/// availability u8, measuring mode u8, unit u8, … A real LMS200 answers
/// `00 00 70 00 00 04 01 00 00 02 02 …` (mode 04, mm), and the `77` its driver wrote carries
/// the same block (`shared/data/sick/lms2xx/`).
pub const CONFIG_MODE_OFFSET: usize = 5;
/// Offset of the measuring-unit byte (0 cm, 1 mm) in the configuration block.
pub const CONFIG_UNITS_OFFSET: usize = 6;
/// Nominal scan rate of the LMS2xx (75 Hz) in 1/100 Hz.
pub const SCAN_FREQUENCY_CHZ: u32 = 7500;

/// Command and reply codes.
pub mod command {
    /// Select operating mode (and baud rate).
    pub const MODE: u8 = 0x20;
    /// Request measured values.
    pub const SCAN: u8 = 0x30;
    /// Request status.
    pub const STATUS: u8 = 0x31;
    /// Switch variant (angular field and resolution).
    pub const VARIANT: u8 = 0x3B;
    /// Read configuration.
    pub const READ_CONFIG: u8 = 0x74;
    /// Define configuration (measuring mode, unit, ...).
    pub const CONFIG: u8 = 0x77;
    /// Offset added to a request code to make its reply code.
    pub const REPLY_BIT: u8 = 0x80;
    /// Reply to [`MODE`].
    pub const MODE_REPLY: u8 = 0xA0;
    /// Measured values (reply to [`SCAN`] and continuous output).
    pub const SCAN_REPLY: u8 = 0xB0;
    /// Reply to [`STATUS`].
    pub const STATUS_REPLY: u8 = 0xB1;
    /// Reply to [`VARIANT`].
    pub const VARIANT_REPLY: u8 = 0xBB;
    /// Power-on message.
    pub const POWER_ON: u8 = 0x90;
    /// Reset confirmation.
    pub const RESET_CONFIRM: u8 = 0x91;
    /// Not acknowledged (bad command).
    pub const NOT_ACKNOWLEDGED: u8 = 0x92;
}

/// Errors of the LMS2xx wire layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Error {
    /// The buffer is shorter than the telegram says.
    Truncated,
    /// The first byte is not STX.
    BadStart,
    /// The length field is 0 or above [`MAX_LEN_FIELD`].
    BadLength,
    /// The CRC does not match.
    Checksum,
    /// The output buffer is too small.
    BufferTooSmall,
    /// The telegram is not a `B0` scan reply.
    NotScanReply,
    /// The value count does not match the telegram length.
    BadCount,
    /// The value count matches no known variant (100° at 0.25/0.5/1°, 180° at 0.5/1°).
    UnknownLayout,
    /// The unit bits are neither cm nor mm.
    UnknownUnit,
    /// The reply carries no status byte.
    NoStatus,
}

impl core::fmt::Display for Error {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Error::Truncated => f.write_str("LMS2xx telegram is shorter than its length field says"),
            Error::BadStart => f.write_str("LMS2xx telegram does not start with STX"),
            Error::BadLength => write!(f, "LMS2xx length field is 0 or above {MAX_LEN_FIELD}"),
            Error::Checksum => f.write_str("LMS2xx CRC does not match"),
            Error::BufferTooSmall => f.write_str("output buffer too small for the LMS2xx telegram"),
            Error::NotScanReply => f.write_str("LMS2xx telegram is not a B0 scan reply"),
            Error::BadCount => f.write_str("LMS2xx value count does not match the telegram length"),
            Error::UnknownLayout => f.write_str("LMS2xx value count matches no known layout (100 deg at 0.25/0.5/1 deg, 180 deg at 0.5/1 deg)"),
            Error::UnknownUnit => f.write_str("LMS2xx unit bits are neither cm nor mm"),
            Error::NoStatus => f.write_str("LMS2xx reply carries no status byte"),
        }
    }
}

impl core::error::Error for Error {}

/// SICK's CRC-16 of the LMS2xx: start 0; per byte shift left, XOR 0x8005 if the old top bit
/// was set, then XOR `byte | previous_byte << 8`. No reflection, no final XOR.
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0;
    let mut prev: u8 = 0;
    for &b in bytes {
        crc = if crc & 0x8000 != 0 {
            (crc << 1) ^ 0x8005
        } else {
            crc << 1
        };
        crc ^= u16::from(b) | (u16::from(prev) << 8);
        prev = b;
    }
    crc
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::framer::{Event, Framer};
    use crate::wire::scan::{flags, Scan, Source, ANGLE_UNITS_PER_DEG};

    fn emit(req: Request) -> ([u8; 32], usize) {
        let mut out = [0xa5u8; 32];
        let n = req.emit(&mut out).unwrap();
        assert_eq!(n, req.buffer_len());
        (out, n)
    }

    #[test]
    fn crc_matches_every_vector() {
        let vectors: &[&[u8]] = &[
            &[0x02, 0x00, 0x01, 0x00, 0x31, 0x15, 0x12],
            &[0x02, 0x00, 0x02, 0x00, 0x20, 0x24, 0x34, 0x08],
            &[0x02, 0x00, 0x02, 0x00, 0x20, 0x25, 0x35, 0x08],
            &[0x02, 0x00, 0x02, 0x00, 0x30, 0x01, 0x31, 0x18],
            &[0x02, 0x00, 0x02, 0x00, 0x20, 0x42, 0x52, 0x08],
            &[0x02, 0x00, 0x02, 0x00, 0x20, 0x41, 0x51, 0x08],
            &[0x02, 0x00, 0x02, 0x00, 0x20, 0x40, 0x50, 0x08],
            &[0x02, 0x00, 0x02, 0x00, 0x20, 0x48, 0x58, 0x08],
            &[
                0x02, 0x00, 0x05, 0x00, 0x3B, 0xB4, 0x00, 0x32, 0x00, 0x3B, 0x1F,
            ],
            &[
                0x02, 0x00, 0x0A, 0x00, 0x20, 0x00, 0x53, 0x49, 0x43, 0x4B, 0x5F, 0x4C, 0x4D, 0x53,
                0xBE, 0xC5,
            ],
            &[0x02, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10, 0x16, 0x0A],
        ];
        for v in vectors {
            let n = v.len();
            assert_eq!(
                crc16(&v[..n - 2]),
                u16::from_le_bytes([v[n - 2], v[n - 1]]),
                "{v:02x?}"
            );
            let t = Telegram::new_checked(*v).unwrap();
            assert!(t.verify_crc());
            assert_eq!(t.total_len(), n);
        }
    }

    #[test]
    fn requests_encode_to_the_manual_vectors() {
        let cases: &[(Request, &[u8])] = &[
            (Request::Status, &[0x02, 0x00, 0x01, 0x00, 0x31, 0x15, 0x12]),
            (
                Request::StartContinuous,
                &[0x02, 0x00, 0x02, 0x00, 0x20, 0x24, 0x34, 0x08],
            ),
            (
                Request::StopContinuous,
                &[0x02, 0x00, 0x02, 0x00, 0x20, 0x25, 0x35, 0x08],
            ),
            (
                Request::ScanOnce,
                &[0x02, 0x00, 0x02, 0x00, 0x30, 0x01, 0x31, 0x18],
            ),
            (
                Request::Baud(Baud::B9600),
                &[0x02, 0x00, 0x02, 0x00, 0x20, 0x42, 0x52, 0x08],
            ),
            (
                Request::Baud(Baud::B19200),
                &[0x02, 0x00, 0x02, 0x00, 0x20, 0x41, 0x51, 0x08],
            ),
            (
                Request::Baud(Baud::B38400),
                &[0x02, 0x00, 0x02, 0x00, 0x20, 0x40, 0x50, 0x08],
            ),
            (
                Request::Baud(Baud::B500k),
                &[0x02, 0x00, 0x02, 0x00, 0x20, 0x48, 0x58, 0x08],
            ),
            (
                Request::Variant(Field::Deg180, Resolution::Half),
                &[
                    0x02, 0x00, 0x05, 0x00, 0x3B, 0xB4, 0x00, 0x32, 0x00, 0x3B, 0x1F,
                ],
            ),
            (
                Request::InstallationMode(DEFAULT_PASSWORD),
                &[
                    0x02, 0x00, 0x0A, 0x00, 0x20, 0x00, 0x53, 0x49, 0x43, 0x4B, 0x5F, 0x4C, 0x4D,
                    0x53, 0xBE, 0xC5,
                ],
            ),
        ];
        for (req, want) in cases {
            let (out, n) = emit(*req);
            assert_eq!(&out[..n], *want, "{req:?}");
            assert_eq!(out[n], 0xa5, "wrote past the frame");
        }
        assert_eq!(Request::Status.reply_command(), 0xB1);
        assert_eq!(
            Request::Variant(Field::Deg100, Resolution::One).reply_command(),
            0xBB
        );
        assert_eq!(Request::StartContinuous.reply_command(), 0xA0);
        let mut small = [0u8; 6];
        assert_eq!(Request::Status.emit(&mut small), Err(Error::BufferTooSmall));
    }

    #[test]
    fn mode_reply_parses() {
        let b = [0x02, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10, 0x16, 0x0A];
        let r = TelegramRepr::parse_bytes(&b).unwrap();
        assert_eq!(
            (r.address, r.command, r.data),
            (0x80, 0xA0, &[0x00, 0x10][..])
        );
        assert!(r.is_reply());
        assert_eq!(r.status().unwrap(), Status(0x10));
        assert_eq!(r.status().unwrap().severity(), Severity::Ok);
        let mut out = [0xa5u8; 12];
        assert_eq!(r.emit(&mut out), Ok(9));
        assert_eq!(&out[..9], &b);
    }

    #[test]
    fn malformed_telegrams_are_refused() {
        let good = [0x02, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10, 0x16, 0x0A];
        assert_eq!(TelegramRepr::parse_bytes(&good[..8]), Err(Error::Truncated));
        assert_eq!(TelegramRepr::parse_bytes(&good[..2]), Err(Error::Truncated));
        let mut bad_crc = good;
        bad_crc[6] ^= 1;
        assert_eq!(TelegramRepr::parse_bytes(&bad_crc), Err(Error::Checksum));
        let mut bad_stx = good;
        bad_stx[0] = 0x03;
        assert_eq!(TelegramRepr::parse_bytes(&bad_stx), Err(Error::BadStart));
        let zero_len = [0x02, 0x80, 0x00, 0x00, 0x00, 0x00];
        assert_eq!(TelegramRepr::parse_bytes(&zero_len), Err(Error::BadLength));
        let huge = [0x02, 0x80, 0xFF, 0x03, 0, 0, 0];
        assert_eq!(TelegramRepr::parse_bytes(&huge), Err(Error::BadLength));
        // Accessors on a short buffer return zeros instead of panicking.
        let t = Telegram::new_unchecked(&[0x02u8][..]);
        assert_eq!(
            (t.length(), t.command(), t.crc(), t.data().len()),
            (0, 0, 0, 0)
        );
        assert!(!t.verify_crc());
        let empty = TelegramRepr {
            address: 0x80,
            command: 0xB0,
            data: &[],
        };
        assert_eq!(empty.status(), Err(Error::NoStatus));
    }

    #[test]
    fn status_bits() {
        let s = Status(0x80 | 0x40 | 3);
        assert!(s.pollution() && s.implausible());
        assert_eq!(s.severity(), Severity::Error);
        assert_eq!(Status(4).severity(), Severity::Fatal);
        assert_eq!(Status(6).severity(), Severity::Unknown(6));
        assert!(!Status(0x10).pollution() && !Status(0x10).implausible());
    }

    fn b0(
        values: &[u16],
        unit: Unit,
        partial: Option<u8>,
        indices: Option<(u8, u8)>,
    ) -> ([u8; MAX_FRAME_LEN], usize) {
        let mut out = [0xa5u8; MAX_FRAME_LEN];
        let reply = ScanReply {
            address: 0x80,
            unit,
            partial_offset_qdeg: partial,
            values,
            indices,
            status: 0x10,
        };
        let n = reply.emit(&mut out).unwrap();
        assert_eq!(n, reply.buffer_len());
        (out, n)
    }

    #[test]
    fn continuous_361_point_frames_start_as_documented() {
        let values = [100u16; 361];
        let (cm, n) = b0(&values, Unit::Cm, None, None);
        assert_eq!(n, 732);
        assert_eq!(&cm[..7], &[0x02, 0x80, 0xD6, 0x02, 0xB0, 0x69, 0x01]);
        let (mm, _) = b0(&values, Unit::Mm, None, None);
        assert_eq!(&mm[..7], &[0x02, 0x80, 0xD6, 0x02, 0xB0, 0x69, 0x41]);
        // Preceded by the ACK byte the stream reads `06 02 80 D6 02 B0 69 01`.
        let mut st = [0u8; 1024];
        let mut fr = Framer::<Lms2xx>::new(&mut st);
        fr.push(&[ACK]);
        fr.push(&cm[..n]);
        assert_eq!(fr.next_event(), Some(Event::Ack));
        let Some(Event::Frame(f)) = fr.next_event() else {
            panic!("no frame")
        };
        let r = TelegramRepr::parse_bytes(f).unwrap();
        let mut scan = Scan::new();
        decode_scan(&r, ValueMode::Range13FieldsDazzle, &mut scan).unwrap();
        assert_eq!(scan.len(), 361);
        assert_eq!(scan.ranges_mm(0)[0], 1000);
        assert_eq!(scan.angles()[0], 0);
        assert_eq!(scan.angles()[360], 180 * ANGLE_UNITS_PER_DEG);
        assert_eq!(scan.header.device_status, [0, 0x10]);
        assert_eq!(scan.header.source, Source::Lms2xx);
        assert_eq!(scan.frequency_hz(), 75.0);
    }

    #[test]
    fn every_variant_layout() {
        let deg = ANGLE_UNITS_PER_DEG;
        let cases = [
            (401, 40 * deg, deg / 4, 140 * deg),
            (201, 40 * deg, deg / 2, 140 * deg),
            (101, 40 * deg, deg, 140 * deg),
            (361, 0, deg / 2, 180 * deg),
            (181, 0, deg, 180 * deg),
        ];
        for (n, start, step, last) in cases {
            let values = [0x0123u16; 401];
            // 401 values fill the largest frame: no room for the indices.
            let idx = if n < 401 { Some((7, 1)) } else { None };
            let (f, len) = b0(&values[..n], Unit::Mm, None, idx);
            let r = TelegramRepr::parse_bytes(&f[..len]).unwrap();
            let mut s = Scan::new();
            decode_scan(&r, ValueMode::Range16, &mut s).unwrap();
            assert_eq!(s.len(), n);
            assert_eq!((s.header.start_angle, s.header.angle_step), (start, step));
            assert_eq!(*s.angles().last().unwrap(), last, "n={n}");
            if idx.is_some() {
                assert_eq!((s.header.scan_counter, s.header.telegram_counter), (7, 1));
            }
            assert!(s.ranges_mm(0).iter().all(|&r| r == 0x0123));
        }
        assert_eq!(layout_for(400, None), Err(Error::UnknownLayout));
        assert_eq!(layout_for(201, Some(1)), Err(Error::UnknownLayout));
    }

    #[test]
    fn partial_scans_shift_by_their_offset() {
        let values = [500u16; 101];
        for q in 0..4u8 {
            let (f, n) = b0(&values, Unit::Cm, Some(q), None);
            let r = TelegramRepr::parse_bytes(&f[..n]).unwrap();
            let mut s = Scan::new();
            decode_scan(&r, ValueMode::Range13FieldsDazzle, &mut s).unwrap();
            assert_eq!(s.header.partial_offset_qdeg, Some(q));
            assert_eq!(
                s.angles()[0],
                40 * ANGLE_UNITS_PER_DEG + i32::from(q) * 2500
            );
            assert_eq!(s.header.angle_step, ANGLE_UNITS_PER_DEG);
            assert_eq!(s.ranges_mm(0)[50], 5000);
        }
    }

    #[test]
    fn value_modes_flags_and_special_values() {
        let m = ValueMode::Range13FieldsDazzle;
        assert_eq!(m.split(0x0123), (0x123, 0, 0));
        assert_eq!(m.split(0x2000 | 5), (5, flags::FIELD_A, 0));
        assert_eq!(m.split(0x4000 | 5), (5, flags::FIELD_B, 0));
        assert_eq!(m.split(0x8000 | 5), (5, flags::DAZZLED, 0));
        assert_eq!(m.split(0x1FFF), (0, flags::NO_ECHO, 0));
        assert_eq!(m.split(0x1FFE), (0, flags::DAZZLED, 0));
        assert_eq!(m.split(0x1FFD), (0, flags::OVERFLOW, 0));
        assert_eq!(m.split(0x1FFB), (0, flags::LOW_SNR, 0));
        assert_eq!(m.split(0x1FFA), (0, flags::CHANNEL_ERROR, 0));
        assert_eq!(m.split(0x1FF7), (0, flags::ABOVE_MAX, 0));
        assert_eq!(m.split(0x3FFF), (0, flags::NO_ECHO | flags::FIELD_A, 0));
        assert_eq!(
            ValueMode::Range13FieldsAbc.split(0x8001),
            (1, flags::FIELD_C, 0)
        );
        assert_eq!(ValueMode::Range13Reflector.split(0xE000 | 42), (42, 0, 7));
        assert_eq!(
            ValueMode::Range13Reflector.split(0x1FFB),
            (0, flags::LOW_SNR, 0)
        );
        assert_eq!(
            ValueMode::Range14Fields.split(0x4000 | 0x3FFF),
            (0x3FFF, flags::FIELD_A, 0)
        );
        assert_eq!(
            ValueMode::Range14Fields.split(0x8000 | 9),
            (9, flags::FIELD_B, 0)
        );
        assert_eq!(ValueMode::Range14Reflector.split(0xC000 | 9), (9, 0, 3));
        assert_eq!(
            ValueMode::Range15Field.split(0x8000 | 0x7000),
            (0x7000, flags::FIELD_A, 0)
        );
        assert_eq!(ValueMode::Range15Reflector.split(0x8000 | 1), (1, 0, 1));
        assert_eq!(ValueMode::Range16.split(0xFFFF), (0xFFFF, 0, 0));
    }

    #[test]
    fn reflector_mode_fills_reflectivity_and_invalid_points_are_skipped() {
        let mut values = [0u16; 181];
        values[0] = 0xE000 | 250; // level 7, 250 cm
        values[1] = 0x1FFF; // no echo
        values[2] = 0x2000 | 100; // level 1
        let (f, n) = b0(&values, Unit::Cm, None, None);
        let r = TelegramRepr::parse_bytes(&f[..n]).unwrap();
        let mut s = Scan::new();
        decode_scan(&r, ValueMode::Range13Reflector, &mut s).unwrap();
        assert_eq!(s.header.reflectivity_full_scale, 7);
        assert_eq!(&s.reflectivity(0)[..3], &[7, 0, 1]);
        assert_eq!(&s.ranges_mm(0)[..3], &[2500, 0, 1000]);
        assert_eq!(s.flags()[1], flags::NO_ECHO);
        let p = s.point(0, 0).unwrap();
        assert!((p.y + 2.5).abs() < 1e-5 && p.x.abs() < 1e-5 && (p.reflectance - 1.0).abs() < 1e-6);
        assert!(s.point(0, 1).is_none());
    }

    #[test]
    fn bad_scan_replies() {
        let values = [1u16; 181];
        let (f, n) = b0(&values, Unit::Mm, None, None);
        let r = TelegramRepr::parse_bytes(&f[..n]).unwrap();
        let mut s = Scan::new();
        // Wrong command.
        let not = TelegramRepr { command: 0xB1, ..r };
        assert_eq!(
            decode_scan(&not, ValueMode::Range16, &mut s),
            Err(Error::NotScanReply)
        );
        // Count larger than the data.
        let short = TelegramRepr {
            data: &r.data[..100],
            ..r
        };
        assert_eq!(
            decode_scan(&short, ValueMode::Range16, &mut s),
            Err(Error::BadCount)
        );
        // One stray byte.
        let odd = TelegramRepr {
            data: &r.data[..r.data.len() - 2],
            ..r
        };
        assert_eq!(
            decode_scan(&odd, ValueMode::Range16, &mut s),
            Err(Error::BadCount)
        );
        // Unknown unit bits.
        let mut d = [0u8; 2 + 2 * 181 + 1];
        d.copy_from_slice(r.data);
        d[1] |= 0xC0;
        let unit = TelegramRepr { data: &d, ..r };
        assert_eq!(
            decode_scan(&unit, ValueMode::Range16, &mut s),
            Err(Error::UnknownUnit)
        );
        // Unknown layout.
        let (f2, n2) = b0(&values[..100], Unit::Mm, None, None);
        let r2 = TelegramRepr::parse_bytes(&f2[..n2]).unwrap();
        assert_eq!(
            decode_scan(&r2, ValueMode::Range16, &mut s),
            Err(Error::UnknownLayout)
        );
        assert!(s.is_empty());
    }

    #[test]
    fn framer_resyncs_after_garbage_and_corruption() {
        let values = [300u16; 101];
        let (f, n) = b0(&values, Unit::Cm, None, None);
        let mut corrupt = [0u8; MAX_FRAME_LEN];
        corrupt[..n].copy_from_slice(&f[..n]);
        corrupt[100] ^= 0x55;
        let mut st = [0u8; 2048];
        let mut fr = Framer::<Lms2xx>::new(&mut st);
        let mut frames = 0;
        let mut feed = |fr: &mut Framer<'_, Lms2xx>, bytes: &[u8]| {
            fr.push(bytes);
            while let Some(ev) = fr.next_event() {
                if let Event::Frame(b) = ev {
                    assert!(TelegramRepr::parse_bytes(b).is_ok());
                    frames += 1;
                }
            }
        };
        feed(&mut fr, &[0xFF, 0x80, 0x02, 0x02]);
        feed(&mut fr, &corrupt[..n]);
        feed(&mut fr, &f[..n]);
        feed(&mut fr, &[NAK]);
        feed(&mut fr, &f[..n]);
        assert_eq!(frames, 2);
        let s = fr.stats();
        assert_eq!((s.frames, s.naks), (2, 1));
        assert!(s.checksum >= 1);
        assert!(s.dropped_bytes >= n as u64);
    }

    #[test]
    fn framer_waits_for_a_partial_frame() {
        let (f, n) = b0(&[1u16; 181], Unit::Mm, None, None);
        let mut st = [0u8; 1024];
        let mut fr = Framer::<Lms2xx>::new(&mut st);
        fr.push(&f[..3]);
        assert_eq!(fr.next_event(), None);
        fr.push(&f[3..n - 1]);
        assert_eq!(fr.next_event(), None);
        fr.push(&f[n - 1..n]);
        assert!(matches!(fr.next_event(), Some(Event::Frame(b)) if b.len() == n));
        assert_eq!(fr.stats().errors(), 0);
    }
}
