//! Small geometry for comparing structures: minimum-image displacements,
//! optimal superposition (Horn's quaternion method) and optimal assignment
//! (the Hungarian algorithm).

use atoms::Lattice;

/// Displacement b − a (Å), minimum image when `lattice` is given.
pub fn displacement(lattice: Option<&Lattice>, a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    let d = sub(b, a);
    match lattice {
        Some(lattice) => lattice.minimum_image(d).0,
        None => d,
    }
}

/// a − b.
pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// a · b.
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// a × b.
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// |a|.
pub fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// M · v for a 3 × 3 matrix M (rows).
pub fn apply(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}

/// M · N for 3 × 3 matrices.
pub fn matmul(m: &[[f64; 3]; 3], n: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut p = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            p[i][j] = (0..3).map(|k| m[i][k] * n[k][j]).sum();
        }
    }
    p
}

/// The 3 × 3 identity.
pub const IDENTITY: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// The proper rotation R minimising Σ |R xᵢ − yᵢ|² over centred point pairs
/// (Horn, J. Opt. Soc. Am. A 4, 629 (1987): the eigenvector of the largest
/// eigenvalue of a symmetric 4 × 4 matrix is the optimal unit quaternion).
pub fn best_rotation(x: &[[f64; 3]], y: &[[f64; 3]]) -> [[f64; 3]; 3] {
    let mut s = [[0.0; 3]; 3];
    for (a, b) in x.iter().zip(y) {
        for i in 0..3 {
            for j in 0..3 {
                s[i][j] += a[i] * b[j];
            }
        }
    }
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = s;
    let n = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let q = largest_eigenvector(n);
    let [q0, q1, q2, q3] = q;
    [
        [
            q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3,
            2.0 * (q1 * q2 - q0 * q3),
            2.0 * (q1 * q3 + q0 * q2),
        ],
        [
            2.0 * (q1 * q2 + q0 * q3),
            q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3,
            2.0 * (q2 * q3 - q0 * q1),
        ],
        [
            2.0 * (q1 * q3 - q0 * q2),
            2.0 * (q2 * q3 + q0 * q1),
            q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3,
        ],
    ]
}

/// Eigenvector of the largest eigenvalue of a symmetric 4 × 4 matrix (cyclic Jacobi).
fn largest_eigenvector(mut a: [[f64; 4]; 4]) -> [f64; 4] {
    let mut v = [[0.0; 4]; 4];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..64 {
        let off: f64 = (0..4)
            .flat_map(|i| (0..4).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        let scale: f64 = (0..4).map(|i| a[i][i] * a[i][i]).sum::<f64>() + off;
        if off <= 1e-30 * scale.max(1e-300) {
            break;
        }
        for p in 0..4 {
            for q in p + 1..4 {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..4 {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..4 {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in &mut v {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    let best = (0..4)
        .max_by(|&i, &j| a[i][i].total_cmp(&a[j][j]))
        .unwrap_or(0);
    let q = [v[0][best], v[1][best], v[2][best], v[3][best]];
    let length = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    if length > 0.0 {
        q.map(|x| x / length)
    } else {
        [1.0, 0.0, 0.0, 0.0]
    }
}

/// The assignment of rows to columns minimising the summed cost of an
/// n × n matrix (row-major): `result[row] = column`. The Hungarian method
/// with potentials (Kuhn–Munkres, O(n³)).
pub fn assignment(cost: &[f64], n: usize) -> Vec<usize> {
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
    use atoms::{Cell, Structure};
    use rand::rngs::Xoshiro256PlusPlus;
    use rand::{RngExt, SeedableRng};

    fn random_rotation(rng: &mut Xoshiro256PlusPlus) -> [[f64; 3]; 3] {
        let q: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
        let l = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        let [a, b, c, d] = q.map(|x| x / l);
        [
            [
                a * a + b * b - c * c - d * d,
                2.0 * (b * c - a * d),
                2.0 * (b * d + a * c),
            ],
            [
                2.0 * (b * c + a * d),
                a * a - b * b + c * c - d * d,
                2.0 * (c * d - a * b),
            ],
            [
                2.0 * (b * d - a * c),
                2.0 * (c * d + a * b),
                a * a - b * b - c * c + d * d,
            ],
        ]
    }

    #[test]
    fn horn_recovers_a_random_rotation() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        for _ in 0..20 {
            let r = random_rotation(&mut rng);
            let x: Vec<[f64; 3]> = (0..6)
                .map(|_| std::array::from_fn(|_| rng.random_range(-2.0..2.0)))
                .collect();
            let y: Vec<[f64; 3]> = x.iter().map(|&p| apply(&r, p)).collect();
            let found = best_rotation(&x, &y);
            for i in 0..3 {
                for j in 0..3 {
                    assert!((found[i][j] - r[i][j]).abs() < 1e-9, "{found:?} {r:?}");
                }
            }
        }
    }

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
