//! Basin-hopping trial structures relaxed to fmax 0.025 eV/Å: gradient
//! evaluations and basin fidelity of curvhop's optimizers (internal, with
//! and without its Cartesian start, L-BFGS, BFGS, FIRE), and the evaluations
//! of ASE's BFGS and geomeTRIC (TRIC), all on curvhop's own model.
//!
//! Per system: the bundled structure is relaxed (L-BFGS, fmax 1e-3 eV/Å)
//! to a minimum; 20 trial moves of it (10 with GFN2-xTB) are made by
//! `curvhop move` (seeds 1, 2, …, skipping moves that cannot be made); each
//! trial is relaxed by every code, beginning its relaxation at the minimum
//! as a basin-hopping step does (so xtb's GFN-FF topology is that of the
//! intact molecule).
//!
//! **Basin fidelity** is the share of trials a code relaxes into the
//! trial's own basin: the minimum steepest descent reaches (`descend`,
//! steps of at most 0.02 Å per atom), both ends relaxed on to fmax 1e-5
//! and compared by curvhop's minima identity. A second descent with half
//! the step shows how often the reference depends on its step (reported,
//! not used to drop trials). (An
//! L-BFGS reference with capped steps fails that check: with a quarter of
//! the step it ends elsewhere on most retinoic-acid trials.) With GFN2-xTB
//! a descent of thousands of gradients costs too much: no fidelity there.
//!
//! The peers compute the model in a `curvhop worker` process
//! (`xtask/peers/relax_trials.py`), so every code sees the same energies
//! and forces; their wall time includes the pipe and Python. They report
//! the energy of their end at fmax 0.025 only, which can lie tens of meV
//! above the minimum it relaxes on to: no fidelity for them. With
//! GFN2-xTB geomeTRIC computes tblite's GFN2-xTB in Python instead (the
//! same model where one exists in Python), and ASE's BFGS is not run.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, ensure};
use atoms::Structure;
use minima::classify::Molecules;
use minima::store::{Comparer, DuplicateOptions};
use potentials::worker::WorkerCommand;
use potentials::{Potential, PotentialConfig};
use relax::{OptimizerKind, RelaxOptions, relax, relax_further};
use serde_json::json;

use crate::bench::{Row, curvhop_program, project_root, run_peer};

/// The paper's force threshold (eV/Å).
const FMAX: f64 = 0.025;

/// Trial structures per system.
const TRIALS: usize = 20;

/// Trial structures of a system whose gradients cost about 0.1 s (GFN2-xTB).
const TRIALS_EXPENSIVE: usize = 10;

/// Two relaxations end in the same minimum when their energies agree to this (eV).
const SAME_ENERGY: f64 = 1e-3;

struct System {
    name: &'static str,
    stem: &'static str,
    structure: &'static str,
    model: serde_json::Value,
    /// `curvhop move` arguments after the file.
    moves: Vec<&'static str>,
    /// The peer codes that relax the trials (`xtask/peers/relax_trials.py`).
    peers: &'static str,
    /// Gradients cost about 0.1 s: `TRIALS_EXPENSIVE` trials, and no reference descent (no fidelity).
    expensive: bool,
}

fn systems() -> Vec<System> {
    let composite = |metal: &str| {
        json!({"kind": "composite",
               "parts": [{"atoms": "tag:0", "kind": "valence"},
                         {"atoms": format!("element:{metal}"), "kind": "emt"}],
               "coupling": {"kind": "lj"}})
    };
    // Constrained (stretches frozen) DIC, or CDIC of subsystem `tag:0`, moves of 25 % at `dr`.
    let constrained = |coords: &'static str, dr: &'static str| {
        let mut arguments = vec!["--coords", coords];
        if coords == "cdic" {
            arguments.extend(["--subsystem", "tag:0"]);
        }
        arguments.extend([
            "--fraction",
            "0.25",
            "--step-width",
            dr,
            "--constrain",
            "stretches",
        ]);
        arguments
    };
    vec![
        System {
            name: "retinoic acid, valence; constrained DIC 25 %, dr 2.5",
            stem: "ra_valence",
            structure: "examples/retinoic_acid.extxyz",
            model: json!({"kind": "valence"}),
            moves: constrained("dic", "2.5"),
            peers: "ase,geometric",
            expensive: false,
        },
        System {
            name: "retinoic acid, xtb GFN-FF; constrained DIC 25 %, dr 2.5",
            stem: "ra_gfnff",
            structure: "examples/retinoic_acid.extxyz",
            model: json!({"kind": "xtb", "method": "gfnff"}),
            moves: constrained("dic", "2.5"),
            peers: "ase,geometric",
            expensive: false,
        },
        System {
            name: "retinoic acid, xtb GFN2-xTB; constrained DIC 25 %, dr 2.5",
            stem: "ra_gfn2",
            structure: "examples/retinoic_acid.extxyz",
            model: json!({"kind": "xtb", "method": "gfn2"}),
            moves: constrained("dic", "2.5"),
            // geomeTRIC on tblite's GFN2-xTB (the peer computes it in Python).
            // ASE's BFGS is left out here: on every other system it needs
            // the evaluations curvhop's BFGS needs (the same algorithm), and
            // with GFN2's ~0.1 s gradients it would add minutes to the run.
            peers: "geometric",
            expensive: true,
        },
        System {
            name: "β-acid/Au(111), composite; constrained CDIC 25 %, dr 1.5",
            stem: "beta_au",
            structure: "tests/data/beta_acid_au111_5x5x6.extxyz",
            model: composite("Au"),
            moves: constrained("cdic", "1.5"),
            peers: "ase,geometric",
            expensive: false,
        },
        System {
            name: "CH4/Ag(111), composite; constrained CDIC 25 %, dr 1.25",
            stem: "ch4_ag",
            structure: "examples/ch4_ag111_2x2x4.extxyz",
            model: composite("Ag"),
            moves: constrained("cdic", "1.25"),
            peers: "ase,geometric",
            expensive: false,
        },
        System {
            name: "β-acid/Au(111), composite; constrained CDIC 25 %, dr 2.5",
            stem: "beta_au_dr25",
            structure: "tests/data/beta_acid_au111_5x5x6.extxyz",
            model: composite("Au"),
            moves: constrained("cdic", "2.5"),
            // The fidelity of curvhop's optimizers only: the peers' counts
            // are those of the dr 1.5 trials above.
            peers: "",
            expensive: false,
        },
        System {
            name: "CH4/Ag(111), composite; constrained CDIC 25 %, dr 2.5",
            stem: "ch4_ag_dr25",
            structure: "examples/ch4_ag111_2x2x4.extxyz",
            model: composite("Ag"),
            moves: constrained("cdic", "2.5"),
            peers: "",
            expensive: false,
        },
    ]
}

/// One relaxation's outcome.
struct Outcome {
    evaluations: usize,
    energy: f64,
    converged: bool,
    seconds: f64,
    /// Where it ended (curvhop's optimizers; the peers report energies only).
    structure: Option<Structure>,
}

/// The largest step of one atom in the reference descent (Å).
const DESCENT_CAP: f64 = 0.02;

/// The reference descent ends its steepest-descent steps at this largest force (eV/Å).
const DESCENT_FMAX: f64 = 0.01;

/// A step whose energy rises by less than this (eV) counts as a fall: near
/// the end of a descent the true fall per step is of the order of the
/// energy's rounding, and a strict test halves the step without end (a
/// GFN-FF trial's descent did not end in a million evaluations with it).
const DESCENT_NOISE: f64 = 1e-8;

/// Most gradient evaluations of one reference descent.
const DESCENT_EVALUATIONS: usize = 200_000;

/// The reference's minima are converged to this largest force (eV/Å): a
/// soft torsion still has forces of 1e-3 eV/Å some 0.1 Å from its minimum,
/// so minima relaxed to 1e-3 in the flat valleys of a valence model are
/// points of the valley, not minima.
const REFERENCE_FMAX: f64 = 1e-5;

/// The tight finish of the reference and of every judged relaxation: L-BFGS
/// with a largest step of 0.02 Å, from a point whose forces are already small.
pub(crate) fn finish_options() -> RelaxOptions {
    RelaxOptions {
        optimizer: OptimizerKind::Lbfgs,
        fmax: REFERENCE_FMAX,
        max_step: DESCENT_CAP,
        max_steps: 100_000,
        ..RelaxOptions::default()
    }
}

/// The reference: steepest descent, the discretized gradient flow whose end
/// defines the basin a trial lies in. Each step moves the free atoms by
/// h·F, h at most `cap` / max|F| (no atom moves more than `cap` Å) and at
/// most 1.25 times the last accepted h; a step that raises the energy is
/// retaken with half of it. From the largest force `DESCENT_FMAX` on, the
/// tight finish. Begun at `minimum`, as a basin-hopping step begins its
/// relaxation. Returns the end, its energy and the gradient evaluations, or
/// `None` when the descent takes more than `DESCENT_EVALUATIONS`, meets a
/// NaN, or its finish does not converge.
fn descend(
    model: &dyn Potential,
    minimum: &Structure,
    trial: &Structure,
    cap: f64,
) -> Result<Option<(Structure, f64, usize)>> {
    model.begin_relaxation(minimum);
    let free = trial.free_indices();
    let mut here = trial.clone();
    let mut forces = vec![[0.0; 3]; here.len()];
    let mut energy = model.energy_forces(&here, &mut forces)?;
    let mut evaluations = 1;
    let largest = |forces: &[[f64; 3]]| {
        free.iter()
            .map(|&a| forces[a].iter().map(|f| f * f).sum::<f64>().sqrt())
            .fold(0.0, f64::max)
    };
    let mut fmax = largest(&forces);
    if !(energy.is_finite() && fmax.is_finite()) {
        return Ok(None);
    }
    let mut h = f64::INFINITY;
    let mut next = here.clone();
    let mut next_forces = forces.clone();
    while fmax >= DESCENT_FMAX {
        if evaluations >= DESCENT_EVALUATIONS {
            return Ok(None);
        }
        h = h.min(cap / fmax);
        for &a in &free {
            for c in 0..3 {
                next.positions[a][c] = here.positions[a][c] + h * forces[a][c];
            }
        }
        let next_energy = model.energy_forces(&next, &mut next_forces)?;
        evaluations += 1;
        // A NaN energy counts as a rise.
        if next_energy.is_nan() || next_energy > energy + DESCENT_NOISE {
            h /= 2.0;
            continue;
        }
        std::mem::swap(&mut here, &mut next);
        std::mem::swap(&mut forces, &mut next_forces);
        energy = next_energy;
        fmax = largest(&forces);
        h *= 1.25;
    }
    let finished = relax_further(model, &here, &finish_options())?;
    if !finished.converged {
        return Ok(None);
    }
    Ok(Some((
        finished.structure,
        finished.energy,
        evaluations + finished.evaluations,
    )))
}

/// `structure` relaxed on by the tight finish (begun at `minimum`, as in a
/// basin-hopping step), so that minima reached to fmax 0.025 are compared
/// with the reference's at the same tightness; its structure and energy,
/// `None` when it does not converge.
pub(crate) fn settle(
    model: &dyn Potential,
    minimum: &Structure,
    structure: &Structure,
) -> Result<Option<(Structure, f64)>> {
    model.begin_relaxation(minimum);
    let settled = relax_further(model, structure, &finish_options())?;
    Ok(settled
        .converged
        .then_some((settled.structure, settled.energy)))
}

/// curvhop's minima identity for structures like `minimum` (a relaxed
/// start), its molecules found as a search finds them by default.
pub(crate) fn comparer(minimum: &Structure) -> Result<Comparer> {
    let bond_tolerance = search::config::SearchOptions::default().bond_tolerance;
    let molecules = Molecules::detect(minimum, bond_tolerance)?;
    Ok(Comparer::for_molecules(
        minimum,
        &molecules,
        DuplicateOptions::default(),
    )?)
}

/// Up to `TRIALS` (`TRIALS_EXPENSIVE`) trial moves of `minimum` (its file), by seed.
fn make_trials(
    curvhop: &Path,
    system: &System,
    minimum: &Path,
    directory: &Path,
) -> Result<Vec<PathBuf>> {
    let wanted = if system.expensive {
        TRIALS_EXPENSIVE
    } else {
        TRIALS
    };
    let mut trials = Vec::new();
    for seed in 1..=(5 * wanted as u64) {
        if trials.len() == wanted {
            break;
        }
        let out = directory.join(format!("{}_trial{seed}.extxyz", system.stem));
        let status = Command::new(curvhop)
            .arg("move")
            .arg(minimum)
            .args(&system.moves)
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
    options: &RelaxOptions,
) -> Result<Outcome> {
    let start = Instant::now();
    // As in a basin-hopping step: the relaxation begins at the walker's minimum.
    model.begin_relaxation(minimum);
    let relaxed = relax_further(model, trial, options)?;
    Ok(Outcome {
        evaluations: relaxed.evaluations,
        energy: relaxed.energy,
        converged: relaxed.converged,
        seconds: start.elapsed().as_secs_f64(),
        structure: Some(relaxed.structure),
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
                    structure: None,
                }),
                _ => None,
            };
            Ok((code, outcome))
        })
        .collect()
}

/// A trial's reference minimum: where steepest descent takes it.
struct Reference {
    structure: Structure,
    energy: f64,
    evaluations: usize,
    /// The minimum the trial was made from.
    in_start: bool,
}

/// Where one code's relaxation of one trial ended, against the reference's.
#[derive(Clone, Copy)]
struct Landing {
    /// In the reference's minimum (curvhop's minima identity); `None`
    /// without a reference and for the peers.
    in_reference: Option<bool>,
    /// In the minimum the trial was made from.
    in_start: bool,
    /// Lower than the reference's minimum by more than `SAME_ENERGY`.
    lower: Option<bool>,
}

/// One code's relaxation of one trial and where it ended; `None` when it failed.
type Judged = Option<(Outcome, Landing)>;

/// The curvhop optimizers whose basin fidelity is measured, with their
/// table names and `internal_from_fmax` (eV/Å; the default, or 0: CDIC steps
/// from the start, as the internal optimizer was before its Cartesian start).
const OURS: [(OptimizerKind, &str, f64); 5] = [
    (
        OptimizerKind::Internal,
        "curvhop internal",
        relax::DEFAULT_INTERNAL_FROM_FMAX,
    ),
    (
        OptimizerKind::Internal,
        "curvhop internal, CDIC steps from the start",
        0.0,
    ),
    (
        OptimizerKind::Lbfgs,
        "curvhop L-BFGS",
        relax::DEFAULT_INTERNAL_FROM_FMAX,
    ),
    (
        OptimizerKind::Bfgs,
        "curvhop BFGS",
        relax::DEFAULT_INTERNAL_FROM_FMAX,
    ),
    (
        OptimizerKind::Fire,
        "curvhop FIRE",
        relax::DEFAULT_INTERNAL_FROM_FMAX,
    ),
];

/// Relax the trials of every system with every code; report evaluations,
/// time and basin fidelity: the share of trials each code relaxes into the
/// reference quench's minimum.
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
        // The start's minimum as tightly converged as the references are.
        let (start_structure, start_energy) =
            settle(&*model, &minimum.structure, &minimum.structure)?.with_context(|| {
                format!(
                    "{}: the start did not relax to {REFERENCE_FMAX} eV/Å",
                    system.name
                )
            })?;
        let comparer = comparer(&minimum.structure)?;
        let trial_structures = trials
            .iter()
            .map(|path| atoms::io::read_first(path).map_err(anyhow::Error::from))
            .collect::<Result<Vec<_>>>()?;

        // The reference minimum of each trial (none where the gradients are
        // too dear for a descent of thousands of steps, or it did not end).
        let mut references: Vec<Option<Reference>> = Vec::new();
        for (path, trial) in trials.iter().zip(&trial_structures) {
            let name = path.file_name().unwrap_or_default().to_string_lossy();
            let descent = if system.expensive {
                None
            } else {
                descend(&*model, &minimum.structure, trial, DESCENT_CAP)?
            };
            let reference = match descent {
                Some((structure, energy, evaluations)) => {
                    let in_start =
                        comparer.same(&start_structure, start_energy, &structure, energy)?;
                    eprintln!(
                        "{name} reference: {evaluations} evaluations, {energy:.6} eV{}",
                        if in_start {
                            ", the start's minimum"
                        } else {
                            ""
                        }
                    );
                    Some(Reference {
                        structure,
                        energy,
                        evaluations,
                        in_start,
                    })
                }
                None => {
                    if !system.expensive {
                        eprintln!("{name} reference: no end in {DESCENT_EVALUATIONS} evaluations");
                    }
                    None
                }
            };
            references.push(reference);
        }
        // How often a descent with half the reference's step agrees with it.
        let (mut agree, mut checked) = (0, 0);
        for (trial, reference) in trial_structures.iter().zip(&references) {
            let Some(reference) = reference else { continue };
            let Some((end, energy, evaluations)) =
                descend(&*model, &minimum.structure, trial, DESCENT_CAP / 2.0)?
            else {
                continue;
            };
            let same = comparer.same(&reference.structure, reference.energy, &end, energy)?;
            eprintln!(
                "check: {energy:.6} eV ({evaluations} evaluations) against {:.6} eV{}",
                reference.energy,
                if same {
                    ", the same minimum"
                } else {
                    ", another minimum"
                }
            );
            checked += 1;
            agree += usize::from(same);
        }
        let with_reference = references.iter().flatten().count();

        let mut results: Vec<(String, Vec<Judged>)> = Vec::new();
        for (kind, code, internal_from_fmax) in OURS {
            let relax_options = RelaxOptions {
                optimizer: kind,
                fmax: FMAX,
                internal_from_fmax,
                max_steps: 5000,
                ..RelaxOptions::default()
            };
            let mut outcomes = Vec::new();
            for ((path, trial), reference) in trials.iter().zip(&trial_structures).zip(&references)
            {
                let relaxed = ours(&*model, &minimum.structure, trial, &relax_options).ok();
                let judged = match relaxed {
                    Some(outcome) => {
                        let end = outcome.structure.as_ref().context("relaxed structure")?;
                        // An end that does not relax on counts in no basin.
                        let landing = match settle(&*model, &minimum.structure, end)? {
                            Some((settled, energy)) => Landing {
                                in_reference: match reference {
                                    Some(r) => Some(comparer.same(
                                        &r.structure,
                                        r.energy,
                                        &settled,
                                        energy,
                                    )?),
                                    None => None,
                                },
                                in_start: comparer.same(
                                    &start_structure,
                                    start_energy,
                                    &settled,
                                    energy,
                                )?,
                                lower: reference.as_ref().map(|r| energy < r.energy - SAME_ENERGY),
                            },
                            None => Landing {
                                in_reference: reference.as_ref().map(|_| false),
                                in_start: false,
                                lower: reference.as_ref().map(|_| false),
                            },
                        };
                        Some((outcome, landing))
                    }
                    None => None,
                };
                // Progress, and the per-trial figures behind the means.
                let name = path.file_name().unwrap_or_default().to_string_lossy();
                match &judged {
                    Some((o, landing)) => eprintln!(
                        "{name} {code}: {} evaluations, {:.6} eV, {:.0} ms{}{}",
                        o.evaluations,
                        o.energy,
                        o.seconds * 1e3,
                        if o.converged { "" } else { ", not converged" },
                        if landing.in_reference == Some(true) {
                            ", the reference's minimum"
                        } else if landing.in_start {
                            ", the start's minimum"
                        } else {
                            ", another minimum"
                        }
                    ),
                    None => eprintln!("{name} {code}: failed"),
                }
                outcomes.push(judged);
            }
            results.push((code.to_string(), outcomes));
        }
        let peer_outcomes = if options.no_peers || system.peers.is_empty() {
            Vec::new()
        } else {
            peers(&curvhop, &hello, &minimum_path, &trials, system.peers)?
        };
        for (code, outcome) in peer_outcomes {
            // A peer reports its end's energy at fmax 0.025 only, which can lie
            // tens of meV above the minimum it relaxes on to: no fidelity.
            let judged = outcome.map(|o| {
                let landing = Landing {
                    in_reference: None,
                    in_start: false,
                    lower: None,
                };
                (o, landing)
            });
            match results.iter_mut().find(|(c, _)| *c == code) {
                Some((_, list)) => list.push(judged),
                None => results.push((code, vec![judged])),
            }
        }

        let case = format!("{} ({} trials)", system.name, trials.len());
        if with_reference > 0 {
            let reference_evaluations = references
                .iter()
                .flatten()
                .map(|r| r.evaluations as f64)
                .sum::<f64>()
                / with_reference as f64;
            let reference_in_start = references.iter().flatten().filter(|r| r.in_start).count();
            let mut figures = vec![
                (with_reference as f64, "trials with a reference"),
                (reference_evaluations, "evaluations (mean)"),
                (reference_in_start as f64, "trials in the start's minimum"),
            ];
            if checked > 0 {
                figures.push((
                    agree as f64 / checked as f64,
                    "share of trials where a descent with half its step ends in the same minimum",
                ));
            }
            for (value, unit) in figures {
                rows.push(Row {
                    case: case.clone(),
                    code: "reference (steepest descent, ≤ 0.02 Å per atom and step)".into(),
                    value,
                    unit: unit.into(),
                });
            }
        }
        let mut means = Vec::new();
        for (code, outcomes) in &results {
            let done: Vec<&(Outcome, Landing)> = outcomes
                .iter()
                .flatten()
                .filter(|(o, _)| o.converged)
                .collect();
            let n = done.len().max(1) as f64;
            let mean_evaluations = done.iter().map(|(o, _)| o.evaluations as f64).sum::<f64>() / n;
            let mean_ms = done.iter().map(|(o, _)| o.seconds * 1e3).sum::<f64>() / n;
            let count = |f: fn(&Landing) -> bool| done.iter().filter(|(_, l)| f(l)).count() as f64;
            let peer = !OURS.iter().any(|(_, c, _)| c == code);
            means.push((code.clone(), mean_evaluations));
            let mut figures = vec![
                (mean_evaluations, "evaluations (mean, converged)"),
                (done.len() as f64, "converged"),
                (mean_ms, "ms per relaxation (mean)"),
            ];
            if with_reference > 0 && !peer {
                let fidelity = count(|l| l.in_reference == Some(true)) / with_reference as f64;
                figures.push((
                    fidelity,
                    "basin fidelity (share in the reference's minimum)",
                ));
                figures.push((
                    count(|l| l.lower == Some(true)),
                    "trials lower than the reference",
                ));
            }
            if !peer {
                figures.push((count(|l| l.in_start), "trials in the start's minimum"));
            }
            for (value, unit) in figures {
                rows.push(Row {
                    case: case.clone(),
                    code: code.clone(),
                    value,
                    unit: unit.into(),
                });
            }
        }
        let internal = means[0].1;
        for (code, mean) in means[1..].iter().filter(|(_, mean)| *mean > 0.0) {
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
