//! Lennard-Jones and Morse: forces against finite differences, invariances,
//! the Cambridge Cluster Database minima and bad input.

mod common;

use atoms::{Cell, Structure, neighbour_pairs};
use common::{
    force_error, mackay_icosahedron, moved, rotation, steepest_descent, truncated_octahedron_38,
};
use curvhop_potentials::{LennardJones, Morse, Potential, PotentialError};
use proptest::prelude::*;

/// A cluster on a jittered simple cubic lattice (nearest distance ≥ 0.9).
fn jittered_cluster(side: usize, jitter: &[f64]) -> Structure {
    let mut positions = Vec::new();
    let mut m = 0;
    for a in 0..side {
        for b in 0..side {
            for c in 0..side {
                let p = [a, b, c].map(|x| x as f64 * 1.1);
                positions.push(std::array::from_fn(|k| {
                    p[k] + jitter[(m + k) % jitter.len()]
                }));
                m += 3;
            }
        }
    }
    Structure::new(vec![18; positions.len()], positions)
}

fn cluster_strategy() -> impl Strategy<Value = Structure> {
    (2usize..=3, prop::collection::vec(-0.1f64..0.1, 81))
        .prop_map(|(side, jitter)| jittered_cluster(side, &jitter))
}

/// A small triclinic periodic cell (edges 1.8–2.6) with 1–4 atoms.
fn periodic_strategy() -> impl Strategy<Value = Structure> {
    (
        prop::array::uniform3(1.8f64..2.6),
        prop::array::uniform3(-0.4f64..0.4),
        prop::collection::vec(prop::array::uniform3(0.0f64..1.0), 1..=4),
        prop::array::uniform3(-1.0f64..1.0),
    )
        .prop_map(|(diagonal, skew, fractional, pbc_pick)| {
            let cell = Cell::new([
                [diagonal[0], 0.0, 0.0],
                [skew[0], diagonal[1], 0.0],
                [skew[1], skew[2], diagonal[2]],
            ]);
            let positions = fractional.iter().map(|f| cell.to_cartesian(*f)).collect();
            // Mostly fully periodic, sometimes a slab or a wire.
            let pbc = [true, pbc_pick[1] > -0.6, pbc_pick[2] > -0.3];
            Structure::new(vec![18; fractional.len()], positions).with_cell(cell, pbc)
        })
}

/// `true` when no pair is closer than `closest` or within `margin` of `cutoff`.
fn well_separated(s: &Structure, closest: f64, cutoff: f64, margin: f64) -> bool {
    neighbour_pairs(s, cutoff + margin).is_ok_and(|pairs| {
        pairs
            .iter()
            .all(|p| p.distance >= closest && (p.distance - cutoff).abs() > margin)
    })
}

fn models(cutoff: Option<f64>) -> Vec<Box<dyn Potential>> {
    let mut lj = LennardJones::new(1.3, 0.95);
    lj.cutoff = cutoff;
    let mut morse = Morse::new(0.7, 1.05, 4.5);
    morse.cutoff = cutoff;
    vec![Box::new(lj), Box::new(morse)]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn cluster_forces_are_minus_the_gradient(s in cluster_strategy()) {
        for model in models(None) {
            let (error, largest) = force_error(model.as_ref(), &s, 1e-5)?;
            prop_assert!(error <= 1e-6 * (1.0 + largest), "{}: {error} (|F| ≤ {largest})", model.name());
        }
    }

    #[test]
    fn cluster_with_cutoff_forces_and_both_summations(s in cluster_strategy(), cutoff in 1.2f64..2.6) {
        prop_assume!(well_separated(&s, 0.85, cutoff, 1e-3));
        for model in models(Some(cutoff)) {
            let (error, largest) = force_error(model.as_ref(), &s, 1e-5)?;
            prop_assert!(error <= 1e-6 * (1.0 + largest), "{}: {error}", model.name());
        }
        let lj = LennardJones::new(1.0, 1.0).with_cutoff(cutoff);
        let mut direct = vec![[0.0; 3]; s.len()];
        let mut listed = vec![[0.0; 3]; s.len()];
        let e_direct = lj.energy_forces_by(&s, &mut direct, false)?;
        let e_listed = lj.energy_forces_by(&s, &mut listed, true)?;
        prop_assert!((e_direct - e_listed).abs() < 1e-10 * (1.0 + e_direct.abs()));
        for (a, b) in direct.iter().zip(&listed) {
            for k in 0..3 {
                prop_assert!((a[k] - b[k]).abs() < 1e-9 * (1.0 + a[k].abs()));
            }
        }
    }

    #[test]
    fn periodic_forces_are_minus_the_gradient(s in periodic_strategy(), cutoff in 2.0f64..3.2) {
        prop_assume!(well_separated(&s, 0.85, cutoff, 1e-3));
        for model in models(Some(cutoff)) {
            let (error, largest) = force_error(model.as_ref(), &s, 1e-5)?;
            prop_assert!(error <= 1e-6 * (1.0 + largest), "{}: {error}", model.name());
        }
    }

    #[test]
    fn energy_is_invariant_under_rigid_motion_and_permutation(
        s in cluster_strategy(),
        angles in prop::array::uniform3(-3.2f64..3.2),
        shift in prop::array::uniform3(-5.0f64..5.0),
        swap in (0usize..8, 0usize..8),
    ) {
        for model in models(None).into_iter().chain(models(Some(1.9))) {
            let e = model.energy(&s)?;
            let r = rotation(angles[0], angles[1], angles[2]);
            let e_moved = model.energy(&moved(&s, &r, shift))?;
            prop_assert!((e - e_moved).abs() < 1e-10 * (1.0 + e.abs()), "{} vs {}", e, e_moved);
            let mut permuted = s.clone();
            permuted.positions.swap(swap.0, swap.1);
            permuted.positions.reverse();
            let e_permuted = model.energy(&permuted)?;
            prop_assert!((e - e_permuted).abs() < 1e-10 * (1.0 + e.abs()));
        }
    }

    #[test]
    fn periodic_energy_is_invariant_under_lattice_translation_and_rotation(
        s in periodic_strategy(),
        atom in 0usize..4,
        image in prop::array::uniform3(-2i32..=2),
        angles in prop::array::uniform3(-3.2f64..3.2),
    ) {
        prop_assume!(well_separated(&s, 0.85, 2.3, 0.0));
        let cell = s.cell.unwrap_or(Cell::orthorhombic(1.0, 1.0, 1.0));
        let mut translated = s.clone();
        let atom = atom % s.len();
        let image: [f64; 3] = std::array::from_fn(|k| if s.pbc[k] { f64::from(image[k]) } else { 0.0 });
        let shift = cell.to_cartesian(image);
        for k in 0..3 {
            translated.positions[atom][k] += shift[k];
        }
        let rotated = moved(&s, &rotation(angles[0], angles[1], angles[2]), [0.3, -0.2, 0.1]);
        for model in models(Some(2.3)) {
            let e = model.energy(&s)?;
            let e_translated = model.energy(&translated)?;
            prop_assert!((e - e_translated).abs() < 1e-9 * (1.0 + e.abs()), "{e} vs {e_translated}");
            let e_rotated = model.energy(&rotated)?;
            prop_assert!((e - e_rotated).abs() < 1e-9 * (1.0 + e.abs()), "{e} vs {e_rotated}");
        }
    }
}

#[test]
fn dimers_have_their_textbook_minima() -> Result<(), PotentialError> {
    let dimer = |r: f64| Structure::new(vec![18, 18], vec![[0.0; 3], [r, 0.0, 0.0]]);
    let lj = LennardJones::new(2.0, 1.5);
    let mut f = [[0.0; 3]; 2];
    let e = lj.energy_forces(&dimer(1.5 * 2f64.powf(1.0 / 6.0)), &mut f)?;
    assert!((e + 2.0).abs() < 1e-12, "{e}");
    assert!(f[0][0].abs() < 1e-12);
    assert!((lj.energy(&dimer(1.5))?).abs() < 1e-12);
    let morse = Morse::new(0.8, 2.2, 6.0);
    let e = morse.energy_forces(&dimer(2.2), &mut f)?;
    assert!((e + 0.8).abs() < 1e-12, "{e}");
    assert!(f[0][0].abs() < 1e-12);
    // Compressed: repulsive, atom 0 pushed towards −x.
    morse.energy_forces(&dimer(2.0), &mut f)?;
    assert!(f[0][0] < 0.0 && f[1][0] > 0.0);
    Ok(())
}

#[test]
fn cutoff_shifts_the_energy_to_zero_and_keeps_forces_exact_inside() -> Result<(), PotentialError> {
    let lj = LennardJones::default().with_cutoff(2.5);
    let dimer = |r: f64| Structure::new(vec![18, 18], vec![[0.0; 3], [0.0, r, 0.0]]);
    assert!(lj.energy(&dimer(2.5 - 1e-9))?.abs() < 1e-9);
    assert_eq!(lj.energy(&dimer(2.5 + 1e-9))?, 0.0);
    let shifted = lj.energy(&dimer(1.3))?;
    assert!((shifted - (lj.pair_energy(1.3) - lj.pair_energy(2.5))).abs() < 1e-14);
    // Just inside the cutoff the force is still minus the gradient.
    let (error, _) = force_error(&lj, &dimer(2.5 - 2e-4), 1e-5)?;
    assert!(error < 1e-8, "{error}");
    let morse = Morse::default().with_cutoff(1.8);
    let (error, _) = force_error(&morse, &dimer(1.8 - 2e-4), 1e-5)?;
    assert!(error < 1e-8, "{error}");
    Ok(())
}

#[test]
fn direct_loop_and_neighbour_list_agree_on_a_large_cluster() -> Result<(), PotentialError> {
    let jitter: Vec<f64> = (0..97)
        .map(|i| ((i * 37 % 97) as f64 / 97.0 - 0.5) * 0.2)
        .collect();
    let s = jittered_cluster(8, &jitter);
    assert!(s.len() > curvhop_potentials::DIRECT_LOOP_LIMIT);
    let lj = LennardJones::default().with_cutoff(2.5);
    let mut direct = vec![[0.0; 3]; s.len()];
    let mut listed = vec![[0.0; 3]; s.len()];
    let e_direct = lj.energy_forces_by(&s, &mut direct, false)?;
    let e_listed = lj.energy_forces_by(&s, &mut listed, true)?;
    let e_default = lj.energy(&s)?;
    assert!((e_direct - e_listed).abs() < 1e-9 * e_direct.abs());
    assert!((e_direct - e_default).abs() < 1e-9 * e_direct.abs());
    let worst = direct
        .iter()
        .zip(&listed)
        .flat_map(|(a, b)| (0..3).map(move |k| (a[k] - b[k]).abs()))
        .fold(0.0f64, f64::max);
    assert!(worst < 1e-9, "{worst}");
    Ok(())
}

fn relaxed_lj_energy(positions: Vec<[f64; 3]>) -> Result<f64, PotentialError> {
    let s = Structure::new(vec![18; positions.len()], positions);
    let (_, energy) = steepest_descent(&LennardJones::default(), &s, 1e-5, 100_000)?;
    Ok(energy)
}

#[test]
fn cambridge_cluster_database_minima() -> Result<(), PotentialError> {
    let lj13 = mackay_icosahedron(1, 1.1);
    let lj55 = mackay_icosahedron(2, 1.1);
    let lj38 = truncated_octahedron_38(1.1);
    assert_eq!((lj13.len(), lj38.len(), lj55.len()), (13, 38, 55));
    for (positions, reference) in [(lj13, -44.326801), (lj38, -173.928427), (lj55, -279.248470)] {
        let n = positions.len();
        let energy = relaxed_lj_energy(positions)?;
        assert!(
            (energy - reference).abs() < 2e-6,
            "LJ{n}: {energy:.7} vs {reference}"
        );
    }
    Ok(())
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let periodic = Structure::new(vec![18], vec![[0.0; 3]])
        .with_cell(Cell::orthorhombic(3.0, 3.0, 3.0), [true; 3]);
    assert!(matches!(
        LennardJones::default().energy(&periodic),
        Err(PotentialError::Unsupported { .. })
    ));
    assert!(matches!(
        Morse::default().energy(&periodic),
        Err(PotentialError::Unsupported { .. })
    ));
    let dimer = Structure::new(vec![18, 18], vec![[0.0; 3], [1.0, 0.0, 0.0]]);
    assert!(matches!(
        LennardJones::new(1.0, -1.0).energy(&dimer),
        Err(PotentialError::InvalidParameter { ref name, .. }) if name == "sigma"
    ));
    assert!(matches!(
        Morse::default().with_cutoff(f64::NAN).energy(&dimer),
        Err(PotentialError::InvalidParameter { ref name, .. }) if name == "cutoff"
    ));
    let mut short = [[0.0; 3]; 1];
    assert!(matches!(
        LennardJones::default().energy_forces(&dimer, &mut short),
        Err(PotentialError::BufferLength {
            expected: 2,
            found: 1
        })
    ));
    let overlapping = Structure::new(vec![18, 18], vec![[0.0; 3], [0.0; 3]]);
    assert!(matches!(
        LennardJones::default().energy(&overlapping),
        Err(PotentialError::NonFinite { .. })
    ));
}
