//! `ugv-perception scan-dump FILE`: print the scans of a SICK recording.
//!
//! Reads any recording [`crate::tools::recording`] knows (pcapng, SICK emulator JSON,
//! telegram text, CoLa binary records, raw serial or socket dumps), pushes the device's bytes
//! through the real wire framers and decoders, and prints per scan: counters, device time,
//! announced and measured frequency, point count, echoes, layer and the first points. It ends
//! with exactly one line
//!
//! ```text
//! scans=N points=M errors=E duplicates=D
//! ```
//!
//! N counts distinct scans (a scan seen again with the same serial, layer, scan counter and
//! telegram counter is a duplicate, D); M is the number of measurement directions summed over
//! the distinct scans (points per echo); E counts framing error runs (a bad length, checksum,
//! malformed or oversized frame and the resynchronisation attempts inside it count once) plus
//! telegrams that framed correctly but failed to decode, plus one per stream that ends inside
//! a telegram (bytes left in the framer) and one for a pcapng cut inside a block: a cut
//! recording never looks clean. `sFA` device errors are printed
//! but are not parse errors. This last line is a contract other tools rely on.
//!
//! `scan-dump --bench [FILE...]` measures the parse cost per telegram instead (see
//! [`bench`]).

use std::collections::HashSet;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Result};
use clap::Parser;

use crate::tools::recording::{self, Chunk, Direction, Protocol, Recording};
use crate::wire::cola::{self, ColaA, ColaB, Framing};
use crate::wire::framer::{Event, Format, Framer, FramerStats};
use crate::wire::lms2xx::{self, Lms2xx, ValueMode};
use crate::wire::scan::{Scan, Source, ANGLE_UNITS_PER_DEG};

#[derive(Parser, Debug)]
#[command(
    name = "ugv-perception scan-dump",
    about = "Print the scans of a SICK recording"
)]
struct Args {
    /// Recording: .pcapng, SICK emulator .json, .telegrams.txt, .cola.bin or a raw byte dump.
    files: Vec<PathBuf>,
    /// Print only the header lines and the summary.
    #[arg(long, short)]
    quiet: bool,
    /// Print at most this many scan lines.
    #[arg(long)]
    limit: Option<usize>,
    /// How many first points to print per scan.
    #[arg(long, default_value_t = 3)]
    first: usize,
    /// LMS2xx measuring mode of raw serial dumps: 13-fields, 13-abc, 13-reflector,
    /// 14-fields, 14-reflector, 15-field, 15-reflector, 16. Default: the mode the device's
    /// configuration reply (`F4`, `F7`) in the recording states, 13-fields before one.
    #[arg(long)]
    lms2xx_mode: Option<String>,
    /// Benchmark the parse cost per telegram instead of printing (default: the recordings in
    /// ../shared/data/sick).
    #[arg(long)]
    bench: bool,
    /// Benchmark rounds over every telegram.
    #[arg(long, default_value_t = 30)]
    rounds: usize,
}

/// Parse an LMS2xx measuring-mode name.
///
/// # Errors
/// An unknown name.
pub fn parse_value_mode(s: &str) -> Result<ValueMode> {
    Ok(match s {
        "13-fields" => ValueMode::Range13FieldsDazzle,
        "13-abc" => ValueMode::Range13FieldsAbc,
        "13-reflector" => ValueMode::Range13Reflector,
        "14-fields" => ValueMode::Range14Fields,
        "14-reflector" => ValueMode::Range14Reflector,
        "15-field" => ValueMode::Range15Field,
        "15-reflector" => ValueMode::Range15Reflector,
        "16" => ValueMode::Range16,
        other => bail!("unknown LMS2xx mode `{other}`"),
    })
}

/// Totals of a dump.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Summary {
    /// Distinct scans.
    pub scans: u64,
    /// Points per echo summed over the distinct scans.
    pub points: u64,
    /// Framing error runs plus telegrams that failed to decode.
    pub errors: u64,
    /// Scans seen again (same serial, layer, scan and telegram counter).
    pub duplicates: u64,
    /// Frames the framers returned (device → host).
    pub frames: u64,
    /// Frames that were valid messages other than scans.
    pub other_messages: u64,
    /// `sFA` device error answers.
    pub device_errors: u64,
    /// LMS2xx ACK / NAK bytes.
    pub acks: u64,
    /// Bytes the framers dropped (garbage included).
    pub dropped_bytes: u64,
    /// Bytes left in a framer when its stream ended (a telegram cut short), over all streams.
    pub leftover_bytes: u64,
}

impl Summary {
    /// The contract line `scans=N points=M errors=E duplicates=D`.
    pub fn line(&self) -> String {
        format!(
            "scans={} points={} errors={} duplicates={}",
            self.scans, self.points, self.errors, self.duplicates
        )
    }
}

/// One decoded scan handed to the dump's callback.
pub struct ScanEventInfo<'a> {
    /// The scan.
    pub scan: &'a Scan,
    /// True when this scan was seen before.
    pub duplicate: bool,
    /// Recording time of the chunk that completed it (s).
    pub t_s: f64,
}

/// Everything except the scans themselves, reported through the callback.
pub enum Note<'a> {
    /// A scan.
    Scan(ScanEventInfo<'a>),
    /// A telegram failed to decode.
    DecodeError {
        /// Recording time (s).
        t_s: f64,
        /// What went wrong.
        what: String,
    },
    /// The device answered `sFA`.
    DeviceError {
        /// Recording time (s).
        t_s: f64,
        /// Error code.
        code: u16,
    },
}

fn add_stats(s: &mut Summary, f: FramerStats) {
    s.errors += f.error_runs;
    s.acks += f.acks + f.naks;
    s.dropped_bytes += f.dropped_bytes;
}

/// Push every device → host chunk of `rec` through the framers and decoders, calling `note`
/// for each scan and problem, and return the totals.
pub fn process(rec: &Recording, mode: ValueMode, note: impl FnMut(Note<'_>)) -> Summary {
    process_inner(rec, mode, true, note)
}

/// [`process`] starting with `mode` for LMS2xx values, then following the measuring mode
/// of every configuration reply (`F4`, `F7`) the device sent.
pub fn process_following_config(
    rec: &Recording,
    mode: ValueMode,
    note: impl FnMut(Note<'_>),
) -> Summary {
    process_inner(rec, mode, false, note)
}

fn process_inner(
    rec: &Recording,
    mode: ValueMode,
    mode_fixed: bool,
    mut note: impl FnMut(Note<'_>),
) -> Summary {
    let mut summary = Summary::default();
    let mut seen: HashSet<(u32, i16, u16, u16)> = HashSet::new();
    let mut scan = Box::new(Scan::new());
    let mut storage = vec![0u8; cola::MAX_FRAME_LEN];
    let device: Vec<&Chunk> = rec
        .chunks
        .iter()
        .filter(|c| c.direction == Direction::DeviceToHost)
        .collect();
    let mut streams: Vec<u32> = device.iter().map(|c| c.stream).collect();
    streams.dedup();
    let mut done = HashSet::new();
    for stream in streams {
        if !done.insert(stream) {
            continue;
        }
        let chunks: Vec<&Chunk> = device
            .iter()
            .copied()
            .filter(|c| c.stream == stream)
            .collect();
        let Some(first) = chunks.first() else {
            continue;
        };
        let mut ctx = Ctx {
            summary: &mut summary,
            seen: &mut seen,
            scan: &mut scan,
            mode,
            mode_fixed,
            note: &mut note,
        };
        let (stats, leftover) = match first.protocol {
            Protocol::ColaA => run::<ColaA>(&chunks, &mut storage, &mut ctx),
            Protocol::ColaB => run::<ColaB>(&chunks, &mut storage, &mut ctx),
            Protocol::Lms2xx => run::<Lms2xx>(&chunks, &mut storage, &mut ctx),
        };
        add_stats(&mut summary, stats);
        if leftover > 0 {
            summary.errors += 1;
            summary.leftover_bytes += leftover as u64;
            note(Note::DecodeError {
                t_s: chunks.last().map_or(0.0, |c| c.t_s),
                what: format!(
                    "stream {stream} ends inside a telegram: {leftover} bytes never completed"
                ),
            });
        }
    }
    if rec.stats.truncated_bytes > 0 {
        summary.errors += 1;
        note(Note::DecodeError {
            t_s: rec.chunks.last().map_or(0.0, |c| c.t_s),
            what: format!(
                "recording cut inside a pcapng block: {} bytes after the last complete block",
                rec.stats.truncated_bytes
            ),
        });
    }
    summary
}

struct Ctx<'c, N: FnMut(Note<'_>)> {
    summary: &'c mut Summary,
    seen: &'c mut HashSet<(u32, i16, u16, u16)>,
    scan: &'c mut Scan,
    mode: ValueMode,
    mode_fixed: bool,
    note: &'c mut N,
}

trait Decode: Format {
    fn decode<N: FnMut(Note<'_>)>(frame: &[u8], t_s: f64, ctx: &mut Ctx<'_, N>);
}

fn scan_done<N: FnMut(Note<'_>)>(t_s: f64, ctx: &mut Ctx<'_, N>, dedup: bool) {
    let h = &ctx.scan.header;
    let key = (
        h.serial,
        h.layer_angle_cdeg,
        h.scan_counter,
        h.telegram_counter,
    );
    let duplicate = dedup && !ctx.seen.insert(key);
    if duplicate {
        ctx.summary.duplicates += 1;
    } else {
        ctx.summary.scans += 1;
        ctx.summary.points += ctx.scan.len() as u64;
    }
    (ctx.note)(Note::Scan(ScanEventInfo {
        scan: ctx.scan,
        duplicate,
        t_s,
    }));
}

fn decode_cola<N: FnMut(Note<'_>)>(framing: Framing, frame: &[u8], t_s: f64, ctx: &mut Ctx<'_, N>) {
    match cola::decode_frame(framing, frame, ctx.scan) {
        Ok(true) => scan_done(t_s, ctx, true),
        Ok(false) => ctx.summary.other_messages += 1,
        Err(cola::Error::Device(code)) => {
            ctx.summary.device_errors += 1;
            (ctx.note)(Note::DeviceError { t_s, code });
        }
        Err(e) => {
            ctx.summary.errors += 1;
            (ctx.note)(Note::DecodeError {
                t_s,
                what: format!("{e}"),
            });
        }
    }
}

impl Decode for ColaA {
    fn decode<N: FnMut(Note<'_>)>(frame: &[u8], t_s: f64, ctx: &mut Ctx<'_, N>) {
        decode_cola(Framing::A, frame, t_s, ctx);
    }
}

impl Decode for ColaB {
    fn decode<N: FnMut(Note<'_>)>(frame: &[u8], t_s: f64, ctx: &mut Ctx<'_, N>) {
        decode_cola(Framing::B, frame, t_s, ctx);
    }
}

impl Decode for Lms2xx {
    fn decode<N: FnMut(Note<'_>)>(frame: &[u8], t_s: f64, ctx: &mut Ctx<'_, N>) {
        let r = lms2xx::TelegramRepr::parse_bytes(frame);
        match r {
            Ok(t) if t.command == lms2xx::command::SCAN_REPLY => {
                match lms2xx::decode_scan(&t, ctx.mode, ctx.scan) {
                    Ok(()) => {
                        // Only telegrams with real-time indices can be told apart.
                        let has_index = t.data.len()
                            > 2 + 2 * lms2xx::CountWord(u16::from_le_bytes([
                                t.data.first().copied().unwrap_or(0),
                                t.data.get(1).copied().unwrap_or(0),
                            ]))
                            .count()
                                + 1;
                        scan_done(t_s, ctx, has_index);
                    }
                    Err(e) => {
                        ctx.summary.errors += 1;
                        (ctx.note)(Note::DecodeError {
                            t_s,
                            what: format!("B0: {e}"),
                        });
                    }
                }
            }
            Ok(t) => {
                ctx.summary.other_messages += 1;
                // The configuration block: F4 data (then status), F7 status-ok byte + block.
                let block = match t.command {
                    0xF4 => Some(t.data),
                    0xF7 => t.data.get(1..),
                    _ => None,
                };
                let byte = block.and_then(|b| b.get(lms2xx::CONFIG_MODE_OFFSET));
                if let (false, Some(m)) = (
                    ctx.mode_fixed,
                    byte.and_then(|&b| ValueMode::from_config_byte(b)),
                ) {
                    ctx.mode = m;
                }
            }
            Err(e) => {
                ctx.summary.errors += 1;
                (ctx.note)(Note::DecodeError {
                    t_s,
                    what: format!("{e}"),
                });
            }
        }
    }
}

/// Frames one stream; returns the framer's counters and the bytes left in it at the end.
fn run<F: Decode>(
    chunks: &[&Chunk],
    storage: &mut [u8],
    ctx: &mut Ctx<'_, impl FnMut(Note<'_>)>,
) -> (FramerStats, usize) {
    let mut fr = Framer::<F>::new(storage);
    for c in chunks {
        let mut rest = c.bytes.as_slice();
        loop {
            let n = fr.push(rest);
            rest = &rest[n..];
            while let Some(ev) = fr.next_event() {
                if let Event::Frame(f) = ev {
                    ctx.summary.frames += 1;
                    F::decode(f, c.t_s, ctx);
                }
            }
            if rest.is_empty() {
                break;
            }
        }
    }
    (fr.stats(), fr.buffered())
}

fn deg(a: i32) -> f64 {
    f64::from(a) / f64::from(ANGLE_UNITS_PER_DEG)
}

fn source_name(s: Source) -> &'static str {
    match s {
        Source::None => "-",
        Source::Lms2xx => "LMS2xx",
        Source::ColaA => "CoLa-A",
        Source::ColaB => "CoLa-B",
    }
}

/// Entry point of the subcommand.
///
/// # Errors
/// Bad arguments, unreadable or malformed recording containers.
pub fn main(args: &[String]) -> Result<ExitCode> {
    let args =
        Args::try_parse_from(std::iter::once("scan-dump".to_string()).chain(args.iter().cloned()))?;
    if args.bench {
        return bench::main(&args.files, args.rounds);
    }
    let mode = match &args.lms2xx_mode {
        Some(m) => Some(parse_value_mode(m)?),
        None => None,
    };
    let [file] = args.files.as_slice() else {
        bail!("scan-dump needs exactly one FILE (see --help)");
    };
    let rec = recording::read(file)?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let st = rec.stats;
    writeln!(
        out,
        "file: {} ({:?}, {} records, {} TCP segments, {} retransmitted segments dropped, {} duplicate bytes, {} reordered, {} gaps)",
        file.display(),
        rec.container,
        st.records,
        st.segments,
        st.retransmitted_segments,
        st.duplicate_bytes,
        st.reordered_segments,
        st.gaps
    )?;
    let mut devices: HashSet<u32> = HashSet::new();
    let mut printed = 0usize;
    let mut last_dev_time: Option<(u32, u32)> = None;
    let limit = if args.quiet {
        0
    } else {
        args.limit.unwrap_or(usize::MAX)
    };
    let mut io_err: Option<std::io::Error> = None;
    let note = |n: Note<'_>| {
        let r = (|| -> std::io::Result<()> {
            match n {
                Note::Scan(ev) => {
                    let s = ev.scan;
                    let h = &s.header;
                    if devices.insert(h.serial) {
                        writeln!(
                            out,
                            "device: serial {:#X} number {} version {} via {} status {:02X} {:02X}",
                            h.serial,
                            h.device_number,
                            h.version,
                            source_name(h.source),
                            h.device_status[0],
                            h.device_status[1]
                        )?;
                    }
                    // Measured frequency from the device clock between consecutive scans of a layer.
                    let measured = match last_dev_time {
                        Some((prev, layers)) if h.time_since_startup_us > prev => {
                            let dt = f64::from(h.time_since_startup_us - prev) * 1e-6;
                            format!("{:.2} Hz", 1.0 / dt / f64::from(layers.max(1)))
                        }
                        _ => "-".to_string(),
                    };
                    if !ev.duplicate {
                        last_dev_time = Some((h.time_since_startup_us, 1));
                    }
                    if printed < limit {
                        printed += 1;
                        let mut first = String::new();
                        for i in 0..args.first.min(s.len()) {
                            let r = s.ranges_mm(0).get(i).copied().unwrap_or(0);
                            let a = s.angles().get(i).copied().unwrap_or(0);
                            first.push_str(&format!(
                                " {:.3}°:{:.3}m",
                                deg(a),
                                f64::from(r) / 1000.0
                            ));
                        }
                        writeln!(
                            out,
                            "t={:.6}s scan {} tel {} dev_t={}us {:.2}Hz(announced) {}(between telegrams) {} pts x{} echo{} rssi{} layer {:+.2}° {:.3}..{:.3}° step {:.4}°{} first:{}",
                            ev.t_s,
                            h.scan_counter,
                            h.telegram_counter,
                            h.time_since_startup_us,
                            s.frequency_hz(),
                            measured,
                            s.len(),
                            s.echoes(),
                            if s.echoes() == 1 { "" } else { "es" },
                            s.reflectivity_echoes(),
                            f64::from(h.layer_angle_cdeg) / 100.0,
                            deg(h.start_angle),
                            deg(h.start_angle.saturating_add(h.angle_step.saturating_mul(s.len().saturating_sub(1) as i32))),
                            deg(h.angle_step),
                            if ev.duplicate { " DUPLICATE" } else { "" },
                            first
                        )?;
                    }
                }
                Note::DecodeError { t_s, what } => {
                    writeln!(out, "t={t_s:.6}s decode error: {what}")?
                }
                Note::DeviceError { t_s, code } => {
                    writeln!(out, "t={t_s:.6}s device error sFA {code}")?
                }
            }
            Ok(())
        })();
        if let Err(e) = r {
            io_err.get_or_insert(e);
        }
    };
    let summary = match mode {
        Some(m) => process(&rec, m, note),
        None => process_following_config(&rec, ValueMode::Range13FieldsDazzle, note),
    };
    if let Some(e) = io_err {
        return Err(e.into());
    }
    writeln!(
        out,
        "frames={} other_messages={} device_errors={} ack_nak={} dropped_bytes={} leftover_bytes={} truncated_bytes={}",
        summary.frames,
        summary.other_messages,
        summary.device_errors,
        summary.acks,
        summary.dropped_bytes,
        summary.leftover_bytes,
        rec.stats.truncated_bytes
    )?;
    writeln!(out, "{}", summary.line())?;
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

/// `scan-dump --bench`: parse cost per telegram.
///
/// For every recording, every device `LMDscandata` frame is decoded `rounds` times
/// ([`cola::decode_frame`]: checksum, message split, full decode into a [`Scan`]), each decode
/// timed on its own with [`Instant`]; CoLa-B recordings are also transcoded to CoLa-A
/// ([`cola::transcode_scandata_b_to_a`]) and timed the same way. Prints p50 / p99 / max per
/// recording and framing against the targets (CoLa-B < 10 µs, CoLa-A < 30 µs).
pub mod bench {
    use super::*;

    /// Default recordings: one per device, in `../shared/data/sick`.
    pub const DEFAULT_FILES: &[&str] = &[
        "20210302_lms511.pcapng.json",
        "20210125-tim781s-scandata.pcapng.json",
        "20210722_143600_ros2_mrs1104_sick_scan_xd.pcapng.json",
        "mrs1xxx_test01_tcp_data.json",
        "20210302_lms111.pcapng.json",
        "mrs1000.txt",
    ];

    /// Percentiles of one benchmark run (µs).
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct Figures {
        /// Median.
        pub p50_us: f64,
        /// 99th percentile.
        pub p99_us: f64,
        /// Maximum.
        pub max_us: f64,
        /// Samples.
        pub samples: usize,
    }

    /// Percentiles of a sample of durations in ns.
    pub fn figures(mut ns: Vec<u64>) -> Figures {
        ns.sort_unstable();
        let at = |q: f64| -> f64 {
            if ns.is_empty() {
                return 0.0;
            }
            let i = ((ns.len() as f64 - 1.0) * q).round() as usize;
            ns[i.min(ns.len() - 1)] as f64 / 1000.0
        };
        Figures {
            p50_us: at(0.5),
            p99_us: at(0.99),
            max_us: at(1.0),
            samples: ns.len(),
        }
    }

    /// Mean µs per telegram of the whole path: the frames concatenated into one stream, pushed
    /// through a [`Framer`] in 1460-byte pieces (one TCP segment), every frame decoded.
    pub fn time_stream<F: Format>(framing: Framing, frames: &[Vec<u8>], rounds: usize) -> f64 {
        let stream: Vec<u8> = frames.iter().flatten().copied().collect();
        let mut storage = vec![0u8; cola::MAX_FRAME_LEN];
        let mut scan = Box::new(Scan::new());
        let mut decoded = 0usize;
        let t = Instant::now();
        for _ in 0..rounds.max(1) {
            let mut fr = Framer::<F>::new(&mut storage);
            for piece in stream.chunks(1460) {
                let mut rest = piece;
                while !rest.is_empty() {
                    let n = fr.push(rest);
                    rest = &rest[n..];
                    while let Some(ev) = fr.next_event() {
                        if let Event::Frame(f) = ev {
                            decoded +=
                                usize::from(cola::decode_frame(framing, f, &mut scan) == Ok(true));
                        }
                    }
                }
            }
        }
        t.elapsed().as_secs_f64() * 1e6 / decoded.max(1) as f64
    }

    /// Time `rounds` decodes of each frame.
    pub fn time_frames(
        framing: Framing,
        frames: &[Vec<u8>],
        rounds: usize,
    ) -> Result<(Figures, usize)> {
        let mut scan = Box::new(Scan::new());
        let mut ns = Vec::with_capacity(frames.len() * rounds);
        let mut points = 0;
        for f in frames {
            if !cola::decode_frame(framing, f, &mut scan).map_err(|e| anyhow::anyhow!("{e}"))? {
                bail!("not a scan telegram");
            }
            points = points.max(scan.len());
        }
        for _ in 0..rounds {
            for f in frames {
                let t = Instant::now();
                let r = cola::decode_frame(framing, std::hint::black_box(f), &mut scan);
                let d = t.elapsed();
                std::hint::black_box(&r);
                ns.push(d.as_nanos() as u64);
            }
        }
        Ok((figures(ns), points))
    }

    fn data_dir() -> PathBuf {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let d = root.join("../shared/data/sick");
        if d.is_dir() {
            d
        } else {
            root.join("../../shared/data/sick")
        }
    }

    /// Run the benchmark and print the table.
    ///
    /// # Errors
    /// Unreadable recordings.
    pub fn main(files: &[PathBuf], rounds: usize) -> Result<ExitCode> {
        let files: Vec<PathBuf> = if files.is_empty() {
            DEFAULT_FILES.iter().map(|f| data_dir().join(f)).collect()
        } else {
            files.to_vec()
        };
        println!(
            "{:<56} {:<7} {:>6} {:>6} {:>9} {:>9} {:>9} {:>9}  target",
            "recording", "framing", "tgrams", "points", "p50 µs", "p99 µs", "max µs", "stream µs"
        );
        let mut all_ok = true;
        for file in &files {
            let rec = recording::read(file)?;
            let mut a_frames = Vec::new();
            let mut b_frames = Vec::new();
            for c in rec.from_device() {
                let framing = if c.protocol == Protocol::ColaA {
                    Framing::A
                } else {
                    Framing::B
                };
                let Ok(p) = cola::frame_payload(framing, &c.bytes) else {
                    continue;
                };
                let Ok(m) = cola::parse_message(p) else {
                    continue;
                };
                if !m.is_scandata() {
                    continue;
                }
                match framing {
                    Framing::A => a_frames.push(c.bytes.clone()),
                    Framing::B => {
                        b_frames.push(c.bytes.clone());
                        let mut a = vec![0u8; cola::MAX_FRAME_LEN];
                        let n = cola::transcode_scandata_b_to_a(p, &mut a)
                            .map_err(|e| anyhow::anyhow!("{e}"))?;
                        let mut fa = vec![0u8; n + 2];
                        cola::emit_frame(Framing::A, &a[..n], &mut fa)
                            .map_err(|e| anyhow::anyhow!("{e}"))?;
                        a_frames.push(fa);
                    }
                }
            }
            let name = file.file_name().and_then(|n| n.to_str()).unwrap_or("?");
            for (framing, frames, target, label) in [
                (Framing::B, &b_frames, 10.0, "B"),
                (
                    Framing::A,
                    &a_frames,
                    30.0,
                    if b_frames.is_empty() { "A" } else { "A(tr)" },
                ),
            ] {
                if frames.is_empty() {
                    continue;
                }
                let (f, points) = time_frames(framing, frames, rounds)?;
                let stream_us = match framing {
                    Framing::A => time_stream::<ColaA>(framing, frames, rounds),
                    Framing::B => time_stream::<ColaB>(framing, frames, rounds),
                };
                let ok = f.p99_us < target;
                all_ok &= ok;
                println!(
                    "{:<56} {:<7} {:>6} {:>6} {:>9.2} {:>9.2} {:>9.2} {:>9.2}  < {target} µs {}",
                    name,
                    label,
                    frames.len(),
                    points,
                    f.p50_us,
                    f.p99_us,
                    f.max_us,
                    stream_us,
                    if ok { "ok" } else { "MISSED (p99)" }
                );
            }
        }
        println!("A(tr) = the CoLa-B telegrams transcoded to CoLa-A; {rounds} rounds, each decode timed alone;");
        println!(
            "stream = mean per telegram through the framer (1460-byte pieces) and the decoder"
        );
        Ok(if all_ok {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(1)
        })
    }
}
