//! `ugv-perception bench`: not built yet.

use std::process::ExitCode;

/// Entry point of the subcommand.
///
/// # Errors
/// Always, until the command is built.
pub fn main(_args: &[String]) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`bench` is not built yet")
}
