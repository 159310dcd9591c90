//! The `curvhop` command line: argument parsing and the subcommands.
//!
//! [`run`] is the whole program, so that end-to-end tests can drive it from a
//! binary of their own. Each subcommand lives in its own module with an `Args`
//! struct and a `run(args) -> anyhow::Result<()>`; an error becomes one
//! readable line plus context on stderr and an exit code that says what
//! failed ([`ExitStatus`]: 1 input, 2 usage, 3 engine, 4 output, 70 a bug).
//!
//! ```
//! use std::ffi::OsStr;
//! use std::process::ExitCode;
//!
//! let dir = std::env::temp_dir().join(format!("curvhop-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir)?;
//! let water = dir.join("water.xyz");
//! std::fs::write(&water, "3\n\nO 0 0 0\nH 0.9572 0 0\nH -0.24 0.9266 0\n")?;
//! // `curvhop coords water.xyz` prints the bonds and primitives: exit code 0.
//! let coords = |file: &std::path::Path| {
//!     curvhop_cli::run([OsStr::new("curvhop"), OsStr::new("coords"), file.as_os_str()])
//! };
//! assert_eq!(coords(&water), ExitCode::SUCCESS);
//! // A file that does not exist is a one-line error and exit code 1.
//! assert_eq!(coords(&dir.join("missing.xyz")), ExitCode::from(1));
//! std::fs::remove_dir_all(&dir)?;
//! # Ok::<(), std::io::Error>(())
//! ```

use std::ffi::OsString;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

pub mod analyze;
pub mod coords;
pub mod energy;
pub mod move_cmd;
pub mod plot;
pub mod potential_args;
pub mod relax;
pub mod search;
pub mod worker;

/// Global structure search with curvilinear trial moves.
#[derive(Debug, Parser)]
#[command(name = "curvhop", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print the bonds, fragments and primitive internal coordinates of a structure.
    Coords(coords::Args),
    /// Energy (eV) and forces (eV/Å) of a structure.
    Energy(energy::Args),
    /// Make one trial move (Cartesian, DIC or CDIC) of a structure and write it; no relaxation.
    Move(move_cmd::Args),
    /// Relax a structure to a local minimum (L-BFGS, BFGS or FIRE); fixed atoms stay put.
    Relax(relax::Args),
    /// Run or resume a basin-hopping search from a TOML config file.
    Search(search::Args),
    /// Turn a search directory into report.md with SVG plots (unique minima, energies, sites).
    Analyze(analyze::Args),
    /// Serve one energy model over stdin/stdout for a parent curvhop (`isolate = true`).
    #[command(hide = true)]
    Worker(worker::Args),
}

/// What a run of the program came to, as its exit code says it.
///
/// The codes are documented in the README ("Exit codes"); Rust's panic code
/// 101 is never one of them, as [`run`] turns a panic into [`ExitStatus::Internal`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExitStatus {
    /// 0: the command did what it was asked.
    Success,
    /// 1: the input is wrong (a file, a config key, a selection, a value):
    /// the message names it.
    Input,
    /// 2: the command line is wrong (unknown flag, missing argument).
    Usage,
    /// 3: the energy model's engine failed (an xtb error, a worker process
    /// that died, an i-PI engine that never connected).
    Engine,
    /// 4: an output could not be written (a full disk, a directory without
    /// write permission, stdout on a full disk; a pipe whose reader exits early is no failure).
    Output,
    /// 70: a bug in curvhop (a panic), reported as an internal error.
    Internal,
}

impl ExitStatus {
    /// The process exit code.
    pub fn code(self) -> u8 {
        match self {
            ExitStatus::Success => 0,
            ExitStatus::Input => 1,
            ExitStatus::Usage => 2,
            ExitStatus::Engine => 3,
            ExitStatus::Output => 4,
            ExitStatus::Internal => 70,
        }
    }

    /// What failed in `error`, from the typed errors in its chain: the
    /// engine's failures, an output that could not be written (a
    /// `std::io::Error` reaches the top only from the program's own writes:
    /// the libraries' readers wrap theirs in typed errors), else the input.
    pub fn of(error: &anyhow::Error) -> ExitStatus {
        use ::relax::RelaxError;
        use ::search::SearchError;
        use ::search::output::OutputError;
        use potentials::PotentialError;
        let engine = |error: &PotentialError| {
            matches!(
                error,
                PotentialError::Engine { .. }
                    | PotentialError::WorkerDied { .. }
                    | PotentialError::NoClient { .. }
            )
        };
        for cause in error.chain() {
            if let Some(error) = cause.downcast_ref::<PotentialError>() {
                if engine(error) {
                    return ExitStatus::Engine;
                }
            } else if let Some(RelaxError::Potential { error, .. }) =
                cause.downcast_ref::<RelaxError>()
            {
                if engine(error) {
                    return ExitStatus::Engine;
                }
            } else if let Some(error) = cause.downcast_ref::<SearchError>() {
                match error {
                    SearchError::Engine(_)
                    | SearchError::WorkerDeaths { .. }
                    | SearchError::EngineFailures { .. }
                    | SearchError::StartPanicked(_) => {
                        return ExitStatus::Engine;
                    }
                    SearchError::Start(RelaxError::Potential { error, .. }) if engine(error) => {
                        return ExitStatus::Engine;
                    }
                    SearchError::Observer(_) => return ExitStatus::Output,
                    _ => {}
                }
            } else if let Some(
                OutputError::Io { .. }
                | OutputError::DiskFull { .. }
                | OutputError::NotADirectory(_),
            ) = cause.downcast_ref::<OutputError>()
            {
                return ExitStatus::Output;
            } else if cause.downcast_ref::<std::io::Error>().is_some() {
                return ExitStatus::Output;
            }
        }
        ExitStatus::Input
    }
}

impl From<ExitStatus> for ExitCode {
    fn from(status: ExitStatus) -> Self {
        ExitCode::from(status.code())
    }
}

/// Parse `args` (program name first), run the subcommand and return the exit code.
///
/// A panic anywhere below is a bug: it is reported on stderr as one
/// `curvhop: internal error: …` line asking for a bug report, and the exit
/// code is 70 ([`ExitStatus::Internal`]), never Rust's 101.
pub fn run<I, T>(args: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    guarded(|| run_command(args)).into()
}

/// `command`'s status, or [`ExitStatus::Internal`] when it panics.
fn guarded(command: impl FnOnce() -> ExitStatus) -> ExitStatus {
    report_panics_as_internal_errors();
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(command)).unwrap_or(ExitStatus::Internal)
}

/// Replace the default panic message (several lines, a backtrace hint) by
/// one line saying that this is curvhop's bug and what to send with a report.
fn report_panics_as_internal_errors() {
    static INSTALL: std::sync::Once = std::sync::Once::new();
    INSTALL.call_once(|| {
        std::panic::set_hook(Box::new(|info| {
            let payload = info.payload();
            let message = payload
                .downcast_ref::<&str>()
                .copied()
                .or_else(|| payload.downcast_ref::<String>().map(String::as_str))
                .unwrap_or("panic");
            let place = info
                .location()
                .map(|l| format!(" at {}:{}", l.file(), l.line()))
                .unwrap_or_default();
            eprintln!(
                "curvhop: internal error: {message}{place} (this is a bug in curvhop {}: \
                 please report it with the command line and its input files)",
                env!("CARGO_PKG_VERSION")
            );
        }));
    });
}

/// [`run`] without the panic guard.
fn run_command<I, T>(args: I) -> ExitStatus
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(error) => {
            // clap prints help and version to stdout and usage errors to stderr.
            let _ = error.print();
            return if error.use_stderr() {
                ExitStatus::Usage
            } else {
                ExitStatus::Success
            };
        }
    };
    // Each subcommand arm: `Command::Name(args) => name::run(args)`, giving an
    // anyhow::Result<()>; an Err is printed as `curvhop: error: {error:#}` on
    // stderr (one line with its context chain) and exits with the code of
    // what failed (ExitStatus::of).
    let result = match cli.command {
        Command::Coords(args) => coords::run(args),
        Command::Energy(args) => energy::run(args),
        Command::Move(args) => move_cmd::run(args),
        Command::Relax(args) => relax::run(args),
        Command::Search(args) => search::run(args),
        Command::Analyze(args) => analyze::run(args),
        Command::Worker(args) => worker::run(args),
    };
    match result {
        Ok(()) => ExitStatus::Success,
        Err(error) => {
            eprintln!("curvhop: error: {error:#}");
            ExitStatus::of(&error)
        }
    }
}

/// Write `text` to stdout; a reader that went away (`curvhop … | head`) is not an error.
pub fn print_stdout(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut stdout = std::io::stdout().lock();
    match stdout
        .write_all(text.as_bytes())
        .and_then(|()| stdout.flush())
    {
        Err(error) if error.kind() != std::io::ErrorKind::BrokenPipe => Err(error.into()),
        _ => Ok(()),
    }
}

/// The atom selections of repeated `--subsystem SEL` flags, parsed as every
/// key that takes atoms parses them ([`atoms::selection`]); a bad one is an
/// error (exit code 1) naming the selection, not a usage error.
pub fn selections(texts: &[String]) -> anyhow::Result<Vec<atoms::Selection>> {
    texts
        .iter()
        .map(|text| {
            text.parse()
                .map_err(|e| anyhow::anyhow!("--subsystem: {e}"))
        })
        .collect()
}

/// The constraints of repeated `--constrain WHAT` flags, parsed as
/// `[moves] constrain` parses them; a bad one is an error (exit code 1).
pub fn constraints(texts: &[String]) -> anyhow::Result<Vec<constraints::Constraint>> {
    texts
        .iter()
        .map(|text| {
            text.parse()
                .map_err(|e| anyhow::anyhow!("--constrain: {e}"))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_is_an_internal_error_not_rusts_101() {
        let status = guarded(|| panic!("a bug"));
        assert_eq!(status, ExitStatus::Internal);
        assert_eq!(status.code(), 70);
        assert_eq!(guarded(|| ExitStatus::Input).code(), 1);
    }

    #[test]
    fn typed_errors_give_their_exit_codes() {
        let engine = anyhow::Error::new(potentials::PotentialError::NoClient {
            model: "ipi".into(),
            address: "unix:/tmp/ipi_x".into(),
            seconds: 1.0,
            hint: "the engine".into(),
        })
        .context("energy");
        assert_eq!(ExitStatus::of(&engine), ExitStatus::Engine);
        let full = anyhow::Error::new(std::io::Error::from(std::io::ErrorKind::StorageFull))
            .context("writing out.xyz");
        assert_eq!(ExitStatus::of(&full), ExitStatus::Output);
        let start = anyhow::Error::new(::search::SearchError::StartPanicked(
            "injected panic".into(),
        ))
        .context("search");
        assert_eq!(ExitStatus::of(&start), ExitStatus::Engine);
        let input = anyhow::anyhow!("run.toml:3: unknown key");
        assert_eq!(ExitStatus::of(&input), ExitStatus::Input);
    }
}
