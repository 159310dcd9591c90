//! Whole molecules under periodic boundaries, principal axes and the
//! rigid-body displacement modes of a set of atoms.

use atoms::Structure;
use atoms::vector::{cross, norm};
use faer::{Mat, Side};
use internals::Connectivity;

use crate::error::DicError;

/// Lattice offsets (Å) that make `atoms` whole: position + offset, for each
/// atom of `atoms` in order, places every bonded pair at its bonded image.
///
/// The offsets follow the bonds (covalent and auxiliary) breadth-first from
/// the first atom of each connected piece; pieces that no bond joins are
/// placed by the minimum image of their first atom relative to the first
/// atom of the set. Without periodicity every offset is zero.
pub fn whole_offsets(
    structure: &Structure,
    connectivity: &Connectivity,
    atoms: &[usize],
) -> Result<Vec<[f64; 3]>, DicError> {
    let n = structure.len();
    let mut offsets = vec![[0.0; 3]; atoms.len()];
    let (Some(cell), true) = (structure.cell, structure.is_periodic()) else {
        return Ok(offsets);
    };
    let lattice = cell.vectors();
    let shift_vector = |s: [i32; 3]| -> [f64; 3] {
        std::array::from_fn(|k| {
            f64::from(s[0]) * lattice[0][k]
                + f64::from(s[1]) * lattice[1][k]
                + f64::from(s[2]) * lattice[2][k]
        })
    };
    let mut local = vec![usize::MAX; n];
    for (l, &a) in atoms.iter().enumerate() {
        local[a] = l;
    }
    let mut placed = vec![false; atoms.len()];
    let mut queue = std::collections::VecDeque::new();
    for start in 0..atoms.len() {
        if placed[start] {
            continue;
        }
        if start > 0 {
            // A piece no bond reaches: its minimum image next to the first atom.
            let d = structure.displacement(atoms[0], atoms[start])?;
            let p0 = structure.positions[atoms[0]];
            let ps = structure.positions[atoms[start]];
            offsets[start] = std::array::from_fn(|k| p0[k] + offsets[0][k] + d[k] - ps[k]);
        }
        placed[start] = true;
        queue.push_back(start);
        while let Some(l) = queue.pop_front() {
            for site in connectivity.neighbours(atoms[l]) {
                let m = local.get(site.atom).copied().unwrap_or(usize::MAX);
                if m == usize::MAX || placed[m] {
                    continue;
                }
                let s = shift_vector(site.shift);
                offsets[m] = std::array::from_fn(|k| offsets[l][k] + s[k]);
                placed[m] = true;
                queue.push_back(m);
            }
        }
    }
    Ok(offsets)
}

/// Mass-weighted centre of `positions` (Å), masses in amu.
pub fn centre_of_mass(positions: &[[f64; 3]], masses: &[f64]) -> [f64; 3] {
    atoms::vector::centre_of_mass(positions.iter().copied().zip(masses.iter().copied()))
}

/// The principal axis of `positions` about their centre of mass: the unit
/// vector along which the mass is spread most (the axis of a linear molecule).
pub fn principal_axis(positions: &[[f64; 3]], masses: &[f64]) -> Result<[f64; 3], DicError> {
    let c = centre_of_mass(positions, masses);
    let spread = Mat::<f64>::from_fn(3, 3, |a, b| {
        positions
            .iter()
            .zip(masses)
            .map(|(p, &m)| m * (p[a] - c[a]) * (p[b] - c[b]))
            .sum()
    });
    let evd = spread
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| DicError::Decomposition {
            what: "eigendecomposition",
            size: 3,
        })?;
    let u = evd.U();
    let axis = [u[(0, 2)], u[(1, 2)], u[(2, 2)]];
    // A deterministic sign: the first clearly non-zero component positive.
    let sign = axis
        .iter()
        .find(|x| x.abs() > 1e-8)
        .map_or(1.0, |x| x.signum());
    Ok(axis.map(|x| sign * x))
}

/// Two unit vectors that complete `axis` to a right-handed orthonormal frame (a, b, axis).
pub fn perpendicular_pair(axis: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    // The Cartesian direction least aligned with the axis seeds the frame.
    let k = (0..3)
        .min_by(|&x, &y| axis[x].abs().total_cmp(&axis[y].abs()))
        .unwrap_or(0);
    let mut seed = [0.0; 3];
    seed[k] = 1.0;
    let a = cross(seed, axis);
    let length = norm(a);
    let a = a.map(|x| x / length);
    let b = cross(axis, a);
    (a, b)
}

/// Orthonormal rigid-body displacement modes of `positions` (3n × r): three
/// translations and the rotations about the centre — three, or two for a
/// linear set (none about its axis), none for a single atom.
pub fn rigid_modes(positions: &[[f64; 3]], linear_axis: Option<[f64; 3]>) -> Mat<f64> {
    let n = positions.len();
    let mut c = [0.0; 3];
    for p in positions {
        for k in 0..3 {
            c[k] += p[k] / n as f64;
        }
    }
    let mut candidates: Vec<Vec<f64>> = Vec::with_capacity(6);
    for k in 0..3 {
        let mut t = vec![0.0; 3 * n];
        for i in 0..n {
            t[3 * i + k] = 1.0;
        }
        candidates.push(t);
    }
    if n > 1 {
        let axes: Vec<[f64; 3]> = match linear_axis {
            Some(axis) => {
                let (a, b) = perpendicular_pair(axis);
                vec![a, b]
            }
            None => vec![[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        };
        for omega in axes {
            let mut r = vec![0.0; 3 * n];
            for (i, p) in positions.iter().enumerate() {
                let d = cross(omega, [p[0] - c[0], p[1] - c[1], p[2] - c[2]]);
                r[3 * i..3 * i + 3].copy_from_slice(&d);
            }
            candidates.push(r);
        }
    }
    // Modified Gram-Schmidt, twice for orthogonality to round-off; a mode
    // that vanishes (rotation of collinear atoms about their line) is dropped.
    let scale = candidates
        .iter()
        .map(|v| dot_n(v, v).sqrt())
        .fold(0.0, f64::max);
    let mut kept: Vec<Vec<f64>> = Vec::new();
    for mut v in candidates {
        for _ in 0..2 {
            for u in &kept {
                let p = dot_n(u, &v);
                for (x, y) in v.iter_mut().zip(u) {
                    *x -= p * y;
                }
            }
        }
        let length = dot_n(&v, &v).sqrt();
        if length > 1e-6 * scale {
            kept.push(v.into_iter().map(|x| x / length).collect());
        }
    }
    Mat::from_fn(3 * n, kept.len(), |i, j| kept[j][i])
}

fn dot_n(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use atoms::vector::dot;

    #[test]
    fn rigid_modes_are_orthonormal_and_count_six_five_three() {
        let water = [[0.0, 0.0, 0.0], [0.96, 0.0, 0.0], [-0.24, 0.93, 0.0]];
        let co2 = [[0.0, 0.0, -1.16], [0.0, 0.0, 0.0], [0.0, 0.0, 1.16]];
        type Case<'a> = (&'a [[f64; 3]], Option<[f64; 3]>, usize);
        let cases: [Case; 3] = [
            (&water, None, 6),
            (&co2, Some([0.0, 0.0, 1.0]), 5),
            (&co2[..1], None, 3),
        ];
        for (positions, axis, count) in cases {
            let r = rigid_modes(positions, axis);
            assert_eq!(r.ncols(), count);
            let overlap = r.transpose() * &r;
            for i in 0..count {
                for j in 0..count {
                    let expected = if i == j { 1.0 } else { 0.0 };
                    assert_relative_eq!(overlap[(i, j)], expected, epsilon = 1e-12);
                }
            }
        }
    }

    #[test]
    fn principal_axis_of_a_rod_and_a_right_handed_frame() -> Result<(), DicError> {
        let rod = [[1.0, 1.0, 1.0], [2.0, 2.0, 2.0], [4.0, 4.0, 4.0]];
        let axis = principal_axis(&rod, &[1.0, 2.0, 3.0])?;
        let s = 1.0 / 3f64.sqrt();
        for k in 0..3 {
            assert_relative_eq!(axis[k], s, epsilon = 1e-10);
        }
        let (a, b) = perpendicular_pair(axis);
        let c = cross(a, b);
        for k in 0..3 {
            assert_relative_eq!(c[k], axis[k], epsilon = 1e-12);
        }
        assert_relative_eq!(dot(a, axis), 0.0, epsilon = 1e-12);
        Ok(())
    }
}
