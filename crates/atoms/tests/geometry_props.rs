//! Property tests of the minimum image and the neighbour list against brute
//! force over lattice shifts, in random (also strongly skewed) triclinic cells.

use curvhop_atoms::vector::{dot, norm};
use curvhop_atoms::{Cell, Structure, neighbour_pairs};
use proptest::prelude::*;

/// A triclinic cell: lengths 1.5–8 Å, and off-diagonal components up to
/// three times the diagonal ones, so some cells are strongly sheared; the
/// thinnest plane spacing is at least `thinnest` × the longest edge, which
/// bounds the brute-force search.
fn cell(thinnest: f64) -> impl Strategy<Value = Cell> {
    (
        prop::array::uniform3(1.5..8.0f64),
        prop::array::uniform3(-3.0..3.0f64),
        prop::array::uniform3(-0.3..0.3f64),
        0.0..std::f64::consts::TAU,
    )
        .prop_map(|(diagonal, shear, tilt, angle)| {
            let rows = [
                [diagonal[0], tilt[0] * diagonal[0], tilt[1] * diagonal[0]],
                [shear[0] * diagonal[0], diagonal[1], tilt[2] * diagonal[1]],
                [shear[1] * diagonal[0], shear[2] * diagonal[1], diagonal[2]],
            ];
            // Rotate about z so that no lattice vector stays on an axis.
            let (s, c) = angle.sin_cos();
            Cell::new(rows.map(|[x, y, z]| [c * x - s * y, s * x + c * y, z]))
        })
        .prop_filter("thin cells make brute force slow", move |cell| {
            let longest = cell.lengths().iter().fold(0.0f64, |a, &b| a.max(b));
            let spacings = cell.plane_spacings();
            spacings.iter().all(|&h| h >= thinnest * longest)
        })
}

/// The lattice shift range that surely holds every image of `d` no longer
/// than `length`: along axis k, |n_k| ≤ |f_k(d)| + length / plane spacing.
fn shift_bound(cell: &Cell, pbc: [bool; 3], d: [f64; 3], length: f64) -> [i32; 3] {
    let completed = cell.completed(pbc).unwrap_or(*cell);
    let inverse = completed.inverse().unwrap_or([[0.0; 3]; 3]);
    let fractional = Cell::to_fractional_with(&inverse, d);
    let spacings = completed.plane_spacings();
    std::array::from_fn(|k| {
        if pbc[k] {
            (fractional[k].abs() + length / spacings[k]).ceil() as i32 + 1
        } else {
            0
        }
    })
}

fn shifted(cell: &Cell, d: [f64; 3], n: [i32; 3]) -> [f64; 3] {
    let s = cell.to_cartesian(n.map(f64::from));
    [d[0] + s[0], d[1] + s[1], d[2] + s[2]]
}

fn config() -> ProptestConfig {
    ProptestConfig::with_cases(64)
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn minimum_image_is_the_shortest_lattice_image(
        cell in cell(0.08),
        pbc in prop::array::uniform3(any::<bool>()),
        fraction in prop::array::uniform3(-3.0..3.0f64),
    ) {
        // Up to three cells away along each axis.
        let d = cell.to_cartesian(fraction);
        let (image, shift) = cell.minimum_image(d, pbc).map_err(|e| TestCaseError::fail(e.to_string()))?;
        // The image is d plus the reported lattice shift, none on open axes.
        let rebuilt = shifted(&cell, d, shift);
        for k in 0..3 {
            prop_assert!((rebuilt[k] - image[k]).abs() < 1e-9, "{rebuilt:?} vs {image:?}");
            if !pbc[k] {
                prop_assert_eq!(shift[k], 0);
            }
        }
        // Brute force: every shift that could give an image no longer than d.
        let bound = shift_bound(&cell, pbc, d, norm(d));
        let mut best = f64::INFINITY;
        for na in -bound[0]..=bound[0] {
            for nb in -bound[1]..=bound[1] {
                for nc in -bound[2]..=bound[2] {
                    let v = shifted(&cell, d, [na, nb, nc]);
                    best = best.min(dot(v, v));
                }
            }
        }
        prop_assert!((dot(image, image) - best).abs() <= 1e-9 * (1.0 + best), "{} vs brute force {}", dot(image, image), best);
    }

    #[test]
    fn minimum_image_matches_a_wide_brute_force_in_very_skewed_cells(
        shear in prop::array::uniform3(-6.0..6.0f64),
        diagonal in prop::array::uniform3(0.8..3.0f64),
        pbc in prop::array::uniform3(any::<bool>()),
        zero_open_vector in any::<bool>(),
        fraction in prop::array::uniform3(-4.0..4.0f64),
    ) {
        // Shears up to six times the edge: rounding fractional coordinates
        // and looking at the 26 neighbouring shifts is not enough here.
        let mut vectors = [
            [diagonal[0], 0.0, 0.0],
            [shear[0] * diagonal[0], diagonal[1], 0.0],
            [shear[1] * diagonal[0], shear[2] * diagonal[1], diagonal[2]],
        ];
        if zero_open_vector && !pbc[2] {
            vectors[2] = [0.0; 3];
        }
        let cell = Cell::new(vectors);
        let lattice = cell.lattice(pbc).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let d = lattice.cartesian(fraction);
        let (image, shift) = lattice.minimum_image(d);
        let rebuilt = lattice.shifted(d, shift);
        for k in 0..3 {
            prop_assert!((rebuilt[k] - image[k]).abs() < 1e-9);
            if !pbc[k] {
                prop_assert_eq!(shift[k], 0);
            }
        }
        // Every shift that could give an image no longer than d, and at
        // least ±6 on each periodic axis.
        let bound = shift_bound(&cell, pbc, d, norm(d));
        let range = |k: usize| if pbc[k] { -bound[k].max(6)..=bound[k].max(6) } else { 0..=0 };
        let mut best = f64::INFINITY;
        for na in range(0) {
            for nb in range(1) {
                for nc in range(2) {
                    let v = lattice.shifted(d, [na, nb, nc]);
                    best = best.min(dot(v, v));
                }
            }
        }
        prop_assert!((dot(image, image) - best).abs() <= 1e-9 * (1.0 + best), "{} vs brute force {}", dot(image, image), best);
        // The same through the cell, as structures call it.
        let (again, again_shift) = cell.minimum_image(d, pbc).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(again, image);
        prop_assert_eq!(again_shift, shift);
    }

    #[test]
    fn neighbour_pairs_match_brute_force(
        cell in cell(0.2),
        pbc in prop::array::uniform3(any::<bool>()),
        zero_open_vector in any::<bool>(),
        fractions in prop::collection::vec(prop::array::uniform3(-0.5..1.5f64), 1..9),
        cutoff_scale in 0.2..1.6f64,
    ) {
        // Slabs and wires are often written with a zero vector on the open axis.
        let mut cell = cell;
        if zero_open_vector && !pbc[2] {
            let mut vectors = *cell.vectors();
            vectors[2] = [0.0; 3];
            cell = Cell::new(vectors);
        }
        let completed = cell.completed(pbc).map_err(|e| TestCaseError::fail(e.to_string()))?;
        // Atoms inside and outside the cell, so wrapping is exercised too.
        let positions: Vec<[f64; 3]> = fractions.iter().map(|f| completed.to_cartesian(*f)).collect();
        let n = positions.len();
        let widest = completed.plane_spacings().iter().fold(0.0f64, |a, &b| a.max(b));
        // Up to 1.6 × the widest plane spacing: larger than the cell, several images deep.
        let cutoff = cutoff_scale * widest;
        let structure = Structure::new(vec![29; n], positions.clone()).with_cell(cell, pbc);

        let pairs = neighbour_pairs(&structure, cutoff).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let mut listed: Vec<(usize, usize, [i32; 3])> = Vec::new();
        for p in &pairs {
            let d = [
                positions[p.j][0] - positions[p.i][0],
                positions[p.j][1] - positions[p.i][1],
                positions[p.j][2] - positions[p.i][2],
            ];
            let expected = shifted(&cell, d, p.shift);
            for k in 0..3 {
                prop_assert!((expected[k] - p.vector[k]).abs() < 1e-9);
                if !pbc[k] {
                    prop_assert_eq!(p.shift[k], 0);
                }
            }
            prop_assert!((norm(p.vector) - p.distance).abs() < 1e-12);
            prop_assert!(p.distance < cutoff);
            prop_assert!(p.i < p.j || (p.i == p.j && p.shift > [0, 0, 0]));
            listed.push((p.i, p.j, p.shift));
        }
        listed.sort();
        let before = listed.len();
        listed.dedup();
        prop_assert_eq!(before, listed.len(), "a pair is listed twice");

        // Brute force over every shift that could reach within the cutoff;
        // pairs within 1e-9 Å of the cutoff may go either way in rounding.
        let mut sure = Vec::new();
        let mut borderline = Vec::new();
        for i in 0..n {
            for j in i..n {
                let d = [
                    positions[j][0] - positions[i][0],
                    positions[j][1] - positions[i][1],
                    positions[j][2] - positions[i][2],
                ];
                let bound = shift_bound(&cell, pbc, d, cutoff);
                for na in -bound[0]..=bound[0] {
                    for nb in -bound[1]..=bound[1] {
                        for nc in -bound[2]..=bound[2] {
                            let shift = [na, nb, nc];
                            if i == j && shift <= [0, 0, 0] {
                                continue;
                            }
                            let length = norm(shifted(&cell, d, shift));
                            if (length - cutoff).abs() < 1e-9 {
                                borderline.push((i, j, shift));
                            } else if length < cutoff {
                                sure.push((i, j, shift));
                            }
                        }
                    }
                }
            }
        }
        sure.sort();
        let listed_sure: Vec<_> = listed.iter().filter(|p| !borderline.contains(p)).copied().collect();
        prop_assert_eq!(listed_sure, sure);
    }

    #[test]
    fn gas_phase_neighbours_match_brute_force(
        positions in prop::collection::vec(prop::array::uniform3(-6.0..6.0f64), 1..30),
        cutoff in 0.5..8.0f64,
    ) {
        let n = positions.len();
        let structure = Structure::new(vec![6; n], positions.clone());
        let pairs = neighbour_pairs(&structure, cutoff).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let mut listed: Vec<(usize, usize)> = pairs.iter().map(|p| {
            (p.i, p.j)
        }).collect();
        prop_assert!(pairs.iter().all(|p| p.shift == [0, 0, 0]));
        listed.sort();
        let mut expected = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                let d: [f64; 3] = std::array::from_fn(|k| positions[j][k] - positions[i][k]);
                if norm(d) < cutoff {
                    expected.push((i, j));
                }
            }
        }
        prop_assert_eq!(listed, expected);
    }
}

#[test]
fn non_finite_cutoff_is_an_error() {
    let s = Structure::new(vec![1, 1], vec![[0.0; 3], [0.7, 0.0, 0.0]]);
    assert!(neighbour_pairs(&s, f64::INFINITY).is_err());
    assert!(neighbour_pairs(&s, f64::NAN).is_err());
    assert!(neighbour_pairs(&s, -1.0).is_ok_and(|p| p.is_empty()));
}
