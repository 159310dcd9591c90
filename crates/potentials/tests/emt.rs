//! EMT: agreement with ASE's numbers, forces against finite differences
//! (also near the smooth cutoff), invariances, thread safety and bad input.

mod common;

use atoms::{Cell, Structure, neighbour_pairs};
use common::{force_error, moved, read_test_extxyz, rotation};
use curvhop_potentials::{EMT_PARAMETERS, Emt, Potential, PotentialError};
use proptest::prelude::*;

/// The atomic numbers EMT has parameters for.
const EMT_NUMBERS: [u8; 11] = [13, 29, 47, 79, 28, 46, 78, 1, 6, 7, 8];

#[test]
fn embedded_table_equals_the_bundled_json() {
    let text = std::fs::read_to_string(common::data_path("emt_parameters.json"))
        .unwrap_or_else(|e| panic!("{e}"));
    let json: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"));
    let table = json.as_object().unwrap_or_else(|| panic!("not an object"));
    assert_eq!(table.len(), EMT_PARAMETERS.len());
    for p in &EMT_PARAMETERS {
        let values: Vec<f64> = table[p.symbol]
            .as_array()
            .unwrap_or_else(|| panic!("{}", p.symbol))
            .iter()
            .filter_map(|v| v.as_f64())
            .collect();
        assert_eq!(
            values,
            vec![p.e0, p.s0, p.v0, p.eta2, p.kappa, p.lambda, p.n0],
            "{}",
            p.symbol
        );
        assert_eq!(
            atoms::elements::by_number(p.number).map(|e| e.symbol),
            Some(p.symbol)
        );
    }
}

#[test]
fn agrees_with_ase_reference_numbers() -> Result<(), PotentialError> {
    let text = std::fs::read_to_string(common::data_path("emt_reference.json"))
        .unwrap_or_else(|e| panic!("{e}"));
    let cases: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"));
    let cases = cases.as_array().unwrap_or_else(|| panic!("not a list"));
    assert_eq!(cases.len(), 4);
    let emt = Emt::new();
    for case in cases {
        let file = case["file"].as_str().unwrap_or_default();
        let s = read_test_extxyz(file);
        let mut forces = vec![[0.0; 3]; s.len()];
        let energy = emt.energy_forces(&s, &mut forces)?;
        let reference = case["energy"].as_f64().unwrap_or(f64::NAN);
        assert!(
            (energy - reference).abs() < 1e-6,
            "{file}: {energy} vs ASE {reference}"
        );
        assert!((emt.energy(&s)? - energy).abs() < 1e-12);
        let reference_forces = case["forces"]
            .as_array()
            .unwrap_or_else(|| panic!("forces"));
        assert_eq!(reference_forces.len(), s.len());
        let mut worst: f64 = 0.0;
        for (f, r) in forces.iter().zip(reference_forces) {
            for k in 0..3 {
                worst = worst.max((f[k] - r[k].as_f64().unwrap_or(f64::NAN)).abs());
            }
        }
        assert!(worst < 1e-5, "{file}: force deviation {worst}");
    }
    Ok(())
}

/// A jittered fcc block (nearest distance ≈ 2.8 Å) of random EMT elements.
fn alloy_cluster_strategy() -> impl Strategy<Value = Structure> {
    (
        1usize..=2,
        prop::collection::vec(0usize..EMT_NUMBERS.len(), 32),
        prop::collection::vec(prop::array::uniform3(-0.25f64..0.25), 32),
        2.6f64..3.0,
    )
        .prop_map(|(cells, kinds, jitter, nn)| {
            let a = nn * 2f64.sqrt();
            let basis = [
                [0.0, 0.0, 0.0],
                [0.5, 0.5, 0.0],
                [0.5, 0.0, 0.5],
                [0.0, 0.5, 0.5],
            ];
            let mut numbers = Vec::new();
            let mut positions = Vec::new();
            for x in 0..cells {
                for y in 0..cells {
                    for z in 0..2 {
                        for b in &basis {
                            let m = numbers.len() % 32;
                            numbers.push(EMT_NUMBERS[kinds[m]]);
                            positions.push([
                                (x as f64 + b[0]) * a + jitter[m][0],
                                (y as f64 + b[1]) * a + jitter[m][1],
                                (z as f64 + b[2]) * a + jitter[m][2],
                            ]);
                        }
                    }
                }
            }
            Structure::new(numbers, positions)
        })
}

/// A small triclinic cell (edges 2.4–4 Å, smaller than the cutoff, so that
/// atoms see several images of themselves) with 1–4 atoms of random elements.
fn periodic_strategy() -> impl Strategy<Value = Structure> {
    (
        prop::array::uniform3(2.4f64..4.0),
        prop::array::uniform3(-0.8f64..0.8),
        prop::collection::vec((prop::array::uniform3(0.0f64..1.0), 0usize..11), 1..=4),
        0usize..3,
    )
        .prop_map(|(diagonal, skew, atoms, periodicity)| {
            let cell = Cell::new([
                [diagonal[0], 0.0, 0.0],
                [skew[0], diagonal[1], 0.0],
                [skew[1], skew[2], diagonal[2]],
            ]);
            let pbc = [[true; 3], [true, true, false], [true, false, false]][periodicity];
            let positions = atoms.iter().map(|(f, _)| cell.to_cartesian(*f)).collect();
            let numbers = atoms.iter().map(|(_, k)| EMT_NUMBERS[*k]).collect();
            Structure::new(numbers, positions).with_cell(cell, pbc)
        })
}

/// Atoms far enough apart and no pair within `margin` of the list cutoff,
/// where ASE's EMT (and ours) drops a pair whose weight is 7·10⁻⁶.
fn well_separated(s: &Structure, closest: f64, margin: f64) -> bool {
    let list_cutoff = Emt::new().cutoff().unwrap_or(0.0);
    neighbour_pairs(s, list_cutoff + margin).is_ok_and(|pairs| {
        pairs
            .iter()
            .all(|p| p.distance >= closest && (p.distance - list_cutoff).abs() > margin)
    })
}

fn tolerance(largest: f64) -> f64 {
    1e-6 * (1.0 + largest)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    #[test]
    fn cluster_forces_are_minus_the_gradient(s in alloy_cluster_strategy()) {
        prop_assume!(well_separated(&s, 1.2, 1e-3));
        let (error, largest) = force_error(&Emt::new(), &s, 1e-5)?;
        prop_assert!(error <= tolerance(largest), "{error} (|F| ≤ {largest})");
    }

    #[test]
    fn periodic_forces_are_minus_the_gradient(s in periodic_strategy()) {
        prop_assume!(well_separated(&s, 1.2, 1e-3));
        let (error, largest) = force_error(&Emt::new(), &s, 1e-5)?;
        prop_assert!(error <= tolerance(largest), "{error} (|F| ≤ {largest})");
    }

    /// Pairs straddling the Fermi cutoff r_c ≈ 5.38 Å, where w falls from 1 to 0.
    #[test]
    fn forces_near_the_smooth_cutoff(
        r in -0.45f64..0.45,
        third in prop::array::uniform3(-0.3f64..0.3),
        kinds in prop::array::uniform3(0usize..11),
    ) {
        let emt = Emt::new();
        let rc = emt.fermi_cutoff();
        let s = Structure::new(
            kinds.map(|k| EMT_NUMBERS[k]).to_vec(),
            vec![
                [0.0, 0.0, 0.0],
                [rc + r, 0.0, 0.0],
                [0.5 * (rc + r) + third[0], 2.7 + third[1], third[2]],
            ],
        );
        prop_assume!(well_separated(&s, 1.2, 1e-3));
        let (error, largest) = force_error(&emt, &s, 1e-5)?;
        prop_assert!(error <= tolerance(largest), "{error} (|F| ≤ {largest})");
    }

    #[test]
    fn energy_is_invariant_under_rigid_motion_and_permutation_of_like_atoms(
        s in alloy_cluster_strategy(),
        angles in prop::array::uniform3(-3.2f64..3.2),
        shift in prop::array::uniform3(-8.0f64..8.0),
    ) {
        let emt = Emt::new();
        let e = emt.energy(&s)?;
        let r = rotation(angles[0], angles[1], angles[2]);
        let e_moved = emt.energy(&moved(&s, &r, shift))?;
        prop_assert!((e - e_moved).abs() < 1e-9, "{e} vs {e_moved}");
        // Swap every pair of like atoms (i, j) with j the next atom of i's element.
        let mut permuted = s.clone();
        for i in 0..s.len() {
            if let Some(j) = (i + 1..s.len()).find(|&j| s.numbers[j] == s.numbers[i]) {
                permuted.positions.swap(i, j);
            }
        }
        let e_permuted = emt.energy(&permuted)?;
        prop_assert!((e - e_permuted).abs() < 1e-9, "{e} vs {e_permuted}");
    }

    #[test]
    fn periodic_energy_is_invariant_under_lattice_translation_and_rotation(
        s in periodic_strategy(),
        atom in 0usize..4,
        image in prop::array::uniform3(-2i32..=2),
        angles in prop::array::uniform3(-3.2f64..3.2),
    ) {
        let emt = Emt::new();
        let cell = s.cell.unwrap_or(Cell::orthorhombic(1.0, 1.0, 1.0));
        let atom = atom % s.len();
        let image: [f64; 3] = std::array::from_fn(|k| if s.pbc[k] { f64::from(image[k]) } else { 0.0 });
        let shift = cell.to_cartesian(image);
        let mut translated = s.clone();
        for k in 0..3 {
            translated.positions[atom][k] += shift[k];
        }
        let e = emt.energy(&s)?;
        let e_translated = emt.energy(&translated)?;
        prop_assert!((e - e_translated).abs() < 1e-9 * (1.0 + e.abs()), "{e} vs {e_translated}");
        let rotated = moved(&s, &rotation(angles[0], angles[1], angles[2]), [1.0, -2.0, 0.5]);
        let e_rotated = emt.energy(&rotated)?;
        prop_assert!((e - e_rotated).abs() < 1e-9 * (1.0 + e.abs()), "{e} vs {e_rotated}");
    }
}

#[test]
fn isolated_atoms_have_minus_e0_and_no_force() -> Result<(), PotentialError> {
    let s = Structure::new(vec![29, 79], vec![[0.0; 3], [20.0, 0.0, 0.0]]);
    let mut forces = [[1.0; 3]; 2];
    let e = Emt::new().energy_forces(&s, &mut forces)?;
    assert!((e - (3.51 + 3.80)).abs() < 1e-12, "{e}");
    assert_eq!(forces, [[0.0; 3]; 2]);
    Ok(())
}

#[test]
fn fcc_crystals_are_near_zero_at_their_ideal_lattice_constant() -> Result<(), PotentialError> {
    // EMT's energy reference: the ideal fcc crystal at nn distance β s₀ has
    // E ≈ 0 (exactly 0 were the cutoff beyond the 3rd shell sharp).
    let emt = Emt::new();
    for p in EMT_PARAMETERS.iter().take(7) {
        let a = curvhop_potentials::emt::BETA * p.s0 * curvhop_potentials::emt::BOHR * 2f64.sqrt();
        let s = Structure::new(
            vec![p.number; 4],
            vec![
                [0.0, 0.0, 0.0],
                [0.5 * a, 0.5 * a, 0.0],
                [0.5 * a, 0.0, 0.5 * a],
                [0.0, 0.5 * a, 0.5 * a],
            ],
        )
        .with_cell(Cell::orthorhombic(a, a, a), [true; 3]);
        let mut forces = [[0.0; 3]; 4];
        let e = emt.energy_forces(&s, &mut forces)? / 4.0;
        assert!(e.abs() < 0.05, "{}: {e} eV/atom", p.symbol);
        let largest = forces.iter().flatten().fold(0.0f64, |m, f| m.max(f.abs()));
        assert!(
            largest < 1e-10,
            "{}: symmetric crystal has force {largest}",
            p.symbol
        );
    }
    Ok(())
}

#[test]
fn element_without_parameters_is_named() {
    let s = Structure::new(vec![29, 26], vec![[0.0; 3], [2.5, 0.0, 0.0]]);
    match Emt::new().energy(&s) {
        Err(PotentialError::UnknownElement {
            model,
            symbol,
            index,
        }) => {
            assert_eq!((model.as_str(), symbol.as_str(), index), ("emt", "Fe", 1));
        }
        other => panic!("expected UnknownElement, got {other:?}"),
    }
}

#[test]
fn shared_between_threads_gives_the_same_numbers() -> Result<(), PotentialError> {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<Emt>();
    let emt = Emt::new();
    let s = read_test_extxyz("ch4_ag111_2x2x4_rattled0.extxyz");
    let mut reference = vec![[0.0; 3]; s.len()];
    let e = emt.energy_forces(&s, &mut reference)?;
    type Outcome = Result<(f64, Vec<[f64; 3]>), PotentialError>;
    let results: Vec<Outcome> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..4)
            .map(|_| {
                scope.spawn(|| {
                    let mut forces = vec![[0.0; 3]; s.len()];
                    let mut energy = 0.0;
                    for _ in 0..20 {
                        energy = emt.energy_forces(&s, &mut forces)?;
                    }
                    Ok((energy, forces))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|_| panic!("thread panicked")))
            .collect()
    });
    for result in results {
        let (energy, forces) = result?;
        assert_eq!(energy, e);
        assert_eq!(forces, reference);
    }
    Ok(())
}

#[test]
fn reused_neighbour_list_gives_bit_identical_results() -> Result<(), PotentialError> {
    // A relaxation's small steps reuse the Verlet list; results must not
    // depend on that (reproducible runs, also after --resume).
    let start = read_test_extxyz("ch4_ag111_2x2x4_rattled1.extxyz");
    let mut moved = start.clone();
    for (i, p) in moved.positions.iter_mut().enumerate() {
        p[i % 3] += 0.01 * ((i % 7) as f64 - 3.0);
    }
    let warm = Emt::new();
    let mut forces_warm = vec![[0.0; 3]; start.len()];
    warm.energy_forces(&start, &mut forces_warm)?;
    let e_warm = warm.energy_forces(&moved, &mut forces_warm)?;
    let cold = Emt::new();
    let mut forces_cold = vec![[0.0; 3]; start.len()];
    let e_cold = cold.energy_forces(&moved, &mut forces_cold)?;
    assert_eq!(e_warm.to_bits(), e_cold.to_bits());
    assert_eq!(forces_warm, forces_cold);
    Ok(())
}
