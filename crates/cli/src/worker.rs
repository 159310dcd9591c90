//! `curvhop worker` (hidden): serve one energy model over stdin and stdout
//! for a parent curvhop process, as `potentials::worker` describes.
//!
//! The parent starts this program (itself, `std::env::current_exe()`) for
//! an xtb model with `isolate = true`, so that a crash inside libxtb ends
//! this process and fails one step of the parent's search.

use anyhow::{Context, Result};
use potentials::worker::{WorkerCommand, serve_stdio};

/// Serve one model for a parent curvhop over stdin/stdout (not for direct use).
#[derive(Debug, clap::Args)]
pub struct Args {}

/// The command that starts a worker: this program with `worker`.
pub fn command() -> Result<WorkerCommand> {
    let program = std::env::current_exe()
        .context("finding the curvhop program to start workers (isolate = true)")?;
    Ok(WorkerCommand::curvhop(program))
}

/// Run `curvhop worker`.
pub fn run(_args: Args) -> Result<()> {
    serve_stdio()?;
    Ok(())
}
