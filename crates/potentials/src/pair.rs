//! The machinery shared by radial pair potentials (Lennard-Jones, Morse):
//! a direct O(N²) loop for small clusters, cell-list neighbours beyond.

use std::cell::RefCell;

use atoms::Structure;

use atoms::VerletList;

use crate::{PotentialError, check_buffer};

/// Below this many atoms a non-periodic structure with a cutoff is summed by
/// the direct double loop over all pairs; from here on the Verlet list.
///
/// Measured on LJ clusters at liquid density (cubic lattice, spacing 1.1 σ,
/// cutoff 2.5 σ; `cargo xtask bench potentials`, rows "crossover"): the
/// direct loop takes 5.3 µs at 64 atoms and 15 µs at 125, the reused Verlet
/// list 5.7 µs and 13 µs, building the list 13 µs and 39 µs. A relaxation
/// reuses its list for many steps, so the list wins from about 150 atoms.
pub const DIRECT_LOOP_LIMIT: usize = 150;

thread_local! {
    static NEIGHBOURS: RefCell<VerletList> = RefCell::new(VerletList::default());
    static DIRECT: RefCell<Columns> = RefCell::new(Columns::default());
}

/// Pairs the direct loop handles side by side. The partial sums are kept per
/// lane and added in a fixed order at the end, so the result does not depend
/// on the instruction set the loop is compiled for (SSE2 or AVX: the same
/// additions in the same order, no fused multiply-add).
pub(crate) const LANES: usize = 4;

/// Positions and forces as columns (x, y, z apart), so that the inner loop
/// over j reads and writes contiguous memory and vectorizes.
#[derive(Default)]
struct Columns {
    x: [Vec<f64>; 3],
    f: [Vec<f64>; 3],
}

/// `LANES` values from a slice of exactly that length.
#[inline(always)]
fn lanes(values: &[f64]) -> [f64; LANES] {
    std::array::from_fn(|l| values[l])
}

/// The direct double loop with forces: energy returned, forces (eV/Å) into
/// `forces`; on a CPU with AVX2 the same loop compiled for it (four lanes in
/// one instruction instead of two, the same result to the bit).
fn direct_with_forces<F: PairFunction>(
    function: &F,
    positions: &[[f64; 3]],
    cutoff2: f64,
    forces: &mut [[f64; 3]],
    columns: &mut Columns,
) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        #[allow(unsafe_code)]
        // SAFETY: the CPU has AVX2, the only feature the function enables.
        return unsafe { direct_with_forces_avx2(function, positions, cutoff2, forces, columns) };
    }
    direct_with_forces_lanes(function, positions, cutoff2, forces, columns)
}

/// [`direct_with_forces_lanes`] compiled with AVX2 enabled.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn direct_with_forces_avx2<F: PairFunction>(
    function: &F,
    positions: &[[f64; 3]],
    cutoff2: f64,
    forces: &mut [[f64; 3]],
    columns: &mut Columns,
) -> f64 {
    direct_with_forces_lanes(function, positions, cutoff2, forces, columns)
}

/// The direct double loop in [`LANES`] lanes, for any instruction set.
#[inline(always)]
fn direct_with_forces_lanes<F: PairFunction>(
    function: &F,
    positions: &[[f64; 3]],
    cutoff2: f64,
    forces: &mut [[f64; 3]],
    columns: &mut Columns,
) -> f64 {
    let n = positions.len();
    for k in 0..3 {
        columns.x[k].clear();
        columns.x[k].extend(positions.iter().map(|p| p[k]));
        columns.f[k].clear();
        columns.f[k].resize(n, 0.0);
    }
    let [x, y, z] = &columns.x;
    let [fx, fy, fz] = &mut columns.f;
    let mut energy = [0.0; LANES];
    for i in 0..n {
        let (xi, yi, zi) = (x[i], y[i], z[i]);
        let mut fi = [[0.0; LANES]; 3];
        let start = i + 1;
        let whole = start + (n - start) / LANES * LANES;
        for j0 in (start..whole).step_by(LANES) {
            let j = j0..j0 + LANES;
            let (xj, yj, zj) = (
                lanes(&x[j.clone()]),
                lanes(&y[j.clone()]),
                lanes(&z[j.clone()]),
            );
            let d: [[f64; LANES]; 3] = [
                std::array::from_fn(|l| xj[l] - xi),
                std::array::from_fn(|l| yj[l] - yi),
                std::array::from_fn(|l| zj[l] - zi),
            ];
            let r2: [f64; LANES] =
                std::array::from_fn(|l| d[0][l] * d[0][l] + d[1][l] * d[1][l] + d[2][l] * d[2][l]);
            let (mut e, mut g) = function.evaluate_lanes(r2);
            for l in 0..LANES {
                // A select, not a branch: the lanes stay in step.
                let inside = r2[l] < cutoff2;
                e[l] = if inside { e[l] } else { 0.0 };
                g[l] = if inside { g[l] } else { 0.0 };
            }
            for l in 0..LANES {
                energy[l] += e[l];
            }
            // F_i = (dE/dr)/r · (r_j − r_i); F_j the opposite.
            for (k, column) in [&mut *fx, &mut *fy, &mut *fz].into_iter().enumerate() {
                let fj = &mut column[j.clone()];
                for l in 0..LANES {
                    fi[k][l] += g[l] * d[k][l];
                    fj[l] -= g[l] * d[k][l];
                }
            }
        }
        for j in whole..n {
            let lane = j - whole;
            let d = [x[j] - xi, y[j] - yi, z[j] - zi];
            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            if r2 >= cutoff2 {
                continue;
            }
            let (e, g) = function.evaluate(r2);
            energy[lane] += e;
            for (k, column) in [&mut *fx, &mut *fy, &mut *fz].into_iter().enumerate() {
                fi[k][lane] += g * d[k];
                column[j] -= g * d[k];
            }
        }
        let f = [&mut *fx, &mut *fy, &mut *fz];
        for (k, column) in f.into_iter().enumerate() {
            column[i] += (fi[k][0] + fi[k][1]) + (fi[k][2] + fi[k][3]);
        }
    }
    for (i, force) in forces.iter_mut().enumerate() {
        *force = [fx[i], fy[i], fz[i]];
    }
    (energy[0] + energy[1]) + (energy[2] + energy[3])
}

/// A radial pair function.
pub(crate) trait PairFunction {
    /// Energy and (dE/dr)/r at squared distance `r2` (both already shifted by
    /// the cutoff shift if there is one).
    fn evaluate(&self, r2: f64) -> (f64, f64);

    /// [`PairFunction::evaluate`] on `LANES` squared distances at once; a
    /// function overrides it with operation-by-operation array code, which
    /// the compiler turns into vector instructions (lane by lane, the same
    /// arithmetic as `evaluate`).
    #[inline(always)]
    fn evaluate_lanes(&self, r2: [f64; LANES]) -> ([f64; LANES], [f64; LANES]) {
        let mut e = [0.0; LANES];
        let mut g = [0.0; LANES];
        for l in 0..LANES {
            (e[l], g[l]) = self.evaluate(r2[l]);
        }
        (e, g)
    }
}

/// How the pair sum is done for one structure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Method {
    /// Every pair i < j, no images.
    Direct,
    /// Cell-list neighbours within the cutoff, with periodic images.
    NeighbourList,
}

/// Choose the summation for `structure` and check that the model can treat it.
pub(crate) fn method_for(
    model: &str,
    structure: &Structure,
    cutoff: Option<f64>,
    direct_limit: usize,
) -> Result<Method, PotentialError> {
    if structure.positions.len() != structure.len() {
        return Err(PotentialError::Unsupported {
            model: model.into(),
            reason: format!(
                "{} positions for {} atoms",
                structure.positions.len(),
                structure.len()
            ),
        });
    }
    match (structure.is_periodic(), cutoff) {
        (true, None) => Err(PotentialError::Unsupported {
            model: model.into(),
            reason: "a periodic structure needs a cutoff (set `cutoff`, e.g. 2.5 σ)".into(),
        }),
        (true, Some(_)) => Ok(Method::NeighbourList),
        (false, None) => Ok(Method::Direct),
        (false, Some(_)) if structure.len() < direct_limit => Ok(Method::Direct),
        (false, Some(_)) => Ok(Method::NeighbourList),
    }
}

/// Total pair energy; forces (eV/Å) into `forces` when given.
pub(crate) fn pair_sum<F: PairFunction>(
    function: &F,
    model: &str,
    structure: &Structure,
    cutoff: Option<f64>,
    method: Method,
    mut forces: Option<&mut [[f64; 3]]>,
) -> Result<f64, PotentialError> {
    if let Some(forces) = forces.as_deref_mut() {
        check_buffer(structure, forces)?;
        forces.fill([0.0; 3]);
    }
    let cutoff2 = cutoff.map_or(f64::INFINITY, |c| c * c);
    let mut energy = 0.0;
    match method {
        Method::Direct => {
            let positions = &structure.positions;
            let n = positions.len();
            match forces.as_deref_mut() {
                Some(forces) => {
                    energy = DIRECT.with(|cell| {
                        direct_with_forces(
                            function,
                            positions,
                            cutoff2,
                            forces,
                            &mut cell.borrow_mut(),
                        )
                    });
                }
                None => {
                    for i in 0..n {
                        let pi = positions[i];
                        for pj in &positions[i + 1..] {
                            let d = [pj[0] - pi[0], pj[1] - pi[1], pj[2] - pi[2]];
                            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                            if r2 < cutoff2 {
                                energy += function.evaluate(r2).0;
                            }
                        }
                    }
                }
            }
        }
        Method::NeighbourList => {
            let Some(cutoff) = cutoff else {
                return Err(PotentialError::Unsupported {
                    model: model.into(),
                    reason: "a neighbour list needs a cutoff".into(),
                });
            };
            // One list per thread: models stay plain `Copy` values, the hot
            // loop does not allocate, and the list's canonical pair order
            // keeps results independent of which thread evaluates.
            NEIGHBOURS.with(|cell| -> Result<(), PotentialError> {
                let mut list = cell.borrow_mut();
                let pairs = list.update(structure, cutoff).map_err(|error| {
                    PotentialError::Unsupported {
                        model: model.into(),
                        reason: error.to_string(),
                    }
                })?;
                let positions = &structure.positions;
                // Each unordered pair (and each atom–own-image pair) appears
                // once, which is exactly the energy per cell; an atom's force
                // from its own image cancels with the opposite image.
                for pair in pairs {
                    let (i, j) = (pair.i as usize, pair.j as usize);
                    let (pi, pj, t) = (positions[i], positions[j], pair.shift);
                    let d = [
                        pj[0] + t[0] - pi[0],
                        pj[1] + t[1] - pi[1],
                        pj[2] + t[2] - pi[2],
                    ];
                    let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                    if r2 >= cutoff2 {
                        continue;
                    }
                    let (e, g) = function.evaluate(r2);
                    energy += e;
                    if let Some(forces) = forces.as_deref_mut() {
                        for k in 0..3 {
                            forces[i][k] += g * d[k];
                            forces[j][k] -= g * d[k];
                        }
                    }
                }
                Ok(())
            })?;
        }
    }
    let finite_forces = forces
        .as_deref()
        .is_none_or(|f| f.iter().all(|v| v.iter().all(|x| x.is_finite())));
    if !energy.is_finite() || !finite_forces {
        return Err(PotentialError::NonFinite {
            model: model.into(),
        });
    }
    Ok(energy)
}

/// Check that a model parameter is finite (and positive when asked).
pub(crate) fn check_parameter(
    model: &str,
    name: &str,
    value: f64,
    positive: bool,
) -> Result<(), PotentialError> {
    if !value.is_finite() || (positive && value <= 0.0) {
        return Err(PotentialError::InvalidParameter {
            model: model.into(),
            name: name.into(),
            reason: format!(
                "{value} is not {}",
                if positive {
                    "a positive finite number"
                } else {
                    "finite"
                }
            ),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Lennard-Jones' radial function, σ = ε = 1, no shift.
    struct Plain;

    impl PairFunction for Plain {
        fn evaluate(&self, r2: f64) -> (f64, f64) {
            let s6 = 1.0 / (r2 * r2 * r2);
            (4.0 * (s6 * s6 - s6), -24.0 * (2.0 * s6 * s6 - s6) / r2)
        }
    }

    proptest! {
        /// The loop the CPU's instruction set selects (AVX2 where there is
        /// one) gives the portable loop's energy and forces to the bit, with
        /// and without a cutoff, for every remainder of n modulo the lanes.
        #[test]
        fn the_dispatched_loop_equals_the_portable_one_to_the_bit(
            positions in prop::collection::vec(prop::array::uniform3(-3.0..3.0f64), 1..24),
            cutoff in prop_oneof![Just(f64::INFINITY), 1.0..3.0f64],
        ) {
            let n = positions.len();
            let (mut dispatched, mut portable) = (vec![[0.0; 3]; n], vec![[0.0; 3]; n]);
            let mut columns = Columns::default();
            let cutoff2 = cutoff * cutoff;
            let e1 = direct_with_forces(&Plain, &positions, cutoff2, &mut dispatched, &mut columns);
            let e2 = direct_with_forces_lanes(&Plain, &positions, cutoff2, &mut portable, &mut columns);
            prop_assert_eq!(e1.to_bits(), e2.to_bits());
            for (a, b) in dispatched.iter().flatten().zip(portable.iter().flatten()) {
                prop_assert_eq!(a.to_bits(), b.to_bits());
            }
        }
    }
}
