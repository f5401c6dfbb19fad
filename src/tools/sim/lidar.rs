//! Virtual SICK scanners: ray-cast on their real angular grids, with range noise,
//! reflectivity by material and occlusion, emitting the telegrams the drivers parse.
//!
//! - [`Mrs1104`]: 4 layers (elevations −5.0, −2.5, 0, +2.5°), 0.25° steps, one layer every
//!   20 ms (12.5 Hz per layer), `LMDscandata` with a 16-bit `DIST1` and an 8-bit `RSSI1`
//!   channel, in CoLa-B (`02 02 02 02`, length, payload, XOR) or CoLa-A (the same body
//!   through [`cola::transcode_scandata_b_to_a`]). The output angular range is the device's
//!   `LMPoutputRange` (a real MRS1104 setting): the full 275° field or a narrower sector,
//!   which keeps committed scenarios small.
//! - [`Lms2xxPushbroom`]: an LMS2xx tilted down, 180° at 1° (181 values) every 13.33 ms
//!   (75 Hz), mm, 8 m mode: continuous `B0` replies with SICK's CRC built by
//!   [`lms2xx::ScanReply`]. No echo (open sky, water) is `0x1FFF`, a return beyond 8.183 m
//!   is `0x1FF7`.

use super::world::{Material, World};
use super::{Mount, Pose, Rng};
use crate::wire::cola::{self, Framing};
use crate::wire::lms2xx::{self, ScanReply, Unit};

/// Which framing a CoLa scanner speaks.
pub use crate::wire::cola::Framing as ColaFraming;

/// Laser returns of one beam: range in mm (0 = no echo) and 8-bit reflectivity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Return {
    /// Range (mm, 0 = none).
    pub range_mm: u32,
    /// Reflectivity, 0–255.
    pub rssi: u8,
}

/// Cast one beam: `az`, `el` in degrees in the sensor frame.
#[allow(clippy::too_many_arguments)]
pub fn beam(
    world: &World,
    pose: &Pose,
    mount: &Mount,
    az_deg: f32,
    el_deg: f32,
    t_us: i64,
    max_m: f32,
    noise_m: f32,
    rng: &mut Rng,
) -> Return {
    let (sa, ca) = az_deg.to_radians().sin_cos();
    let (se, ce) = el_deg.to_radians().sin_cos();
    let (o, d) = pose.sensor_ray(mount, [ce * ca, ce * sa, se]);
    let noise = rng.gauss() * noise_m;
    let Some(hit) = world.cast(o, d, t_us, max_m, rng) else {
        return Return::default();
    };
    if hit.material == Material::Water {
        // Specular: almost every beam is lost; a few come back as a weak, wrong echo.
        if rng.uniform() < 0.9 {
            return Return::default();
        }
        return Return {
            range_mm: ((hit.range * 1.7) * 1000.0) as u32,
            rssi: 3,
        };
    }
    let r = (hit.range + noise).max(0.05);
    // Brightness falls off slowly with range and with a grazing angle.
    let refl = hit.material.reflectivity() * (1.0 - 0.01 * r).max(0.3);
    let rssi = (refl * 250.0 + rng.gauss() * 3.0).clamp(1.0, 255.0) as u8;
    Return {
        range_mm: (r * 1000.0).round() as u32,
        rssi,
    }
}

/// An MRS1104 on TCP.
#[derive(Debug, Clone)]
pub struct Mrs1104 {
    /// Mount in the vehicle frame.
    pub mount: Mount,
    /// Framing on the wire.
    pub framing: Framing,
    /// First azimuth sent (degrees, sensor frame, positive left).
    pub az_min_deg: f32,
    /// Last azimuth sent (degrees).
    pub az_max_deg: f32,
    /// Range noise σ (m).
    pub noise_m: f32,
    rng: Rng,
    layer: usize,
    telegram_counter: u16,
    scan_counter: u16,
}

/// Layer elevations of the MRS1104 (1/100°, positive up).
pub const MRS_LAYERS_CDEG: [i16; 4] = [-500, -250, 0, 250];
/// Angular step of the MRS1104 (1/10000°).
pub const MRS_STEP: i32 = 2_500;
/// Time between two layer telegrams (µs): 4 layers at 12.5 Hz.
pub const MRS_LAYER_PERIOD_US: i64 = 20_000;
/// Maximum range (m).
pub const MRS_MAX_RANGE_M: f32 = 64.0;

fn put_u16(v: &mut Vec<u8>, x: u16) {
    v.extend_from_slice(&x.to_be_bytes());
}
fn put_u32(v: &mut Vec<u8>, x: u32) {
    v.extend_from_slice(&x.to_be_bytes());
}

impl Mrs1104 {
    /// A scanner at `mount` sending azimuths `az_min_deg ..= az_max_deg` (a multiple of
    /// 0.25°; the full field is −137.5 … +137.5).
    pub fn new(
        mount: Mount,
        framing: Framing,
        az_min_deg: f32,
        az_max_deg: f32,
        seed: u64,
    ) -> Self {
        Self {
            mount,
            framing,
            az_min_deg,
            az_max_deg,
            noise_m: 0.02,
            rng: Rng::new(seed, 11),
            layer: 0,
            telegram_counter: 0,
            scan_counter: 0,
        }
    }

    /// Beams per layer.
    pub fn beams(&self) -> usize {
        ((self.az_max_deg - self.az_min_deg) / 0.25).round() as usize + 1
    }

    /// The next layer's telegram (a whole frame as on the wire), scanned at `t_us`.
    pub fn telegram(&mut self, world: &World, pose: &Pose, t_us: i64) -> Vec<u8> {
        let layer = self.layer;
        self.layer = (self.layer + 1) % MRS_LAYERS_CDEG.len();
        let el_cdeg = MRS_LAYERS_CDEG[layer];
        let n = self.beams();
        let mut dist = Vec::with_capacity(n);
        let mut rssi = Vec::with_capacity(n);
        for i in 0..n {
            let az = self.az_min_deg + 0.25 * i as f32;
            let r = beam(
                world,
                pose,
                &self.mount,
                az,
                el_cdeg as f32 / 100.0,
                t_us,
                MRS_MAX_RANGE_M,
                self.noise_m,
                &mut self.rng,
            );
            dist.push(r.range_mm.min(65_535) as u16);
            rssi.push(if r.range_mm == 0 { 0 } else { r.rssi });
        }
        let payload = self.payload(el_cdeg, t_us, &dist, &rssi);
        self.telegram_counter = self.telegram_counter.wrapping_add(1);
        if layer == MRS_LAYERS_CDEG.len() - 1 {
            self.scan_counter = self.scan_counter.wrapping_add(1);
        }
        frame(self.framing, &payload)
    }

    /// The CoLa-B `sSN LMDscandata` payload (layout in [`crate::wire::cola`]).
    fn payload(&self, el_cdeg: i16, t_us: i64, dist: &[u16], rssi: &[u8]) -> Vec<u8> {
        let mut p = Vec::with_capacity(128 + 3 * dist.len());
        p.extend_from_slice(b"sSN LMDscandata ");
        put_u16(&mut p, 1); // version
        put_u16(&mut p, 1); // device number
        put_u32(&mut p, 0x0114_1104); // serial
        p.extend_from_slice(&[0, 0]); // device status
        put_u16(&mut p, self.telegram_counter);
        put_u16(&mut p, self.scan_counter);
        let device_us = (t_us.rem_euclid(1 << 32)) as u32;
        put_u32(&mut p, device_us); // time since start-up
        put_u32(&mut p, device_us.wrapping_add(600)); // time of transmission
        p.extend_from_slice(&[0, 0, 0, 0]); // inputs, outputs
        put_u16(&mut p, el_cdeg as u16); // layer angle
        put_u32(&mut p, 1250); // scan frequency 12.5 Hz
        put_u32(&mut p, 550); // measurement frequency 55 kHz
        put_u16(&mut p, 0); // encoders
        let start = ((self.az_min_deg + 90.0) * 10_000.0).round() as i32;
        // 16-bit channels: DIST1.
        put_u16(&mut p, 1);
        p.extend_from_slice(b"DIST1");
        put_u32(&mut p, 1.0f32.to_bits());
        put_u32(&mut p, 0.0f32.to_bits());
        put_u32(&mut p, start as u32);
        put_u16(&mut p, MRS_STEP as u16);
        put_u16(&mut p, dist.len() as u16);
        for &d in dist {
            put_u16(&mut p, d);
        }
        // 8-bit channels: RSSI1.
        put_u16(&mut p, 1);
        p.extend_from_slice(b"RSSI1");
        put_u32(&mut p, 1.0f32.to_bits());
        put_u32(&mut p, 0.0f32.to_bits());
        put_u32(&mut p, start as u32);
        put_u16(&mut p, MRS_STEP as u16);
        put_u16(&mut p, rssi.len() as u16);
        p.extend_from_slice(rssi);
        for _ in 0..5 {
            put_u16(&mut p, 0); // position, name, comment, time, event flags
        }
        p
    }
}

/// Wrap a CoLa-B `LMDscandata` payload as a frame in `framing` (CoLa-A: transcoded).
///
/// # Panics
/// Never for payloads built by [`Mrs1104`]; a payload the transcoder refuses is a bug in
/// the simulator and panics with its error.
pub fn frame(framing: Framing, payload_b: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8; 16 + 4 * payload_b.len()];
    let n = match framing {
        Framing::B => cola::emit_frame(Framing::B, payload_b, &mut out),
        Framing::A => {
            let mut a = vec![0u8; 4 * payload_b.len() + 64];
            let k = cola::transcode_scandata_b_to_a(payload_b, &mut a)
                .unwrap_or_else(|e| panic!("simulator payload does not transcode: {e:?}"));
            cola::emit_frame(Framing::A, &a[..k], &mut out)
        }
    }
    .unwrap_or_else(|e| panic!("simulator frame does not fit: {e:?}"));
    out.truncate(n);
    out
}

/// An LMS2xx tilted down as a pushbroom on a serial line.
#[derive(Debug, Clone)]
pub struct Lms2xxPushbroom {
    /// Mount in the vehicle frame (pitch down, e.g. 12°).
    pub mount: Mount,
    /// Range noise σ (m).
    pub noise_m: f32,
    rng: Rng,
    scan_index: u8,
}

/// Time between two LMS2xx scans (µs): 75 Hz.
pub const LMS_PERIOD_US: i64 = 13_333;
/// Values per scan: 180° at 1°.
pub const LMS_VALUES: usize = 181;
/// Largest range of the 8 m / mm mode (mm).
pub const LMS_MAX_MM: u32 = 8_183;

impl Lms2xxPushbroom {
    /// A scanner at `mount`.
    pub fn new(mount: Mount, seed: u64) -> Self {
        Self {
            mount,
            noise_m: 0.01,
            rng: Rng::new(seed, 21),
            scan_index: 0,
        }
    }

    /// The next `B0` telegram (continuous output), scanned at `t_us`.
    pub fn telegram(&mut self, world: &World, pose: &Pose, t_us: i64) -> Vec<u8> {
        let mut values = [0u16; LMS_VALUES];
        for (i, v) in values.iter_mut().enumerate() {
            // SICK angle i° runs from the right (0°) to the left (180°); azimuth = angle − 90°.
            let az = i as f32 - 90.0;
            let r = beam(
                world,
                pose,
                &self.mount,
                az,
                0.0,
                t_us,
                20.0,
                self.noise_m,
                &mut self.rng,
            );
            *v = match r.range_mm {
                0 => 0x1FFF,
                mm if mm > LMS_MAX_MM => 0x1FF7,
                mm => mm as u16,
            };
        }
        let reply = ScanReply {
            address: 0x80,
            unit: Unit::Mm,
            partial_offset_qdeg: None,
            values: &values,
            indices: None,
            status: 0x10,
        };
        self.scan_index = self.scan_index.wrapping_add(1);
        let mut out = vec![0u8; reply.buffer_len()];
        let n = reply
            .emit(&mut out)
            .unwrap_or_else(|e: lms2xx::Error| panic!("simulator B0 does not fit: {e:?}"));
        out.truncate(n);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::super::world::{Class, Ground, Object, Shape};
    use super::*;
    use crate::wire::lms2xx::{decode_scan, TelegramRepr, ValueMode};
    use crate::wire::scan::Scan;

    fn world() -> World {
        World {
            ground: Ground {
                slope_x: 0.0,
                ditch: None,
                road: Material::Asphalt,
                verge: Material::Grass,
                road_half_width: 3.0,
            },
            objects: vec![Object {
                class: Class::Wall,
                material: Material::Concrete,
                shape: Shape::Box {
                    length: 0.5,
                    width: 20.0,
                    height: 3.0,
                    yaw: 0.0,
                },
                x: 12.25,
                y: 0.0,
                porosity: 0.0,
                motion: None,
            }],
        }
    }

    #[test]
    fn mrs_telegrams_decode_with_the_project_decoder_in_both_framings() {
        let mount = Mount {
            x: 2.0,
            z: 1.0,
            ..Mount::default()
        };
        for framing in [Framing::B, Framing::A] {
            let mut s = Mrs1104::new(mount, framing, -10.0, 10.0, 1);
            let mut scan = Scan::new();
            for layer in 0..4 {
                let f = s.telegram(&world(), &Pose::default(), 20_000 * layer);
                assert!(cola::decode_frame(framing, &f, &mut scan).unwrap());
                assert_eq!(scan.len(), 81);
                assert_eq!(
                    scan.header.layer_angle_cdeg,
                    MRS_LAYERS_CDEG[layer as usize]
                );
                assert_eq!(scan.header.reflectivity_full_scale, 0xFF);
                // Straight ahead: the wall face 10 m in front of the sensor (cos el).
                let p = scan.point(0, 40).unwrap();
                assert!((p.x - 10.0).abs() < 0.1, "{framing:?} layer {layer}: {p:?}");
                assert!(p.y.abs() < 1e-3);
                assert!(p.reflectance > 0.05);
            }
        }
    }

    #[test]
    fn mrs_independent_byte_check() {
        // Walk the CoLa-B frame by hand, not through the project decoder.
        let mount = Mount {
            z: 1.0,
            ..Mount::default()
        };
        let mut s = Mrs1104::new(mount, Framing::B, -1.0, 1.0, 1);
        // The third layer is level (0°).
        s.telegram(&world(), &Pose::default(), 0);
        s.telegram(&world(), &Pose::default(), 0);
        let f = s.telegram(&world(), &Pose::default(), 0);
        assert_eq!(&f[..4], &[2, 2, 2, 2]);
        let len = u32::from_be_bytes([f[4], f[5], f[6], f[7]]) as usize;
        assert_eq!(f.len(), 8 + len + 1);
        let x = f[8..8 + len].iter().fold(0u8, |a, b| a ^ b);
        assert_eq!(x, f[8 + len]);
        let body = &f[8 + 16..];
        // DIST1 name at body offset 40 (header 38 + channel count 2).
        assert_eq!(&body[40..45], b"DIST1");
        let count = u16::from_be_bytes([body[59], body[60]]);
        assert_eq!(count, 9);
        let mid = u16::from_be_bytes([body[61 + 8], body[61 + 9]]);
        assert!((11_950..12_050).contains(&mid), "{mid}");
    }

    #[test]
    fn lms_pushbroom_hits_the_ground_where_trigonometry_says() {
        let mount = Mount {
            x: 1.0,
            z: 1.5,
            pitch: 14.4775, // sin = 0.25: the ground 6 m along the beam
            ..Mount::default()
        };
        let w = World {
            objects: vec![],
            ..world()
        };
        let mut s = Lms2xxPushbroom::new(mount, 3);
        let f = s.telegram(&w, &Pose::default(), 0);
        assert!(lms2xx::Telegram::new_checked(&f[..]).unwrap().verify_crc());
        assert_eq!(
            crate::testkit::emulator_lms2xx::device_crc(&f[..f.len() - 2]),
            u16::from_le_bytes([f[f.len() - 2], f[f.len() - 1]])
        );
        let t = TelegramRepr::parse_bytes(&f).unwrap();
        let mut scan = Scan::new();
        decode_scan(&t, ValueMode::Range13FieldsDazzle, &mut scan).unwrap();
        assert_eq!(scan.len(), 181);
        let ahead = scan.ranges_mm(0)[90];
        assert!((5_950..6_050).contains(&ahead), "{ahead}");
        // Sideways the beam stays level with the ground: no echo within 20 m.
        assert_eq!(scan.ranges_mm(0)[0], 0);
    }
}

#[cfg(test)]
mod framer_tests {
    use super::*;
    use crate::wire::cola::ColaB;
    use crate::wire::framer::{Event, Framer};

    #[test]
    fn back_to_back_telegrams_frame_without_resync() {
        let mut s = Mrs1104::new(Mount::default(), Framing::B, -5.0, 5.0, 1);
        let w = World {
            ground: super::super::world::Ground {
                slope_x: 0.0,
                ditch: None,
                road: Material::Asphalt,
                verge: Material::Grass,
                road_half_width: 3.0,
            },
            objects: vec![],
        };
        let mut bytes = s.telegram(&w, &Pose::default(), 0);
        bytes.extend(s.telegram(&w, &Pose::default(), 20_000));
        let mut storage = vec![0u8; 65536];
        let mut fr = Framer::<ColaB>::new(&mut storage);
        fr.push(&bytes);
        let mut frames = 0;
        while let Some(ev) = fr.next_event() {
            if let Event::Frame(_) = ev {
                frames += 1;
            }
        }
        assert_eq!(frames, 2);
        assert_eq!(fr.stats().garbage, 0, "{:?}", fr.stats());
        // The same bytes in pieces split anywhere around the second frame's start.
        let first = bytes.len() / 2;
        for cut in first - 3..first + 12 {
            let mut storage = vec![0u8; 65536];
            let mut fr = Framer::<ColaB>::new(&mut storage);
            let mut frames = 0;
            for part in [&bytes[..cut], &bytes[cut..]] {
                fr.push(part);
                while let Some(ev) = fr.next_event() {
                    if let Event::Frame(_) = ev {
                        frames += 1;
                    }
                }
            }
            assert_eq!(
                (frames, fr.stats().garbage),
                (2, 0),
                "cut {cut}: {:?}",
                fr.stats()
            );
        }
    }

    #[test]
    fn telegrams_read_through_spare_mut_frame_without_resync() {
        let mut s = Mrs1104::new(Mount::default(), Framing::B, -5.0, 5.0, 1);
        let w = World {
            ground: super::super::world::Ground {
                slope_x: 0.0,
                ditch: None,
                road: Material::Asphalt,
                verge: Material::Grass,
                road_half_width: 3.0,
            },
            objects: vec![],
        };
        let mut storage = vec![0u8; 65536];
        let mut fr = Framer::<ColaB>::new(&mut storage);
        let mut frames = 0;
        for k in 0..200 {
            let t = s.telegram(&w, &Pose::default(), 20_000 * k);
            let spare = fr.spare_mut();
            spare[..t.len()].copy_from_slice(&t);
            fr.commit(t.len());
            while let Some(ev) = fr.next_event() {
                if let Event::Frame(_) = ev {
                    frames += 1;
                }
            }
        }
        assert_eq!((frames, fr.stats().garbage), (200, 0), "{:?}", fr.stats());
    }
}
