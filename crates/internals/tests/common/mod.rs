//! Shared helpers of the internals tests: finite differences, rotations, data.

#![allow(dead_code)]

use atoms::{Cell, Structure};
use curvhop_internals::{Geometry, InternalsError, Primitive};
use proptest::prelude::*;

/// Finite-difference step in Å.
pub const H: f64 = 1e-5;

/// A bundled structure from the workspace's `tests/data`.
pub fn bundled(name: &str) -> Structure {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(name);
    match atoms::io::read_first(&path) {
        Ok(s) => s,
        Err(error) => panic!("{error}"),
    }
}

/// A gas-phase structure from symbols and positions.
pub fn molecule(symbols: &[&str], positions: &[[f64; 3]]) -> Structure {
    let numbers = symbols
        .iter()
        .map(|s| atoms::elements::by_symbol(s).map_or(0, |e| e.number))
        .collect();
    Structure::new(numbers, positions.to_vec())
}

pub fn fail(error: InternalsError) -> TestCaseError {
    TestCaseError::fail(error.to_string())
}

/// Check the analytic B row of `p` against central differences of its value,
/// for every Cartesian component of every atom (zero outside the primitive).
pub fn check_derivative(
    p: &Primitive,
    positions: &[[f64; 3]],
    cell: Option<&Cell>,
    tolerance: f64,
) -> Result<(), TestCaseError> {
    let n = positions.len();
    let geometry = Geometry::new(positions, cell);
    let gradient = p.gradient(&geometry).map_err(fail)?;
    let value = p.value(&geometry).map_err(fail)?;
    prop_assert!((gradient.value - value).abs() < 1e-12);
    let mut row = vec![0.0; 3 * n];
    gradient.add_to_row(&mut row).map_err(fail)?;
    let mut moved = positions.to_vec();
    for atom in 0..n {
        for c in 0..3 {
            moved[atom][c] = positions[atom][c] + H;
            let plus = p.value(&Geometry::new(&moved, cell)).map_err(fail)?;
            moved[atom][c] = positions[atom][c] - H;
            let minus = p.value(&Geometry::new(&moved, cell)).map_err(fail)?;
            moved[atom][c] = positions[atom][c];
            let numeric = p.difference(plus, minus) / (2.0 * H);
            let analytic = row[3 * atom + c];
            prop_assert!(
                (analytic - numeric).abs() <= tolerance * (1.0 + numeric.abs()),
                "{:?}: atom {atom} axis {c}: analytic {analytic} vs numeric {numeric}",
                p.kind()
            );
        }
    }
    Ok(())
}

/// A rotation matrix from a quaternion (need not be normalized).
pub fn rotation(q: [f64; 4]) -> [[f64; 3]; 3] {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let [w, x, y, z] = q.map(|v| v / n);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

pub fn rotate(r: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2])
}

/// A random rotation: a quaternion bounded away from zero.
pub fn rotations() -> impl Strategy<Value = [[f64; 3]; 3]> {
    prop::array::uniform4(-1.0f64..1.0)
        .prop_filter("quaternion too short", |q| {
            q.iter().map(|x| x * x).sum::<f64>() > 0.05
        })
        .prop_map(rotation)
}

pub fn point(range: f64) -> impl Strategy<Value = [f64; 3]> {
    prop::array::uniform3(-range..range)
}

pub use atoms::vector::{norm, sub};

/// The angle a–b–c in rad.
pub fn angle(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    let u = sub(a, b);
    let v = sub(c, b);
    let cross = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    norm(cross).atan2(u[0] * v[0] + u[1] * v[1] + u[2] * v[2])
}

/// Number of singular values of `b` above `relative` × the largest.
pub fn rank(b: &faer::Mat<f64>, relative: f64) -> usize {
    let values = match b.singular_values() {
        Ok(v) => v,
        Err(error) => panic!("SVD failed: {error:?}"),
    };
    let largest = values.iter().copied().fold(0.0, f64::max);
    values.iter().filter(|&&s| s > relative * largest).count()
}
