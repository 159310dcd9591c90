//! The benchmark runner: timing helpers, the peer virtualenv, result files.
//!
//! A group is a function that measures curvhop and, in the same run, its
//! peer, and returns rows for the table. Add a group by adding a module and a
//! line in [`GROUPS`].

use std::path::PathBuf;
use std::process::Command;
use std::sync::OnceLock;
use std::time::Instant;

use anyhow::{Context, Result, bail};

/// One measured figure.
pub struct Row {
    /// What was measured, e.g. "retinoic acid: primitives + B".
    pub case: String,
    /// Who did it, e.g. "curvhop" or "geomeTRIC 1.1".
    pub code: String,
    /// The figure.
    pub value: f64,
    /// Its unit, e.g. "ms" or "evaluations/s".
    pub unit: String,
}

type Group = fn() -> Result<Vec<Row>>;

/// The benchmark groups, by name.
const GROUPS: &[(&str, Group)] = &[
    ("neighbours", crate::neighbours::run),
    ("relax", crate::relax::run),
    ("relax-search", crate::relax_search::run),
    ("potentials", crate::potentials::run),
    ("internals", crate::internals::run),
    ("dic", crate::dic::run),
    ("valence", crate::valence::run),
    ("xtb", crate::xtb::run),
    ("search", crate::search::run),
    ("ipi", crate::ipi::run),
    ("ipi-search", crate::ipi_search::run),
];

/// Options after the group names that narrow what a group measures.
#[derive(Debug, Default)]
pub struct Options {
    /// `--system NAME` (repeatable): the relax group measures only the
    /// trial systems whose short name contains one of these (and skips its
    /// EMT tables).
    pub systems: Vec<String>,
    /// `--no-peers`: curvhop's rows only in the relax trial tables (quick comparisons of its own changes).
    pub no_peers: bool,
}

static OPTIONS: OnceLock<Options> = OnceLock::new();

/// The options of this run (empty before [`run`] parses them).
pub fn options() -> &'static Options {
    OPTIONS.get_or_init(Options::default)
}

/// Group names and options from the command line.
fn parse(arguments: &[String]) -> Result<(Vec<String>, Options)> {
    let mut names = Vec::new();
    let mut options = Options::default();
    let mut rest = arguments.iter();
    while let Some(argument) = rest.next() {
        match argument.as_str() {
            "--system" => match rest.next() {
                Some(name) => options.systems.push(name.clone()),
                None => bail!("--system needs a name (e.g. `--system ch4`)"),
            },
            "--no-peers" => options.no_peers = true,
            other if other.starts_with("--") => {
                bail!("unknown option `{other}`; options: --system NAME, --no-peers")
            }
            _ => names.push(argument.clone()),
        }
    }
    Ok((names, options))
}

/// Names of the benchmark groups.
pub fn group_names() -> Vec<&'static str> {
    GROUPS.iter().map(|(name, _)| *name).collect()
}

/// Run the named groups (all when `names` is empty).
pub fn run(arguments: &[String]) -> Result<()> {
    let (names, options) = parse(arguments)?;
    if OPTIONS.set(options).is_err() {
        bail!("benchmark options set twice");
    }
    for name in &names {
        if !GROUPS.iter().any(|(group, _)| group == name) {
            bail!(
                "unknown benchmark group `{name}`; groups: {}",
                group_names().join(", ")
            );
        }
    }
    let out = project_root().join("target").join("bench");
    std::fs::create_dir_all(&out)?;
    println!("machine: {}", machine_description());
    for (name, group) in GROUPS {
        if !names.is_empty() && !names.iter().any(|n| n == name) {
            continue;
        }
        let rows = group().with_context(|| format!("benchmark group {name}"))?;
        println!("\n## {name}\n\n| case | code | value | unit |\n| --- | --- | ---: | --- |");
        for row in &rows {
            println!(
                "| {} | {} | {:.4} | {} |",
                row.case, row.code, row.value, row.unit
            );
        }
        let json: Vec<String> = rows
            .iter()
            .map(|r| {
                format!(
                    "{{\"case\":{:?},\"code\":{:?},\"value\":{},\"unit\":{:?}}}",
                    r.case, r.code, r.value, r.unit
                )
            })
            .collect();
        std::fs::write(
            out.join(format!("{name}.json")),
            format!("[{}]\n", json.join(",\n")),
        )?;
    }
    Ok(())
}

/// Median wall time of `work` in seconds, over enough repetitions to fill
/// about `budget` seconds (at least 3).
pub fn median_seconds(budget: f64, mut work: impl FnMut()) -> f64 {
    let start = Instant::now();
    work();
    let first = start.elapsed().as_secs_f64();
    let repetitions = ((budget / first.max(1e-9)) as usize).clamp(3, 10_000);
    let mut times: Vec<f64> = (0..repetitions)
        .map(|_| {
            let t = Instant::now();
            work();
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// The repository root, from this package's manifest directory.
pub fn project_root() -> PathBuf {
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().map(PathBuf::from).unwrap_or(manifest)
}

/// `target/release/curvhop`, built first so that it is this source's; or
/// the program `CURVHOP_PROGRAM` names, used as it is (a long bench keeps
/// its own copy while the source changes).
pub fn curvhop_program() -> Result<PathBuf> {
    if let Some(program) = std::env::var_os("CURVHOP_PROGRAM").filter(|p| !p.is_empty()) {
        return Ok(PathBuf::from(program));
    }
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let status = Command::new(cargo)
        .args([
            "build",
            "--release",
            "--quiet",
            "-p",
            "curvhop-cli",
            "--bin",
            "curvhop",
        ])
        .current_dir(project_root())
        .status()
        .context("running cargo build --release -p curvhop-cli")?;
    if !status.success() {
        bail!("cargo build --release -p curvhop-cli failed");
    }
    Ok(project_root()
        .join("target")
        .join("release")
        .join("curvhop"))
}

/// The peers from PyPI, pinned to the versions BENCHMARKS.md's tables were
/// measured with, so that a fresh virtualenv runs the same peer code:
/// (distribution, module it imports as, version).
const PEERS: [(&str, &str, &str); 5] = [
    ("ase", "ase", "3.29.0"),
    ("scipy", "scipy", "1.17.1"),
    ("geometric", "geometric", "1.1.1"),
    ("pele", "pele", "0.1.2"),
    ("tblite", "tblite", "0.8.0"),
];

/// The Python of the peers' virtualenv (`target/peers-venv`), created and
/// filled with [`PEERS`] from PyPI on first use (and again when a version
/// differs), or the one `CURVHOP_PYTHON` names (used as it is; empty counts
/// as unset).
pub fn peer_python() -> Result<PathBuf> {
    venv_python("CURVHOP_PYTHON", "peers-venv", &PEERS)
}

/// The Python of the throwaway virtualenv `target/DIR` holding `pins`
/// (distribution, module, version) from PyPI, created and filled on first
/// use (and again when a version differs or a module does not import), or
/// the one the environment variable `env` names, used as it is (an existing
/// environment, e.g. another worktree's; set but empty counts as unset).
pub fn venv_python(env: &str, dir: &str, pins: &[(&str, &str, &str)]) -> Result<PathBuf> {
    if let Some(python) = std::env::var_os(env).filter(|p| !p.is_empty()) {
        return Ok(PathBuf::from(python));
    }
    let venv = project_root().join("target").join(dir);
    let python = venv.join("bin").join("python");
    if !python.exists() {
        run_checked(Command::new("python3").args(["-m", "venv"]).arg(&venv))?;
    }
    let checks: Vec<String> = pins
        .iter()
        .map(|(distribution, module, version)| {
            format!("import {module}; assert version({distribution:?}) == {version:?}")
        })
        .collect();
    let probe = Command::new(&python)
        .args([
            "-c",
            &format!(
                "from importlib.metadata import version\n{}",
                checks.join("\n")
            ),
        ])
        .output()?;
    if !probe.status.success() {
        let requirements: Vec<String> = pins
            .iter()
            .map(|(distribution, _, version)| format!("{distribution}=={version}"))
            .collect();
        run_checked(
            Command::new(&python)
                .args(["-m", "pip", "install", "--quiet"])
                .args(&requirements),
        )?;
    }
    Ok(python)
}

/// Run a peer script from `xtask/peers` with arguments; return its stdout.
pub fn run_peer(script: &str, args: &[&str]) -> Result<String> {
    let python = peer_python()?;
    let path = project_root().join("xtask").join("peers").join(script);
    let output = Command::new(&python)
        .arg(&path)
        .args(args)
        // Peers run on one core, as curvhop does.
        .env("OMP_NUM_THREADS", "1")
        .env("OPENBLAS_NUM_THREADS", "1")
        .env("MKL_NUM_THREADS", "1")
        .output()
        .with_context(|| format!("running {} {}", python.display(), path.display()))?;
    if !output.status.success() {
        bail!(
            "{} failed: {}",
            path.display(),
            String::from_utf8_lossy(&output.stderr)
        );
    }
    Ok(String::from_utf8_lossy(&output.stdout).into_owned())
}

/// Run `command`; an error when it cannot start or fails.
pub fn run_checked(command: &mut Command) -> Result<()> {
    let status = command
        .status()
        .with_context(|| format!("starting {command:?}"))?;
    if !status.success() {
        bail!("{command:?} failed with {status}");
    }
    Ok(())
}

fn machine_description() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{cpu}, {cores} cores; curvhop on one thread")
}
