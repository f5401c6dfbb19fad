//! `LMDscandata` decoding into a [`Scan`]: channels, encoders, flags, body.

use super::fields::{AsciiFields, BinFields, Fields};
use super::frame::frame_payload;
use super::message::{error_code, parse_message, Kind, Message};
use super::{Error, Framing};
use crate::wire::scan::{
    DeviceTime, Encoder, Label, Position, Scan, ScanEvent, Source, MAX_ENCODERS, MAX_POINTS,
};

/// Decode an `LMDscandata` message (from [`parse_message`]) into `scan`.
///
/// # Errors
/// [`Error::NotScanData`] for another message; [`Error::Truncated`], [`Error::BadNumber`],
/// [`Error::TooManyPoints`], [`Error::ChannelMismatch`], [`Error::BadFlag`],
/// [`Error::TrailingBytes`] for a malformed body. On error the scan is left empty.
pub fn decode_scandata(framing: Framing, m: &Message<'_>, scan: &mut Scan) -> Result<(), Error> {
    scan.clear();
    if !m.is_scandata() {
        return Err(Error::NotScanData);
    }
    let r = match framing {
        Framing::A => decode_body(&mut AsciiFields::new(m.body), scan, Source::ColaA),
        Framing::B => decode_body(&mut BinFields { b: m.body, pos: 0 }, scan, Source::ColaB),
    };
    if r.is_err() {
        scan.clear();
    }
    r
}

/// Check a frame, split it and decode it if it is an `LMDscandata` telegram.
///
/// Returns `Ok(true)` for a decoded scan, `Ok(false)` for another (valid) message.
///
/// # Errors
/// As [`frame_payload`], [`parse_message`], [`decode_scandata`]; [`Error::Device`] for an
/// `sFA` answer.
pub fn decode_frame(framing: Framing, frame: &[u8], scan: &mut Scan) -> Result<bool, Error> {
    let payload = frame_payload(framing, frame)?;
    let m = parse_message(payload)?;
    if m.kind == Kind::Error {
        return Err(Error::Device(error_code(framing, &m)?));
    }
    if !m.is_scandata() {
        return Ok(false);
    }
    decode_scandata(framing, &m, scan).map(|()| true)
}

#[derive(Clone, Copy)]
pub(super) enum Target {
    Dist(usize),
    Rssi(usize),
    Ignore,
}

pub(super) fn target(name: &[u8]) -> Target {
    match name {
        b"DIST1" => Target::Dist(0),
        b"DIST2" => Target::Dist(1),
        b"DIST3" => Target::Dist(2),
        b"RSSI1" => Target::Rssi(0),
        b"RSSI2" => Target::Rssi(1),
        b"RSSI3" => Target::Rssi(2),
        _ => Target::Ignore,
    }
}

pub(super) fn channels<'a, F: Fields<'a>>(
    f: &mut F,
    width: usize,
    scan: &mut Scan,
    have_layout: &mut bool,
) -> Result<(), Error> {
    let n_channels = f.num(2)?;
    for _ in 0..n_channels {
        let name = f.name()?;
        let scale = f32::from_bits(f.num(4)?);
        let offset = f32::from_bits(f.num(4)?);
        let start = f.num(4)? as i32;
        let step = f.num(2)? as i32;
        let count = f.num(2)? as usize;
        if count > MAX_POINTS {
            return Err(Error::TooManyPoints);
        }
        if !*have_layout {
            scan.set_layout(count, start, step)
                .map_err(|_| Error::TooManyPoints)?;
            *have_layout = true;
        }
        let mut t = target(name);
        if !matches!(t, Target::Ignore) && count != scan.len() {
            return Err(Error::ChannelMismatch);
        }
        if let Target::Dist(e) = t {
            if e == 0 || scan.header.range_scale == 0.0 {
                scan.header.range_scale = scale;
            }
        }
        if let Target::Rssi(_) = t {
            scan.header.reflectivity_full_scale = if width == 1 { 0xFF } else { 0xFFFF };
        }
        let identity = scale == 1.0 && offset == 0.0;
        // A row beyond the capacity is skipped and counted.
        let claimed = match t {
            Target::Dist(e) if scan.claim_range_row(e).is_err() => false,
            Target::Rssi(e) if scan.claim_reflectivity_row(e).is_err() => false,
            _ => true,
        };
        if !claimed {
            t = Target::Ignore;
        }
        match t {
            Target::Dist(e) => {
                let row = scan.ranges_mm_mut(e);
                if identity {
                    f.values(width, count, |i, v| {
                        if let Some(r) = row.get_mut(i) {
                            *r = v;
                        }
                    })?;
                } else {
                    let off_mm = offset * 1000.0;
                    f.values(width, count, |i, v| {
                        if let Some(r) = row.get_mut(i) {
                            let mm = v as f32 * scale + off_mm;
                            *r = if mm.is_finite() && mm > 0.0 {
                                (mm + 0.5) as u32
                            } else {
                                0
                            };
                        }
                    })?;
                }
            }
            Target::Rssi(e) => {
                let row = scan.reflectivity_mut(e);
                if identity {
                    f.values(width, count, |i, v| {
                        if let Some(r) = row.get_mut(i) {
                            *r = v as u16;
                        }
                    })?;
                } else {
                    f.values(width, count, |i, v| {
                        if let Some(r) = row.get_mut(i) {
                            let x = v as f32 * scale + offset;
                            *r = if x.is_finite() && x > 0.0 {
                                (x + 0.5).min(65535.0) as u16
                            } else {
                                0
                            };
                        }
                    })?;
                }
            }
            Target::Ignore => {
                scan.header.ignored_channels = scan.header.ignored_channels.saturating_add(1);
                f.values(width, count, |_, _| {})?;
            }
        }
    }
    Ok(())
}

/// Read a trailer flag; a body that ends exactly here reads as 0 (older firmware).
pub(super) fn flag<'a, F: Fields<'a>>(f: &mut F) -> Result<bool, Error> {
    if f.at_end() {
        return Ok(false);
    }
    match f.num(2)? {
        0 => Ok(false),
        1 => Ok(true),
        _ => Err(Error::BadFlag),
    }
}

pub(super) fn decode_body<'a, F: Fields<'a>>(
    f: &mut F,
    scan: &mut Scan,
    source: Source,
) -> Result<(), Error> {
    let h = &mut scan.header;
    h.source = source;
    h.version = f.num(2)? as u16;
    h.device_number = f.num(2)? as u16;
    h.serial = f.num(4)?;
    h.device_status = [f.num(1)? as u8, f.num(1)? as u8];
    h.telegram_counter = f.num(2)? as u16;
    h.scan_counter = f.num(2)? as u16;
    h.time_since_startup_us = f.num(4)?;
    h.transmission_time_us = f.num(4)?;
    h.input_status = [f.num(1)? as u8, f.num(1)? as u8];
    h.output_status = [f.num(1)? as u8, f.num(1)? as u8];
    h.layer_angle_cdeg = f.num(2)? as u16 as i16;
    h.scan_frequency_chz = f.num(4)?;
    let mf = f.num(4)?;
    h.measurement_frequency_hz = if mf > 10_000 { mf / 100 } else { mf }.saturating_mul(100);
    h.encoder_count = f.num(2)? as u16;
    for i in 0..h.encoder_count as usize {
        let e = Encoder {
            position: f.num(4)?,
            speed: f.num(2)? as u16,
        };
        if let Some(slot) = h.encoders.get_mut(i).filter(|_| i < MAX_ENCODERS) {
            *slot = e;
        }
    }
    let mut have_layout = false;
    channels(f, 2, scan, &mut have_layout)?;
    channels(f, 1, scan, &mut have_layout)?;
    let h = &mut scan.header;
    if flag(f)? {
        let mut p = Position::default();
        for v in p.xyz.iter_mut().chain(p.rotation.iter_mut()) {
            *v = f32::from_bits(f.num(4)?);
        }
        p.rotation_type = f.num(1)? as u8;
        p.transmits_name = f.num(1)? as u8;
        h.position = Some(p);
    }
    if flag(f)? {
        h.name = Label::new(f.string()?);
    }
    if flag(f)? {
        h.comment = Label::new(f.string()?);
    }
    if flag(f)? {
        h.time = Some(DeviceTime {
            year: f.num(2)? as u16,
            month: f.num(1)? as u8,
            day: f.num(1)? as u8,
            hour: f.num(1)? as u8,
            minute: f.num(1)? as u8,
            second: f.num(1)? as u8,
            micros: f.num(4)?,
        });
    }
    if flag(f)? {
        let kind = f.fixed(4)?;
        let mut k = [0u8; 4];
        for (d, s) in k.iter_mut().zip(kind.iter()) {
            *d = *s;
        }
        h.event = Some(ScanEvent {
            kind: k,
            encoder_position: f.num(4)?,
            time_us: f.num(4)?,
            angle: f.num(4)? as i32,
        });
    }
    if !f.at_end() {
        return Err(Error::TrailingBytes);
    }
    Ok(())
}
