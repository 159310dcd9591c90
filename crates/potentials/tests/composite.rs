//! Composite models: energy = sum of parts + coupling computed separately,
//! the coupling against a brute-force image sum, exact forces (periodic and
//! not), the cache of all-fixed parts, and configuration errors.

mod common;

use atoms::Structure;
use curvhop_potentials::composite::{
    Composite, CouplingOptions, LennardJonesCoupling, Part, coupling_parameters, sub_structure,
};
use curvhop_potentials::{Emt, Potential, Valence};
use proptest::prelude::*;

use common::{data_path, force_error};

fn read(name: &str) -> Structure {
    match atoms::io::read_first(&data_path(name)) {
        Ok(s) => s,
        Err(error) => panic!("{name}: {error}"),
    }
}

fn indices(s: &Structure, molecule: bool) -> Vec<usize> {
    (0..s.len())
        .filter(|&a| (s.tags[a] == 0) == molecule)
        .collect()
}

/// Valence molecule (tag 0), EMT metal (the rest), LJ coupling.
fn adsorbate_model(s: &Structure) -> Composite {
    let molecule = indices(s, true);
    let metal = indices(s, false);
    let valence = match Valence::new(&sub_structure(s, &molecule)) {
        Ok(v) => v,
        Err(error) => panic!("{error}"),
    };
    let coupling = match LennardJonesCoupling::new(s, CouplingOptions::default()) {
        Ok(c) => c,
        Err(error) => panic!("{error}"),
    };
    let parts = vec![
        Part {
            label: "valence on tag:0".into(),
            atoms: molecule,
            model: Box::new(valence),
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

fn evaluate(p: &dyn Potential, s: &Structure) -> (f64, Vec<[f64; 3]>) {
    let mut forces = vec![[0.0; 3]; s.len()];
    match p.energy_forces(s, &mut forces) {
        Ok(e) => (e, forces),
        Err(error) => panic!("{}: {error}", p.name()),
    }
}

/// The coupling summed over lattice shifts −5..5 on each periodic axis, directly.
fn brute_force_coupling(s: &Structure, molecule: &[usize], metal: &[usize]) -> f64 {
    let options = CouplingOptions::default();
    let range = |k: usize| if s.pbc[k] { -5i32..=5 } else { 0..=0 };
    let cell = s.cell.map_or([[0.0; 3]; 3], |c| *c.vectors());
    let mut energy = 0.0;
    for &a in molecule {
        for &b in metal {
            let pa =
                coupling_parameters(s.numbers[a]).map_or((0.0, 0.0), |p| (p.distance, p.depth));
            let pb =
                coupling_parameters(s.numbers[b]).map_or((0.0, 0.0), |p| (p.distance, p.depth));
            let r0 = 0.5 * (pa.0 + pb.0);
            let eps = (pa.1 * pb.1).sqrt();
            for n0 in range(0) {
                for n1 in range(1) {
                    for n2 in range(2) {
                        let d: [f64; 3] = std::array::from_fn(|x| {
                            s.positions[b][x] - s.positions[a][x]
                                + f64::from(n0) * cell[0][x]
                                + f64::from(n1) * cell[1][x]
                                + f64::from(n2) * cell[2][x]
                        });
                        let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                        if r >= options.cutoff {
                            continue;
                        }
                        let x6 = (r0 / r).powi(6);
                        let lj = eps * (x6 * x6 - 2.0 * x6);
                        let t = ((r - options.switch_start)
                            / (options.cutoff - options.switch_start))
                            .clamp(0.0, 1.0);
                        let switch = 1.0 - t * t * t * (10.0 - 15.0 * t + 6.0 * t * t);
                        energy += lj * switch;
                    }
                }
            }
        }
    }
    energy
}

#[test]
fn energy_is_the_sum_of_parts_and_coupling() {
    for file in [
        "ch4_ag111_2x2x4.extxyz",
        "beta_acid_au111_5x5x6.extxyz",
        "ch4_ag111_2x2x4_rattled0.extxyz",
    ] {
        let s = read(file);
        let composite = adsorbate_model(&s);
        let (total, forces) = evaluate(&composite, &s);

        let molecule = indices(&s, true);
        let metal = indices(&s, false);
        let mol = sub_structure(&s, &molecule);
        let slab = sub_structure(&s, &metal);
        let valence = match Valence::new(&mol) {
            Ok(v) => v,
            Err(error) => panic!("{error}"),
        };
        let (e_mol, f_mol) = evaluate(&valence, &mol);
        let (e_slab, f_slab) = evaluate(&Emt::new(), &slab);
        let coupling = match LennardJonesCoupling::new(&s, CouplingOptions::default()) {
            Ok(c) => c,
            Err(error) => panic!("{error}"),
        };
        let mut f_coupling = vec![[0.0; 3]; s.len()];
        let e_coupling = match coupling.energy_forces(&s, &[&molecule, &metal], &mut f_coupling) {
            Ok(e) => e,
            Err(error) => panic!("{error}"),
        };
        let brute = brute_force_coupling(&s, &molecule, &metal);
        println!(
            "{file}: molecule {e_mol:.6}, slab {e_slab:.6}, coupling {e_coupling:.6} (brute force {brute:.6}) eV"
        );
        assert!(
            (e_coupling - brute).abs() < 1e-10,
            "{e_coupling} vs {brute}"
        );
        assert!((total - (e_mol + e_slab + e_coupling)).abs() < 1e-10);

        let mut expected = f_coupling.clone();
        for (k, &a) in molecule.iter().enumerate() {
            for x in 0..3 {
                expected[a][x] += f_mol[k][x];
            }
        }
        for (k, &a) in metal.iter().enumerate() {
            for x in 0..3 {
                expected[a][x] += f_slab[k][x];
            }
        }
        for (f, g) in forces.iter().zip(&expected) {
            for x in 0..3 {
                assert!((f[x] - g[x]).abs() < 1e-10);
            }
        }
    }
}

#[test]
fn epsilon_scale_scales_the_coupling() {
    let s = read("ch4_ag111_2x2x4_rattled0.extxyz");
    let molecule = indices(&s, true);
    let metal = indices(&s, false);
    let energy = |scale: f64| {
        let options = CouplingOptions {
            epsilon_scale: scale,
            ..CouplingOptions::default()
        };
        let coupling = match LennardJonesCoupling::new(&s, options) {
            Ok(c) => c,
            Err(error) => panic!("{error}"),
        };
        let mut forces = vec![[0.0; 3]; s.len()];
        match coupling.energy_forces(&s, &[&molecule, &metal], &mut forces) {
            Ok(e) => e,
            Err(error) => panic!("{error}"),
        }
    };
    let full = energy(1.0);
    assert!(full != 0.0);
    assert!((energy(0.4) - 0.4 * full).abs() < 1e-12);
    assert_eq!(energy(0.0), 0.0);
}

#[test]
fn all_fixed_parts_are_cached_not_dropped() {
    // β-acid on Au(111): every Au atom is fixed in the file.
    let s = read("beta_acid_au111_5x5x6.extxyz");
    let metal = indices(&s, false);
    assert!(metal.iter().all(|&a| s.fixed[a]));
    let composite = adsorbate_model(&s);
    let (first, _) = evaluate(&composite, &s);
    let terms = |s: &Structure| {
        let mut forces = vec![[0.0; 3]; s.len()];
        match composite.energy_terms(s, &mut forces) {
            Ok(t) => t,
            Err(error) => panic!("{error}"),
        }
    };
    // The metal part is in the energy, equal to EMT on the slab.
    let (e_slab, _) = evaluate(&Emt::new(), &sub_structure(&s, &metal));
    assert_eq!(terms(&s).parts[1], e_slab);
    // Moving the molecule reuses the cached slab; the total follows.
    let mut moved = s.clone();
    for &a in &indices(&s, true) {
        moved.positions[a][2] += 0.1;
    }
    assert_eq!(terms(&moved).parts[1], e_slab);
    assert_ne!(evaluate(&composite, &moved).0, first);
    // Moving a fixed metal atom is noticed: the cache is keyed on positions.
    let mut pushed = s.clone();
    pushed.positions[metal[0]][0] += 0.05;
    let (e_pushed, _) = evaluate(&Emt::new(), &sub_structure(&pushed, &metal));
    assert_eq!(terms(&pushed).parts[1], e_pushed);
    assert_ne!(e_pushed, e_slab);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    /// CH4 on Ag(111), periodic in the surface plane, randomly perturbed by
    /// up to 0.15 Å per coordinate and lifted by up to 8 Å (through the
    /// coupling's switching region).
    #[test]
    fn periodic_forces_match_central_differences(
        noise in prop::collection::vec(-0.15f64..0.15, 63),
        lift in 0.0f64..8.0,
    ) {
        let mut s = read("ch4_ag111_2x2x4.extxyz");
        for (a, p) in s.positions.iter_mut().enumerate() {
            for k in 0..3 {
                p[k] += noise[3 * a + k];
            }
            if s.tags[a] == 0 {
                p[2] += lift;
            }
        }
        let composite = adsorbate_model(&s);
        let (worst, largest) = force_error(&composite, &s, 1e-5)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert!(worst < 2e-6 * largest.max(1.0), "{} of {}", worst, largest);
    }

    /// The same without periodicity: CH4 above a finite Ag cluster.
    #[test]
    fn open_forces_match_central_differences(
        noise in prop::collection::vec(-0.15f64..0.15, 63),
    ) {
        let mut s = read("ch4_ag111_2x2x4.extxyz");
        s.pbc = [false; 3];
        s.cell = None;
        for (a, p) in s.positions.iter_mut().enumerate() {
            for k in 0..3 {
                p[k] += noise[3 * a + k];
            }
        }
        let composite = adsorbate_model(&s);
        let (worst, largest) = force_error(&composite, &s, 1e-5)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert!(worst < 2e-6 * largest.max(1.0), "{} of {}", worst, largest);
    }
}

#[test]
fn bad_part_layouts_are_errors() {
    let s = read("ch4_ag111_2x2x4.extxyz");
    let molecule = indices(&s, true);
    let metal = indices(&s, false);
    let part = |atoms: Vec<usize>| Part {
        label: "emt".into(),
        atoms,
        model: Box::new(Emt::new()),
        periodic: true,
    };
    // An atom in no part.
    let error = Composite::new(&s, vec![part(metal.clone())], None);
    assert!(error.is_err_and(|e| e.to_string().contains("in no part")));
    // Overlapping parts.
    let mut both = metal.clone();
    both.push(molecule[0]);
    let error = Composite::new(&s, vec![part(both), part(molecule.clone())], None);
    assert!(error.is_err_and(|e| e.to_string().contains("must not overlap")));
    // An element without coupling parameters.
    let sodium = Structure::new(vec![11, 6], vec![[0.0; 3], [3.0, 0.0, 0.0]]);
    assert!(LennardJonesCoupling::new(&sodium, CouplingOptions::default()).is_err());
    // A cutoff of millions of cells in a slab: each evaluation would sum
    // about 10¹³ images per pair, so it is refused, naming the key.
    let far = CouplingOptions {
        cutoff: 1e7,
        ..CouplingOptions::default()
    };
    let error = LennardJonesCoupling::new(&s, far);
    assert!(
        error
            .as_ref()
            .is_err_and(|e| e.to_string().contains("parameter `cutoff`")
                && e.to_string().contains("periodic images")),
        "{error:?}"
    );
    let long = CouplingOptions {
        cutoff: 100.0,
        ..CouplingOptions::default()
    };
    assert!(LennardJonesCoupling::new(&s, long).is_ok());
    // A structure other than the reference.
    let composite = adsorbate_model(&s);
    let other = read("beta_acid_au111_5x5x6.extxyz");
    assert!(composite.energy(&other).is_err());
}

#[test]
fn a_non_periodic_part_ignores_the_cell() {
    // CH4 in the 2×2 Ag cell feels its own periodic images; marked
    // non-periodic it is the isolated molecule, and the composite's molecule
    // part equals the valence model of the gas-phase molecule.
    let s = read("ch4_ag111_2x2x4.extxyz");
    let molecule = indices(&s, true);
    let metal = indices(&s, false);
    let mut gas = sub_structure(&s, &molecule);
    gas.cell = None;
    gas.pbc = [false; 3];
    let valence = match Valence::new(&gas) {
        Ok(v) => v,
        Err(error) => panic!("{error}"),
    };
    let (e_gas, _) = evaluate(&valence, &gas);
    let composite = match Composite::new(
        &s,
        vec![
            Part {
                label: "isolated CH4".into(),
                atoms: molecule.clone(),
                model: Box::new(valence),
                periodic: false,
            },
            Part {
                label: "emt".into(),
                atoms: metal,
                model: Box::new(Emt::new()),
                periodic: true,
            },
        ],
        None,
    ) {
        Ok(c) => c,
        Err(error) => panic!("{error}"),
    };
    let mut forces = vec![[0.0; 3]; s.len()];
    let terms = match composite.energy_terms(&s, &mut forces) {
        Ok(t) => t,
        Err(error) => panic!("{error}"),
    };
    assert_eq!(terms.parts[0], e_gas);
    // With the cell, the images' van der Waals attraction counts.
    let periodic = adsorbate_model(&s);
    let mut forces = vec![[0.0; 3]; s.len()];
    let with_images = match periodic.energy_terms(&s, &mut forces) {
        Ok(t) => t,
        Err(error) => panic!("{error}"),
    };
    assert!(
        with_images.parts[0] < e_gas,
        "{} vs {e_gas}",
        with_images.parts[0]
    );
}
