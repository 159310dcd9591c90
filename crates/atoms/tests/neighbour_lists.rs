//! The reusable neighbour lists give exactly the pairs found by brute force
//! over lattice shifts, periodic and open axes alike, and agree with
//! `neighbour_pairs`.

use curvhop_atoms::{Cell, CellList, NeighbourError, Structure, VerletList, neighbour_pairs};
use proptest::prelude::*;

fn structure_strategy() -> impl Strategy<Value = Structure> {
    (
        prop::array::uniform3(1.5f64..7.0),
        prop::array::uniform3(-1.5f64..1.5),
        prop::collection::vec(prop::array::uniform3(-1.5f64..2.5), 1..=12),
        prop::array::uniform3(prop::bool::ANY),
    )
        .prop_map(|(diagonal, skew, fractional, pbc)| {
            let cell = Cell::new([
                [diagonal[0], 0.0, 0.0],
                [skew[0], diagonal[1], 0.0],
                [skew[1], skew[2], diagonal[2]],
            ]);
            let positions = fractional.iter().map(|f| cell.to_cartesian(*f)).collect();
            Structure::new(vec![29; fractional.len()], positions).with_cell(cell, pbc)
        })
}

/// Every pair closer than `cutoff` by brute force over all lattice shifts
/// that could reach it (|n_k| ≤ |f_k(d)| + cutoff / plane spacing + 1).
fn reference(s: &Structure, cutoff: f64) -> Vec<(u32, u32, [i32; 3])> {
    let lattice = s.lattice().ok().flatten();
    let n = s.len();
    let mut pairs = Vec::new();
    for i in 0..n {
        for j in i..n {
            let d: [f64; 3] = std::array::from_fn(|k| s.positions[j][k] - s.positions[i][k]);
            let bound: [i32; 3] = match &lattice {
                Some(lattice) => {
                    let f = lattice.fractional(d);
                    let h = lattice.plane_spacings();
                    std::array::from_fn(|k| {
                        if s.pbc[k] {
                            (f[k].abs() + cutoff / h[k]).ceil() as i32 + 1
                        } else {
                            0
                        }
                    })
                }
                None => [0; 3],
            };
            for a in -bound[0]..=bound[0] {
                for b in -bound[1]..=bound[1] {
                    for c in -bound[2]..=bound[2] {
                        let shift = [a, b, c];
                        if i == j && shift <= [0; 3] {
                            continue;
                        }
                        let v = lattice.as_ref().map_or(d, |l| l.shifted(d, shift));
                        if (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() < cutoff {
                            pairs.push((i as u32, j as u32, shift));
                        }
                    }
                }
            }
        }
    }
    pairs.sort();
    pairs
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn cell_list_matches_brute_force(s in structure_strategy(), cutoff in 0.5f64..6.5) {
        let mut list = CellList::new();
        let mut found: Vec<_> = list
            .build(&s, cutoff)?
            .iter()
            .map(|p| (p.i, p.j, p.lattice_shift))
            .collect();
        found.sort();
        prop_assert_eq!(&found, &reference(&s, cutoff));
        // The one-call form lists the same pairs, with r_j + shift − r_i.
        let pairs = neighbour_pairs(&s, cutoff)?;
        let mut again: Vec<_> = pairs.iter().map(|p| (p.i as u32, p.j as u32, p.shift)).collect();
        again.sort();
        prop_assert_eq!(again, found);
        for p in &pairs {
            prop_assert!((p.distance - p.vector.iter().map(|x| x * x).sum::<f64>().sqrt()).abs() < 1e-12);
        }
        // Shift vectors are the lattice translations.
        let cell = s.cell.unwrap_or(Cell::orthorhombic(1.0, 1.0, 1.0));
        for p in list.build(&s, cutoff)? {
            let t = cell.to_cartesian(p.lattice_shift.map(f64::from));
            for k in 0..3 {
                prop_assert!((t[k] - p.shift[k]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn verlet_list_keeps_every_pair_after_small_moves(
        s in structure_strategy(),
        cutoff in 0.5f64..5.0,
        moves in prop::collection::vec(prop::array::uniform3(-0.08f64..0.08), 12),
    ) {
        let mut verlet = VerletList::new(0.3);
        verlet.update(&s, cutoff)?;
        let mut moved = s.clone();
        for (p, d) in moved.positions.iter_mut().zip(&moves) {
            for k in 0..3 {
                p[k] += d[k];
            }
        }
        let cell = s.cell.unwrap_or(Cell::orthorhombic(1.0, 1.0, 1.0));
        let mut kept: Vec<_> = verlet
            .update(&moved, cutoff)?
            .iter()
            .filter(|p| {
                let (a, b) = (moved.positions[p.i as usize], moved.positions[p.j as usize]);
                let t = cell.to_cartesian(p.lattice_shift.map(f64::from));
                let d: [f64; 3] = std::array::from_fn(|k| b[k] + t[k] - a[k]);
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() < cutoff
            })
            .map(|p| (p.i, p.j, p.lattice_shift))
            .collect();
        kept.sort();
        prop_assert_eq!(kept, reference(&moved, cutoff));
    }
}

#[test]
fn gas_phase_without_cell_and_empty_structures() -> Result<(), NeighbourError> {
    let mut list = CellList::new();
    let s = Structure::new(
        vec![1, 1, 1],
        vec![[0.0; 3], [0.7, 0.0, 0.0], [100.0, 0.0, 0.0]],
    );
    assert_eq!(list.build(&s, 1.0)?.len(), 1);
    assert!(list.build(&Structure::new(vec![], vec![]), 1.0)?.is_empty());
    let bad = Structure::new(vec![1, 1], vec![[0.0; 3], [f64::NAN, 0.0, 0.0]]);
    assert!(list.build(&bad, 1.0).is_err());
    Ok(())
}
