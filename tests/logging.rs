//! The library's `log` records reach standard error through the tools' logger, at the level
//! `UGV_LOG` asks for (default `warn`), and never on standard output.

use std::process::Command;

fn run(level: Option<&str>) -> (String, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ugv-perception"));
    c.args(["run", "--cycles", "2"]);
    match level {
        Some(l) => c.env("UGV_LOG", l),
        None => c.env_remove("UGV_LOG"),
    };
    let out = c.output().expect("binary runs");
    assert!(out.status.success());
    (
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

#[test]
fn records_go_to_stderr_at_the_asked_level() {
    // The status monitor logs its first state at info.
    let (stdout, stderr) = run(Some("info"));
    assert!(
        stderr.contains("[info ugv_perception::decide::status] status: Ok"),
        "{stderr}"
    );
    assert!(!stdout.contains("[info"), "records on stdout: {stdout}");
    let (_, quiet) = run(None);
    assert!(
        !quiet.contains("[info"),
        "info shown at the default level: {quiet}"
    );
    let (_, off) = run(Some("off"));
    assert!(!off.contains('['), "{off}");
    let (_, bad) = run(Some("loud"));
    assert!(bad.contains("names no level"), "{bad}");
}
