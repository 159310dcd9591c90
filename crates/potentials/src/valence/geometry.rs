//! Geometric kernels with analytic gradients: switching functions, bend
//! cosines, dihedral cosines and out-of-plane sines, each as a value and its
//! gradient with respect to the bond vectors it is built from.

pub(crate) use atoms::vector::{add_to, cross, dot, scale};

/// x a + y b.
#[inline]
pub(crate) fn combine(x: f64, a: [f64; 3], y: f64, b: [f64; 3]) -> [f64; 3] {
    [
        x * a[0] + y * b[0],
        x * a[1] + y * b[1],
        x * a[2] + y * b[2],
    ]
}

/// A smooth step down from 1 (x ≤ `start`) to 0 (x ≥ `end`): the quintic
/// 1 − (10t³ − 15t⁴ + 6t⁵), t = (x − start)/(end − start), whose first and
/// second derivatives vanish at both ends, so energies and forces built
/// with it stay continuous. Returns the value and d/dx.
#[inline]
pub(crate) fn switch_down(x: f64, start: f64, end: f64) -> (f64, f64) {
    if x <= start {
        (1.0, 0.0)
    } else if x >= end {
        (0.0, 0.0)
    } else {
        let width = end - start;
        let t = (x - start) / width;
        let t2 = t * t;
        let value = 1.0 - t2 * t * (10.0 - 15.0 * t + 6.0 * t2);
        let slope = -30.0 * t2 * (1.0 - t) * (1.0 - t) / width;
        (value, slope)
    }
}

/// cos θ between `u` and `v` and its gradients with respect to u and v.
#[inline]
pub(crate) fn cos_angle(u: [f64; 3], v: [f64; 3]) -> (f64, [f64; 3], [f64; 3]) {
    let uu = dot(u, u);
    let vv = dot(v, v);
    let inverse = 1.0 / (uu * vv).sqrt();
    let c = dot(u, v) * inverse;
    let du = combine(inverse, v, -c / uu, u);
    let dv = combine(inverse, u, -c / vv, v);
    (c, du, dv)
}

/// A factor that switches a term off as the angle between `u` and `v`
/// approaches 0° or 180°, where dihedral and out-of-plane angles are
/// undefined: 1 below `start` in cos²θ, 0 above `end`. Returns the factor
/// and its gradients with respect to u and v.
#[inline]
pub(crate) fn linearity_switch(
    u: [f64; 3],
    v: [f64; 3],
    start: f64,
    end: f64,
) -> (f64, [f64; 3], [f64; 3]) {
    let (c, du, dv) = cos_angle(u, v);
    let (g, slope) = switch_down(c * c, start, end);
    let factor = 2.0 * c * slope;
    (g, scale(du, factor), scale(dv, factor))
}

/// cos φ of the dihedral defined by consecutive bond vectors b1 = r_j − r_i,
/// b2 = r_k − r_j, b3 = r_l − r_k, and its gradients with respect to b1, b2, b3.
///
/// Undefined when i-j-k or j-k-l is collinear; callers multiply by
/// [`linearity_switch`] so that such geometries never reach this function
/// with a weight.
#[inline]
pub(crate) fn cos_dihedral(
    b1: [f64; 3],
    b2: [f64; 3],
    b3: [f64; 3],
) -> (f64, [f64; 3], [f64; 3], [f64; 3]) {
    let m = cross(b1, b2);
    let n = cross(b2, b3);
    let mm = dot(m, m);
    let nn = dot(n, n);
    let inverse = 1.0 / (mm * nn).sqrt();
    let c = dot(m, n) * inverse;
    let dm = combine(inverse, n, -c / mm, m);
    let dn = combine(inverse, m, -c / nn, n);
    // m = b1 × b2 and n = b2 × b3: d(g·m) = db1·(b2 × g) + db2·(g × b1).
    let d1 = cross(b2, dm);
    let mut d2 = cross(dm, b1);
    add_to(&mut d2, cross(b3, dn));
    let d3 = cross(dn, b2);
    (c, d1, d2, d3)
}

/// sin ω of the angle between `c` and the plane spanned by `a` and `b`
/// (all three from the same centre): (a × b)·c / (|a × b| |c|), and its
/// gradients with respect to a, b and c.
#[inline]
pub(crate) fn sin_out_of_plane(
    a: [f64; 3],
    b: [f64; 3],
    c: [f64; 3],
) -> (f64, [f64; 3], [f64; 3], [f64; 3]) {
    let n = cross(a, b);
    let nn = dot(n, n);
    let cc = dot(c, c);
    let inverse = 1.0 / (nn * cc).sqrt();
    let f = dot(n, c) * inverse;
    let dn = combine(inverse, c, -f / nn, n);
    let dc = combine(inverse, n, -f / cc, c);
    let da = cross(b, dn);
    let db = cross(dn, a);
    (f, da, db, dc)
}

#[cfg(test)]
mod tests {
    use super::*;

    type Kernel = fn(&[[f64; 3]]) -> (f64, Vec<[f64; 3]>);

    fn check(kernel: Kernel, vectors: &[[f64; 3]]) {
        let (_, gradient) = kernel(vectors);
        let h = 1e-6;
        for (v, g) in gradient.iter().enumerate() {
            for k in 0..3 {
                let mut plus = vectors.to_vec();
                let mut minus = vectors.to_vec();
                plus[v][k] += h;
                minus[v][k] -= h;
                let numeric = (kernel(&plus).0 - kernel(&minus).0) / (2.0 * h);
                assert!(
                    (numeric - g[k]).abs() < 1e-7,
                    "vector {v} component {k}: analytic {} numeric {numeric}",
                    g[k]
                );
            }
        }
    }

    #[test]
    fn kernels_match_finite_differences() {
        let a = [1.1, 0.2, -0.3];
        let b = [-0.4, 1.3, 0.5];
        let c = [0.3, -0.2, 1.2];
        check(
            |x| {
                let (v, d1, d2) = cos_angle(x[0], x[1]);
                (v, vec![d1, d2])
            },
            &[a, b],
        );
        check(
            |x| {
                let (v, d1, d2, d3) = cos_dihedral(x[0], x[1], x[2]);
                (v, vec![d1, d2, d3])
            },
            &[a, b, c],
        );
        check(
            |x| {
                let (v, d1, d2, d3) = sin_out_of_plane(x[0], x[1], x[2]);
                (v, vec![d1, d2, d3])
            },
            &[a, b, c],
        );
        check(
            |x| {
                let (v, d1, d2) = linearity_switch(x[0], x[1], 0.1, 0.9);
                (v, vec![d1, d2])
            },
            &[a, [-1.0, 0.3, 0.2]],
        );
    }

    #[test]
    fn switch_is_smooth_at_both_ends() {
        let (start, end) = (1.0, 2.0);
        assert_eq!(switch_down(0.5, start, end), (1.0, 0.0));
        assert_eq!(switch_down(2.5, start, end), (0.0, 0.0));
        let (mid, _) = switch_down(1.5, start, end);
        assert!((mid - 0.5).abs() < 1e-15);
        let h = 1e-6;
        for x in [1.1, 1.37, 1.9] {
            let numeric =
                (switch_down(x + h, start, end).0 - switch_down(x - h, start, end).0) / (2.0 * h);
            assert!((numeric - switch_down(x, start, end).1).abs() < 1e-8);
        }
        // Slope continuity at the ends.
        assert!(switch_down(start + 1e-9, start, end).1.abs() < 1e-12);
        assert!(switch_down(end - 1e-9, start, end).1.abs() < 1e-12);
    }

    #[test]
    fn dihedral_of_a_known_geometry() {
        // Cis (0°), trans (180°) and 90° dihedrals.
        let b1 = [1.0, 0.0, 0.0];
        let b2 = [0.0, 1.0, 0.0];
        let (cis, ..) = cos_dihedral(b1, b2, [-1.0, 0.0, 0.0]);
        assert!((cis - 1.0).abs() < 1e-15);
        let (trans, ..) = cos_dihedral(b1, b2, [1.0, 0.0, 0.0]);
        assert!((trans + 1.0).abs() < 1e-15);
        let (right, ..) = cos_dihedral(b1, b2, [0.0, 0.0, 1.0]);
        assert!(right.abs() < 1e-15);
    }
}
