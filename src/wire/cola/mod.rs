//! SICK CoLa-A (ASCII) and CoLa-B (binary) telegrams of the LMS1xx/LMS5xx/TiM/MRS scanners.
//!
//! ```text
//! CoLa-A:  02 | ASCII tokens separated by single spaces | 03          (no checksum)
//! CoLa-B:  02 02 02 02 | payload length u32 BE | payload | XOR of the payload bytes
//! payload: "sXX" command type, ' ', name, ' ', body     (sFA: "sFA" + error code)
//! ```
//! CoLa-A numbers are upper-case hex, or decimal with a sign (`+12`, `-5`); CoLa-B integers
//! are big-endian. [`ColaA`] and [`ColaB`] are stream [`Format`]s for
//! [`crate::wire::framer::Framer`]; [`frame_payload`] checks a frame and returns its payload;
//! [`parse_message`] splits a payload into [`Message`]; [`decode_scandata`] fills a
//! [`Scan`](crate::wire::scan::Scan) from an `LMDscandata` body in either framing; [`Request`] builds what a driver
//! sends; [`emit_frame`] wraps any payload.
//!
//! `LMDscandata` body (CoLa-B byte offset from frame start / CoLa-A token index, counting
//! `sSN`=0, `LMDscandata`=1):
//! ```text
//!  24/2 version u16          26/3 device number u16    28/4 serial u32
//!  32/5-6 device status 2×u8 34/7 telegram counter u16 36/8 scan counter u16
//!  38/9 time since start-up u32 µs                     42/10 time of transmission u32 µs
//!  46/11-12 inputs 2×u8      48/13-14 outputs 2×u8     50/15 layer angle i16 (1/100°, MRS)
//!  52/16 scan frequency u32 (1/100 Hz)                 56/17 measurement frequency u32 (100 Hz)
//!  60/18 encoders u16, then per encoder: position u32, speed u16
//!  16-bit channels u16, then per channel:
//!        name 5 chars (DIST1-3, RSSI1-3, ANGL, VANG), scale f32, offset f32,
//!        start angle i32 (1/10000°), step u16 (1/10000°), count u16, count × u16
//!  8-bit channels u16, the same with count × u8
//!  position flag u16 [x y z f32, rotation x y z f32, rotation type u8, transmit name u8]
//!  name flag u16 [length u16, bytes]      comment flag u16 [length u16, bytes]
//!  time flag u16 [year u16, month day hour minute second u8, µs u32]
//!  event flag u16 [type 4 chars, encoder position u32, time u32 µs, angle i32]
//! ```
//! In CoLa-A every field is one token, except strings: a length token, one space, then
//! exactly that many bytes (which may contain spaces). Distance in mm = value × scale +
//! offset × 1000. A measurement frequency above 10000 (some MRS firmware sends it ×100) is
//! divided by 100. A body that ends cleanly at a trailer flag (older firmware) reads the
//! missing flags as 0.
//!
//! Promise: no input panics; errors are [`Error`] values; a scan that fails to decode is
//! left empty.
#![deny(unsafe_code)]

use crate::config::budget;
use crate::wire::scan::MAX_POINTS;

mod fields;
mod frame;
mod message;
mod request;
mod scandata;
mod transcode;

pub use frame::*;
pub use message::*;
pub use request::*;
pub use scandata::*;
pub use transcode::*;

/// Start of a CoLa-A frame (and each byte of the CoLa-B magic).
pub const STX: u8 = 0x02;
/// End of a CoLa-A frame.
pub const ETX: u8 = 0x03;
/// The four start bytes of a CoLa-B frame.
pub const B_MAGIC: [u8; 4] = [STX; 4];
/// CoLa-B header: magic and length.
pub const B_HEADER_LEN: usize = 8;
/// Longest frame accepted (`memory.toml` `[telegram] max_telegram_bytes`).
pub const MAX_FRAME_LEN: usize = budget::TELEGRAM_MAX_TELEGRAM_BYTES;
/// TCP port of CoLa-A by convention.
pub const PORT_A: u16 = 2111;
/// TCP port of CoLa-B by convention.
pub const PORT_B: u16 = 2112;
/// Password hash of the "authorised client" access level 3.
pub const AUTHORISED_CLIENT_PASSWORD: u32 = 0xF472_4744;
/// Name of the scan data telegram.
pub const SCANDATA: &[u8] = b"LMDscandata";

/// Errors of the CoLa wire layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Error {
    /// The frame or body ended before a field.
    Truncated,
    /// Frame markers (STX/ETX or the CoLa-B magic) or the length are wrong.
    BadFrame,
    /// CoLa-B XOR checksum mismatch.
    Checksum,
    /// The payload is not `sXX name ...`.
    BadCommand,
    /// The message is not an `LMDscandata` telegram.
    NotScanData,
    /// A CoLa-A token is not a number of the field's width.
    BadNumber,
    /// Bytes left after the last field.
    TrailingBytes,
    /// A channel has more points than [`MAX_POINTS`].
    TooManyPoints,
    /// A channel's point count differs from the first channel's.
    ChannelMismatch,
    /// A trailer flag is neither 0 nor 1.
    BadFlag,
    /// The output buffer is too small.
    BufferTooSmall,
    /// The device answered `sFA` with this error code (3 = variable unknown).
    Device(u16),
}

impl core::fmt::Display for Error {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Error::Truncated => f.write_str("CoLa frame or body ended before a field"),
            Error::BadFrame => f.write_str("CoLa frame markers or length are wrong"),
            Error::Checksum => f.write_str("CoLa-B XOR checksum does not match"),
            Error::BadCommand => f.write_str("CoLa payload is not `sXX name ...`"),
            Error::NotScanData => f.write_str("CoLa telegram is not LMDscandata"),
            Error::BadNumber => f.write_str("CoLa-A token is not a number of the field's width"),
            Error::TrailingBytes => f.write_str("bytes left after the last CoLa field"),
            Error::TooManyPoints => write!(f, "CoLa channel has more than {MAX_POINTS} points (memory.toml [scan] max_scan_points)"),
            Error::ChannelMismatch => f.write_str("CoLa channel point count differs from the first channel's"),
            Error::BadFlag => f.write_str("CoLa trailer flag is neither 0 nor 1"),
            Error::BufferTooSmall => f.write_str("output buffer too small for the CoLa telegram"),
            Error::Device(code) => write!(f, "device answered sFA error code {code}"),
        }
    }
}

impl core::error::Error for Error {}

/// The two framings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Framing {
    /// ASCII, STX/ETX (port 2111).
    A,
    /// Binary, magic + length + XOR (port 2112).
    B,
}

/// XOR of all bytes (the CoLa-B checksum).
pub fn xor(bytes: &[u8]) -> u8 {
    // Eight bytes at a time, then fold the lanes.
    let mut words = bytes.chunks_exact(8);
    let mut acc = 0u64;
    for w in &mut words {
        acc ^= u64::from_le_bytes(w.try_into().unwrap_or([0; 8]));
    }
    let lanes = acc.to_le_bytes().iter().fold(0, |a, &b| a ^ b);
    words.remainder().iter().fold(lanes, |a, &b| a ^ b)
}

#[cfg(test)]
mod tests {
    use super::fields::{AsciiFields, Fields};
    use super::*;
    use crate::wire::framer::{Event, Framer};
    use crate::wire::scan::{DeviceTime, Encoder, Scan, ScanEvent, Source};

    fn hex(s: &str) -> [u8; 256] {
        let mut out = [0u8; 256];
        for (i, c) in s.as_bytes().chunks(2).enumerate() {
            out[i] = u8::from_str_radix(core::str::from_utf8(c).unwrap(), 16).unwrap();
        }
        out
    }

    #[test]
    fn subscribe_vector_cola_b() {
        let want = hex("020202020000001173454e204c4d447363616e64617461200133");
        let mut out = [0xa5u8; 64];
        let n = Request::SubscribeScanData(true)
            .emit(Framing::B, &mut out)
            .unwrap();
        assert_eq!(n, 26);
        assert_eq!(&out[..n], &want[..26]);
        assert_eq!(out[n], 0xa5);
        let p = frame_payload(Framing::B, &out[..n]).unwrap();
        assert_eq!(p, b"sEN LMDscandata \x01");
    }

    #[test]
    fn requests_in_both_framings() {
        let mut out = [0u8; 128];
        let req = Request::SetAccessMode {
            level: 3,
            password: AUTHORISED_CLIENT_PASSWORD,
        };
        let n = req.emit(Framing::A, &mut out).unwrap();
        assert_eq!(&out[..n], b"\x02sMN SetAccessMode 03 F4724744\x03");
        let n = req.emit(Framing::B, &mut out).unwrap();
        // The LMS111 recording's first frame.
        let want = hex("0202020200000017734d4e205365744163636573734d6f64652003f4724744b3");
        assert_eq!(&out[..n], &want[..32]);
        let cases: [(Request<'_>, &[u8]); 6] = [
            (Request::StartMeasurement, b"sMN LMCstartmeas"),
            (Request::StopMeasurement, b"sMN LMCstopmeas"),
            (Request::Run, b"sMN Run"),
            (Request::PollScanData, b"sRN LMDscandata"),
            (Request::Read("DeviceIdent"), b"sRN DeviceIdent"),
            (Request::SubscribeScanData(false), b"sEN LMDscandata 0"),
        ];
        for (r, p) in cases {
            let n = r.emit(Framing::A, &mut out).unwrap();
            assert_eq!(frame_payload(Framing::A, &out[..n]).unwrap(), p);
            let m = parse_message(p).unwrap();
            assert_eq!(m.name, r.name().as_bytes());
        }
        assert_eq!(
            Request::Read("").emit(Framing::A, &mut out),
            Err(Error::BadCommand)
        );
        assert_eq!(
            Request::Read("a b").emit(Framing::A, &mut out),
            Err(Error::BadCommand)
        );
        let long = core::str::from_utf8(&[b'x'; 90]).unwrap();
        assert_eq!(
            Request::Read(long).emit(Framing::B, &mut out),
            Err(Error::BadCommand)
        );
        let mut tiny = [0u8; 4];
        assert_eq!(
            Request::Run.emit(Framing::B, &mut tiny),
            Err(Error::BufferTooSmall)
        );
    }

    #[test]
    fn messages_and_device_errors() {
        let m = parse_message(b"sAN SetAccessMode \x01").unwrap();
        assert_eq!(
            (m.kind, m.name, m.body),
            (Kind::MethodReply, &b"SetAccessMode"[..], &b"\x01"[..])
        );
        assert!(m.kind.is_from_device());
        let m = parse_message(b"sMN Run").unwrap();
        assert_eq!(
            (m.kind, m.name, m.body.len()),
            (Kind::Method, &b"Run"[..], 0)
        );
        assert!(!m.kind.is_from_device());
        let e = parse_message(b"sFA\x00\x03").unwrap();
        assert_eq!(error_code(Framing::B, &e), Ok(3));
        let e = parse_message(b"sFA 3").unwrap();
        assert_eq!(error_code(Framing::A, &e), Ok(3));
        assert_eq!(
            error_code(Framing::B, &parse_message(b"sFA\x00").unwrap()),
            Err(Error::Truncated)
        );
        assert_eq!(error_code(Framing::B, &m), Err(Error::BadCommand));
        assert_eq!(parse_message(b"sR"), Err(Error::BadCommand));
        assert_eq!(parse_message(b"xRN abc"), Err(Error::BadCommand));
        assert_eq!(parse_message(b"sRNabc"), Err(Error::BadCommand));
        assert_eq!(parse_message(b"sRN "), Err(Error::BadCommand));
        assert!(matches!(
            parse_message(b"sXY a").unwrap().kind,
            Kind::Unknown(_)
        ));
        // A framed sFA is reported as a device error by decode_frame.
        let mut out = [0u8; 32];
        let n = emit_frame(Framing::B, b"sFA\x00\x03", &mut out).unwrap();
        let mut s = Scan::new();
        assert_eq!(
            decode_frame(Framing::B, &out[..n], &mut s),
            Err(Error::Device(3))
        );
        let n = emit_frame(Framing::B, b"sAN Run \x01", &mut out).unwrap();
        assert_eq!(decode_frame(Framing::B, &out[..n], &mut s), Ok(false));
    }

    #[test]
    fn frame_checks() {
        let mut out = [0u8; 32];
        let n = emit_frame(Framing::B, b"sMN Run", &mut out).unwrap();
        let mut bad = out;
        bad[n - 1] ^= 1;
        assert_eq!(frame_payload(Framing::B, &bad[..n]), Err(Error::Checksum));
        assert_eq!(
            frame_payload(Framing::B, &out[..n - 1]),
            Err(Error::BadFrame)
        );
        assert_eq!(frame_payload(Framing::B, &out[1..n]), Err(Error::BadFrame));
        assert_eq!(frame_payload(Framing::A, b"\x02abc"), Err(Error::BadFrame));
        assert_eq!(frame_payload(Framing::A, b"\x02abc\x03"), Ok(&b"abc"[..]));
        assert_eq!(
            emit_frame(Framing::A, b"a\x01", &mut out),
            Err(Error::BadFrame)
        );
        assert_eq!(emit_frame(Framing::A, b"", &mut out), Err(Error::BadFrame));
    }

    /// The CoLa-A MRS1000 telegram shape, shortened to 3 points, with every trailer block.
    const MRS_A: &[u8] =
        b"sSN LMDscandata 1 0 107FA24 0 0 3FB0 3FB1 9B6285F9 9B6384B8 0 0 0 0 FE0C 1388 B4 \
1 2A 3E8 \
3 DIST1 3F800000 00000000 FFF8C088 9C4 3 6E0 0 703 DIST2 40000000 00000000 FFF8C088 9C4 3 1 2 3 \
ANGL 3F800000 00000000 FFF8C088 9C4 3 1 2 3 \
1 RSSI1 3F800000 00000000 FFF8C088 9C4 3 FF 80 0 \
1 3F800000 0 0 0 0 0 1 0 \
1 A front left \
1 3 a b \
1 7B2 1 1 1 37 1 E9E30 \
1 FDIN 5 6 -10";

    #[test]
    fn cola_a_scandata_every_field() {
        let m = parse_message(MRS_A).unwrap();
        let mut s = Scan::new();
        decode_scandata(Framing::A, &m, &mut s).unwrap();
        let h = &s.header;
        assert_eq!(h.source, Source::ColaA);
        assert_eq!((h.version, h.device_number, h.serial), (1, 0, 0x107FA24));
        assert_eq!((h.telegram_counter, h.scan_counter), (0x3FB0, 0x3FB1));
        assert_eq!(
            (h.time_since_startup_us, h.transmission_time_us),
            (0x9B6285F9, 0x9B6384B8)
        );
        assert_eq!(h.layer_angle_cdeg, -500);
        assert_eq!(h.scan_frequency_chz, 5000);
        assert_eq!(h.measurement_frequency_hz, 18_000);
        assert_eq!(h.encoder_count, 1);
        assert_eq!(
            h.encoders[0],
            Encoder {
                position: 0x2A,
                speed: 0x3E8
            }
        );
        assert_eq!((h.start_angle, h.angle_step), (-475_000, 2500));
        assert_eq!(s.len(), 3);
        assert_eq!(s.echoes(), 2);
        assert_eq!(s.ranges_mm(0), &[0x6E0, 0, 0x703]);
        assert_eq!(s.ranges_mm(1), &[2, 4, 6]);
        assert_eq!(s.reflectivity(0), &[255, 128, 0]);
        assert_eq!(h.reflectivity_full_scale, 255);
        assert_eq!(h.ignored_channels, 1);
        assert_eq!(s.angles(), &[-475_000, -472_500, -470_000]);
        assert_eq!(h.position.unwrap().xyz[0], 1.0);
        assert_eq!(h.position.unwrap().transmits_name, 0);
        assert_eq!(h.name.as_bytes(), b"front left");
        assert_eq!(h.comment.as_bytes(), b"a b");
        assert_eq!(
            h.time,
            Some(DeviceTime {
                year: 1970,
                month: 1,
                day: 1,
                hour: 1,
                minute: 0x37,
                second: 1,
                micros: 958_000
            })
        );
        assert_eq!(
            h.event,
            Some(ScanEvent {
                kind: *b"FDIN",
                encoder_position: 5,
                time_us: 6,
                angle: -10
            })
        );
    }

    #[test]
    fn cola_a_malformed_bodies() {
        let mut s = Scan::new();
        // A minimal body, then one fault at a time.
        let base = b"sSN LMDscandata 1 0 1 0 0 1 2 3 4 0 0 0 0 0 5DC A2 0 1 DIST1 3F800000 0 0 D05 2 10 20 0 0 0 0 0 0";
        let m = parse_message(base).unwrap();
        decode_scandata(Framing::A, &m, &mut s).unwrap();
        assert_eq!(s.ranges_mm(0), &[16, 32]);
        let bad: [(&[u8], Error); 6] = [
            (b"sSN LMDscandata 1 0 1 0 0 1 2 3 4 0 0 0 0 0 5DC A2 0 1 DIST1 3F800000 0 0 D05 2 10 20 0 0 0 0 0 0 7", Error::TrailingBytes),
            (b"sSN LMDscandata 1 0 1 0 0 1 2 3 4 0 0 0 0 0 5DC A2 0 1 DIST1 3F800000 0 0 D05 2 10 2G 0 0 0 0 0 0", Error::BadNumber),
            (b"sSN LMDscandata 1 0 1 0 0 1 2 3 4 0 0 0 0 0 5DC A2 0 1 DIST1 3F800000 0 0 D05 2 10", Error::Truncated),
            (b"sSN LMDscandata 1 0 1 0 0 1 2 3 4 0 0 0 0 0 5DC A2 0 1 DIST1 3F800000 0 0 D05 801 10", Error::TooManyPoints),
            (b"sSN LMDscandata 1 0 1 0 0 1 2 3 4 0 0 0 0 0 5DC A2 0 1 DIST1 3F800000 0 0 D05 2 10 20 0 2 0 0 0 0", Error::BadFlag),
            (b"sSN LMDscandata 1 0 1 100 0 1 2 3 4 0 0 0 0 0 5DC A2 0 1 DIST1 3F800000 0 0 D05 2 10 20 0 0 0 0 0 0", Error::BadNumber),
        ];
        for (b, e) in bad {
            let m = parse_message(b).unwrap();
            assert_eq!(
                decode_scandata(Framing::A, &m, &mut s),
                Err(e),
                "{}",
                core::str::from_utf8(b).unwrap()
            );
            assert!(s.is_empty());
        }
        let other = parse_message(b"sRA DeviceIdent 1").unwrap();
        assert_eq!(
            decode_scandata(Framing::A, &other, &mut s),
            Err(Error::NotScanData)
        );
    }

    #[test]
    fn cola_b_scale_offset_and_short_trailer() {
        // Build a CoLa-B body by hand: 2 points, DIST1 scale 2, offset 0.5 m, no trailer flags
        // after the time flag is missing (older firmware ends early).
        let mut p = [0u8; 200];
        let mut n = 0;
        let mut put = |b: &[u8]| {
            p[n..n + b.len()].copy_from_slice(b);
            n += b.len();
        };
        put(b"sRA LMDscandata ");
        put(&[0, 1, 0, 1, 1, 2, 3, 4, 0, 0, 0, 9, 0, 10]);
        put(&[0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 0]);
        put(&(-250i16).to_be_bytes());
        put(&2500u32.to_be_bytes());
        put(&18000u32.to_be_bytes());
        put(&[0, 0, 0, 1]);
        put(b"DIST2");
        put(&2.0f32.to_bits().to_be_bytes());
        put(&0.5f32.to_bits().to_be_bytes());
        put(&(-450_000i32).to_be_bytes());
        put(&10000u16.to_be_bytes());
        put(&2u16.to_be_bytes());
        put(&[0, 100, 0, 0]);
        put(&[0, 0]);
        let mut frame = [0u8; 256];
        let fl = emit_frame(Framing::B, &p[..n], &mut frame).unwrap();
        let mut s = Scan::new();
        assert_eq!(decode_frame(Framing::B, &frame[..fl], &mut s), Ok(true));
        assert_eq!(s.header.layer_angle_cdeg, -250);
        assert_eq!(s.header.measurement_frequency_hz, 18_000);
        assert_eq!(s.header.range_scale, 2.0);
        assert_eq!(s.echoes(), 2);
        assert_eq!(s.ranges_mm(0), &[0, 0]);
        assert_eq!(s.ranges_mm(1), &[700, 500]);
        assert_eq!((s.header.telegram_counter, s.header.scan_counter), (9, 10));
        assert_eq!(s.header.time, None);
        // Bytes after the channels are read as trailer flags: 7 is no flag, one byte is short.
        p[n] = 0;
        p[n + 1] = 7;
        let fl = emit_frame(Framing::B, &p[..n + 2], &mut frame).unwrap();
        assert_eq!(
            decode_frame(Framing::B, &frame[..fl], &mut s),
            Err(Error::BadFlag)
        );
        assert!(s.is_empty());
        let fl = emit_frame(Framing::B, &p[..n + 1], &mut frame).unwrap();
        assert_eq!(
            decode_frame(Framing::B, &frame[..fl], &mut s),
            Err(Error::Truncated)
        );
    }

    struct Buf {
        b: [u8; 600],
        n: usize,
    }

    impl Buf {
        fn put(&mut self, x: &[u8]) {
            self.b[self.n..self.n + x.len()].copy_from_slice(x);
            self.n += x.len();
        }
        /// Copy one CoLa-A number of `width` bytes as big-endian bytes.
        fn num(&mut self, f: &mut AsciiFields<'_>, width: usize) -> u32 {
            let v = f.num(width).unwrap();
            self.put(&v.to_be_bytes()[4 - width..]);
            v
        }
        fn bytes(&self) -> &[u8] {
            &self.b[..self.n]
        }
    }

    #[test]
    fn transcoding_b_to_a_keeps_every_field() {
        // The CoLa-A test telegram is rewritten as CoLa-B field by field, then transcoded back.
        let m = parse_message(MRS_A).unwrap();
        let mut a = Scan::new();
        decode_scandata(Framing::A, &m, &mut a).unwrap();
        let mut b = Buf { b: [0; 600], n: 0 };
        b.put(b"sSN LMDscandata ");
        let mut f = AsciiFields::new(m.body);
        // version .. measurement frequency, encoder count 1 and its block.
        for w in [2, 2, 4, 1, 1, 2, 2, 4, 4, 1, 1, 1, 1, 2, 4, 4, 2, 4, 2] {
            b.num(&mut f, w);
        }
        for width in [2usize, 1] {
            let channels = b.num(&mut f, 2);
            for _ in 0..channels {
                // CoLa-B names are 5 bytes: "ANGL" is padded.
                let name = f.name().unwrap();
                b.put(name);
                b.put(&b"     "[..5 - name.len()]);
                for w in [4usize, 4, 4, 2] {
                    b.num(&mut f, w);
                }
                let count = b.num(&mut f, 2);
                for _ in 0..count {
                    b.num(&mut f, width);
                }
            }
        }
        // Trailer: position block, name, comment, time, event.
        b.num(&mut f, 2);
        for w in [4, 4, 4, 4, 4, 4, 1, 1] {
            b.num(&mut f, w);
        }
        for _ in 0..2 {
            b.num(&mut f, 2);
            let s = f.string().unwrap();
            b.put(&(s.len() as u16).to_be_bytes());
            b.put(s);
        }
        for w in [2, 2, 1, 1, 1, 1, 1, 4, 2] {
            b.num(&mut f, w);
        }
        b.put(f.fixed(4).unwrap());
        for _ in 0..3 {
            b.num(&mut f, 4);
        }
        assert!(f.at_end());
        let mut frame = [0u8; 700];
        let fl = emit_frame(Framing::B, b.bytes(), &mut frame).unwrap();
        let mut sb = Scan::new();
        assert_eq!(decode_frame(Framing::B, &frame[..fl], &mut sb), Ok(true));
        let mut out = [0u8; 1024];
        let an = transcode_scandata_b_to_a(b.bytes(), &mut out).unwrap();
        let mut sa = Scan::new();
        let ma = parse_message(&out[..an]).unwrap();
        decode_scandata(Framing::A, &ma, &mut sa).unwrap();
        for s in [&sa, &sb] {
            let mut h = s.header;
            h.source = Source::None;
            let mut ha = a.header;
            ha.source = Source::None;
            assert_eq!(h, ha);
            assert_eq!(s.ranges_mm(0), a.ranges_mm(0));
            assert_eq!(s.ranges_mm(1), a.ranges_mm(1));
            assert_eq!(s.reflectivity(0), a.reflectivity(0));
        }
        let text = core::str::from_utf8(&out[..an]).unwrap();
        assert!(
            text.contains(" 3F800000 00000000 FFF8C088 9C4 3 "),
            "{text}"
        );
        assert!(text.contains(" A front left 1 3 a b "), "{text}");
        let mut small = [0u8; 40];
        assert_eq!(
            transcode_scandata_b_to_a(b.bytes(), &mut small),
            Err(Error::BufferTooSmall)
        );
        // A channel name CoLa-A cannot carry as one token (found by the cola_b fuzz target):
        // the CoLa-B scan still decodes (channel ignored), the transcoder refuses it.
        let at = b.bytes().windows(5).position(|w| w == b"DIST2").unwrap();
        let mut nul = Buf { b: b.b, n: b.n };
        nul.b[at..at + 5].copy_from_slice(b"\0\0\0\0\0");
        let m = parse_message(nul.bytes()).unwrap();
        assert!(decode_scandata(Framing::B, &m, &mut sb).is_ok());
        assert_eq!(sb.header.ignored_channels, 2);
        assert_eq!(
            transcode_scandata_b_to_a(nul.bytes(), &mut out),
            Err(Error::BadFrame)
        );
        nul.b[at..at + 5].copy_from_slice(b"DI T2");
        assert_eq!(
            transcode_scandata_b_to_a(nul.bytes(), &mut out),
            Err(Error::BadFrame)
        );
        assert_eq!(
            transcode_scandata_b_to_a(b"sAN Run \x01", &mut out),
            Err(Error::NotScanData)
        );
    }

    #[test]
    fn xor_matches_the_bytewise_fold() {
        let mut b = [0u8; 61];
        for (i, v) in b.iter_mut().enumerate() {
            *v = (i as u8).wrapping_mul(37) ^ 0x5A;
        }
        for n in 0..b.len() {
            assert_eq!(xor(&b[..n]), b[..n].iter().fold(0, |a, &x| a ^ x), "n={n}");
        }
    }

    #[test]
    fn non_printable_search_matches_the_plain_search() {
        let mut b = [b'x'; 100];
        assert_eq!(first_non_printable(&b), None);
        for at in [0usize, 5, 31, 32, 33, 63, 64, 95, 99] {
            for bad in [0x02u8, 0x03, 0x1F, 0x7F, 0xFF] {
                b = [b'~'; 100];
                b[at] = bad;
                b[99.min(at + 3)] = 0x03;
                let want = b.iter().position(|x| !(0x20..=0x7E).contains(x));
                assert_eq!(first_non_printable(&b), want, "at {at} byte {bad:#x}");
            }
        }
        assert_eq!(first_non_printable(b" \x7e"), None);
    }

    #[test]
    fn cola_a_framer_resyncs() {
        let mut st = [0u8; 256];
        let mut fr = Framer::<ColaA>::new(&mut st);
        fr.push(b"zz\x02sRA a 1\x02sAN Run 1\x03\x02bad\x01\x02sEA LMDscandata 1\x03\x02part");
        let mut got = 0;
        let mut drops = 0;
        while let Some(ev) = fr.next_event() {
            match ev {
                Event::Frame(f) => {
                    got += 1;
                    assert!(parse_message(frame_payload(Framing::A, f).unwrap()).is_ok());
                }
                Event::Dropped(_) => drops += 1,
                _ => panic!("no ack in CoLa"),
            }
        }
        assert_eq!(got, 2);
        assert!(drops >= 3);
        let s = fr.stats();
        assert_eq!((s.garbage >= 1, s.malformed), (true, 2));
        fr.push(b" 1\x03");
        assert!(matches!(
            fr.next_event(),
            Some(Event::Frame(b"\x02part 1\x03"))
        ));
    }

    #[test]
    fn cola_b_framer_resyncs() {
        let mut one = [0u8; 64];
        let n = Request::SubscribeScanData(true)
            .emit(Framing::B, &mut one)
            .unwrap();
        let mut stream = [0u8; 256];
        let mut len = 0;
        let mut put = |b: &[u8]| {
            stream[len..len + b.len()].copy_from_slice(b);
            len += b.len();
        };
        put(b"\x02\x02\x02\x02\xff\xff\xff\xff"); // bad length
        put(&one[..n - 1]);
        put(&[one[n - 1] ^ 0x40]); // bad checksum
        put(b"\x02\x02\x02junk");
        put(&one[..n]);
        let mut st = [0u8; 512];
        let mut fr = Framer::<ColaB>::new(&mut st);
        fr.push(&stream[..len]);
        let mut frames = 0;
        while let Some(ev) = fr.next_event() {
            if let Event::Frame(f) = ev {
                assert_eq!(f, &one[..n]);
                frames += 1;
            }
        }
        assert_eq!(frames, 1);
        let s = fr.stats();
        assert!(s.bad_length >= 1 && s.checksum >= 1, "{s:?}");
    }
}
