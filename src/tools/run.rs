//! `ugv-perception run`: the perception task's main loop on a recorded scenario.
//!
//! With no argument it runs the embedded default scenario: the project's simulated frame
//! (`hil/scenes/default.bin`: two cars, a pedestrian, a cyclist in the lane, a wall and a
//! pole) seen from a vehicle that drives at `--speed` (default 8 m/s) straight towards it for
//! `--cycles` (default 30) scans of `--period-ms` (default 100 ms). Each cycle moves the
//! recorded points by the ego motion (the occlusion pattern stays the recorded one), feeds the
//! vehicle's `VEH_Motion` frame and the scan to the status monitor, and runs the real cycle:
//! detection → class decision → tracking → brake request, steering corridor, obstacle list →
//! heartbeat. One summary line per cycle goes to stdout; `--candump FILE` writes every CAN frame
//! sent, in `candump -L` format, for `cantools` / `log2asc`.
//!
//! Time is a simulated clock (`--realtime` paces cycles at the period instead): the same
//! input gives the same frames, bit for bit. On the simulated clock the heartbeat reports the
//! nominal cycle time 0 µs; with `--realtime` it reports the measured one. `--rt` asks for
//! `SCHED_FIFO`, `mlockall` and a pinned core, and warns (then runs anyway) without privileges.
//! Everything is allocated before the first cycle.

use crate::decide::corridor::{frames_per_cycle, VehicleOutput, MAX_OBSTACLES};
use crate::decide::status::{MonitorParams, StatusMonitor};
use crate::decide::track::{Detection, EgoMotion};
use crate::fusion::classify::Classifier;
use crate::io::can::candump::CandumpWriter;
use crate::io::can::CanBackend;
use crate::perception::detect::{DetectConfig, Detector, DetectorStorage};
use crate::point::{Frame, Point};
use crate::time::{Duration, Instant};
use crate::wire::can::e2e::AliveCounter;
use crate::wire::can::messages::{self, VehMotion};
use crate::wire::can::CanFrame;
use anyhow::{bail, Context};
use clap::Parser;
use std::io::Write;
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "ugv-perception run",
    about = "Run the perception task on a recorded scenario"
)]
struct Args {
    /// A float32 x y z reflectance frame to drive towards (default: the embedded scene).
    #[arg(long)]
    scene: Option<std::path::PathBuf>,
    /// Reflectance scale of `--scene`.
    #[arg(long, default_value_t = 1.0)]
    reflectance_scale: f32,
    /// Number of scan cycles.
    #[arg(long, default_value_t = 30)]
    cycles: u32,
    /// Scan period (ms).
    #[arg(long, default_value_t = 100)]
    period_ms: u32,
    /// Ego speed (m/s).
    #[arg(long, default_value_t = 8.0)]
    speed: f32,
    /// Write every CAN frame sent to this file (candump -L format).
    #[arg(long)]
    candump: Option<std::path::PathBuf>,
    /// CAN interface name written in the candump log.
    #[arg(long, default_value = "can0")]
    iface: String,
    /// Class profile: urban or offroad.
    #[arg(long, default_value = "urban")]
    profile: String,
    /// Pace the cycles in real time (default: simulated clock, as fast as possible).
    #[arg(long)]
    realtime: bool,
    /// SCHED_FIFO priority 50, mlockall and CPU 1 (warns and goes on without privileges).
    #[arg(long)]
    rt: bool,
}

/// Ask for real-time scheduling; returns warnings instead of failing.
fn enter_realtime() -> Vec<String> {
    let mut warnings = Vec::new();
    // SAFETY: plain libc calls with valid arguments: a zeroed sched_param / cpu_set_t on the
    // stack, flags from libc; none of them touches Rust-owned memory.
    #[allow(unsafe_code)]
    unsafe {
        if libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) != 0 {
            warnings.push(format!("mlockall: {}", std::io::Error::last_os_error()));
        }
        let mut p: libc::sched_param = std::mem::zeroed();
        p.sched_priority = 50;
        if libc::sched_setscheduler(0, libc::SCHED_FIFO, &p) != 0 {
            warnings.push(format!("SCHED_FIFO: {}", std::io::Error::last_os_error()));
        }
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(1, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            warnings.push(format!("CPU pinning: {}", std::io::Error::last_os_error()));
        }
    }
    warnings
}

/// Entry point.
///
/// # Errors
/// Bad arguments, an unreadable scene, an unwritable log.
pub fn main(args: &[String]) -> anyhow::Result<ExitCode> {
    // No argument: the closed-loop replay of the embedded default scenario (hil/).
    if args.is_empty() {
        return super::replay::run_default(&mut std::io::stdout().lock());
    }
    let a = match super::parse_args::<Args>("run", args) {
        Ok(a) => a,
        Err(code) => return Ok(code),
    };
    if !(a.speed.is_finite() && a.period_ms > 0) {
        bail!("--speed must be finite and --period-ms > 0");
    }
    if a.rt {
        for w in enter_realtime() {
            eprintln!("warning: {w}; running without it");
        }
    }
    // ---- start-up: every buffer is allocated here ----
    let mut recorded = vec![Point::default(); crate::config::budget::FRAME_MAX_POINTS];
    let (name, n) = match &a.scene {
        Some(p) => {
            let (n, _, _) = super::detect::read_xyzr(p, a.reflectance_scale, &mut recorded)?;
            (p.display().to_string(), n)
        }
        None => {
            let mut f = Frame::new(&mut recorded);
            f.extend_from_xyzr_le(super::scene::DEFAULT_FRAME, 1.0);
            ("embedded scene hil/scenes/default.bin".to_string(), f.len())
        }
    };
    let recorded = &recorded[..n];
    let mut points = vec![Point::default(); n];
    let mut storage = DetectorStorage::new();
    let mut det = Detector::new(DetectConfig::default(), storage.buffers())
        .map_err(|e| anyhow::anyhow!("configuration: {e}"))?;
    let profile = super::detect::parse_profile(&a.profile)?;
    det.set_classifier(Some(
        Classifier::new(profile).map_err(|e| anyhow::anyhow!("{e}"))?,
    ));
    let mut output: Box<VehicleOutput> = Box::new(VehicleOutput::new(
        Default::default(),
        Default::default(),
        Default::default(),
    ));
    let mut frames = vec![
        CanFrame::new_standard8(0, [0; 8]).map_err(|e| anyhow::anyhow!("{e}"))?;
        frames_per_cycle(MAX_OBSTACLES)
    ];
    let mut detections = vec![Detection::default(); crate::config::budget::OBSTACLES_MAX_OBSTACLES];
    let t0 = Instant::from_micros(0);
    let mut monitor = StatusMonitor::new(MonitorParams::default(), t0);
    let mut veh_counter = AliveCounter::new();
    let mut log = match &a.candump {
        Some(p) => Some(CandumpWriter::new(
            std::io::BufWriter::new(
                std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
            ),
            &a.iface,
            1_700_000_000_000_000,
        )),
        None => None,
    };
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    writeln!(
        out,
        "scenario: {name} ({n} points), {} cycles of {} ms at {} m/s, profile {}",
        a.cycles, a.period_ms, a.speed, a.profile
    )?;
    let period = Duration::from_millis(a.period_ms as i64);
    let (mut sent, mut log_errors, mut brake_cycles, mut emergency_cycles) =
        (0u64, 0u64, 0u32, 0u32);
    let mut worst = std::time::Duration::ZERO;
    let wall0 = std::time::Instant::now();
    // ---- the loop: no allocation from here on ----
    for k in 0..a.cycles {
        let now = t0.add(Duration::from_micros(period.micros * k as i64));
        if a.realtime {
            let due = wall0 + std::time::Duration::from_micros((period.micros * k as i64) as u64);
            if let Some(wait) = due.checked_duration_since(std::time::Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        let start = std::time::Instant::now();
        // The vehicle's CAN input of this cycle, through the real decoder and E2E check.
        let motion = VehMotion {
            speed_valid: true,
            yaw_rate_valid: true,
            speed_mps: a.speed,
            yaw_rate_rps: 0.0,
        };
        let veh_frame = messages::encode(&motion, &mut veh_counter);
        let ego_in = monitor.vehicle_frame(now, &veh_frame);
        // The scan of this cycle: the recorded world moved by the ego travel.
        let travelled = a.speed * (now.micros as f32 * 1e-6);
        for (p, q) in points.iter_mut().zip(recorded) {
            *p = Point {
                x: q.x - travelled,
                ..*q
            };
        }
        monitor.sensor_seen(messages::sensor::LASER_FRONT, now);
        let obstacles = det.process(&points);
        let mut nd = 0;
        for o in obstacles.iter().filter(|o| o.verdict.keep) {
            if nd == detections.len() {
                break;
            }
            let b = &o.bbox;
            detections[nd] = Detection {
                x: b.x,
                y: b.y,
                z: b.z,
                length: b.length,
                width: b.width,
                height: b.height,
                yaw: b.yaw,
                class: o.class.can_code(Some(profile)),
                bel: o.class.bel,
                pl: o.class.pl,
                points: o.features.points,
            };
            nd += 1;
        }
        let ego = ego_in.map_or(EgoMotion::default(), |m| EgoMotion {
            speed_mps: m.speed_mps,
            yaw_rate_rps: m.yaw_rate_rps,
        });
        let untrusted = monitor.output_untrusted(now);
        let result = output
            .cycle(now, ego, &detections[..nd], untrusted, &mut frames)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let elapsed = start.elapsed();
        worst = worst.max(elapsed);
        let reported = if a.realtime {
            Duration::from_micros(elapsed.as_micros() as i64)
        } else {
            Duration::from_micros(0)
        };
        monitor.cycle_finished(now, reported);
        let beat = monitor.poll(now);
        if let Some(log) = log.as_mut() {
            let heartbeat = beat.as_ref().map(|(_, f)| &f[..]).unwrap_or(&[]);
            for f in frames[..result.frames]
                .iter()
                .chain(heartbeat.iter())
                .chain(std::iter::once(&veh_frame))
            {
                match log.try_send(f, now) {
                    Ok(()) => sent += 1,
                    Err(_) => log_errors += 1,
                }
            }
        }
        let b = &result.brake;
        brake_cycles += b.request as u32;
        emergency_cycles += b.emergency as u32;
        // Written piece by piece: no String is built inside the loop.
        write!(
            out,
            "cycle {k:>3} t={:>6.3}s obstacles={:>2} tracks={:>2} brake={} emergency={} ",
            now.micros as f64 * 1e-6,
            nd,
            output.tracks.iter().filter(|t| t.is_confirmed()).count(),
            b.request as u8,
            b.emergency as u8,
        )?;
        if b.obstacle_valid {
            write!(
                out,
                "nearest_track={} distance={:.2}m ttc={:.2}s",
                b.track_id, b.distance_m, b.ttc_s
            )?;
        } else {
            write!(out, "nearest_track=- distance=- ttc=-")?;
        }
        write!(
            out,
            " decel={:.2}m/s2 class={} pl={:.2} status=",
            b.decel_mps2,
            b.class.raw(),
            b.pl
        )?;
        match beat.as_ref() {
            Some((st, _)) => writeln!(out, "{}", st.state.label())?,
            None => writeln!(out, "-")?,
        }
    }
    if let Some(log) = log {
        log.into_inner().context("flushing the candump log")?;
    }
    let totals = output.tracks.totals();
    writeln!(
        out,
        "summary: cycles={} brake_cycles={brake_cycles} emergency_cycles={emergency_cycles} can_frames_logged={sent} log_errors={log_errors} worst_cycle_ms={:.3} tracks_rejected={} tracks_table_full={} tracks_truncated={} tracks_time_backwards={}",
        a.cycles,
        worst.as_secs_f64() * 1e3,
        totals.rejected,
        totals.table_full,
        totals.truncated,
        totals.time_backwards
    )?;
    Ok(ExitCode::SUCCESS)
}
