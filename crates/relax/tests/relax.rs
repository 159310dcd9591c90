//! Each optimizer on Lennard-Jones clusters (and EMT slabs): same start, same minimum.

use atoms::Structure;
use curvhop_relax::{OptimizerKind, RelaxOptions, relax};
use potentials::{Emt, LennardJones, Potential};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

/// LJ38's global minimum in the Cambridge Cluster Database (ε = σ = 1).
const LJ38_MINIMUM: f64 = -173.928427;

/// The 38-atom fcc truncated octahedron, nearest-neighbour distance `spacing`:
/// the fcc sites within √5 half-lattice-constants of an octahedral hole.
fn truncated_octahedron_38(spacing: f64) -> Vec<[f64; 3]> {
    // In half lattice constants, fcc sites are integer points with an even
    // coordinate sum; seen from the octahedral hole at (1, 0, 0) the sum is odd.
    let scale = spacing / 2f64.sqrt();
    let mut points = Vec::new();
    for x in -2i32..=2 {
        for y in -2i32..=2 {
            for z in -2i32..=2 {
                if (x + y + z).rem_euclid(2) == 1 && x * x + y * y + z * z <= 5 {
                    points.push([x, y, z].map(|c| c as f64 * scale));
                }
            }
        }
    }
    points
}

/// `positions` with a seeded Gaussian displacement of width `stdev` on every coordinate (ASE's rattle).
fn rattled(mut positions: Vec<[f64; 3]>, stdev: f64, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = StdRng::seed_from_u64(seed);
    let normal = Normal::new(0.0, stdev).expect("valid width");
    for p in &mut positions {
        for x in p.iter_mut() {
            *x += normal.sample(&mut rng);
        }
    }
    positions
}

fn lj38_start() -> Structure {
    let positions = rattled(truncated_octahedron_38(1.1), 0.05, 38);
    assert_eq!(positions.len(), 38);
    Structure::new(vec![18; 38], positions)
}

/// Sorted interatomic distances: the same list means the same minimum up to rotation and permutation.
fn distance_fingerprint(structure: &Structure) -> Vec<f64> {
    let p = &structure.positions;
    let mut d = Vec::new();
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            d.push(
                ((p[i][0] - p[j][0]).powi(2)
                    + (p[i][1] - p[j][1]).powi(2)
                    + (p[i][2] - p[j][2]).powi(2))
                .sqrt(),
            );
        }
    }
    d.sort_by(f64::total_cmp);
    d
}

#[test]
fn every_optimizer_returns_rattled_lj38_to_its_global_minimum() {
    let start = lj38_start();
    let lj = LennardJones::default();
    let mut fingerprints = Vec::new();
    for kind in OptimizerKind::ALL {
        let options = RelaxOptions {
            optimizer: kind,
            fmax: 1e-4,
            ..RelaxOptions::default()
        };
        let relaxed = relax(&lj, &start, &options).expect("relaxes");
        assert!(
            relaxed.converged,
            "{kind}: fmax {} after {} steps",
            relaxed.fmax, relaxed.steps
        );
        assert!(relaxed.fmax < 1e-4);
        assert!(
            (relaxed.energy - LJ38_MINIMUM).abs() < 1e-6,
            "{kind}: {:.7} after {} steps",
            relaxed.energy,
            relaxed.steps
        );
        fingerprints.push((kind, distance_fingerprint(&relaxed.structure)));
    }
    let (_, reference) = &fingerprints[0];
    for (kind, fingerprint) in &fingerprints[1..] {
        let worst = reference
            .iter()
            .zip(fingerprint)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-4,
            "{kind} differs from lbfgs by {worst} σ in a distance"
        );
    }
}

#[test]
fn fixed_atoms_of_lj38_stay_put_bit_for_bit() {
    let mut start = lj38_start();
    // Fix the six octahedral core atoms and two surface atoms.
    for i in [0, 5, 11, 17, 20, 26, 32, 37] {
        start.fixed[i] = true;
    }
    let lj = LennardJones::default();
    for kind in OptimizerKind::ALL {
        let options = RelaxOptions {
            optimizer: kind,
            fmax: 1e-3,
            ..RelaxOptions::default()
        };
        let relaxed = relax(&lj, &start, &options).expect("relaxes");
        assert!(relaxed.converged, "{kind}");
        for i in 0..start.len() {
            if start.fixed[i] {
                assert_eq!(
                    relaxed.structure.positions[i], start.positions[i],
                    "{kind}: atom {i}"
                );
            } else {
                assert_ne!(
                    relaxed.structure.positions[i], start.positions[i],
                    "{kind}: atom {i}"
                );
            }
        }
        assert_eq!(relaxed.structure.fixed, start.fixed);
    }
}

#[test]
fn lbfgs_and_bfgs_need_fewer_steps_than_fire_on_lj38() {
    let start = lj38_start();
    let lj = LennardJones::default();
    let steps = |kind| {
        let options = RelaxOptions {
            optimizer: kind,
            fmax: 1e-4,
            ..RelaxOptions::default()
        };
        let relaxed = relax(&lj, &start, &options).expect("relaxes");
        (relaxed.steps, relaxed.evaluations)
    };
    let (lbfgs, lbfgs_evaluations) = steps(OptimizerKind::Lbfgs);
    let (bfgs, bfgs_evaluations) = steps(OptimizerKind::Bfgs);
    let (fire, _) = steps(OptimizerKind::Fire);
    println!(
        "LJ38 steps: lbfgs {lbfgs} ({lbfgs_evaluations} evaluations), bfgs {bfgs} ({bfgs_evaluations}), fire {fire}"
    );
    assert_eq!(bfgs_evaluations, bfgs + 1, "BFGS evaluates once per step");
    assert!(lbfgs_evaluations > lbfgs);
    assert!(lbfgs < fire && bfgs < fire);
}

/// The Ag atoms of the rattled CH4/Ag(111) (2×2) four-layer slab, bottom two layers (tags 3, 4) fixed.
fn rattled_ag111_slab() -> Structure {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/ch4_ag111_2x2x4_rattled0.extxyz");
    let full = atoms::io::read_first(&path).expect("bundled slab reads");
    let keep: Vec<usize> = (0..full.len()).filter(|&i| full.numbers[i] == 47).collect();
    assert_eq!(keep.len(), 16);
    let mut slab = Structure::new(
        keep.iter().map(|&i| full.numbers[i]).collect(),
        keep.iter().map(|&i| full.positions[i]).collect(),
    );
    slab.cell = full.cell;
    slab.pbc = full.pbc;
    slab.tags = keep.iter().map(|&i| full.tags[i]).collect();
    slab.fixed = slab.tags.iter().map(|&t| t >= 3).collect();
    assert_eq!(slab.fixed.iter().filter(|&&f| f).count(), 8);
    slab
}

#[test]
fn every_optimizer_relaxes_the_ag111_slab_to_one_minimum_without_moving_fixed_layers() {
    let start = rattled_ag111_slab();
    let emt = Emt::new();
    let mut results = Vec::new();
    for kind in OptimizerKind::ALL {
        let options = RelaxOptions {
            optimizer: kind,
            fmax: 1e-3,
            ..RelaxOptions::default()
        };
        let relaxed = relax(&emt, &start, &options).expect("relaxes");
        assert!(
            relaxed.converged,
            "{kind}: fmax {} after {} steps",
            relaxed.fmax, relaxed.steps
        );
        for i in 0..start.len() {
            if start.fixed[i] {
                assert_eq!(
                    relaxed.structure.positions[i], start.positions[i],
                    "{kind}: atom {i}"
                );
            }
        }
        assert!(relaxed.energy < emt.energy(&start).expect("energy"));
        results.push((kind, relaxed));
    }
    let (_, reference) = &results[0];
    for (kind, relaxed) in &results[1..] {
        assert!(
            (relaxed.energy - reference.energy).abs() < 1e-5,
            "{kind}: {} eV vs lbfgs {} eV",
            relaxed.energy,
            reference.energy
        );
        // The fixed layers pin the slab, so the same minimum means the same positions.
        for (p, q) in relaxed
            .structure
            .positions
            .iter()
            .zip(&reference.structure.positions)
        {
            let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
            assert!(d < 2e-3, "{kind}: an atom differs by {d} Å from lbfgs");
        }
    }
}

/// ASE's BFGS and FIRE step counts from the bundled starts (tests/data/relax_reference.json,
/// made by xtask/peers/relax_reference.py): ours reproduce them within 10 %, at the same minimum,
/// and L-BFGS needs no more steps than ASE's BFGS.
#[test]
fn bfgs_and_fire_reproduce_ase_step_counts() {
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data");
    let text = std::fs::read_to_string(data.join("relax_reference.json")).expect("reference file");
    let reference: serde_json::Value = serde_json::from_str(&text).expect("reference JSON");
    let cases = reference["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 2);
    for case in cases {
        let file = case["file"].as_str().expect("file");
        let start = atoms::io::read_first(&data.join(file)).expect("start reads");
        let potential: Box<dyn Potential> = match case["potential"].as_str() {
            Some("lj") => Box::new(LennardJones::default()),
            Some("emt") => Box::new(Emt::new()),
            other => panic!("unknown potential {other:?}"),
        };
        let fmax = case["fmax"].as_f64().expect("fmax");
        let run = |kind| {
            let options = RelaxOptions {
                optimizer: kind,
                fmax,
                ..RelaxOptions::default()
            };
            let relaxed = relax(potential.as_ref(), &start, &options).expect("relaxes");
            assert!(relaxed.converged, "{file}: {kind}");
            relaxed
        };
        let ase_bfgs = case["bfgs"]["steps"].as_u64().expect("steps") as f64;
        for (kind, key) in [(OptimizerKind::Bfgs, "bfgs"), (OptimizerKind::Fire, "fire")] {
            let ours = run(kind);
            let ase_steps = case[key]["steps"].as_u64().expect("steps") as f64;
            let ase_energy = case[key]["energy"].as_f64().expect("energy");
            println!("{file}: {kind} {} steps, ASE {ase_steps}", ours.steps);
            assert!(
                (ours.steps as f64 - ase_steps).abs() <= 0.1 * ase_steps,
                "{file}: {kind} took {} steps, ASE {ase_steps}",
                ours.steps
            );
            assert!(
                (ours.energy - ase_energy).abs() < 1e-6,
                "{file}: {kind} {} vs ASE {ase_energy}",
                ours.energy
            );
        }
        let lbfgs = run(OptimizerKind::Lbfgs);
        println!(
            "{file}: lbfgs {} steps ({} evaluations)",
            lbfgs.steps, lbfgs.evaluations
        );
        assert!(
            lbfgs.steps as f64 <= ase_bfgs,
            "{file}: lbfgs {} vs ASE BFGS {ase_bfgs}",
            lbfgs.steps
        );
        assert!((lbfgs.energy - case["bfgs"]["energy"].as_f64().expect("energy")).abs() < 1e-5);
    }
}
