//! The valence force field: topology against the shared molecules' bond
//! lists, exact forces (central finite differences, with and without
//! periodicity, inside the bond-breaking window), invariances, the
//! reference as a near-minimum, UFF's torsion barrier and breakable bonds.

mod common;

use atoms::{Cell, Structure};
use curvhop_potentials::valence::topology::Hybridization;
use curvhop_potentials::{Potential, Valence, ValenceOptions};
use proptest::prelude::*;

use common::{data_path, force_error, moved, rotation, steepest_descent};

const MOLECULES: [&str; 6] = [
    "methane",
    "ethane",
    "benzene",
    "cyclohexane",
    "retinoic_acid",
    "beta_ionylideneacetic_acid",
];

fn read(name: &str) -> Structure {
    match atoms::io::read_first(&data_path(&format!("{name}.extxyz"))) {
        Ok(s) => s,
        Err(error) => panic!("{name}: {error}"),
    }
}

fn model(s: &Structure) -> Valence {
    match Valence::new(s) {
        Ok(m) => m,
        Err(error) => panic!("valence model: {error}"),
    }
}

fn energy(m: &Valence, s: &Structure) -> f64 {
    match m.energy(s) {
        Ok(e) => e,
        Err(error) => panic!("energy: {error}"),
    }
}

/// Bonds listed for `name` in tests/data/molecules.json (from the SMILES).
fn expected_bonds(name: &str) -> Vec<(usize, usize)> {
    let text = match std::fs::read_to_string(data_path("molecules.json")) {
        Ok(t) => t,
        Err(error) => panic!("molecules.json: {error}"),
    };
    // A tiny reader for {"name": {"bonds": [[i, j], ...]}}: find the
    // molecule's key, then its bonds array.
    let start = match text.find(&format!("\"{name}\"")) {
        Some(s) => s,
        None => panic!("{name} not in molecules.json"),
    };
    let rest = &text[start..];
    let bonds_at = match rest.find("\"bonds\"") {
        Some(b) => b,
        None => panic!("no bonds for {name}"),
    };
    let rest = &rest[bonds_at..];
    let open = rest.find('[').unwrap_or(0);
    let mut depth = 0;
    let mut end = open;
    for (k, ch) in rest[open..].char_indices() {
        match ch {
            '[' => depth += 1,
            ']' => {
                depth -= 1;
                if depth == 0 {
                    end = open + k;
                    break;
                }
            }
            _ => {}
        }
    }
    let numbers: Vec<usize> = rest[open..end]
        .split(|c: char| !c.is_ascii_digit())
        .filter(|t| !t.is_empty())
        .filter_map(|t| t.parse().ok())
        .collect();
    let mut bonds: Vec<(usize, usize)> = numbers
        .chunks(2)
        .map(|p| (p[0].min(p[1]), p[0].max(p[1])))
        .collect();
    bonds.sort();
    bonds
}

#[test]
fn topology_matches_the_bond_lists_of_the_shared_molecules() {
    for name in MOLECULES {
        let s = read(name);
        let m = model(&s);
        let mut found = m.topology().bonded_pairs();
        found.sort();
        assert_eq!(found, expected_bonds(name), "{name}");
    }
}

#[test]
fn methane_and_benzene_have_the_expected_terms() {
    let methane = model(&read("methane"));
    let t = methane.topology();
    assert_eq!((t.bonds.len(), t.bends.len()), (4, 6));
    assert_eq!((t.torsions.len(), t.inversions.len()), (0, 0));
    assert_eq!(t.types[0].label, "C_3");
    assert_eq!(t.hybridization[0], Hybridization::Sp3);

    let benzene = model(&read("benzene"));
    let t = benzene.topology();
    assert_eq!((t.bonds.len(), t.bends.len()), (12, 18));
    // Six ring bonds with (3 − 1)² torsions each; C–H bonds have a terminal end.
    assert_eq!(t.torsions.len(), 24);
    assert_eq!(t.inversions.len(), 18);
    for bond in &t.bonds {
        let (zi, zj) = (t.numbers[bond.i], t.numbers[bond.j]);
        if zi == 6 && zj == 6 {
            assert!(
                (1.3..1.7).contains(&bond.order),
                "aromatic order {}",
                bond.order
            );
        }
    }
}

#[test]
fn retinoic_acid_gets_chemical_types() {
    let s = read("retinoic_acid");
    let t = model(&s).topology().clone();
    let count = |label: &str| t.types.iter().filter(|x| x.label == label).count();
    // C20H28O2: the ring's CH2 and the methyls are sp3, the polyene chain sp2.
    assert_eq!(count("C_3") + count("C_2"), 20);
    assert_eq!(count("C_3"), 9);
    assert_eq!(count("O_2"), 1);
    assert_eq!(count("O_3"), 1);
    // The acid's OH oxygen is conjugated: sp2 in the torsion rules.
    let hydroxyl = (0..s.len())
        .find(|&a| t.types[a].label == "O_3")
        .unwrap_or(0);
    assert_eq!(t.hybridization[hydroxyl], Hybridization::Sp2);
    // Double bonds in the chain have orders near 2, single ones near 1.
    let orders: Vec<f64> = t
        .bonds
        .iter()
        .filter(|b| t.numbers[b.i] == 6 && t.numbers[b.j] == 6)
        .map(|b| b.order)
        .collect();
    assert!(orders.iter().any(|&n| n > 1.7));
    assert!(orders.iter().all(|&n| n > 0.7 && n < 2.3));
}

#[test]
fn the_reference_has_no_stretch_bend_or_inversion_energy() {
    for name in MOLECULES {
        let s = read(name);
        let m = model(&s);
        let mut forces = vec![[0.0; 3]; s.len()];
        let terms = match m.energy_terms(&s, &mut forces) {
            Ok(t) => t,
            Err(error) => panic!("{name}: {error}"),
        };
        assert!(terms.stretch.abs() < 1e-12, "{name}: {terms:?}");
        assert!(terms.bend.abs() < 1e-12, "{name}: {terms:?}");
        assert!(terms.inversion.abs() < 1e-12, "{name}: {terms:?}");
    }
}

/// Root-mean-square displacement between two conformations of the same atoms (Å), no alignment.
fn rmsd(a: &Structure, b: &Structure) -> f64 {
    let sum: f64 = a
        .positions
        .iter()
        .zip(&b.positions)
        .map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>())
        .sum();
    (sum / a.len() as f64).sqrt()
}

/// The angle i-j-k in `s` (rad).
fn angle(s: &Structure, [i, j, k]: [usize; 3]) -> f64 {
    let u: [f64; 3] = std::array::from_fn(|x| s.positions[i][x] - s.positions[j][x]);
    let v: [f64; 3] = std::array::from_fn(|x| s.positions[k][x] - s.positions[j][x]);
    let dot = u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    let norms =
        (u.iter().map(|x| x * x).sum::<f64>() * v.iter().map(|x| x * x).sum::<f64>()).sqrt();
    (dot / norms).clamp(-1.0, 1.0).acos()
}

#[test]
fn the_reference_is_near_the_model_minimum() {
    // Bonds and angles sit at their reference values; UFF's torsions and the
    // 1-4 van der Waals repulsion move flexible molecules a little (RDKit's
    // UFF moves these MMFF geometries further: 0.69 Å RMSD for retinoic acid).
    for name in MOLECULES {
        let s = read(name);
        let m = model(&s);
        let e0 = energy(&m, &s);
        let (relaxed, e) = match steepest_descent(&m, &s, 1e-3, 200_000) {
            Ok(r) => r,
            Err(error) => panic!("{name}: {error}"),
        };
        let t = m.topology();
        let bond_change = t
            .bonds
            .iter()
            .map(|b| (relaxed.distance(b.i, b.j).unwrap_or(f64::NAN) - b.length).abs())
            .fold(0.0, f64::max);
        let angle_change = t
            .bends
            .iter()
            .map(|b| (angle(&relaxed, b.atoms) - b.angle).abs().to_degrees())
            .fold(0.0, f64::max);
        let moved_by = rmsd(&s, &relaxed);
        println!(
            "{name}: E(ref) − E(min) = {:.4} eV, RMSD {moved_by:.3} Å, largest bond change {bond_change:.4} Å, angle change {angle_change:.2}°",
            e0 - e
        );
        assert!(e <= e0);
        assert!(
            bond_change < 0.06,
            "{name}: a bond changed by {bond_change} Å"
        );
        assert!(
            angle_change < 5.0,
            "{name}: an angle changed by {angle_change}°"
        );
        assert!(moved_by < 0.5, "{name} moved {moved_by} Å on relaxing");
        // Every bond survives.
        let after = model(&relaxed);
        assert_eq!(after.topology().bonded_pairs(), t.bonded_pairs());
    }
}

#[test]
fn ethane_torsion_barrier_is_uffs() {
    // Rotating one methyl by 60° about the C–C axis goes from staggered to
    // eclipsed: the nine torsions sum to UFF's V = √(2.119 · 2.119) kcal/mol.
    let s = read("ethane");
    let m = model(&s);
    let t = m.topology();
    let carbons: Vec<usize> = (0..s.len()).filter(|&a| s.numbers[a] == 6).collect();
    let (c1, c2) = (carbons[0], carbons[1]);
    let axis = {
        let d: [f64; 3] = std::array::from_fn(|k| s.positions[c2][k] - s.positions[c1][k]);
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        d.map(|x| x / n)
    };
    let torsion_energy = |angle: f64| {
        let mut r = s.clone();
        for a in 0..s.len() {
            let bonded_to_c2 = t
                .bonds
                .iter()
                .any(|b| (b.i == a && b.j == c2) || (b.j == a && b.i == c2));
            if s.numbers[a] != 1 || !bonded_to_c2 {
                continue;
            }
            // Rodrigues rotation about the axis through c2.
            let p: [f64; 3] = std::array::from_fn(|k| s.positions[a][k] - s.positions[c2][k]);
            let (c, sn) = (angle.cos(), angle.sin());
            let kxp = [
                axis[1] * p[2] - axis[2] * p[1],
                axis[2] * p[0] - axis[0] * p[2],
                axis[0] * p[1] - axis[1] * p[0],
            ];
            let kp = axis[0] * p[0] + axis[1] * p[1] + axis[2] * p[2];
            for k in 0..3 {
                r.positions[a][k] =
                    s.positions[c2][k] + p[k] * c + kxp[k] * sn + axis[k] * kp * (1.0 - c);
            }
        }
        let mut forces = vec![[0.0; 3]; s.len()];
        match m.energy_terms(&r, &mut forces) {
            Ok(terms) => terms.torsion,
            Err(error) => panic!("{error}"),
        }
    };
    let barrier = torsion_energy(60f64.to_radians()) - torsion_energy(0.0);
    let uff = 2.119 * curvhop_potentials::valence::parameters::KCAL_PER_MOL;
    assert!(
        (barrier - uff).abs() < 0.02 * uff,
        "barrier {barrier} eV, UFF {uff} eV"
    );
}

#[test]
fn forces_are_exact_for_the_shared_molecules() {
    for name in MOLECULES {
        let s = read(name);
        let m = model(&s);
        let (worst, largest) = match force_error(&m, &s, 1e-5) {
            Ok(r) => r,
            Err(error) => panic!("{name}: {error}"),
        };
        assert!(
            worst < 1e-6 * largest.max(1.0),
            "{name}: {worst} of {largest}"
        );
    }
}

/// `s` with atom `a` pulled away from atom `b` by `extra` Å along their bond.
fn stretched(s: &Structure, a: usize, b: usize, extra: f64) -> Structure {
    let mut r = s.clone();
    let d: [f64; 3] = std::array::from_fn(|k| s.positions[a][k] - s.positions[b][k]);
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    for k in 0..3 {
        r.positions[a][k] += extra * d[k] / n;
    }
    r
}

/// The first H bonded to a C in `m`'s topology: (H, C).
fn first_ch(m: &Valence) -> (usize, usize) {
    let t = m.topology();
    for b in &t.bonds {
        match (t.numbers[b.i], t.numbers[b.j]) {
            (1, 6) => return (b.i, b.j),
            (6, 1) => return (b.j, b.i),
            _ => {}
        }
    }
    panic!("no C–H bond")
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// Random perturbations of up to 0.2 Å per coordinate, one C–H bond
    /// stretched by up to 1.8 Å (through the bond-breaking window), gas phase.
    #[test]
    fn forces_match_central_differences(
        molecule in 0usize..MOLECULES.len(),
        noise in prop::collection::vec(-0.2f64..0.2, 150),
        stretch in 0.0f64..1.8,
    ) {
        let s = read(MOLECULES[molecule]);
        let m = model(&s);
        let (h, c) = first_ch(&m);
        let mut p = stretched(&s, h, c, stretch);
        for (a, x) in p.positions.iter_mut().enumerate() {
            for k in 0..3 {
                x[k] += noise[(3 * a + k) % noise.len()];
            }
        }
        let (worst, largest) = force_error(&m, &p, 1e-5).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert!(worst < 2e-6 * largest.max(1.0), "{}: {} of {}", MOLECULES[molecule], worst, largest);
    }

    /// The same in a periodic cell small enough for images to interact, with
    /// the molecule straddling the cell boundary.
    #[test]
    fn periodic_forces_match_central_differences(
        molecule in 0usize..4,
        noise in prop::collection::vec(-0.15f64..0.15, 60),
        edge in 7.0f64..10.0,
        skew in -0.3f64..0.3,
    ) {
        let s = read(MOLECULES[molecule]);
        let cell = Cell::new([[edge, 0.0, 0.0], [skew * edge, edge, 0.0], [0.0, 0.0, edge]]);
        let mut p = s.clone().with_cell(cell, [true, true, true]);
        for (a, x) in p.positions.iter_mut().enumerate() {
            for k in 0..3 {
                x[k] += noise[(3 * a + k) % noise.len()];
            }
        }
        // Stored positions wrapped into the cell: bonds cross its faces.
        p.wrap().map_err(|e| TestCaseError::fail(e.to_string()))?;
        let m = model(&p);
        let (worst, largest) = force_error(&m, &p, 1e-5).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert!(worst < 2e-6 * largest.max(1.0), "{}: {} of {}", MOLECULES[molecule], worst, largest);
    }

    /// Energies do not change under rigid rotations and translations.
    #[test]
    fn energy_is_invariant_under_rigid_motions(
        molecule in 0usize..MOLECULES.len(),
        angles in prop::array::uniform3(-3.0f64..3.0),
        shift in prop::array::uniform3(-5.0f64..5.0),
    ) {
        let s = read(MOLECULES[molecule]);
        let m = model(&s);
        let r = rotation(angles[0], angles[1], angles[2]);
        let e0 = energy(&m, &s);
        let e1 = energy(&m, &moved(&s, &r, shift));
        prop_assert!((e0 - e1).abs() < 1e-9 * e0.abs().max(1.0), "{} vs {}", e0, e1);
    }

    /// Moving any atom by a lattice vector changes nothing.
    #[test]
    fn energy_is_invariant_under_lattice_translations(
        molecule in 0usize..4,
        atom in 0usize..6,
        lattice in prop::array::uniform3(-2i32..3),
    ) {
        let s = read(MOLECULES[molecule]);
        let cell = Cell::new([[8.0, 0.0, 0.0], [2.0, 8.0, 0.0], [0.0, 1.0, 9.0]]);
        let p = s.clone().with_cell(cell, [true, true, true]);
        let m = model(&p);
        let mut q = p.clone();
        let atom = atom % s.len();
        for k in 0..3 {
            for axis in 0..3 {
                q.positions[atom][k] += f64::from(lattice[axis]) * cell.vectors()[axis][k];
            }
        }
        let (e0, e1) = (energy(&m, &p), energy(&m, &q));
        prop_assert!((e0 - e1).abs() < 1e-9 * e0.abs().max(1.0), "{} vs {}", e0, e1);
    }
}

#[test]
fn a_periodic_cell_far_larger_than_the_molecule_changes_nothing() {
    // Images beyond the cutoff: the periodic path must give the open one.
    let s = read("retinoic_acid");
    let open = model(&s);
    let p = s
        .clone()
        .with_cell(Cell::orthorhombic(40.0, 40.0, 40.0), [true; 3]);
    let periodic = model(&p);
    let (e0, e1) = (energy(&open, &s), energy(&periodic, &p));
    assert!((e0 - e1).abs() < 1e-10, "{e0} vs {e1}");
}

#[test]
fn a_stretched_ch_bond_relaxes_to_a_dissociated_minimum() {
    for name in ["methane", "retinoic_acid"] {
        let s = read(name);
        let m = model(&s);
        let (h, c) = first_ch(&m);
        let bond = &m.topology().bonds[m
            .topology()
            .bonds
            .iter()
            .position(|b| (b.i == h && b.j == c) || (b.i == c && b.j == h))
            .unwrap_or(0)];
        let (length, depth) = (bond.length, bond.depth);
        let start = stretched(&s, h, c, 3.0 - length);
        let (relaxed, e) = match steepest_descent(&m, &start, 1e-3, 200_000) {
            Ok(r) => r,
            Err(error) => panic!("{name}: {error}"),
        };
        let (_, e_ref) = match steepest_descent(&m, &s, 1e-3, 200_000) {
            Ok(r) => r,
            Err(error) => panic!("{name}: {error}"),
        };
        let distance = relaxed.distance(h, c).unwrap_or(0.0);
        println!(
            "{name}: C–H after relaxing from 3 Å: {distance:.3} Å, E − E(intact) = {:.3} eV, D = {depth:.3} eV",
            e - e_ref
        );
        // Dissociated: beyond the connectivity rule's threshold and the
        // model's break_end, at an energy near the bond's D above the intact minimum.
        let threshold: f64 = 0.31 + 0.76 + 0.5;
        assert!(distance > threshold.max(length + ValenceOptions::default().break_end));
        assert!(
            (e - e_ref - depth).abs() < 0.5,
            "{} vs D = {depth}",
            e - e_ref
        );
    }
}

#[test]
fn mismatched_structures_are_errors_not_panics() {
    let m = model(&read("methane"));
    let ethane = read("ethane");
    assert!(m.energy(&ethane).is_err());
    let mut forces = vec![[0.0; 3]; 2];
    assert!(m.energy_forces(&read("methane"), &mut forces).is_err());
    // No UFF type for silver.
    let silver = Structure::new(vec![47, 6], vec![[0.0; 3], [2.0, 0.0, 0.0]]);
    assert!(Valence::new(&silver).is_err());
}
