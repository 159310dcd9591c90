//! The `curvhop` command line: argument parsing and the subcommands.
//!
//! [`run`] is the whole program, so that end-to-end tests can drive it from a
//! binary of their own. Each subcommand lives in its own module with an `Args`
//! struct and a `run(args) -> anyhow::Result<()>`; library errors become one
//! readable line plus context on stderr and exit code 1 (2 for usage errors).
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

/// Parse `args` (program name first), run the subcommand and return the exit code.
pub fn run<I, T>(args: I) -> ExitCode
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
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    // Each subcommand arm: `Command::Name(args) => name::run(args)`, giving an
    // anyhow::Result<()>; an Err is printed as `curvhop: error: {error:#}` on
    // stderr (one line with its context chain) and exits with code 1.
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
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("curvhop: error: {error:#}");
            ExitCode::from(1)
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
