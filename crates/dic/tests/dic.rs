//! DIC and CDIC properties on the bundled molecules and random perturbations of them.

use std::path::PathBuf;

use atoms::Structure;
use curvhop_dic::{Coordinate, CoordinateSystem, DicError, DicOptions, generalized_inverse};
use faer::Mat;
use proptest::prelude::*;

fn data(name: &str) -> Structure {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(name);
    match atoms::io::read_first(&path) {
        Ok(s) => s,
        Err(e) => panic!("reading {}: {e}", path.display()),
    }
}

const MOLECULES: [&str; 6] = [
    "methane.extxyz",
    "ethane.extxyz",
    "benzene.extxyz",
    "cyclohexane.extxyz",
    "beta_ionylideneacetic_acid.extxyz",
    "retinoic_acid.extxyz",
];

fn linear_molecules() -> Vec<Structure> {
    vec![
        // CO2
        Structure::new(
            vec![8, 6, 8],
            vec![[0.0, 0.0, -1.16], [0.0, 0.0, 0.0], [0.0, 0.0, 1.16]],
        ),
        // HCN along a skew axis
        Structure::new(
            vec![1, 6, 7],
            [[-1.066, 0.0, 0.0], [0.0, 0.0, 0.0], [1.156, 0.0, 0.0]]
                .iter()
                .map(|p| [p[0] * 0.6, p[0] * 0.8, 1.0])
                .collect(),
        ),
        // acetylene
        Structure::new(
            vec![1, 6, 6, 1],
            vec![
                [0.0, -1.66, 0.0],
                [0.0, -0.60, 0.0],
                [0.0, 0.60, 0.0],
                [0.0, 1.66, 0.0],
            ],
        ),
    ]
}

/// A zig-zag n-alkane CₙH₂ₙ₊₂ with tetrahedral hydrogens (Å).
fn alkane(n: usize) -> Structure {
    let (rise, zig) = (1.257, 0.889);
    let carbons: Vec<[f64; 3]> = (0..n)
        .map(|i| [i as f64 * rise, if i % 2 == 0 { 0.0 } else { zig }, 0.0])
        .collect();
    let mut numbers = vec![6u8; n];
    let mut positions = carbons.clone();
    let unit = |v: [f64; 3]| {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|x| x / l)
    };
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let half = (109.47f64 / 2.0).to_radians();
    for i in 0..n {
        let c = carbons[i];
        let mut directions = Vec::new();
        if n == 1 {
            let s = 1.0 / 3f64.sqrt();
            directions = vec![[s, s, s], [-s, -s, s], [-s, s, -s], [s, -s, -s]];
        } else if i == 0 || i == n - 1 {
            let other = if i == 0 { carbons[1] } else { carbons[n - 2] };
            let u = unit(sub(other, c));
            let e1 = [0.0, 0.0, 1.0];
            let e2 = unit([
                u[1] * e1[2] - u[2] * e1[1],
                u[2] * e1[0] - u[0] * e1[2],
                u[0] * e1[1] - u[1] * e1[0],
            ]);
            let radial = (8.0f64 / 9.0).sqrt();
            for k in 0..3 {
                let phi = 2.0 * std::f64::consts::PI * k as f64 / 3.0;
                directions.push(std::array::from_fn(|m| {
                    -u[m] / 3.0 + radial * (phi.cos() * e1[m] + phi.sin() * e2[m])
                }));
            }
        } else {
            let bisector = unit([
                2.0 * c[0] - carbons[i - 1][0] - carbons[i + 1][0],
                2.0 * c[1] - carbons[i - 1][1] - carbons[i + 1][1],
                0.0,
            ]);
            for sign in [1.0, -1.0] {
                directions.push([
                    half.cos() * bisector[0],
                    half.cos() * bisector[1],
                    sign * half.sin(),
                ]);
            }
        }
        for d in directions {
            numbers.push(1);
            positions.push(std::array::from_fn(|m| c[m] + 1.09 * d[m]));
        }
    }
    Structure::new(numbers, positions)
}

fn perturbed(s: &Structure, noise: &[[f64; 3]]) -> Structure {
    let mut out = s.clone();
    for (p, d) in out.positions.iter_mut().zip(noise.iter().cycle()) {
        for k in 0..3 {
            p[k] += d[k];
        }
    }
    out
}

fn rotation(angles: [f64; 3]) -> [[f64; 3]; 3] {
    curvhop_dic::rigid::tait_bryan_matrix(angles[0], angles[1], angles[2])
}

fn moved_rigidly(s: &Structure, angles: [f64; 3], shift: [f64; 3]) -> Structure {
    let r = rotation(angles);
    let mut out = s.clone();
    for p in &mut out.positions {
        let q = *p;
        *p = std::array::from_fn(|i| (0..3).map(|j| r[i][j] * q[j]).sum::<f64>() + shift[i]);
    }
    out
}

fn fail(e: DicError) -> TestCaseError {
    TestCaseError::fail(e.to_string())
}

fn max_abs_identity_error(m: &Mat<f64>) -> f64 {
    let mut worst: f64 = 0.0;
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            let expected = if i == j { 1.0 } else { 0.0 };
            worst = worst.max((m[(i, j)] - expected).abs());
        }
    }
    worst
}

fn noise_strategy() -> impl Strategy<Value = Vec<[f64; 3]>> {
    prop::collection::vec(prop::array::uniform3(-0.08f64..0.08), 7)
}

#[test]
fn dic_count_is_3n_minus_6_on_the_bundled_molecules() -> Result<(), DicError> {
    for name in MOLECULES {
        let s = data(name);
        let system = CoordinateSystem::dic(&s, &DicOptions::default())?;
        assert_eq!(system.len(), 3 * s.len() - 6, "{name}");
        let basis = system.blocks()[0]
            .dic()
            .ok_or(DicError::EmptySubsystem { subsystem: 0 })?;
        // The kept spectrum sits far above the threshold: no borderline count.
        let smallest = basis.eigenvalues().last().copied().unwrap_or(0.0);
        assert!(smallest > 100.0 * basis.threshold(), "{name}: {smallest:e}");
    }
    Ok(())
}

/// Long chains have very soft bending DICs (5e-9 λ_max at 500 atoms): a
/// threshold like geomeTRIC's 1e-6 would drop some of them.
#[test]
fn dic_count_is_3n_minus_6_for_a_152_atom_alkane() -> Result<(), DicError> {
    let s = alkane(50);
    assert_eq!(s.len(), 152);
    let system = CoordinateSystem::dic(&s, &DicOptions::default())?;
    assert_eq!(system.len(), 3 * s.len() - 6);
    Ok(())
}

#[test]
fn dic_count_is_3n_minus_5_for_linear_molecules() -> Result<(), DicError> {
    for s in linear_molecules() {
        let system = CoordinateSystem::dic(&s, &DicOptions::default())?;
        assert_eq!(system.len(), 3 * s.len() - 5, "{}", s.formula());
        let cdic = CoordinateSystem::cdic(&s, &[(0..s.len()).collect()], &DicOptions::default())?;
        let counts = cdic.counts();
        assert_eq!(
            (counts.translations, counts.rotations, counts.total()),
            (3, 2, 3 * s.len())
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn dic_count_and_generalized_inverse_on_perturbed_molecules(
        which in 0..MOLECULES.len(),
        noise in noise_strategy(),
    ) {
        let s = perturbed(&data(MOLECULES[which]), &noise);
        let system = CoordinateSystem::dic(&s, &DicOptions::default()).map_err(fail)?;
        prop_assert_eq!(system.len(), 3 * s.len() - 6);
        let b = system.wilson_b(&s).map_err(fail)?;
        let inverse = generalized_inverse(b.as_ref()).map_err(fail)?;
        let product = &b * &inverse;
        prop_assert!(max_abs_identity_error(&product) < 1e-10);
    }

    #[test]
    fn dic_values_are_invariant_under_rigid_motion(
        which in 0..MOLECULES.len(),
        noise in noise_strategy(),
        angles in prop::array::uniform3(-3.0f64..3.0),
        shift in prop::array::uniform3(-10.0f64..10.0),
    ) {
        let reference = data(MOLECULES[which]);
        let system = CoordinateSystem::dic(&reference, &DicOptions::default()).map_err(fail)?;
        let s = perturbed(&reference, &noise);
        let d = system.values(&s).map_err(fail)?;
        let moved = moved_rigidly(&s, angles, shift);
        let d_moved = system.values(&moved).map_err(fail)?;
        for (a, b) in d.iter().zip(&d_moved) {
            prop_assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
    }

    #[test]
    fn an_infinitesimal_step_changes_one_coordinate_alone(
        which in 0..MOLECULES.len(),
        noise in noise_strategy(),
        pick in 0.0f64..1.0,
        cdic in any::<bool>(),
    ) {
        let s = perturbed(&data(MOLECULES[which]), &noise);
        let options = DicOptions::default();
        let system = if cdic {
            CoordinateSystem::cdic(&s, &[(0..s.len()).collect()], &options)
        } else {
            CoordinateSystem::dic(&s, &options)
        }
        .map_err(fail)?;
        let k = ((pick * system.len() as f64) as usize).min(system.len() - 1);
        let h = 1e-6;
        let d0 = system.values(&s).map_err(fail)?;
        let mut delta = vec![0.0; system.len()];
        delta[k] = h;
        let dx = system.cartesian_step(&s, &delta).map_err(fail)?;
        let mut moved = s.clone();
        for (p, d) in moved.positions.iter_mut().zip(&dx) {
            for c in 0..3 {
                p[c] += d[c];
            }
        }
        let d1 = system.values(&moved).map_err(fail)?;
        for j in 0..system.len() {
            let expected = if j == k { h } else { 0.0 };
            // Second-order terms are O(h²) relative to unit coordinates.
            prop_assert!((d1[j] - d0[j] - expected).abs() < 1e-9, "coordinate {j} of {}: {}", system.len(), d1[j] - d0[j]);
        }
    }

    #[test]
    fn back_transformation_reaches_the_target(
        which in 0..MOLECULES.len(),
        noise in noise_strategy(),
        step in prop::collection::vec(-0.3f64..0.3, 8),
        cdic in any::<bool>(),
    ) {
        let s = perturbed(&data(MOLECULES[which]), &noise);
        let options = DicOptions::default();
        let system = if cdic {
            CoordinateSystem::cdic(&s, &[(0..s.len()).collect()], &options)
        } else {
            CoordinateSystem::dic(&s, &options)
        }
        .map_err(fail)?;
        let mut delta = vec![0.0; system.len()];
        for (i, x) in step.iter().enumerate() {
            let k = (i * 7919) % system.len();
            delta[k] += x;
        }
        let d0 = system.values(&s).map_err(fail)?;
        let result = system.back_transform(&s, &delta).map_err(fail)?;
        let d1 = system.values(&result.structure).map_err(fail)?;
        for j in 0..system.len() {
            prop_assert!((d1[j] - d0[j] - delta[j]).abs() < 1e-9, "coordinate {j}");
        }
        prop_assert!(result.residual < 1e-10);
    }
}

fn ch4_on_silver() -> Structure {
    data("ch4_ag111_2x2x4.extxyz")
}

fn adsorbate(s: &Structure) -> Vec<usize> {
    (0..s.len()).filter(|&i| s.tags[i] == 0).collect()
}

#[test]
fn cdic_of_an_adsorbate_over_a_fixed_slab_is_complete() -> Result<(), DicError> {
    for name in ["ch4_ag111_2x2x4.extxyz", "beta_acid_au111_5x5x6.extxyz"] {
        let s = data(name);
        let molecule = adsorbate(&s);
        let system =
            CoordinateSystem::cdic(&s, std::slice::from_ref(&molecule), &DicOptions::default())?;
        let counts = system.counts();
        let na = molecule.len();
        let free_slab = (0..s.len())
            .filter(|&i| !s.fixed[i] && s.tags[i] != 0)
            .count();
        assert_eq!(
            (
                counts.translations,
                counts.rotations,
                counts.internal,
                counts.cartesian
            ),
            (3, 3, 3 * na - 6, 3 * free_slab),
            "{name}"
        );
        assert_eq!(counts.total(), 3 * s.free_indices().len());
        // B̃ is square on the free atoms and invertible; its inverse maps onto
        // the free atoms only.
        let b = system.wilson_b(&s)?;
        let inverse = generalized_inverse(b.as_ref())?;
        assert!(max_abs_identity_error(&(&b * &inverse)) < 1e-10, "{name}");
        let svd = b.thin_svd().map_err(|_| DicError::Decomposition {
            what: "svd",
            size: 0,
        })?;
        let sv = svd.S().column_vector();
        let smallest = (0..sv.nrows()).map(|i| sv[i]).fold(f64::INFINITY, f64::min);
        assert!(
            smallest > 1e-6,
            "{name}: rank deficient, σ_min = {smallest:e}"
        );
        for (i, fixed) in s.fixed.iter().enumerate() {
            for c in 0..3 {
                let row_norm: f64 = (0..inverse.ncols())
                    .map(|k| inverse[(3 * i + c, k)].abs())
                    .sum();
                if *fixed {
                    assert_eq!(row_norm, 0.0);
                } else {
                    assert!(row_norm > 0.0);
                }
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    /// CDICs with the slab's free atoms Cartesian: complete (rank 3 × free
    /// atoms), fixed atoms exactly still after a finite back-transformed step.
    #[test]
    fn cdic_sets_are_complete_and_fixed_atoms_stay(
        noise in noise_strategy(),
        free_layers in 0usize..3,
        step in prop::collection::vec(-0.2f64..0.2, 40),
    ) {
        let mut s = ch4_on_silver();
        let molecule = adsorbate(&s);
        // Free the top `free_layers` layers (tags 1, 2, … from the top).
        for i in 0..s.len() {
            if s.tags[i] >= 1 && (s.tags[i] as usize) <= free_layers {
                s.fixed[i] = false;
            }
        }
        let s = perturbed(&s, &noise);
        let s = {
            // Perturb only free atoms: fixed ones stay where the file has them.
            let mut out = s.clone();
            let original = ch4_on_silver();
            for i in 0..s.len() {
                if s.fixed[i] {
                    out.positions[i] = original.positions[i];
                }
            }
            out
        };
        let system = CoordinateSystem::cdic(&s, std::slice::from_ref(&molecule), &DicOptions::default()).map_err(fail)?;
        let free = s.free_indices().len();
        prop_assert_eq!(system.len(), 3 * free);
        let b = system.wilson_b(&s).map_err(fail)?;
        let inverse = generalized_inverse(b.as_ref()).map_err(fail)?;
        prop_assert!(max_abs_identity_error(&(&b * &inverse)) < 1e-10);
        let delta: Vec<f64> = (0..system.len()).map(|k| step[k % step.len()]).collect();
        let result = system.back_transform(&s, &delta).map_err(fail)?;
        for i in 0..s.len() {
            if s.fixed[i] {
                prop_assert_eq!(result.structure.positions[i], s.positions[i]);
            }
        }
        let d0 = system.values(&s).map_err(fail)?;
        let d1 = system.values(&result.structure).map_err(fail)?;
        for k in 0..system.len() {
            prop_assert!((d1[k] - d0[k] - delta[k]).abs() < 1e-9);
        }
    }
}

#[test]
fn subsystem_across_the_cell_boundary_is_made_whole() -> Result<(), DicError> {
    let s = ch4_on_silver();
    let molecule = adsorbate(&s);
    let cell = s.cell.ok_or(DicError::EmptySubsystem { subsystem: 0 })?;
    // Move the carbon by one lattice vector a: the stored molecule is now
    // split by the periodic boundary but is the same molecule.
    let mut split = s.clone();
    let carbon = molecule[0];
    for k in 0..3 {
        split.positions[carbon][k] += cell.vectors()[0][k];
    }
    let system = CoordinateSystem::cdic(
        &split,
        std::slice::from_ref(&molecule),
        &DicOptions::default(),
    )?;
    assert_eq!(system.len(), 3 * split.free_indices().len());
    // A yaw step must turn the whole molecule about its true centre of mass:
    // undo the split and compare with the unsplit molecule.
    let yaw = system
        .coordinates()
        .iter()
        .position(|c| matches!(c, Coordinate::Rotation { axis: 0, .. }))
        .ok_or(DicError::EmptySubsystem { subsystem: 0 })?;
    let mut delta = vec![0.0; system.len()];
    delta[yaw] = 0.5;
    let mut moved = system.back_transform(&split, &delta)?.structure;
    for k in 0..3 {
        moved.positions[carbon][k] -= cell.vectors()[0][k];
    }
    let c0 = s.center_of_mass(&molecule);
    let c1 = moved.center_of_mass(&molecule);
    for k in 0..3 {
        assert!(
            (c0[k] - c1[k]).abs() < 1e-8,
            "centre moved: {c0:?} → {c1:?}"
        );
    }
    for &i in &molecule {
        for &j in &molecule {
            let before = atoms::vector::norm(std::array::from_fn(|k| {
                s.positions[j][k] - s.positions[i][k]
            }));
            let after = atoms::vector::norm(std::array::from_fn(|k| {
                moved.positions[j][k] - moved.positions[i][k]
            }));
            assert!((before - after).abs() < 1e-8);
        }
    }
    Ok(())
}

#[test]
fn a_rotation_step_rotates_the_subsystem_rigidly() -> Result<(), DicError> {
    let s = ch4_on_silver();
    let molecule = adsorbate(&s);
    let system =
        CoordinateSystem::cdic(&s, std::slice::from_ref(&molecule), &DicOptions::default())?;
    let yaw = system
        .coordinates()
        .iter()
        .position(|c| matches!(c, Coordinate::Rotation { axis: 0, .. }))
        .ok_or(DicError::EmptySubsystem { subsystem: 0 })?;
    let mut delta = vec![0.0; system.len()];
    delta[yaw] = 0.7;
    let result = system.back_transform(&s, &delta)?.structure;
    // Every interatomic distance of the molecule is unchanged, and the
    // molecule turned by 0.7 rad about z through its centre of mass.
    for &i in &molecule {
        for &j in &molecule {
            let before = s.distance(i, j).unwrap_or(f64::NAN);
            let after = result.distance(i, j).unwrap_or(f64::NAN);
            assert!((before - after).abs() < 1e-9);
        }
    }
    let c0 = s.center_of_mass(&molecule);
    let c1 = result.center_of_mass(&molecule);
    for k in 0..3 {
        assert!((c0[k] - c1[k]).abs() < 1e-9);
    }
    let h = molecule[1];
    let before = [s.positions[h][0] - c0[0], s.positions[h][1] - c0[1]];
    let after = [
        result.positions[h][0] - c1[0],
        result.positions[h][1] - c1[1],
    ];
    let turned = after[1].atan2(after[0]) - before[1].atan2(before[0]);
    let turned = (turned + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
        - std::f64::consts::PI;
    assert!((turned - 0.7).abs() < 1e-7, "{turned}");
    Ok(())
}

#[test]
fn the_eigenvalue_threshold_is_relative_and_applied() -> Result<(), DicError> {
    let s = data("retinoic_acid.extxyz");
    // The count is the same over eight decades of threshold: the gap between
    // internal motions (≥ 6e-5 λ_max here) and the projected rigid and
    // redundant space (≤ 1e-16 λ_max) is wide.
    for threshold in [1e-14, 1e-12, 1e-10, 1e-8, 1e-6] {
        let options = DicOptions {
            eigenvalue_threshold: threshold,
            ..DicOptions::default()
        };
        assert_eq!(CoordinateSystem::dic(&s, &options)?.len(), 3 * s.len() - 6);
    }
    let options = DicOptions {
        eigenvalue_threshold: 0.2,
        ..DicOptions::default()
    };
    let system = CoordinateSystem::dic(&s, &options)?;
    let basis = system.blocks()[0]
        .dic()
        .ok_or(DicError::EmptySubsystem { subsystem: 0 })?;
    let largest = basis.eigenvalues()[0];
    assert!(basis.len() < 3 * s.len() - 6);
    assert!(basis.eigenvalues().iter().all(|&l| l > 0.2 * largest));
    assert!((basis.threshold() - 0.2 * largest).abs() < 1e-12 * largest);
    Ok(())
}

#[test]
fn non_convergence_is_reported_not_hidden() -> Result<(), DicError> {
    let s = data("retinoic_acid.extxyz");
    let options = DicOptions {
        back_transform: curvhop_dic::BackTransformOptions {
            max_iterations: 2,
            ..Default::default()
        },
        ..DicOptions::default()
    };
    let system = CoordinateSystem::dic(&s, &options)?;
    let delta: Vec<f64> = (0..system.len())
        .map(|k| 0.5 * ((k as f64) * 0.7).cos())
        .collect();
    match system.back_transform(&s, &delta) {
        Err(DicError::NoConvergence {
            iterations,
            residual,
        }) => {
            // Two per Newton solve; the continuation stops after 8 × 2 in all.
            assert!(
                (2..=18).contains(&iterations) && residual > 1e-10,
                "{iterations} {residual}"
            );
        }
        other => panic!("expected NoConvergence, got {other:?}"),
    }
    Ok(())
}

/// Two waters and an argon atom: one subsystem per molecule, a single-atom
/// subsystem, and both waters as one (disconnected, joined internally).
#[test]
fn several_single_atom_and_disconnected_subsystems_are_complete() -> Result<(), DicError> {
    let s = Structure::new(
        vec![8, 1, 1, 8, 1, 1, 18],
        vec![
            [0.0, 0.0, 0.0],
            [0.96, 0.0, 0.0],
            [-0.24, 0.93, 0.0],
            [2.9, 0.1, 0.3],
            [3.5, 0.8, 0.4],
            [3.3, -0.7, 0.1],
            [0.5, 0.4, 3.6],
        ],
    );
    let options = DicOptions::default();
    for (subsystems, rotations) in [
        (vec![vec![0, 1, 2], vec![3, 4, 5], vec![6]], 6),
        (vec![vec![0, 1, 2, 3, 4, 5], vec![6]], 3),
        (vec![vec![0, 1, 2, 3, 4, 5]], 3),
    ] {
        let system = CoordinateSystem::cdic(&s, &subsystems, &options)?;
        let counts = system.counts();
        assert_eq!(counts.total(), 21, "{subsystems:?}");
        assert_eq!(counts.translations, 3 * subsystems.len());
        assert_eq!(counts.rotations, rotations);
        let b = system.wilson_b(&s)?;
        let inverse = generalized_inverse(b.as_ref())?;
        assert!(max_abs_identity_error(&(&b * &inverse)) < 1e-10);
        let delta: Vec<f64> = (0..system.len())
            .map(|k| 0.05 * ((k as f64) * 2.1).cos())
            .collect();
        let moved = system.back_transform(&s, &delta)?.structure;
        let d0 = system.values(&s)?;
        let d1 = system.values(&moved)?;
        for k in 0..system.len() {
            assert!((d1[k] - d0[k] - delta[k]).abs() < 1e-9);
        }
    }
    Ok(())
}

#[test]
fn a_linearization_is_reused_exactly() -> Result<(), DicError> {
    let s = data("beta_acid_au111_5x5x6.extxyz");
    let molecule = adsorbate(&s);
    let system =
        CoordinateSystem::cdic(&s, std::slice::from_ref(&molecule), &DicOptions::default())?;
    let delta: Vec<f64> = (0..system.len())
        .map(|k| 0.05 * ((k as f64) * 0.9).sin())
        .collect();
    let linearization = system.linearize(&s)?;
    assert_eq!(
        system.linear_step(&linearization, &delta)?,
        system.cartesian_step(&s, &delta)?
    );
    let reused = system.back_transform_linearized(&s, &delta, &linearization)?;
    let fresh = system.back_transform(&s, &delta)?;
    assert_eq!(reused, fresh);
    // A linearization of another geometry is refused.
    let mut other = s.clone();
    other.positions[molecule[0]][0] += 0.1;
    assert!(
        system
            .back_transform_linearized(&other, &delta, &linearization)
            .is_err()
    );
    Ok(())
}

#[test]
fn bad_input_is_an_error_value() {
    let s = data("methane.extxyz");
    let options = DicOptions::default();
    assert!(matches!(
        CoordinateSystem::cdic(&s, &[vec![0, 1], vec![1, 2]], &options),
        Err(DicError::OverlappingSubsystems { atom: 1, .. })
    ));
    assert!(matches!(
        CoordinateSystem::cdic(&s, &[vec![9]], &options),
        Err(DicError::AtomIndex { index: 9, .. })
    ));
    let system = CoordinateSystem::dic(&s, &options);
    assert!(matches!(
        system.map(|sys| sys.back_transform(&s, &[0.0; 2])),
        Ok(Err(DicError::Length { .. }))
    ));
    let bad = DicOptions {
        eigenvalue_threshold: 0.0,
        ..DicOptions::default()
    };
    assert!(CoordinateSystem::dic(&s, &bad).is_err());
}

/// A block beyond `MAX_BLOCK_ATOMS` is refused before anything dense is
/// allocated (10⁵ atoms would need a 3·10⁵ × 3·10⁵ matrix).
#[test]
fn a_block_over_the_atom_limit_is_refused() {
    let n = curvhop_dic::basis::MAX_BLOCK_ATOMS + 1;
    // Argon on a line 4 Å apart: no bonds, so the refusal is for size alone.
    let s = Structure::new(
        vec![18; n],
        (0..n).map(|i| [4.0 * i as f64, 0.0, 0.0]).collect(),
    );
    match CoordinateSystem::dic(&s, &DicOptions::default()) {
        Err(DicError::TooLarge { atoms, limit }) => {
            assert_eq!((atoms, limit), (n, n - 1));
        }
        other => panic!("expected TooLarge, got {:?}", other.map(|s| s.len())),
    }
}
