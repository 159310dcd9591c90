//! Small geometry for comparing structures: minimum-image displacements and
//! optimal assignment (the Hungarian algorithm). Superposition is
//! [`atoms::superpose`], vector helpers [`atoms::vector`].

use atoms::Lattice;
use atoms::vector::sub;

/// Displacement b − a (Å), minimum image when `lattice` is given.
pub fn displacement(lattice: Option<&Lattice>, a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    let d = sub(b, a);
    match lattice {
        Some(lattice) => lattice.minimum_image(d).0,
        None => d,
    }
}

/// The assignment of rows to columns minimising the summed cost of an
/// n × n matrix (row-major): `result[row] = column`. The Hungarian method
/// with potentials (Kuhn–Munkres, O(n³)), but in O(n²) when every row's
/// cheapest column is clearly its cheapest and no two rows share one: that
/// permutation is then the only optimum.
pub fn assignment(cost: &[f64], n: usize) -> Vec<usize> {
    distinct_row_minima(cost, n).unwrap_or_else(|| hungarian(cost, n))
}

/// Relative margin by which a row's cheapest cost must undercut its second
/// cheapest for [`distinct_row_minima`]: far above the rounding of the
/// Hungarian method's potentials, so that it too would choose that column.
const CLEAR_MINIMUM: f64 = 1e-9;

/// Each row's cheapest column, when each is cheaper than the row's others
/// by [`CLEAR_MINIMUM`] relative, every cost is finite, and the columns are
/// all different: then that permutation is the only optimal assignment
/// (any other puts some row on a dearer column and no row on a cheaper
/// one), the one the Hungarian method finds. A stored minimum revisited
/// with its atoms in their own order is such a case: each atom nearest its
/// own former place.
fn distinct_row_minima(cost: &[f64], n: usize) -> Option<Vec<usize>> {
    let mut taken = vec![false; n];
    let mut columns = Vec::with_capacity(n);
    for r in 0..n {
        let row = cost.get(r * n..(r + 1) * n)?;
        let (mut best, mut second, mut column) = (f64::INFINITY, f64::INFINITY, 0);
        for (j, &c) in row.iter().enumerate() {
            if !c.is_finite() {
                return None;
            }
            if c < best {
                (second, best, column) = (best, c, j);
            } else if c < second {
                second = c;
            }
        }
        let clear = second - best > CLEAR_MINIMUM * best.abs().max(second.abs());
        if !clear || taken[column] {
            return None;
        }
        taken[column] = true;
        columns.push(column);
    }
    Some(columns)
}

/// [`assignment`] by the Hungarian method alone.
fn hungarian(cost: &[f64], n: usize) -> Vec<usize> {
    let inf = f64::INFINITY;
    // 1-based arrays as in the classic formulation; column 0 is a sentinel.
    let mut u = vec![0.0; n + 1];
    let mut v = vec![0.0; n + 1];
    let mut row_of = vec![0usize; n + 1];
    let mut way = vec![0usize; n + 1];
    for row in 1..=n {
        row_of[0] = row;
        let mut column = 0;
        let mut min_to = vec![inf; n + 1];
        let mut used = vec![false; n + 1];
        loop {
            used[column] = true;
            let r = row_of[column];
            let mut delta = inf;
            let mut next = 0;
            for j in 1..=n {
                if !used[j] {
                    let reduced = cost[(r - 1) * n + (j - 1)] - u[r] - v[j];
                    if reduced < min_to[j] {
                        min_to[j] = reduced;
                        way[j] = column;
                    }
                    if min_to[j] < delta {
                        delta = min_to[j];
                        next = j;
                    }
                }
            }
            if next == 0 {
                // Only non-finite costs remain: assign arbitrarily.
                next = (1..=n).find(|&j| !used[j]).unwrap_or(0);
                if next == 0 {
                    break;
                }
                delta = 0.0;
            }
            for j in 0..=n {
                if used[j] {
                    u[row_of[j]] += delta;
                    v[j] -= delta;
                } else {
                    min_to[j] -= delta;
                }
            }
            column = next;
            if row_of[column] == 0 {
                break;
            }
        }
        loop {
            let previous = way[column];
            row_of[column] = row_of[previous];
            column = previous;
            if column == 0 {
                break;
            }
        }
    }
    let mut result = vec![0; n];
    for j in 1..=n {
        if row_of[j] > 0 {
            result[row_of[j] - 1] = j - 1;
        }
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use atoms::vector::norm;
    use atoms::{Cell, Structure};
    use proptest::prelude::*;
    use rand::rngs::Xoshiro256PlusPlus;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn hungarian_finds_the_cheapest_permutation() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
        for n in 1..=6 {
            let cost: Vec<f64> = (0..n * n).map(|_| rng.random_range(0.0..10.0)).collect();
            let found = assignment(&cost, n);
            let total = |p: &[usize]| {
                p.iter()
                    .enumerate()
                    .map(|(r, &c)| cost[r * n + c])
                    .sum::<f64>()
            };
            // Brute force over all permutations.
            let mut best = f64::INFINITY;
            let mut perm: Vec<usize> = (0..n).collect();
            permute(&mut perm, 0, &mut |p| best = best.min(total(p)));
            assert!((total(&found) - best).abs() < 1e-9);
            let mut sorted = found.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..n).collect::<Vec<_>>());
        }
    }

    /// Cost matrices where each row's cheapest column is a planted
    /// permutation's, by a factor (the shortcut's case), and others.
    fn planted() -> impl Strategy<Value = (usize, Vec<f64>)> {
        (1..40usize, any::<u64>(), 0.0..3.0f64).prop_map(|(n, seed, spread)| {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
            let mut columns: Vec<usize> = (0..n).collect();
            for i in (1..n).rev() {
                columns.swap(i, rng.random_range(0..=i));
            }
            let mut cost: Vec<f64> = (0..n * n).map(|_| rng.random_range(1.0..10.0)).collect();
            for (row, &c) in columns.iter().enumerate() {
                // spread < 1: the planted entry is cheapest; above, often not.
                cost[row * n + c] = rng.random_range(0.0..spread);
            }
            (n, cost)
        })
    }

    proptest! {
        /// The O(n²) shortcut gives the Hungarian method's assignment
        /// whenever it applies, and applies to a planted clear permutation.
        #[test]
        fn the_shortcut_agrees_with_the_hungarian_method((n, cost) in planted()) {
            let hungarian = hungarian(&cost, n);
            if let Some(shortcut) = distinct_row_minima(&cost, n) {
                prop_assert_eq!(&shortcut, &hungarian);
            }
            prop_assert_eq!(assignment(&cost, n), hungarian);
        }
    }

    #[test]
    fn the_shortcut_takes_clear_distinct_row_minima_only() {
        // Each row nearest its own column: the identity.
        let clear = [0.0, 4.0, 9.0, 4.0, 0.0, 1.0, 9.0, 1.0, 0.5];
        assert_eq!(distinct_row_minima(&clear, 3), Some(vec![0, 1, 2]));
        // Two rows with the same cheapest column.
        let shared = [0.0, 4.0, 0.1, 5.0];
        assert_eq!(distinct_row_minima(&shared, 2), None);
        assert_eq!(assignment(&shared, 2), vec![1, 0]);
        // A tie within a row.
        let tie = [1.0, 1.0, 2.0, 0.0];
        assert_eq!(distinct_row_minima(&tie, 2), None);
        // A non-finite cost.
        let infinite = [0.0, f64::INFINITY, 1.0, 0.0];
        assert_eq!(distinct_row_minima(&infinite, 2), None);
        // No rows: the empty assignment, as the Hungarian method gives.
        assert_eq!(distinct_row_minima(&[], 0), Some(Vec::new()));
        assert_eq!(assignment(&[], 0), Vec::<usize>::new());
    }

    fn permute(p: &mut Vec<usize>, k: usize, visit: &mut dyn FnMut(&[usize])) {
        if k == p.len() {
            visit(p);
            return;
        }
        for i in k..p.len() {
            p.swap(k, i);
            permute(p, k + 1, visit);
            p.swap(k, i);
        }
    }

    #[test]
    fn minimum_image_is_the_shortest_in_a_hexagonal_cell() {
        let a = 5.0;
        let s = Structure::new(vec![1], vec![[0.0; 3]]).with_cell(
            Cell::new([
                [a, 0.0, 0.0],
                [a / 2.0, a * 0.75f64.sqrt(), 0.0],
                [0.0, 0.0, 10.0],
            ]),
            [true, true, false],
        );
        let Some(lattice) = s.lattice().ok().flatten() else {
            panic!("the cell is periodic")
        };
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
        for _ in 0..200 {
            let d: [f64; 3] = std::array::from_fn(|_| rng.random_range(-12.0..12.0));
            let (image, _) = lattice.minimum_image(d);
            let mut best = f64::INFINITY;
            for i in -4..=4 {
                for j in -4..=4 {
                    let v = [
                        d[0] + i as f64 * a + j as f64 * a / 2.0,
                        d[1] + j as f64 * a * 0.75f64.sqrt(),
                        d[2],
                    ];
                    best = best.min(norm(v));
                }
            }
            assert!((norm(image) - best).abs() < 1e-9);
        }
    }
}
