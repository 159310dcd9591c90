//! The internal-coordinate optimizer against L-BFGS from the same starts:
//! molecules with the valence model, adsorbates over slabs with fixed atoms
//! (composite model), a linear molecule, a molecule whose bonds change and
//! two separate fragments. (Lennard-Jones clusters and EMT slabs, which it
//! relaxes in Cartesian coordinates, are in `relax.rs` with every optimizer.)

use atoms::Structure;
use curvhop_relax::{
    DEFAULT_INTERNAL_FROM_FMAX, OptimizerKind, RelaxOptions, Relaxed, relax, relax_further,
};
use potentials::composite::{Part, sub_structure};
use potentials::{Composite, CouplingOptions, Emt, LennardJonesCoupling, Potential, Valence};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

fn read(name: &str) -> Structure {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(name);
    match atoms::io::read_first(&path) {
        Ok(s) => s,
        Err(error) => panic!("{name}: {error}"),
    }
}

/// `structure` with a seeded Gaussian displacement of width `stdev` Å on its free atoms.
fn rattled(structure: &Structure, stdev: f64, seed: u64) -> Structure {
    let mut rng = StdRng::seed_from_u64(seed);
    let normal = Normal::new(0.0, stdev).expect("valid width");
    let mut out = structure.clone();
    for (p, fixed) in out.positions.iter_mut().zip(&structure.fixed) {
        for x in p.iter_mut() {
            let dx = normal.sample(&mut rng);
            if !fixed {
                *x += dx;
            }
        }
    }
    out
}

fn valence(reference: &Structure) -> Valence {
    match Valence::new(reference) {
        Ok(v) => v,
        Err(error) => panic!("{error}"),
    }
}

/// Valence molecule (tag 0), EMT metal (the rest), LJ coupling: the composite adsorbate model.
fn adsorbate_model(s: &Structure) -> Composite {
    let molecule: Vec<usize> = (0..s.len()).filter(|&a| s.tags[a] == 0).collect();
    let metal: Vec<usize> = (0..s.len()).filter(|&a| s.tags[a] != 0).collect();
    let coupling = match LennardJonesCoupling::new(s, CouplingOptions::default()) {
        Ok(c) => c,
        Err(error) => panic!("{error}"),
    };
    let parts = vec![
        Part {
            label: "valence on tag:0".into(),
            model: Box::new(valence(&sub_structure(s, &molecule))),
            atoms: molecule,
            periodic: true,
        },
        Part {
            label: "emt on metal".into(),
            atoms: metal,
            model: Box::new(Emt::new()),
            periodic: true,
        },
    ];
    match Composite::new(s, parts, Some(coupling)) {
        Ok(c) => c,
        Err(error) => panic!("{error}"),
    }
}

fn run(model: &dyn Potential, start: &Structure, kind: OptimizerKind, fmax: f64) -> Relaxed {
    run_with(model, start, kind, fmax, DEFAULT_INTERNAL_FROM_FMAX)
}

/// [`run`] with the internal optimizer's `internal_from_fmax` (eV/Å; 0: CDIC steps from the start).
fn run_with(
    model: &dyn Potential,
    start: &Structure,
    kind: OptimizerKind,
    fmax: f64,
    internal_from_fmax: f64,
) -> Relaxed {
    let options = RelaxOptions {
        optimizer: kind,
        fmax,
        max_steps: 5000,
        internal_from_fmax,
        ..RelaxOptions::default()
    };
    let relaxed = match relax(model, start, &options) {
        Ok(r) => r,
        Err(error) => panic!("{kind} (internal from fmax {internal_from_fmax}): {error}"),
    };
    assert!(
        relaxed.converged,
        "{kind}: fmax {} after {} steps",
        relaxed.fmax, relaxed.steps
    );
    relaxed
}

/// Relax with L-BFGS and the internal optimizer to `fmax`: the same energy
/// within 1e-4 eV, or a lower one for a reason: L-BFGS stopped on a
/// nearly flat stretch that is no minimum (relaxed on from both ends, to a
/// hundredth of `fmax` with BFGS, the two reach the same energy: on such a
/// stretch the internal optimizer's end at `fmax` can be a few 1e-4 eV
/// above the minimum too).
/// Fixed atoms stay bit for bit where they were. Returns (L-BFGS, internal).
fn same_minimum(model: &dyn Potential, start: &Structure, fmax: f64) -> (Relaxed, Relaxed) {
    same_minimum_within(model, start, fmax, 1e-4)
}

/// [`same_minimum`], with the two relaxed-on energies allowed to differ by
/// `degenerate` (eV): from a violent start which of two nearly degenerate
/// minima an optimizer reaches depends on its path; with CDIC steps from the
/// start the internal optimizer's end must still be a minimum (relaxed on,
/// it moves < 1e-4 eV).
/// The internal optimizer is checked with its Cartesian start and, so that
/// the CDIC steps are checked from every start too, without it.
fn same_minimum_within(
    model: &dyn Potential,
    start: &Structure,
    fmax: f64,
    degenerate: f64,
) -> (Relaxed, Relaxed) {
    let lbfgs = run(model, start, OptimizerKind::Lbfgs, fmax);
    same_minimum_as(model, start, fmax, degenerate, &lbfgs, 0.0);
    let internal = same_minimum_as(
        model,
        start,
        fmax,
        degenerate,
        &lbfgs,
        DEFAULT_INTERNAL_FROM_FMAX,
    );
    (lbfgs, internal)
}

/// The internal optimizer's end (with `from_fmax`) against `lbfgs`'s, as [`same_minimum_within`] says.
fn same_minimum_as(
    model: &dyn Potential,
    start: &Structure,
    fmax: f64,
    degenerate: f64,
    lbfgs: &Relaxed,
    from_fmax: f64,
) -> Relaxed {
    let internal = run_with(model, start, OptimizerKind::Internal, fmax, from_fmax);
    println!(
        "evaluations: lbfgs {} internal {}; energies {:.6} {:.6} eV",
        lbfgs.evaluations, internal.evaluations, lbfgs.energy, internal.energy
    );
    if internal.energy < lbfgs.energy - 1e-4 {
        let further = run(model, &lbfgs.structure, OptimizerKind::Bfgs, fmax / 100.0);
        let internal_further = run(
            model,
            &internal.structure,
            OptimizerKind::Bfgs,
            fmax / 100.0,
        );
        // CDIC steps end in a minimum. With the Cartesian start, the end can
        // lie on the flat stretch where L-BFGS's does (methane pressed into
        // the slab: 26 meV above the minimum that both relax on to, L-BFGS's
        // own end 79 meV): there only the minimum relaxed on to is compared.
        assert!(
            from_fmax > 0.0 || (internal_further.energy - internal.energy).abs() < 1e-4,
            "the internal optimizer's end {} eV relaxes on to {} eV",
            internal.energy,
            internal_further.energy
        );
        assert!(
            (further.energy - internal_further.energy).abs() < degenerate,
            "internal {} eV lower than L-BFGS {} eV; relaxed on, {} eV and {} eV",
            internal.energy,
            lbfgs.energy,
            internal_further.energy,
            further.energy
        );
    } else {
        assert!(
            (lbfgs.energy - internal.energy).abs() < 1e-4,
            "L-BFGS {} eV, internal {} eV",
            lbfgs.energy,
            internal.energy
        );
    }
    for i in 0..start.len() {
        if start.fixed[i] {
            assert_eq!(
                internal.structure.positions[i], start.positions[i],
                "fixed atom {i} moved"
            );
        }
    }
    assert_eq!(internal.structure.fixed, start.fixed);
    internal
}

/// A constrained-DIC trial of retinoic acid (25 % of the DICs, dr 2.5, made
/// by `curvhop move` from the valence model's minimum) with atoms pressed
/// together: steepest descent takes it to a minimum 0.18 eV above the one it
/// was made from. CDIC steps from the start turn the torsions back into that
/// minimum; with its Cartesian start the internal optimizer stays in the
/// trial's own basin.
#[test]
fn a_clashing_trial_is_relaxed_into_its_own_basin() {
    let reference = read("retinoic_acid.extxyz");
    let model = valence(&reference);
    let trial = read("retinoic_acid_clashing_trial.extxyz");
    // Each end relaxed on by small L-BFGS steps to a tight fmax, so that two
    // ends in one basin give one energy.
    let tight = RelaxOptions {
        fmax: 1e-5,
        max_step: 0.02,
        max_steps: 100_000,
        ..RelaxOptions::default()
    };
    let settled = |relaxed: &Relaxed| match relax_further(&model, &relaxed.structure, &tight) {
        Ok(r) if r.converged => r.energy,
        Ok(r) => panic!("not settled: fmax {}", r.fmax),
        Err(error) => panic!("{error}"),
    };
    let start = settled(&run(&model, &reference, OptimizerKind::Lbfgs, 1e-3));
    let with_start = run(&model, &trial, OptimizerKind::Internal, 0.025);
    let cdic_only = run_with(&model, &trial, OptimizerKind::Internal, 0.025, 0.0);
    let (with_start, cdic_only) = (settled(&with_start), settled(&cdic_only));
    println!("start {start:.6} eV, internal {with_start:.6} eV, CDIC steps only {cdic_only:.6} eV");
    // Steepest descent's minimum (`cargo xtask bench relax --system ra_valence`,
    // this file's trial 10: 1.643850 eV).
    assert!(
        (with_start - 1.643850).abs() < 1e-4,
        "internal ends at {with_start} eV"
    );
    assert!(
        (cdic_only - start).abs() < 1e-4,
        "CDIC steps from the start end at {cdic_only} eV, not the start's {start} eV"
    );
}

#[test]
fn retinoic_acid_with_the_valence_model() {
    let reference = read("retinoic_acid.extxyz");
    let model = valence(&reference);
    let start = rattled(&reference, 0.08, 7);
    same_minimum(&model, &start, 1e-3);
}

/// A rattled copy of a minimum of `model` near `file`'s structure.
///
/// The bundled adsorbate structures are far from a minimum of the composite
/// model (the molecule slides by several Å over the slab on its way down),
/// where different optimizers end, legitimately, in different minima of a
/// flat landscape; the comparison starts near one minimum instead, as a
/// basin-hopping trial does.
fn near_a_minimum(model: &dyn Potential, file: &str, stdev: f64, seed: u64) -> Structure {
    let minimum = run(model, &read(file), OptimizerKind::Lbfgs, 1e-4);
    rattled(&minimum.structure, stdev, seed)
}

#[test]
fn methane_on_ag111_with_fixed_layers() {
    let file = "ch4_ag111_2x2x4.extxyz";
    let model = adsorbate_model(&read(file));
    let start = near_a_minimum(&model, file, 0.08, 5);
    assert_eq!(start.fixed.iter().filter(|&&f| f).count(), 8);
    same_minimum(&model, &start, 1e-3);
}

/// Methane pressed into the slab, as a basin-hopping trial move leaves it:
/// the free silver atoms under it start with forces of several eV/Å and
/// their contacts with the fixed layer (the pair curvatures of the model
/// Hessian) hold them while the molecule is pushed back out.
#[test]
fn methane_pressed_into_the_slab() {
    let file = "ch4_ag111_2x2x4.extxyz";
    let model = adsorbate_model(&read(file));
    let minimum = run(&model, &read(file), OptimizerKind::Lbfgs, 1e-4);
    let mut start = rattled(&minimum.structure, 0.02, 13);
    for a in 0..start.len() {
        if start.tags[a] == 0 {
            start.positions[a][2] -= 0.8;
        }
    }
    let mut forces = vec![[0.0; 3]; start.len()];
    if let Err(error) = model.energy_forces(&start, &mut forces) {
        panic!("{error}");
    }
    let metal_force = (0..start.len())
        .filter(|&a| start.tags[a] != 0 && !start.fixed[a])
        .map(|a| forces[a].iter().map(|f| f * f).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    assert!(
        metal_force > 1.0,
        "largest force on a free Ag atom {metal_force} eV/Å"
    );
    // Two minima 0.3 meV apart: L-BFGS reaches the one, the internal
    // optimizer the other, each a minimum.
    same_minimum_within(&model, &start, 1e-3, 1e-3);
}

#[test]
fn beta_ionylideneacetic_acid_on_au111_with_a_fixed_slab() {
    let file = "beta_acid_au111_5x5x6.extxyz";
    let model = adsorbate_model(&read(file));
    let start = near_a_minimum(&model, file, 0.05, 9);
    assert_eq!(start.fixed.iter().filter(|&&f| f).count(), 150);
    same_minimum(&model, &start, 1e-3);
}

#[test]
fn linear_carbon_dioxide() {
    let reference = Structure::new(
        vec![6, 8, 8],
        vec![[0.0; 3], [1.16, 0.0, 0.0], [-1.16, 0.0, 0.0]],
    );
    let model = valence(&reference);
    // Bent by a few degrees and stretched unevenly.
    let start = Structure::new(
        vec![6, 8, 8],
        vec![[0.0, 0.05, 0.0], [1.22, 0.0, 0.02], [-1.12, -0.03, 0.0]],
    );
    let (_, internal) = same_minimum(&model, &start, 1e-4);
    let p = &internal.structure.positions;
    let a: Vec<f64> = (0..3).map(|c| p[1][c] - p[0][c]).collect();
    let b: Vec<f64> = (0..3).map(|c| p[2][c] - p[0][c]).collect();
    let cosine = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
        / ((a.iter().map(|x| x * x).sum::<f64>() * b.iter().map(|x| x * x).sum::<f64>()).sqrt());
    assert!(cosine < -0.9999, "O–C–O not linear: cos = {cosine}");
}

#[test]
fn a_bond_that_forms_during_the_relaxation() {
    // The valence model knows all four C–H bonds; the start has one H at
    // 1.9 Å, beyond the covalent rule (0.76 + 0.31 + 0.5 Å), so the
    // coordinates are first built without that bond and must be rebuilt
    // when the relaxation pulls it back.
    let reference = read("methane.extxyz");
    let model = valence(&reference);
    let mut start = reference.clone();
    let (c, h) = (start.positions[0], start.positions[4]);
    let d: Vec<f64> = (0..3).map(|k| h[k] - c[k]).collect();
    let length = d.iter().map(|x| x * x).sum::<f64>().sqrt();
    for k in 0..3 {
        start.positions[4][k] = c[k] + d[k] * 1.9 / length;
    }
    let start = rattled(&start, 0.03, 3);
    let bonded = |s: &Structure| {
        let p = &s.positions;
        (0..3)
            .map(|k| (p[4][k] - p[0][k]).powi(2))
            .sum::<f64>()
            .sqrt()
            < 0.76 + 0.31 + 0.5
    };
    assert!(!bonded(&start));
    let (_, internal) = same_minimum(&model, &start, 1e-4);
    assert!(bonded(&internal.structure));
    assert!(
        internal.energy < 1e-3,
        "methane back at its reference: {}",
        internal.energy
    );
}

#[test]
fn two_separate_fragments() {
    // Methane and water 3.5 Å apart, each relaxing and both moving rigidly
    // under their van der Waals attraction.
    let mut numbers = vec![6, 1, 1, 1, 1];
    let mut positions = read("methane.extxyz").positions;
    numbers.extend([8, 1, 1]);
    for p in [[0.0, 0.0, 0.0], [0.9572, 0.0, 0.0], [-0.24, 0.9266, 0.0]] {
        positions.push([p[0] + 3.5, p[1] + 0.3, p[2] - 0.2]);
    }
    let reference = Structure::new(numbers, positions);
    let model = valence(&reference);
    let start = rattled(&reference, 0.05, 11);
    same_minimum(&model, &start, 1e-4);
}
