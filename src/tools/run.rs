//! `ugv-perception run`: the perception task.
//!
//! `run --config FILE.toml` is the live vehicle task ([`crate::runtime::task`]): scanners,
//! vehicle bus and CAN output as the file says, until SIGINT / SIGTERM; the last line on
//! stdout is the `summary:` line (see README, "The vehicle task").
//!
//! With no argument it runs the embedded default scenario: the project's simulated frame
//! (`hil/scenes/default.bin`: two cars, a pedestrian, a cyclist in the lane, a wall and a
//! pole) seen from a vehicle that drives at `--speed` (default 8 m/s) straight towards it for
//! `--cycles` (default 30) scans of `--period-ms` (default 100 ms). Each cycle moves the
//! recorded points by the ego motion (the occlusion pattern stays the recorded one), feeds the
//! vehicle's `VEH_Motion` frame to the status monitor, sends the heartbeat when due (the first
//! one, before any cycle, says `Init`), and runs the one perception cycle
//! ([`crate::runtime::cycle::Cycle`]): detection → class decision → tracking → brake request,
//! steering corridor, obstacle list. One summary line per cycle goes to stdout; `--candump
//! FILE` writes every CAN frame sent, in `candump -L` format, for `cantools` / `log2asc`.
//!
//! Time is a simulated clock (`--realtime` paces cycles at the period instead): the same
//! input gives the same frames, bit for bit. On the simulated clock the heartbeat reports the
//! nominal cycle time 0 µs; with `--realtime` it reports the measured one. `--rt` asks for
//! `SCHED_FIFO`, `mlockall` and a pinned core, and warns (then runs anyway) without privileges.
//! Everything is allocated before the first cycle.

use crate::decide::status::{MonitorParams, StatusMonitor};
use crate::decide::track::EgoMotion;
use crate::io::can::candump::CandumpWriter;
use crate::io::can::CanBackend;
use crate::perception::detect::DetectorStorage;
use crate::perception::pose::Pose2;
use crate::point::{Frame, Point};
use crate::runtime::cycle::{Cycle, CycleInput, CycleParams};
use crate::time::{Duration, Instant};
use crate::wire::can::e2e::AliveCounter;
use crate::wire::can::messages::{self, VehMotion};
use anyhow::{bail, Context};
use clap::Parser;
use std::io::Write;
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "ugv-perception run",
    about = "Run the perception task: live with --config FILE.toml, else the embedded scenario"
)]
struct Args {
    /// Run the live vehicle task with this configuration (see config/example.toml).
    #[arg(long)]
    config: Option<std::path::PathBuf>,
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

/// The vehicle's `VEH_Motion` for a speed and yaw rate: a value outside the signal's range
/// is sent as 0 with its valid flag cleared (never saturated and still marked valid).
pub fn vehicle_motion(speed_mps: f32, yaw_rate_rps: f32) -> VehMotion {
    let fits = |v: f32, lim: f32| v.is_finite() && v.abs() <= lim;
    let (sv, wv) = (fits(speed_mps, 327.67), fits(yaw_rate_rps, 3.2767));
    VehMotion {
        speed_valid: sv,
        yaw_rate_valid: wv,
        speed_mps: if sv { speed_mps } else { 0.0 },
        yaw_rate_rps: if wv { yaw_rate_rps } else { 0.0 },
    }
}

fn run_config(path: &std::path::Path) -> anyhow::Result<ExitCode> {
    use crate::runtime::{clock::MonotonicClock, config::RunConfig, rt, task};
    let cfg = RunConfig::load(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    rt::install_stop_signals().context("installing the SIGINT / SIGTERM handlers")?;
    let started = std::time::Instant::now();
    let limit = cfg.task.duration_s;
    let stop =
        move || rt::stop_requested() || (limit > 0.0 && started.elapsed().as_secs_f64() >= limit);
    let summary = task::run(&cfg, std::sync::Arc::new(MonotonicClock), &stop)?;
    let mut out = std::io::stdout().lock();
    writeln!(out, "{summary}")?;
    out.flush()?;
    Ok(ExitCode::SUCCESS)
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
    if let Some(path) = &a.config {
        return run_config(path);
    }
    if !(a.speed.is_finite() && a.period_ms > 0) {
        bail!("--speed must be finite and --period-ms > 0");
    }
    if a.rt {
        for w in crate::runtime::rt::enter_realtime(&Default::default()) {
            eprintln!("warning: {w}; running without it");
        }
    }
    // ---- start-up: every buffer is allocated here ----
    let mut recorded = vec![Point::default(); crate::config::budget::FRAME_MAX_POINTS];
    let (name, n, scene_dropped) = match &a.scene {
        Some(p) => {
            let (n, non_finite, overflow) =
                super::detect::read_xyzr(p, a.reflectance_scale, &mut recorded)?;
            (p.display().to_string(), n, non_finite + overflow)
        }
        None => {
            let mut f = Frame::new(&mut recorded);
            f.extend_from_xyzr_le(super::scene::DEFAULT_FRAME, 1.0);
            let d = f.drops();
            (
                "embedded scene hil/scenes/default.bin".to_string(),
                f.len(),
                d.non_finite + d.overflow,
            )
        }
    };
    let recorded = &recorded[..n];
    let mut points = vec![Point::default(); n];
    let profile = super::detect::parse_profile(&a.profile)?;
    let mut storage = DetectorStorage::new();
    let mut cycle = Cycle::new(
        CycleParams {
            profile,
            ..Default::default()
        },
        &mut storage,
    )?;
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
        "scenario: {name} ({n} points, {scene_dropped} dropped on reading), {} cycles of {} ms at {} m/s, profile {}",
        a.cycles, a.period_ms, a.speed, a.profile
    )?;
    let motion = vehicle_motion(a.speed, 0.0);
    if !motion.speed_valid {
        writeln!(
            out,
            "warning: --speed {} is outside VEH_Motion's range: sent as invalid",
            a.speed
        )?;
    }
    let period = Duration::from_millis(a.period_ms as i64);
    let (mut sent, mut log_errors, mut brake_cycles, mut emergency_cycles) =
        (0u64, 0u64, 0u32, 0u32);
    let (mut truncated, mut invalid) = (0u64, 0u64);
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
        let veh_frame = messages::encode(&motion, &mut veh_counter);
        let ego_in = monitor.vehicle_frame(now, &veh_frame);
        // The heartbeat says what is known before this cycle (Init before the first one),
        // the same state the cycle's brake request is marked with.
        let beat = monitor.poll(now);
        let untrusted = monitor.output_untrusted(now);
        // The scan of this cycle: the recorded world moved by the ego travel.
        let travelled = a.speed * (now.micros as f32 * 1e-6);
        for (p, q) in points.iter_mut().zip(recorded) {
            *p = Point {
                x: q.x - travelled,
                ..*q
            };
        }
        let ego = ego_in.map_or(EgoMotion::default(), |m| EgoMotion {
            speed_mps: if m.speed_valid { m.speed_mps } else { 0.0 },
            yaw_rate_rps: if m.yaw_rate_valid {
                m.yaw_rate_rps
            } else {
                0.0
            },
        });
        let report = cycle.run(&CycleInput {
            now,
            points: &points,
            ego,
            // The embedded scene moves the vehicle straight along x.
            pose: Some(Pose2 {
                x: travelled,
                y: 0.0,
                yaw: 0.0,
            }),
            untrusted,
        });
        truncated += u64::from(report.truncated_points) + u64::from(report.detections_dropped);
        invalid += u64::from(report.invalid_points);
        if report.truncated_points + report.detections_dropped > 0 {
            monitor.inputs_dropped(u64::from(
                report.truncated_points + report.detections_dropped,
            ));
        }
        // A laser that delivered no valid point is not fresh: it times out in the heartbeat.
        if report.valid_points > 0 {
            monitor.sensor_seen(messages::sensor::LASER_FRONT, now);
        }
        let elapsed = start.elapsed();
        worst = worst.max(elapsed);
        let reported = if a.realtime {
            Duration::from_micros(elapsed.as_micros() as i64)
        } else {
            Duration::from_micros(0)
        };
        monitor.cycle_finished(now, reported);
        if let Some(log) = log.as_mut() {
            let heartbeat = beat.as_ref().map(|(_, f)| &f[..]).unwrap_or(&[]);
            for f in cycle
                .frames()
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
        let b = &report.result.brake;
        brake_cycles += b.request as u32;
        emergency_cycles += b.emergency as u32;
        // Written piece by piece: no String is built inside the loop.
        write!(
            out,
            "cycle {k:>3} t={:>6.3}s obstacles={:>2} tracks={:>2} brake={} emergency={} ",
            now.micros as f64 * 1e-6,
            report.detections,
            report.confirmed_tracks,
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
    let totals = cycle.output().tracks.totals();
    writeln!(
        out,
        "summary: cycles={} brake_cycles={brake_cycles} emergency_cycles={emergency_cycles} can_frames_logged={sent} log_errors={log_errors} invalid_points={invalid} truncated={truncated} worst_cycle_ms={:.3} tracks_rejected={} tracks_table_full={} tracks_truncated={} tracks_time_backwards={}",
        a.cycles,
        worst.as_secs_f64() * 1e3,
        totals.rejected,
        totals.table_full,
        totals.truncated,
        totals.time_backwards
    )?;
    Ok(ExitCode::SUCCESS)
}
