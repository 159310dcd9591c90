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

use crate::bench::{curvhop_program, project_root};

/// Which energy model the molecule runs use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Engine {
    /// The embedded models: valence for molecules, composite for surfaces.
    Embedded,
    /// GFN-FF through libxtb (Table I only).
    Gfnff,
    /// GFN2-xTB through libxtb (a subset of Table I).
    Gfn2,
}

impl Engine {
    fn name(self) -> &'static str {
        match self {
            Engine::Embedded => "embedded",
            Engine::Gfnff => "gfnff",
            Engine::Gfn2 => "gfn2",
        }
    }

    /// The `[potential]` table for the gas-phase molecule.
    fn molecule_potential(self) -> &'static str {
        match self {
            Engine::Embedded => "[potential]\nkind = \"valence\"\n",
            Engine::Gfnff => "[potential]\nkind = \"xtb\"\nmethod = \"gfnff\"\n",
            Engine::Gfn2 => "[potential]\nkind = \"xtb\"\nmethod = \"gfn2\"\n",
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
        }
    }
}

/// The settings of `cargo xtask bench-paper`.
struct Options {
    engine: Engine,
    seeds: u64,
    quick: bool,
    only: Option<String>,
    out: PathBuf,
    jobs: usize,
}

const USAGE: &str = "usage: cargo xtask bench-paper [--engine embedded|gfnff|gfn2] [--seeds N] \
                     [--quick] [--only table1|table2|ch4] [--out DIR] [--jobs N]";

fn parse(args: &[String]) -> Result<Options> {
    let mut options = Options {
        engine: Engine::Embedded,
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
                    other => bail!("unknown engine `{other}`; {USAGE}"),
                }
            }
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

    fn toml(&self, subsystem: bool) -> String {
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
        }
        text
    }
}

/// One search: a system, its moves, a seed and a length.
#[derive(Clone, Debug)]
struct Run {
    system: System,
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

    fn config(&self, engine: Engine) -> String {
        let (potential, surface) = match self.system {
            System::RetinoicAcid => (engine.molecule_potential(), false),
            System::BetaAcidAu => (COMPOSITE_AU, true),
            System::MethaneAg => (COMPOSITE_AG, true),
        };
        let mut text = format!(
            "# cargo xtask bench-paper: {}\nstructure = \"{}\"\nseed = {}\n{potential}[search]\nsteps = {}\ntemperature = 300.0\nacceptance = \"lowest\"\n",
            self.moves.label(),
            self.structure().display(),
            self.seed,
            self.steps
        );
        if surface {
            text.push_str("molecules = [\"tag:0\"]\n");
        }
        text.push_str("[relax]\nfmax = 0.025\n");
        text.push_str(&self.moves.toml(surface));
        text
    }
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
fn run_all(curvhop: &Path, engine: Engine, runs: &[Run], jobs: usize) -> Result<()> {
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
                    let outcome = run_one(curvhop, engine, run);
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
fn run_one(curvhop: &Path, engine: Engine, run: &Run) -> Result<bool> {
    let config = run.config(engine);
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
    command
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

/// The GFN2 subset of Table I: the paper's reference CC row and its best
/// constrained DIC cells.
fn table1_gfn2_cells() -> Vec<(Moves, Option<f64>)> {
    vec![
        (Moves::cc(0.55), Some(1.0)),
        (Moves::curvilinear("dic", 25.0, true, 1.5), Some(5.0)),
        (Moves::curvilinear("dic", 25.0, true, 2.5), Some(9.0)),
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

/// A claim of the paper and what this run says of it.
struct Claim {
    claim: &'static str,
    verdict: &'static str,
    numbers: String,
}

fn verdict(holds: bool, reversed: bool) -> &'static str {
    if holds {
        "reproduced"
    } else if reversed {
        "reversed"
    } else {
        "not reproduced"
    }
}

/// Run `cargo xtask bench-paper`.
pub fn run(args: &[String]) -> Result<()> {
    let options = parse(args)?;
    let began = Instant::now();
    let root = project_root();
    let curvhop = curvhop_program()?;
    let runs_root = root
        .join("target")
        .join(if options.quick {
            "paper-runs-quick"
        } else {
            "paper-runs"
        })
        .join(options.engine.name());
    let wants = |table: &str| options.only.as_deref().is_none_or(|t| t == table);
    let engine = options.engine;

    let table1: Vec<(Moves, Option<f64>)> = match engine {
        Engine::Embedded | Engine::Gfnff if wants("table1") => table1_cells(options.quick),
        Engine::Gfn2 if wants("table1") => {
            if options.quick {
                table1_cells(true)
            } else {
                table1_gfn2_cells()
            }
        }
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
    let gas_steps = if options.quick { 20 } else { 100 };
    let make = |system: System, moves: &Moves, steps: u64, seed: u64, table: &str| Run {
        system,
        moves: moves.clone(),
        seed,
        steps,
        dir: runs_root
            .join(table)
            .join(format!("{}-seed{seed}", moves.slug())),
    };
    let seeds: Vec<u64> = (1..=options.seeds).collect();
    let mut runs = Vec::new();
    for (moves, _) in &table1 {
        for &seed in &seeds {
            runs.push(make(System::RetinoicAcid, moves, gas_steps, seed, "table1"));
        }
    }
    for (moves, _) in &table2 {
        for &seed in &seeds {
            runs.push(make(System::BetaAcidAu, moves, gas_steps, seed, "table2"));
        }
    }
    for (moves, steps) in &ch4 {
        for &seed in &seeds {
            runs.push(make(System::MethaneAg, moves, *steps, seed, "ch4"));
        }
    }
    eprintln!(
        "bench-paper: {} runs ({} seeds each), engine {}, {} at a time",
        runs.len(),
        options.seeds,
        engine.name(),
        options.jobs
    );
    run_all(&curvhop, engine, &runs, options.jobs)?;
    let run_seconds = began.elapsed().as_secs_f64();
    // The searches' own wall time, also for runs reused from an earlier invocation.
    let search_seconds: f64 = runs
        .iter()
        .filter_map(|run| read_run(&run.dir.join("out")).ok())
        .filter_map(|f| f.summary["wall_seconds"].as_f64())
        .sum();

    std::fs::create_dir_all(&options.out)
        .with_context(|| format!("creating {}", options.out.display()))?;
    let read = |system: System, moves: &Moves, steps: u64, table: &str| -> Result<Vec<Finished>> {
        seeds
            .iter()
            .map(|&seed| read_run(&make(system, moves, steps, seed, table).dir.join("out")))
            .collect()
    };

    let mut report = String::new();
    let mut results = serde_json::Map::new();
    let mut claims: Vec<Claim> = Vec::new();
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
        "Command: `{command}`. Engine: {}. Optimizer: L-BFGS, fmax 0.025 eV/Å. \
         T_eff 300 K, acceptance against the lowest energy found, {} seed{} per cell \
         (mean, and min–max in parentheses, over seeds). Unique minima are distinct \
         minima as `curvhop search` counts them (README: \"unique minima\").\n",
        engine.describe(),
        options.seeds,
        if options.seeds == 1 { "" } else { "s" }
    );

    // Table I.
    if !table1.is_empty() {
        let _ = writeln!(
            report,
            "## Table I — retinoic acid in the gas phase, {gas_steps} steps\n\n\
             Unique intact minima found besides the start (the paper's number, which is 0 \
             for CC at dr 0.70, so the start is not counted), with the fraction of steps \
             that dissociated (rejected before relaxation or relaxed to a dissociated \
             minimum), revisits of the start, steps whose move was redrawn, failed steps \
             and mean optimizer steps per relaxation (the polish to `[duplicates] \
             polish_fmax` included).\n\n\
             | method | dr | paper | curvhop | dissociated | start revisits | redrawn | failed | relax steps |\n\
             | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
        );
        let mut rows = Vec::new();
        for (moves, paper) in &table1 {
            let finished = read(System::RetinoicAcid, moves, gas_steps, "table1")?;
            let metrics: Vec<_> = finished.iter().map(run_metrics).collect();
            let agg = aggregate(&metrics);
            let _ = writeln!(
                report,
                "| {} | {:.2} | {} | {} | {:.0} % | {} | {} | {} | {:.0} |",
                moves.method(),
                moves.step_width,
                paper.map_or("—".into(), |p| format!("{p:.0}")),
                cell_text(&agg["unique_intact_minima_besides_start"], 1),
                100.0 * mean(&agg["dissociated_fraction"]),
                cell_text(&agg["revisits_of_start"], 1),
                cell_text(&agg["redrawn_moves"], 1),
                cell_text(&agg["failed_steps"], 1),
                mean(&agg["mean_relax_steps"]),
            );
            let mut row = moves.json();
            row["paper_unique_intact_minima"] = json!(paper);
            row["curvhop"] = agg;
            rows.push(row);
        }
        report.push('\n');
        let find = |method: &str, dr: f64| {
            rows.iter().find(|r| {
                r["method"] == method && (r["step_width"].as_f64().unwrap_or(0.0) - dr).abs() < 1e-9
            })
        };
        let unique = |r: Option<&Value>| {
            r.map_or(f64::NAN, |r| {
                mean(&r["curvhop"]["unique_intact_minima_besides_start"])
            })
        };
        if let Some(cc70) = find("CC", 0.70) {
            let fraction = mean(&cc70["curvhop"]["dissociated_fraction"]);
            let failed = mean(&cc70["curvhop"]["failed_steps"]) / gas_steps as f64;
            claims.push(Claim {
                claim: "CC moves tear retinoic acid apart at dr ≥ 0.70 (Table I: no intact minimum)",
                // Steps that failed say nothing either way; with many of
                // them the fraction that dissociated is no verdict.
                verdict: if failed > 0.1 {
                    "not decided"
                } else {
                    verdict(fraction > 0.5, fraction < 0.2)
                },
                numbers: format!(
                    "CC dr 0.70: {:.0} % of the steps dissociated, {:.0} % failed, {:.1} unique \
                     intact minima",
                    100.0 * fraction,
                    100.0 * failed,
                    unique(Some(cc70))
                ),
            });
        }
        let large: Vec<f64> = ["constr. DIC 25 %", "constr. DIC 100 %"]
            .iter()
            .map(|m| unique(find(m, 2.5)))
            .filter(|x| x.is_finite())
            .collect();
        let others: Vec<f64> = rows
            .iter()
            .filter(|r| r["constrained"] == false)
            .map(|r| mean(&r["curvhop"]["unique_intact_minima_besides_start"]))
            .collect();
        if !large.is_empty() && !others.is_empty() {
            let best_large = large.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let best_other = others.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            claims.push(Claim {
                claim: "constrained DICs at large dr find more unique intact minima than CC or unconstrained DICs",
                verdict: verdict(best_large > best_other, best_large < best_other),
                numbers: format!(
                    "best constr. DIC at dr 2.5: {best_large:.1}; best CC or unconstrained DIC cell: {best_other:.1}"
                ),
            });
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
             molecule, compared alone — heavy atoms under the bond graph's symmetry, any \
             rigid motion — is the start's conformer: the start at another site or \
             orientation), *new structures* (another conformer). Paper / curvhop. As in \
             `curvhop search` by default, curvilinear trials are checked for broken bonds and \
             new contacts before relaxation and rejected as dissociations; Cartesian trials are \
             all relaxed and count as dissociations when the relaxed molecule's bonds differ \
             from the start's.\n\n\
             | method | dr | dissociations | starting geometry | different site | new structures | failed |\n\
             | --- | ---: | ---: | ---: | ---: | ---: | ---: |"
        );
        let mut rows = Vec::new();
        for (moves, paper) in &table2 {
            let finished = read(System::BetaAcidAu, moves, gas_steps, "table2")?;
            let mut per_run = Vec::new();
            for f in &finished {
                per_run.push(table2_counts(f)?);
            }
            let agg = aggregate(&per_run);
            let mut line = format!("| {} | {:.2} |", moves.method(), moves.step_width);
            for (k, row) in TABLE2_ROWS.iter().enumerate() {
                let ours = cell_text(&agg[*row], 1);
                match paper.get(k) {
                    Some(p) => {
                        let _ = write!(line, " {p:.0} / {ours} |");
                    }
                    None => {
                        let _ = write!(line, " {ours} |");
                    }
                }
            }
            let _ = writeln!(report, "{line}");
            let metrics: Vec<_> = finished.iter().map(run_metrics).collect();
            let mut row = moves.json();
            row["paper"] = json!({
                    "dissociations": paper[0], "starting_geometry": paper[1],
                "different_adsorption_site": paper[2], "new_structures": paper[3],
            });
            row["curvhop"] = agg;
            row["runs"] = aggregate(&metrics);
            rows.push(row);
        }
        report.push('\n');
        let by = |cc: bool, key: &str| -> Vec<f64> {
            rows.iter()
                .filter(|r| (r["coords"] == "cartesian") == cc)
                .map(|r| mean(&r["curvhop"][key]))
                .collect()
        };
        let avg = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let (cc_d, cdic_d) = (
            avg(&by(true, "dissociations")),
            avg(&by(false, "dissociations")),
        );
        let (cc_new, cdic_new) = (
            by(true, "new_structures")
                .iter()
                .copied()
                .fold(0.0_f64, f64::max),
            avg(&by(false, "new_structures")),
        );
        claims.push(Claim {
            claim: "constrained CDIC moves cut the dissociations of β-acid on Au(111) (Tables II, III)",
            verdict: verdict(cdic_d < cc_d, cdic_d > cc_d),
            numbers: format!(
                "dissociated steps per 100: CC {cc_d:.1}, constr. CDIC {cdic_d:.1} (means over cells and seeds)"
            ),
        });
        claims.push(Claim {
            claim: "constrained CDIC moves find new structures of β-acid on Au(111) where CC finds none",
            verdict: verdict(
                cdic_new > 0.0 && cc_new == 0.0,
                cc_new > cdic_new,
            ),
            numbers: format!(
                "new structures: CC at most {cc_new:.1} per run, constr. CDIC {cdic_new:.1} on average"
            ),
        });
        results.insert("table2".into(), Value::Array(rows));
    }

    // CH4 on Ag(111).
    if !ch4.is_empty() {
        let reference = atoms::io::read_first(&root.join("examples/ch4_ag111_2x2x4.extxyz"))?;
        let molecule: Vec<usize> = (0..reference.len())
            .filter(|&i| reference.tags[i] == 0)
            .collect();
        let sites = SurfaceSites::detect(&reference, &molecule)?;
        let mut all: Vec<(Moves, Vec<Finished>)> = Vec::new();
        for (moves, steps) in &ch4 {
            all.push((
                moves.clone(),
                read(System::MethaneAg, moves, *steps, "ch4")?,
            ));
        }
        let _ = writeln!(
            report,
            "## CH4 on Ag(111)\n\n\
             The (2×2) four-layer slab, bottom two layers fixed, CH4 on a top site with one H \
             up, relaxed.\n\n\
             | method | dr | steps | unique intact minima | top / bridge / fcc / hcp (intact relaxations) | mean relax steps | failed |\n\
             | --- | ---: | ---: | ---: | --- | ---: | ---: |"
        );
        let mut rows = Vec::new();
        let mut curves = Vec::new();
        let mut panels = Vec::new();
        let mut bars = Vec::new();
        for ((moves, finished), (_, steps)) in all.iter().zip(&ch4) {
            let metrics: Vec<_> = finished.iter().map(run_metrics).collect();
            let agg = aggregate(&metrics);
            let mut site_counts: BTreeMap<SiteKind, f64> = BTreeMap::new();
            let mut points = Vec::new();
            for f in finished {
                for (p, kind) in ch4_sites(f, &sites) {
                    *site_counts.entry(kind).or_default() += 1.0;
                    points.push(p);
                }
            }
            let per = options.seeds as f64;
            let kinds = [
                SiteKind::Top,
                SiteKind::Bridge,
                SiteKind::Fcc,
                SiteKind::Hcp,
            ];
            let site_text: Vec<String> = kinds
                .iter()
                .map(|k| format!("{:.0}", site_counts.get(k).copied().unwrap_or(0.0) / per))
                .collect();
            let unique: Vec<f64> = finished
                .iter()
                .map(|f| {
                    f.summary["unique_intact_minima"]
                        .as_f64()
                        .unwrap_or(f64::NAN)
                })
                .collect();
            let _ = writeln!(
                report,
                "| {} | {:.2} | {steps} | {} | {} | {:.0} | {} |",
                moves.method(),
                moves.step_width,
                cell_text(&stats(&unique), 1),
                site_text.join(" / "),
                mean(&agg["mean_relax_steps"]),
                cell_text(&agg["failed_steps"], 1),
            );
            let mut products = [0.0; 4];
            for f in finished {
                let p = ch4_products(f);
                for k in 0..4 {
                    products[k] += p[k] / per;
                }
            }
            bars.push((moves.method(), products));
            if let Some(first) = finished.first() {
                curves.push((format!("{} (seed 1)", moves.label()), unique_curve(first)));
            }
            panels.push((moves.method(), points));
            rows.push(json!({
                "method": moves.method(),
                "step_width": moves.step_width,
                "steps": steps,
                "unique_intact_minima": stats(&unique),
                "sites_per_run": kinds.iter().map(|k| (k.name(), site_counts.get(k).copied().unwrap_or(0.0) / per)).collect::<BTreeMap<_, _>>(),
                "products_per_run": {"intact": products[0], "CH3 + H": products[1], "other": products[2], "rejected_before_relax": products[3]},
                "curvhop": agg,
            }));
        }
        report.push('\n');
        // Combined over methods, seed by seed.
        let mut combined_counts = Vec::new();
        let mut cc_found = Vec::new();
        for s in 0..seeds.len() {
            let runs: Vec<&Finished> = all.iter().filter_map(|(_, f)| f.get(s)).collect();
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
            cc_found.push((cc_minima, found));
        }
        let _ = writeln!(
            report,
            "Combined over the four methods (seed by seed): {} unique intact minima (paper: 20). \
             CC minima also found by a CDIC run: {} (paper: every one of CC's 8).\n",
            cell_text(&stats(&combined_counts), 1),
            cc_found
                .iter()
                .map(|(n, f)| format!("{f} of {n}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let _ = writeln!(
            report,
            "![unique minima](ch4_unique_minima.svg)\n\n\
             Carbon positions of every intact relaxation folded into the primitive surface \
             cell (all seeds; circles: top dark blue, bridge light blue, fcc light red, hcp \
             dark red):\n\n![sites](ch4_sites.svg)\n\n![products](ch4_products.svg)\n"
        );
        std::fs::write(
            options.out.join("ch4_unique_minima.svg"),
            curves_plot("CH4/Ag(111): unique intact minima against step", &curves),
        )?;
        std::fs::write(
            options.out.join("ch4_sites.svg"),
            site_histograms(&sites, &panels),
        )?;
        std::fs::write(options.out.join("ch4_products.svg"), stacked_plot(&bars))?;
        // Claims.
        let site_kinds = |row: &Value| {
            row["sites_per_run"].as_object().map_or(0, |m| {
                m.values()
                    .filter(|v| v.as_f64().unwrap_or(0.0) > 0.0)
                    .count()
            })
        };
        if let Some(cc) = rows.first() {
            let cdic_all = rows[1..].iter().any(|r| site_kinds(r) == 4);
            claims.push(Claim {
                claim: "CDIC moves visit all four adsorption sites of CH4 on Ag(111) while CC moves do not",
                verdict: verdict(
                    cdic_all && site_kinds(cc) < 4,
                    !cdic_all && site_kinds(cc) == 4,
                ),
                numbers: rows
                    .iter()
                    .map(|r| format!("{}: {} of 4 sites", r["method"].as_str().unwrap_or(""), site_kinds(r)))
                    .collect::<Vec<_>>()
                    .join("; "),
            });
            let cc_steps = mean(&cc["curvhop"]["mean_relax_steps"]);
            let constrained: Vec<f64> = rows[1..]
                .iter()
                .filter(|r| {
                    r["method"]
                        .as_str()
                        .is_some_and(|m| m.starts_with("constr."))
                })
                .map(|r| mean(&r["curvhop"]["mean_relax_steps"]))
                .collect();
            if !constrained.is_empty() {
                let worst = constrained
                    .iter()
                    .copied()
                    .fold(f64::NEG_INFINITY, f64::max);
                let best = constrained.iter().copied().fold(f64::INFINITY, f64::min);
                claims.push(Claim {
                    claim: "constrained CDIC relaxations of CH4 on Ag(111) are shorter than CC ones (paper: 267–309 against 528 BFGS steps)",
                    verdict: verdict(worst < cc_steps, best > cc_steps),
                    numbers: format!(
                        "mean optimizer steps per relaxation (L-BFGS, the polish to \
                         [duplicates] polish_fmax included): CC {cc_steps:.0}, constr. CDIC \
                         {best:.0}–{worst:.0}"
                    ),
                });
            }
        }
        let (cc_total, cc_found_total) = cc_found
            .iter()
            .fold((0, 0), |(n, f), (cn, cf)| (n + cn, f + cf));
        if !cc_found.is_empty() {
            claims.push(Claim {
                claim: "every CH4/Ag(111) minimum that CC moves find is also found by a CDIC run",
                verdict: verdict(cc_found_total == cc_total, cc_found_total * 2 < cc_total),
                numbers: format!(
                    "{cc_found_total} of the {cc_total} CC minima (all seeds) also found by a CDIC \
                     run of the same seed; combined over the four methods {:.1} unique intact \
                     minima per seed (paper: 20)",
                    mean(&stats(&combined_counts))
                ),
            });
        }
        results.insert(
            "ch4".into(),
            json!({"runs": rows, "combined_unique_intact_minima": stats(&combined_counts),
                   "cc_minima_found_by_cdic": cc_found}),
        );
    }

    if !claims.is_empty() {
        let _ = writeln!(report, "## The paper's claims\n");
        for c in &claims {
            let _ = writeln!(report, "- **{}** — {}: {}.", c.verdict, c.claim, c.numbers);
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
                .map(|c| json!({"claim": c.claim, "verdict": c.verdict, "numbers": c.numbers}))
                .collect(),
        ),
    );
    results.insert("engine".into(), json!(engine.name()));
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
