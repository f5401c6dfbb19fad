//! The live vehicle task end to end, through the real binary and real byte paths:
//!
//! - the project's CoLa emulator on loopback TCP replays a real recording (the MRS1104 capture
//!   of `../shared/data/sick` when present, else the shipped `hil/recordings/tim781s_1s.pcapng`,
//!   looped, behind a synthesized log-in);
//! - the LMS2xx emulator answers on a pseudo-terminal (a tilted pushbroom laser);
//! - the camera is the off-road scenario's frame file, looped, read by the task's camera thread;
//! - the CAN bus is slcan over a pty pair (a null-modem bridge in this test) with python-can
//!   and cantools as the independent vehicle side (`hil/vehicle_side.py`): it sends
//!   `VEH_Motion` with its own E2E CRC and counter and checks every frame it receives;
//! - `ugv-perception run --config` runs as a subprocess with a generated configuration, gets
//!   SIGINT, must exit 0 within one second and print the `summary:` line last.

use std::fs::File;
use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ugv_perception::testkit::emulator_cola::{
    ColaEmuConfig, ColaEmulator, RecFraming, RecordedFrame, Recording,
};
use ugv_perception::testkit::emulator_lms2xx::{Lms2xxEmuConfig, Lms2xxEmulator};
use ugv_perception::testkit::pty::PtyPair;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn shared_data() -> PathBuf {
    std::env::var_os("UGV_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("../shared/data"))
}

/// The shipped TiM781S capture as an emulator recording: its 16 real scan telegrams, after
/// a synthesized CoLa-B log-in / start / subscribe exchange (the capture has none).
fn shipped_recording() -> Recording {
    let rec =
        ugv_perception::tools::recording::read(&root().join("hil/recordings/tim781s_1s.pcapng"))
            .expect("shipped recording");
    let mut bytes = Vec::new();
    for c in rec.from_device() {
        bytes.extend_from_slice(&c.bytes);
    }
    let mut frames = Recording::synthesized_b_startup(b"V1.00").expect("start-up frames");
    let mut i = 0;
    let mut k = 0;
    while i + 9 <= bytes.len() {
        if bytes[i..i + 4] != [2, 2, 2, 2] {
            i += 1;
            continue;
        }
        let n =
            u32::from_be_bytes([bytes[i + 4], bytes[i + 5], bytes[i + 6], bytes[i + 7]]) as usize;
        if i + 9 + n > bytes.len() {
            break;
        }
        frames.push(RecordedFrame {
            t_s: 0.1 + k as f64 / 15.0,
            framing: RecFraming::B,
            from_device: true,
            bytes: bytes[i..i + 9 + n].to_vec(),
            synthesized: false,
        });
        k += 1;
        i += 9 + n;
    }
    assert_eq!(k, 16, "the shipped capture holds 16 scans");
    Recording { frames }
}

fn recording() -> (Recording, &'static str) {
    let p = shared_data()
        .join("sick/20210722_143600_ros2_mrs1104_sick_scan_xd.pcapng.json.telegrams.txt");
    match Recording::load_telegrams_txt(&p) {
        Ok(r) => (r, "MRS1104 (shared data)"),
        Err(_) => {
            println!("shared MRS1104 recording not found: using hil/recordings/tim781s_1s.pcapng");
            (shipped_recording(), "TiM781S (shipped)")
        }
    }
}

/// Writes `bytes` to a pty master, waiting at most 100 ms for room; the rest is dropped
/// (once python has exited nobody reads its side, and the bridge must not hang).
fn forward(to: &mut File, mut bytes: &[u8]) {
    let end = Instant::now() + Duration::from_millis(100);
    while !bytes.is_empty() && Instant::now() < end {
        match to.write(bytes) {
            Ok(n) => bytes = &bytes[n..],
            Err(_) => std::thread::sleep(Duration::from_micros(200)),
        }
    }
}

/// A null-modem cable between two pty masters. Bytes from our side reach python only after
/// python-can opened the channel (its `O` command: pyserial flushes its input on open) and
/// from the next line start on, so python never sees half a line.
fn bridge(
    mut ours: PtyPair,
    mut theirs: PtyPair,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        let mut opened = false;
        let mut aligned = false;
        let mut from_python = Vec::new();
        while !stop.load(Ordering::Relaxed) {
            let mut moved = false;
            if let Ok(n) = theirs.master().read(&mut buf) {
                if n > 0 {
                    moved = true;
                    if !opened {
                        from_python.extend_from_slice(&buf[..n]);
                        opened = from_python.windows(2).any(|w| w == b"O\r");
                    }
                    forward(ours.master(), &buf[..n]);
                }
            }
            if let Ok(n) = ours.master().read(&mut buf) {
                if n > 0 {
                    moved = true;
                    let mut chunk = &buf[..n];
                    if opened && !aligned {
                        if let Some(p) = chunk.iter().position(|&b| b == b'\r') {
                            chunk = &chunk[p + 1..];
                            aligned = true;
                        }
                    }
                    if opened && aligned && !chunk.is_empty() {
                        forward(theirs.master(), chunk);
                    }
                }
            }
            if !moved {
                std::thread::sleep(Duration::from_micros(300));
            }
        }
    })
}

fn field(summary: &str, k: &str) -> u64 {
    summary
        .split_whitespace()
        .find_map(|kv| kv.strip_prefix(&format!("{k}=")))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{k} missing in {summary}"))
}

#[test]
fn live_task_end_to_end_with_emulators_and_python_can() {
    let (rec, rec_name) = recording();
    let emu = ColaEmulator::start(
        rec,
        ColaEmuConfig {
            time_scale: 1.0,
            repeat: 10_000,
        },
    )
    .expect("CoLa emulator");
    let lms = Lms2xxEmulator::start(Lms2xxEmuConfig::default()).expect("LMS2xx emulator");
    let ours = PtyPair::open().expect("openpty");
    let theirs = PtyPair::open().expect("openpty");
    let our_path = ours.slave_path().to_string_lossy().into_owned();
    let their_path = theirs.slave_path().to_string_lossy().into_owned();
    let stop = Arc::new(AtomicBool::new(false));
    let bridge = bridge(ours, theirs, Arc::clone(&stop));

    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("vehicle-live");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("run.toml");
    std::fs::write(
        &cfg,
        format!(
            r#"
[[laser]]
driver = "cola-b"
address = "{}"
mount = {{ x = 1.2, y = 0.0, z = 1.6, roll = 0.0, pitch = 0.0, yaw = 0.0 }}

[[laser]]
driver = "lms2xx"
device = "{}"
baud = 500000
mount = {{ x = 1.5, y = 0.0, z = 1.8, roll = 0.0, pitch = 12.0, yaw = 0.0 }}

[camera]
file = "{}"
loop = true
hfov_deg = 70
mount = {{ x = 3.0, y = 0.0, z = 1.7, roll = 0.0, pitch = 8.0, yaw = 0.0 }}

[can]
backend = "slcan"
channel = "{our_path}"
bitrate = 500000

[task]
cycle_ms = 100
realtime = true
"#,
            emu.addr(),
            lms.path().display(),
            root()
                .join("hil/scenarios/offroad_rocks_trunk_shrub_water/camera.ugvf")
                .display()
        ),
    )
    .unwrap();

    let dbc = root().join("can/ugv_perception.dbc");
    let python = Command::new("python3")
        .arg(root().join("hil/vehicle_side.py"))
        .arg(&dbc)
        .arg(&their_path)
        .args(["6", "4.0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 with python-can and cantools (hil/requirements.txt)");
    let mut child = Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .args(["run", "--config"])
        .arg(&cfg)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("binary runs");
    std::thread::sleep(Duration::from_millis(4000));
    assert!(
        child.try_wait().unwrap().is_none(),
        "the task ended by itself"
    );
    // SIGINT, then at most one second to a clean exit.
    let sent_at = Instant::now();
    // SAFETY: kill with a valid pid of our own child and a valid signal number.
    #[allow(unsafe_code)]
    let r = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    assert_eq!(r, 0);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            sent_at.elapsed() < Duration::from_secs(3),
            "no exit 3 s after SIGINT"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    let took = sent_at.elapsed();
    let mut stdout = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    let py = python.wait_with_output().unwrap();
    stop.store(true, Ordering::Relaxed);
    bridge.join().unwrap();
    // The LMS2xx emulator keeps streaming into its pty, which nobody reads once the task
    // has gone: its writes give up after a bounded wait (counted as line overflows), so it
    // stops and joins.
    let t_stop = Instant::now();
    lms.stop().expect("the LMS2xx emulator stops cleanly");
    assert!(
        t_stop.elapsed() < Duration::from_secs(2),
        "LMS2xx emulator stop took {:?}",
        t_stop.elapsed()
    );
    drop(emu);
    println!("recording: {rec_name}\nstdout:\n{stdout}\nstderr:\n{stderr}");
    assert!(status.success(), "exit status {status}\n{stderr}");
    assert!(took < Duration::from_secs(1), "shutdown took {took:?}");
    let summary = stdout.lines().last().expect("output");
    assert!(summary.starts_with("summary: cycles="), "{summary}");
    let cycles = field(summary, "cycles");
    assert!(
        (30..=45).contains(&cycles),
        "about 4 s of 100 ms cycles: {summary}"
    );
    assert!(field(summary, "scans") > 20, "{summary}");
    assert!(field(summary, "points") > 10_000, "{summary}");
    assert!(field(summary, "can_tx") >= 2 * cycles, "{summary}");
    assert_eq!(field(summary, "can_tx_dropped"), 0, "{summary}");
    assert!(
        field(summary, "can_rx") >= 100,
        "VEH_Motion from python: {summary}"
    );
    assert_eq!(field(summary, "can_rx_e2e_errors"), 0, "{summary}");
    assert_eq!(field(summary, "allocations_after_start"), 0, "{summary}");
    // The camera (a looping frame file at 4 fps) feeds the cycle.
    assert!(!stderr.contains("running without the camera"), "{stderr}");
    let taken: u64 = stderr
        .split("camera frames taken ")
        .nth(1)
        .and_then(|t| t.split(',').next())
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or(0);
    assert!(
        taken >= 8,
        "camera frames taken over ~4 s at 4 fps: {taken}\n{stderr}"
    );
    for k in [
        "overruns",
        "cycle_p50_us",
        "cycle_p99_us",
        "cycle_max_us",
        "brake_cycles",
    ] {
        field(summary, k);
    }
    assert!(field(summary, "cycle_p99_us") <= field(summary, "cycle_max_us"));

    let text = String::from_utf8_lossy(&py.stdout);
    let json: serde_json::Value = serde_json::from_str(text.trim()).unwrap_or_else(|e| {
        panic!(
            "vehicle_side.py printed no JSON ({e}): {text}\n{}",
            String::from_utf8_lossy(&py.stderr)
        )
    });
    println!("python-can side: {json}");
    assert!(py.status.success(), "python side found errors: {json}");
    for k in ["crc_errors", "counter_errors", "range_errors", "unknown"] {
        assert_eq!(json[k], serde_json::json!([]), "{k}: {json}");
    }
    let per = &json["per_message"];
    let brake = per["UGV_BrakeRequest"].as_u64().unwrap_or(0);
    let status_frames = per["UGV_Status"].as_u64().unwrap_or(0);
    // python-can opens its port about a second after the task starts: it sees the cycles
    // from then on, each with one brake request, one corridor and one list header.
    assert!(
        brake >= 20 && brake <= cycles,
        "one brake request per cycle: {json}"
    );
    // (± 1: python may join between the brake request and the rest of a cycle.)
    for k in ["UGV_SteerCorridor", "UGV_ObjHeader"] {
        let n = per[k].as_u64().unwrap_or(0);
        assert!(n.abs_diff(brake) <= 1, "{k}: {json}");
    }
    assert!(status_frames + 2 >= brake, "heartbeat every 100 ms: {json}");
    // Both lasers and the vehicle input were healthy for most of the run.
    let ok = json["states"]["Ok"].as_u64().unwrap_or(0);
    assert!(ok * 2 >= status_frames, "mostly Ok: {json}");
}
