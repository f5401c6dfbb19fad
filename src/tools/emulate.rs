//! `ugv-perception emulate`: the vehicle's devices on one machine, for `run --config` without
//! hardware — a SICK scanner on TCP and the vehicle's CAN bus on a pseudo-terminal.
//!
//! - **Scanner**: the project's CoLa-B emulator ([`crate::testkit::emulator_cola`]) listens on
//!   `--listen` (default `127.0.0.1:2112`, the port of `config/emulator.toml`) and plays the
//!   scans of a real recording (`--recording`, default the shipped TiM781S capture
//!   `hil/recordings/tim781s_1s.pcapng`) in real time, looped, after the session a driver
//!   sets up (log-in, firmware, start, run, subscribe). A `*.telegrams.txt` recording holds
//!   the recorded host's requests and the device's answers, which are played as recorded;
//!   any other container (pcapng, SICK JSON, …) gives only the device's scans, and the
//!   session's answers are synthesized (and marked so in the emulator's statistics).
//! - **Vehicle bus**: a pseudo-terminal pair; the slave is the task's slcan adapter, reached
//!   through a symbolic link at `--can-link` (default `/tmp/ugv-emulate-can`, the channel of
//!   `config/emulator.toml`). Once the task has opened the channel (`O`), the vehicle sends
//!   `VEH_Motion` every 20 ms (speed `--speed`, E2E counter and CRC) and reads every frame the
//!   task sends.
//!
//! - **LMS2xx** (with `--lms2xx-link PATH`): the project's LMS2xx emulator
//!   ([`crate::testkit::emulator_lms2xx`]) on a pty linked at `PATH`, streaming synthetic
//!   scans at 75 Hz once the task's driver asks for continuous output.
//!
//! It prints `emulate: ready` when all are up, one status line per second, and on SIGINT /
//! SIGTERM (or after `--duration-s`) the last line
//! `emulate: summary: seconds=T connections=C scans_sent=S veh_motion_sent=V frames_from_task=F status_frames=H brake_requests=B sensor_timeout_frames=K`
//! (K: `UGV_Status` frames with the sensor time-out fault; with `--lms2xx-link` the line goes
//! on with ` lms2xx_scans_sent=L`; it ends with ` max_motion_gap_ms=G`, the longest interval
//! between two `VEH_Motion` frames the vehicle side wrote — a starved emulator makes the
//! task's vehicle time-out trip, and this tells the two apart),
//! removes the link and exits 0. A test double: it allocates freely.

use std::collections::BTreeMap;
use std::io::Write;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use clap::Parser;

use crate::io::can::slcan::{self, SlcanLine};
use crate::runtime::rt;
use crate::testkit::emulator_cola::{
    ColaEmuConfig, ColaEmulator, RecFraming, RecordedFrame, Recording,
};
use crate::testkit::emulator_lms2xx::{Lms2xxEmuConfig, Lms2xxEmulator};
use crate::testkit::pty::PtyPair;
use crate::wire::can::e2e::AliveCounter;
use crate::wire::can::messages;

#[derive(Parser, Debug)]
#[command(
    name = "ugv-perception emulate",
    about = "A SICK scanner on TCP (playing a real recording) and the vehicle's slcan bus on a pty, for run --config without hardware"
)]
struct Args {
    /// SICK recording whose scans the scanner plays (pcapng, SICK JSON, *.telegrams.txt, …).
    #[arg(long, default_value = "hil/recordings/tim781s_1s.pcapng")]
    recording: PathBuf,
    /// Address the scanner listens on (CoLa-B).
    #[arg(long, default_value = "127.0.0.1:2112")]
    listen: SocketAddr,
    /// Symbolic link made to the vehicle bus's pty (the task's `[can] channel`).
    #[arg(long, default_value = "/tmp/ugv-emulate-can")]
    can_link: PathBuf,
    /// Vehicle speed in `VEH_Motion` (m/s).
    #[arg(long, default_value_t = 0.0)]
    speed: f32,
    /// Stop after this many seconds (0: run until SIGINT / SIGTERM).
    #[arg(long, default_value_t = 0.0)]
    duration_s: f64,
    /// Also an LMS2xx (the project's emulator, synthetic scans at 75 Hz once the driver
    /// starts continuous output) on a second pty, linked here (a `[[laser]] device`).
    #[arg(long)]
    lms2xx_link: Option<PathBuf>,
}

/// The scanner's recording: a `*.telegrams.txt` as recorded (both directions); otherwise the
/// device's CoLa-B scan telegrams of any container, at their recorded times, behind a
/// synthesized log-in / start / subscribe exchange.
///
/// # Errors
/// The file cannot be read or holds no CoLa-B scan telegram.
pub fn scanner_recording(path: &Path) -> Result<Recording> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    if name.ends_with(".telegrams.txt") {
        return Recording::load_telegrams_txt(path)
            .with_context(|| format!("reading {}", path.display()));
    }
    let rec = super::recording::read(path)?;
    let mut frames = Recording::synthesized_b_startup(b"EMULATED")
        .map_err(|e| anyhow!("synthesizing the CoLa-B start-up: {e}"))?;
    // The device's byte stream (TCP segments cut telegrams anywhere), with the time of the
    // segment each byte came in.
    let mut b = Vec::new();
    let mut seg_end: Vec<(usize, f64)> = Vec::new();
    for c in rec.from_device() {
        b.extend_from_slice(&c.bytes);
        seg_end.push((b.len(), c.t_s));
    }
    let t_at = |end: usize| {
        seg_end
            .iter()
            .find(|(e, _)| *e >= end)
            .map_or(0.0, |(_, t)| *t)
    };
    let mut t0 = None;
    let mut i = 0;
    while i + 9 <= b.len() {
        if b[i..i + 4] != [2, 2, 2, 2] {
            i += 1;
            continue;
        }
        let n = u32::from_be_bytes([b[i + 4], b[i + 5], b[i + 6], b[i + 7]]) as usize;
        if i + 9 + n > b.len() {
            break;
        }
        let frame = &b[i..i + 9 + n];
        if frame[8..].starts_with(b"sSN LMDscandata") {
            let t = t_at(i + 9 + n);
            let t = t - *t0.get_or_insert(t);
            frames.push(RecordedFrame {
                // After the synthesized session.
                t_s: 0.1 + t,
                framing: RecFraming::B,
                from_device: true,
                bytes: frame.to_vec(),
                synthesized: false,
            });
        }
        i += 9 + n;
    }
    let r = Recording { frames };
    if r.scan_indices().is_empty() {
        bail!(
            "{}: no CoLa-B LMDscandata telegram from the device",
            path.display()
        );
    }
    Ok(r)
}

/// What the vehicle side saw.
#[derive(Debug, Default)]
struct Bus {
    opened: bool,
    line: Vec<u8>,
    veh_motion_sent: u64,
    write_timeouts: u64,
    frames_from_task: u64,
    by_name: BTreeMap<&'static str, u64>,
    status_frames: u64,
    sensor_timeout_frames: u64,
    brake_requests: u64,
    last_state: Option<messages::SystemState>,
    /// When the last `VEH_Motion` was written, and the longest interval between two.
    last_motion: Option<Instant>,
    max_motion_gap: Duration,
}

impl Bus {
    fn on_line(&mut self, l: &[u8]) {
        match slcan::parse_line(l) {
            Ok(SlcanLine::Frame(f)) => {
                self.frames_from_task += 1;
                let id = f.id().raw();
                if let Some(def) = messages::by_id(id as u16) {
                    *self.by_name.entry(def.name).or_default() += 1;
                }
                if let Ok((st, _)) = messages::decode::<messages::Status>(&f) {
                    self.status_frames += 1;
                    self.sensor_timeout_frames += u64::from(st.flt_sensor_timeout);
                    self.last_state = Some(st.state);
                }
                if let Ok((b, _)) = messages::decode::<messages::BrakeRequest>(&f) {
                    self.brake_requests += u64::from(b.request);
                }
            }
            _ => {
                // The adapter's commands: `O` opens the channel.
                if l.first() == Some(&b'O') {
                    self.opened = true;
                }
            }
        }
    }

    /// Reads what the task sent (waiting up to `wait`); returns the bytes read.
    fn read(&mut self, pty: &mut PtyPair, wait: Duration) -> Result<usize> {
        let mut buf = [0u8; 4096];
        let n = pty
            .read_master(&mut buf, wait)
            .context("reading the slcan pty")?;
        self.line.extend_from_slice(&buf[..n]);
        while let Some(p) = self.line.iter().position(|&b| b == b'\r' || b == 7) {
            let l: Vec<u8> = self.line.drain(..=p).collect();
            self.on_line(&l[..l.len() - 1]);
        }
        Ok(n)
    }
}

/// Entry point.
///
/// # Errors
/// The recording cannot be read, the address cannot be bound, the pty or the link cannot be
/// made.
pub fn main(args: &[String]) -> Result<ExitCode> {
    let a = match super::parse_args::<Args>("emulate", args) {
        Ok(a) => a,
        Err(code) => return Ok(code),
    };
    rt::install_stop_signals().context("installing the SIGINT / SIGTERM handlers")?;
    let rec = scanner_recording(&a.recording)?;
    let n_scans = rec.scan_indices().len();
    let synthesized = rec.frames.iter().any(|f| f.synthesized);
    let emu = ColaEmulator::start_on(
        a.listen,
        rec,
        ColaEmuConfig {
            time_scale: 1.0,
            repeat: u32::MAX,
        },
    )
    .with_context(|| format!("listening on {}", a.listen))?;
    let mut pty = PtyPair::open().context("openpty for the vehicle bus")?;
    let slave = pty.slave_path().to_path_buf();
    link(&slave, &a.can_link)?;
    let lms = match &a.lms2xx_link {
        Some(l) => {
            let e = Lms2xxEmulator::start(Lms2xxEmuConfig::default())
                .context("openpty for the LMS2xx")?;
            link(e.path(), l)?;
            Some(e)
        }
        None => None,
    };
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    writeln!(
        out,
        "emulate: CoLa-B scanner on {} playing {} ({n_scans} scans, looped in real time{})",
        emu.addr(),
        a.recording.display(),
        if synthesized {
            "; session answers synthesized"
        } else {
            ""
        }
    )?;
    writeln!(
        out,
        "emulate: vehicle bus (slcan) on {}, linked at {}; VEH_Motion {:.2} m/s every 20 ms once the task opens it",
        slave.display(),
        a.can_link.display(),
        a.speed
    )?;
    if let (Some(e), Some(l)) = (&lms, &a.lms2xx_link) {
        writeln!(
            out,
            "emulate: LMS2xx on {}, linked at {}; 75 Hz synthetic scans once the driver starts them",
            e.path().display(),
            l.display()
        )?;
    }
    writeln!(out, "emulate: ready")?;
    out.flush()?;

    let result = serve(&a, &emu, lms.as_ref(), &mut pty, &mut out);
    let _ = std::fs::remove_file(&a.can_link);
    if let Some(l) = &a.lms2xx_link {
        let _ = std::fs::remove_file(l);
    }
    if let Some(e) = lms {
        let _ = e.stop();
    }
    result
}

/// Makes `link` a symbolic link to `target`, replacing an old link (never another file).
fn link(target: &Path, link: &Path) -> Result<()> {
    if std::fs::symlink_metadata(link).is_ok_and(|m| m.file_type().is_symlink()) {
        std::fs::remove_file(link)
            .with_context(|| format!("removing the old link {}", link.display()))?;
    }
    std::os::unix::fs::symlink(target, link)
        .with_context(|| format!("linking {} to {}", link.display(), target.display()))
}

fn serve(
    a: &Args,
    emu: &ColaEmulator,
    lms: Option<&Lms2xxEmulator>,
    pty: &mut PtyPair,
    out: &mut dyn Write,
) -> Result<ExitCode> {
    let t0 = Instant::now();
    let mut bus = Bus::default();
    let mut counter = AliveCounter::new();
    let period = Duration::from_millis(20);
    let mut next_tx = t0;
    let mut next_report = t0 + Duration::from_secs(1);
    let motion = super::run::vehicle_motion(a.speed, 0.0);
    while !rt::stop_requested() {
        let now = Instant::now();
        if a.duration_s > 0.0 && now.duration_since(t0).as_secs_f64() >= a.duration_s {
            break;
        }
        if now >= next_tx {
            next_tx += period;
            if next_tx < now {
                next_tx = now + period;
            }
            if bus.opened {
                let f = messages::encode(&motion, &mut counter);
                let mut line = [0u8; slcan::MAX_LINE];
                let n = slcan::encode_frame(&f, &mut line);
                match pty.write_master_within(&line[..n], period) {
                    Ok(_) => {
                        bus.veh_motion_sent += 1;
                        let sent = Instant::now();
                        if let Some(last) = bus.last_motion {
                            bus.max_motion_gap = bus.max_motion_gap.max(sent - last);
                        }
                        bus.last_motion = Some(sent);
                    }
                    // Nobody reads the bus (the task is not running): drop the frame.
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => bus.write_timeouts += 1,
                    Err(e) => return Err(anyhow!("writing the slcan pty: {e}")),
                }
            }
        }
        let wait = next_tx
            .saturating_duration_since(Instant::now())
            .min(Duration::from_millis(10));
        bus.read(pty, wait)?;
        if Instant::now() >= next_report {
            next_report += Duration::from_secs(1);
            let by: Vec<String> = bus
                .by_name
                .iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect();
            writeln!(
                out,
                "emulate: t={:.0}s connections={} scans_sent={} veh_motion_sent={} frames_from_task={} state={} [{}]",
                t0.elapsed().as_secs_f64(),
                emu.stats.connections.load(Ordering::Relaxed),
                emu.stats.scans_sent.load(Ordering::Relaxed),
                bus.veh_motion_sent,
                bus.frames_from_task,
                bus.last_state.map_or("-".to_string(), |s| format!("{s:?}")),
                by.join(" ")
            )?;
            out.flush()?;
        }
    }
    // What the task sent last is still in the pty: count it.
    while bus.read(pty, Duration::from_millis(20))? > 0 {}
    write!(
        out,
        "emulate: summary: seconds={:.1} connections={} scans_sent={} veh_motion_sent={} frames_from_task={} status_frames={} brake_requests={} sensor_timeout_frames={}",
        t0.elapsed().as_secs_f64(),
        emu.stats.connections.load(Ordering::Relaxed),
        emu.stats.scans_sent.load(Ordering::Relaxed),
        bus.veh_motion_sent,
        bus.frames_from_task,
        bus.status_frames,
        bus.brake_requests,
        bus.sensor_timeout_frames,
    )?;
    if let Some(e) = lms {
        write!(
            out,
            " lms2xx_scans_sent={}",
            e.stats.scans_sent.load(Ordering::Relaxed)
        )?;
    }
    writeln!(out, " max_motion_gap_ms={}", bus.max_motion_gap.as_millis())?;
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testkit::emulator_cola::continue_lap;

    fn fields(b: &[u8]) -> (u16, u16, u32) {
        (
            u16::from_be_bytes([b[34], b[35]]),
            u16::from_be_bytes([b[36], b[37]]),
            u32::from_be_bytes([b[38], b[39], b[40], b[41]]),
        )
    }

    /// Looping the shipped TiM781S capture: the first scan of the second lap follows the
    /// last recorded one (counters +1, device time one scan period later), checksum valid.
    #[test]
    fn a_looped_recording_keeps_counting() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("hil/recordings/tim781s_1s.pcapng");
        let rec = scanner_recording(&path).unwrap();
        let s = rec.scan_indices();
        let n = s.len();
        assert!(n >= 10, "{n} scans");
        let t = |k: usize| rec.frames[s[k]].t_s;
        let period_s = (t(n - 1) - t(0)) * n as f64 / (n - 1) as f64;
        let last = fields(&rec.frames[s[n - 1]].bytes);
        let first = &rec.frames[s[0]];
        let again = continue_lap(first, 1, n, period_s);
        let next = fields(&again);
        assert_eq!(
            (next.0, next.1),
            (last.0.wrapping_add(1), last.1.wrapping_add(1))
        );
        let step_us = next.2.wrapping_sub(last.2);
        assert!((60_000..75_000).contains(&step_us), "{step_us} us");
        let l = again.len() - 1;
        assert_eq!(again[l], again[8..l].iter().fold(0u8, |a, x| a ^ x));
        // Only the counters, the two times and the checksum change.
        let changed: Vec<usize> = (0..l).filter(|&i| again[i] != first.bytes[i]).collect();
        assert!(
            changed.iter().all(|&i| (34..46).contains(&i)),
            "{changed:?}"
        );
        // Lap 0 is the recording itself.
        assert_eq!(continue_lap(first, 0, n, period_s), first.bytes);
    }
}
