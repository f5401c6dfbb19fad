//! Bad input gives a clear error or a counted error, never a clean-looking result with data
//! missing: random cuts of every real SICK recording, `detect` on `/dev/zero` and on an
//! endless pipe, `-` for standard input, and an oversized `--cell`.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use ugv_perception::tools::recording;
use ugv_perception::tools::scan_dump;
use ugv_perception::wire::lms2xx::ValueMode;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
}

/// `$UGV_SHARED_DATA`, else `../shared/data` beside the crate, else two levels up (worktree).
fn shared_data() -> Option<PathBuf> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    std::env::var_os("UGV_SHARED_DATA")
        .map(PathBuf::from)
        .into_iter()
        .chain([root.join("../shared/data"), root.join("../../shared/data")])
        .find(|d| d.is_dir())
}

struct Rng(u64);
impl Rng {
    fn below(&mut self, n: usize) -> usize {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 % n as u64) as usize
    }
}

/// Offsets at which a cut leaves a complete, shorter recording of the same container.
fn clean_cuts(name: &str, bytes: &[u8]) -> Vec<usize> {
    let mut v = Vec::new();
    if name.ends_with(".telegrams.txt") {
        // After the hex of a line (before or after its newline).
        for (i, &b) in bytes.iter().enumerate() {
            if b == b'\n' {
                v.push(i);
                v.push(i + 1);
            }
        }
    } else if name.ends_with(".cola.bin") {
        let mut at = 0;
        while at + 14 <= bytes.len() {
            at += 14 + u32::from_le_bytes(bytes[at + 10..at + 14].try_into().unwrap()) as usize;
            v.push(at);
        }
    } else if name.ends_with(".pcapng") {
        let mut at = 0;
        while at + 8 <= bytes.len() {
            at += u32::from_le_bytes(bytes[at + 4..at + 8].try_into().unwrap()) as usize;
            v.push(at);
        }
    } else if name.ends_with(".bin") {
        // Runs of whole LMS2xx telegrams.
        let mut at = 0;
        while at + 4 <= bytes.len() {
            at += 6 + u16::from_le_bytes([bytes[at + 2], bytes[at + 3]]) as usize;
            v.push(at);
        }
    } else {
        // JSON and raw CoLa text: only trailing whitespace may go.
        let end = bytes
            .iter()
            .rposition(|b| !b.is_ascii_whitespace())
            .map_or(0, |p| p + 1);
        v.extend(end..=bytes.len());
    }
    v
}

#[test]
fn every_cut_of_a_real_recording_reports_an_error() {
    let Some(data) = shared_data() else {
        println!("SKIPPED: shared data not found");
        return;
    };
    let sick = data.join("sick");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&sick)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file() && p.extension().is_some_and(|e| e != "md"))
        .collect();
    let lms = sick.join("lms2xx/atlasbuggy_lms200");
    if let Ok(d) = std::fs::read_dir(&lms) {
        files.extend(
            d.map(|e| e.unwrap().path())
                .filter(|p| p.to_string_lossy().ends_with("_reencoded.bin"))
                .filter(|p| !p.to_string_lossy().contains("badcrc"))
                .filter(|p| std::fs::metadata(p).unwrap().len() > 1000),
        );
    }
    files.sort();
    assert!(files.len() >= 15, "{files:?}");
    let mut rng = Rng(0x0BAD_1A9E_2026);
    let (mut cuts, mut clean) = (0, 0);
    for path in &files {
        let name = path.file_name().unwrap().to_str().unwrap();
        let bytes = std::fs::read(path).unwrap();
        let whole = recording::parse(&bytes, name).unwrap();
        let full = scan_dump::process(&whole, ValueMode::Range14Fields, |_| {});
        assert_eq!(full.errors, 0, "{name} is clean when whole");
        let boundaries = clean_cuts(name, &bytes);
        for _ in 0..8 {
            let cut = 1 + rng.below(bytes.len() - 1);
            if boundaries.contains(&cut) {
                clean += 1;
                continue;
            }
            cuts += 1;
            match recording::parse(&bytes[..cut], name) {
                Err(_) => {}
                Ok(rec) => {
                    let s = scan_dump::process(&rec, ValueMode::Range14Fields, |_| {});
                    assert!(
                        s.errors > 0,
                        "{name} cut at {cut} of {} looks clean: {}",
                        bytes.len(),
                        s.line()
                    );
                }
            }
        }
    }
    println!(
        "{cuts} cuts inside a telegram or block over {} recordings: all errors ({clean} cuts at a record boundary skipped)",
        files.len()
    );
    assert!(cuts >= 100);
}

#[test]
fn scan_dump_refuses_empty_and_unknown_files() {
    let dir = std::env::temp_dir().join(format!("ugv-bad-input-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (name, bytes) in [
        ("empty.bin", &b""[..]),
        ("notes.txt", &b"no telegrams in here\n"[..]),
        ("zeros.bin", &[0u8; 4096][..]),
    ] {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        let out = bin().arg("scan-dump").arg(&p).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{name}: {err}");
        assert!(
            err.contains("empty file") || err.contains("unrecognised recording"),
            "{name}: {err}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn detect_refuses_dev_zero_after_the_frame_budget() {
    let out = bin().args(["detect", "/dev/zero"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("not one frame") && err.contains("max_points"),
        "{err}"
    );
}

#[test]
fn detect_reads_standard_input_and_refuses_an_endless_pipe() {
    let scene = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/hil/scenes/default.bin"
    ))
    .unwrap();
    // `-` reads the frame from standard input: the same obstacles as from the file.
    let mut child = bin()
        .args(["detect", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let writer = {
        let scene = scene.clone();
        std::thread::spawn(move || stdin.write_all(&scene))
    };
    let piped = child.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    let from_file = bin()
        .args([
            "detect",
            concat!(env!("CARGO_MANIFEST_DIR"), "/hil/scenes/default.bin"),
        ])
        .output()
        .unwrap();
    assert!(piped.status.success());
    assert!(!piped.stdout.is_empty());
    assert_eq!(piped.stdout, from_file.stdout);

    // A pipe that never ends: refused once the budget is read, without waiting for EOF.
    let mut child = bin()
        .args(["detect", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || {
        let block = [0x41u8; 65536];
        let mut sent = 0usize;
        // Stops when the reader closes the pipe (EPIPE); bounded so a hung reader fails.
        while sent < 64 << 20 && stdin.write_all(&block).is_ok() {
            sent += block.len();
        }
        sent
    });
    let out = child.wait_with_output().unwrap();
    let sent = writer.join().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("standard input: more than"), "{err}");
    assert!(sent < 64 << 20, "the reader kept reading: {sent} bytes");
}

#[test]
fn an_oversized_cell_is_refused() {
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/hil/scenes/default.bin");
    let out = bin()
        .args(["detect", "--cell", "100", scene])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("--cell 100") && err.contains("0.2 m"), "{err}");
    for bad in ["0", "-1", "NaN", "inf"] {
        let out = bin()
            .args(["detect", "--cell", bad, scene])
            .output()
            .unwrap();
        assert!(!out.status.success(), "--cell {bad}");
    }
    let ok = bin()
        .args(["detect", "--cell", "0.2", scene])
        .output()
        .unwrap();
    assert!(ok.status.success());
    assert!(!ok.stdout.is_empty(), "obstacles found with 0.2 m cells");
}
