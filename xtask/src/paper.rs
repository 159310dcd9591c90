//! `cargo xtask bench-paper`: the seed paper's tables and figures
//! (Krautgasser et al., J. Chem. Phys. 145, 084117 (2016)) reproduced with
//! curvhop, its number beside each of ours.
//!
//! Every cell is run as a user runs it: a config file and `curvhop search`
//! (the release build of this workspace), N seeds per cell, two runs at a
//! time. The paper's protocol: start from the relaxed start structure,
//! T_eff 300 K, acceptance against the lowest energy found, fmax
//! 0.025 eV/Å, displacements normalized to dr. Runs live in
//! `target/paper-runs/ENGINE/` and are reused when their config is
//! unchanged and they are complete (an interrupted bench continues with
//! `--resume`); the report goes to `--out` (default `docs/paper`, or
//! `target/paper-quick` with `--quick`): `README.md`, `results.json` and
//! the figures as SVG.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use atoms::Structure;
use cli::plot::{Frame, Svg};
use minima::sites::{SiteKind, SurfaceSites};
use minima::store::{Comparer, DuplicateOptions, MinimaStore, Minimum};
use search::output::{SUMMARY_FILE, read_checkpoint, read_steps};
use search::{Checkpoint, StepRecord};
use serde_json::{Value, json};

use crate::bench::{curvhop_program, project_root, venv_python};

/// Which energy model the molecule runs use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Engine {
    /// The embedded models: valence for molecules, composite for surfaces.
    Embedded,
    /// GFN-FF through libxtb (Table I only).
    Gfnff,
    /// GFN2-xTB through libxtb (a subset of Table I).
    Gfn2,
    /// SCC-DFTB (mio) from dftb-rs over the i-PI server (a subset of Table I).
    Dftb,
}

impl Engine {
    fn name(self) -> &'static str {
        match self {
            Engine::Embedded => "embedded",
            Engine::Gfnff => "gfnff",
            Engine::Gfn2 => "gfn2",
            Engine::Dftb => "dftb",
        }
    }

    /// The `[potential]` table for the gas-phase molecule `structure`;
    /// `socket` names the run's own i-PI socket (runs go on side by side),
    /// `python` the client's Python (DFTB).
    fn molecule_potential(
        self,
        structure: &Path,
        socket: &str,
        python: Option<&Path>,
    ) -> Result<String> {
        Ok(match self {
            Engine::Embedded => "[potential]\nkind = \"valence\"\n".into(),
            Engine::Gfnff => "[potential]\nkind = \"xtb\"\nmethod = \"gfnff\"\n".into(),
            Engine::Gfn2 => "[potential]\nkind = \"xtb\"\nmethod = \"gfn2\"\n".into(),
            Engine::Dftb => {
                let Some(python) = python else {
                    bail!("the DFTB client's Python was not found before the runs");
                };
                let client = project_root().join("examples/engines/dftb_mio.py");
                // One client per run, one thread per client: two runs fill two cores.
                format!(
                    "[potential]\nkind = \"ipi\"\naddress = \"unix:{socket}\"\nclients = 1\n\
                     timeout = 120.0\ncommand = \"RAYON_NUM_THREADS=1 OMP_NUM_THREADS=1 exec {} {} {} \
                     unix:{{name}}\"\n",
                    python.display(),
                    client.display(),
                    structure.display()
                )
            }
        })
    }

    /// The quench both protocols use on this engine, when they share one:
    /// on the expensive engines the protocols differ only in their moves
    /// and dissociation rule (a Cartesian BFGS at ~600 gradients per
    /// relaxation would take days there).
    fn shared_quench(self) -> Option<&'static str> {
        match self {
            Engine::Embedded | Engine::Gfnff => None,
            Engine::Gfn2 | Engine::Dftb => Some("internal"),
        }
    }

    fn describe(self) -> &'static str {
        match self {
            Engine::Embedded => {
                "valence force field (gas phase); composite model on surfaces: valence for the \
                 molecule, EMT for the metal, UFF/INTERFACE-FF Lennard-Jones coupling with its \
                 published parameters (epsilon_scale = 1.0)"
            }
            Engine::Gfnff => "GFN-FF through libxtb",
            Engine::Gfn2 => "GFN2-xTB through libxtb",
            Engine::Dftb => {
                "SCC-DFTB with the mio-1-1 set from dftb-rs 0.1.1 (PyPI `dftb-rs-python`, GPL, \
                 a separate client process: `examples/engines/dftb_mio.py`) over curvhop's i-PI \
                 server, one client per run"
            }
        }
    }
}

/// Whose way of searching a run follows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Protocol {
    /// What the paper's code did (winak's `betterhopping.py`): first-order
    /// (linear) moves applied once, no redraw, no shortening; every trial
    /// relaxed, none rejected before relaxation (its `manalyzer.py` sorted
    /// the dissociated minima out afterwards); the walker stays on intact
    /// minima (that code rolled back to the last intact molecule when a
    /// dissociated one gave no coordinates); Cartesian BFGS with the
    /// embedded models.
    Paper,
    /// curvhop's defaults.
    Curvhop,
}

impl Protocol {
    fn name(self) -> &'static str {
        match self {
            Protocol::Paper => "paper",
            Protocol::Curvhop => "curvhop",
        }
    }

    /// The optimizer this protocol relaxes with on `engine` (`None`: curvhop's default).
    fn optimizer(self, engine: Engine) -> Option<&'static str> {
        match (engine.shared_quench(), self) {
            (Some(quench), _) => Some(quench),
            (None, Protocol::Paper) => Some("bfgs"),
            (None, Protocol::Curvhop) => None,
        }
    }

    /// The optimizer's name for the report.
    fn optimizer_text(self, engine: Engine) -> String {
        self.optimizer(engine).map_or_else(
            || {
                format!(
                    "{} (curvhop's default)",
                    relax::RelaxOptions::default().optimizer.name()
                )
            },
            str::to_string,
        )
    }

    /// The protocol's lines of `[search]` (after the bench's own).
    fn search_toml(self) -> &'static str {
        match self {
            Protocol::Paper => "dissociation_check = false\naccept_dissociated = false\n",
            Protocol::Curvhop => "",
        }
    }

    /// The protocol's lines of `[moves]` for curvilinear moves.
    fn moves_toml(self) -> &'static str {
        match self {
            Protocol::Paper => "realize = \"linear\"\nmax_redraws = 0\nshorten_last = false\n",
            Protocol::Curvhop => "",
        }
    }
}

/// The pinned dftb-rs and ASE of the DFTB client's virtualenv:
/// (distribution, module, version).
const DFTB_PACKAGES: [(&str, &str, &str); 2] = [
    ("dftb-rs-python", "dftb_rs", "0.1.1"),
    ("ase", "ase", "3.30.0"),
];

/// The Python of the DFTB client's throwaway virtualenv (`target/dftb-venv`,
/// dftb-rs builds from source in ~5 min), or the one `CURVHOP_DFTB_PYTHON` names.
fn dftb_python() -> Result<PathBuf> {
    venv_python("CURVHOP_DFTB_PYTHON", "dftb-venv", &DFTB_PACKAGES)
}

/// What every run of one invocation shares: the engine, the `--set`
/// lines, and the Python of the engine's client (DFTB), found once.
struct Setting<'a> {
    engine: Engine,
    sets: &'a [(String, String, String)],
    client_python: Option<PathBuf>,
}

/// The settings of `cargo xtask bench-paper`.
struct Options {
    engine: Engine,
    protocols: Vec<Protocol>,
    /// Config lines set on top of the protocols' (`TABLE.KEY`, value as TOML).
    sets: Vec<(String, String, String)>,
    /// Only the cells with these slugs (e.g. `dic25c-dr2.50`); empty: every cell.
    cells: Vec<String>,
    seeds: u64,
    quick: bool,
    only: Option<String>,
    out: PathBuf,
    jobs: usize,
}

const USAGE: &str = "usage: cargo xtask bench-paper [--engine embedded|gfnff|gfn2|dftb] \
                     [--protocol paper|curvhop|both] [--set TABLE.KEY=VALUE]... [--cell SLUG]... [--seeds N] \
                     [--quick] [--only table1|table2|ch4] [--out DIR] [--jobs N]";

fn parse(args: &[String]) -> Result<Options> {
    let mut options = Options {
        engine: Engine::Embedded,
        protocols: vec![Protocol::Paper, Protocol::Curvhop],
        sets: Vec::new(),
        cells: Vec::new(),
        seeds: 5,
        quick: false,
        only: None,
        out: PathBuf::new(),
        jobs: 2,
    };
    let mut out = None;
    let mut seeds = None;
    let mut it = args.iter();
    while let Some(arg) = it.next() {
        let mut value = |name: &str| {
            it.next()
                .cloned()
                .with_context(|| format!("{name} needs a value; {USAGE}"))
        };
        match arg.as_str() {
            "--engine" => {
                options.engine = match value("--engine")?.as_str() {
                    "embedded" | "default" => Engine::Embedded,
                    "gfnff" => Engine::Gfnff,
                    "gfn2" => Engine::Gfn2,
                    "dftb" => Engine::Dftb,
                    other => bail!("unknown engine `{other}`; {USAGE}"),
                }
            }
            "--protocol" => {
                options.protocols = match value("--protocol")?.as_str() {
                    "paper" => vec![Protocol::Paper],
                    "curvhop" => vec![Protocol::Curvhop],
                    "both" => vec![Protocol::Paper, Protocol::Curvhop],
                    other => bail!("unknown protocol `{other}`; {USAGE}"),
                }
            }
            "--set" => {
                let text = value("--set")?;
                let parsed = text.split_once('=').and_then(|(path, v)| {
                    let (table, key) = path.trim().split_once('.')?;
                    Some((table.to_string(), key.to_string(), v.trim().to_string()))
                });
                let Some((table, key, v)) = parsed.filter(|(t, k, v)| {
                    ["search", "relax", "moves", "duplicates"].contains(&t.as_str())
                        && !k.is_empty()
                        && !v.is_empty()
                }) else {
                    bail!(
                        "--set {text}: expected TABLE.KEY=VALUE with TABLE search, relax, moves \
                         or duplicates and VALUE as TOML writes it (e.g. search.new_contacts='\"relax\"')"
                    );
                };
                options.sets.push((table, key, v));
            }
            "--cell" => options.cells.push(value("--cell")?),
            "--seeds" => {
                let text = value("--seeds")?;
                seeds = Some(
                    text.parse::<u64>()
                        .ok()
                        .filter(|&n| n > 0)
                        .with_context(|| format!("--seeds {text}: expected an integer ≥ 1"))?,
                );
            }
            "--quick" => options.quick = true,
            "--only" => {
                let table = value("--only")?;
                if !["table1", "table2", "ch4"].contains(&table.as_str()) {
                    bail!("--only {table}: expected table1, table2 or ch4");
                }
                options.only = Some(table);
            }
            "--out" => out = Some(PathBuf::from(value("--out")?)),
            "--jobs" => {
                let text = value("--jobs")?;
                options.jobs = text
                    .parse::<usize>()
                    .ok()
                    .filter(|&n| n > 0)
                    .with_context(|| format!("--jobs {text}: expected an integer ≥ 1"))?;
            }
            "--help" | "-h" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            other => bail!("unknown argument `{other}`; {USAGE}"),
        }
    }
    options.seeds = seeds.unwrap_or(if options.quick { 1 } else { 5 });
    options.out = out.unwrap_or_else(|| {
        if options.quick {
            project_root().join("target").join("paper-quick")
        } else {
            project_root().join("docs").join("paper")
        }
    });
    if options.engine != Engine::Embedded && options.only.as_deref().is_some_and(|t| t != "table1")
    {
        bail!("--engine {} runs Table I only", options.engine.name());
    }
    Ok(options)
}

/// The system a cell runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum System {
    RetinoicAcid,
    BetaAcidAu,
    MethaneAg,
}

/// How the trial moves are made.
#[derive(Clone, Debug, PartialEq)]
struct Moves {
    /// `cartesian`, `dic` or `cdic`.
    coords: &'static str,
    /// Fraction of curvilinear coordinates (ignored for Cartesian moves).
    fraction: f64,
    /// Stretches frozen.
    constrained: bool,
    /// dr in Å.
    step_width: f64,
}

impl Moves {
    fn cc(step_width: f64) -> Self {
        Self {
            coords: "cartesian",
            fraction: 1.0,
            constrained: false,
            step_width,
        }
    }

    fn curvilinear(coords: &'static str, percent: f64, constrained: bool, dr: f64) -> Self {
        Self {
            coords,
            fraction: percent / 100.0,
            constrained,
            step_width: dr,
        }
    }

    /// The paper's name of the method, e.g. `constr. CDIC 25 %`.
    fn method(&self) -> String {
        if self.coords == "cartesian" {
            return "CC".into();
        }
        format!(
            "{}{} {:.0} %",
            if self.constrained { "constr. " } else { "" },
            self.coords.to_uppercase(),
            100.0 * self.fraction
        )
    }

    /// The method's settings as JSON (the start of a results row).
    fn json(&self) -> Value {
        json!({
            "method": self.method(),
            "coords": self.coords,
            "fraction": self.fraction,
            "constrained": self.constrained,
            "step_width": self.step_width,
        })
    }

    fn label(&self) -> String {
        format!("{} dr {:.2}", self.method(), self.step_width)
    }

    fn slug(&self) -> String {
        format!(
            "{}{}{}-dr{:.2}",
            self.coords,
            if self.coords == "cartesian" {
                String::new()
            } else {
                format!("{:.0}", 100.0 * self.fraction)
            },
            if self.constrained { "c" } else { "" },
            self.step_width
        )
    }

    fn toml(&self, subsystem: bool, protocol: Protocol) -> String {
        let mut text = format!(
            "[moves]\ncoords = \"{}\"\nstep_width = {}\n",
            self.coords, self.step_width
        );
        if self.coords != "cartesian" {
            let _ = writeln!(text, "fraction = {}", self.fraction);
            if self.constrained {
                text.push_str("constrain = [\"stretches\"]\n");
            }
            if subsystem && self.coords == "cdic" {
                text.push_str("subsystems = [\"tag:0\"]\n");
            }
            text.push_str(protocol.moves_toml());
        }
        text
    }
}

/// One search: a system, its moves, a seed and a length.
#[derive(Clone, Debug)]
struct Run {
    system: System,
    protocol: Protocol,
    moves: Moves,
    seed: u64,
    steps: u64,
    dir: PathBuf,
}

const COMPOSITE_AG: &str = "[potential]\nkind = \"composite\"\n[[potential.parts]]\natoms = \"tag:0\"\nkind = \"valence\"\n[[potential.parts]]\natoms = \"element:Ag\"\nkind = \"emt\"\n[potential.coupling]\nkind = \"lj\"\n";
const COMPOSITE_AU: &str = "[potential]\nkind = \"composite\"\n[[potential.parts]]\natoms = \"tag:0\"\nkind = \"valence\"\n[[potential.parts]]\natoms = \"element:Au\"\nkind = \"emt\"\n[potential.coupling]\nkind = \"lj\"\n";

impl Run {
    fn structure(&self) -> PathBuf {
        let root = project_root();
        match self.system {
            System::RetinoicAcid => root.join("examples/retinoic_acid.extxyz"),
            System::BetaAcidAu => root.join("tests/data/beta_acid_au111_5x5x6.extxyz"),
            System::MethaneAg => root.join("examples/ch4_ag111_2x2x4.extxyz"),
        }
    }

    fn config(&self, setting: &Setting<'_>) -> Result<String> {
        let engine = setting.engine;
        let socket = format!(
            "curvhop-bench-{}-{}-seed{}",
            self.protocol.name(),
            self.moves.slug(),
            self.seed
        );
        let (potential, surface) = match self.system {
            System::RetinoicAcid => (
                engine.molecule_potential(
                    &self.structure(),
                    &socket,
                    setting.client_python.as_deref(),
                )?,
                false,
            ),
            System::BetaAcidAu => (COMPOSITE_AU.to_string(), true),
            System::MethaneAg => (COMPOSITE_AG.to_string(), true),
        };
        let mut text = format!(
            "# cargo xtask bench-paper: {}\n# curvhop's defaults: {}\nstructure = \"{}\"\nseed = {}\n{potential}[search]\nsteps = {}\ntemperature = 300.0\nacceptance = \"lowest\"\n",
            self.moves.label(),
            defaults_fingerprint(),
            self.structure().display(),
            self.seed,
            self.steps
        );
        if surface {
            text.push_str("molecules = [\"tag:0\"]\n");
        }
        text.push_str(self.protocol.search_toml());
        text.push_str("[relax]\nfmax = 0.025\n");
        if let Some(optimizer) = self.protocol.optimizer(engine) {
            let _ = writeln!(text, "optimizer = \"{optimizer}\"");
        }
        text.push_str(&self.moves.toml(surface, self.protocol));
        Ok(with_sets(&text, setting.sets))
    }
}

/// A fingerprint of curvhop's defaults for the keys a run's config leaves
/// unset (`[search]`, `[relax]`, `[moves]`, `[duplicates]`), written into
/// every run's config: a run is reused only while its config is unchanged,
/// so a changed default reruns it, and nothing else does.
fn defaults_fingerprint() -> String {
    let defaults = json!({
        "search": search::config::SearchOptions::default(),
        "relax": relax::RelaxOptions::default(),
        "moves": search::moves::MoveOptions::default(),
        "duplicates": DuplicateOptions::default(),
    });
    // FNV-1a over the JSON text: stable across builds, unlike std's hasher.
    let hash = defaults
        .to_string()
        .bytes()
        .fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        });
    format!("{hash:016x}")
}

/// `config` with each (table, key, value) of `sets` set: the key's line
/// replaced where the table has it, else added under the table's header
/// (or in a new table at the end).
fn with_sets(config: &str, sets: &[(String, String, String)]) -> String {
    let mut lines: Vec<String> = config.lines().map(str::to_string).collect();
    for (table, key, value) in sets {
        let line = format!("{key} = {value}");
        let header = format!("[{table}]");
        let Some(start) = lines.iter().position(|l| l.trim() == header) else {
            lines.push(header);
            lines.push(line);
            continue;
        };
        let end = lines[start + 1..]
            .iter()
            .position(|l| l.trim_start().starts_with('['))
            .map_or(lines.len(), |k| start + 1 + k);
        let existing = (start + 1..end).find(|&i| {
            lines[i]
                .split_once('=')
                .is_some_and(|(k, _)| k.trim() == key.as_str())
        });
        match existing {
            Some(i) => lines[i] = line,
            None => lines.insert(start + 1, line),
        }
    }
    let mut text = lines.join("\n");
    text.push('\n');
    text
}

/// What one finished run left behind.
struct Finished {
    summary: Value,
    records: Vec<StepRecord>,
    checkpoint: Checkpoint,
}

fn read_run(dir: &Path) -> Result<Finished> {
    let summary_path = dir.join(SUMMARY_FILE);
    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(&summary_path)
            .with_context(|| format!("reading {}", summary_path.display()))?,
    )
    .with_context(|| format!("{}: not JSON", summary_path.display()))?;
    let checkpoint = read_checkpoint(dir)?;
    let records = read_steps(dir, &checkpoint)?;
    Ok(Finished {
        summary,
        records,
        checkpoint,
    })
}

/// Run (or reuse, or continue) every search in `runs`, `jobs` at a time.
fn run_all(curvhop: &Path, setting: &Setting<'_>, runs: &[Run], jobs: usize) -> Result<()> {
    let next = Mutex::new(0usize);
    let failures = Mutex::new(Vec::<String>::new());
    let total = runs.len();
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(total.max(1)) {
            scope.spawn(|| {
                loop {
                    let index = {
                        let Ok(mut n) = next.lock() else { return };
                        let i = *n;
                        *n += 1;
                        i
                    };
                    let Some(run) = runs.get(index) else { return };
                    let began = Instant::now();
                    let outcome = run_one(curvhop, setting, run);
                    let line = match &outcome {
                        Ok(reused) => format!(
                            "[{}/{total}] {:?} {} seed {}: {}",
                            index + 1,
                            run.system,
                            run.moves.label(),
                            run.seed,
                            if *reused {
                                "reused".to_string()
                            } else {
                                format!("{:.1} s", began.elapsed().as_secs_f64())
                            }
                        ),
                        Err(e) => format!(
                            "[{}/{total}] {:?} {} seed {}: FAILED: {e:#}",
                            index + 1,
                            run.system,
                            run.moves.label(),
                            run.seed
                        ),
                    };
                    eprintln!("{line}");
                    if outcome.is_err()
                        && let Ok(mut f) = failures.lock()
                    {
                        f.push(line);
                    }
                }
            });
        }
    });
    let failures = failures.into_inner().unwrap_or_default();
    if !failures.is_empty() {
        bail!("{} runs failed:\n{}", failures.len(), failures.join("\n"));
    }
    Ok(())
}

/// One search; `Ok(true)` when a complete earlier run with the same config was reused.
fn run_one(curvhop: &Path, setting: &Setting<'_>, run: &Run) -> Result<bool> {
    let config = run.config(setting)?;
    let config_path = run.dir.join("run.toml");
    let out = run.dir.join("out");
    let same_config = std::fs::read_to_string(&config_path).is_ok_and(|old| old == config);
    if same_config && read_run(&out).is_ok_and(|f| f.summary["steps"].as_u64() == Some(run.steps)) {
        return Ok(true);
    }
    let resume = same_config && out.join("checkpoint.json").exists();
    if !resume {
        let _ = std::fs::remove_dir_all(&run.dir);
        std::fs::create_dir_all(&run.dir)
            .with_context(|| format!("creating {}", run.dir.display()))?;
        std::fs::write(&config_path, &config)
            .with_context(|| format!("writing {}", config_path.display()))?;
    }
    let mut command = Command::new(curvhop);
    // Clients that curvhop launches work under the run's own directory.
    command
        .current_dir(&run.dir)
        .arg("search")
        .arg(&config_path)
        .arg("--out")
        .arg(&out)
        .arg("--quiet");
    if resume {
        command.arg("--resume");
    }
    let output = command
        .output()
        .with_context(|| format!("starting {}", curvhop.display()))?;
    if !output.status.success() {
        bail!(
            "curvhop search {} ({}): {}",
            config_path.display(),
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    Ok(false)
}

/// Mean, minimum and maximum of `values`.
fn stats(values: &[f64]) -> Value {
    if values.is_empty() {
        return json!(null);
    }
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    json!({"mean": mean, "min": min, "max": max, "values": values})
}

/// `mean (min–max)` of a stats object, or `—`.
fn cell_text(stats: &Value, decimals: usize) -> String {
    let (Some(mean), Some(min), Some(max)) = (
        stats["mean"].as_f64(),
        stats["min"].as_f64(),
        stats["max"].as_f64(),
    ) else {
        return "—".into();
    };
    if min == max {
        format!("{mean:.decimals$}")
    } else {
        format!("{mean:.decimals$} ({min:.0}–{max:.0})")
    }
}

fn mean(stats: &Value) -> f64 {
    stats["mean"].as_f64().unwrap_or(f64::NAN)
}

/// The mean of `values`, 0 for none (a cell not run).
fn average(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len().max(1) as f64
}

/// The molecule (tag 0) of a structure alone, as a gas-phase structure.
fn molecule_of(structure: &Structure) -> Structure {
    let keep: Vec<usize> = (0..structure.len())
        .filter(|&i| structure.tags[i] == 0)
        .collect();
    // Unwrapped around the first atom by minimum image, so the molecule is whole.
    let first = keep.first().copied().unwrap_or(0);
    let origin = structure.positions.get(first).copied().unwrap_or([0.0; 3]);
    let positions = keep
        .iter()
        .map(|&i| {
            let d = structure.displacement(first, i).unwrap_or([0.0; 3]);
            [origin[0] + d[0], origin[1] + d[1], origin[2] + d[2]]
        })
        .collect();
    Structure::new(
        keep.iter().map(|&i| structure.numbers[i]).collect(),
        positions,
    )
}

// ---------------------------------------------------------------- Table I

/// The paper's Table I: unique intact minima of retinoic acid, 100 steps.
fn table1_cells(quick: bool) -> Vec<(Moves, Option<f64>)> {
    if quick {
        return vec![
            (Moves::cc(0.55), Some(1.0)),
            (Moves::curvilinear("dic", 25.0, true, 2.5), Some(9.0)),
        ];
    }
    let mut cells = vec![(Moves::cc(0.55), Some(1.0)), (Moves::cc(0.70), Some(0.0))];
    let drs = [0.55, 0.70, 0.90, 1.20];
    for (percent, paper) in [
        (10.0, [2.0, 2.0, 3.0, 3.0]),
        (25.0, [5.0, 2.0, 2.0, 1.0]),
        (100.0, [1.0, 3.0, 2.0, 1.0]),
    ] {
        for (dr, p) in drs.iter().zip(paper) {
            cells.push((Moves::curvilinear("dic", percent, false, *dr), Some(p)));
        }
    }
    for (dr, p) in [0.55, 0.70, 1.50, 2.00].iter().zip([2.0, 3.0, 8.0, 8.0]) {
        cells.push((Moves::curvilinear("dic", 10.0, true, *dr), Some(p)));
    }
    for (percent, paper) in [(25.0, [2.0, 4.0, 5.0, 9.0]), (100.0, [2.0, 6.0, 4.0, 9.0])] {
        for (dr, p) in [0.70, 0.90, 1.50, 2.50].iter().zip(paper) {
            cells.push((Moves::curvilinear("dic", percent, true, *dr), Some(p)));
        }
    }
    cells
}

/// The GFN2 subset of Table I: both CC rows, unconstrained DIC 25 % at
/// 0.70 and the constrained DIC cells where the paper finds the most.
fn table1_gfn2_cells() -> Vec<(Moves, Option<f64>)> {
    vec![
        (Moves::cc(0.55), Some(1.0)),
        (Moves::cc(0.70), Some(0.0)),
        (Moves::curvilinear("dic", 25.0, false, 0.70), Some(2.0)),
        (Moves::curvilinear("dic", 10.0, true, 1.5), Some(8.0)),
        (Moves::curvilinear("dic", 25.0, true, 2.5), Some(9.0)),
        (Moves::curvilinear("dic", 100.0, true, 2.5), Some(9.0)),
    ]
}

fn run_metrics(finished: &Finished) -> BTreeMap<&'static str, f64> {
    let s = &finished.summary;
    let steps = s["steps"].as_f64().unwrap_or(0.0).max(1.0);
    let start_intact = finished
        .checkpoint
        .minima
        .first()
        .is_some_and(|m| m.classification.intact);
    let get = |key: &str| s[key].as_f64().unwrap_or(f64::NAN);
    BTreeMap::from([
        (
            "unique_intact_minima_besides_start",
            get("unique_intact_minima") - if start_intact { 1.0 } else { 0.0 },
        ),
        ("dissociated_fraction", get("dissociated") / steps),
        ("revisits_of_start", get("revisits_of_start")),
        ("failed_steps", get("failed_steps")),
        ("redrawn_moves", get("redrawn_moves")),
        ("shortened_moves", get("shortened_moves")),
        ("mean_relax_steps", get("mean_relax_steps")),
        ("energy_evaluations", get("energy_evaluations")),
        ("wall_seconds", get("wall_seconds")),
    ])
}

/// Mean/min/max of each metric over the runs of a cell.
fn aggregate(per_run: &[BTreeMap<&'static str, f64>]) -> Value {
    let mut out = serde_json::Map::new();
    if let Some(first) = per_run.first() {
        for key in first.keys() {
            let values: Vec<f64> = per_run.iter().map(|m| m[key]).collect();
            out.insert((*key).to_string(), stats(&values));
        }
    }
    Value::Object(out)
}

// ---------------------------------------------------------- Tables II, III

/// The paper's Tables II and III: β-acid on Au(111), 100 steps; the paper's
/// rows (dissociations, starting geometry, different site, new structures).
fn table2_cells(quick: bool) -> Vec<(Moves, [f64; 4])> {
    if quick {
        return vec![
            (Moves::cc(0.5), [93.0, 7.0, 0.0, 0.0]),
            (
                Moves::curvilinear("cdic", 25.0, true, 1.5),
                [38.0, 3.0, 48.0, 11.0],
            ),
        ];
    }
    vec![
        (Moves::cc(0.25), [73.0, 24.0, 3.0, 0.0]),
        (Moves::cc(0.5), [93.0, 7.0, 0.0, 0.0]),
        (Moves::cc(1.0), [98.0, 2.0, 0.0, 0.0]),
        (
            Moves::curvilinear("cdic", 10.0, true, 1.5),
            [62.0, 8.0, 19.0, 11.0],
        ),
        (
            Moves::curvilinear("cdic", 25.0, true, 1.5),
            [38.0, 3.0, 48.0, 11.0],
        ),
        (
            Moves::curvilinear("cdic", 100.0, true, 1.5),
            [37.0, 30.0, 23.0, 10.0],
        ),
    ]
}

const TABLE2_ROWS: [&str; 5] = [
    "dissociations",
    "starting_geometry",
    "different_adsorption_site",
    "new_structures",
    "failed",
];

/// Every step of a β-acid run in one of the paper's rows: dissociated
/// (rejected before relaxation or a dissociated minimum), the starting
/// minimum again, the start's conformer at another site or orientation (a
/// different minimum of the whole system whose molecule, taken alone, is the
/// start's conformer), or a new structure (another conformer). Steps that
/// gave no minimum for another reason are `failed`.
fn table2_counts(finished: &Finished) -> Result<BTreeMap<&'static str, f64>> {
    let minima = &finished.checkpoint.minima;
    let Some(start) = minima.first() else {
        bail!("a run without minima");
    };
    let start_molecule = molecule_of(&start.structure);
    let all: Vec<usize> = (0..start_molecule.len()).collect();
    let comparer = Comparer::new(&start_molecule, &all, DuplicateOptions::default())?;
    let mut same_conformer: BTreeMap<usize, bool> = BTreeMap::new();
    let mut counts: BTreeMap<&'static str, f64> = TABLE2_ROWS.iter().map(|&r| (r, 0.0)).collect();
    for record in finished.records.iter().filter(|r| r.step > 0) {
        let row = if record.dissociated {
            "dissociations"
        } else if let Some(id) = record.minimum.filter(|_| record.error.is_none()) {
            if id == 0 {
                "starting_geometry"
            } else {
                let same = match same_conformer.get(&id) {
                    Some(&same) => same,
                    None => {
                        let Some(minimum) = minima.get(id) else {
                            bail!("step {} names minimum {id}, not stored", record.step);
                        };
                        let same = comparer
                            .superpose(&molecule_of(&minimum.structure), &start_molecule)
                            .is_some();
                        same_conformer.insert(id, same);
                        same
                    }
                };
                if same {
                    "different_adsorption_site"
                } else {
                    "new_structures"
                }
            }
        } else {
            "failed"
        };
        if let Some(count) = counts.get_mut(row) {
            *count += 1.0;
        }
    }
    Ok(counts)
}

// -------------------------------------------------------------- CH4/Ag(111)

/// The paper's methane runs: (moves, steps).
fn ch4_cells(quick: bool) -> Vec<(Moves, u64)> {
    if quick {
        return vec![
            (Moves::cc(0.4), 40),
            (Moves::curvilinear("cdic", 25.0, true, 1.25), 40),
        ];
    }
    vec![
        (Moves::cc(0.4), 600),
        (Moves::curvilinear("cdic", 25.0, true, 1.25), 500),
        (Moves::curvilinear("cdic", 75.0, true, 1.25), 500),
        (Moves::curvilinear("cdic", 25.0, false, 1.6), 500),
    ]
}

/// The carbon's lateral position of every intact relaxation, folded into the
/// primitive cell, and the nearest site of each.
fn ch4_sites(finished: &Finished, sites: &SurfaceSites) -> Vec<([f64; 2], SiteKind)> {
    let minima = &finished.checkpoint.minima;
    let mut out = Vec::new();
    for record in &finished.records {
        let (Some(id), Some(true)) = (record.minimum, record.intact) else {
            continue;
        };
        let Some(minimum) = minima.get(id) else {
            continue;
        };
        let Some(carbon) = (0..minimum.structure.len())
            .find(|&i| minimum.structure.tags[i] == 0 && minimum.structure.numbers[i] == 6)
        else {
            continue;
        };
        let p = minimum.structure.positions[carbon];
        let folded = sites.fold([p[0], p[1]]);
        out.push((folded, sites.nearest(folded).0));
    }
    out
}

/// Per step: relaxed intact, relaxed to CH3 + H, relaxed to other
/// fragments, or rejected before relaxation (a dissociated trial).
fn ch4_products(finished: &Finished) -> [f64; 4] {
    let mut counts = [0.0; 4];
    for record in finished.records.iter().filter(|r| r.step > 0) {
        match record.intact {
            Some(true) => counts[0] += 1.0,
            Some(false) if record.fragments.iter().any(|f| f == "CH3") => counts[1] += 1.0,
            Some(false) => counts[2] += 1.0,
            None if record.rejected_before_relax => counts[3] += 1.0,
            None => {}
        }
    }
    counts
}

/// Unique intact minima against step (the start counted at step 0).
fn unique_curve(finished: &Finished) -> Vec<(f64, f64)> {
    let minima = &finished.checkpoint.minima;
    let mut count = 0.0;
    let mut curve = Vec::new();
    for record in &finished.records {
        if record.new_minimum
            && record
                .minimum
                .and_then(|id| minima.get(id))
                .is_some_and(|m| m.classification.intact)
        {
            count += 1.0;
        }
        curve.push((record.step as f64, count));
    }
    curve
}

/// Unique intact minima over several runs of one seed, and which of `of`'s
/// minima are found by the others.
fn combined(runs: &[&Finished], of: usize, comparer: Comparer) -> Result<(usize, usize, usize)> {
    let mut store = MinimaStore::new(comparer.clone());
    let mut others = MinimaStore::new(comparer);
    for (k, run) in runs.iter().enumerate() {
        for minimum in run
            .checkpoint
            .minima
            .iter()
            .filter(|m| m.classification.intact)
        {
            store.record(
                &minimum.structure,
                minimum.energy,
                &minimum.classification,
                0,
                0,
            )?;
            if k != of {
                others.record(
                    &minimum.structure,
                    minimum.energy,
                    &minimum.classification,
                    0,
                    0,
                )?;
            }
        }
    }
    let intact_of: Vec<&Minimum> = runs[of]
        .checkpoint
        .minima
        .iter()
        .filter(|m| m.classification.intact)
        .collect();
    let mut found_by_others = 0;
    for m in &intact_of {
        if others.find(&m.structure, m.energy)?.is_some() {
            found_by_others += 1;
        }
    }
    Ok((store.len(), intact_of.len(), found_by_others))
}

// ------------------------------------------------------------------ figures

const COLOURS: [&str; 4] = ["#3b6fb6", "#e8893a", "#3a9b5c", "#b63b6f"];

/// Lines of (step, count) per method: the paper's fig-unique.
fn curves_plot(title: &str, series: &[(String, Vec<(f64, f64)>)]) -> String {
    let mut svg = Svg::new(640.0, 400.0);
    let xmax = series
        .iter()
        .flat_map(|(_, c)| c.iter().map(|p| p.0))
        .fold(1.0_f64, f64::max);
    let ymax = series
        .iter()
        .flat_map(|(_, c)| c.iter().map(|p| p.1))
        .fold(1.0_f64, f64::max);
    let frame = Frame {
        x: (0.0, xmax),
        y: (0.0, ymax * 1.1),
        left: 70.0,
        top: 40.0,
        width: 540.0,
        height: 300.0,
    };
    frame.axes(&mut svg, "step", "unique intact minima", title);
    for (k, (name, curve)) in series.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let points: Vec<(f64, f64)> = curve
            .iter()
            .map(|&(x, y)| (frame.px(x), frame.py(y)))
            .collect();
        svg.polyline(&points, &format!("stroke:{colour};stroke-width:2"));
        let y = 56.0 + 18.0 * k as f64;
        svg.rect(85.0, y - 9.0, 14.0, 10.0, colour);
        svg.text(105.0, y, "start", 12.0, name);
    }
    svg.finish()
}

/// Stacked bars of intact / CH3 + H / other / rejected per method: the paper's fig-stacked.
fn stacked_plot(bars: &[(String, [f64; 4])]) -> String {
    let mut svg = Svg::new(640.0, 400.0);
    let ymax = bars
        .iter()
        .map(|(_, c)| c.iter().sum::<f64>())
        .fold(1.0_f64, f64::max);
    let frame = Frame {
        x: (0.0, bars.len().max(1) as f64),
        y: (0.0, ymax * 1.1),
        left: 70.0,
        top: 40.0,
        width: 540.0,
        height: 280.0,
    };
    frame.axes(
        &mut svg,
        "",
        "steps (mean per run)",
        "CH4/Ag(111): what the steps gave",
    );
    for (k, (name, counts)) in bars.iter().enumerate() {
        let x0 = frame.px(k as f64 + 0.2);
        let w = frame.px(k as f64 + 0.8) - x0;
        let mut base = 0.0;
        for (j, c) in counts.iter().enumerate() {
            let top = frame.py(base + c);
            svg.rect(x0, top, w, frame.py(base) - top, COLOURS[j]);
            base += c;
        }
        svg.text(x0 + w / 2.0, 340.0, "middle", 11.0, name);
    }
    for (j, name) in [
        "relaxed, intact",
        "relaxed, CH3 + H",
        "relaxed, other",
        "rejected before relaxation",
    ]
    .iter()
    .enumerate()
    {
        let y = 56.0 + 18.0 * j as f64;
        svg.rect(440.0, y - 9.0, 14.0, 10.0, COLOURS[j]);
        svg.text(460.0, y, "start", 12.0, name);
    }
    svg.finish()
}

/// 2-D histograms of the folded carbon positions, one panel per method,
/// sites marked: the paper's fig-2dhist.
fn site_histograms(sites: &SurfaceSites, panels: &[(String, Vec<[f64; 2]>)]) -> String {
    const BINS: usize = 16;
    let [a, b] = sites.primitive;
    let panel_width = 300.0;
    let mut svg = Svg::new(panel_width * panels.len().max(1) as f64 + 20.0, 330.0);
    let corners = [[0.0, 0.0], a, [a[0] + b[0], a[1] + b[1]], b];
    let low = |k: usize| corners.iter().map(|c| c[k]).fold(f64::INFINITY, f64::min);
    let high = |k: usize| {
        corners
            .iter()
            .map(|c| c[k])
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let (x0, y0) = (low(0), low(1));
    let scale = 240.0 / (high(0) - x0).max(high(1) - y0).max(1e-9);
    for (k, (name, points)) in panels.iter().enumerate() {
        let ox = 30.0 + panel_width * k as f64;
        let oy = 290.0;
        let map = |u: f64, v: f64| {
            let x = u * a[0] + v * b[0];
            let y = u * a[1] + v * b[1];
            (ox + scale * (x - x0), oy - scale * (y - y0))
        };
        let mut grid = [[0usize; BINS]; BINS];
        for p in points {
            let [u, v] = sites.fractional([p[0] + sites.origin[0], p[1] + sites.origin[1]]);
            let (i, j) = (
                ((u * BINS as f64) as usize).min(BINS - 1),
                ((v * BINS as f64) as usize).min(BINS - 1),
            );
            grid[i][j] += 1;
        }
        let most = grid.iter().flatten().copied().max().unwrap_or(0).max(1) as f64;
        for (i, row) in grid.iter().enumerate() {
            for (j, &count) in row.iter().enumerate() {
                let (u0, v0) = (i as f64 / BINS as f64, j as f64 / BINS as f64);
                let d = 1.0 / BINS as f64;
                let corners = [
                    map(u0, v0),
                    map(u0 + d, v0),
                    map(u0 + d, v0 + d),
                    map(u0, v0 + d),
                ];
                let shade = if count == 0 {
                    "fill:#f4f4f4".to_string()
                } else {
                    format!(
                        "fill:#3b6fb6;fill-opacity:{:.3}",
                        0.15 + 0.85 * (count as f64 / most).sqrt()
                    )
                };
                svg.polygon(&corners, &format!("{shade};stroke:none"));
            }
        }
        let outline = [map(0.0, 0.0), map(1.0, 0.0), map(1.0, 1.0), map(0.0, 1.0)];
        svg.polygon(&outline, "fill:none;stroke:black;stroke-width:1");
        for &(kind, s) in &sites.sites {
            let [u, v] = sites.fractional([s[0] + sites.origin[0], s[1] + sites.origin[1]]);
            let (x, y) = map(u, v);
            let style = match kind {
                SiteKind::Top => "fill:none;stroke:#1a1a80;stroke-width:1.5",
                SiteKind::Bridge => "fill:none;stroke:#4a90d9;stroke-width:1",
                SiteKind::Fcc => "fill:none;stroke:#e06060;stroke-width:1.5",
                SiteKind::Hcp => "fill:none;stroke:#901010;stroke-width:1.5",
            };
            svg.circle(x, y, 4.0, style);
        }
        svg.text(
            ox + 130.0,
            24.0,
            "middle",
            12.0,
            &format!("{name} ({} intact relaxations)", points.len()),
        );
    }
    svg.finish()
}

// ------------------------------------------------------------------- report

/// One comparison a claim rests on, and whether it holds in each seed.
struct Pair {
    name: String,
    holds: Vec<bool>,
}

impl Pair {
    /// `name` holds in seed k when `test(a[k], b[k])`.
    fn new(name: String, a: &[f64], b: &[f64], test: impl Fn(f64, f64) -> bool) -> Self {
        Self {
            name,
            holds: a.iter().zip(b).map(|(&x, &y)| test(x, y)).collect(),
        }
    }

    fn text(&self) -> String {
        let n = self.holds.len();
        let k = self.holds.iter().filter(|&&h| h).count();
        format!("{} in {k} of {n} seeds", self.name)
    }
}

/// `true` when every cell a claim compares was run (it has pairs, each with seeds).
fn testable(pairs: &[Pair]) -> bool {
    !pairs.is_empty() && pairs.iter().all(|p| !p.holds.is_empty())
}

/// Seeds a comparison must hold in for a claim to be reproduced: 4 of 5, 3 of 3.
fn seeds_needed(seeds: usize) -> usize {
    (0.8 * seeds as f64).ceil() as usize
}

/// The verdict rule: *reproduced* when every pair holds in at least
/// [`seeds_needed`] seeds, *not reproduced* when every pair fails in that
/// many, *mixed* otherwise; *not testable with this engine* without pairs
/// (a cell the engine's subset does not run).
fn verdict_of(pairs: &[Pair]) -> &'static str {
    if !testable(pairs) {
        return "not testable with this engine";
    }
    let count = |p: &Pair| p.holds.iter().filter(|&&h| h).count();
    let need = |p: &Pair| seeds_needed(p.holds.len());
    if pairs.iter().all(|p| count(p) >= need(p)) {
        "reproduced"
    } else if pairs.iter().all(|p| p.holds.len() - count(p) >= need(p)) {
        "not reproduced"
    } else {
        "mixed"
    }
}

/// A claim of the paper and what each protocol's runs say of it.
struct Claim {
    claim: String,
    /// Per protocol: its verdict, the pairs, and the numbers behind them.
    verdicts: Vec<(Protocol, &'static str, String)>,
}

/// Whether a pair's comparison holds in one seed, from the two cells' values.
type SeedTest = dyn Fn(f64, f64) -> bool;

/// A claim's test: for one protocol, its pairs and the numbers behind them.
type ClaimTest<'a> = Box<dyn Fn(Protocol) -> (Vec<Pair>, String) + 'a>;

/// Per-seed metrics of every cell run: (protocol, table, cell slug) → one map per seed.
type Cells = BTreeMap<(&'static str, &'static str, String), Vec<BTreeMap<&'static str, f64>>>;

/// The per-seed values of `metric` in a cell; empty when the cell was not run.
fn seed_values(
    cells: &Cells,
    p: Protocol,
    table: &'static str,
    moves: &Moves,
    metric: &str,
) -> Vec<f64> {
    cells
        .get(&(p.name(), table, moves.slug()))
        .map(|runs| {
            runs.iter()
                .map(|m| m.get(metric).copied().unwrap_or(f64::NAN))
                .collect()
        })
        .unwrap_or_default()
}

/// Gradient evaluations per distinct intact minimum found (besides the
/// start) over a cell's runs: their sums' ratio; `None` when none was found.
fn evaluations_per_minimum(per_run: &[BTreeMap<&'static str, f64>]) -> Option<f64> {
    let evaluations: f64 = per_run.iter().map(|m| m["energy_evaluations"]).sum();
    let minima: f64 = per_run
        .iter()
        .map(|m| m["unique_intact_minima_besides_start"])
        .sum();
    (minima > 0.0).then(|| evaluations / minima)
}

fn per_minimum_text(value: Option<f64>) -> String {
    value.map_or_else(|| "—".into(), |v| format!("{:.1}k", v / 1000.0))
}

/// Where curvhop's protocol goes beyond the paper's in one table: more
/// distinct intact minima per run, fewer gradient evaluations per minimum.
fn beyond_the_paper(
    cells: &Cells,
    table: &'static str,
    moves: &[Moves],
    metric: &str,
) -> Option<String> {
    let mut more = Vec::new();
    let mut not_more = Vec::new();
    let mut cheaper = Vec::new();
    let mut not_cheaper = Vec::new();
    for m in moves {
        let get = |p: Protocol| cells.get(&(p.name(), table, m.slug()));
        let (Some(paper), Some(ours)) = (get(Protocol::Paper), get(Protocol::Curvhop)) else {
            continue;
        };
        let avg = |runs: &[BTreeMap<&'static str, f64>]| {
            average(&runs.iter().map(|r| r[metric]).collect::<Vec<_>>())
        };
        let (a, b) = (avg(paper), avg(ours));
        let label = format!("{} ({a:.1} → {b:.1})", m.label());
        if b > a {
            more.push(label)
        } else {
            not_more.push(label)
        }
        let (ea, eb) = (
            evaluations_per_minimum(paper),
            evaluations_per_minimum(ours),
        );
        let label = format!(
            "{} ({} → {})",
            m.label(),
            per_minimum_text(ea),
            per_minimum_text(eb)
        );
        match (ea, eb) {
            (_, Some(b)) if ea.is_none_or(|a| b < a) => cheaper.push(label),
            _ => not_cheaper.push(label),
        }
    }
    if more.is_empty() && not_more.is_empty() {
        return None;
    }
    let list = |v: &[String]| {
        if v.is_empty() {
            "none".to_string()
        } else {
            v.join(", ")
        }
    };
    Some(format!(
        "**Beyond the paper** (mean distinct intact minima per run, paper's protocol → \
         curvhop's; gradient evaluations per minimum found, the same way): more minima in \
         {} of {} cells: {}; not more in: {}. Fewer gradients per minimum in {} cells: {}; \
         not fewer in: {}.\n",
        more.len(),
        more.len() + not_more.len(),
        list(&more),
        list(&not_more),
        cheaper.len(),
        list(&cheaper),
        list(&not_cheaper),
    ))
}

/// Run `cargo xtask bench-paper`.
pub fn run(args: &[String]) -> Result<()> {
    let options = parse(args)?;
    let began = Instant::now();
    let root = project_root();
    let curvhop = curvhop_program()?;
    let engine = options.engine;
    let protocols = options.protocols.clone();
    let runs_root = root
        .join("target")
        .join(if options.quick {
            "paper-runs-quick"
        } else {
            "paper-runs"
        })
        .join(engine.name());
    // Runs with other settings live apart, so that they never replace the protocols' own.
    let set_suffix: String = options
        .sets
        .iter()
        .map(|(t, k, v)| {
            let v: String = v
                .chars()
                .filter(|c| c.is_ascii_alphanumeric() || *c == '.' || *c == '-')
                .collect();
            format!("+{t}.{k}={v}")
        })
        .collect();
    let wants = |table: &str| options.only.as_deref().is_none_or(|t| t == table);

    let table1: Vec<(Moves, Option<f64>)> = match engine {
        Engine::Embedded | Engine::Gfnff if wants("table1") => table1_cells(options.quick),
        Engine::Gfn2 if wants("table1") => {
            if options.quick {
                table1_cells(true)
            } else {
                table1_gfn2_cells()
            }
        }
        // The headline pair: the paper's reference CC row and its best cell.
        Engine::Dftb if wants("table1") => table1_cells(true),
        _ => Vec::new(),
    };
    let table2 = if engine == Engine::Embedded && wants("table2") {
        table2_cells(options.quick)
    } else {
        Vec::new()
    };
    let ch4 = if engine == Engine::Embedded && wants("ch4") {
        ch4_cells(options.quick)
    } else {
        Vec::new()
    };
    // `--cell`: a part of the tables now, the rest in later invocations.
    let known: Vec<String> = table1
        .iter()
        .map(|(m, _)| m.slug())
        .chain(table2.iter().map(|(m, _)| m.slug()))
        .chain(ch4.iter().map(|(m, _)| m.slug()))
        .collect();
    if let Some(unknown) = options.cells.iter().find(|c| !known.contains(c)) {
        bail!(
            "--cell {unknown}: not a cell of this engine's tables; cells: {}",
            known.join(", ")
        );
    }
    let chosen = |m: &Moves| options.cells.is_empty() || options.cells.contains(&m.slug());
    let table1: Vec<(Moves, Option<f64>)> = table1.into_iter().filter(|(m, _)| chosen(m)).collect();
    let table2: Vec<(Moves, [f64; 4])> = table2.into_iter().filter(|(m, _)| chosen(m)).collect();
    let ch4: Vec<(Moves, u64)> = ch4.into_iter().filter(|(m, _)| chosen(m)).collect();
    let gas_steps = if options.quick { 20 } else { 100 };
    let make =
        |protocol: Protocol, system: System, moves: &Moves, steps: u64, seed: u64, table: &str| {
            Run {
                system,
                protocol,
                moves: moves.clone(),
                seed,
                steps,
                dir: runs_root
                    .join(format!("{}{set_suffix}", protocol.name()))
                    .join(table)
                    .join(format!("{}-seed{seed}", moves.slug())),
            }
        };
    let seeds: Vec<u64> = (1..=options.seeds).collect();
    // Every cell of every table with its system and length, in the tables' order.
    let all_cells: Vec<(System, &str, &Moves, u64)> = table1
        .iter()
        .map(|(m, _)| (System::RetinoicAcid, "table1", m, gas_steps))
        .chain(
            table2
                .iter()
                .map(|(m, _)| (System::BetaAcidAu, "table2", m, gas_steps)),
        )
        .chain(
            ch4.iter()
                .map(|(m, steps)| (System::MethaneAg, "ch4", m, *steps)),
        )
        .collect();
    let mut runs = Vec::new();
    for &protocol in &protocols {
        for &(system, table, moves, steps) in &all_cells {
            for &seed in &seeds {
                runs.push(make(protocol, system, moves, steps, seed, table));
            }
        }
    }
    eprintln!(
        "bench-paper: {} runs ({} seeds each, protocols {}), engine {}, {} at a time",
        runs.len(),
        options.seeds,
        protocols
            .iter()
            .map(|p| p.name())
            .collect::<Vec<_>>()
            .join(" and "),
        engine.name(),
        options.jobs
    );
    // The client's Python once, before the job threads: its first use
    // installs it, which two threads must not do at once.
    let setting = Setting {
        engine,
        sets: &options.sets,
        client_python: match engine {
            Engine::Dftb => Some(dftb_python()?),
            _ => None,
        },
    };
    run_all(&curvhop, &setting, &runs, options.jobs)?;
    let run_seconds = began.elapsed().as_secs_f64();
    // The searches' own wall time, also for runs reused from an earlier invocation.
    let search_seconds: f64 = runs
        .iter()
        .filter_map(|run| read_run(&run.dir.join("out")).ok())
        .filter_map(|f| f.summary["wall_seconds"].as_f64())
        .sum();

    std::fs::create_dir_all(&options.out)
        .with_context(|| format!("creating {}", options.out.display()))?;
    let read = |protocol: Protocol,
                system: System,
                moves: &Moves,
                steps: u64,
                table: &str|
     -> Result<Vec<Finished>> {
        seeds
            .iter()
            .map(|&seed| {
                read_run(
                    &make(protocol, system, moves, steps, seed, table)
                        .dir
                        .join("out"),
                )
            })
            .collect()
    };

    let mut report = String::new();
    let mut results = serde_json::Map::new();
    let mut claims: Vec<Claim> = Vec::new();
    let mut cells: Cells = BTreeMap::new();
    let _ = writeln!(
        report,
        "# The seed paper's tables, reproduced with curvhop\n\n\
         Krautgasser, Panosetti, Palagin, Reuter, Maurer, J. Chem. Phys. 145, 084117 (2016).\n"
    );
    let command = {
        let mut c = String::from("cargo xtask bench-paper");
        if engine != Engine::Embedded {
            let _ = write!(c, " --engine {}", engine.name());
        }
        if let [only] = &protocols[..] {
            let _ = write!(c, " --protocol {}", only.name());
        }
        for (t, k, v) in &options.sets {
            let _ = write!(c, " --set '{t}.{k}={v}'");
        }
        for cell in &options.cells {
            let _ = write!(c, " --cell {cell}");
        }
        if options.quick {
            c.push_str(" --quick");
        }
        if options.seeds != if options.quick { 1 } else { 5 } {
            let _ = write!(c, " --seeds {}", options.seeds);
        }
        if let Some(t) = &options.only {
            let _ = write!(c, " --only {t}");
        }
        c
    };
    let _ = writeln!(
        report,
        "Command: `{command}`. Engine: {}. T_eff 300 K, acceptance against the lowest energy \
         found, fmax 0.025 eV/Å, {} seed{} per cell (mean, and min–max in parentheses, over \
         seeds). Unique minima are distinct intact minima as `curvhop search` counts them \
         (README: \"unique minima\": every atom of the molecule, hydrogens included, under the \
         automorphisms of its bond graph).\n",
        engine.describe(),
        options.seeds,
        if options.seeds == 1 { "" } else { "s" }
    );
    let _ = writeln!(report, "Protocols, side by side in every table:\n");
    for &p in &protocols {
        let what = match p {
            Protocol::Paper => {
                "what the paper's code did (winak's `betterhopping.py`): the first-order \
                 step B̃⁻¹Δd applied once (`realize = \"linear\"`, no redraw, no \
                 shortening); every trial relaxed, none rejected before relaxation (the \
                 paper's analysis sorted the dissociated minima out afterwards, as the counts \
                 here do); the walker moves to intact minima only"
            }
            Protocol::Curvhop => {
                "`curvhop search` with its defaults: curvilinear steps back-transformed \
                 iteratively, redrawn when unrealizable; a curvilinear trial with a broken \
                 bond is rejected before relaxation (and one with a new contact as \
                 `[search] new_contacts` says); Cartesian trials are all relaxed"
            }
        };
        let _ = writeln!(
            report,
            "- *{}* — {what}; optimizer {}.",
            p.name(),
            p.optimizer_text(engine)
        );
    }
    if !options.sets.is_empty() {
        let _ = writeln!(
            report,
            "- Set on top of both: {}.",
            options
                .sets
                .iter()
                .map(|(t, k, v)| format!("`[{t}] {k} = {v}`"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let _ = writeln!(
        report,
        "\nVerdicts: a claim is *reproduced* when, for each pair of cells it compares (named \
         with it), it holds in at least {} of the {} seeds (seed k of one cell against seed k \
         of the other); *not reproduced* when it fails in that many for each pair; *mixed* \
         otherwise; *not testable with this engine* when the engine's runs lack a cell it needs.\n",
        seeds_needed(seeds.len()),
        seeds.len()
    );
    let slash = |values: Vec<String>| values.join(" / ");
    let protocol_names = slash(protocols.iter().map(|p| p.name().to_string()).collect());

    // Table I.
    if !table1.is_empty() {
        let columns: String = protocols
            .iter()
            .map(|p| format!(" {} protocol |", p.name()))
            .collect();
        let rules: String = protocols.iter().map(|_| " ---: |").collect();
        let _ = writeln!(
            report,
            "## Table I — retinoic acid in the gas phase, {gas_steps} steps\n\n\
             Unique intact minima found besides the start (the paper's number, which is 0 \
             for CC at dr 0.70, so the start is not counted), then per protocol ({protocol_names}): \
             the fraction of steps that dissociated (rejected before relaxation or relaxed to a \
             dissociated minimum), revisits of the start, failed steps, gradient evaluations \
             per minimum found and mean optimizer steps per relaxation (the polish to \
             `[duplicates] polish_fmax` included).\n\n\
             | method | dr | paper |{columns} dissociated | start revisits | failed | gradients per minimum | relax steps |\n\
             | --- | ---: | ---: |{rules} ---: | ---: | ---: | ---: | ---: |"
        );
        let mut rows = Vec::new();
        for (moves, paper) in &table1 {
            let mut row = moves.json();
            row["paper_unique_intact_minima"] = json!(paper);
            let mut unique = Vec::new();
            let (mut dissociated, mut revisits, mut failed, mut per_minimum, mut relax_steps) =
                (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
            for &p in &protocols {
                let finished = read(p, System::RetinoicAcid, moves, gas_steps, "table1")?;
                let metrics: Vec<_> = finished.iter().map(run_metrics).collect();
                let agg = aggregate(&metrics);
                let per = evaluations_per_minimum(&metrics);
                unique.push(cell_text(&agg["unique_intact_minima_besides_start"], 1));
                dissociated.push(format!(
                    "{:.0} %",
                    100.0 * mean(&agg["dissociated_fraction"])
                ));
                revisits.push(format!("{:.1}", mean(&agg["revisits_of_start"])));
                failed.push(format!("{:.1}", mean(&agg["failed_steps"])));
                per_minimum.push(per_minimum_text(per));
                relax_steps.push(format!("{:.0}", mean(&agg["mean_relax_steps"])));
                let mut cell = agg;
                cell["evaluations_per_minimum"] = json!(per);
                row["protocols"][p.name()] = cell;
                cells.insert((p.name(), "table1", moves.slug()), metrics);
            }
            let _ = writeln!(
                report,
                "| {} | {:.2} | {} |{} {} | {} | {} | {} | {} |",
                moves.method(),
                moves.step_width,
                paper.map_or("—".into(), |p| format!("{p:.0}")),
                unique.iter().map(|u| format!(" {u} |")).collect::<String>(),
                slash(dissociated),
                slash(revisits),
                slash(failed),
                slash(per_minimum),
                slash(relax_steps),
            );
            rows.push(row);
        }
        report.push('\n');
        let cell_moves: Vec<Moves> = table1.iter().map(|(m, _)| m.clone()).collect();
        let find = |method: &str, dr: f64| {
            cell_moves
                .iter()
                .find(|m| m.method() == method && (m.step_width - dr).abs() < 1e-9)
                .cloned()
        };
        let values = |p: Protocol, m: &Option<Moves>, metric: &str| {
            m.as_ref()
                .map_or_else(Vec::new, |m| seed_values(&cells, p, "table1", m, metric))
        };
        const UNIQUE: &str = "unique_intact_minima_besides_start";
        const DISSOCIATED: &str = "dissociated_fraction";
        let pair = |p: Protocol, a: &Option<Moves>, b: &Option<Moves>, metric: &str, what: &str| {
            let name = match (a, b) {
                (Some(a), Some(b)) => format!("{} {what} {}", a.label(), b.label()),
                _ => "a cell not run".to_string(),
            };
            Pair::new(
                name,
                &values(p, a, metric),
                &values(p, b, metric),
                |x, y| x > y,
            )
        };
        let mut table1_claims: Vec<(String, ClaimTest<'_>)> = Vec::new();
        {
            let cc70 = find("CC", 0.70);
            table1_claims.push((
                "CC moves tear retinoic acid apart at dr ≥ 0.70 (Table I: no intact minimum)"
                    .into(),
                Box::new(move |p| {
                    let v = values(p, &cc70, DISSOCIATED);
                    let pairs = vec![Pair::new(
                        "CC dr 0.70: more than half the steps dissociated".into(),
                        &v,
                        &v,
                        |x, _| x > 0.5,
                    )];
                    let numbers = format!(
                        "dissociated steps per seed: {}",
                        v.iter()
                            .map(|x| format!("{:.0} %", 100.0 * x))
                            .collect::<Vec<_>>()
                            .join(", ")
                    );
                    (pairs, numbers)
                }),
            ));
        }
        let unconstrained: Vec<Moves> = cell_moves
            .iter()
            .filter(|m| !m.constrained)
            .cloned()
            .collect();
        {
            let large = find("constr. DIC 25 %", 2.5);
            let unconstrained = unconstrained.clone();
            table1_claims.push((
                "constrained DICs at large dr find more unique intact minima than CC or unconstrained DICs".into(),
                Box::new(move |p| {
                    let pairs: Vec<Pair> = unconstrained
                        .iter()
                        .map(|m| pair(p, &large, &Some(m.clone()), UNIQUE, "finds more than"))
                        .collect();
                    let best = unconstrained
                        .iter()
                        .map(|m| {
                            let v = values(p, &Some(m.clone()), UNIQUE);
                            average(&v)
                        })
                        .fold(f64::NEG_INFINITY, f64::max);
                    let l = values(p, &large, UNIQUE);
                    let numbers = format!(
                        "constr. DIC 25 % dr 2.5: {:.1} on average; best CC or unconstrained DIC cell: {best:.1}",
                        average(&l)
                    );
                    (pairs, numbers)
                }),
            ));
        }
        {
            let mut compared = Vec::new();
            for cc in cell_moves.iter().filter(|m| m.coords == "cartesian") {
                for dic in unconstrained
                    .iter()
                    .filter(|m| m.coords == "dic" && (m.step_width - cc.step_width).abs() < 1e-9)
                {
                    compared.push((dic.clone(), cc.clone()));
                }
            }
            table1_claims.push((
                "unconstrained DIC moves find more unique intact minima than CC moves at every dr"
                    .into(),
                Box::new(move |p| {
                    let pairs: Vec<Pair> = compared
                        .iter()
                        .map(|(d, c)| {
                            pair(
                                p,
                                &Some(d.clone()),
                                &Some(c.clone()),
                                UNIQUE,
                                "finds more than",
                            )
                        })
                        .collect();
                    (pairs, String::new())
                }),
            ));
        }
        {
            let mut compared = Vec::new();
            for a in &cell_moves {
                for b in &cell_moves {
                    let same_dr = (a.step_width - b.step_width).abs() < 1e-9;
                    let cc_dic = a.coords == "cartesian" && b.coords == "dic" && !b.constrained;
                    let dic_constrained = a.coords == "dic"
                        && !a.constrained
                        && b.constrained
                        && (a.fraction - b.fraction).abs() < 1e-9;
                    if same_dr && (cc_dic || dic_constrained) {
                        compared.push((a.clone(), b.clone()));
                    }
                }
            }
            let cell_moves = cell_moves.clone();
            table1_claims.push((
                "dissociations fall from CC (up to 95 %) to DIC (up to 75 %) to constrained DIC (as low as 33 %)".into(),
                Box::new(move |p| {
                    let pairs: Vec<Pair> = compared
                        .iter()
                        .map(|(a, b)| pair(p, &Some(a.clone()), &Some(b.clone()), DISSOCIATED, "dissociates more often than"))
                        .collect();
                    let share = |keep: &dyn Fn(&Moves) -> bool, largest: bool| {
                        let means = cell_moves.iter().filter(|m| keep(m)).map(|m| {
                            let v = values(p, &Some(m.clone()), DISSOCIATED);
                            100.0 * average(&v)
                        });
                        if largest {
                            means.fold(f64::NEG_INFINITY, f64::max)
                        } else {
                            means.fold(f64::INFINITY, f64::min)
                        }
                    };
                    let numbers = format!(
                        "CC up to {:.0} %, unconstrained DIC up to {:.0} %, constrained DIC as low as {:.0} %",
                        share(&|m: &Moves| m.coords == "cartesian", true),
                        share(&|m: &Moves| m.coords == "dic" && !m.constrained, true),
                        share(&|m: &Moves| m.constrained, false)
                    );
                    (pairs, numbers)
                }),
            ));
        }
        for (claim, test) in &table1_claims {
            claims.push(Claim {
                claim: claim.clone(),
                verdicts: protocols
                    .iter()
                    .map(|&p| {
                        let (pairs, numbers) = test(p);
                        (p, verdict_of(&pairs), claim_numbers(&pairs, &numbers))
                    })
                    .collect(),
            });
        }
        if let Some(text) = beyond_the_paper(&cells, "table1", &cell_moves, UNIQUE) {
            let _ = writeln!(report, "{text}");
        }
        results.insert("table1".into(), Value::Array(rows));
    }

    // Tables II and III.
    if !table2.is_empty() {
        let _ = writeln!(
            report,
            "## Tables II and III — β-ionylideneacetic acid on Au(111), {gas_steps} steps\n\n\
             The (5×5) six-layer slab of `tests/data`, fixed as in the paper. Every step is \
             counted in one row: *dissociations* (rejected before relaxation, or relaxed to a \
             dissociated minimum), *starting geometry* (relaxed into the starting minimum), \
             *different adsorption site* (a different minimum of the whole system whose \
             molecule, compared alone — all its atoms under the bond graph's symmetry, any \
             rigid motion — is the start's conformer: the start at another site or \
             orientation), *new structures* (another conformer); then failed steps and gradient \
             evaluations per distinct intact minimum of the whole system (sites and \
             orientations count). Paper / {protocol_names} protocol.\n\n\
             | method | dr | dissociations | starting geometry | different site | new structures | failed | gradients per minimum |\n\
             | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
        );
        let mut rows = Vec::new();
        for (moves, paper) in &table2 {
            let mut row = moves.json();
            row["paper"] = json!({
                "dissociations": paper[0], "starting_geometry": paper[1],
                "different_adsorption_site": paper[2], "new_structures": paper[3],
            });
            let mut columns: Vec<Vec<String>> = vec![Vec::new(); TABLE2_ROWS.len() + 1];
            for (k, column) in columns.iter_mut().enumerate().take(TABLE2_ROWS.len()) {
                if let Some(p) = paper.get(k) {
                    column.push(format!("{p:.0}"));
                }
            }
            for &p in &protocols {
                let finished = read(p, System::BetaAcidAu, moves, gas_steps, "table2")?;
                let mut per_run = Vec::new();
                for f in &finished {
                    let mut counts = table2_counts(f)?;
                    counts.extend(run_metrics(f));
                    per_run.push(counts);
                }
                let agg = aggregate(&per_run);
                for (k, name) in TABLE2_ROWS.iter().enumerate() {
                    columns[k].push(cell_text(&agg[*name], 1));
                }
                let per = evaluations_per_minimum(&per_run);
                columns[TABLE2_ROWS.len()].push(per_minimum_text(per));
                let mut cell = agg;
                cell["evaluations_per_minimum"] = json!(per);
                row["protocols"][p.name()] = cell;
                cells.insert((p.name(), "table2", moves.slug()), per_run);
            }
            let _ = writeln!(
                report,
                "| {} | {:.2} |{}",
                moves.method(),
                moves.step_width,
                columns
                    .into_iter()
                    .map(|c| format!(" {} |", c.join(" / ")))
                    .collect::<String>()
            );
            rows.push(row);
        }
        report.push('\n');
        let cell_moves: Vec<Moves> = table2.iter().map(|(m, _)| m.clone()).collect();
        let cc: Vec<Moves> = cell_moves
            .iter()
            .filter(|m| m.coords == "cartesian")
            .cloned()
            .collect();
        let cdic: Vec<Moves> = cell_moves
            .iter()
            .filter(|m| m.coords != "cartesian")
            .cloned()
            .collect();
        let values =
            |p: Protocol, m: &Moves, metric: &str| seed_values(&cells, p, "table2", m, metric);
        let every =
            |p: Protocol, metric: &str, what: &str, test: &dyn Fn(f64, f64) -> bool| -> Vec<Pair> {
                let mut pairs = Vec::new();
                for a in &cdic {
                    for b in &cc {
                        pairs.push(Pair::new(
                            format!("{} {what} {}", a.label(), b.label()),
                            &values(p, a, metric),
                            &values(p, b, metric),
                            test,
                        ));
                    }
                }
                pairs
            };
        let means = |p: Protocol, cellset: &[Moves], metric: &str| -> String {
            cellset
                .iter()
                .map(|m| {
                    let v = values(p, m, metric);
                    format!("{} {:.1}", m.label(), average(&v))
                })
                .collect::<Vec<_>>()
                .join(", ")
        };
        let table2_claims: [(&str, &str, &str, &SeedTest); 3] = [
            (
                "constrained CDIC moves cut the dissociations of β-acid on Au(111) (Tables II, III)",
                "dissociations",
                "dissociates less often than",
                &|x, y| x < y,
            ),
            (
                "constrained CDIC moves find new structures of β-acid on Au(111) where CC finds none",
                "new_structures",
                "finds new structures where none are found by",
                &|x, y| x > 0.0 && y == 0.0,
            ),
            (
                "β-acid's lateral sampling: CC at most 3 steps to a different site, constrained CDIC 19–48",
                "different_adsorption_site",
                "reaches a different site more often than",
                &|x, y| x > y,
            ),
        ];
        for (claim, metric, what, test) in table2_claims {
            claims.push(Claim {
                claim: claim.into(),
                verdicts: protocols
                    .iter()
                    .map(|&p| {
                        let pairs = every(p, metric, what, test);
                        let numbers = format!(
                            "{metric} per run: {}; {}",
                            means(p, &cc, metric),
                            means(p, &cdic, metric)
                        );
                        (p, verdict_of(&pairs), claim_numbers(&pairs, &numbers))
                    })
                    .collect(),
            });
        }
        if let Some(text) = beyond_the_paper(
            &cells,
            "table2",
            &cell_moves,
            "unique_intact_minima_besides_start",
        ) {
            let _ = writeln!(report, "{text}");
        }
        results.insert("table2".into(), Value::Array(rows));
    }

    // CH4 on Ag(111).
    if !ch4.is_empty() {
        let reference = atoms::io::read_first(&root.join("examples/ch4_ag111_2x2x4.extxyz"))?;
        let molecule: Vec<usize> = (0..reference.len())
            .filter(|&i| reference.tags[i] == 0)
            .collect();
        let sites = SurfaceSites::detect(&reference, &molecule)?;
        let kinds = [
            SiteKind::Top,
            SiteKind::Bridge,
            SiteKind::Fcc,
            SiteKind::Hcp,
        ];
        let _ = writeln!(
            report,
            "## CH4 on Ag(111)\n\n\
             The (2×2) four-layer slab, bottom two layers fixed, CH4 on a top site with one H \
             up, relaxed.\n\n\
             | method | dr | steps | protocol | unique intact minima | top / bridge / fcc / hcp (intact relaxations) | mean relax steps | failed | gradients per minimum |\n\
             | --- | ---: | ---: | --- | ---: | --- | ---: | ---: | ---: |"
        );
        let mut rows = Vec::new();
        let mut figures_done = false;
        let mut combined_json = serde_json::Map::new();
        // After the table, so that its rows stay one table.
        let mut combined_text = String::new();
        for &p in &protocols {
            let mut all: Vec<(Moves, Vec<Finished>)> = Vec::new();
            for (moves, steps) in &ch4 {
                all.push((
                    moves.clone(),
                    read(p, System::MethaneAg, moves, *steps, "ch4")?,
                ));
            }
            let mut curves = Vec::new();
            let mut panels = Vec::new();
            let mut bars = Vec::new();
            for ((moves, finished), (_, steps)) in all.iter().zip(&ch4) {
                let mut per_run = Vec::new();
                let mut site_counts: BTreeMap<SiteKind, f64> = BTreeMap::new();
                let mut points = Vec::new();
                for f in finished {
                    let mut metrics = run_metrics(f);
                    let mut seen: BTreeMap<SiteKind, f64> = BTreeMap::new();
                    for (point, kind) in ch4_sites(f, &sites) {
                        *seen.entry(kind).or_default() += 1.0;
                        points.push(point);
                    }
                    for (kind, n) in &seen {
                        *site_counts.entry(*kind).or_default() += n;
                    }
                    metrics.insert("site_kinds", seen.len() as f64);
                    metrics.insert(
                        "unique_intact_minima",
                        f.summary["unique_intact_minima"]
                            .as_f64()
                            .unwrap_or(f64::NAN),
                    );
                    let curve = unique_curve(f);
                    let at = |step: f64| {
                        curve
                            .iter()
                            .take_while(|(s, _)| *s <= step)
                            .last()
                            .map_or(0.0, |c| c.1)
                    };
                    metrics.insert("unique_at_step_100", at(100.0));
                    metrics.insert("unique_at_step_150", at(150.0));
                    metrics.insert("unique_at_end", at(f64::INFINITY));
                    per_run.push(metrics);
                }
                let agg = aggregate(&per_run);
                let per = options.seeds as f64;
                let site_text: Vec<String> = kinds
                    .iter()
                    .map(|k| format!("{:.0}", site_counts.get(k).copied().unwrap_or(0.0) / per))
                    .collect();
                let per_minimum = evaluations_per_minimum(&per_run);
                let _ = writeln!(
                    report,
                    "| {} | {:.2} | {steps} | {} | {} | {} | {:.0} | {} | {} |",
                    moves.method(),
                    moves.step_width,
                    p.name(),
                    cell_text(&agg["unique_intact_minima"], 1),
                    site_text.join(" / "),
                    mean(&agg["mean_relax_steps"]),
                    cell_text(&agg["failed_steps"], 1),
                    per_minimum_text(per_minimum),
                );
                let mut products = [0.0; 4];
                for f in finished {
                    let counts = ch4_products(f);
                    for k in 0..4 {
                        products[k] += counts[k] / per;
                    }
                }
                bars.push((moves.method(), products));
                if let Some(first) = finished.first() {
                    curves.push((format!("{} (seed 1)", moves.label()), unique_curve(first)));
                }
                panels.push((moves.method(), points));
                rows.push(json!({
                    "protocol": p.name(),
                    "method": moves.method(),
                    "step_width": moves.step_width,
                    "steps": steps,
                    "sites_per_run": kinds.iter().map(|k| (k.name(), site_counts.get(k).copied().unwrap_or(0.0) / per)).collect::<BTreeMap<_, _>>(),
                    "products_per_run": {"intact": products[0], "CH3 + H": products[1], "other": products[2], "rejected_before_relax": products[3]},
                    "evaluations_per_minimum": per_minimum,
                    "curvhop": agg,
                }));
                cells.insert((p.name(), "ch4", moves.slug()), per_run);
            }
            // The figures show curvhop's protocol (or the one protocol run).
            if !figures_done && (p == Protocol::Curvhop || protocols.len() == 1) {
                figures_done = true;
                std::fs::write(
                    options.out.join("ch4_unique_minima.svg"),
                    curves_plot(
                        &format!(
                            "CH4/Ag(111), {} protocol: unique intact minima against step",
                            p.name()
                        ),
                        &curves,
                    ),
                )?;
                std::fs::write(
                    options.out.join("ch4_sites.svg"),
                    site_histograms(&sites, &panels),
                )?;
                std::fs::write(options.out.join("ch4_products.svg"), stacked_plot(&bars))?;
            }
            // Combined as in the paper: CC and the constrained CDIC runs, seed by seed.
            let like_paper: Vec<&(Moves, Vec<Finished>)> = all
                .iter()
                .filter(|(m, _)| m.coords == "cartesian" || m.constrained)
                .collect();
            let mut combined_counts = Vec::new();
            let mut cc_counts = Vec::new();
            let mut cc_found = Vec::new();
            for s in 0..seeds.len() {
                let runs: Vec<&Finished> =
                    like_paper.iter().filter_map(|(_, f)| f.get(s)).collect();
                let Some(start) = runs.first().and_then(|r| r.checkpoint.minima.first()) else {
                    continue;
                };
                let comparer = Comparer::new(
                    &start.structure,
                    &molecule,
                    runs[0].checkpoint.duplicates.clone(),
                )?;
                let (total, cc_minima, found) = combined(&runs, 0, comparer)?;
                combined_counts.push(total as f64);
                cc_counts.push(cc_minima as f64);
                cc_found.push((cc_minima, found));
            }
            let names: Vec<String> = like_paper.iter().map(|(m, _)| m.label()).collect();
            let _ = writeln!(
                combined_text,
                "{} protocol, combined over {} (seed by seed, as the paper combines): {} unique \
                 intact minima (paper: 20); CC's {} (paper: 8 of the 20). CC minima also found by a \
                 constrained CDIC run of the same seed: {} (paper: every one).\n",
                p.name(),
                names.join(", "),
                cell_text(&stats(&combined_counts), 1),
                cell_text(&stats(&cc_counts), 1),
                cc_found
                    .iter()
                    .map(|(n, f)| format!("{f} of {n}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            combined_json.insert(
                p.name().into(),
                json!({"cells": names, "combined_unique_intact_minima": stats(&combined_counts),
                       "cc_unique_intact_minima": stats(&cc_counts), "cc_minima_found_by_constrained_cdic": cc_found}),
            );
            // Claims.
            let cc = all
                .iter()
                .find(|(m, _)| m.coords == "cartesian")
                .map(|(m, _)| m.clone());
            let constrained: Vec<Moves> = all
                .iter()
                .filter(|(m, _)| m.constrained)
                .map(|(m, _)| m.clone())
                .collect();
            let cdic: Vec<Moves> = all
                .iter()
                .filter(|(m, _)| m.coords == "cdic")
                .map(|(m, _)| m.clone())
                .collect();
            let values = |m: &Option<Moves>, metric: &str| {
                m.as_ref()
                    .map_or_else(Vec::new, |m| seed_values(&cells, p, "ch4", m, metric))
            };
            let cc_label = cc.as_ref().map_or_else(|| "CC".to_string(), Moves::label);
            let mut found_all = Vec::new();
            let mut all_of = Vec::new();
            for (n, f) in &cc_found {
                found_all.push(*f as f64);
                all_of.push(*n as f64);
            }
            let ch4_claims: Vec<(String, Vec<Pair>, String)> = vec![
                (
                    "CDIC moves visit all four adsorption sites of CH4 on Ag(111) while CC moves do not".into(),
                    cdic.iter()
                        .map(|m| {
                            Pair::new(
                                format!("{} visits all four sites and {cc_label} not", m.label()),
                                &values(&Some(m.clone()), "site_kinds"),
                                &values(&cc, "site_kinds"),
                                |x, y| x == 4.0 && y < 4.0,
                            )
                        })
                        .collect(),
                    format!(
                        "site kinds visited per run: {cc_label} {}; {}",
                        cell_text(&stats(&values(&cc, "site_kinds")), 1),
                        cdic.iter()
                            .map(|m| format!("{} {}", m.label(), cell_text(&stats(&values(&Some(m.clone()), "site_kinds")), 1)))
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ),
                (
                    "constrained CDIC relaxations of CH4 on Ag(111) are shorter than CC ones (paper: 267–309 against 528 BFGS steps)".into(),
                    constrained
                        .iter()
                        .map(|m| {
                            Pair::new(
                                format!("{} relaxes in fewer steps than {cc_label}", m.label()),
                                &values(&Some(m.clone()), "mean_relax_steps"),
                                &values(&cc, "mean_relax_steps"),
                                |x, y| x < y,
                            )
                        })
                        .collect(),
                    String::new(),
                ),
                (
                    "every CH4/Ag(111) minimum that CC moves find is found again by a constrained CDIC run".into(),
                    vec![Pair::new(
                        format!("every minimum of {cc_label} found again by a constrained CDIC run of its seed"),
                        &found_all,
                        &all_of,
                        |x, y| x == y,
                    )],
                    String::new(),
                ),
                (
                    "CC finds fewer than half of the combined CH4/Ag(111) minima (paper: 8 of 20)".into(),
                    vec![Pair::new(
                        format!("{cc_label} finds fewer than half of the combined count"),
                        &cc_counts,
                        &combined_counts,
                        |x, y| x < 0.5 * y,
                    )],
                    String::new(),
                ),
                (
                    "constrained CDIC reaches twice CC's count of CH4/Ag(111) minima by about step 100".into(),
                    constrained
                        .iter()
                        .map(|m| {
                            Pair::new(
                                format!("{} at step 100 has at least twice {cc_label}'s count", m.label()),
                                &values(&Some(m.clone()), "unique_at_step_100"),
                                &values(&cc, "unique_at_step_100"),
                                |x, y| x >= 2.0 * y,
                            )
                        })
                        .collect(),
                    String::new(),
                ),
                (
                    "CC finds no new CH4/Ag(111) minimum after about step 150".into(),
                    vec![Pair::new(
                        format!("{cc_label} finds nothing new after step 150"),
                        &values(&cc, "unique_at_end"),
                        &values(&cc, "unique_at_step_150"),
                        |x, y| x == y,
                    )],
                    format!(
                        "{cc_label}: {} unique at step 150, {} at the end",
                        cell_text(&stats(&values(&cc, "unique_at_step_150")), 1),
                        cell_text(&stats(&values(&cc, "unique_at_end")), 1)
                    ),
                ),
            ];
            for (claim, pairs, numbers) in ch4_claims {
                let verdict = (p, verdict_of(&pairs), claim_numbers(&pairs, &numbers));
                match claims.iter_mut().find(|c| c.claim == claim) {
                    Some(c) => c.verdicts.push(verdict),
                    None => claims.push(Claim {
                        claim,
                        verdicts: vec![verdict],
                    }),
                }
            }
        }
        let _ = writeln!(report, "\n{combined_text}");
        let _ = writeln!(
            report,
            "![unique minima](ch4_unique_minima.svg)\n\n\
             Carbon positions of every intact relaxation folded into the primitive surface \
             cell (all seeds; circles: top dark blue, bridge light blue, fcc light red, hcp \
             dark red):\n\n![sites](ch4_sites.svg)\n\n![products](ch4_products.svg)\n"
        );
        let cell_moves: Vec<Moves> = ch4.iter().map(|(m, _)| m.clone()).collect();
        if let Some(text) = beyond_the_paper(
            &cells,
            "ch4",
            &cell_moves,
            "unique_intact_minima_besides_start",
        ) {
            let _ = writeln!(report, "{text}");
        }
        results.insert(
            "ch4".into(),
            json!({"runs": rows, "combined": Value::Object(combined_json)}),
        );
    }

    if !claims.is_empty() {
        let _ = writeln!(report, "## The paper's claims\n");
        for c in &claims {
            let _ = writeln!(report, "- {}", c.claim);
            for (p, verdict, numbers) in &c.verdicts {
                let _ = writeln!(
                    report,
                    "  - {} protocol: **{verdict}** — {numbers}.",
                    p.name()
                );
            }
        }
        report.push('\n');
    }
    if !options.quick && options.out.join("NOTES.md").exists() {
        let _ = writeln!(
            report,
            "Notes on the committed run, where the engine explains a difference: [NOTES.md](NOTES.md).\n"
        );
    }
    let total = began.elapsed().as_secs_f64();
    let _ = writeln!(
        report,
        "Time: the {} searches took {search_seconds:.0} s of wall time one by one ({:.0} s \
         with {} at a time on this machine's {} cores); this invocation took {total:.0} s \
         ({run_seconds:.0} s running searches; runs whose config was unchanged since an \
         earlier invocation were reused).",
        runs.len(),
        search_seconds / options.jobs as f64,
        options.jobs,
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    results.insert(
        "claims".into(),
        Value::Array(
            claims
                .iter()
                .map(|c| {
                    json!({
                        "claim": c.claim,
                        "verdicts": c.verdicts.iter().map(|(p, v, n)| json!({"protocol": p.name(), "verdict": v, "numbers": n})).collect::<Vec<_>>(),
                    })
                })
                .collect(),
        ),
    );
    results.insert("engine".into(), json!(engine.name()));
    results.insert(
        "protocols".into(),
        json!(protocols.iter().map(|p| p.name()).collect::<Vec<_>>()),
    );
    results.insert(
        "sets".into(),
        json!(
            options
                .sets
                .iter()
                .map(|(t, k, v)| format!("{t}.{k}={v}"))
                .collect::<Vec<_>>()
        ),
    );
    results.insert(
        "verdict_rule".into(),
        json!(format!(
            "each pair holds in at least {} of {} seeds",
            seeds_needed(seeds.len()),
            seeds.len()
        )),
    );
    results.insert("seeds".into(), json!(options.seeds));
    results.insert("quick".into(), json!(options.quick));
    results.insert("command".into(), json!(command));
    results.insert("seconds".into(), json!(total));
    results.insert("search_seconds".into(), json!(search_seconds));
    let name = if engine == Engine::Embedded {
        "README.md".to_string()
    } else {
        format!("table1_{}.md", engine.name())
    };
    std::fs::write(options.out.join(&name), &report)?;
    let json_name = if engine == Engine::Embedded {
        "results.json".to_string()
    } else {
        format!("results_{}.json", engine.name())
    };
    std::fs::write(
        options.out.join(&json_name),
        serde_json::to_string_pretty(&Value::Object(results))? + "\n",
    )?;
    println!(
        "bench-paper: wrote {} and {} in {total:.0} s",
        options.out.join(&name).display(),
        options.out.join(&json_name).display()
    );
    Ok(())
}

/// A claim's pairs with their seed counts, then its numbers; for a claim
/// without pairs (or a pair without seeds), that its cells were not run.
fn claim_numbers(pairs: &[Pair], numbers: &str) -> String {
    if !testable(pairs) {
        return "the cells it compares are not among this engine's runs".into();
    }
    let mut text = pairs.iter().map(Pair::text).collect::<Vec<_>>().join("; ");
    if !numbers.is_empty() {
        if !text.is_empty() {
            text.push_str(". ");
        }
        text.push_str(numbers);
    }
    text
}
