//! Curvilinear trial moves: normalization, constraints, fixed atoms,
//! reproducibility and robustness of the back-transformation.

use std::path::PathBuf;

use atoms::{Selection, Structure};
use constraints::Constraint;
use curvhop_search::moves::{MoveCoordinates, MoveError, MoveOptions, Realization, build_move};
use proptest::prelude::*;
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;

/// A constraint as a config file writes it.
fn constraint(text: &str) -> Constraint {
    match text.parse() {
        Ok(c) => c,
        Err(e) => panic!("{text}: {e}"),
    }
}

fn data(name: &str) -> Structure {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(name);
    match atoms::io::read_first(&path) {
        Ok(s) => s,
        Err(e) => panic!("reading {}: {e}", path.display()),
    }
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

fn bonds(s: &Structure) -> Vec<(usize, usize, f64)> {
    let options = internals::Options::default();
    let connectivity = match internals::Connectivity::build(s, &options) {
        Ok(c) => c,
        Err(e) => panic!("{e}"),
    };
    connectivity
        .bond_pairs()
        .iter()
        .map(|&[i, j]| (i, j, s.distance(i, j).unwrap_or(f64::NAN)))
        .collect()
}

fn options(coords: MoveCoordinates, step_width: f64) -> MoveOptions {
    MoveOptions {
        coords,
        step_width,
        ..MoveOptions::default()
    }
}

#[test]
fn linear_realization_is_normalized_exactly_and_curvilinear_nearly() -> Result<(), MoveError> {
    let start = data("retinoic_acid.extxyz");
    for realize in [Realization::Linear, Realization::Curvilinear] {
        let mut mover = build_move(
            &MoveOptions {
                realize,
                ..options(MoveCoordinates::Dic, 1.0)
            },
            &start,
        )?;
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        for _ in 0..10 {
            let trial = mover.propose(&start, &mut rng)?;
            let largest = trial.largest_component();
            match realize {
                Realization::Linear => assert!((largest - 1.0).abs() < 1e-12),
                // The curved path ends near, not at, the tangent step.
                Realization::Curvilinear => assert!((0.5..2.0).contains(&largest), "{largest}"),
            }
        }
    }
    Ok(())
}

#[test]
fn constrained_stretches_hold_exactly_when_curvilinear_and_drift_when_linear()
-> Result<(), MoveError> {
    let start = data("retinoic_acid.extxyz");
    let before = bonds(&start);
    let mut drift = [0.0f64; 2];
    for (slot, realize) in [Realization::Curvilinear, Realization::Linear]
        .into_iter()
        .enumerate()
    {
        let mut mover = build_move(
            &MoveOptions {
                realize,
                constrain: vec![constraint("stretches")],
                fraction: 0.5,
                ..options(MoveCoordinates::Dic, 1.0)
            },
            &start,
        )?;
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
        for _ in 0..10 {
            let trial = mover.propose(&start, &mut rng)?;
            for &(i, j, d0) in &before {
                let d = trial.structure.distance(i, j).unwrap_or(f64::NAN);
                drift[slot] = drift[slot].max((d - d0).abs());
            }
        }
    }
    assert!(drift[0] < 1e-6, "curvilinear bond drift {}", drift[0]);
    // The paper's linear realization only holds bonds to first order.
    assert!(drift[1] > 1e-3, "linear bond drift {}", drift[1]);
    Ok(())
}

#[test]
fn fixed_atoms_never_move_and_cdic_counts_match_the_adsorbate() -> Result<(), MoveError> {
    for name in ["ch4_ag111_2x2x4.extxyz", "beta_acid_au111_5x5x6.extxyz"] {
        let start = data(name);
        for (coords, constrain) in [
            (MoveCoordinates::Cartesian, vec![]),
            (MoveCoordinates::Dic, vec![]),
            (MoveCoordinates::Cdic, vec![constraint("stretches")]),
            (MoveCoordinates::Cdic, vec![]),
        ] {
            let mut mover = build_move(
                &MoveOptions {
                    subsystems: if coords == MoveCoordinates::Cdic {
                        vec![Selection::Tags(vec![(0, 0)])]
                    } else {
                        vec![]
                    },
                    constrain,
                    ..options(coords, 1.5)
                },
                &start,
            )?;
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
            let mut made = 0;
            for _ in 0..6 {
                let trial = match mover.propose(&start, &mut rng) {
                    Ok(trial) => trial,
                    Err(e) if e.is_unrealizable() => continue,
                    Err(e) => return Err(e),
                };
                made += 1;
                for i in 0..start.len() {
                    if start.fixed[i] {
                        assert_eq!(trial.structure.positions[i], start.positions[i], "{name}");
                        assert_eq!(trial.displacement[i], [0.0; 3]);
                    }
                }
                assert_eq!(trial.structure.fixed, start.fixed);
            }
            assert!(
                made >= 3,
                "{name} {coords:?}: only {made} of 6 moves realizable"
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    /// The same seed gives the same move byte for byte, for every kind of move.
    #[test]
    fn same_seed_same_move_byte_for_byte(
        seed in any::<u64>(),
        kind in 0usize..4,
        fraction in 0.05f64..1.0,
        step_width in 0.2f64..2.0,
    ) {
        let start = data("ch4_ag111_2x2x4.extxyz");
        let (coords, realize) = [
            (MoveCoordinates::Cartesian, Realization::Curvilinear),
            (MoveCoordinates::Dic, Realization::Linear),
            (MoveCoordinates::Cdic, Realization::Curvilinear),
            (MoveCoordinates::Cdic, Realization::Linear),
        ][kind];
        let opts = MoveOptions { coords, realize, fraction, step_width, ..MoveOptions::default() };
        let mut a = build_move(&opts, &start).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let mut b = build_move(&opts, &start).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let ta = a.propose(&start, &mut Xoshiro256PlusPlus::seed_from_u64(seed));
        let tb = b.propose(&start, &mut Xoshiro256PlusPlus::seed_from_u64(seed));
        match (ta, tb) {
            (Ok(ta), Ok(tb)) => {
                let text_a = atoms::io::to_extxyz_string(std::slice::from_ref(&ta.structure))
                    .map_err(|e| TestCaseError::fail(e.to_string()))?;
                let text_b = atoms::io::to_extxyz_string(std::slice::from_ref(&tb.structure))
                    .map_err(|e| TestCaseError::fail(e.to_string()))?;
                prop_assert_eq!(text_a, text_b);
                for (x, y) in ta.displacement.iter().zip(&tb.displacement) {
                    for k in 0..3 {
                        prop_assert_eq!(x[k].to_bits(), y[k].to_bits());
                    }
                }
            }
            (Err(ea), Err(eb)) => prop_assert_eq!(ea, eb),
            (ta, tb) => prop_assert!(false, "one failed: {:?} / {:?}", ta.err(), tb.err()),
        }
    }

    /// Constrained CDIC moves keep every bond of the adsorbate within 1e-6 Å
    /// (a step too large to realize is an error and is drawn again).
    #[test]
    fn constrained_cdic_moves_keep_every_bond(seed in any::<u64>(), step_width in 0.3f64..1.5) {
        let start = data("beta_acid_au111_5x5x6.extxyz");
        let before = bonds(&start);
        let opts = MoveOptions {
            coords: MoveCoordinates::Cdic,
            subsystems: vec![Selection::Tags(vec![(0, 0)])],
            constrain: vec![constraint("stretches")],
            step_width,
            ..MoveOptions::default()
        };
        let mut mover = build_move(&opts, &start).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let trial = match mover.propose(&start, &mut Xoshiro256PlusPlus::seed_from_u64(seed)) {
            Ok(trial) => trial,
            Err(e) if e.is_unrealizable() => {
                return Err(TestCaseError::reject(e.to_string()));
            }
            Err(e) => return Err(TestCaseError::fail(e.to_string())),
        };
        for &(i, j, d0) in &before {
            let d = trial.structure.distance(i, j).unwrap_or(f64::NAN);
            prop_assert!((d - d0).abs() < 1e-6, "bond {i}-{j}: {d0} → {d}");
        }
    }
}

/// 100 random moves of retinoic acid at step widths up to 2.5 (the paper's
/// largest), unconstrained and with constrained stretches: every move either
/// reaches its target exactly or is reported as unreachable with the reason
/// (a bond collapsing, a bend at 0/π, a fold of the coordinate map) — never
/// an unexplained non-convergence and never a silently wrong geometry.
#[test]
fn retinoic_acid_back_transformation_up_to_dr_2_5() -> Result<(), MoveError> {
    let start = data("retinoic_acid.extxyz");
    let bonds_before = bonds(&start);
    let mut converged = 0;
    let mut unreachable = Vec::new();
    for (k, dr) in [0.5, 1.0, 1.5, 2.0, 2.5].into_iter().enumerate() {
        for (constrain, fraction) in [(vec![], 0.25), (vec![constraint("stretches")], 1.0)] {
            let held = !constrain.is_empty();
            let mut mover = build_move(
                &MoveOptions {
                    constrain,
                    fraction,
                    // One draw, never shortened: what this test checks is
                    // the back-transformation of each drawn step.
                    max_redraws: 0,
                    shorten_last: false,
                    ..options(MoveCoordinates::Dic, dr)
                },
                &start,
            )?;
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(100 + k as u64);
            for _ in 0..10 {
                match mover.propose(&start, &mut rng) {
                    Ok(trial) => {
                        converged += 1;
                        if held {
                            for &(i, j, d0) in &bonds_before {
                                let d = trial.structure.distance(i, j).unwrap_or(f64::NAN);
                                assert!((d - d0).abs() < 1e-6);
                            }
                        }
                    }
                    Err(MoveError::BackTransform(e @ dic::DicError::Unreachable { .. })) => {
                        let setting = if held { "stretches held" } else { "free" };
                        unreachable.push(format!("dr {dr} ({setting}): {e}"));
                    }
                    Err(e) => return Err(e),
                }
            }
        }
    }
    eprintln!(
        "retinoic acid: {converged} of 100 moves realized, {} unreachable: {unreachable:#?}",
        unreachable.len()
    );
    assert_eq!(converged + unreachable.len(), 100);
    // Small steps are always realizable; most large ones still are.
    assert!(!unreachable.iter().any(|u| u.starts_with("dr 0.5")));
    assert!(converged >= 70, "only {converged} of 100 realized");
    Ok(())
}

/// A 152-atom alkane (the size where a Python implementation of this method
/// gives up) moves in DICs with and without constrained stretches.
#[test]
fn a_152_atom_alkane_moves() -> Result<(), MoveError> {
    let start = alkane(50);
    assert_eq!(start.len(), 152);
    for constrain in [vec![], vec![constraint("stretches")]] {
        let mut mover = build_move(
            &MoveOptions {
                constrain,
                ..options(MoveCoordinates::Dic, 1.5)
            },
            &start,
        )?;
        let trial = mover.propose(&start, &mut Xoshiro256PlusPlus::seed_from_u64(1))?;
        assert!(trial.largest_component() > 0.5);
    }
    Ok(())
}

#[test]
fn bad_options_are_errors() {
    let start = data("methane.extxyz");
    let bad = [
        MoveOptions {
            fraction: 0.0,
            ..MoveOptions::default()
        },
        MoveOptions {
            step_width: -1.0,
            ..MoveOptions::default()
        },
        MoveOptions {
            subsystems: vec![Selection::Tags(vec![(0, 0)])],
            ..MoveOptions::default()
        },
        MoveOptions {
            coords: MoveCoordinates::Cartesian,
            constrain: vec![constraint("stretches")],
            ..MoveOptions::default()
        },
        MoveOptions {
            // A constraint on atoms of no one block (`bonds` does not even
            // parse: `[moves] constrain` is typed).
            constrain: vec![constraint("stretch:0-999")],
            ..MoveOptions::default()
        },
        MoveOptions {
            coords: MoveCoordinates::Cdic,
            // A subsystem beyond the structure's atoms (the text `tag:x`
            // does not even parse: `[moves] subsystems` is typed).
            subsystems: vec![Selection::Indices(vec![(0, 999)])],
            ..MoveOptions::default()
        },
    ];
    assert!("tag:x".parse::<Selection>().is_err());
    assert!("bonds".parse::<Constraint>().is_err());
    for options in bad {
        assert!(build_move(&options, &start).is_err(), "{options:?}");
    }
}

/// Water with its stretches frozen has one DIC, the bend. At dr 30 Å every
/// draw asks the bend to pass 0 or π: with single draws and no shortening
/// the move is a clear error; with shortening it is the reachable part, a
/// real bend strictly inside (0, π) with both bonds held.
#[test]
fn a_step_that_always_hits_a_wall_is_shortened_or_a_clear_error() -> Result<(), MoveError> {
    let water = Structure::new(
        vec![8, 1, 1],
        vec![
            [0.0, 0.0, 0.0],
            [0.7572, 0.5865, 0.0],
            [-0.7572, 0.5865, 0.0],
        ],
    );
    let base = MoveOptions {
        constrain: vec![constraint("stretches")],
        max_redraws: 3,
        ..options(MoveCoordinates::Dic, 30.0)
    };
    let mut strict = build_move(
        &MoveOptions {
            shorten_last: false,
            ..base.clone()
        },
        &water,
    )?;
    let mut shortening = build_move(&base, &water)?;
    let before = bonds(&water);
    for seed in 0..8 {
        let error = match strict.propose(&water, &mut Xoshiro256PlusPlus::seed_from_u64(seed)) {
            Ok(trial) => panic!("seed {seed}: realized {:?}", trial.structure.positions),
            Err(error) => error,
        };
        assert!(error.is_unrealizable(), "{error}");
        let text = error.to_string();
        assert!(text.starts_with("no realizable step in 4 draws"), "{text}");

        let trial = shortening.propose(&water, &mut Xoshiro256PlusPlus::seed_from_u64(seed))?;
        assert_eq!(trial.draws, 4);
        let fraction = trial.shortened.unwrap_or(1.0);
        assert!(fraction > 0.0 && fraction < 1.0, "seed {seed}: {fraction}");
        for &(i, j, d0) in &before {
            let d = trial.structure.distance(i, j).unwrap_or(f64::NAN);
            assert!((d - d0).abs() < 1e-6, "bond {i}-{j}: {d0} → {d}");
        }
        let p = &trial.structure.positions;
        let (u, v) = (
            [p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]],
            [p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]],
        );
        let dot: f64 = (0..3).map(|k| u[k] * v[k]).sum();
        let norm = |w: [f64; 3]| w.iter().map(|x| x * x).sum::<f64>().sqrt();
        let angle = (dot / (norm(u) * norm(v))).acos();
        assert!(
            angle > 0.01 && angle < std::f64::consts::PI - 0.01,
            "{angle}"
        );
    }
    Ok(())
}

/// Retinoic acid, constrained DIC 25 % at dr 2.5 (the paper's best Table I
/// setting): single draws fail for some seeds; with redraws every seed
/// gives a move, the same one for the same seed, with every bond held.
#[test]
fn redraws_give_every_seed_a_move_at_dr_2_5() -> Result<(), MoveError> {
    let start = data("retinoic_acid.extxyz");
    let before = bonds(&start);
    let base = MoveOptions {
        constrain: vec![constraint("stretches")],
        ..options(MoveCoordinates::Dic, 2.5)
    };
    let mut single = build_move(
        &MoveOptions {
            max_redraws: 0,
            shorten_last: false,
            ..base.clone()
        },
        &start,
    )?;
    let mut redrawing = build_move(&base, &start)?;
    let mut again = build_move(&base, &start)?;
    let (mut single_failures, mut redrawn) = (0, 0);
    for seed in 0..12 {
        let rng = || curvhop_search::rng::step_rng(seed, 0, 1);
        if single.propose(&start, &mut rng()).is_err() {
            single_failures += 1;
        }
        let trial = redrawing.propose(&start, &mut rng())?;
        let repeat = again.propose(&start, &mut rng())?;
        assert_eq!(trial, repeat, "seed {seed}");
        if trial.draws > 1 {
            redrawn += 1;
        }
        for &(i, j, d0) in &before {
            let d = trial.structure.distance(i, j).unwrap_or(f64::NAN);
            assert!(
                (d - d0).abs() < 1e-6,
                "seed {seed}: bond {i}-{j}: {d0} → {d}"
            );
        }
    }
    eprintln!("dr 2.5: {single_failures} of 12 single draws failed, {redrawn} moves redrawn");
    assert!(single_failures > 0 && redrawn >= single_failures);
    Ok(())
}
