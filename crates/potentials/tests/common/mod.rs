//! Helpers shared by the potentials' tests: finite differences, rigid motions,
//! cluster geometries and a plain steepest-descent relaxation.
#![allow(dead_code)]

use atoms::Structure;
use curvhop_potentials::{Potential, PotentialError};

/// Largest |F_analytic + dE/dx| over all atoms and axes, with dE/dx from
/// central differences of step `h` (Å), and the largest |F| for scale.
pub fn force_error(
    potential: &dyn Potential,
    structure: &Structure,
    h: f64,
) -> Result<(f64, f64), PotentialError> {
    let mut forces = vec![[0.0; 3]; structure.len()];
    potential.energy_forces(structure, &mut forces)?;
    let mut displaced = structure.clone();
    let mut worst: f64 = 0.0;
    let mut largest: f64 = 0.0;
    for i in 0..structure.len() {
        for k in 0..3 {
            let x = structure.positions[i][k];
            displaced.positions[i][k] = x + h;
            let plus = potential.energy(&displaced)?;
            displaced.positions[i][k] = x - h;
            let minus = potential.energy(&displaced)?;
            displaced.positions[i][k] = x;
            let gradient = (plus - minus) / (2.0 * h);
            worst = worst.max((forces[i][k] + gradient).abs());
            largest = largest.max(forces[i][k].abs());
        }
    }
    Ok((worst, largest))
}

/// The rotation matrix for Euler angles (z, y, z) in radians.
pub fn rotation(alpha: f64, beta: f64, gamma: f64) -> [[f64; 3]; 3] {
    let rz = |t: f64| {
        [
            [t.cos(), -t.sin(), 0.0],
            [t.sin(), t.cos(), 0.0],
            [0.0, 0.0, 1.0],
        ]
    };
    let ry = |t: f64| {
        [
            [t.cos(), 0.0, t.sin()],
            [0.0, 1.0, 0.0],
            [-t.sin(), 0.0, t.cos()],
        ]
    };
    multiply(multiply(rz(alpha), ry(beta)), rz(gamma))
}

fn multiply(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            for k in 0..3 {
                c[i][j] += a[i][k] * b[k][j];
            }
        }
    }
    c
}

/// `v` rotated by `r`.
pub fn rotate(r: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2])
}

/// `structure` rotated rigidly by `r` (cell too) and translated by `t` (Å).
pub fn moved(structure: &Structure, r: &[[f64; 3]; 3], t: [f64; 3]) -> Structure {
    let mut s = structure.clone();
    for p in &mut s.positions {
        let q = rotate(r, *p);
        *p = [q[0] + t[0], q[1] + t[1], q[2] + t[2]];
    }
    if let Some(cell) = &mut s.cell {
        *cell = atoms::Cell::new(cell.vectors().map(|v| rotate(r, v)));
    }
    s
}

/// Relax by steepest descent with an adaptive step until the largest force
/// component is below `fmax`; the relaxed structure and its energy.
pub fn steepest_descent(
    potential: &dyn Potential,
    start: &Structure,
    fmax: f64,
    max_steps: usize,
) -> Result<(Structure, f64), PotentialError> {
    let mut s = start.clone();
    let mut forces = vec![[0.0; 3]; s.len()];
    let mut energy = potential.energy_forces(&s, &mut forces)?;
    let mut step = 1e-3;
    for _ in 0..max_steps {
        let largest = forces.iter().flatten().fold(0.0f64, |m, f| m.max(f.abs()));
        if largest < fmax {
            return Ok((s, energy));
        }
        let mut trial = s.clone();
        for (p, f) in trial.positions.iter_mut().zip(&forces) {
            for k in 0..3 {
                p[k] += step * f[k];
            }
        }
        let mut trial_forces = vec![[0.0; 3]; s.len()];
        let trial_energy = potential.energy_forces(&trial, &mut trial_forces)?;
        if trial_energy <= energy {
            s = trial;
            energy = trial_energy;
            forces = trial_forces;
            step *= 1.2;
        } else {
            step *= 0.5;
        }
    }
    Err(PotentialError::Engine {
        model: potential.name().into(),
        message: format!("steepest descent did not converge in {max_steps} steps"),
    })
}

/// A Mackay icosahedron of `shells` shells around a central atom (13, 55, 147 …
/// atoms), nearest-neighbour distance along the edges `spacing`.
pub fn mackay_icosahedron(shells: usize, spacing: f64) -> Vec<[f64; 3]> {
    let phi = (1.0 + 5f64.sqrt()) / 2.0;
    let mut vertices = Vec::new();
    for a in [-1.0, 1.0] {
        for b in [-phi, phi] {
            vertices.push([0.0, a, b]);
            vertices.push([a, b, 0.0]);
            vertices.push([b, 0.0, a]);
        }
    }
    // Edge length of this icosahedron is 2.
    let distance = |p: [f64; 3], q: [f64; 3]| {
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    let adjacent = |a: usize, b: usize| (distance(vertices[a], vertices[b]) - 2.0).abs() < 1e-9;
    let mut faces = Vec::new();
    for a in 0..12 {
        for b in a + 1..12 {
            for c in b + 1..12 {
                if adjacent(a, b) && adjacent(b, c) && adjacent(a, c) {
                    faces.push([a, b, c]);
                }
            }
        }
    }
    assert_eq!(faces.len(), 20);
    let mut points = vec![[0.0; 3]];
    for n in 1..=shells {
        for face in &faces {
            for i in 0..=n {
                for j in 0..=n - i {
                    let k = n - i - j;
                    let p: [f64; 3] = std::array::from_fn(|x| {
                        (i as f64 * vertices[face[0]][x]
                            + j as f64 * vertices[face[1]][x]
                            + k as f64 * vertices[face[2]][x])
                            * spacing
                            / 2.0
                    });
                    if points.iter().all(|q| distance(*q, p) > 1e-6 * spacing) {
                        points.push(p);
                    }
                }
            }
        }
    }
    points
}

/// The 38-atom fcc truncated octahedron (LJ38's global minimum motif):
/// the fcc sites within √5 half-lattice-constants of an octahedral hole,
/// nearest-neighbour distance `spacing`.
pub fn truncated_octahedron_38(spacing: f64) -> Vec<[f64; 3]> {
    // In units of half the cubic lattice constant, fcc sites are the integer
    // points with even coordinate sum; relative to the octahedral hole at
    // (1, 0, 0) they are the points with odd sum. Their nn distance is √2.
    let mut points = Vec::new();
    for x in -2i32..=2 {
        for y in -2i32..=2 {
            for z in -2i32..=2 {
                if (x + y + z).rem_euclid(2) == 1 && x * x + y * y + z * z <= 5 {
                    let scale = spacing / 2f64.sqrt();
                    points.push([x as f64 * scale, y as f64 * scale, z as f64 * scale]);
                }
            }
        }
    }
    points
}

/// The path of a file in the repository's `tests/data`.
pub fn data_path(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(name)
}

/// A minimal extended XYZ reader for the bundled test data (first frame;
/// Lattice, pbc and the species and pos columns only), so that these tests
/// do not depend on the `atoms` reader.
pub fn read_test_extxyz(name: &str) -> Structure {
    let text = match std::fs::read_to_string(data_path(name)) {
        Ok(text) => text,
        Err(error) => panic!("{name}: {error}"),
    };
    let mut lines = text.lines();
    let n: usize = lines
        .next()
        .and_then(|l| l.trim().parse().ok())
        .unwrap_or(0);
    let comment = lines.next().unwrap_or("");
    let quoted = |key: &str| -> Option<String> {
        let start = comment.find(&format!("{key}=\""))? + key.len() + 2;
        let end = comment[start..].find('"')? + start;
        Some(comment[start..end].to_string())
    };
    let mut numbers = Vec::new();
    let mut positions = Vec::new();
    for line in lines.take(n) {
        let fields: Vec<&str> = line.split_whitespace().collect();
        let number = atoms::elements::by_symbol(fields[0]).map_or(0, |e| e.number);
        numbers.push(number);
        positions.push(std::array::from_fn(|k| {
            fields[1 + k].parse().unwrap_or(f64::NAN)
        }));
    }
    let mut s = Structure::new(numbers, positions);
    if let Some(lattice) = quoted("Lattice") {
        let v: Vec<f64> = lattice
            .split_whitespace()
            .filter_map(|x| x.parse().ok())
            .collect();
        let cell = atoms::Cell::new([[v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]]);
        let pbc = quoted("pbc").map_or([true; 3], |p| {
            let flags: Vec<bool> = p.split_whitespace().map(|f| f.starts_with('T')).collect();
            [flags[0], flags[1], flags[2]]
        });
        s = s.with_cell(cell, pbc);
    }
    s
}
