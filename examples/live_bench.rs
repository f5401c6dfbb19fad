//! Benchmark of the live task (not a test): `ugv-perception emulate` runs in a child process
//! (this program started again with `--emulate`, which calls the subcommand's own code): its
//! CoLa-B emulator replays the MRS1104 recording of `../shared/data/sick` in real time
//! (looped) on loopback TCP, and with the LMS2xx stream its LMS2xx emulator streams a
//! pushbroom at 75 Hz on a pty. The task runs in this process with a candump backend for
//! `SECONDS` (default 100). Prints the task's summary (its `allocations_after_start` is this
//! process's: the task's threads and this program's loop, which reads `/proc` without
//! allocating; the emulators allocate in their own process), the latency of every scan
//! telegram from its last byte read to its cycle's frames queued and written, with its
//! stages ([`ugv_perception::runtime::task::LatencyReport`]), page faults, the resident
//! memory at 10 % and at the end of the run, the emulator's summary, and the load average
//! before and after.
//!
//! `cargo run --release --example live_bench -- [SECONDS] [both|mrs|lms] [rt|nort] [scan|tick] [nocoalesce]`
//!
//! Defaults: both streams, `realtime = true` (SCHED_FIFO, mlockall, and the emulator process
//! at SCHED_FIFO 20; `nort`: none of it),
//! `trigger = "scan"` (a cycle as soon as a scan arrives; `tick`: every 100 ms), the default
//! `coalesce_us` (`nocoalesce`: 0, a cycle never waits for another laser's due scan).

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ugv_perception::runtime::clock::MonotonicClock;
use ugv_perception::runtime::config::RunConfig;
use ugv_perception::runtime::histogram::Quantiles;

#[global_allocator]
static A: ugv_perception::runtime::alloc::CountingAlloc =
    ugv_perception::runtime::alloc::CountingAlloc;

/// This process's resident memory (KiB), read into a stack buffer: no allocation, so the
/// reads during the run do not enter `allocations_after_start`.
fn rss_kib() -> u64 {
    let mut buf = [0u8; 4096];
    let Ok(mut f) = std::fs::File::open("/proc/self/status") else {
        return 0;
    };
    let mut n = 0;
    while n < buf.len() {
        match f.read(&mut buf[n..]) {
            Ok(0) | Err(_) => break,
            Ok(k) => n += k,
        }
    }
    let s = &buf[..n];
    let key = b"VmRSS:";
    let Some(at) = s.windows(key.len()).position(|w| w == key) else {
        return 0;
    };
    s[at + key.len()..]
        .iter()
        .skip_while(|b| !b.is_ascii_digit())
        .take_while(|b| b.is_ascii_digit())
        .fold(0u64, |v, &b| v * 10 + u64::from(b - b'0'))
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

fn ratio(q: &Quantiles) -> f64 {
    q.p99_us as f64 / q.p50_us.max(1) as f64
}

/// Waits (up to 20 s) for the emulator's `emulate: ready` in `out`; returns its output.
fn wait_ready(out: &Path, child: &mut std::process::Child) -> Result<String, String> {
    let t0 = Instant::now();
    loop {
        let text = std::fs::read_to_string(out).unwrap_or_default();
        if text.lines().any(|l| l == "emulate: ready") {
            return Ok(text);
        }
        if let Ok(Some(s)) = child.try_wait() {
            return Err(format!(
                "the emulator exited ({s}) before it was ready:\n{text}"
            ));
        }
        if t0.elapsed() > Duration::from_secs(20) {
            return Err(format!("the emulator was not ready within 20 s:\n{text}"));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("--emulate") {
        // The child: `ugv-perception emulate`, out of the task's process. With `--fifo P`
        // its threads run at SCHED_FIFO P (they inherit it): the emulated scanners are
        // devices with their own clocks, whose timing should not carry this machine's load.
        let mut rest = &args[1..];
        if let (Some("--fifo"), Some(p)) = (rest.first().map(String::as_str), rest.get(1)) {
            let req = ugv_perception::runtime::rt::RtRequest {
                priority: p.parse().unwrap_or(20),
                cpu: None,
                prefault_stack_bytes: 0,
                lock_memory: false,
            };
            for w in ugv_perception::runtime::rt::enter_realtime(&req) {
                eprintln!("live_bench emulator: {w}; running without it");
            }
            rest = &rest[2..];
        }
        return match ugv_perception::tools::emulate::main(rest) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("live_bench emulator: {e:#}");
                ExitCode::FAILURE
            }
        };
    }
    match bench(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("live_bench: {e}");
            ExitCode::FAILURE
        }
    }
}

fn bench(args: &[String]) -> Result<(), String> {
    let seconds: f64 = args.first().and_then(|s| s.parse().ok()).unwrap_or(100.0);
    let has = |w: &str| args.iter().any(|a| a == w);
    let (mrs, lms_on) = if has("mrs") {
        (true, false)
    } else if has("lms") {
        (false, true)
    } else {
        (true, true)
    };
    let realtime = !has("nort");
    let trigger = if has("tick") { "tick" } else { "scan" };
    let coalesce = if has("nocoalesce") {
        "coalesce_us = 0\n"
    } else {
        ""
    };
    let load0 = loadavg();
    let data = std::env::var_os("UGV_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    let rec = data.join("sick/20210722_143600_ros2_mrs1104_sick_scan_xd.pcapng.json.telegrams.txt");
    if !rec.is_file() {
        return Err(format!(
            "{}: the MRS1104 recording is missing (set UGV_SHARED_DATA)",
            rec.display()
        ));
    }
    let dir = std::env::temp_dir().join(format!("ugv-live-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let (out_path, can_link, lms_link) =
        (dir.join("emulate.out"), dir.join("can"), dir.join("lms"));
    let out = std::fs::File::create(&out_path).map_err(|e| e.to_string())?;
    let err = std::fs::File::create(dir.join("emulate.err")).map_err(|e| e.to_string())?;
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut cmd = Command::new(exe);
    cmd.arg("--emulate");
    if realtime {
        cmd.args(["--fifo", "20"]);
    }
    cmd.arg("--recording")
        .arg(&rec)
        .args(["--listen", "127.0.0.1:0", "--can-link"])
        .arg(&can_link);
    if lms_on {
        cmd.arg("--lms2xx-link").arg(&lms_link);
    }
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
        .map_err(|e| format!("starting the emulator: {e}"))?;
    let text = wait_ready(&out_path, &mut child)?;
    let addr = text
        .lines()
        .find_map(|l| l.strip_prefix("emulate: CoLa-B scanner on "))
        .and_then(|l| l.split_whitespace().next())
        .ok_or("the emulator did not say its address")?
        .to_string();
    let log = dir.join("candump.log");
    let mut lasers = String::new();
    if mrs {
        lasers += &format!(
            "[[laser]]\ndriver = \"cola-b\"\naddress = \"{addr}\"\nmount = {{ x = 1.2, z = 1.6 }}\n"
        );
    }
    if lms_on {
        lasers += &format!(
            "[[laser]]\ndriver = \"lms2xx\"\ndevice = \"{}\"\nmount = {{ x = 1.5, z = 1.8, pitch = 12.0 }}\n",
            lms_link.display()
        );
    }
    let text = format!(
        "{lasers}[can]\nbackend = \"candump\"\nchannel = \"{}\"\n[task]\ncycle_ms = 100\ntrigger = \"{trigger}\"\n{coalesce}realtime = {realtime}\n",
        log.display()
    );
    let cfg = RunConfig::parse(&text).map_err(|e| e.to_string())?;
    println!(
        "live_bench: {seconds} s, streams {}, realtime {realtime}, trigger {trigger}, coalesce_us {}, emulator pid {} (out of process), load average before {load0}",
        match (mrs, lms_on) {
            (true, true) => "MRS1104 + LMS2xx",
            (true, false) => "MRS1104",
            _ => "LMS2xx",
        },
        cfg.task.coalesce_us,
        child.id()
    );
    let start = Instant::now();
    let (rss10, rss_end) = (AtomicU64::new(0), AtomicU64::new(0));
    let stop = || {
        let e = start.elapsed().as_secs_f64();
        if e > seconds * 0.1 && rss10.load(Ordering::Relaxed) == 0 {
            rss10.store(rss_kib(), Ordering::Relaxed);
        }
        if e > seconds * 0.99 && rss_end.load(Ordering::Relaxed) == 0 {
            rss_end.store(rss_kib(), Ordering::Relaxed);
        }
        e >= seconds
    };
    let result = ugv_perception::runtime::task::run(&cfg, Arc::new(MonotonicClock), &stop);
    // SAFETY: SIGTERM to our own child (its pid), a valid signal number.
    #[allow(unsafe_code)]
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
    let t0 = Instant::now();
    while child.try_wait().ok().flatten().is_none() && t0.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(20));
    }
    if child.try_wait().ok().flatten().is_none() {
        let _ = child.kill();
        let _ = child.wait();
    }
    let emu = std::fs::read_to_string(&out_path).unwrap_or_default();
    let _ = std::fs::remove_dir_all(&dir);
    let summary = result.map_err(|e| e.to_string())?;
    println!("{summary}");
    let l = &summary.latency;
    println!("per scan telegram (every telegram a cycle placed):");
    println!("latency scan read -> frames queued:  {}", l.queued);
    println!("latency scan read -> frames written: {}", l.written);
    println!(
        "  wake (receive stamp -> taken by the perception thread): {}",
        l.wake
    );
    println!(
        "  place (taken -> placed in the accumulator):             {}",
        l.place
    );
    println!(
        "  hold (placed -> its cycle's step starts):               {}",
        l.hold
    );
    println!(
        "  due error (|receive stamp - when its period said it was due|): {}",
        l.due_error
    );
    println!("per cycle:");
    println!("  step (step start -> frames encoded): {}", l.step);
    println!("  cycle (placement + step + queued):   {}", l.cycle);
    println!(
        "cycles serving more than one telegram: {}; cycles that waited for a due scan: {} (it came in time in {}); telegrams not sampled: {}",
        l.coalesced_cycles, l.held_cycles, l.held_served, l.unsampled
    );
    println!(
        "page faults in the perception loop: {} minor, {} major, in {} cycles",
        l.minor_faults, l.major_faults, l.cycles_with_faults
    );
    println!(
        "p99/p50 queued {:.2}, written {:.2}",
        ratio(&l.queued),
        ratio(&l.written)
    );
    println!("load average after: {}", loadavg());
    println!(
        "resident memory: {} KiB at 10 % of the run, {} KiB at its end",
        rss10.load(Ordering::Relaxed),
        rss_end.load(Ordering::Relaxed)
    );
    match emu
        .lines()
        .rev()
        .find(|l| l.starts_with("emulate: summary:"))
    {
        Some(s) => println!("{s}"),
        None => println!("emulator: no summary line (its output: {})", emu.trim()),
    }
    Ok(())
}
