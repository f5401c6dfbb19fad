//! Every command ends quietly on a closed stdout (`ugv-perception … | head -1`): exit 0 and
//! nothing on stderr, for a command printing with `print!` (`help`) and one writing through
//! `writeln!` (`scan-dump` of the shipped TiM781S capture). The read end of the pipe is
//! closed before the child writes its first byte, so every write meets the broken pipe.

use std::path::Path;
use std::process::{Command, Stdio};

fn closed_stdout(args: &[&str]) -> (std::process::ExitStatus, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .args(args)
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    (
        out.status,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn print_on_a_closed_pipe_exits_quietly() {
    let (status, err) = closed_stdout(&["help"]);
    assert!(status.success(), "{status}: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err, "");
}

#[test]
fn scan_dump_on_a_closed_pipe_exits_quietly() {
    let (status, err) = closed_stdout(&["scan-dump", "hil/recordings/tim781s_1s.pcapng"]);
    assert!(status.success(), "{status}: {err}");
    assert!(!err.contains("panicked") && !err.contains("error"), "{err}");
}
