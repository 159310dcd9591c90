//! Optimal superposition of point sets: the proper rotation R minimising
//! Σ wᵢ |R xᵢ − yᵢ|² over centred points, by Horn's quaternion method (Horn,
//! J. Opt. Soc. Am. A 4, 629 (1987)): the eigenvector of the largest
//! eigenvalue of a symmetric 4 × 4 matrix built from the correlation
//! S_ab = Σ wᵢ x_ia y_ib is the rotation's unit quaternion.
//!
//! [`best_rotation`] solves the 4 × 4 problem itself (cyclic Jacobi);
//! code that also needs the derivatives of the rotation (DIC rotations)
//! takes [`horn_matrix`] and [`rotation_matrix`] and its own eigensolver.
//!
//! ```
//! use curvhop_atoms::superpose::{best_rotation, rotation_matrix};
//! use curvhop_atoms::vector::apply;
//! let r = rotation_matrix([0.8f64.cos(), 0.0, 0.0, 0.8f64.sin()]);
//! let x = [[1.0, 0.0, 0.0], [-1.0, 0.5, 0.0], [0.0, -0.5, 0.3]];
//! let y: Vec<[f64; 3]> = x.iter().map(|&p| apply(&r, p)).collect();
//! let found = best_rotation(&x, &y);
//! assert!((0..3).all(|i| (0..3).all(|j| (found[i][j] - r[i][j]).abs() < 1e-12)));
//! ```

/// Horn's symmetric 4 × 4 matrix whose top eigenvector is the unit quaternion
/// of the rotation R maximizing Σ w y·(R x), from S_ab = Σ w x_a y_b.
pub fn horn_matrix(s: &[[f64; 3]; 3]) -> [[f64; 4]; 4] {
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = *s;
    [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ]
}

/// The rotation matrix (rows) of unit quaternion q = (w, x, y, z).
pub fn rotation_matrix(q: [f64; 4]) -> [[f64; 3]; 3] {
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

/// The proper rotation R (rows) minimising Σ |R xᵢ − yᵢ|² over point pairs
/// that the caller has centred (unit weights).
pub fn best_rotation(x: &[[f64; 3]], y: &[[f64; 3]]) -> [[f64; 3]; 3] {
    let mut s = [[0.0; 3]; 3];
    for (a, b) in x.iter().zip(y) {
        for i in 0..3 {
            for j in 0..3 {
                s[i][j] += a[i] * b[j];
            }
        }
    }
    rotation_matrix(largest_eigenvector(horn_matrix(&s)))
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vector::apply;

    /// A small deterministic generator: the tests need varied, fixed numbers.
    struct Lcg(u64);

    impl Lcg {
        fn random_range(&mut self, range: std::ops::Range<f64>) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (self.0 >> 11) as f64 / (1u64 << 53) as f64;
            range.start + u * (range.end - range.start)
        }
    }

    fn random_rotation(rng: &mut Lcg) -> [[f64; 3]; 3] {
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
        let mut rng = Lcg(3);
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
}
