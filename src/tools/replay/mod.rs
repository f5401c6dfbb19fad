//! `ugv-perception replay DIR [--realtime] [--candump FILE] [--update-golden]`: the
//! hardware-in-the-loop replay of one scenario folder ([`crate::tools::scenario`]) through
//! the real byte paths ([`paths`]): LMS2xx telegrams over a pseudo-terminal into the serial
//! driver, CoLa telegrams from a loopback TCP device into the TCP driver, vehicle CAN in and
//! the perception's frames out as slcan on a pseudo-terminal through the transmit queue, the
//! camera from its frame file (or rendered live).
//!
//! A simulated scenario runs closed loop: the simulator's vehicle obeys the brake requests
//! that come off the bus (deceleration, actuator delay from the manifest) and its odometry
//! says so, and every sensor is regenerated live from where the vehicle really is; the
//! stored channel files are the bytes of the golden run and are checked byte for byte. A
//! recorded scenario plays its files as stored.
//!
//! Time: a simulated clock by default — as fast as the machine goes and deterministic (the
//! same scenario gives the same frames, bit for bit); `--realtime` paces events and cycles on
//! the wall clock. The output is compared with `golden.log`; a mismatch prints the
//! differences as decoded signals. `--update-golden` rewrites the golden log (and, for a
//! simulated scenario, the channel files and truth). The last line is the contract:
//!
//! `replay: scenario=NAME cycles=N detection=D recognition=R brake_events=B min_gap_m=G latency_p50_us=A latency_p99_us=B latency_max_us=C golden=match|mismatch|none allocations_after_start=K`
//!
//! `detection`: share of ground-truth obstacles in the region of interest (vehicle frame x
//! from the front bumper to 25 m, |y| ≤ 6 m, kerbs excluded) with a reported obstacle whose
//! centre lies within their box grown by 1 m, over all cycles; `recognition`: share of
//! those whose nearest reported obstacle has the true class (`n/a` without ground truth).
//! `min_gap_m`: smallest distance front bumper → obstacle box over the run (`n/a` without
//! truth). `class_changes` (appended): share of the obstacles on the bus whose track id had
//! another class in the cycle before (how often the class a controller reads flickers).
//! Latency: wall time from the driver's receipt of the last byte of the newest scan
//! a cycle used to that cycle's frames written to the bus.

pub mod golden;
pub mod paths;
pub mod perception;
pub mod render;

use std::collections::VecDeque;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{anyhow, Context, Result};
use clap::Parser;

use crate::io::camera::{
    FileFrameSource, FileHeader, Frame as CamFrame, FrameFileWriter, FrameGeometry, FrameSource,
    FrameStatus, Pacing, PixelFormat,
};
use crate::io::can::candump::CandumpWriter;
use crate::io::health::monotonic_now;
use crate::time::Instant;
use crate::tools::scenario::{channel_bytes, ChannelRecord, FaultKind, Scenario};
use crate::tools::sim::session::{Event, Session};
use crate::tools::sim::world::Class;
use crate::wire::can::messages::{
    self, BrakeRequest, ObjA, ObjB, ObjHeader, ObjectClass, MAX_SIGNALS,
};
use crate::wire::can::CanFrame;

use paths::{CanPath, LaserPath};
use perception::{Perception, TaskPerception};

#[derive(Parser, Debug)]
#[command(
    name = "ugv-perception replay",
    about = "Replay a HIL scenario folder through the real byte paths"
)]
struct Args {
    /// Scenario folder (with manifest.toml); with `--all`, a folder of scenario folders.
    dir: PathBuf,
    /// Replay every scenario folder under DIR; then a table of the scores per scenario and
    /// in total, and a `replay-total:` line.
    #[arg(long)]
    all: bool,
    /// Pace the replay on the wall clock (default: simulated clock, as fast as possible).
    #[arg(long)]
    realtime: bool,
    /// Also write the perception's CAN output to this file (candump -L).
    #[arg(long)]
    candump: Option<PathBuf>,
    /// Rewrite golden.log (and a simulated scenario's channel files and truth).
    #[arg(long)]
    update_golden: bool,
    /// Print one line per cycle (obstacles, brake, timing).
    #[arg(long, short)]
    verbose: bool,
    /// Classify without the camera's evidence (to compare with laser + camera).
    #[arg(long)]
    laser_only: bool,
    /// The tracker's class smoothing weight (`TrackParams::class_alpha`; 1 reports every
    /// cycle's class as it came, the behaviour before session 9).
    #[arg(long)]
    class_alpha: Option<f32>,
    /// Raise the emergency stage only when stopping needs this much more deceleration than
    /// the vehicle's measured one (m/s², `BrakeParams::emergency_shortfall_mps2`, default
    /// 0.5); a negative value: the time to collision alone (the rule before session 9).
    #[arg(long, allow_hyphen_values = true)]
    emergency_shortfall: Option<f32>,
    /// Do not give the ground segmentation the ground under the vehicle
    /// (`GroundConfig::known_ground`; the behaviour before session 9).
    #[arg(long)]
    no_known_ground: bool,
    /// Do not seed the ground seen in earlier cycles into the patches the scanner does not
    /// see (`perception::ground::memory`; the behaviour before session 11).
    #[arg(long)]
    no_ground_memory: bool,
}

/// How to replay.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Wall-clock pacing.
    pub realtime: bool,
    /// Rewrite the golden files.
    pub update_golden: bool,
    /// Extra candump output.
    pub candump: Option<PathBuf>,
    /// One line per cycle.
    pub verbose: bool,
    /// Draw the top view of these cycles (1-based cycle numbers) into PNG files.
    pub render: Option<render::RenderRequest>,
    /// Classify without the camera's evidence (the camera still feeds the heartbeat).
    pub laser_only: bool,
    /// The tracker's class smoothing weight (default `TrackParams::class_alpha`).
    pub class_alpha: Option<f32>,
    /// `BrakeParams::emergency_shortfall_mps2` (`None`: its default; negative: off).
    pub emergency_shortfall: Option<f32>,
    /// Leave `GroundConfig::known_ground` unset.
    pub no_known_ground: bool,
    /// Leave the ground memory out (`CycleParams::ground_memory`).
    pub no_ground_memory: bool,
}

/// Golden comparison outcome.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoldenState {
    /// Frame for frame equal.
    Match,
    /// Different.
    Mismatch,
    /// No golden log.
    None,
}

impl GoldenState {
    fn name(self) -> &'static str {
        match self {
            GoldenState::Match => "match",
            GoldenState::Mismatch => "mismatch",
            GoldenState::None => "none",
        }
    }
}

/// What a replay measured.
#[derive(Debug, Clone)]
pub struct Summary {
    /// Scenario name.
    pub name: String,
    /// Cycles run.
    pub cycles: u64,
    /// Detection rate (None: no truth).
    pub detection: Option<f64>,
    /// Recognition rate over detected.
    pub recognition: Option<f64>,
    /// The counts behind the rates (to pool scenarios).
    pub score: Score,
    /// Mean wall time of the perception cycle (ms per frame; None: no cycle).
    pub ms_per_frame: Option<f64>,
    /// Rising edges of `Brk_Request`.
    pub brake_events: u64,
    /// Smallest front-bumper gap (m).
    pub min_gap_m: Option<f32>,
    /// Latency percentiles (µs).
    pub latency_us: [u64; 3],
    /// Golden comparison.
    pub golden: GoldenState,
    /// Allocations counted while the perception and transmit path ran (None: not counted
    /// in this process).
    pub allocations_after_start: Option<u64>,
    /// Expectations of the manifest not met by the output.
    pub missing_expectations: Vec<String>,
    /// Scans the drivers did not deliver though their bytes were complete.
    pub lost_scans: u64,
    /// Scans delivered per laser.
    pub scans: Vec<u64>,
    /// Driver counters per laser: CRC errors, malformed, resyncs, reconnects.
    pub laser_errors: Vec<[u64; 4]>,
    /// Transmit frames dropped (queue full, superseded, errors).
    pub tx_dropped: u64,
    /// Frames written to the bus.
    pub frames_out: u64,
    /// Vehicle speed at the end (m/s; sim only).
    pub final_speed_mps: Option<f32>,
    /// Simulated channel bytes equal to the stored ones (None: not simulated or no files).
    pub bytes_identical: Option<bool>,
    /// Wall time of the perception cycle itself, p50 / p99 / max (µs).
    pub cycle_us: [u64; 3],
    /// Cycles whose wall time exceeded the cycle period.
    pub overruns: u64,
    /// Valid points the lasers delivered.
    pub points: u64,
    /// Vehicle frames received by the perception's backend.
    pub can_rx: u64,
    /// Of those, `VEH_Motion` frames whose E2E check fails (checked here independently).
    pub can_rx_e2e_errors: u64,
    /// Cycles whose brake frame requested braking.
    pub brake_cycles: u64,
    /// Latency of every cycle that sent frames after a new scan (µs, sorted).
    pub latencies_us: Vec<u64>,
    /// Wall time of every cycle (µs, sorted).
    pub cycle_times_us: Vec<u64>,
    /// The output frames (time µs, frame).
    pub output: Vec<(i64, CanFrame)>,
}

/// Ground-truth scoring counts of a replay, over all cycles (the paper's Table 4 columns).
///
/// A truth obstacle (kerbs and water excluded) between the front bumper and 25 m ahead,
/// |y| ≤ 6 m, is *detected* when an obstacle reported on the bus (tracked) has its centre in
/// the truth box grown by 1 m; *effectively detected* when one of the cycle's effective
/// obstacles (the detector's candidates kept by the evidence filter, before tracking) does;
/// *recognised* / *effectively recognised* when the nearest of those has the true class.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Score {
    /// Truth obstacles in the region, summed over cycles.
    pub truth: u64,
    /// Of those, detected on the bus.
    pub detected: u64,
    /// Of the detected, with the true class.
    pub recognised: u64,
    /// Of the truth, matched by an effective obstacle of the cycle.
    pub effective_detected: u64,
    /// Of the effectively detected, with the true class.
    pub effective_recognised: u64,
    /// Obstacles on the bus (`UGV_ObjA`/`ObjB` pairs), summed over cycles.
    pub reports: u64,
    /// Of those, a track id reported in the cycle before with another class: how often the
    /// class a controller reads flickers.
    pub class_changes: u64,
}

impl Score {
    /// Adds another run's counts.
    pub fn add(&mut self, o: &Score) {
        self.truth += o.truth;
        self.detected += o.detected;
        self.recognised += o.recognised;
        self.effective_detected += o.effective_detected;
        self.effective_recognised += o.effective_recognised;
        self.reports += o.reports;
        self.class_changes += o.class_changes;
    }

    /// Share of the bus's obstacle reports whose track changed class since the cycle before.
    pub fn class_change_rate(&self) -> Option<f64> {
        Self::ratio(self.class_changes, self.reports)
    }

    fn ratio(a: u64, b: u64) -> Option<f64> {
        (b > 0).then(|| a as f64 / b as f64)
    }

    /// Effective detection rate (None: no truth).
    pub fn effective_detection(&self) -> Option<f64> {
        Self::ratio(self.effective_detected, self.truth)
    }

    /// Effective recognition rate over the effectively detected.
    pub fn effective_recognition(&self) -> Option<f64> {
        Self::ratio(self.effective_recognised, self.effective_detected)
    }

    /// Detection rate.
    pub fn detection(&self) -> Option<f64> {
        Self::ratio(self.detected, self.truth)
    }

    /// Recognition rate over the detected.
    pub fn recognition(&self) -> Option<f64> {
        Self::ratio(self.recognised, self.detected)
    }
}

/// The vehicle task's `summary:` line (same keys and order as `run --config`).
pub fn task_summary_line(s: &Summary) -> String {
    format!(
        "summary: cycles={} scans={} points={} overruns={} cycle_p50_us={} cycle_p99_us={} cycle_max_us={} allocations_after_start={} can_tx={} can_tx_dropped={} can_rx={} can_rx_e2e_errors={} brake_cycles={}",
        s.cycles,
        s.scans.iter().sum::<u64>(),
        s.points,
        s.overruns,
        s.cycle_us[0],
        s.cycle_us[1],
        s.cycle_us[2],
        s.allocations_after_start.map_or("n/a".into(), |k| k.to_string()),
        s.frames_out,
        s.tx_dropped,
        s.can_rx,
        s.can_rx_e2e_errors,
        s.brake_cycles,
    )
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or("n/a".into(), |x| format!("{x:.3}"))
}

/// The contract line (keys after `allocations_after_start` are later additions: the
/// paper's Table 4 columns, see [`Score`]).
pub fn summary_line(s: &Summary) -> String {
    format!(
        "replay: scenario={} cycles={} detection={} recognition={} brake_events={} min_gap_m={} latency_p50_us={} latency_p99_us={} latency_max_us={} golden={} allocations_after_start={} effective_detection={} effective_recognition={} ms_per_frame={} class_changes={}",
        s.name,
        s.cycles,
        fmt_opt(s.detection),
        fmt_opt(s.recognition),
        s.brake_events,
        s.min_gap_m.map_or("n/a".into(), |g| format!("{g:.2}")),
        s.latency_us[0],
        s.latency_us[1],
        s.latency_us[2],
        s.golden.name(),
        s.allocations_after_start.map_or("n/a".into(), |k| k.to_string()),
        fmt_opt(s.score.effective_detection()),
        fmt_opt(s.score.effective_recognition()),
        s.ms_per_frame.map_or("n/a".into(), |m| format!("{m:.3}")),
        fmt_opt(s.score.class_change_rate()),
    )
}

/// Allocation counting with the binary's counting allocator (`runtime::alloc`, also the
/// one the tests install), armed only around the perception's own code (its scan intake and
/// driver threads, vehicle frames, the cycle and the transmit path). It counts every thread
/// while armed, so nothing the replay itself does may sit inside a window.
mod alloc_guard {
    use crate::runtime::alloc as rt;

    /// Start counting.
    pub fn arm() {
        rt::arm();
    }

    /// Stop counting.
    pub fn disarm() {
        rt::disarm();
    }

    /// Allocations counted so far (None: the counting allocator is not installed).
    pub fn count() -> Option<u64> {
        rt::installed().then(rt::allocations)
    }
}

enum Source {
    Sim(Box<Session>),
    Stored(VecDeque<Event>),
}

impl Source {
    fn next(&mut self) -> Option<Event> {
        match self {
            Source::Sim(s) => s.next_event(),
            Source::Stored(q) => q.pop_front(),
        }
    }
}

fn stored_events(sc: &Scenario) -> Result<VecDeque<Event>> {
    let m = &sc.manifest;
    let mut ev: Vec<(i64, u8, usize, Event)> = Vec::new();
    for i in 0..m.lasers.len() {
        for (k, r) in sc.laser_records(i)?.into_iter().enumerate() {
            ev.push((
                r.t_us,
                0,
                i * 1_000_000 + k,
                Event::Laser {
                    idx: i,
                    t_us: r.t_us,
                    bytes: r.bytes,
                    cut_after: r.cut_after,
                },
            ));
        }
    }
    if let Some(c) = &m.camera {
        let mut src = FileFrameSource::open(&sc.path(&c.file), Pacing::AsFastAsPossible, false)
            .map_err(|e| anyhow!("{}: {e}", c.file))?;
        let mut f = Box::new(CamFrame::new());
        let mut k = 0;
        while let FrameStatus::Frame = src
            .next_frame(&mut f)
            .map_err(|e| anyhow!("{}: {e}", c.file))?
        {
            let t = f.captured_at.micros;
            ev.push((
                t,
                1,
                k,
                Event::Camera {
                    t_us: t,
                    seq: f.sequence as u32,
                    pixels: Vec::new(),
                },
            ));
            k += 1;
        }
    }
    let can = sc.path(&m.can_file);
    if can.is_file() {
        for (k, (t, frame)) in golden::read_log(&can)?.into_iter().enumerate() {
            ev.push((t, 2, k, Event::Can { t_us: t, frame }));
        }
    }
    ev.sort_by_key(|e| (e.0, e.1, e.2));
    Ok(ev.into_iter().map(|e| e.3).collect())
}

fn percentile(sorted: &[u64], p: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn signal_value(frame: &CanFrame, name: &str) -> Option<f64> {
    let def = messages::by_id(frame.id().raw() as u16)?;
    let i = def.signals.iter().position(|s| s.name == name)?;
    let mut d = [0u8; 8];
    d[..frame.data().len()].copy_from_slice(frame.data());
    let mut v = [0f64; MAX_SIGNALS];
    messages::raw_values(def, &d, &mut v);
    v.get(i).copied()
}

/// Whether the output satisfies `expect` (`Signal` nonzero somewhere, or `Signal=V`).
fn expectation_met(out: &[(i64, CanFrame)], expect: &str) -> bool {
    let (name, want) = match expect.split_once('=') {
        Some((n, v)) => (n, v.parse::<f64>().ok()),
        None => (expect, None),
    };
    out.iter().any(|(_, f)| match signal_value(f, name) {
        Some(v) => want.map_or(v != 0.0, |w| (v - w).abs() < 1e-6),
        None => false,
    })
}

struct Reported {
    id: u8,
    class: ObjectClass,
    x: f32,
    y: f32,
}

/// Replays `dir`; prints progress to `out` and returns what it measured.
///
/// # Errors
/// An unreadable scenario, a byte path that does not start, an unwritable golden file.
pub fn replay(dir: &Path, opts: &Options, out: &mut dyn Write) -> Result<Summary> {
    let sc = Scenario::open(dir)?;
    let m = sc.manifest.clone();
    let simulated = m.scene.is_some();
    let profile = super::detect::parse_profile(&m.profile)?;
    let mut source = if simulated {
        Source::Sim(Box::new(Session::new(&m)?))
    } else {
        Source::Stored(stored_events(&sc)?)
    };
    // ---- byte paths ----
    let mut lasers = Vec::new();
    for (i, l) in m.lasers.iter().enumerate() {
        lasers.push(
            LaserPath::open(l.driver, i as u8, !opts.realtime)
                .with_context(|| format!("laser {}", l.name))?,
        );
    }
    let mut can = CanPath::open()?;
    let mut camera_src = match (&m.camera, simulated) {
        (Some(c), false) => Some(
            FileFrameSource::open(&sc.path(&c.file), Pacing::AsFastAsPossible, false)
                .map_err(|e| anyhow!("{}: {e}", c.file))?,
        ),
        _ => None,
    };
    let mut cam_frame = Box::new(CamFrame::new());
    let mut engine = TaskPerception::from_manifest(
        &m,
        profile,
        !opts.laser_only,
        opts.class_alpha,
        opts.emergency_shortfall,
        !opts.no_known_ground,
        !opts.no_ground_memory,
    )?;
    // ---- recording of this run (golden and channel files) ----
    let mut rec_lasers: Vec<Vec<ChannelRecord>> = vec![Vec::new(); m.lasers.len()];
    let mut rec_can: Vec<(i64, CanFrame)> = Vec::new();
    let mut rec_cam: Vec<(i64, u32, Vec<u8>)> = Vec::new();
    let mut output: Vec<(i64, CanFrame)> = Vec::with_capacity(1 << 16);
    let mut latencies: Vec<u64> = Vec::with_capacity(1 << 16);
    let mut cycle_times: Vec<u64> = Vec::with_capacity(1 << 16);
    let (mut points, mut can_rx, mut can_rx_e2e, mut brake_cycles, mut overruns) =
        (0u64, 0u64, 0u64, 0u64, 0u64);
    let mut bus: Vec<CanFrame> = Vec::with_capacity(1024);
    // ---- the clock ----
    let jump = m
        .faults
        .iter()
        .find(|f| f.kind == FaultKind::ClockJump)
        .map(|f| (f.from_us, f.jump_us));
    let host = |t: i64| match jump {
        Some((from, j)) if t >= from => t + j,
        _ => t,
    };
    let sim_of = |th: i64| match jump {
        Some((from, j)) if th >= from + j => th - j,
        Some((from, _)) if th >= from => from,
        _ => th,
    };
    let cycle_us = i64::from(m.cycle_ms.max(1)) * 1000;
    let end_host = host(m.duration_us);
    let wall0 = std::time::Instant::now();
    let pace = |th: i64| {
        if opts.realtime {
            let due = wall0 + std::time::Duration::from_micros(th.max(0) as u64);
            if let Some(w) = due.checked_duration_since(std::time::Instant::now()) {
                std::thread::sleep(w);
            }
        }
    };
    let mut next_cycle = cycle_us;
    let mut pending: Option<Event> = None;
    let mut done = false;
    let mut cycles = 0u64;
    let mut newest_scan: Option<Instant> = None;
    let mut brake_on = false;
    let mut brake_events = 0u64;
    let (mut truth_total, mut truth_detected, mut truth_recognised) = (0u64, 0u64, 0u64);
    // The class each track id had on the bus in the cycle before (`None`: not reported).
    let mut last_class: [Option<ObjectClass>; 256] = [None; 256];
    let (mut reports, mut class_changes) = (0u64, 0u64);
    let (mut eff_detected, mut eff_recognised) = (0u64, 0u64);
    let allocs0 = alloc_guard::count();
    writeln!(
        out,
        "scenario {}: {} ({} s, {} laser(s){}, cycle {} ms, {}{})",
        m.name,
        m.description,
        m.duration_us as f64 * 1e-6,
        m.lasers.len(),
        if m.camera.is_some() { ", camera" } else { "" },
        m.cycle_ms,
        if simulated {
            "simulated, closed loop"
        } else {
            "recorded, open loop"
        },
        if opts.realtime {
            ", real time"
        } else {
            ", simulated clock"
        }
    )?;
    loop {
        if pending.is_none() && !done {
            pending = source.next();
            done = pending.is_none();
        }
        let th = pending.as_ref().map(|e| host(e.t_us()));
        if th.is_none_or(|t| t > next_cycle) {
            if next_cycle > end_host {
                break;
            }
            // ---- one cycle ----
            let now = Instant::from_micros(next_cycle);
            pace(next_cycle);
            alloc_guard::arm();
            let c0 = std::time::Instant::now();
            let frames = engine.cycle(now);
            let c_us = c0.elapsed().as_micros() as u64;
            overruns += u64::from(c_us > cycle_us as u64);
            for f in frames {
                let _ = can.queue.push(*f);
            }
            let blocked = m
                .faults
                .iter()
                .any(|f| f.kind == FaultKind::CanTxFull && f.active(sim_of(next_cycle)));
            let sent = if blocked {
                0
            } else {
                can.service(now, usize::MAX)
            };
            engine.set_tx_counts(can.queue.counts().to_tx_counts());
            alloc_guard::disarm();
            cycle_times.push(c_us);
            bus.clear();
            can.collect(now, sent, &mut bus)?;
            if let Some(t) = newest_scan.take() {
                if !bus.is_empty() {
                    latencies.push(monotonic_now().since(t).micros.max(0) as u64);
                }
            }
            cycles += 1;
            // Decode what came off the bus.
            let mut reported: Vec<Reported> = Vec::new();
            let mut pending_class: Option<(u8, ObjectClass)> = None;
            let mut brake: Option<BrakeRequest> = None;
            for f in &bus {
                output.push((next_cycle, *f));
                if let Source::Sim(s) = &mut source {
                    s.on_output_frame(sim_of(next_cycle), f);
                }
                match f.id().raw() {
                    0x100 => brake = messages::decode::<BrakeRequest>(f).ok().map(|x| x.0),
                    0x201 => {
                        pending_class = messages::decode::<ObjA>(f)
                            .ok()
                            .map(|(a, _)| (a.track_id, a.class))
                    }
                    0x202 => {
                        if let (Ok((b, _)), Some((id, class))) =
                            (messages::decode::<ObjB>(f), pending_class)
                        {
                            if b.track_id == id {
                                reported.push(Reported {
                                    id,
                                    class,
                                    x: b.x_m,
                                    y: b.y_m,
                                });
                            }
                        }
                    }
                    0x200 => {
                        let _ = messages::decode::<ObjHeader>(f);
                    }
                    _ => {}
                }
            }
            let mut this_class: [Option<ObjectClass>; 256] = [None; 256];
            for r in &reported {
                reports += 1;
                let before = last_class[usize::from(r.id)];
                class_changes += u64::from(before.is_some_and(|c| c != r.class));
                this_class[usize::from(r.id)] = Some(r.class);
            }
            last_class = this_class;
            if let Some(b) = brake {
                if b.request && !brake_on {
                    brake_events += 1;
                    let speed = match &source {
                        Source::Sim(s) => format!(" speed={:.2}m/s", s.vehicle.speed_mps),
                        Source::Stored(_) => String::new(),
                    };
                    writeln!(
                        out,
                        "brake event {brake_events} at t={:.3}s: distance={:.2}m ttc={:.2}s decel={:.1}m/s2 emergency={} class={}{speed}",
                        next_cycle as f64 * 1e-6,
                        b.distance_m,
                        b.ttc_s,
                        b.decel_mps2,
                        u8::from(b.emergency),
                        class_name(b.class)
                    )?;
                }
                brake_on = b.request;
                brake_cycles += u64::from(b.request);
            }
            if let Some(req) = &opts.render {
                if req.wants(cycles) {
                    let brake_now = brake.unwrap_or_default();
                    let p = req.path_for(cycles);
                    render::top_view(&p, &engine.snapshot(), &brake_now, cycles, next_cycle)?;
                    writeln!(out, "rendered cycle {cycles} to {}", p.display())?;
                }
            }
            // Score against the truth.
            if let Source::Sim(s) = &source {
                let pose = s.vehicle.pose;
                let front = s.vehicle.params.front_overhang_m;
                for tb in s.world.truth(sim_of(next_cycle)) {
                    if !tb.class.is_obstacle() || tb.class == Class::Water {
                        continue;
                    }
                    let (vx, vy) = pose.to_vehicle(tb.x, tb.y);
                    if !(vx > front && vx < 25.0 && vy.abs() <= 6.0) {
                        continue;
                    }
                    truth_total += 1;
                    let gate = |r: &Reported| {
                        (r.x - vx).abs() <= tb.length / 2.0 + 1.0
                            && (r.y - vy).abs() <= tb.width / 2.0 + 1.0
                    };
                    let near = reported.iter().filter(|r| gate(r)).min_by(|a, b| {
                        ((a.x - vx).hypot(a.y - vy)).total_cmp(&(b.x - vx).hypot(b.y - vy))
                    });
                    if let Some(r) = near {
                        truth_detected += 1;
                        truth_recognised += u64::from(r.class == tb.class.can_code());
                    }
                    // The cycle's own effective obstacles (kept by the evidence filter,
                    // before tracking), same gate.
                    let snap = engine.snapshot();
                    let eff = snap
                        .detections
                        .iter()
                        .filter(|d| {
                            (d.x - vx).abs() <= tb.length / 2.0 + 1.0
                                && (d.y - vy).abs() <= tb.width / 2.0 + 1.0
                        })
                        .min_by(|a, b| {
                            ((a.x - vx).hypot(a.y - vy)).total_cmp(&(b.x - vx).hypot(b.y - vy))
                        });
                    if let Some(d) = eff {
                        eff_detected += 1;
                        eff_recognised +=
                            u64::from(ObjectClass::from_raw(d.class) == tb.class.can_code());
                    }
                }
            }
            if opts.verbose {
                write!(
                    out,
                    "t={:>6.3}s obstacles={:>2}",
                    next_cycle as f64 * 1e-6,
                    reported.len()
                )?;
                for r in reported.iter().take(6) {
                    write!(out, " {}@({:.1},{:.1})", class_name(r.class), r.x, r.y)?;
                }
                if let Some(b) = brake {
                    write!(
                        out,
                        " brake={} decel={:.1}",
                        u8::from(b.request),
                        b.decel_mps2
                    )?;
                    if b.obstacle_valid {
                        write!(out, " d={:.2}m ttc={:.2}s", b.distance_m, b.ttc_s)?;
                    }
                }
                if let Source::Sim(s) = &source {
                    write!(out, " v={:.2}m/s", s.vehicle.speed_mps)?;
                }
                write!(out, " cycle={c_us}us")?;
                if let Some(l) = latencies.last() {
                    write!(out, " latency={l}us")?;
                }
                writeln!(out)?;
            }
            next_cycle += cycle_us;
            continue;
        }
        // ---- deliver one event ----
        let Some(ev) = pending.take() else { continue };
        let th = host(ev.t_us());
        pace(th);
        let at = Instant::from_micros(th);
        match ev {
            Event::Laser {
                idx,
                t_us,
                bytes,
                cut_after,
            } => {
                let Some(path) = lasers.get_mut(idx) else {
                    continue;
                };
                // `deliver` arms the allocation count around the driver's part itself.
                path.deliver(&bytes, cut_after, |rec| {
                    points += (0..rec.scan.len())
                        .filter(|&i| rec.scan.point(0, i).is_some())
                        .count() as u64;
                    engine.on_scan(idx, rec, at);
                    newest_scan = Some(rec.received_at);
                })?;
                if simulated {
                    rec_lasers[idx].push(ChannelRecord {
                        t_us,
                        cut_after,
                        bytes,
                    });
                }
            }
            Event::Camera { t_us, seq, pixels } => {
                if let Some(src) = camera_src.as_mut() {
                    match src.next_frame(&mut cam_frame) {
                        Ok(FrameStatus::Frame) => {
                            alloc_guard::arm();
                            engine.on_camera(&cam_frame, at);
                            alloc_guard::disarm();
                        }
                        Ok(_) => {}
                        Err(e) => writeln!(out, "camera: {e}")?,
                    }
                } else if let (Some(c), Ok(dst)) = (&m.camera, cam_frame.pixels_mut(pixels.len())) {
                    // A live-rendered frame: into the preallocated slot, then the same path.
                    dst.copy_from_slice(&pixels);
                    cam_frame.geometry = FrameGeometry {
                        width: c.width,
                        height: c.height,
                        format: PixelFormat::Yuyv,
                    };
                    cam_frame.sequence = u64::from(seq);
                    cam_frame.captured_at = at;
                    alloc_guard::arm();
                    engine.on_camera(&cam_frame, at);
                    alloc_guard::disarm();
                }
                if simulated {
                    rec_cam.push((t_us, seq, pixels));
                }
            }
            Event::Can { t_us, frame } => {
                if let Some(f) = can.vehicle_send(&frame)? {
                    can_rx += 1;
                    if f.id().raw() == u32::from(messages::VEH_MOTION.id) {
                        can_rx_e2e +=
                            u64::from(messages::decode::<messages::VehMotion>(&f).is_err());
                    }
                    alloc_guard::arm();
                    engine.on_vehicle_frame(&f, at);
                    alloc_guard::disarm();
                }
                if simulated {
                    rec_can.push((t_us, frame));
                }
            }
        }
    }
    let allocations = match (allocs0, alloc_guard::count()) {
        (Some(a), Some(b)) => Some(b - a),
        _ => None,
    };
    // ---- byte check, golden, files ----
    let mut bytes_identical = None;
    if simulated {
        let mut same = true;
        let mut any = false;
        for (i, live) in rec_lasers.iter().enumerate() {
            if let Ok(stored) = sc.laser_records(i) {
                any = true;
                same &= stored == *live;
            }
        }
        if any {
            bytes_identical = Some(same);
        }
    }
    let golden_path = sc.path("golden.log");
    let golden = if golden_path.is_file() && !opts.update_golden {
        let g = golden::read_log(&golden_path)?;
        match golden::diff(&g, &output, 20) {
            None => GoldenState::Match,
            Some(d) => {
                writeln!(out, "golden mismatch in {}:\n{d}", golden_path.display())?;
                GoldenState::Mismatch
            }
        }
    } else {
        GoldenState::None
    };
    let write_log = |p: &Path, frames: &[(i64, CanFrame)], iface: &str| -> Result<()> {
        let f = std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?;
        let mut w = CandumpWriter::new(std::io::BufWriter::new(f), iface, 0);
        for (t, fr) in frames {
            use crate::io::can::CanBackend;
            w.try_send(fr, Instant::from_micros(*t))
                .map_err(|e| anyhow!("writing {}: {e:?}", p.display()))?;
        }
        w.into_inner()
            .with_context(|| format!("writing {}", p.display()))?;
        Ok(())
    };
    if let Some(p) = &opts.candump {
        write_log(p, &output, "can0")?;
    }
    if opts.update_golden {
        write_log(&golden_path, &output, "can0")?;
        if let Source::Sim(s) = &source {
            for (i, l) in m.lasers.iter().enumerate() {
                std::fs::write(sc.path(&l.file), channel_bytes(l.driver, &rec_lasers[i]))
                    .with_context(|| format!("writing {}", l.file))?;
            }
            write_log(&sc.path(&m.can_file), &rec_can, "vcan0")?;
            if let Some(c) = &m.camera {
                let header = FileHeader {
                    geometry: FrameGeometry {
                        width: c.width,
                        height: c.height,
                        format: PixelFormat::Yuyv,
                    },
                    interval_us: c.interval_ms * 1000,
                };
                let mut w = FrameFileWriter::create(&sc.path(&c.file), header)
                    .map_err(|e| anyhow!("{}: {e}", c.file))?;
                for (t, seq, px) in &rec_cam {
                    w.write_frame(Instant::from_micros(*t), *seq, px)
                        .map_err(|e| anyhow!("{}: {e}", c.file))?;
                }
                w.finish().map_err(|e| anyhow!("{}: {e}", c.file))?;
            }
            std::fs::write(sc.path("truth.txt"), s.truth_text()).context("writing truth.txt")?;
        }
        writeln!(
            out,
            "updated {} ({} frames)",
            golden_path.display(),
            output.len()
        )?;
    }
    let missing: Vec<String> = m
        .expect
        .iter()
        .filter(|e| !expectation_met(&output, e))
        .cloned()
        .collect();
    if !missing.is_empty() {
        writeln!(out, "expected status not seen: {}", missing.join(", "))?;
    }
    latencies.sort_unstable();
    cycle_times.sort_unstable();
    let ms_per_frame = (!cycle_times.is_empty())
        .then(|| cycle_times.iter().sum::<u64>() as f64 / cycle_times.len() as f64 * 1e-3);
    let cyc = [
        percentile(&cycle_times, 0.5),
        percentile(&cycle_times, 0.99),
        cycle_times.last().copied().unwrap_or(0),
    ];
    let lat = [
        percentile(&latencies, 0.5),
        percentile(&latencies, 0.99),
        latencies.last().copied().unwrap_or(0),
    ];
    let counts = can.queue.counts();
    let laser_errors: Vec<[u64; 4]> = lasers
        .iter()
        .map(|l| {
            let h = l.health.snapshot();
            [h.crc_errors, h.malformed, h.resyncs, h.reconnects]
        })
        .collect();
    let scans: Vec<u64> = lasers.iter().map(|l| l.scans).collect();
    let lost: u64 = lasers.iter().map(|l| l.lost_scans).sum();
    let (min_gap, final_speed) = match &source {
        Source::Sim(s) => (Some(s.min_gap_m), Some(s.vehicle.speed_mps)),
        Source::Stored(_) => (None, None),
    };
    for (i, (s, e)) in scans.iter().zip(&laser_errors).enumerate() {
        writeln!(
            out,
            "laser{i}: scans={s} crc_errors={} malformed={} resyncs={} reconnects={}",
            e[0], e[1], e[2], e[3]
        )?;
    }
    writeln!(
        out,
        "bus: frames_out={} tx_dropped={} lost_scans={lost}{}{}",
        output.len(),
        counts.to_tx_counts().dropped,
        final_speed.map_or(String::new(), |v| format!(" final_speed_mps={v:.2}")),
        bytes_identical.map_or(String::new(), |b| format!(
            " channel_bytes={}",
            if b { "identical" } else { "differ" }
        )),
    )?;
    for l in lasers {
        l.stop();
    }
    can.drain();
    Ok(Summary {
        name: m.name.clone(),
        cycles,
        detection: (truth_total > 0).then(|| truth_detected as f64 / truth_total as f64),
        recognition: (truth_detected > 0).then(|| truth_recognised as f64 / truth_detected as f64),
        score: Score {
            truth: truth_total,
            detected: truth_detected,
            recognised: truth_recognised,
            effective_detected: eff_detected,
            effective_recognised: eff_recognised,
            reports,
            class_changes,
        },
        ms_per_frame,
        brake_events,
        min_gap_m: min_gap,
        latency_us: lat,
        golden,
        allocations_after_start: allocations,
        missing_expectations: missing,
        lost_scans: lost,
        scans,
        laser_errors,
        tx_dropped: counts.to_tx_counts().dropped,
        frames_out: output.len() as u64,
        final_speed_mps: final_speed,
        bytes_identical,
        cycle_us: cyc,
        overruns,
        points,
        can_rx,
        can_rx_e2e_errors: can_rx_e2e,
        brake_cycles,
        latencies_us: latencies,
        cycle_times_us: cycle_times,
        output,
    })
}

/// The scenario `run` replays when given no argument: `hil/scenarios/urban_stop_pedestrian`,
/// embedded in the binary.
pub const DEFAULT_SCENARIO: &str = "urban_stop_pedestrian";

const DEFAULT_FILES: &[(&str, &[u8])] = &[
    (
        "manifest.toml",
        include_bytes!("../../../hil/scenarios/urban_stop_pedestrian/manifest.toml"),
    ),
    (
        "laser0.chan",
        include_bytes!("../../../hil/scenarios/urban_stop_pedestrian/laser0.chan"),
    ),
    (
        "vehicle_can.log",
        include_bytes!("../../../hil/scenarios/urban_stop_pedestrian/vehicle_can.log"),
    ),
    (
        "truth.txt",
        include_bytes!("../../../hil/scenarios/urban_stop_pedestrian/truth.txt"),
    ),
    (
        "golden.log",
        include_bytes!("../../../hil/scenarios/urban_stop_pedestrian/golden.log"),
    ),
];

/// `run` with no argument: writes the embedded default scenario to a temporary folder and
/// replays it through the real byte paths, one line per cycle (obstacles and classes, brake
/// with distance and TTC, speed, cycle time), brake events, then the `replay:` line and, last,
/// the task's `summary:` line.
///
/// # Errors
/// As [`replay`]; the temporary folder cannot be written.
pub fn run_default(out: &mut dyn Write) -> Result<ExitCode> {
    let dir = std::env::temp_dir().join(format!("ugv-default-scenario-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    for (name, bytes) in DEFAULT_FILES {
        std::fs::write(dir.join(name), bytes).with_context(|| format!("writing {name}"))?;
    }
    let opts = Options {
        verbose: true,
        ..Options::default()
    };
    let r = replay(&dir, &opts, out);
    let _ = std::fs::remove_dir_all(&dir);
    let s = r?;
    writeln!(out, "{}", summary_line(&s))?;
    writeln!(out, "{}", task_summary_line(&s))?;
    Ok(if s.golden == GoldenState::Mismatch {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// The scenario folders (with a `manifest.toml`) directly under `root`, sorted.
///
/// # Errors
/// `root` cannot be read.
pub fn scenario_dirs(root: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root)
        .with_context(|| format!("reading {}", root.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("manifest.toml").is_file())
        .collect();
    v.sort();
    Ok(v)
}

/// What `replay --all` adds up over its scenarios.
#[derive(Debug, Clone, Default)]
pub struct Total {
    /// Scenarios replayed.
    pub scenarios: usize,
    /// Cycles over all.
    pub cycles: u64,
    /// Pooled truth counts.
    pub score: Score,
    /// Every cycle's wall time (µs, sorted).
    pub cycle_times_us: Vec<u64>,
    /// Every latency (µs, sorted).
    pub latencies_us: Vec<u64>,
    /// Scenarios whose golden log did not match.
    pub golden_mismatches: usize,
    /// Scenarios with an unmet expectation or differing channel bytes.
    pub failed_checks: usize,
    /// Allocations after start over all (None: not counted).
    pub allocations_after_start: Option<u64>,
}

impl Total {
    /// Adds one replay.
    pub fn add(&mut self, s: &Summary) {
        self.scenarios += 1;
        self.cycles += s.cycles;
        self.score.add(&s.score);
        self.cycle_times_us.extend_from_slice(&s.cycle_times_us);
        self.cycle_times_us.sort_unstable();
        self.latencies_us.extend_from_slice(&s.latencies_us);
        self.latencies_us.sort_unstable();
        self.golden_mismatches += usize::from(s.golden == GoldenState::Mismatch);
        self.failed_checks +=
            usize::from(!s.missing_expectations.is_empty() || s.bytes_identical == Some(false));
        self.allocations_after_start = match (self.scenarios, self.allocations_after_start) {
            (1, _) => s.allocations_after_start,
            (_, Some(a)) => s.allocations_after_start.map(|b| a + b),
            (_, None) => None,
        };
    }

    /// Mean cycle wall time (ms).
    pub fn ms_per_frame(&self) -> Option<f64> {
        (!self.cycle_times_us.is_empty()).then(|| {
            self.cycle_times_us.iter().sum::<u64>() as f64 / self.cycle_times_us.len() as f64 * 1e-3
        })
    }

    /// Latency p50 / p99 / max (µs).
    pub fn latency_us(&self) -> [u64; 3] {
        [
            percentile(&self.latencies_us, 0.5),
            percentile(&self.latencies_us, 0.99),
            self.latencies_us.last().copied().unwrap_or(0),
        ]
    }
}

/// The `replay-total:` line of `replay --all`.
pub fn total_line(t: &Total) -> String {
    let l = t.latency_us();
    format!(
        "replay-total: scenarios={} cycles={} detection={} recognition={} effective_detection={} effective_recognition={} ms_per_frame={} latency_p50_us={} latency_p99_us={} latency_max_us={} golden_mismatches={} allocations_after_start={} class_changes={}",
        t.scenarios,
        t.cycles,
        fmt_opt(t.score.detection()),
        fmt_opt(t.score.recognition()),
        fmt_opt(t.score.effective_detection()),
        fmt_opt(t.score.effective_recognition()),
        t.ms_per_frame().map_or("n/a".into(), |m| format!("{m:.3}")),
        l[0],
        l[1],
        l[2],
        t.golden_mismatches,
        t.allocations_after_start
            .map_or("n/a".into(), |k| k.to_string()),
        fmt_opt(t.score.class_change_rate()),
    )
}

fn pct(v: Option<f64>) -> String {
    v.map_or("n/a".into(), |x| format!("{:.1} %", x * 100.0))
}

fn table_row(
    name: &str,
    cycles: u64,
    sc: &Score,
    ms: Option<f64>,
    lat: [u64; 3],
    golden: &str,
) -> String {
    format!(
        "| {name} | {cycles} | {} | {} | {} | {} | {} | {} | {} / {} / {} | {golden} |",
        sc.truth,
        pct(sc.detection()),
        pct(sc.effective_detection()),
        pct(sc.effective_recognition()),
        pct(sc.recognition()),
        ms.map_or("n/a".into(), |m| format!("{m:.2}")),
        lat[0],
        lat[1],
        lat[2],
    )
}

/// `replay --all ROOT`: every scenario folder under `root`, each with its `replay:` line,
/// then a Markdown table of the scores per scenario and pooled, and the `replay-total:` line
/// last. Exit 1 when a golden log does not match or a check fails.
///
/// # Errors
/// As [`replay`]; `root` holds no scenario.
pub fn replay_all(root: &Path, opts: &Options, out: &mut dyn Write) -> Result<ExitCode> {
    let dirs = scenario_dirs(root)?;
    if dirs.is_empty() {
        return Err(anyhow!(
            "{}: no scenario folder (with manifest.toml)",
            root.display()
        ));
    }
    let mut total = Total::default();
    let mut rows = Vec::new();
    for d in &dirs {
        let s = replay(d, opts, out)?;
        writeln!(out, "{}", summary_line(&s))?;
        rows.push(table_row(
            &s.name,
            s.cycles,
            &s.score,
            s.ms_per_frame,
            s.latency_us,
            s.golden.name(),
        ));
        total.add(&s);
    }
    writeln!(out)?;
    writeln!(out, "| scenario | cycles | truth obstacles (Σ cycles) | detection | effective detection | effective recognition | recognition (bus) | ms per frame | latency p50 / p99 / max (µs) | golden |")?;
    writeln!(
        out,
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    )?;
    for r in &rows {
        writeln!(out, "{r}")?;
    }
    let mismatches = format!("{} mismatch(es)", total.golden_mismatches);
    writeln!(
        out,
        "{}",
        table_row(
            "**total**",
            total.cycles,
            &total.score,
            total.ms_per_frame(),
            total.latency_us(),
            &mismatches,
        )
    )?;
    writeln!(out)?;
    writeln!(out, "{}", total_line(&total))?;
    Ok(if total.golden_mismatches > 0 || total.failed_checks > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// Class name of a DBC class code.
pub fn class_name(code: ObjectClass) -> &'static str {
    match code {
        ObjectClass::Car => "car",
        ObjectClass::Pedestrian => "pedestrian",
        ObjectClass::Cyclist => "cyclist",
        ObjectClass::OtherVehicle => "other_vehicle",
        ObjectClass::Rock => "rock",
        ObjectClass::Trunk => "trunk",
        ObjectClass::Shrub => "shrub",
        ObjectClass::Water => "water",
        ObjectClass::Other => "other",
        ObjectClass::Undecided => "undecided",
        ObjectClass::Unknown(_) => "unknown",
    }
}

/// Entry point.
///
/// # Errors
/// As [`replay`].
pub fn main(args: &[String]) -> Result<ExitCode> {
    let a = match super::parse_args::<Args>("replay", args) {
        Ok(a) => a,
        Err(code) => return Ok(code),
    };
    let opts = Options {
        realtime: a.realtime,
        update_golden: a.update_golden,
        candump: a.candump,
        verbose: a.verbose,
        render: None,
        laser_only: a.laser_only,
        class_alpha: a.class_alpha,
        emergency_shortfall: a.emergency_shortfall,
        no_known_ground: a.no_known_ground,
        no_ground_memory: a.no_ground_memory,
    };
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    if a.all {
        return replay_all(&a.dir, &opts, &mut out);
    }
    let s = replay(&a.dir, &opts, &mut out)?;
    writeln!(out, "{}", summary_line(&s))?;
    let bad = s.golden == GoldenState::Mismatch
        || !s.missing_expectations.is_empty()
        || s.bytes_identical == Some(false);
    Ok(if bad {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}
