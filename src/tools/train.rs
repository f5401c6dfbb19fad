//! `ugv-perception train`: not built yet.

use std::process::ExitCode;

/// Entry point of the subcommand.
///
/// # Errors
/// Always, until the command is built.
pub fn main(_args: &[String]) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`train` is not built yet")
}
