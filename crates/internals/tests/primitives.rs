//! Every primitive's analytic derivative against central finite differences
//! over random non-degenerate geometries, and invariance of values (B rotated)
//! under rigid rotations and translations.

mod common;

use common::*;
use curvhop_internals::{
    Bend, Geometry, LinearBend, OutOfPlane, Primitive, Site, Stretch, Torsion, wrap_angle,
};
use proptest::prelude::*;

const DEG: f64 = std::f64::consts::PI / 180.0;
const FD_TOLERANCE: f64 = 1e-6;

fn sites<const K: usize>() -> [Site; K] {
    std::array::from_fn(Site::atom)
}

fn stretch() -> Primitive {
    let [a, b] = sites();
    Stretch::new(a, b).into()
}

fn bend() -> Primitive {
    let [a, b, c] = sites();
    Bend::new(a, b, c).into()
}

fn torsion() -> Primitive {
    let [i, j, k, l] = sites();
    Torsion::new(i, j, k, l).into()
}

fn out_of_plane() -> Primitive {
    let [a, b, c, d] = sites();
    OutOfPlane::new(a, b, c, d).into()
}

fn linear_with_atom(axis: u8) -> Primitive {
    let [a, b, c, d] = sites();
    LinearBend::with_reference_atom(a, b, c, axis, d).into()
}

fn linear_with_direction(axis: u8, direction: [f64; 3]) -> Primitive {
    let [a, b, c] = sites();
    LinearBend::with_direction(a, b, c, axis, direction).into()
}

/// Bonded-looking chains: consecutive atoms 0.5–3 Å apart.
fn chain(n: usize) -> impl Strategy<Value = Vec<[f64; 3]>> {
    prop::collection::vec(point(2.0), n)
}

fn arms_ok(p: &[[f64; 3]], pairs: &[(usize, usize)]) -> bool {
    pairs.iter().all(|&(a, b)| norm(sub(p[a], p[b])) > 0.5)
}

/// A near-linear a–b–c (angle ≥ ~160°) with a reference atom d well off its axis.
fn near_linear() -> impl Strategy<Value = Vec<[f64; 3]>> {
    (
        point(1.0),
        0.9f64..1.6,
        0.9f64..1.6,
        point(0.15),
        point(0.15),
        point(2.0),
        point(3.0),
    )
        .prop_filter_map(
            "degenerate near-linear geometry",
            |(dir, la, lc, db, dc, d, shift)| {
                let length = norm(dir);
                if length < 0.3 {
                    return None;
                }
                let e = dir.map(|x| x / length);
                let a = std::array::from_fn(|k| shift[k] - la * e[k]);
                let b = std::array::from_fn(|k| shift[k] + db[k]);
                let c = std::array::from_fn(|k| shift[k] + lc * e[k] + dc[k]);
                let p = sub(d, b);
                let along = p[0] * e[0] + p[1] * e[1] + p[2] * e[2];
                let off = norm([
                    p[0] - along * e[0],
                    p[1] - along * e[1],
                    p[2] - along * e[2],
                ]);
                (norm(p) > 0.5 && off > 0.3 * norm(p)).then_some(vec![a, b, c, d])
            },
        )
}

proptest! {
    #[test]
    fn stretch_derivative(p in chain(2)) {
        prop_assume!(arms_ok(&p, &[(0, 1)]));
        check_derivative(&stretch(), &p, None, FD_TOLERANCE)?;
    }

    #[test]
    fn bend_derivative(p in chain(3)) {
        prop_assume!(arms_ok(&p, &[(0, 1), (1, 2)]));
        let theta = angle(p[0], p[1], p[2]);
        // Reject near-collinear triples, where the bend has no derivative.
        prop_assume!(theta > 10.0 * DEG && theta < 170.0 * DEG);
        check_derivative(&bend(), &p, None, FD_TOLERANCE)?;
    }

    #[test]
    fn torsion_derivative(p in chain(4)) {
        prop_assume!(arms_ok(&p, &[(0, 1), (1, 2), (2, 3)]));
        for (a, b, c) in [(0, 1, 2), (1, 2, 3)] {
            let theta = angle(p[a], p[b], p[c]);
            prop_assume!(theta > 15.0 * DEG && theta < 165.0 * DEG);
        }
        check_derivative(&torsion(), &p, None, FD_TOLERANCE)?;
        let value = torsion().value(&Geometry::new(&p, None)).map_err(fail)?;
        prop_assert!(value > -std::f64::consts::PI && value <= std::f64::consts::PI);
    }

    #[test]
    fn out_of_plane_derivative(p in chain(4)) {
        prop_assume!(arms_ok(&p, &[(0, 1), (2, 1), (3, 1)]));
        let plane = angle(p[2], p[1], p[3]);
        prop_assume!(plane > 20.0 * DEG && plane < 160.0 * DEG);
        let gamma = out_of_plane().value(&Geometry::new(&p, None)).map_err(fail)?;
        prop_assume!(gamma.abs() < 70.0 * DEG);
        check_derivative(&out_of_plane(), &p, None, FD_TOLERANCE)?;
    }

    #[test]
    fn linear_bend_derivatives_with_reference_atom(p in near_linear()) {
        for axis in [0, 1] {
            check_derivative(&linear_with_atom(axis), &p, None, FD_TOLERANCE)?;
        }
    }

    #[test]
    fn linear_bend_derivatives_with_direction(p in near_linear(), direction in point(1.0)) {
        let e = sub(p[2], p[0]);
        let along = (e[0] * direction[0] + e[1] * direction[1] + e[2] * direction[2]) / norm(e);
        prop_assume!(norm(direction) > 0.3 && along.abs() < 0.9 * norm(direction));
        for axis in [0, 1] {
            check_derivative(&linear_with_direction(axis, direction), &p[..3], None, FD_TOLERANCE)?;
        }
    }

    /// Near 180° the pair stays finite, its rows are independent (orthogonal
    /// at linearity) and together it measures the deviation from linearity.
    #[test]
    fn linear_bend_pair_is_well_defined_near_180_degrees(
        p in near_linear(),
        squeeze in 0.0f64..1.0,
    ) {
        // Move b towards the a–c line so that the angle spans 175°–180°.
        let mut p = p;
        let middle: [f64; 3] = std::array::from_fn(|k| {
            let t = norm(sub(p[1], p[0])) / (norm(sub(p[1], p[0])) + norm(sub(p[2], p[1])));
            p[0][k] + t * (p[2][k] - p[0][k])
        });
        p[1] = std::array::from_fn(|k| middle[k] + squeeze * 0.3 * (p[1][k] - middle[k]));
        let theta = angle(p[0], p[1], p[2]);
        prop_assume!(theta > 175.0 * DEG);
        let geometry = Geometry::new(&p, None);
        let mut rows = [vec![0.0; 12], vec![0.0; 12]];
        let mut values = [0.0; 2];
        for axis in 0..2 {
            values[axis] = linear_with_atom(axis as u8)
                .add_to_row(&geometry, &mut rows[axis])
                .map_err(fail)?;
            prop_assert!(values[axis].is_finite());
            check_derivative(&linear_with_atom(axis as u8), &p, None, FD_TOLERANCE)?;
        }
        let dot: f64 = rows[0].iter().zip(&rows[1]).map(|(x, y)| x * y).sum();
        let n0 = rows[0].iter().map(|x| x * x).sum::<f64>().sqrt();
        let n1 = rows[1].iter().map(|x| x * x).sum::<f64>().sqrt();
        prop_assert!(n0 > 0.1 && n1 > 0.1);
        prop_assert!((dot / (n0 * n1)).abs() < 0.2, "rows nearly parallel: {}", dot / (n0 * n1));
        let deviation = std::f64::consts::PI - theta;
        let measured = values[0].hypot(values[1]);
        prop_assert!((measured - deviation).abs() <= 0.02 * deviation + 1e-9,
            "pair measures {measured}, deviation {deviation}");
    }

    #[test]
    fn values_invariant_and_b_rotated_under_rigid_motion(
        p in chain(4),
        r in rotations(),
        t in point(5.0),
        direction in point(1.0),
    ) {
        prop_assume!(arms_ok(&p, &[(0, 1), (1, 2), (2, 3), (3, 1), (0, 2)]));
        for (a, b, c) in [(0, 1, 2), (1, 2, 3), (2, 1, 3)] {
            let theta = angle(p[a], p[b], p[c]);
            prop_assume!(theta > 15.0 * DEG && theta < 165.0 * DEG);
        }
        prop_assume!(norm(direction) > 0.3);
        let moved: Vec<[f64; 3]> = p
            .iter()
            .map(|&x| {
                let y = rotate(&r, x);
                [y[0] + t[0], y[1] + t[1], y[2] + t[2]]
            })
            .collect();
        let before = Geometry::new(&p, None);
        let after = Geometry::new(&moved, None);
        let pairs = [
            (stretch(), stretch()),
            (bend(), bend()),
            (torsion(), torsion()),
            (out_of_plane(), out_of_plane()),
            (linear_with_atom(0), linear_with_atom(0)),
            (linear_with_atom(1), linear_with_atom(1)),
            // A lab-frame reference turns with the molecule only if rotated too.
            (linear_with_direction(0, direction), linear_with_direction(0, rotate(&r, direction))),
            (linear_with_direction(1, direction), linear_with_direction(1, rotate(&r, direction))),
        ];
        for (original, turned) in pairs {
            let Ok(g0) = original.gradient(&before) else {
                // Out-of-plane or linear bends may be degenerate for some draws.
                continue;
            };
            let g1 = turned.gradient(&after).map_err(fail)?;
            prop_assert!(
                original.difference(g1.value, g0.value).abs() < 1e-9,
                "{:?}: {} vs {}", original.kind(), g0.value, g1.value
            );
            for ((s0, v0), (s1, v1)) in g0.terms().zip(g1.terms()) {
                prop_assert_eq!(s0, s1);
                let expected = rotate(&r, v0);
                for k in 0..3 {
                    prop_assert!((expected[k] - v1[k]).abs() < 1e-8 * (1.0 + v0[k].abs()));
                }
            }
        }
    }
}

#[test]
fn torsion_sign_follows_iupac() -> Result<(), curvhop_internals::InternalsError> {
    // Looking from j (origin) to k (+z), l turned by +60° counterclockwise
    // in the xy plane seen from +z is clockwise seen from j: positive.
    let phi = 60f64.to_radians();
    let p = [
        [1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 1.5],
        [phi.cos(), phi.sin(), 1.5],
    ];
    let value = torsion().value(&Geometry::new(&p, None))?;
    assert!((value - phi).abs() < 1e-12, "{value}");
    let trans = [
        [1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 1.5],
        [-1.0, 0.0, 1.5],
    ];
    let value = torsion().value(&Geometry::new(&trans, None))?;
    assert_eq!(value, std::f64::consts::PI, "trans is +π, never −π");
    Ok(())
}

#[test]
fn canonical_order_makes_reversed_primitives_equal() {
    let [a, b, c, d] = sites::<4>();
    assert_eq!(Stretch::new(a, b), Stretch::new(b, a));
    assert_eq!(Bend::new(a, b, c), Bend::new(c, b, a));
    assert_eq!(Torsion::new(a, b, c, d), Torsion::new(d, c, b, a));
    assert_eq!(OutOfPlane::new(a, b, c, d), OutOfPlane::new(a, b, d, c));
    assert_ne!(Bend::new(a, b, c), Bend::new(b, a, c));
    // Periodic images: the same bond seen from either end.
    let image = Site::image(1, [1, 0, -1]);
    assert_eq!(
        Stretch::new(Site::atom(0), image),
        Stretch::new(Site::atom(1), Site::image(0, [-1, 0, 1]))
    );
    assert_ne!(Stretch::new(Site::atom(0), image), Stretch::new(a, b));
}

#[test]
fn wrap_angle_maps_into_half_open_interval() {
    use std::f64::consts::PI;
    assert!((wrap_angle(2.0 * PI - 0.1) + 0.1).abs() < 1e-12);
    assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
    assert!((wrap_angle(PI) - PI).abs() < 1e-12);
    assert!((wrap_angle(-3.0 * PI + 0.2) - (-PI + 0.2)).abs() < 1e-12);
    let t = torsion();
    assert!((t.difference(PI - 0.1, -PI + 0.1) + 0.2).abs() < 1e-12);
    assert!((stretch().difference(1.5, 1.2) - 0.3).abs() < 1e-12);
}

#[test]
fn degenerate_geometries_are_errors_not_nan() {
    let collinear = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [2.0, 0.0, 0.0],
        [3.0, 1.0, 0.0],
    ];
    let g = Geometry::new(&collinear, None);
    assert!(matches!(
        torsion().value(&g),
        Err(curvhop_internals::InternalsError::Degenerate { .. })
    ));
    // A bend at exactly 180° has a value but no derivative.
    assert!((bend().value(&g).unwrap_or(0.0) - std::f64::consts::PI).abs() < 1e-12);
    assert!(bend().gradient(&g).is_err());
    let same = [[0.5, 0.0, 0.0], [0.5, 0.0, 0.0]];
    let error = stretch().value(&Geometry::new(&same, None));
    assert!(
        matches!(
            error,
            Err(curvhop_internals::InternalsError::Degenerate {
                reason: curvhop_internals::Degeneracy::CoincidentAtoms { .. },
                ..
            })
        ),
        "{error:?}"
    );
    // Reference atom on the axis of the linear bend.
    let on_axis = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [2.0, 0.0, 0.0],
        [3.0, 0.0, 0.0],
    ];
    assert!(
        linear_with_atom(0)
            .value(&Geometry::new(&on_axis, None))
            .is_err()
    );
    // An atom index beyond the geometry.
    assert!(torsion().value(&Geometry::new(&same, None)).is_err());
}
