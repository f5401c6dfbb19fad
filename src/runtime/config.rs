//! The configuration of `ugv-perception run --config FILE.toml` (a contract: keys are
//! stable; README lists every one, `config/example.toml` is a commented example).
//!
//! Unknown tables or keys are errors that name the key, so a typo never silently falls
//! back to a default.

use std::net::SocketAddr;
use std::path::Path;

use crate::decide::corridor::BrakeParams;
use crate::decide::track::CLASS_ALPHA;
use crate::nn::Profile;
use crate::perception::accumulate::Mount;
use crate::perception::ground::memory::GroundMemoryParams;
use crate::time::Duration;

/// Which driver reads a laser.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaserDriver {
    /// CoLa-A over TCP (LMS1xx / LMS5xx / TiM / MRS, usually port 2111).
    ColaA,
    /// CoLa-B over TCP (usually port 2112).
    ColaB,
    /// LMS2xx over a serial port.
    Lms2xx,
}

/// One `[[laser]]`.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserConfig {
    /// Driver.
    pub driver: LaserDriver,
    /// TCP address (`cola-a`, `cola-b`).
    pub address: Option<SocketAddr>,
    /// Serial device (`lms2xx`).
    pub device: Option<String>,
    /// Serial rate to stream at (`lms2xx`; 9600, 19200, 38400 or 500000).
    pub baud: u32,
    /// Pose of the scanner in the vehicle frame.
    pub mount: Mount,
    /// How long its points stay in the cloud (ms; default `task.history_ms`).
    pub history_ms: Option<u32>,
    /// The longest time between two of its scans (ms): given, or the driver's
    /// ([`LaserConfig::default_scan_period_ms`]).
    pub scan_period_ms: u32,
}

impl LaserConfig {
    /// The longest scan period a device on `driver` at `baud` has (ms), rounded up: CoLa
    /// (TCP) 67 ms, the slowest scanner the CoLa drivers serve (TiM 15 Hz; LMS1xx / LMS5xx
    /// run at 25 Hz or more, MRS1104 sends 50 layer telegrams a second); LMS2xx its 75 Hz
    /// scan or, when slower, the time the longest scan telegram
    /// ([`crate::wire::lms2xx::MAX_FRAME_LEN`] bytes, 10 bits a byte) takes on the line.
    pub fn default_scan_period_ms(driver: LaserDriver, baud: u32) -> u32 {
        match driver {
            LaserDriver::ColaA | LaserDriver::ColaB => 67,
            LaserDriver::Lms2xx => {
                let bits = crate::wire::lms2xx::MAX_FRAME_LEN as u64 * 10 * 1000;
                let line_ms = bits.div_ceil(u64::from(baud.max(1)));
                (line_ms as u32).max(14)
            }
        }
    }
}

/// Where camera frames come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CameraSource {
    /// A V4L2 device (YUYV).
    Device(String),
    /// A frame file (`io::camera` format).
    File(String),
}

/// The optional `[camera]`.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraConfig {
    /// Device or file.
    pub source: CameraSource,
    /// Image width asked of a device (a file's header gives its own).
    pub width: u16,
    /// Image height asked of a device.
    pub height: u16,
    /// Frame rate asked of a device (0: the camera's own).
    pub fps: u32,
    /// Focal lengths and principal point `[fx, fy, cx, cy]` in pixels; `None`: a pinhole of
    /// `hfov_deg` centred on the image.
    pub intrinsics: Option<[f64; 4]>,
    /// Horizontal field of view (degrees) when no intrinsics are given.
    pub hfov_deg: f64,
    /// Pose of the camera in the vehicle frame (looking along the mount's +x).
    pub mount: Mount,
    /// A frame older than this is not used (ms).
    pub max_age_ms: u32,
    /// Replay a frame file from its start again at its end.
    pub looping: bool,
}

/// CAN backend kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CanBackendKind {
    /// Linux SocketCAN interface.
    SocketCan,
    /// slcan adapter on a serial port.
    Slcan,
    /// `candump -L` log file (send only).
    Candump,
}

/// `[can]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CanConfig {
    /// Backend.
    pub backend: CanBackendKind,
    /// Interface name, serial device or log file.
    pub channel: String,
    /// CAN bit rate (slcan: set on the adapter).
    pub bitrate: u32,
    /// Serial rate of an slcan adapter's tty.
    pub tty_baud: u32,
}

/// When a cycle runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trigger {
    /// Every `cycle_ms`.
    Tick,
    /// As soon as a new scan arrives, and at the latest `cycle_ms` after the last cycle.
    Scan,
}

/// `[task]`.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskConfig {
    /// Cycle period (ms).
    pub cycle_ms: u32,
    /// SCHED_FIFO, mlockall, pinning, pre-faulted stack.
    pub realtime: bool,
    /// SCHED_FIFO priority.
    pub priority: i32,
    /// CPU the real-time thread is pinned to.
    pub cpu: Option<usize>,
    /// Class profile.
    pub profile: Profile,
    /// Cycle trigger.
    pub trigger: Trigger,
    /// With `trigger = "scan"`: the longest a cycle waits for another laser's scan that is
    /// due within half a cycle (µs; 0: never waits). See `runtime::coalesce`.
    pub coalesce_us: u32,
    /// How long scans stay in the accumulated cloud (ms).
    pub history_ms: u32,
    /// A laser whose newest scan with valid points was received this long ago is timed out
    /// (ms; default [`default_sensor_timeout_ms`]).
    pub sensor_timeout_ms: u32,
    /// Stop by itself after this many seconds (0: run until SIGINT / SIGTERM).
    pub duration_s: f64,
    /// Level of the deferred log (`error`, `warn`, `info`, `debug`, `off`).
    pub log_level: log::LevelFilter,
}

/// `[vehicle]`: the vehicle's own geometry, for the driving corridor and the brake.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleConfig {
    /// Front bumper ahead of the vehicle frame's origin (m, 0..=20). `None`: not given; the
    /// corridor keeps its default (1.0 m) and the task warns at start, since the brake's
    /// distances are measured from it.
    pub front_bumper_x_m: Option<f32>,
    /// Vehicle width (m, 0.3..=6); `None`: the corridor's default (2.0 m).
    pub width_m: Option<f32>,
}

/// `[track]`: the tracker's parameters a vehicle engineer sets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackConfig {
    /// Weight of a cycle's class evidence in the track's smoothed class (0 < α ≤ 1; 1: the
    /// bus carries each cycle's class as it came). Default [`CLASS_ALPHA`].
    pub class_alpha: f32,
}

/// `[ground]`: the ground memory (`perception::ground::memory`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundMemoryConfig {
    /// Remember the ground seen in earlier cycles (default true).
    pub memory: bool,
    /// Forget a remembered patch after this much travel (m, 1..=200; default 20).
    pub memory_travel_m: f32,
    /// Forget a remembered patch after this long (s, 0.1..=600; default 30).
    pub memory_age_s: f32,
}

impl GroundMemoryConfig {
    /// The memory's parameters, `None` when it is switched off.
    pub fn params(&self) -> Option<GroundMemoryParams> {
        self.memory.then(|| GroundMemoryParams {
            max_travel_m: self.memory_travel_m,
            max_age: Duration::from_millis((self.memory_age_s * 1000.0).round() as i64),
            ..GroundMemoryParams::default()
        })
    }
}

/// The whole file.
#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// Lasers, in order (index = sensor number).
    pub lasers: Vec<LaserConfig>,
    /// Camera.
    pub camera: Option<CameraConfig>,
    /// CAN.
    pub can: CanConfig,
    /// Task.
    pub task: TaskConfig,
    /// Vehicle geometry.
    pub vehicle: VehicleConfig,
    /// Brake thresholds (`[brake]`; the defaults of [`BrakeParams`] where a key is absent).
    pub brake: BrakeParams,
    /// Tracker (`[track]`).
    pub track: TrackConfig,
    /// Ground memory (`[ground]`).
    pub ground: GroundMemoryConfig,
}

/// A configuration error: which key, and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    /// Dotted key path (`laser[0].driver`), or empty for the whole file.
    pub key: String,
    /// What is wrong.
    pub problem: String,
}

impl core::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.key.is_empty() {
            write!(f, "{}", self.problem)
        } else {
            write!(f, "`{}`: {}", self.key, self.problem)
        }
    }
}

impl core::error::Error for ConfigError {}

fn err(key: &str, problem: impl Into<String>) -> ConfigError {
    ConfigError {
        key: key.to_string(),
        problem: problem.into(),
    }
}

type Table = toml::Table;

/// The keys of a `[[laser]]` (README's key table lists each).
pub const LASER_KEYS: &[&str] = &[
    "driver",
    "address",
    "device",
    "baud",
    "mount",
    "history_ms",
    "scan_period_ms",
];
/// The keys of `[camera]`.
pub const CAMERA_KEYS: &[&str] = &[
    "device",
    "file",
    "width",
    "height",
    "fps",
    "fx",
    "fy",
    "cx",
    "cy",
    "hfov_deg",
    "mount",
    "max_age_ms",
    "loop",
];
/// The keys of `[can]`.
pub const CAN_KEYS: &[&str] = &["backend", "channel", "bitrate", "tty_baud"];
/// The keys of `[brake]`.
pub const BRAKE_KEYS: &[&str] = &[
    "brake_ttc_s",
    "emergency_ttc_s",
    "min_gap_m",
    "stop_gap_m",
    "max_decel_mps2",
    "emergency_shortfall_mps2",
    "pl_min",
];
/// The keys of `[track]`.
pub const TRACK_KEYS: &[&str] = &["class_alpha"];
/// The keys of `[ground]`.
pub const GROUND_KEYS: &[&str] = &["memory", "memory_travel_m", "memory_age_s"];
/// The keys of `[task]`.
pub const TASK_KEYS: &[&str] = &[
    "cycle_ms",
    "realtime",
    "priority",
    "cpu",
    "profile",
    "trigger",
    "coalesce_us",
    "history_ms",
    "sensor_timeout_ms",
    "duration_s",
    "log_level",
];

fn check_keys(t: &Table, path: &str, allowed: &[&str]) -> Result<(), ConfigError> {
    for k in t.keys() {
        if !allowed.contains(&k.as_str()) {
            return Err(err(
                &join(path, k),
                format!("unknown key (allowed: {})", allowed.join(", ")),
            ));
        }
    }
    Ok(())
}

fn join(path: &str, k: &str) -> String {
    if path.is_empty() {
        k.to_string()
    } else {
        format!("{path}.{k}")
    }
}

fn get_str<'t>(t: &'t Table, path: &str, k: &str) -> Result<Option<&'t str>, ConfigError> {
    match t.get(k) {
        None => Ok(None),
        Some(v) => v
            .as_str()
            .map(Some)
            .ok_or_else(|| err(&join(path, k), "must be a string")),
    }
}

fn get_f64(t: &Table, path: &str, k: &str) -> Result<Option<f64>, ConfigError> {
    match t.get(k) {
        None => Ok(None),
        Some(v) => {
            let x = v
                .as_float()
                .or_else(|| v.as_integer().map(|i| i as f64))
                .ok_or_else(|| err(&join(path, k), "must be a number"))?;
            if x.is_finite() {
                Ok(Some(x))
            } else {
                Err(err(&join(path, k), "must be finite"))
            }
        }
    }
}

fn get_u32(t: &Table, path: &str, k: &str) -> Result<Option<u32>, ConfigError> {
    match t.get(k) {
        None => Ok(None),
        Some(v) => v
            .as_integer()
            .and_then(|i| u32::try_from(i).ok())
            .map(Some)
            .ok_or_else(|| err(&join(path, k), "must be a non-negative integer")),
    }
}

fn get_bool(t: &Table, path: &str, k: &str) -> Result<Option<bool>, ConfigError> {
    match t.get(k) {
        None => Ok(None),
        Some(v) => v
            .as_bool()
            .map(Some)
            .ok_or_else(|| err(&join(path, k), "must be true or false")),
    }
}

fn sub<'t>(t: &'t Table, path: &str, k: &str) -> Result<Option<&'t Table>, ConfigError> {
    match t.get(k) {
        None => Ok(None),
        Some(v) => v
            .as_table()
            .map(Some)
            .ok_or_else(|| err(&join(path, k), "must be a table")),
    }
}

impl RunConfig {
    /// Reads and checks `path`.
    ///
    /// # Errors
    /// The file cannot be read, is not TOML, or a key is unknown, missing or out of range.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| err("", format!("cannot read {}: {e}", path.display())))?;
        Self::parse(&text)
    }

    /// Parses a configuration text.
    ///
    /// # Errors
    /// As [`RunConfig::load`].
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        let root: Table = text
            .parse()
            .map_err(|e: toml::de::Error| err("", format!("not valid TOML: {e}")))?;
        check_keys(
            &root,
            "",
            &[
                "laser", "camera", "can", "task", "vehicle", "brake", "track", "ground",
            ],
        )?;
        let lasers = match root.get("laser") {
            None => return Err(err("laser", "at least one [[laser]] is required")),
            Some(v) => v
                .as_array()
                .ok_or_else(|| err("laser", "must be an array of tables: [[laser]]"))?,
        };
        if lasers.is_empty() {
            return Err(err("laser", "at least one [[laser]] is required"));
        }
        if lasers.len() > 8 {
            return Err(err("laser", "at most 8 lasers"));
        }
        let mut out_lasers = Vec::new();
        for (i, l) in lasers.iter().enumerate() {
            let path = format!("laser[{i}]");
            let t = l.as_table().ok_or_else(|| err(&path, "must be a table"))?;
            out_lasers.push(parse_laser(t, &path)?);
        }
        let slowest_scan_ms = out_lasers
            .iter()
            .map(|l| l.scan_period_ms)
            .max()
            .unwrap_or(0);
        let camera = match sub(&root, "", "camera")? {
            None => None,
            Some(t) => Some(parse_camera(t)?),
        };
        let can_t = sub(&root, "", "can")?.ok_or_else(|| err("can", "[can] is required"))?;
        check_keys(can_t, "can", CAN_KEYS)?;
        let backend = match get_str(can_t, "can", "backend")? {
            Some("socketcan") => CanBackendKind::SocketCan,
            Some("slcan") => CanBackendKind::Slcan,
            Some("candump") => CanBackendKind::Candump,
            Some(o) => {
                return Err(err(
                    "can.backend",
                    format!("`{o}` is not one of socketcan, slcan, candump"),
                ))
            }
            None => return Err(err("can.backend", "required")),
        };
        let channel = get_str(can_t, "can", "channel")?
            .ok_or_else(|| err("can.channel", "required"))?
            .to_string();
        let bitrate = get_u32(can_t, "can", "bitrate")?.unwrap_or(500_000);
        if crate::io::can::slcan::bitrate_code(bitrate).is_none() {
            return Err(err(
                "can.bitrate",
                "must be a standard rate (10k, 20k, 50k, 100k, 125k, 250k, 500k, 800k, 1M)",
            ));
        }
        let tty_baud = get_u32(can_t, "can", "tty_baud")?.unwrap_or(115_200);
        let task = parse_task(sub(&root, "", "task")?, slowest_scan_ms)?;
        let vehicle = parse_vehicle(sub(&root, "", "vehicle")?)?;
        let brake = parse_brake(sub(&root, "", "brake")?)?;
        let track = parse_track(sub(&root, "", "track")?)?;
        let ground = parse_ground(sub(&root, "", "ground")?)?;
        Ok(Self {
            lasers: out_lasers,
            camera,
            can: CanConfig {
                backend,
                channel,
                bitrate,
                tty_baud,
            },
            task,
            vehicle,
            brake,
            track,
            ground,
        })
    }
}

/// A number of `[path] k` within `lo..=hi`, `None` when absent.
fn get_ranged(
    t: &Table,
    path: &str,
    k: &str,
    lo: f64,
    hi: f64,
) -> Result<Option<f32>, ConfigError> {
    match get_f64(t, path, k)? {
        Some(v) if !(lo..=hi).contains(&v) => {
            Err(err(&format!("{path}.{k}"), format!("must be {lo}..={hi}")))
        }
        v => Ok(v.map(|v| v as f32)),
    }
}

fn parse_brake(t: Option<&Table>) -> Result<BrakeParams, ConfigError> {
    let mut b = BrakeParams::default();
    let Some(t) = t else {
        return Ok(b);
    };
    check_keys(t, "brake", BRAKE_KEYS)?;
    let set = |k: &str, lo: f64, hi: f64, v: &mut f32| -> Result<(), ConfigError> {
        if let Some(x) = get_ranged(t, "brake", k, lo, hi)? {
            *v = x;
        }
        Ok(())
    };
    set("brake_ttc_s", 0.1, 20.0, &mut b.brake_ttc_s)?;
    set("emergency_ttc_s", 0.1, 20.0, &mut b.emergency_ttc_s)?;
    set("min_gap_m", 0.0, 50.0, &mut b.min_gap_m)?;
    set("stop_gap_m", 0.0, 20.0, &mut b.stop_gap_m)?;
    set("max_decel_mps2", 0.5, 15.0, &mut b.max_decel_mps2)?;
    set("pl_min", 0.0, 1.0, &mut b.pl_min)?;
    // Negative: the time to collision alone raises the emergency (the rule before session 9).
    if let Some(x) = get_ranged(t, "brake", "emergency_shortfall_mps2", -1.0, 15.0)? {
        b.emergency_shortfall_mps2 = (x >= 0.0).then_some(x);
    }
    if b.emergency_ttc_s > b.brake_ttc_s {
        return Err(err(
            "brake.emergency_ttc_s",
            format!("must not exceed brake_ttc_s ({})", b.brake_ttc_s),
        ));
    }
    Ok(b)
}

fn parse_track(t: Option<&Table>) -> Result<TrackConfig, ConfigError> {
    let mut c = TrackConfig {
        class_alpha: CLASS_ALPHA,
    };
    if let Some(t) = t {
        check_keys(t, "track", TRACK_KEYS)?;
        if let Some(a) = get_ranged(t, "track", "class_alpha", 0.01, 1.0)? {
            c.class_alpha = a;
        }
    }
    Ok(c)
}

fn parse_ground(t: Option<&Table>) -> Result<GroundMemoryConfig, ConfigError> {
    let d = GroundMemoryParams::default();
    let mut c = GroundMemoryConfig {
        memory: true,
        memory_travel_m: d.max_travel_m,
        memory_age_s: d.max_age.as_secs_f32(),
    };
    if let Some(t) = t {
        check_keys(t, "ground", GROUND_KEYS)?;
        if let Some(m) = get_bool(t, "ground", "memory")? {
            c.memory = m;
        }
        if let Some(x) = get_ranged(t, "ground", "memory_travel_m", 1.0, 200.0)? {
            c.memory_travel_m = x;
        }
        if let Some(x) = get_ranged(t, "ground", "memory_age_s", 0.1, 600.0)? {
            c.memory_age_s = x;
        }
    }
    Ok(c)
}

fn parse_vehicle(t: Option<&Table>) -> Result<VehicleConfig, ConfigError> {
    let Some(t) = t else {
        return Ok(VehicleConfig {
            front_bumper_x_m: None,
            width_m: None,
        });
    };
    check_keys(t, "vehicle", &["front_bumper_x_m", "width_m"])?;
    Ok(VehicleConfig {
        front_bumper_x_m: get_ranged(t, "vehicle", "front_bumper_x_m", 0.0, 20.0)?,
        width_m: get_ranged(t, "vehicle", "width_m", 0.3, 6.0)?,
    })
}

fn parse_mount(t: &Table, path: &str) -> Result<Mount, ConfigError> {
    Ok(match sub(t, path, "mount")? {
        None => Mount::default(),
        Some(m) => {
            let mp = join(path, "mount");
            check_keys(m, &mp, &["x", "y", "z", "roll", "pitch", "yaw"])?;
            let g = |k: &str| -> Result<f32, ConfigError> {
                Ok(get_f64(m, &mp, k)?.unwrap_or(0.0) as f32)
            };
            Mount {
                x_m: g("x")?,
                y_m: g("y")?,
                z_m: g("z")?,
                roll_deg: g("roll")?,
                pitch_deg: g("pitch")?,
                yaw_deg: g("yaw")?,
            }
        }
    })
}

fn parse_camera(t: &Table) -> Result<CameraConfig, ConfigError> {
    let p = "camera";
    check_keys(t, p, CAMERA_KEYS)?;
    let source = match (get_str(t, p, "device")?, get_str(t, p, "file")?) {
        (Some(d), None) => CameraSource::Device(d.to_string()),
        (None, Some(f)) => CameraSource::File(f.to_string()),
        _ => return Err(err("camera", "give exactly one of `device` and `file`")),
    };
    let dim = |k: &str, default: u32, max: usize| -> Result<u16, ConfigError> {
        let v = get_u32(t, p, k)?.unwrap_or(default);
        if v == 0 || v as usize > max {
            return Err(err(
                &join(p, k),
                format!("must be 1..={max} (memory.toml [camera] max_{k})"),
            ));
        }
        Ok(v as u16)
    };
    let width = dim("width", 640, crate::config::budget::CAMERA_MAX_WIDTH)?;
    let height = dim("height", 480, crate::config::budget::CAMERA_MAX_HEIGHT)?;
    let k = ["fx", "fy", "cx", "cy"].map(|k| get_f64(t, p, k));
    let mut vals = [0.0f64; 4];
    let mut given = 0;
    for (v, r) in vals.iter_mut().zip(k) {
        if let Some(x) = r? {
            *v = x;
            given += 1;
        }
    }
    let intrinsics = match given {
        0 => None,
        4 if vals[0] > 0.0 && vals[1] > 0.0 => Some(vals),
        4 => return Err(err("camera.fx", "focal lengths must be > 0")),
        _ => return Err(err("camera.fx", "give all of fx, fy, cx, cy or none")),
    };
    let hfov_deg = get_f64(t, p, "hfov_deg")?.unwrap_or(70.0);
    if !(1.0..=170.0).contains(&hfov_deg) {
        return Err(err("camera.hfov_deg", "must be 1..=170"));
    }
    Ok(CameraConfig {
        source,
        width,
        height,
        fps: get_u32(t, p, "fps")?.unwrap_or(30),
        intrinsics,
        hfov_deg,
        mount: parse_mount(t, p)?,
        max_age_ms: get_u32(t, p, "max_age_ms")?.unwrap_or(500),
        looping: get_bool(t, p, "loop")?.unwrap_or(false),
    })
}

impl CameraConfig {
    /// The pinhole intrinsics `[fx, fy, cx, cy]` for a `width × height` image: the configured
    /// ones, or `hfov_deg` centred on the image (pixel centres at `i + 0.5`).
    pub fn intrinsics_for(&self, width: u16, height: u16) -> [f64; 4] {
        self.intrinsics.unwrap_or_else(|| {
            let (w, h) = (f64::from(width), f64::from(height));
            let f = (w / 2.0) / (self.hfov_deg.to_radians() / 2.0).tan();
            [f, f, w / 2.0 - 0.5, h / 2.0 - 0.5]
        })
    }
}

fn parse_laser(t: &Table, path: &str) -> Result<LaserConfig, ConfigError> {
    check_keys(t, path, LASER_KEYS)?;
    let driver = match get_str(t, path, "driver")? {
        Some("cola-a") => LaserDriver::ColaA,
        Some("cola-b") => LaserDriver::ColaB,
        Some("lms2xx") => LaserDriver::Lms2xx,
        Some(o) => {
            return Err(err(
                &join(path, "driver"),
                format!("`{o}` is not one of cola-a, cola-b, lms2xx"),
            ))
        }
        None => return Err(err(&join(path, "driver"), "required")),
    };
    let address = match get_str(t, path, "address")? {
        Some(a) => Some(a.parse::<SocketAddr>().map_err(|_| {
            err(
                &join(path, "address"),
                format!("`{a}` is not an IP:port address"),
            )
        })?),
        None => None,
    };
    let device = get_str(t, path, "device")?.map(str::to_string);
    match driver {
        LaserDriver::ColaA | LaserDriver::ColaB if address.is_none() => {
            return Err(err(&join(path, "address"), "required for a TCP driver"))
        }
        LaserDriver::Lms2xx if device.is_none() => {
            return Err(err(&join(path, "device"), "required for lms2xx"))
        }
        _ => {}
    }
    let baud = get_u32(t, path, "baud")?.unwrap_or(500_000);
    if driver == LaserDriver::Lms2xx && ![9600, 19_200, 38_400, 500_000].contains(&baud) {
        return Err(err(
            &join(path, "baud"),
            "must be 9600, 19200, 38400 or 500000",
        ));
    }
    let mount = parse_mount(t, path)?;
    let scan_period_ms = get_u32(t, path, "scan_period_ms")?
        .unwrap_or_else(|| LaserConfig::default_scan_period_ms(driver, baud));
    if !(1..=10_000).contains(&scan_period_ms) {
        return Err(err(&join(path, "scan_period_ms"), "must be 1..=10000"));
    }
    Ok(LaserConfig {
        driver,
        address,
        device,
        baud,
        mount,
        history_ms: get_u32(t, path, "history_ms")?,
        scan_period_ms,
    })
}

/// The default `sensor_timeout_ms`: one cycle (the cycle judges whether a scan holds valid
/// points) plus two periods of the slowest laser (one scan lost, or late by up to a period,
/// is not yet a time-out).
pub fn default_sensor_timeout_ms(cycle_ms: u32, slowest_scan_ms: u32) -> u32 {
    cycle_ms.saturating_add(slowest_scan_ms.saturating_mul(2))
}

fn parse_task(t: Option<&Table>, slowest_scan_ms: u32) -> Result<TaskConfig, ConfigError> {
    let empty = Table::new();
    let t = t.unwrap_or(&empty);
    let p = "task";
    check_keys(t, p, TASK_KEYS)?;
    let cycle_ms = get_u32(t, p, "cycle_ms")?.unwrap_or(100);
    if !(1..=1000).contains(&cycle_ms) {
        return Err(err("task.cycle_ms", "must be 1..=1000"));
    }
    let priority = get_u32(t, p, "priority")?.unwrap_or(50);
    if !(1..=99).contains(&priority) {
        return Err(err("task.priority", "must be 1..=99"));
    }
    let cpu = get_u32(t, p, "cpu")?.map(|c| c as usize);
    let profile = match get_str(t, p, "profile")?.unwrap_or("urban") {
        "urban" => Profile::Urban,
        "offroad" | "off-road" => Profile::OffRoad,
        o => {
            return Err(err(
                "task.profile",
                format!("`{o}` is not urban or offroad"),
            ))
        }
    };
    let trigger = match get_str(t, p, "trigger")?.unwrap_or("tick") {
        "tick" => Trigger::Tick,
        "scan" => Trigger::Scan,
        o => return Err(err("task.trigger", format!("`{o}` is not tick or scan"))),
    };
    let coalesce_us = get_u32(t, p, "coalesce_us")?.unwrap_or(2000);
    if coalesce_us > 100_000 {
        return Err(err("task.coalesce_us", "must be 0..=100000"));
    }
    let history_ms = get_u32(t, p, "history_ms")?.unwrap_or(1000);
    let sensor_timeout_ms = get_u32(t, p, "sensor_timeout_ms")?
        .unwrap_or_else(|| default_sensor_timeout_ms(cycle_ms, slowest_scan_ms));
    let duration_s = get_f64(t, p, "duration_s")?.unwrap_or(0.0);
    if duration_s < 0.0 {
        return Err(err("task.duration_s", "must be >= 0"));
    }
    let log_level = match get_str(t, p, "log_level")?.unwrap_or("info") {
        "off" => log::LevelFilter::Off,
        "error" => log::LevelFilter::Error,
        "warn" => log::LevelFilter::Warn,
        "info" => log::LevelFilter::Info,
        "debug" => log::LevelFilter::Debug,
        o => {
            return Err(err(
                "task.log_level",
                format!("`{o}` is not off, error, warn, info or debug"),
            ))
        }
    };
    Ok(TaskConfig {
        cycle_ms,
        realtime: get_bool(t, p, "realtime")?.unwrap_or(false),
        priority: priority as i32,
        cpu,
        profile,
        trigger,
        coalesce_us,
        history_ms,
        sensor_timeout_ms,
        duration_s,
        log_level,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const ISSUE_EXAMPLE: &str = r#"
[[laser]]
driver = "cola-b"
address = "127.0.0.1:2112"
mount = { x = 1.2, y = 0.0, z = 1.6, roll = 0.0, pitch = 8.0, yaw = 0.0 }

[camera]
device = "/dev/video0"

[can]
backend = "slcan"
channel = "/dev/ttyACM0"
bitrate = 500000

[task]
cycle_ms = 100
realtime = false
"#;

    #[test]
    fn the_vehicle_geometry_is_optional_and_checked() {
        let c = RunConfig::parse(ISSUE_EXAMPLE).unwrap();
        assert_eq!(c.vehicle.front_bumper_x_m, None);
        let with = format!("{ISSUE_EXAMPLE}\n[vehicle]\nfront_bumper_x_m = 3.6\nwidth_m = 1.9\n");
        let c = RunConfig::parse(&with).unwrap();
        assert_eq!(c.vehicle.front_bumper_x_m, Some(3.6));
        assert_eq!(c.vehicle.width_m, Some(1.9));
        let e = RunConfig::parse(&format!(
            "{ISSUE_EXAMPLE}\n[vehicle]\nfront_bumper_x_m = -1\n"
        ))
        .unwrap_err();
        assert_eq!(e.key, "vehicle.front_bumper_x_m");
        let e = RunConfig::parse(&format!("{ISSUE_EXAMPLE}\n[vehicle]\nfront = 3\n")).unwrap_err();
        assert!(e.to_string().contains("vehicle.front"), "{e}");
    }

    #[test]
    fn brake_and_track_keys_set_the_decisions_and_are_checked() {
        let c = RunConfig::parse(ISSUE_EXAMPLE).unwrap();
        assert_eq!(c.brake, BrakeParams::default());
        assert_eq!(c.track.class_alpha, CLASS_ALPHA);
        let with = format!(
            "{ISSUE_EXAMPLE}\n[brake]\nstop_gap_m = 2.5\nemergency_shortfall_mps2 = -1\nbrake_ttc_s = 4\n[track]\nclass_alpha = 1\n"
        );
        let c = RunConfig::parse(&with).unwrap();
        assert_eq!(c.brake.stop_gap_m, 2.5);
        assert_eq!(c.brake.brake_ttc_s, 4.0);
        assert_eq!(c.brake.emergency_shortfall_mps2, None);
        assert_eq!(
            c.brake.emergency_ttc_s,
            BrakeParams::default().emergency_ttc_s
        );
        assert_eq!(c.track.class_alpha, 1.0);
        assert_eq!(c.ground.params(), Some(GroundMemoryParams::default()));
        let off =
            RunConfig::parse(&format!("{ISSUE_EXAMPLE}\n[ground]\nmemory = false\n")).unwrap();
        assert_eq!(off.ground.params(), None);
        let set = format!("{ISSUE_EXAMPLE}\n[ground]\nmemory_travel_m = 5\nmemory_age_s = 2.5\n");
        let p = RunConfig::parse(&set).unwrap().ground.params().unwrap();
        assert_eq!(
            (p.max_travel_m, p.max_age),
            (5.0, Duration::from_millis(2500))
        );
        let bad = |extra: &str| {
            RunConfig::parse(&format!("{ISSUE_EXAMPLE}\n{extra}\n"))
                .unwrap_err()
                .key
        };
        assert_eq!(bad("[brake]\nemergency_ttc_s = 5"), "brake.emergency_ttc_s");
        assert_eq!(bad("[brake]\nmax_decel_mps2 = 40"), "brake.max_decel_mps2");
        assert_eq!(bad("[brake]\nstop_gap = 1"), "brake.stop_gap");
        assert_eq!(bad("[track]\nclass_alpha = 0"), "track.class_alpha");
        assert_eq!(bad("[ground]\nmemory = 1"), "ground.memory");
        assert_eq!(bad("[ground]\nmemory_age_s = 0"), "ground.memory_age_s");
        assert_eq!(bad("[ground]\nmemories = true"), "ground.memories");
    }

    #[test]
    fn the_issue_example_parses() {
        let c = RunConfig::parse(ISSUE_EXAMPLE).unwrap();
        assert_eq!(c.lasers.len(), 1);
        assert_eq!(c.lasers[0].driver, LaserDriver::ColaB);
        assert_eq!(c.lasers[0].mount.pitch_deg, 8.0);
        assert_eq!(c.can.backend, CanBackendKind::Slcan);
        assert_eq!(c.task.cycle_ms, 100);
        let cam = c.camera.unwrap();
        assert_eq!(cam.source, CameraSource::Device("/dev/video0".to_string()));
        assert_eq!((cam.width, cam.height, cam.max_age_ms), (640, 480, 500));
    }

    #[test]
    fn camera_keys_are_checked() {
        let with = |extra: &str| {
            RunConfig::parse(&ISSUE_EXAMPLE.replace(
                "device = \"/dev/video0\"",
                &format!("file = \"f.ugvf\"\n{extra}"),
            ))
        };
        let c = with(
            "fx = 500\nfy = 500\ncx = 320\ncy = 240\nmount = { x = 1.0, z = 1.5, pitch = 5.0 }",
        )
        .unwrap()
        .camera
        .unwrap();
        assert_eq!(c.source, CameraSource::File("f.ugvf".into()));
        assert_eq!(c.intrinsics, Some([500.0, 500.0, 320.0, 240.0]));
        assert_eq!((c.mount.z_m, c.mount.pitch_deg), (1.5, 5.0));
        // No intrinsics: a centred pinhole of hfov_deg (90°: f = w / 2).
        let c = with("hfov_deg = 90").unwrap().camera.unwrap();
        let k = c.intrinsics_for(96, 72);
        assert!(
            (k[0] - 48.0).abs() < 1e-9 && (k[2] - 47.5).abs() < 1e-9,
            "{k:?}"
        );
        assert_eq!(with("fx = 500").unwrap_err().key, "camera.fx");
        assert_eq!(with("width = 4000").unwrap_err().key, "camera.width");
        assert_eq!(with("lens = 3").unwrap_err().key, "camera.lens");
    }

    #[test]
    fn the_sensor_timeout_follows_the_cycle_and_the_scan_period() {
        // CoLa: the TiM's 15 Hz (67 ms); 100 ms cycle: 100 + 2 × 67.
        let c = RunConfig::parse(ISSUE_EXAMPLE).unwrap();
        assert_eq!(c.lasers[0].scan_period_ms, 67);
        assert_eq!(c.task.sensor_timeout_ms, 234);
        // LMS2xx at 500 kBd: 812 bytes take 16.24 ms on the line (slower than 75 Hz).
        let lms = |baud: u32| LaserConfig::default_scan_period_ms(LaserDriver::Lms2xx, baud);
        assert_eq!((lms(500_000), lms(38_400), lms(9600)), (17, 212, 846));
        // The slowest laser counts; a given period or time-out wins.
        let two = ISSUE_EXAMPLE.replace(
            "[camera]",
            "[[laser]]\ndriver = \"lms2xx\"\ndevice = \"/dev/ttyUSB0\"\nbaud = 38400\n\n[camera]",
        );
        assert_eq!(
            RunConfig::parse(&two).unwrap().task.sensor_timeout_ms,
            100 + 2 * 212
        );
        let given = ISSUE_EXAMPLE.replace(
            "mount = { x = 1.2",
            "scan_period_ms = 20\nmount = { x = 1.2",
        );
        assert_eq!(
            RunConfig::parse(&given).unwrap().task.sensor_timeout_ms,
            140
        );
        let given = ISSUE_EXAMPLE.replace("realtime = false", "sensor_timeout_ms = 300");
        assert_eq!(
            RunConfig::parse(&given).unwrap().task.sensor_timeout_ms,
            300
        );
    }

    #[test]
    fn every_key_is_in_the_readme_table() {
        let readme = include_str!("../../README.md");
        let sections = [
            ("[[laser]]", LASER_KEYS),
            ("[camera]", CAMERA_KEYS),
            ("[can]", CAN_KEYS),
            ("[task]", TASK_KEYS),
            ("[brake]", BRAKE_KEYS),
            ("[track]", TRACK_KEYS),
            ("[ground]", GROUND_KEYS),
        ];
        let rows: Vec<&str> = readme.lines().filter(|l| l.starts_with("| `[")).collect();
        for (section, keys) in sections {
            for k in keys {
                let listed = rows.iter().any(|r| {
                    let cell = r.split('|').nth(1).unwrap_or("");
                    cell.trim().starts_with(&format!("`{section} "))
                        && cell
                            .split(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                            .any(|w| w == *k)
                });
                assert!(listed, "README's key table lacks `{section} {k}`");
            }
        }
    }

    #[test]
    fn the_shipped_example_parses() {
        let text = include_str!("../../config/example.toml");
        RunConfig::parse(text).unwrap();
    }

    #[test]
    fn typos_and_bad_values_name_the_key() {
        let e = RunConfig::parse(&ISSUE_EXAMPLE.replace("cycle_ms", "cycle_msec")).unwrap_err();
        assert_eq!(e.key, "task.cycle_msec");
        let e = RunConfig::parse(&ISSUE_EXAMPLE.replace("cola-b", "cola-c")).unwrap_err();
        assert_eq!(e.key, "laser[0].driver");
        let e = RunConfig::parse(&ISSUE_EXAMPLE.replace("pitch", "ptch")).unwrap_err();
        assert_eq!(e.key, "laser[0].mount.ptch");
        let e = RunConfig::parse(&ISSUE_EXAMPLE.replace("bitrate = 500000", "bitrate = 7"))
            .unwrap_err();
        assert_eq!(e.key, "can.bitrate");
        assert!(e.to_string().contains("can.bitrate"));
        let e = RunConfig::parse("[can]\nbackend=\"slcan\"\nchannel=\"x\"\n").unwrap_err();
        assert_eq!(e.key, "laser");
    }
}
