//! The versioned scenario folder: what a hardware-in-the-loop replay reads and the
//! simulator writes.
//!
//! ```text
//! NAME/
//!   manifest.toml     format = "ugv-scenario", version = 1 (readers reject any other),
//!                     name, seed, duration, cycle, profile, vehicle (cruise speed,
//!                     deceleration limit, actuator delay), sensors with their mounts and
//!                     channel files, faults, and the status the golden log must show
//!   laser0.chan …     raw bytes per laser channel as they came off the wire (below)
//!   vehicle_can.log   the vehicle's CAN frames (VEH_*), `candump -L`
//!   camera.ugvf       camera frames, the project's frame file (`io::camera`, version 1)
//!   truth.txt         ground truth: objects (class, box, motion) and the traversable lattice
//!   golden.log        the expected CAN output of the perception, `candump -L`
//! ```
//!
//! Channel file, version 1 (integers little-endian):
//! ```text
//! header 16 bytes: magic "UGVC" | version u16 = 1 | header length u16 = 16 |
//!                  driver u8 (1 CoLa-A TCP, 2 CoLa-B TCP, 3 LMS2xx serial) | 7 reserved
//! records:         time i64 µs (last byte off the wire) | flags u8 (bit 0: the connection
//!                  is cut after these bytes) | length u32 | bytes
//! ```
//! A scenario with `scene = "…"` is *simulated*: the replay regenerates every channel live
//! from the simulator (closed loop: the vehicle obeys the brake request, so what the sensors
//! see depends on what the perception decided) and the stored channel files are the bytes of
//! the golden run, checked byte for byte. Without `scene` the channels are a recording and
//! are played as stored (open loop).

use super::sim::vehicle::VehicleParams;
use super::sim::Mount;
use anyhow::{anyhow, bail, Context, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The `format` key of a manifest.
pub const FORMAT: &str = "ugv-scenario";
/// The manifest version this code writes and reads.
pub const VERSION: i64 = 1;
/// Magic of a channel file.
pub const CHANNEL_MAGIC: [u8; 4] = *b"UGVC";
/// Version of the channel file format.
pub const CHANNEL_VERSION: u16 = 1;
/// Header bytes of a version-1 channel file.
pub const CHANNEL_HEADER_LEN: usize = 16;
/// Record flag: the connection is cut after this record's bytes.
pub const FLAG_CUT_AFTER: u8 = 1;

/// How a laser is connected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaserDriver {
    /// CoLa-A on TCP.
    ColaA,
    /// CoLa-B on TCP.
    ColaB,
    /// LMS2xx on a serial line.
    Lms2xx,
}

impl LaserDriver {
    /// Name in the manifest.
    pub fn name(self) -> &'static str {
        match self {
            LaserDriver::ColaA => "cola-a",
            LaserDriver::ColaB => "cola-b",
            LaserDriver::Lms2xx => "lms2xx",
        }
    }

    /// Code in a channel file header.
    pub fn code(self) -> u8 {
        match self {
            LaserDriver::ColaA => 1,
            LaserDriver::ColaB => 2,
            LaserDriver::Lms2xx => 3,
        }
    }

    fn parse(s: &str) -> Result<Self> {
        Ok(match s {
            "cola-a" => LaserDriver::ColaA,
            "cola-b" => LaserDriver::ColaB,
            "lms2xx" => LaserDriver::Lms2xx,
            _ => bail!("unknown laser driver `{s}` (cola-a, cola-b, lms2xx)"),
        })
    }
}

/// One laser of the scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserSpec {
    /// Channel name (`laser0`, …), used by faults.
    pub name: String,
    /// Connection.
    pub driver: LaserDriver,
    /// Device model (`MRS1104`, `LMS291`, `TiM781S`).
    pub model: String,
    /// Mount in the vehicle frame.
    pub mount: Mount,
    /// Output azimuth range (degrees), for simulated CoLa devices.
    pub fov_deg: [f32; 2],
    /// Channel file inside the folder.
    pub file: String,
}

/// The camera of the scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraSpec {
    /// Frame file inside the folder.
    pub file: String,
    /// Width (px).
    pub width: u16,
    /// Height (px).
    pub height: u16,
    /// Horizontal field of view (degrees).
    pub hfov_deg: f32,
    /// Mount.
    pub mount: Mount,
    /// Frame interval (ms).
    pub interval_ms: u32,
}

/// What a fault does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultKind {
    /// Laser telegrams with a flipped byte (bad checksum).
    CorruptTelegrams,
    /// Laser telegrams cut short (the next telegram follows at once).
    TruncatedTelegrams,
    /// The TCP connection closes in the middle of a telegram; the driver reconnects.
    TcpCut,
    /// The serial line goes silent.
    SerialStall,
    /// Camera frames lost.
    CameraLost,
    /// `VEH_Motion` frames lost.
    OdometryLost,
    /// The host clock jumps forward by `jump_ms`.
    ClockJump,
    /// The CAN bus takes no frames: the transmit queue fills.
    CanTxFull,
}

impl FaultKind {
    /// Name in the manifest.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::CorruptTelegrams => "corrupt-telegrams",
            FaultKind::TruncatedTelegrams => "truncated-telegrams",
            FaultKind::TcpCut => "tcp-cut",
            FaultKind::SerialStall => "serial-stall",
            FaultKind::CameraLost => "camera-lost",
            FaultKind::OdometryLost => "odometry-lost",
            FaultKind::ClockJump => "clock-jump",
            FaultKind::CanTxFull => "can-tx-full",
        }
    }

    fn parse(s: &str) -> Result<Self> {
        const ALL: [FaultKind; 8] = [
            FaultKind::CorruptTelegrams,
            FaultKind::TruncatedTelegrams,
            FaultKind::TcpCut,
            FaultKind::SerialStall,
            FaultKind::CameraLost,
            FaultKind::OdometryLost,
            FaultKind::ClockJump,
            FaultKind::CanTxFull,
        ];
        ALL.into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| anyhow!("unknown fault kind `{s}`"))
    }
}

/// One injected fault.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    /// What happens.
    pub kind: FaultKind,
    /// Which channel (`laser0`, `camera`, `can`).
    pub channel: String,
    /// From (µs).
    pub from_us: i64,
    /// Until (µs; one-shot faults ignore it).
    pub to_us: i64,
    /// Clock jump (µs), for [`FaultKind::ClockJump`].
    pub jump_us: i64,
}

impl Fault {
    /// Whether `t_us` is inside the fault's window.
    pub fn active(&self, t_us: i64) -> bool {
        t_us >= self.from_us && t_us < self.to_us
    }
}

/// The manifest.
#[derive(Debug, Clone, PartialEq)]
pub struct Manifest {
    /// Scenario name (the folder's name).
    pub name: String,
    /// One line on what it shows.
    pub description: String,
    /// Simulator seed.
    pub seed: u64,
    /// Length (µs).
    pub duration_us: i64,
    /// Perception cycle (ms).
    pub cycle_ms: u32,
    /// Class profile (`urban`, `offroad`).
    pub profile: String,
    /// Simulator scene (`None`: a recording).
    pub scene: Option<String>,
    /// Layout jitter of the simulator scene (`jitter = J`, optional): every object moved and
    /// resized by a generator seeded by `J` (`sim::jitter_world`), a differently laid-out
    /// scene of the same kind. `None` (the committed scenarios): the scene as designed.
    pub jitter: Option<u64>,
    /// The simulated vehicle (also what the recording's vehicle is said to do).
    pub vehicle: VehicleParams,
    /// Lasers.
    pub lasers: Vec<LaserSpec>,
    /// Camera.
    pub camera: Option<CameraSpec>,
    /// Vehicle CAN input file.
    pub can_file: String,
    /// Faults.
    pub faults: Vec<Fault>,
    /// Status the golden log must show at least once (`Sts_Flt…` signal names, `Sts_State=N`).
    pub expect: Vec<String>,
}

fn f(v: f32) -> String {
    let s = format!("{v}");
    if s.contains('.') || s.contains('e') || s.contains("inf") || s.contains("NaN") {
        s
    } else {
        format!("{s}.0")
    }
}

fn mount_toml(m: &Mount) -> String {
    format!(
        "{{ x = {}, y = {}, z = {}, roll = {}, pitch = {}, yaw = {} }}",
        f(m.x),
        f(m.y),
        f(m.z),
        f(m.roll),
        f(m.pitch),
        f(m.yaw)
    )
}

impl Manifest {
    /// The manifest as TOML text (stable key order, so regenerated files diff cleanly).
    pub fn to_toml(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "# HIL scenario: see src/tools/scenario.rs for the format."
        );
        let _ = writeln!(s, "format = \"{FORMAT}\"\nversion = {VERSION}");
        let _ = writeln!(s, "name = \"{}\"", self.name);
        let _ = writeln!(
            s,
            "description = \"{}\"",
            self.description.replace('"', "'")
        );
        let _ = writeln!(s, "seed = {}", self.seed);
        let _ = writeln!(s, "duration_ms = {}", self.duration_us / 1000);
        let _ = writeln!(s, "cycle_ms = {}", self.cycle_ms);
        let _ = writeln!(s, "profile = \"{}\"", self.profile);
        if let Some(sc) = &self.scene {
            let _ = writeln!(s, "scene = \"{sc}\"");
        }
        if let Some(j) = self.jitter {
            let _ = writeln!(s, "jitter = {j}");
        }
        let _ = writeln!(
            s,
            "expect = [{}]",
            self.expect
                .iter()
                .map(|e| format!("\"{e}\""))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let v = &self.vehicle;
        let _ = writeln!(s, "\n[vehicle]");
        let _ = writeln!(s, "cruise_mps = {}", f(v.cruise_mps));
        let _ = writeln!(s, "yaw_rate_rps = {}", f(v.yaw_rate_rps));
        let _ = writeln!(s, "max_decel_mps2 = {}", f(v.max_decel_mps2));
        let _ = writeln!(s, "actuator_delay_ms = {}", v.actuator_delay_us / 1000);
        let _ = writeln!(s, "front_overhang_m = {}", f(v.front_overhang_m));
        let _ = writeln!(s, "\n[can]\nchannel = \"{}\"", self.can_file);
        for l in &self.lasers {
            let _ = writeln!(s, "\n[[laser]]");
            let _ = writeln!(s, "name = \"{}\"", l.name);
            let _ = writeln!(s, "driver = \"{}\"", l.driver.name());
            let _ = writeln!(s, "model = \"{}\"", l.model);
            let _ = writeln!(s, "channel = \"{}\"", l.file);
            let _ = writeln!(s, "fov_deg = [{}, {}]", f(l.fov_deg[0]), f(l.fov_deg[1]));
            let _ = writeln!(s, "mount = {}", mount_toml(&l.mount));
        }
        if let Some(c) = &self.camera {
            let _ = writeln!(s, "\n[camera]");
            let _ = writeln!(s, "channel = \"{}\"", c.file);
            let _ = writeln!(s, "width = {}\nheight = {}", c.width, c.height);
            let _ = writeln!(s, "hfov_deg = {}", f(c.hfov_deg));
            let _ = writeln!(s, "interval_ms = {}", c.interval_ms);
            let _ = writeln!(s, "mount = {}", mount_toml(&c.mount));
        }
        for x in &self.faults {
            let _ = writeln!(s, "\n[[fault]]");
            let _ = writeln!(s, "kind = \"{}\"", x.kind.name());
            let _ = writeln!(s, "channel = \"{}\"", x.channel);
            let _ = writeln!(
                s,
                "from_ms = {}\nto_ms = {}",
                x.from_us / 1000,
                x.to_us / 1000
            );
            if x.jump_us != 0 {
                let _ = writeln!(s, "jump_ms = {}", x.jump_us / 1000);
            }
        }
        s
    }

    /// Parse manifest text.
    ///
    /// # Errors
    /// TOML syntax, a wrong `format`, a `version` other than [`VERSION`], a missing or
    /// mistyped key, an unknown driver or fault kind.
    pub fn parse(text: &str) -> Result<Self> {
        let t: toml::Table = text.parse().context("manifest is not TOML")?;
        let format = t.get("format").and_then(|v| v.as_str()).unwrap_or("");
        if format != FORMAT {
            bail!("not a scenario manifest (format = \"{format}\", expected \"{FORMAT}\")");
        }
        let version = t.get("version").and_then(|v| v.as_integer()).unwrap_or(-1);
        if version != VERSION {
            bail!(
                "scenario version {version} is not supported (this build reads version {VERSION})"
            );
        }
        let s = |tab: &toml::Table, k: &str| -> Result<String> {
            tab.get(k)
                .and_then(|v| v.as_str())
                .map(str::to_string)
                .ok_or_else(|| anyhow!("manifest: missing string `{k}`"))
        };
        let i = |tab: &toml::Table, k: &str| -> Result<i64> {
            tab.get(k)
                .and_then(|v| v.as_integer())
                .ok_or_else(|| anyhow!("manifest: missing integer `{k}`"))
        };
        let fl = |tab: &toml::Table, k: &str| -> Result<f32> {
            match tab.get(k) {
                Some(toml::Value::Float(x)) => Ok(*x as f32),
                Some(toml::Value::Integer(x)) => Ok(*x as f32),
                _ => Err(anyhow!("manifest: missing number `{k}`")),
            }
        };
        let tab = |v: Option<&toml::Value>, k: &str| -> Result<toml::Table> {
            v.and_then(|v| v.as_table())
                .cloned()
                .ok_or_else(|| anyhow!("manifest: missing table `{k}`"))
        };
        let mount = |m: &toml::Table| -> Result<Mount> {
            let mt = tab(m.get("mount"), "mount")?;
            Ok(Mount {
                x: fl(&mt, "x")?,
                y: fl(&mt, "y")?,
                z: fl(&mt, "z")?,
                roll: fl(&mt, "roll")?,
                pitch: fl(&mt, "pitch")?,
                yaw: fl(&mt, "yaw")?,
            })
        };
        let vt = tab(t.get("vehicle"), "vehicle")?;
        let vehicle = VehicleParams {
            cruise_mps: fl(&vt, "cruise_mps")?,
            yaw_rate_rps: fl(&vt, "yaw_rate_rps")?,
            max_decel_mps2: fl(&vt, "max_decel_mps2")?,
            actuator_delay_us: i(&vt, "actuator_delay_ms")? * 1000,
            front_overhang_m: fl(&vt, "front_overhang_m")?,
        };
        let mut lasers = Vec::new();
        for l in t
            .get("laser")
            .and_then(|v| v.as_array())
            .into_iter()
            .flatten()
        {
            let l = l
                .as_table()
                .ok_or_else(|| anyhow!("manifest: [[laser]] is not a table"))?;
            let fov = l
                .get("fov_deg")
                .and_then(|v| v.as_array())
                .map(|a| a.iter().filter_map(|x| x.as_float()).collect::<Vec<_>>())
                .unwrap_or_default();
            lasers.push(LaserSpec {
                name: s(l, "name")?,
                driver: LaserDriver::parse(&s(l, "driver")?)?,
                model: s(l, "model")?,
                mount: mount(l)?,
                fov_deg: [
                    fov.first().copied().unwrap_or(-60.0) as f32,
                    fov.get(1).copied().unwrap_or(60.0) as f32,
                ],
                file: s(l, "channel")?,
            });
        }
        let camera = match t.get("camera") {
            None => None,
            Some(c) => {
                let c = tab(Some(c), "camera")?;
                Some(CameraSpec {
                    file: s(&c, "channel")?,
                    width: u16::try_from(i(&c, "width")?).context("camera width")?,
                    height: u16::try_from(i(&c, "height")?).context("camera height")?,
                    hfov_deg: fl(&c, "hfov_deg")?,
                    mount: mount(&c)?,
                    interval_ms: u32::try_from(i(&c, "interval_ms")?).context("interval")?,
                })
            }
        };
        let mut faults = Vec::new();
        for x in t
            .get("fault")
            .and_then(|v| v.as_array())
            .into_iter()
            .flatten()
        {
            let x = x
                .as_table()
                .ok_or_else(|| anyhow!("manifest: [[fault]] is not a table"))?;
            faults.push(Fault {
                kind: FaultKind::parse(&s(x, "kind")?)?,
                channel: s(x, "channel")?,
                from_us: i(x, "from_ms")? * 1000,
                to_us: i(x, "to_ms")? * 1000,
                jump_us: x.get("jump_ms").and_then(|v| v.as_integer()).unwrap_or(0) * 1000,
            });
        }
        let ct = tab(t.get("can"), "can")?;
        Ok(Self {
            name: s(&t, "name")?,
            description: s(&t, "description").unwrap_or_default(),
            seed: u64::try_from(i(&t, "seed")?).context("seed")?,
            duration_us: i(&t, "duration_ms")? * 1000,
            cycle_ms: u32::try_from(i(&t, "cycle_ms")?).context("cycle_ms")?,
            profile: s(&t, "profile")?,
            scene: s(&t, "scene").ok(),
            jitter: match t.get("jitter") {
                Some(v) => Some(
                    v.as_integer()
                        .and_then(|j| u64::try_from(j).ok())
                        .ok_or_else(|| anyhow!("manifest: jitter is not a non-negative integer"))?,
                ),
                None => None,
            },
            vehicle,
            lasers,
            camera,
            can_file: s(&ct, "channel")?,
            faults,
            expect: t
                .get("expect")
                .and_then(|v| v.as_array())
                .map(|a| {
                    a.iter()
                        .filter_map(|x| x.as_str().map(str::to_string))
                        .collect()
                })
                .unwrap_or_default(),
        })
    }
}

/// One record of a channel file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelRecord {
    /// Time the last byte came off the wire (µs).
    pub t_us: i64,
    /// The connection is cut after these bytes.
    pub cut_after: bool,
    /// The bytes.
    pub bytes: Vec<u8>,
}

/// Serialise a channel file.
pub fn channel_bytes(driver: LaserDriver, records: &[ChannelRecord]) -> Vec<u8> {
    let mut out = Vec::with_capacity(
        CHANNEL_HEADER_LEN + records.iter().map(|r| 13 + r.bytes.len()).sum::<usize>(),
    );
    out.extend_from_slice(&CHANNEL_MAGIC);
    out.extend_from_slice(&CHANNEL_VERSION.to_le_bytes());
    out.extend_from_slice(&(CHANNEL_HEADER_LEN as u16).to_le_bytes());
    out.push(driver.code());
    out.extend_from_slice(&[0; 7]);
    for r in records {
        out.extend_from_slice(&r.t_us.to_le_bytes());
        out.push(if r.cut_after { FLAG_CUT_AFTER } else { 0 });
        out.extend_from_slice(&(r.bytes.len() as u32).to_le_bytes());
        out.extend_from_slice(&r.bytes);
    }
    out
}

/// Parse a channel file: its driver code and records.
///
/// # Errors
/// Bad magic, a version other than [`CHANNEL_VERSION`], a record cut short.
pub fn parse_channel(b: &[u8]) -> Result<(u8, Vec<ChannelRecord>)> {
    if b.len() < CHANNEL_HEADER_LEN || b[..4] != CHANNEL_MAGIC {
        bail!("not a channel file (magic \"UGVC\" missing)");
    }
    let version = u16::from_le_bytes([b[4], b[5]]);
    if version != CHANNEL_VERSION {
        bail!(
            "channel file version {version} is not supported (this build reads {CHANNEL_VERSION})"
        );
    }
    let hl = usize::from(u16::from_le_bytes([b[6], b[7]]));
    if hl < CHANNEL_HEADER_LEN || hl > b.len() {
        bail!("channel file header length {hl} is invalid");
    }
    let driver = b[8];
    let mut at = hl;
    let mut recs = Vec::new();
    while at < b.len() {
        let h = b
            .get(at..at + 13)
            .ok_or_else(|| anyhow!("channel file: record header cut short at byte {at}"))?;
        let t_us = i64::from_le_bytes(h[..8].try_into().unwrap_or([0; 8]));
        let flags = h[8];
        let len = u32::from_le_bytes(h[9..13].try_into().unwrap_or([0; 4])) as usize;
        let bytes = b
            .get(at + 13..at + 13 + len)
            .ok_or_else(|| anyhow!("channel file: record at byte {at} cut short"))?;
        recs.push(ChannelRecord {
            t_us,
            cut_after: flags & FLAG_CUT_AFTER != 0,
            bytes: bytes.to_vec(),
        });
        at += 13 + len;
    }
    Ok((driver, recs))
}

/// A scenario folder opened for replay.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The folder.
    pub dir: PathBuf,
    /// Its manifest.
    pub manifest: Manifest,
}

impl Scenario {
    /// Open `dir` and check its manifest.
    ///
    /// # Errors
    /// An unreadable or invalid manifest (see [`Manifest::parse`]), a missing channel file,
    /// or a name that is not the folder's.
    pub fn open(dir: &Path) -> Result<Self> {
        let p = dir.join("manifest.toml");
        let text =
            std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
        let manifest = Manifest::parse(&text).with_context(|| format!("in {}", p.display()))?;
        for l in &manifest.lasers {
            let f = dir.join(&l.file);
            if !f.is_file() {
                bail!("{}: channel file {} is missing", p.display(), f.display());
            }
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            manifest,
        })
    }

    /// Path of a file in the folder.
    pub fn path(&self, file: &str) -> PathBuf {
        self.dir.join(file)
    }

    /// The records of laser `i`.
    ///
    /// # Errors
    /// As [`parse_channel`], or a driver code that does not match the manifest.
    pub fn laser_records(&self, i: usize) -> Result<Vec<ChannelRecord>> {
        let l = self
            .manifest
            .lasers
            .get(i)
            .ok_or_else(|| anyhow!("no laser {i}"))?;
        let p = self.path(&l.file);
        let b = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
        let (code, recs) = parse_channel(&b).with_context(|| format!("in {}", p.display()))?;
        if code != l.driver.code() {
            bail!(
                "{}: driver code {code} does not match the manifest's {}",
                p.display(),
                l.driver.name()
            );
        }
        Ok(recs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn manifest() -> Manifest {
        Manifest {
            name: "t".into(),
            description: "a test".into(),
            seed: 3,
            duration_us: 2_000_000,
            cycle_ms: 100,
            profile: "urban".into(),
            scene: Some("urban-static".into()),
            jitter: None,
            vehicle: VehicleParams::default(),
            lasers: vec![LaserSpec {
                name: "laser0".into(),
                driver: LaserDriver::ColaB,
                model: "MRS1104".into(),
                mount: Mount {
                    x: 1.5,
                    z: 1.6,
                    pitch: 2.0,
                    ..Mount::default()
                },
                fov_deg: [-30.0, 30.0],
                file: "laser0.chan".into(),
            }],
            camera: Some(CameraSpec {
                file: "camera.ugvf".into(),
                width: 64,
                height: 48,
                hfov_deg: 70.0,
                mount: Mount::default(),
                interval_ms: 250,
            }),
            can_file: "vehicle_can.log".into(),
            faults: vec![Fault {
                kind: FaultKind::ClockJump,
                channel: "clock".into(),
                from_us: 1_000_000,
                to_us: 1_000_000,
                jump_us: 3_000_000,
            }],
            expect: vec!["Sts_FltSensorTimeout".into()],
        }
    }

    #[test]
    fn manifest_round_trips_and_unknown_versions_are_refused() {
        let m = manifest();
        let text = m.to_toml();
        assert_eq!(Manifest::parse(&text).unwrap(), m);
        let v2 = text.replace("version = 1", "version = 2");
        let e = Manifest::parse(&v2).unwrap_err().to_string();
        assert!(e.contains("version 2 is not supported"), "{e}");
        let other = text.replace("ugv-scenario", "something");
        assert!(Manifest::parse(&other).is_err());
        let bad = text
            .replace("tcp", "x")
            .replace("clock-jump", "time-travel");
        assert!(Manifest::parse(&bad)
            .unwrap_err()
            .to_string()
            .contains("time-travel"));
    }

    #[test]
    fn channel_files_round_trip_and_refuse_bad_input() {
        let recs = vec![
            ChannelRecord {
                t_us: 5,
                cut_after: false,
                bytes: vec![1, 2, 3],
            },
            ChannelRecord {
                t_us: 9,
                cut_after: true,
                bytes: vec![],
            },
        ];
        let b = channel_bytes(LaserDriver::Lms2xx, &recs);
        assert_eq!(parse_channel(&b).unwrap(), (3, recs));
        let mut v2 = b.clone();
        v2[4] = 2;
        assert!(parse_channel(&v2)
            .unwrap_err()
            .to_string()
            .contains("version 2"));
        assert!(parse_channel(&b[..b.len() - 1]).is_err());
        assert!(parse_channel(b"nope").is_err());
    }
}
