//! The README's "without hardware" example, run exactly: the two command lines of the block
//! after `<!-- emulator-commands … -->` (`cargo run --release -- ARGS` each), with the built
//! binary, from the repository root — the emulator first, the task against it, SIGINT to the
//! task after 4 s (exit 0 within 1 s, the `summary:` line last), then SIGINT to the emulator
//! (exit 0, its `emulate: summary:` line last).
//!
//! The commands use fixed resources (TCP port 2112, `/tmp/ugv-emulate-can`), so the test
//! holds an exclusive lock on `/tmp/ugv-emulate-readme.lock` while it runs: two checkouts
//! testing on one machine take turns instead of colliding.

use std::io::{BufRead, BufReader, Read};
use std::os::fd::AsRawFd;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use ugv_perception::wire::can::messages::VEH_MOTION;

/// The heartbeat's period: `[task] cycle_ms` of config/emulator.toml.
const HEARTBEAT_MS: u64 = 100;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The argument lists of the README's emulator block.
fn readme_commands() -> Vec<Vec<String>> {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let at = readme
        .find("<!-- emulator-commands")
        .expect("the README marks its emulator commands");
    let block = readme[at..]
        .split("```")
        .nth(1)
        .expect("a code block after the marker");
    block
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(|l| {
            let args = l
                .strip_prefix("cargo run --release -- ")
                .unwrap_or_else(|| panic!("not a `cargo run --release --` line: {l}"));
            args.split_whitespace().map(str::to_string).collect()
        })
        .collect()
}

fn sigint(child: &Child) {
    // SAFETY: kill with the pid of our own child and a valid signal number.
    #[allow(unsafe_code)]
    let r = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    assert_eq!(r, 0);
}

fn wait_exit(
    child: &mut Child,
    within: Duration,
    what: &str,
) -> (std::process::ExitStatus, Duration) {
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return (s, t0.elapsed());
        }
        if t0.elapsed() > within {
            let _ = child.kill();
            panic!("{what} did not exit within {within:?} of SIGINT");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn field(line: &str, key: &str) -> u64 {
    line.split(' ')
        .find_map(|kv| kv.strip_prefix(&format!("{key}=")))
        .unwrap_or_else(|| panic!("{key} missing: {line}"))
        .parse()
        .unwrap_or_else(|_| panic!("{key} not a number: {line}"))
}

#[test]
fn the_readme_runs_the_task_against_the_emulator() {
    let cmds = readme_commands();
    assert_eq!(cmds.len(), 2, "{cmds:?}");
    assert_eq!(cmds[0][0], "emulate");
    assert_eq!(cmds[1][..2], ["run".to_string(), "--config".to_string()]);

    let lock = std::fs::File::create("/tmp/ugv-emulate-readme.lock").unwrap();
    // SAFETY: flock on a descriptor we own; released when `lock` is dropped.
    #[allow(unsafe_code)]
    let r = unsafe { libc::flock(lock.as_raw_fd(), libc::LOCK_EX) };
    assert_eq!(r, 0);

    let bin = env!("CARGO_BIN_EXE_ugv-perception");
    let mut emu = Command::new(bin)
        .args(&cmds[0])
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("emulate starts");
    let mut emu_out = BufReader::new(emu.stdout.take().unwrap());
    let mut emu_lines = Vec::new();
    loop {
        let mut l = String::new();
        if emu_out.read_line(&mut l).unwrap() == 0 {
            let mut err = String::new();
            emu.stderr.take().unwrap().read_to_string(&mut err).unwrap();
            panic!("emulate ended before it was ready: {emu_lines:?}\n{err}");
        }
        let ready = l.starts_with("emulate: ready");
        emu_lines.push(l);
        if ready {
            break;
        }
    }
    // The rest of its output is read on a thread (a full pipe must not stall it).
    let emu_reader = std::thread::spawn(move || {
        let mut rest = String::new();
        emu_out.read_to_string(&mut rest).unwrap();
        rest
    });

    let mut task = Command::new(bin)
        .args(&cmds[1])
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run starts");
    std::thread::sleep(Duration::from_secs(4));
    assert!(
        task.try_wait().unwrap().is_none(),
        "the task ended by itself"
    );
    sigint(&task);
    let (status, took) = wait_exit(&mut task, Duration::from_secs(3), "run --config");
    let mut stdout = String::new();
    task.stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    let mut stderr = String::new();
    task.stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();

    std::thread::sleep(Duration::from_millis(200));
    sigint(&emu);
    let (emu_status, _) = wait_exit(&mut emu, Duration::from_secs(3), "emulate");
    let emu_rest = emu_reader.join().unwrap();
    println!(
        "emulate:\n{}{emu_rest}\nrun stdout:\n{stdout}\nrun stderr:\n{stderr}",
        emu_lines.concat()
    );

    assert!(status.success(), "run exit {status}\n{stderr}");
    assert!(took < Duration::from_secs(1), "shutdown took {took:?}");
    let summary = stdout.lines().last().expect("run output");
    assert!(summary.starts_with("summary: cycles="), "{summary}");
    let cycles = field(summary, "cycles");
    assert!(
        (30..=45).contains(&cycles),
        "about 4 s of 100 ms cycles: {summary}"
    );
    assert!(
        field(summary, "scans") >= 30,
        "the recording's scans: {summary}"
    );
    assert!(field(summary, "points") > 10_000, "{summary}");
    assert!(field(summary, "can_tx") >= 2 * cycles, "{summary}");
    assert!(
        field(summary, "can_rx") >= 100,
        "VEH_Motion from the emulator: {summary}"
    );
    assert_eq!(field(summary, "can_rx_e2e_errors"), 0, "{summary}");
    assert_eq!(field(summary, "allocations_after_start"), 0, "{summary}");

    assert!(emu_status.success(), "emulate exit {emu_status}");
    let last = emu_rest.lines().last().expect("emulate output");
    assert!(last.starts_with("emulate: summary: "), "{last}");
    assert!(field(last, "connections") >= 1, "{last}");
    assert!(
        field(last, "scans_sent") >= field(summary, "scans"),
        "{last}\n{summary}"
    );
    // Every frame the task sent reached the vehicle side (the task counts what it wrote).
    assert_eq!(
        field(last, "frames_from_task"),
        field(summary, "can_tx"),
        "{last}\n{summary}"
    );
    assert!(field(last, "status_frames") >= cycles, "{last}");
    // 4 s is more than three laps of the 1.07 s recording: no wrap (nor anything else)
    // made a sensor time out, in any heartbeat the vehicle saw — as long as the vehicle side
    // itself kept sending. On a loaded machine the emulator (not a real-time process) can be
    // starved past the `VEH_Motion` time-out; then the task must say so instead.
    let gap_ms = field(last, "max_motion_gap_ms");
    let timeout_ms = u64::from(VEH_MOTION.timeout_ms);
    if gap_ms <= timeout_ms / 2 {
        assert_eq!(field(last, "sensor_timeout_frames"), 0, "{last}");
    } else if gap_ms > timeout_ms + HEARTBEAT_MS + 20 {
        // Beyond the time-out by more than a heartbeat (`cycle_ms` of config/emulator.toml)
        // and the bus's 20 ms: the vehicle went silent across at least one heartbeat.
        assert!(field(last, "sensor_timeout_frames") >= 1, "{last}");
    } else {
        println!("emulator's VEH_Motion gap {gap_ms} ms, within a heartbeat of the {timeout_ms} ms time-out: not judged");
    }
    assert!(
        field(last, "veh_motion_sent") >= field(summary, "can_rx"),
        "{last}\n{summary}"
    );
    assert!(
        !Path::new("/tmp/ugv-emulate-can").exists(),
        "the emulator removes its link"
    );
}
