//! 3-vector and 3 × 3 matrix helpers on `[f64; 3]` (Å, or whatever the
//! caller's units are), the one set every crate above uses: per-atom
//! vectors stay plain arrays, whole matrices belong to faer in the crates
//! that need them.
//!
//! ```
//! use curvhop_atoms::vector::{cross, dot, norm, sub};
//! let (a, b) = ([1.0, 0.0, 0.0], [0.0, 2.0, 0.0]);
//! assert_eq!(cross(a, b), [0.0, 0.0, 2.0]);
//! assert_eq!(dot(a, b), 0.0);
//! assert_eq!(norm(sub(b, a)), 5f64.sqrt());
//! ```

/// a + b.
#[inline]
pub fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// a − b.
#[inline]
pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// s a.
#[inline]
pub fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [s * a[0], s * a[1], s * a[2]]
}

/// a += b.
#[inline]
pub fn add_to(a: &mut [f64; 3], b: [f64; 3]) {
    a[0] += b[0];
    a[1] += b[1];
    a[2] += b[2];
}

/// Dot product a · b.
#[inline]
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Cross product a × b.
#[inline]
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Euclidean norm |a|.
#[inline]
pub fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// The 3 × 3 identity.
pub const IDENTITY: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// M · v for a 3 × 3 matrix M given by rows.
#[inline]
pub fn apply(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}

/// M · N for 3 × 3 matrices given by rows.
pub fn matmul(m: &[[f64; 3]; 3], n: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut p = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            p[i][j] = (0..3).map(|k| m[i][k] * n[k][j]).sum();
        }
    }
    p
}

/// The weighted mean Σ wᵢ pᵢ / Σ wᵢ of `points` given as (pᵢ, wᵢ): with
/// masses (amu) as weights, the centre of mass (Å); the unnormalized sum
/// when the weights add up to zero or less.
pub fn centre_of_mass(points: impl IntoIterator<Item = ([f64; 3], f64)>) -> [f64; 3] {
    let mut total = 0.0;
    let mut centre = [0.0; 3];
    for (p, m) in points {
        total += m;
        for k in 0..3 {
            centre[k] += m * p[k];
        }
    }
    if total > 0.0 {
        centre.map(|x| x / total)
    } else {
        centre
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cross_is_orthogonal_and_matmul_matches_apply() {
        let (a, b) = ([0.3, -1.2, 2.0], [1.5, 0.4, -0.7]);
        let c = cross(a, b);
        assert!(dot(c, a).abs() < 1e-14 && dot(c, b).abs() < 1e-14);
        let m = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        let n = [[2.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.5, 0.0, 1.0]];
        let v = [0.2, 0.7, -1.1];
        let direct = apply(&matmul(&m, &n), v);
        let stepwise = apply(&m, apply(&n, v));
        for k in 0..3 {
            assert!((direct[k] - stepwise[k]).abs() < 1e-14);
        }
        assert_eq!(apply(&IDENTITY, v), v);
    }

    #[test]
    fn centre_of_mass_weights_by_mass() {
        let c = centre_of_mass([([0.0; 3], 1.0), ([3.0, 0.0, 0.0], 2.0)]);
        assert_eq!(c, [2.0, 0.0, 0.0]);
        assert_eq!(centre_of_mass([]), [0.0; 3]);
    }
}
