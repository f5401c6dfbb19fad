//! `ugv-perception`: the perception task and its tools.
//!
//! Each subcommand lives in its own module under `ugv_perception::tools`.

use std::process::ExitCode;
use ugv_perception::tools;

/// Every heap allocation is counted once the task's start-up is over
/// (`allocations_after_start` in the `run --config` summary).
#[global_allocator]
static ALLOCATOR: ugv_perception::runtime::alloc::CountingAlloc =
    ugv_perception::runtime::alloc::CountingAlloc;

type Command = fn(&[String]) -> anyhow::Result<ExitCode>;

/// (name, one-line help, entry point). Keep names stable: other tools call them.
const COMMANDS: &[(&str, &str, Command)] = &[
    (
        "run",
        "run the perception task (default: the embedded recorded scenario)",
        tools::run::main,
    ),
    (
        "detect",
        "detect obstacles in one float32 x y z reflectance frame",
        tools::detect::main,
    ),
    (
        "eval",
        "score detection on labelled KITTI / Argoverse 2 frames",
        tools::eval::main,
    ),
    (
        "ground-eval",
        "score ground segmentation point by point on SemanticKITTI",
        tools::ground_eval::main,
    ),
    (
        "bench",
        "benchmark the detection stages (p50 / p99 / max)",
        tools::bench::main,
    ),
    (
        "memory-map",
        "print the memory map: region, capacity, bytes used, budget",
        tools::memory_map::main,
    ),
    (
        "scan-dump",
        "print the scans of a SICK recording",
        tools::scan_dump::main,
    ),
    (
        "dst",
        "combine mass functions from a JSON file (Dempster / Yager)",
        tools::dst::main,
    ),
    (
        "emulate",
        "a SICK scanner on TCP and the vehicle's slcan bus on a pty, for run --config",
        tools::emulate::main,
    ),
    (
        "replay",
        "replay a HIL scenario folder through the real byte paths",
        tools::replay::main,
    ),
    (
        "render",
        "draw the top view of replayed cycles into PNG files",
        tools::replay::render::main,
    ),
    (
        "sim",
        "write the simulated HIL scenarios and their golden runs",
        tools::sim::cmd::main,
    ),
    (
        "train",
        "train the BP network and export the int8 blob",
        tools::train::main,
    ),
    (
        "traversable",
        "camera traversable mask learnt from the near LiDAR ground (paper 001)",
        tools::traversable::main,
    ),
    (
        "traversable-score",
        "score a traversable mask at the far LiDAR points",
        tools::traversable::score_main,
    ),
    (
        "traversable-eval",
        "score the camera path on the shared KITTI camera frames",
        tools::traversable::eval_main,
    ),
    (
        "camera-eval",
        "camera evidence per object class and water detection on simulated frames",
        tools::camera_eval::main,
    ),
];

fn usage() -> String {
    let mut s = String::from("usage: ugv-perception <command> [args]\n\ncommands:\n");
    for (name, help, _) in COMMANDS {
        s.push_str(&format!("  {name:<12} {help}\n"));
    }
    s.push_str("\n`ugv-perception <command> --help` describes a command's arguments.\n");
    s
}

fn main() -> ExitCode {
    quiet_on_closed_stdout();
    let args: Vec<String> = std::env::args().collect();
    let Some(cmd) = args.get(1) else {
        eprint!("{}", usage());
        return ExitCode::from(2);
    };
    if cmd == "--help" || cmd == "-h" || cmd == "help" {
        print!("{}", usage());
        return ExitCode::SUCCESS;
    }
    let Some((_, _, entry)) = COMMANDS.iter().find(|(name, _, _)| name == cmd) else {
        eprintln!("error: unknown command `{cmd}`\n");
        eprint!("{}", usage());
        return ExitCode::from(2);
    };
    // The live vehicle task (`run --config`) installs its own deferred-ring logger.
    let live_task = cmd == "run" && args[2..].iter().any(|a| a.starts_with("--config"));
    if !live_task {
        if let Err(v) = tools::logger::init() {
            eprintln!(
            "warning: {}={v:?} names no level (off, error, warn, info, debug, trace); using warn",
                tools::logger::ENV
            );
        }
    }
    match entry(&args[2..]) {
        Ok(code) => code,
        // The reader of stdout went away (`run | head`): the run ends quietly.
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// True when `e` comes from writing to a closed pipe (stdout's reader has gone).
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// Every command ends quietly (exit 0) when the reader of its stdout goes away
/// (`ugv-perception detect F | head -1`): a write through `writeln!` returns the
/// `BrokenPipe` error `main` turns into success; a `print!` / `println!` panics with std's
/// "failed printing to stdout" message, which this hook turns into the same exit 0 (any other
/// panic goes to the default hook). One rule for every command, no per-tool handling.
fn quiet_on_closed_stdout() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let msg = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if msg.starts_with("failed printing to stdout") && msg.contains("Broken pipe") {
            std::process::exit(0);
        }
        default(info);
    }));
}
