//! The optimizers inside a search: 100-step basin-hopping searches of
//! retinoic acid (valence model, constrained DIC 25 % at dr 2.0, new
//! contacts relaxed), seeds 1 and 2, with each local optimizer; distinct
//! intact minima, gradient evaluations, and the share of relaxations that
//! end in the minimum the trial was displaced from. The distinct minima are
//! also counted independently: every intact minimum of `minima.extxyz`
//! relaxed on by small L-BFGS steps to fmax 1e-5 eV/Å, then grouped with
//! curvhop's minima identity. A search polishes its minima to `polish_fmax`
//! only (3e-4 eV/Å by default; at 1e-3 the valence model's soft torsions
//! left them some 0.1 Å short of the minimum, so one minimum could count
//! more than once).

use std::path::Path;
use std::process::Command;

use anyhow::{Context, Result, ensure};
use atoms::{InfoValue, Structure};
use minima::store::Comparer;
use potentials::{Potential, Valence};
use relax::{OptimizerKind, RelaxOptions, relax};

use crate::bench::{Row, curvhop_program, project_root};
use crate::relax_trials::{comparer, finish_options, settle};

/// Seeds of each optimizer's search.
const SEEDS: [u64; 2] = [1, 2];

/// The search's config with `optimizer` and `seed` (the structure by
/// absolute path, a TOML literal string: no escapes).
fn config(structure: &Path, optimizer: OptimizerKind, seed: u64) -> String {
    let structure = structure.display();
    format!(
        "structure = '{structure}'\nseed = {seed}\n\n[potential]\nkind = \"valence\"\n\n\
         [search]\nsteps = 100\ntemperature = 300.0\nnew_contacts = \"relax\"\n\n\
         [relax]\noptimizer = \"{optimizer}\"\n\n\
         [moves]\ncoords = \"dic\"\nfraction = 0.25\nstep_width = 2.0\nconstrain = [\"stretches\"]\n"
    )
}

/// What one search's `steps.jsonl` says of its relaxations.
#[derive(Debug, Default, PartialEq)]
struct Returns {
    /// Trials that were relaxed to a minimum (the start not counted).
    relaxed: usize,
    /// Those that ended in the walker's current minimum, the one the trial was displaced from.
    in_current: usize,
}

/// Count the relaxations of a one-walker search that end in the walker's current minimum.
fn returns(steps_log: &str) -> Result<Returns> {
    let mut current = None;
    let mut counts = Returns::default();
    for (number, line) in steps_log.lines().enumerate() {
        let step: serde_json::Value = serde_json::from_str(line)
            .with_context(|| format!("steps.jsonl line {}", number + 1))?;
        let minimum = step["minimum"].as_u64();
        if step["move"] == "start" {
            current = minimum;
            continue;
        }
        if let Some(id) = minimum {
            counts.relaxed += 1;
            if Some(id) == current {
                counts.in_current += 1;
            }
            if step["accepted"] == true {
                current = Some(id);
            }
        }
    }
    Ok(counts)
}

/// The intact minima of `minima.extxyz` relaxed on to fmax 1e-5 eV/Å and
/// grouped by curvhop's minima identity: how many distinct ones there are.
fn recount(model: &dyn Potential, comparer: &Comparer, minima_file: &Path) -> Result<usize> {
    let mut distinct: Vec<(Structure, f64)> = Vec::new();
    for minimum in atoms::io::read_file(minima_file)? {
        if minimum.info.get("intact") != Some(&InfoValue::Bool(true)) {
            continue;
        }
        let (settled, energy) = settle(model, &minimum, &minimum)?.with_context(|| {
            format!(
                "{}: minimum {:?} did not relax on to fmax {} eV/Å",
                minima_file.display(),
                minimum.info.get("minimum"),
                finish_options().fmax
            )
        })?;
        let mut known = false;
        for (structure, known_energy) in &distinct {
            if comparer.same(structure, *known_energy, &settled, energy)? {
                known = true;
                break;
            }
        }
        if !known {
            distinct.push((settled, energy));
        }
    }
    Ok(distinct.len())
}

/// Run the searches; report minima, evaluations and returns per optimizer and seed.
pub fn run() -> Result<Vec<Row>> {
    let curvhop = curvhop_program()?;
    let directory = project_root().join("target/bench/relax_search");
    std::fs::create_dir_all(&directory)?;
    let structure = project_root().join("examples/retinoic_acid.extxyz");
    let case =
        "retinoic acid, valence; constrained DIC 25 %, dr 2.0, new contacts relaxed, 100 steps";
    let start = atoms::io::read_first(&structure)?;
    let model = Valence::new(&start)?;
    // As a search builds its comparer: from its relaxed start.
    let relaxed_start = relax(&model, &start, &RelaxOptions::default())?;
    let comparer = comparer(&relaxed_start.structure)?;
    let mut rows = Vec::new();
    let mut totals = Vec::new();
    for optimizer in [
        OptimizerKind::Internal,
        OptimizerKind::Lbfgs,
        OptimizerKind::Bfgs,
        OptimizerKind::Fire,
    ] {
        let (mut minima, mut recounted_minima, mut evaluations) = (0.0, 0.0, 0.0);
        for seed in SEEDS {
            let stem = format!("{optimizer}_{seed}");
            let path = directory.join(format!("{stem}.toml"));
            std::fs::write(&path, config(&structure, optimizer, seed))?;
            let out = directory.join(&stem);
            if out.exists() {
                std::fs::remove_dir_all(&out)?;
            }
            let output = Command::new(&curvhop)
                .arg("search")
                .arg(&path)
                .arg("--out")
                .arg(&out)
                .args(["--quiet", "--json"])
                .output()
                .context("running curvhop search")?;
            ensure!(
                output.status.success(),
                "curvhop search {}: {}",
                path.display(),
                String::from_utf8_lossy(&output.stderr)
            );
            let summary: serde_json::Value =
                serde_json::from_slice(&output.stdout).context("curvhop search --json output")?;
            let number = |key: &str| {
                summary[key]
                    .as_f64()
                    .with_context(|| format!("summary lacks {key}"))
            };
            let found = number("unique_intact_minima")?;
            let spent = number("energy_evaluations")?;
            let counts = returns(&std::fs::read_to_string(out.join("steps.jsonl"))?)?;
            let recounted = recount(&model, &comparer, &out.join("minima.extxyz"))? as f64;
            eprintln!(
                "{optimizer} seed {seed}: {found} distinct intact minima ({recounted} relaxed on \
                 to 1e-5 eV/Å), {spent} evaluations, {} of {} relaxations back in the current minimum",
                counts.in_current, counts.relaxed
            );
            minima += found;
            recounted_minima += recounted;
            evaluations += spent;
            let code = format!("curvhop {optimizer}, seed {seed}");
            for (value, unit) in [
                (found, "distinct intact minima"),
                (
                    recounted,
                    "distinct intact minima, relaxed on to 1e-5 eV/Å and grouped again",
                ),
                (spent, "gradient evaluations"),
                (counts.relaxed as f64, "relaxations"),
                (
                    counts.in_current as f64 / counts.relaxed.max(1) as f64,
                    "share of relaxations ending in the current minimum",
                ),
                (
                    1e3 * recounted / spent,
                    "distinct intact minima (relaxed on and grouped again) per 1000 evaluations",
                ),
            ] {
                rows.push(Row {
                    case: case.into(),
                    code: code.clone(),
                    value,
                    unit: unit.into(),
                });
            }
        }
        totals.push((optimizer, minima, recounted_minima, evaluations));
    }
    let bfgs = totals
        .iter()
        .find(|(kind, ..)| *kind == OptimizerKind::Bfgs)
        .map(|&(_, m, r, e)| (m, r, e))
        .context("no BFGS searches")?;
    for (optimizer, minima, recounted, evaluations) in &totals {
        let code = format!("curvhop {optimizer} / curvhop bfgs, seeds 1–2");
        for (value, unit) in [
            (minima / bfgs.0, "× distinct intact minima"),
            (
                recounted / bfgs.1,
                "× distinct intact minima, relaxed on and grouped again",
            ),
            (evaluations / bfgs.2, "× gradient evaluations"),
        ] {
            rows.push(Row {
                case: case.into(),
                code: code.clone(),
                value,
                unit: unit.into(),
            });
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn returns_follow_the_walkers_current_minimum() {
        let log = [
            r#"{"step":0,"move":"start","minimum":0,"accepted":true}"#,
            // Back in the start's minimum.
            r#"{"step":1,"move":"dic","minimum":0,"accepted":true}"#,
            // A new minimum, accepted: the walker moves there.
            r#"{"step":2,"move":"dic","minimum":1,"accepted":true}"#,
            // Rejected before relaxation: no minimum.
            r#"{"step":3,"move":"dic","minimum":null,"accepted":false}"#,
            // Back in minimum 1, the current one now.
            r#"{"step":4,"move":"dic","minimum":1,"accepted":false}"#,
            // Minimum 0 is not the current minimum any more.
            r#"{"step":5,"move":"dic","minimum":0,"accepted":false}"#,
        ]
        .join("\n");
        assert_eq!(
            returns(&log).expect("a well-formed log"),
            Returns {
                relaxed: 4,
                in_current: 2
            }
        );
    }
}
