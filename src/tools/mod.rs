//! Host tools behind the command line (std): every `ugv-perception` subcommand is one module
//! with a `main(args) -> anyhow::Result<ExitCode>` entry point, where `args` excludes the
//! program and subcommand names.

pub mod bench;
pub mod camera_eval;
pub mod dataset;
pub mod detect;
pub mod dst;
pub mod emulate;
pub mod eval;
pub mod eval_proxy;
pub mod eval_semantic;
pub mod frame_read;
pub mod ground_eval;
pub mod logger;
pub mod memory_map;
pub mod perturb;
pub mod proxy_sensor;
pub mod recording;
pub mod replay;
pub mod run;
pub mod scan_dump;
pub mod scenario;
pub mod scene;
pub mod sim;
pub mod train;
pub mod traversable;

/// Parse a subcommand's arguments with clap. `Err(code)` when clap has already printed the
/// help (exit 0) or a usage error (exit 2) and the command should end with that code.
pub fn parse_args<T: clap::Parser>(
    name: &str,
    args: &[String],
) -> Result<T, std::process::ExitCode> {
    T::try_parse_from(std::iter::once(name.to_string()).chain(args.iter().cloned())).map_err(|e| {
        let _ = e.print();
        if e.use_stderr() {
            std::process::ExitCode::from(2)
        } else {
            std::process::ExitCode::SUCCESS
        }
    })
}
