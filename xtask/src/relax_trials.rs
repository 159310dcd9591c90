//! Gradient evaluations to fmax 0.025 eV/Å from basin-hopping trial
//! structures: curvhop's internal-coordinate optimizer against its L-BFGS
//! and BFGS, ASE's BFGS and geomeTRIC (TRIC), all on curvhop's own model.
//!
//! Per system: the bundled structure is relaxed (L-BFGS, fmax 1e-3 eV/Å)
//! to a minimum; ten trial moves of it are made by `curvhop move` at the
//! paper's settings (seeds 1, 2, …, skipping moves that cannot be made);
//! each trial is relaxed by every code, beginning its relaxation at the
//! minimum as a basin-hopping step does (so xtb's GFN-FF topology is that of
//! the intact molecule). The peers compute the model in a `curvhop worker`
//! process (`xtask/peers/relax_trials.py`), so every code sees the same
//! energies and forces; their wall time includes the pipe and Python. With
//! GFN2-xTB (retinoic acid) geomeTRIC computes tblite's GFN2-xTB in Python
//! instead (the same model where one exists in Python), and ASE's BFGS is
//! not run.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, ensure};
use atoms::Structure;
use potentials::worker::WorkerCommand;
use potentials::{Potential, PotentialConfig};
use relax::{OptimizerKind, RelaxOptions, relax, relax_further};
use serde_json::json;

use crate::bench::{Row, curvhop_program, project_root, run_peer};

/// The paper's force threshold (eV/Å).
const FMAX: f64 = 0.025;

/// Trial structures per system.
const TRIALS: usize = 10;

/// Two relaxations end in the same minimum when their energies agree to this (eV).
const SAME_ENERGY: f64 = 1e-3;

struct System {
    name: &'static str,
    stem: &'static str,
    structure: &'static str,
    model: serde_json::Value,
    /// `curvhop move` arguments after the file.
    moves: &'static [&'static str],
    /// The peer codes that relax the trials (`xtask/peers/relax_trials.py`).
    peers: &'static str,
}

fn systems() -> Vec<System> {
    let composite = |metal: &str| {
        json!({"kind": "composite",
               "parts": [{"atoms": "tag:0", "kind": "valence"},
                         {"atoms": format!("element:{metal}"), "kind": "emt"}],
               "coupling": {"kind": "lj"}})
    };
    let dic: &[&str] = &[
        "--coords",
        "dic",
        "--fraction",
        "0.25",
        "--step-width",
        "2.5",
        "--constrain",
        "stretches",
    ];
    vec![
        System {
            name: "retinoic acid, valence; constrained DIC 25 %, dr 2.5",
            stem: "ra_valence",
            structure: "examples/retinoic_acid.extxyz",
            model: json!({"kind": "valence"}),
            moves: dic,
            peers: "ase,geometric",
        },
        System {
            name: "retinoic acid, xtb GFN-FF; constrained DIC 25 %, dr 2.5",
            stem: "ra_gfnff",
            structure: "examples/retinoic_acid.extxyz",
            model: json!({"kind": "xtb", "method": "gfnff"}),
            moves: dic,
            peers: "ase,geometric",
        },
        System {
            name: "retinoic acid, xtb GFN2-xTB; constrained DIC 25 %, dr 2.5",
            stem: "ra_gfn2",
            structure: "examples/retinoic_acid.extxyz",
            model: json!({"kind": "xtb", "method": "gfn2"}),
            moves: dic,
            // geomeTRIC on tblite's GFN2-xTB (the peer computes it in Python).
            // ASE's BFGS is left out here: on every other system it needs
            // the evaluations curvhop's BFGS needs (the same algorithm), and
            // with GFN2's ~0.1 s gradients it would add minutes to the run.
            peers: "geometric",
        },
        System {
            name: "β-acid/Au(111), composite; constrained CDIC 25 %, dr 1.5",
            stem: "beta_au",
            structure: "tests/data/beta_acid_au111_5x5x6.extxyz",
            model: composite("Au"),
            moves: &[
                "--coords",
                "cdic",
                "--subsystem",
                "tag:0",
                "--fraction",
                "0.25",
                "--step-width",
                "1.5",
                "--constrain",
                "stretches",
            ],
            peers: "ase,geometric",
        },
        System {
            name: "CH4/Ag(111), composite; constrained CDIC 25 %, dr 1.25",
            stem: "ch4_ag",
            structure: "examples/ch4_ag111_2x2x4.extxyz",
            model: composite("Ag"),
            moves: &[
                "--coords",
                "cdic",
                "--subsystem",
                "tag:0",
                "--fraction",
                "0.25",
                "--step-width",
                "1.25",
                "--constrain",
                "stretches",
            ],
            peers: "ase,geometric",
        },
    ]
}

/// One relaxation's outcome.
struct Outcome {
    evaluations: usize,
    energy: f64,
    converged: bool,
    seconds: f64,
}

/// Up to `TRIALS` trial moves of `minimum` (its file), by seed.
fn make_trials(
    curvhop: &Path,
    system: &System,
    minimum: &Path,
    directory: &Path,
) -> Result<Vec<PathBuf>> {
    let mut trials = Vec::new();
    for seed in 1..=(5 * TRIALS as u64) {
        if trials.len() == TRIALS {
            break;
        }
        let out = directory.join(format!("{}_trial{seed}.extxyz", system.stem));
        let status = Command::new(curvhop)
            .arg("move")
            .arg(minimum)
            .args(system.moves)
            .args(["--seed", &seed.to_string(), "--out"])
            .arg(&out)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .status()
            .context("running curvhop move")?;
        if status.success() {
            trials.push(out);
        }
    }
    ensure!(
        !trials.is_empty(),
        "{}: no trial move could be made",
        system.name
    );
    Ok(trials)
}

fn ours(
    model: &dyn Potential,
    minimum: &Structure,
    trial: &Structure,
    kind: OptimizerKind,
) -> Result<Outcome> {
    let options = RelaxOptions {
        optimizer: kind,
        fmax: FMAX,
        max_steps: 5000,
        ..RelaxOptions::default()
    };
    let start = Instant::now();
    // As in a basin-hopping step: the relaxation begins at the walker's minimum.
    model.begin_relaxation(minimum);
    let relaxed = relax_further(model, trial, &options)?;
    Ok(Outcome {
        evaluations: relaxed.evaluations,
        energy: relaxed.energy,
        converged: relaxed.converged,
        seconds: start.elapsed().as_secs_f64(),
    })
}

fn peers(
    curvhop: &Path,
    hello: &Path,
    minimum: &Path,
    trials: &[PathBuf],
    codes: &str,
) -> Result<Vec<(String, Option<Outcome>)>> {
    let mut args: Vec<String> = vec![
        curvhop.display().to_string(),
        hello.display().to_string(),
        minimum.display().to_string(),
        FMAX.to_string(),
        codes.into(),
    ];
    args.extend(trials.iter().map(|t| t.display().to_string()));
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let output = run_peer("relax_trials.py", &refs)?;
    output
        .lines()
        .map(|line| {
            let v: serde_json::Value =
                serde_json::from_str(line).with_context(|| format!("peer line {line:?}"))?;
            let code = v["code"].as_str().unwrap_or("peer").to_string();
            let outcome = match (
                v["evaluations"].as_u64(),
                v["energy"].as_f64(),
                v["seconds"].as_f64(),
            ) {
                (Some(evaluations), Some(energy), Some(seconds)) => Some(Outcome {
                    evaluations: evaluations as usize,
                    energy,
                    converged: v["converged"] == true,
                    seconds,
                }),
                _ => None,
            };
            Ok((code, outcome))
        })
        .collect()
}

/// Relax the trials of every system with every code; report evaluations and time.
pub fn run() -> Result<Vec<Row>> {
    let curvhop = curvhop_program()?;
    let worker = WorkerCommand::curvhop(&curvhop);
    let directory = project_root().join("target/bench/relax_trials");
    std::fs::create_dir_all(&directory)?;
    let options = crate::bench::options();
    let mut rows = Vec::new();
    for system in systems() {
        if !options.systems.is_empty()
            && !options
                .systems
                .iter()
                .any(|s| system.stem.contains(s.as_str()))
        {
            continue;
        }
        let reference = atoms::io::read_first(&project_root().join(system.structure))?;
        let config: PotentialConfig = serde_json::from_value(system.model.clone())?;
        let model = config.build_with(&reference, Some(&worker))?;
        let minimum = relax(
            &*model,
            &reference,
            &RelaxOptions {
                fmax: 1e-3,
                max_steps: 20_000,
                ..RelaxOptions::default()
            },
        )?;
        ensure!(
            minimum.converged,
            "{}: the start did not relax",
            system.name
        );
        let minimum_path = directory.join(format!("{}_minimum.extxyz", system.stem));
        atoms::io::write_file_atomic(&minimum_path, std::slice::from_ref(&minimum.structure))?;
        let hello = directory.join(format!("{}_hello.json", system.stem));
        std::fs::write(
            &hello,
            serde_json::to_vec(&json!({"config": system.model, "reference": reference}))?,
        )?;
        let trials = make_trials(&curvhop, &system, &minimum_path, &directory)?;

        let mut results: Vec<(String, Vec<Option<Outcome>>)> = Vec::new();
        for (kind, code) in [
            (OptimizerKind::Internal, "curvhop internal"),
            (OptimizerKind::Lbfgs, "curvhop L-BFGS"),
            (OptimizerKind::Bfgs, "curvhop BFGS"),
        ] {
            let mut outcomes = Vec::new();
            for path in &trials {
                let trial = atoms::io::read_first(path)?;
                let outcome = ours(&*model, &minimum.structure, &trial, kind).ok();
                // Progress, and the per-trial figures behind the means.
                match &outcome {
                    Some(o) => eprintln!(
                        "{} {code}: {} evaluations, {:.6} eV, {:.0} ms{}",
                        path.file_name().unwrap_or_default().to_string_lossy(),
                        o.evaluations,
                        o.energy,
                        o.seconds * 1e3,
                        if o.converged { "" } else { ", not converged" }
                    ),
                    None => eprintln!(
                        "{} {code}: failed",
                        path.file_name().unwrap_or_default().to_string_lossy()
                    ),
                }
                outcomes.push(outcome);
            }
            results.push((code.to_string(), outcomes));
        }
        let peer_outcomes = if options.no_peers {
            Vec::new()
        } else {
            peers(&curvhop, &hello, &minimum_path, &trials, system.peers)?
        };
        for (code, outcome) in peer_outcomes {
            match results.iter_mut().find(|(c, _)| *c == code) {
                Some((_, list)) => list.push(outcome),
                None => results.push((code, vec![outcome])),
            }
        }

        let case = format!("{} ({} trials)", system.name, trials.len());
        let lbfgs_energies: Vec<Option<f64>> = results[1]
            .1
            .iter()
            .map(|o| o.as_ref().filter(|o| o.converged).map(|o| o.energy))
            .collect();
        let mut means = Vec::new();
        for (code, outcomes) in &results {
            let done: Vec<&Outcome> = outcomes.iter().flatten().filter(|o| o.converged).collect();
            let n = done.len().max(1) as f64;
            let mean_evaluations = done.iter().map(|o| o.evaluations as f64).sum::<f64>() / n;
            let mean_ms = done.iter().map(|o| o.seconds * 1e3).sum::<f64>() / n;
            let same = outcomes
                .iter()
                .zip(&lbfgs_energies)
                .filter(|(o, e)| match (o, e) {
                    (Some(o), Some(e)) => o.converged && (o.energy - e).abs() < SAME_ENERGY,
                    _ => false,
                })
                .count();
            let lower = outcomes
                .iter()
                .zip(&lbfgs_energies)
                .filter(|(o, e)| match (o, e) {
                    (Some(o), Some(e)) => o.converged && o.energy < e - SAME_ENERGY,
                    _ => false,
                })
                .count();
            means.push((code.clone(), mean_evaluations));
            for (value, unit) in [
                (mean_evaluations, "evaluations (mean, converged)"),
                (done.len() as f64, "converged"),
                (mean_ms, "ms per relaxation (mean)"),
                (same as f64, "same minimum as L-BFGS (±1 meV)"),
                (lower as f64, "lower than L-BFGS"),
            ] {
                rows.push(Row {
                    case: case.clone(),
                    code: code.clone(),
                    value,
                    unit: unit.into(),
                });
            }
        }
        let internal = means[0].1;
        for (code, mean) in &means[1..] {
            rows.push(Row {
                case: case.clone(),
                code: format!("curvhop internal / {code}"),
                value: internal / mean,
                unit: "× evaluations".into(),
            });
        }
    }
    Ok(rows)
}
