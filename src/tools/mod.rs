//! Host tools behind the command line (std): every `ugv-perception` subcommand is one module
//! with a `main(args) -> anyhow::Result<ExitCode>` entry point, where `args` excludes the
//! program and subcommand names.

pub mod bench;
pub mod dataset;
pub mod detect;
pub mod dst;
pub mod eval;
pub mod ground_eval;
pub mod memory_map;
pub mod recording;
pub mod run;
pub mod scan_dump;
pub mod scene;
pub mod train;
