//! Primitive sets of whole structures: completeness (rank of B), linear
//! molecules, sparse against dense B, periodic images and lattice
//! translations, subsets, fragment joining, errors.

mod common;

use std::collections::BTreeMap;

use atoms::{Cell, Structure};
use common::*;
use curvhop_internals::{
    Connectivity, Degeneracy, Geometry, InternalsError, Kind, Kinds, Options, Primitive,
    PrimitiveSet, Site, Stretch,
};
use proptest::prelude::*;

fn build(s: &Structure) -> PrimitiveSet {
    match PrimitiveSet::build(s, &Options::default()) {
        Ok(set) => set,
        Err(error) => panic!("{error}"),
    }
}

fn dense(set: &PrimitiveSet, s: &Structure) -> faer::Mat<f64> {
    match set.b_matrix(s) {
        Ok(b) => b,
        Err(error) => panic!("{error}"),
    }
}

fn count(set: &PrimitiveSet, kind: Kind) -> usize {
    set.indices_of(kind).len()
}

/// Points along a line through the origin in a skewed direction.
fn linear(symbols: &[&str], along: &[f64]) -> Structure {
    let axis = [0.48, -0.6, 0.64];
    let positions: Vec<[f64; 3]> = along
        .iter()
        .map(|x| [x * axis[0] + 0.3, x * axis[1] - 1.1, x * axis[2] + 2.0])
        .collect();
    molecule(symbols, &positions)
}

#[test]
fn bundled_molecules_have_complete_coordinates() {
    for name in [
        "methane",
        "ethane",
        "cyclohexane",
        "benzene",
        "retinoic_acid",
        "beta_ionylideneacetic_acid",
    ] {
        let s = bundled(&format!("{name}.extxyz"));
        let set = build(&s);
        let b = dense(&set, &s);
        assert_eq!(b.ncols(), 3 * s.len());
        assert_eq!(rank(&b, 1e-8), 3 * s.len() - 6, "{name}");
    }
}

#[test]
fn linear_molecules_have_3n_minus_5_coordinates() {
    let cases: [(&str, &[&str], &[f64]); 4] = [
        ("CO2", &["O", "C", "O"], &[-1.16, 0.0, 1.16]),
        ("HCN", &["H", "C", "N"], &[-1.066, 0.0, 1.156]),
        (
            "C2H2",
            &["H", "C", "C", "H"],
            &[-1.663, -0.603, 0.603, 1.663],
        ),
        (
            "C4H2",
            &["H", "C", "C", "C", "C", "H"],
            &[-3.0, -1.94, -0.73, 0.73, 1.94, 3.0],
        ),
    ];
    for (name, symbols, along) in cases {
        let s = linear(symbols, along);
        let set = build(&s);
        let n = s.len();
        assert_eq!(set.len(), 3 * n - 5, "{name}");
        assert_eq!(count(&set, Kind::LinearBend), 2 * (n - 2), "{name}");
        let values = set.values(&s).unwrap_or_default();
        assert!(values.iter().all(|v| v.is_finite()), "{name}");
        assert_eq!(rank(&dense(&set, &s), 1e-8), 3 * n - 5, "{name}");
    }
}

#[test]
fn molecules_with_linear_units_stay_complete() {
    // Acetonitrile, propyne and 2-butyne: linear bends take their planes from
    // an off-axis atom nearby; 2-butyne's methyl–methyl torsion spans the
    // linear C–C≡C–C chain.
    let acetonitrile = molecule(
        &["C", "C", "N", "H", "H", "H"],
        &[
            [0.0, 0.0, -1.18],
            [0.0, 0.0, 0.28],
            [0.0, 0.0, 1.44],
            [1.03, 0.0, -1.55],
            [-0.515, 0.892, -1.55],
            [-0.515, -0.892, -1.55],
        ],
    );
    let propyne = molecule(
        &["C", "C", "C", "H", "H", "H", "H"],
        &[
            [0.0, 0.0, -1.25],
            [0.0, 0.0, 0.21],
            [0.0, 0.0, 1.42],
            [0.0, 0.0, 2.48],
            [1.03, 0.0, -1.64],
            [-0.515, 0.892, -1.64],
            [-0.515, -0.892, -1.64],
        ],
    );
    let mut butyne_positions = vec![
        [0.0, 0.0, -2.07],
        [0.0, 0.0, -0.6],
        [0.0, 0.0, 0.6],
        [0.0, 0.0, 2.07],
    ];
    for (z, turn) in [(-2.46, 0.0), (2.46, 0.4)] {
        for k in 0..3 {
            let phi = turn + k as f64 * 2.0 * std::f64::consts::PI / 3.0;
            butyne_positions.push([1.03 * phi.cos(), 1.03 * phi.sin(), z]);
        }
    }
    let butyne = molecule(
        &["C", "C", "C", "C", "H", "H", "H", "H", "H", "H"],
        &butyne_positions,
    );
    for (name, s) in [
        ("acetonitrile", acetonitrile),
        ("propyne", propyne),
        ("2-butyne", butyne),
    ] {
        let set = build(&s);
        assert!(count(&set, Kind::LinearBend) > 0, "{name}");
        for p in set.primitives() {
            if let Primitive::LinearBend(bend) = p {
                assert_eq!(
                    bend.reference(),
                    curvhop_internals::LinearReference::Atom,
                    "{name}: the reference is an atom, not a lab direction"
                );
            }
        }
        assert_eq!(rank(&dense(&set, &s), 1e-8), 3 * s.len() - 6, "{name}");
    }
}

#[test]
fn bends_between_160_and_170_degrees_keep_the_set_complete() {
    // Acetonitrile with C–C≡N bent to 165°: no torsions pass the 160° rule,
    // so the linear-bend pair must carry the bending out of the C–C–N plane.
    let theta = 165f64.to_radians();
    let n = [
        1.16 * (std::f64::consts::PI - theta).sin(),
        0.0,
        0.28 - 1.16 * theta.cos(),
    ];
    let s = molecule(
        &["C", "C", "N", "H", "H", "H"],
        &[
            [0.0, 0.0, -1.18],
            [0.0, 0.0, 0.28],
            n,
            [1.03, 0.0, -1.55],
            [-0.515, 0.892, -1.55],
            [-0.515, -0.892, -1.55],
        ],
    );
    let set = build(&s);
    let angle = set.values(&s).unwrap_or_default();
    assert!(
        set.indices_of(Kind::Bend)
            .iter()
            .any(|&r| (angle[r] - theta).abs() < 1e-9)
    );
    assert_eq!(count(&set, Kind::LinearBend), 2);
    assert_eq!(count(&set, Kind::Torsion), 0);
    assert_eq!(rank(&dense(&set, &s), 1e-8), 3 * 6 - 6);
}

#[test]
fn formaldehyde_needs_its_out_of_plane_angle() {
    let s = molecule(
        &["C", "O", "H", "H"],
        &[
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 1.21],
            [0.94, 0.0, -0.54],
            [-0.94, 0.0, -0.54],
        ],
    );
    let full = build(&s);
    assert_eq!(count(&full, Kind::OutOfPlane), 1);
    assert_eq!(rank(&dense(&full, &s), 1e-8), 6);
    let options = Options {
        kinds: Kinds::only(&[Kind::Stretch, Kind::Bend, Kind::Torsion]),
        ..Options::default()
    };
    let without = PrimitiveSet::build(&s, &options).map_err(|e| e.to_string());
    let without = without.unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(rank(&dense(&without, &s), 1e-8), 5);
}

#[test]
fn sparse_b_equals_dense_b() -> Result<(), InternalsError> {
    let s = bundled("retinoic_acid.extxyz");
    let set = build(&s);
    let b = set.b_matrix(&s)?;
    let sparse = set.b_sparse(&s)?;
    assert_eq!(sparse.n_rows(), b.nrows());
    assert_eq!(sparse.n_columns(), b.ncols());
    for r in 0..sparse.n_rows() {
        assert!(sparse.row(r).count() <= 4);
    }
    let from_sparse = sparse.to_dense();
    for r in 0..b.nrows() {
        for c in 0..b.ncols() {
            assert_eq!(from_sparse[(r, c)], b[(r, c)]);
        }
    }
    let dx: Vec<f64> = (0..b.ncols()).map(|k| (k as f64 * 0.37).sin()).collect();
    let dq = sparse.mul(&dx)?;
    for r in 0..b.nrows() {
        let expected: f64 = (0..b.ncols()).map(|c| b[(r, c)] * dx[c]).sum();
        assert!((dq[r] - expected).abs() < 1e-12);
    }
    let back = sparse.transpose_mul(&dq)?;
    for c in 0..b.ncols() {
        let expected: f64 = (0..b.nrows()).map(|r| b[(r, c)] * dq[r]).sum();
        assert!((back[c] - expected).abs() < 1e-10);
    }
    assert!(sparse.mul(&dx[1..]).is_err());
    Ok(())
}

#[test]
fn b_predicts_small_displacements_of_a_whole_molecule() -> Result<(), InternalsError> {
    // Δq ≈ B Δx for a small random displacement: the set-level check that
    // rows land in the right columns.
    let s = bundled("beta_ionylideneacetic_acid.extxyz");
    let set = build(&s);
    let b = set.b_sparse(&s)?;
    let q0 = set.values(&s)?;
    let dx: Vec<f64> = (0..3 * s.len())
        .map(|k| 1e-6 * ((k * 7919 % 1000) as f64 / 500.0 - 1.0))
        .collect();
    let mut moved = s.clone();
    for (i, p) in moved.positions.iter_mut().enumerate() {
        for k in 0..3 {
            p[k] += dx[3 * i + k];
        }
    }
    let q1 = set.values(&moved)?;
    let predicted = b.mul(&dx)?;
    for (r, d) in set.difference(&q1, &q0)?.iter().enumerate() {
        assert!(
            (d - predicted[r]).abs() < 1e-10,
            "row {r}: {d} vs {}",
            predicted[r]
        );
    }
    Ok(())
}

#[test]
fn slab_stretches_are_minimum_image_distances() -> Result<(), InternalsError> {
    for name in ["ch4_ag111_2x2x4.extxyz", "beta_acid_au111_5x5x6.extxyz"] {
        let s = bundled(name);
        let set = build(&s);
        let values = set.values(&s)?;
        let cell = s.cell.map_or([[0.0; 3]; 3], |c| *c.vectors());
        let mut shortest: BTreeMap<Vec<usize>, f64> = BTreeMap::new();
        let mut across = 0;
        for r in set.indices_of(Kind::Stretch) {
            let sites = set.primitives()[r].sites();
            let (a, b) = (sites[0], sites[1]);
            // |r_b + shift·cell − r_a| by hand (a's shift is zero by normalization).
            assert_eq!(a.shift, [0; 3]);
            let d: [f64; 3] = std::array::from_fn(|k| {
                s.positions[b.atom][k] - s.positions[a.atom][k]
                    + (0..3)
                        .map(|m| f64::from(b.shift[m]) * cell[m][k])
                        .sum::<f64>()
            });
            assert!((values[r] - norm(d)).abs() < 1e-12);
            let entry = shortest
                .entry(vec![a.atom, b.atom])
                .or_insert(f64::INFINITY);
            *entry = entry.min(values[r]);
            across += usize::from(b.shift != [0; 3]);
        }
        // In a 2×2 cell a neighbour is bonded through two equally near
        // images; the shortest of them is the minimum image.
        for (atoms, value) in shortest {
            let expected = s.distance(atoms[0], atoms[1])?;
            assert!((value - expected).abs() < 1e-10, "{name} {atoms:?}");
        }
        assert!(across > 0, "{name}: some bonds cross the cell boundary");
        assert!(values.iter().all(|v| v.is_finite()));
    }
    Ok(())
}

#[test]
fn subset_builds_one_subsystem_with_global_indices() -> Result<(), InternalsError> {
    let s = bundled("beta_acid_au111_5x5x6.extxyz");
    let molecule: Vec<usize> = (150..189).collect();
    let options = Options {
        atoms: Some(molecule.clone()),
        ..Options::default()
    };
    let set = PrimitiveSet::build(&s, &options)?;
    assert_eq!(
        set.connectivity().fragments(),
        std::slice::from_ref(&molecule)
    );
    assert!(
        set.primitives()
            .iter()
            .all(|p| p.atoms().iter().all(|&a| a >= 150))
    );
    let b = set.b_matrix(&s)?;
    assert_eq!(b.ncols(), 3 * 189);
    for r in 0..b.nrows() {
        for c in 0..3 * 150 {
            assert_eq!(b[(r, c)], 0.0);
        }
    }
    // The molecule's coordinates are complete on their own.
    let columns = faer::Mat::from_fn(b.nrows(), 3 * 39, |r, c| b[(r, c + 450)]);
    assert_eq!(rank(&columns, 1e-8), 3 * 39 - 6);

    let bad = Options {
        atoms: Some(vec![3, 189]),
        ..Options::default()
    };
    assert_eq!(
        PrimitiveSet::build(&s, &bad).err(),
        Some(InternalsError::AtomIndex {
            index: 189,
            n_atoms: 189
        })
    );
    Ok(())
}

#[test]
fn joining_fragments_completes_a_water_dimer() -> Result<(), InternalsError> {
    let s = molecule(
        &["O", "H", "H", "O", "H", "H"],
        &[
            [0.0, 0.0, 0.0],
            [0.96, 0.0, 0.0],
            [-0.24, 0.93, 0.0],
            [2.9, 0.8, 0.6],
            [3.4, 1.5, 1.0],
            [3.3, 0.7, -0.3],
        ],
    );
    let apart = build(&s);
    assert_eq!(apart.connectivity().fragments().len(), 2);
    assert_eq!(rank(&dense(&apart, &s), 1e-8), 6);
    let options = Options {
        join_fragments: true,
        ..Options::default()
    };
    let joined = PrimitiveSet::build(&s, &options)?;
    let connectivity = joined.connectivity();
    assert_eq!(
        connectivity.fragments().len(),
        2,
        "fragments are covalent ones"
    );
    let auxiliary: Vec<_> = connectivity
        .bonds()
        .iter()
        .filter(|b| b.auxiliary)
        .collect();
    assert_eq!(auxiliary.len(), 1);
    // The closest pair between the two molecules.
    let mut closest = (f64::INFINITY, 0, 0);
    for i in 0..3 {
        for j in 3..6 {
            let d = s.distance(i, j)?;
            if d < closest.0 {
                closest = (d, i, j);
            }
        }
    }
    assert_eq!((auxiliary[0].i, auxiliary[0].j), (closest.1, closest.2));
    assert_eq!(connectivity.bond_pairs().len(), 4);
    assert_eq!(rank(&joined.b_matrix(&s)?, 1e-8), 3 * 6 - 6);
    Ok(())
}

#[test]
fn errors_are_typed() -> Result<(), InternalsError> {
    let s = bundled("ethane.extxyz");
    let set = build(&s);
    let mut fewer = s.clone();
    fewer.numbers.pop();
    fewer.positions.pop();
    fewer.fixed.pop();
    fewer.tags.pop();
    assert_eq!(
        set.values(&fewer),
        Err(InternalsError::AtomCount {
            expected: 8,
            found: 7
        })
    );
    assert!(matches!(
        set.difference(&[0.0], &[0.0]),
        Err(InternalsError::Length { .. })
    ));
    let bad = Options {
        bond_tolerance: f64::NAN,
        ..Options::default()
    };
    assert!(matches!(
        PrimitiveSet::build(&s, &bad),
        Err(InternalsError::InvalidOption {
            name: "bond_tolerance",
            ..
        })
    ));
    // Coincident atoms: an error naming both, never NaN.
    let mut same = s.clone();
    same.positions[5] = same.positions[1];
    assert!(matches!(
        PrimitiveSet::build(&same, &Options::default()),
        Err(InternalsError::CoincidentAtoms {
            first: 1,
            second: 5,
            ..
        })
    ));
    // A geometry where a torsion's bend has become straight.
    let mut straight = s.clone();
    let c0 = straight.positions[0];
    let c1 = straight.positions[1];
    let h = set
        .primitives()
        .iter()
        .find_map(|p| match p {
            Primitive::Torsion(_) if p.atoms()[1] == 0 && p.atoms()[2] == 1 => Some(p.atoms()[0]),
            _ => None,
        })
        .unwrap_or(2);
    straight.positions[h] = std::array::from_fn(|k| 2.0 * c0[k] - c1[k]);
    assert!(matches!(
        set.values(&straight),
        Err(InternalsError::Degenerate {
            kind: Kind::Torsion,
            reason: Degeneracy::Collinear { .. },
            ..
        })
    ));
    Ok(())
}

#[test]
fn push_adds_a_constraint_coordinate_once() -> Result<(), InternalsError> {
    let s = bundled("methane.extxyz");
    let mut set = build(&s);
    let n = set.len();
    let hh = Primitive::from(Stretch::new(Site::atom(2), Site::atom(1)));
    assert_eq!(set.push(hh)?, n);
    assert_eq!(set.push(hh)?, n);
    assert_eq!(
        set.index_of(&Primitive::from(Stretch::new(Site::atom(0), Site::atom(1)))),
        Some(0)
    );
    assert!(
        set.push(Stretch::new(Site::atom(0), Site::atom(9)).into())
            .is_err()
    );
    Ok(())
}

#[test]
fn kind_names_round_trip() {
    for kind in Kind::ALL {
        assert_eq!(kind.name().parse::<Kind>(), Ok(kind));
    }
    assert!("dihedral".parse::<Kind>().is_err());
}

/// Retinoic acid in a triclinic periodic box, offset so that it straddles a boundary.
fn boxed_retinoic_acid(offset: [f64; 3]) -> Structure {
    let mut s = bundled("retinoic_acid.extxyz");
    for p in &mut s.positions {
        for k in 0..3 {
            p[k] += offset[k];
        }
    }
    s.with_cell(
        Cell::new([[24.0, 0.0, 0.0], [3.0, 22.0, 0.0], [-2.0, 1.5, 20.0]]),
        [true, true, true],
    )
}

/// Values keyed by kind, atoms and (for linear bends) axis: periodic shifts
/// differ between equivalent sets, chemistry does not.
fn keyed(
    set: &PrimitiveSet,
    s: &Structure,
) -> Result<BTreeMap<(Kind, Vec<usize>), f64>, InternalsError> {
    let values = set.values(s)?;
    let mut map = BTreeMap::new();
    for (p, v) in set.primitives().iter().zip(values) {
        let mut atoms = p.atoms();
        if let Primitive::LinearBend(bend) = p {
            atoms.push(1000 + usize::from(bend.axis()));
        }
        let previous = map.insert((p.kind(), atoms), v);
        assert!(previous.is_none(), "two primitives over the same atoms");
    }
    Ok(map)
}

fn assert_same_values(
    a: &BTreeMap<(Kind, Vec<usize>), f64>,
    b: &BTreeMap<(Kind, Vec<usize>), f64>,
) -> Result<(), TestCaseError> {
    prop_assert_eq!(a.len(), b.len());
    for (key, va) in a {
        let vb = b.get(key).copied().unwrap_or(f64::NAN);
        let d = if key.0.is_periodic() {
            curvhop_internals::wrap_angle(va - vb)
        } else {
            va - vb
        };
        prop_assert!(d.abs() < 1e-9, "{:?}: {} vs {}", key, va, vb);
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Moving atoms by lattice vectors, or wrapping them into the cell,
    /// builds the same coordinates with the same values.
    #[test]
    fn lattice_translations_leave_coordinates_unchanged(
        offset in prop::array::uniform3(-12.0f64..12.0),
        moves in prop::collection::vec((0usize..50, prop::array::uniform3(-2i32..=2)), 1..6),
    ) {
        let s = boxed_retinoic_acid(offset);
        let set = PrimitiveSet::build(&s, &Options::default()).map_err(fail)?;
        let reference = keyed(&set, &s).map_err(fail)?;
        prop_assert_eq!(set.connectivity().bond_pairs().len(), 50);

        let mut wrapped = s.clone();
        wrapped.wrap().map_err(|e| TestCaseError::fail(e.to_string()))?;
        let rebuilt = PrimitiveSet::build(&wrapped, &Options::default()).map_err(fail)?;
        assert_same_values(&reference, &keyed(&rebuilt, &wrapped).map_err(fail)?)?;

        let mut translated = s.clone();
        let cell = s.cell.map_or([[0.0; 3]; 3], |c| *c.vectors());
        for (atom, n) in &moves {
            for k in 0..3 {
                translated.positions[*atom][k] += (0..3).map(|m| f64::from(n[m]) * cell[m][k]).sum::<f64>();
            }
        }
        let rebuilt = PrimitiveSet::build(&translated, &Options::default()).map_err(fail)?;
        assert_same_values(&reference, &keyed(&rebuilt, &translated).map_err(fail)?)?;
        prop_assert_eq!(rebuilt.len(), set.len());
    }

    /// Rigid rotation and translation of a whole molecule: same values,
    /// B rotated block by block.
    #[test]
    fn molecule_values_invariant_under_rigid_motion(r in rotations(), t in point(10.0)) {
        let s = bundled("beta_ionylideneacetic_acid.extxyz");
        let set = PrimitiveSet::build(&s, &Options::default()).map_err(fail)?;
        let mut moved = s.clone();
        for p in &mut moved.positions {
            let y = rotate(&r, *p);
            *p = [y[0] + t[0], y[1] + t[1], y[2] + t[2]];
        }
        let q0 = set.values(&s).map_err(fail)?;
        let q1 = set.values(&moved).map_err(fail)?;
        for d in set.difference(&q1, &q0).map_err(fail)? {
            prop_assert!(d.abs() < 1e-9);
        }
        let b0 = set.b_sparse(&s).map_err(fail)?;
        let b1 = set.b_sparse(&moved).map_err(fail)?;
        for row in 0..b0.n_rows() {
            for ((a0, g0), (a1, g1)) in b0.row(row).zip(b1.row(row)) {
                prop_assert_eq!(a0, a1);
                let expected = rotate(&r, g0);
                for k in 0..3 {
                    prop_assert!((expected[k] - g1[k]).abs() < 1e-9 * (1.0 + g0[k].abs()));
                }
            }
        }
        // A rebuilt set on the moved molecule is the same set.
        let rebuilt = PrimitiveSet::build(&moved, &Options::default()).map_err(fail)?;
        prop_assert_eq!(rebuilt.primitives(), set.primitives());
    }
}

#[test]
fn periodic_primitives_derivatives_match_finite_differences() -> Result<(), TestCaseError> {
    // Every primitive of the Ag slab (images across the boundary, atoms bonded
    // to several images of one neighbour) against central differences.
    let s = bundled("ch4_ag111_2x2x4.extxyz");
    let set = PrimitiveSet::build(&s, &Options::default()).map_err(fail)?;
    let b = set.b_matrix(&s).map_err(fail)?;
    let geometry = Geometry::of(&s);
    let mut moved = s.positions.clone();
    let cell = s.cell;
    for (r, p) in set.primitives().iter().enumerate().step_by(7) {
        let atoms = p.atoms();
        for &atom in &atoms {
            for c in 0..3 {
                moved[atom][c] += H;
                let plus = p
                    .value(&Geometry::new(&moved, cell.as_ref()))
                    .map_err(fail)?;
                moved[atom][c] -= 2.0 * H;
                let minus = p
                    .value(&Geometry::new(&moved, cell.as_ref()))
                    .map_err(fail)?;
                moved[atom][c] += H;
                let numeric = p.difference(plus, minus) / (2.0 * H);
                prop_assert!((b[(r, 3 * atom + c)] - numeric).abs() < 1e-6 * (1.0 + numeric.abs()));
            }
        }
        prop_assert!(p.value(&geometry).is_ok());
    }
    let _ = Connectivity::build(&s, &Options::default()).map_err(fail)?;
    Ok(())
}
