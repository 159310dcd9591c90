//! Constraints: counts, first-order invariance, exact holding after finite
//! steps (back-transformation and SHAKE), and errors.

use std::path::PathBuf;

use atoms::{Selection, Structure};
use curvhop_constraints::{ConstrainedSystem, Constraint, ConstraintError, CoordinateKind};
use dic::{Coordinate, DicOptions};
use internals::{Connectivity, Geometry, Kind};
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

fn n_bonds(s: &Structure) -> usize {
    match Connectivity::build(s, &internals::Options::default()) {
        Ok(c) => c.bond_pairs().len(),
        Err(e) => panic!("{e}"),
    }
}

fn build(
    s: &Structure,
    kind: CoordinateKind,
    subsystems: &[&str],
    constrain: &[&str],
) -> Result<ConstrainedSystem, ConstraintError> {
    let subsystems: Vec<Selection> = subsystems
        .iter()
        .map(|x| x.parse().map_err(ConstraintError::Selection))
        .collect::<Result<_, _>>()?;
    let constrain: Vec<Constraint> = constrain
        .iter()
        .map(|x| x.parse())
        .collect::<Result<_, _>>()?;
    ConstrainedSystem::build(s, kind, &subsystems, &constrain, &DicOptions::default())
}

fn fail(e: ConstraintError) -> TestCaseError {
    TestCaseError::fail(e.to_string())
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

/// Values of every constrained primitive of `system` in `s`.
fn constrained_values(system: &ConstrainedSystem, s: &Structure) -> Vec<f64> {
    let geometry = Geometry::of(s);
    system
        .constrained_primitives()
        .iter()
        .map(|&(block, row)| {
            let basis = system.system().blocks()[block].dic();
            match basis.map(|b| b.primitives().primitives()[row].value(&geometry)) {
                Some(Ok(v)) => v,
                _ => f64::NAN,
            }
        })
        .collect()
}

#[test]
fn constraining_stretches_removes_exactly_one_dic_per_bond() -> Result<(), ConstraintError> {
    for name in MOLECULES {
        let s = data(name);
        let free = build(&s, CoordinateKind::Dic, &[], &[])?;
        let held = build(&s, CoordinateKind::Dic, &[], &["stretches"])?;
        let bonds = n_bonds(&s);
        assert_eq!(free.summary().dic_count, 3 * s.len() - 6, "{name}");
        assert_eq!(held.summary().dic_count, 3 * s.len() - 6 - bonds, "{name}");
        assert_eq!(held.summary().constrained, bonds, "{name}");
        assert_eq!(held.summary().unconstrained_dic_count, 3 * s.len() - 6);
        assert_eq!(held.constrained_primitives().len(), bonds);
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    /// No remaining coordinate moves a constrained primitive to first order,
    /// and a finite back-transformed step keeps them exactly.
    #[test]
    fn constrained_primitives_hold_to_first_order_and_after_finite_steps(
        which in 0..MOLECULES.len(),
        noise in prop::collection::vec(prop::array::uniform3(-0.05f64..0.05), 5),
        what in 0usize..3,
        step in prop::collection::vec(-0.3f64..0.3, 6),
    ) {
        let s = perturbed(&data(MOLECULES[which]), &noise);
        let constrain = [["stretches"].as_slice(), &["stretches", "bends"], &["torsions"]][what];
        let system = build(&s, CoordinateKind::Dic, &[], constrain).map_err(fail)?;
        let coordinates = system.system();
        let before = constrained_values(&system, &s);
        let h = 1e-6;
        for k in 0..coordinates.len() {
            let mut delta = vec![0.0; coordinates.len()];
            delta[k] = h;
            let dx = coordinates.cartesian_step(&s, &delta).map_err(|e| fail(e.into()))?;
            let mut moved = s.clone();
            for (p, d) in moved.positions.iter_mut().zip(&dx) {
                for c in 0..3 {
                    p[c] += d[c];
                }
            }
            let after = constrained_values(&system, &moved);
            for (a, b) in before.iter().zip(&after) {
                prop_assert!((a - b).abs() < 1e-10, "coordinate {k} moves a constraint by {}", b - a);
            }
        }
        if coordinates.is_empty() {
            return Ok(());
        }
        let mut delta = vec![0.0; coordinates.len()];
        for (i, x) in step.iter().enumerate() {
            delta[(i * 31) % coordinates.len()] += x;
        }
        let result = coordinates.back_transform(&s, &delta).map_err(|e| fail(e.into()))?;
        let after = constrained_values(&system, &result.structure);
        for (a, b) in before.iter().zip(&after) {
            prop_assert!((a - b).abs() < 1e-9);
        }
        let d0 = coordinates.values(&s).map_err(|e| fail(e.into()))?;
        let d1 = coordinates.values(&result.structure).map_err(|e| fail(e.into()))?;
        for k in 0..coordinates.len() {
            prop_assert!((d1[k] - d0[k] - delta[k]).abs() < 1e-9);
        }
    }
}

#[test]
fn shake_restores_what_a_linear_step_breaks() -> Result<(), ConstraintError> {
    let s = data("retinoic_acid.extxyz");
    let system = build(&s, CoordinateKind::Dic, &[], &["stretches"])?;
    let coordinates = system.system();
    let delta: Vec<f64> = (0..coordinates.len())
        .map(|k| 0.4 * ((k as f64) * 1.7).sin())
        .collect();
    let dx = coordinates.cartesian_step(&s, &delta)?;
    let mut moved = s.clone();
    for (p, d) in moved.positions.iter_mut().zip(&dx) {
        for c in 0..3 {
            p[c] += d[c];
        }
    }
    let broken = system.violation(&s, &moved)?;
    assert!(
        broken > 1e-3,
        "the linear step should stretch bonds, got {broken:e}"
    );
    let iterations = system.shake(&s, &mut moved)?;
    assert!(iterations > 0);
    assert!(system.violation(&s, &moved)? < 1e-10);
    Ok(())
}

#[test]
fn single_primitive_constraints_bonded_or_not() -> Result<(), ConstraintError> {
    let s = data("ethane.extxyz");
    let base = build(&s, CoordinateKind::Dic, &[], &[])?
        .summary()
        .dic_count;
    // C–C is a bond; H…H across the molecule is not and gets added.
    for text in [
        "stretch:0-1",
        "stretch:2-5",
        "bend:2-0-3",
        "torsion:2-0-1-5",
    ] {
        let system = build(&s, CoordinateKind::Dic, &[], &[text])?;
        assert_eq!(system.summary().dic_count, base - 1, "{text}");
        let coordinates = system.system();
        let delta: Vec<f64> = (0..coordinates.len())
            .map(|k| 0.2 * ((k as f64) + 0.5).cos())
            .collect();
        let moved = coordinates.back_transform(&s, &delta)?.structure;
        assert!(system.violation(&s, &moved)? < 1e-9, "{text}");
    }
    Ok(())
}

#[test]
fn rigid_and_cartesian_constraints_on_an_adsorbate() -> Result<(), ConstraintError> {
    let s = data("ch4_ag111_2x2x4.extxyz");
    let free = s.free_indices().len();
    let molecule: Vec<usize> = (0..s.len()).filter(|&i| s.tags[i] == 0).collect();
    let plain = build(&s, CoordinateKind::Cdic, &["tag:0"], &[])?;
    let summary = plain.summary();
    assert_eq!(
        (summary.translations, summary.rotations, summary.internal),
        (3, 3, 3 * molecule.len() - 6)
    );
    assert_eq!(summary.count, 3 * free);
    let rigid = build(
        &s,
        CoordinateKind::Cdic,
        &["tag:0"],
        &["rotations", "translations"],
    )?;
    assert_eq!(rigid.summary().constrained, 6);
    assert_eq!(rigid.available().len(), 3 * free - 6);
    for &i in &rigid.available() {
        assert!(!matches!(
            rigid.system().coordinates()[i],
            Coordinate::Translation { .. } | Coordinate::Rotation { .. }
        ));
    }
    // Excluding the free silver atoms leaves the molecule alone.
    let excluded = build(&s, CoordinateKind::Cdic, &["tag:0"], &["atoms:element:Ag"])?;
    assert_eq!(excluded.summary().count, 3 * molecule.len());
    assert_eq!(excluded.summary().constrained, 3 * (free - molecule.len()));
    assert_eq!(excluded.summary().cartesian, 0);
    // All stretches of CH4: 4 bonds, 5 independent bends remain with T and R.
    let stiff = build(&s, CoordinateKind::Cdic, &["tag:0"], &["stretches"])?;
    assert_eq!(stiff.summary().internal, 3 * molecule.len() - 6 - 4);
    Ok(())
}

#[test]
fn redundant_constraints_count_once() -> Result<(), ConstraintError> {
    // CH4 has six bends but only five independent angular coordinates.
    let s = data("methane.extxyz");
    let system = build(&s, CoordinateKind::Dic, &[], &["bends"])?;
    assert_eq!(system.constrained_primitives().len(), 6);
    assert_eq!(system.summary().constrained, 5);
    assert_eq!(system.summary().dic_count, 4);
    let coordinates = system.system();
    let moved = coordinates
        .back_transform(&s, &[0.1, -0.05, 0.02, 0.07])?
        .structure;
    let mut moved = moved;
    system.shake(&s, &mut moved)?;
    assert!(system.violation(&s, &moved)? < 1e-9);
    assert_eq!(
        system.system().blocks()[0].dic().map(|d| d.held().len()),
        Some(5)
    );
    assert!(
        system.system().blocks()[0]
            .dic()
            .is_some_and(|d| d.count_of(Kind::Bend) == 6)
    );
    Ok(())
}

#[test]
fn errors_name_what_is_wrong() {
    let s = data("ch4_ag111_2x2x4.extxyz");
    let carbon = (0..s.len()).find(|&i| s.numbers[i] == 6).unwrap_or(0);
    let fixed = (0..s.len()).find(|&i| s.fixed[i]).unwrap_or(0);
    let cases: Vec<(CoordinateKind, Vec<&str>, String, &str)> = vec![
        (
            CoordinateKind::Dic,
            vec![],
            "rotations".into(),
            "needs subsystems",
        ),
        (
            CoordinateKind::Cdic,
            vec!["tag:0"],
            format!("stretch:{carbon}-{fixed}"),
            "not all free atoms",
        ),
        (
            CoordinateKind::Cdic,
            vec!["tag:0"],
            "bonds".into(),
            "invalid constraint `bonds`",
        ),
        (
            CoordinateKind::Cdic,
            vec!["tag:zero"],
            "stretches".into(),
            "tag `zero`",
        ),
        (
            CoordinateKind::Dic,
            vec!["tag:0"],
            "stretches".into(),
            "need CDICs",
        ),
    ];
    for (kind, subsystems, constraint, message) in cases {
        match build(&s, kind, &subsystems, &[constraint.as_str()]) {
            Ok(_) => panic!("{constraint} with {subsystems:?} was accepted"),
            Err(e) => assert!(e.to_string().contains(message), "{constraint}: {e}"),
        }
    }
}
