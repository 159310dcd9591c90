//! Full EMT relaxations of a rattled Au55 icosahedron and a rattled Ag(111)
//! slab: curvhop's L-BFGS, BFGS, FIRE and internal-coordinate optimizer
//! against ASE's BFGS and FIRE from the same start (written to a file that
//! both read); then the relaxations of basin-hopping trial structures
//! ([`crate::relax_trials`]).

use anyhow::{Context, Result, ensure};
use atoms::{Cell, Structure};
use potentials::Emt;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
use relax::{OptimizerKind, RelaxOptions, relax};

use crate::bench::{Row, median_seconds, project_root, run_peer};

/// The paper's force threshold (eV/Å).
const FMAX: f64 = 0.025;

/// A Mackay icosahedron of `shells` shells around one atom, nearest-neighbour distance ≈ `spacing` Å.
pub fn mackay_icosahedron(shells: usize, spacing: f64) -> Vec<[f64; 3]> {
    let phi = (1.0 + 5f64.sqrt()) / 2.0;
    let mut vertices = Vec::new();
    for a in [-1.0, 1.0] {
        for b in [-phi, phi] {
            vertices.push([0.0, a, b]);
            vertices.push([a, b, 0.0]);
            vertices.push([b, 0.0, a]);
        }
    }
    let distance = |p: [f64; 3], q: [f64; 3]| {
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    // The vertices above have edge length 2; faces are triples of mutual neighbours.
    let adjacent = |a: usize, b: usize| (distance(vertices[a], vertices[b]) - 2.0).abs() < 1e-9;
    let mut faces = Vec::new();
    for a in 0..12 {
        for b in a + 1..12 {
            for c in b + 1..12 {
                if adjacent(a, b) && adjacent(b, c) && adjacent(a, c) {
                    faces.push([a, b, c]);
                }
            }
        }
    }
    let mut points = vec![[0.0; 3]];
    for n in 1..=shells {
        for face in &faces {
            for i in 0..=n {
                for j in 0..=n - i {
                    let k = n - i - j;
                    let p: [f64; 3] = std::array::from_fn(|x| {
                        (i as f64 * vertices[face[0]][x]
                            + j as f64 * vertices[face[1]][x]
                            + k as f64 * vertices[face[2]][x])
                            * spacing
                            / 2.0
                    });
                    if points.iter().all(|q| distance(*q, p) > 1e-6 * spacing) {
                        points.push(p);
                    }
                }
            }
        }
    }
    points
}

/// An fcc(111) slab as ASE's `fcc111(symbol, (nx, ny, layers), a, vacuum)`
/// builds it: ABC stacking, bottom layer first, tags 1 (top) … `layers`
/// (bottom), `vacuum` Å on both sides, periodic along a and b.
pub fn fcc111_slab(
    number: u8,
    a: f64,
    size: (usize, usize),
    layers: usize,
    vacuum: f64,
) -> Structure {
    let d = a / 2f64.sqrt();
    let spacing = a / 3f64.sqrt();
    let (nx, ny) = size;
    let a1 = [d, 0.0];
    let a2 = [d / 2.0, d * 3f64.sqrt() / 2.0];
    let mut positions = Vec::new();
    let mut tags = Vec::new();
    for layer in 0..layers {
        // Each layer sits over the previous one's hollow: shifts of (a1 + a2)/3.
        let shift = (layer % 3) as f64 / 3.0;
        for j in 0..ny {
            for i in 0..nx {
                let u = i as f64 + shift;
                let v = j as f64 + shift;
                positions.push([
                    u * a1[0] + v * a2[0],
                    u * a1[1] + v * a2[1],
                    vacuum + layer as f64 * spacing,
                ]);
                tags.push((layers - layer) as i32);
            }
        }
    }
    let n = positions.len();
    let height = 2.0 * vacuum + (layers - 1) as f64 * spacing;
    let cell = Cell::new([
        [nx as f64 * a1[0], nx as f64 * a1[1], 0.0],
        [ny as f64 * a2[0], ny as f64 * a2[1], 0.0],
        [0.0, 0.0, height],
    ]);
    let mut slab = Structure::new(vec![number; n], positions).with_cell(cell, [true, true, false]);
    slab.tags = tags;
    slab
}

/// Gaussian displacements of width `stdev` Å on the free atoms' coordinates, from `seed`.
fn rattle(structure: &mut Structure, stdev: f64, seed: u64) -> Result<()> {
    let mut rng = StdRng::seed_from_u64(seed);
    let normal = Normal::new(0.0, stdev)?;
    for (p, fixed) in structure.positions.iter_mut().zip(&structure.fixed) {
        for x in p.iter_mut() {
            let dx = normal.sample(&mut rng);
            if !fixed {
                *x += dx;
            }
        }
    }
    Ok(())
}

/// The two start structures: (case name, file stem, structure).
fn cases() -> Result<Vec<(String, &'static str, Structure)>> {
    let mut au55 = Structure::new(vec![79; 55], mackay_icosahedron(2, 2.88));
    rattle(&mut au55, 0.1, 55)?;
    let mut slab = fcc111_slab(47, 4.09, (4, 4), 4, 10.0);
    slab.fixed = slab.tags.iter().map(|&t| t >= 3).collect();
    rattle(&mut slab, 0.1, 111)?;
    Ok(vec![
        (
            format!("Au55 icosahedron, rattled 0.1 Å, EMT, fmax {FMAX} eV/Å"),
            "au55",
            au55,
        ),
        (
            format!(
                "Ag(111) 4×4×4 slab, bottom 2 layers fixed, rattled 0.1 Å, EMT, fmax {FMAX} eV/Å"
            ),
            "ag111",
            slab,
        ),
    ])
}

struct Outcome {
    code: String,
    steps: usize,
    evaluations: usize,
    energy: f64,
    seconds: f64,
}

fn ours(start: &Structure, kind: OptimizerKind) -> Result<Outcome> {
    let emt = Emt::new();
    let options = RelaxOptions {
        optimizer: kind,
        fmax: FMAX,
        max_steps: 10_000,
        ..RelaxOptions::default()
    };
    let relaxed = relax(&emt, start, &options)?;
    ensure!(relaxed.converged, "curvhop {kind} did not converge");
    let seconds = median_seconds(1.0, || {
        let _ = relax(&emt, start, &options);
    });
    let name = match kind {
        OptimizerKind::Lbfgs => "L-BFGS",
        OptimizerKind::Bfgs => "BFGS",
        OptimizerKind::Fire => "FIRE",
        OptimizerKind::Internal => "internal",
    };
    Ok(Outcome {
        code: format!("curvhop {name}"),
        steps: relaxed.steps,
        evaluations: relaxed.evaluations,
        energy: relaxed.energy,
        seconds,
    })
}

fn peers(path: &str) -> Result<Vec<Outcome>> {
    let output = run_peer("relax.py", &[path, &FMAX.to_string(), "3"])?;
    output
        .lines()
        .map(|line| {
            let value: serde_json::Value =
                serde_json::from_str(line).with_context(|| format!("peer output line {line:?}"))?;
            let number = |key: &str| {
                value[key]
                    .as_f64()
                    .with_context(|| format!("peer output lacks {key}: {line}"))
            };
            ensure!(value["converged"] == true, "peer did not converge: {line}");
            Ok(Outcome {
                code: value["optimizer"].as_str().unwrap_or("ASE").to_string(),
                steps: number("steps")? as usize,
                evaluations: number("evaluations")? as usize,
                energy: number("energy")?,
                seconds: number("seconds")?,
            })
        })
        .collect()
}

/// Relax each case with every optimizer, ours and ASE's; report steps, evaluations, time.
pub fn run() -> Result<Vec<Row>> {
    if !crate::bench::options().systems.is_empty() {
        // `--system` asks for some of the trial systems only.
        return crate::relax_trials::run();
    }
    let directory = project_root().join("target").join("bench");
    std::fs::create_dir_all(&directory)?;
    let mut rows = Vec::new();
    for (case, stem, start) in cases()? {
        let path = directory.join(format!("relax_{stem}_start.extxyz"));
        atoms::io::write_file_atomic(&path, std::slice::from_ref(&start))?;
        let mut outcomes = Vec::new();
        for kind in OptimizerKind::ALL {
            outcomes.push(ours(&start, kind)?);
        }
        let peer = peers(path.to_str().context("non-UTF-8 temp path")?)?;
        let reference = peer.first().context("no peer output")?;
        for outcome in outcomes.iter().chain(&peer) {
            // All must find the same minimum for the step counts to compare.
            ensure!(
                (outcome.energy - reference.energy).abs() < 5e-3,
                "{case}: {} ends at {} eV, {} at {} eV",
                outcome.code,
                outcome.energy,
                reference.code,
                reference.energy
            );
        }
        for outcome in outcomes.iter().chain(&peer) {
            for (value, unit) in [
                (outcome.steps as f64, "steps"),
                (outcome.evaluations as f64, "evaluations"),
                (outcome.seconds * 1e3, "ms"),
                (outcome.energy, "eV"),
            ] {
                rows.push(Row {
                    case: case.clone(),
                    code: outcome.code.clone(),
                    value,
                    unit: unit.into(),
                });
            }
        }
        let ase_bfgs = &peer[0];
        for outcome in &outcomes {
            rows.push(Row {
                case: case.clone(),
                code: format!("{} / {}", outcome.code, ase_bfgs.code),
                value: outcome.steps as f64 / ase_bfgs.steps as f64,
                unit: "× steps".into(),
            });
            rows.push(Row {
                case: case.clone(),
                code: format!("{} / {}", ase_bfgs.code, outcome.code),
                value: ase_bfgs.seconds / outcome.seconds,
                unit: "× speed".into(),
            });
        }
    }
    rows.extend(crate::relax_trials::run()?);
    Ok(rows)
}
