//! The machinery shared by radial pair potentials (Lennard-Jones, Morse):
//! a direct O(N²) loop for small clusters, cell-list neighbours beyond.

use std::cell::RefCell;

use atoms::Structure;

use atoms::VerletList;

#[cfg(target_arch = "x86_64")]
use crate::lanes::Avx2;
use crate::lanes::{LANES, Lanes, Portable};
use crate::{PotentialError, check_buffer};

/// Below this many atoms a non-periodic structure with a cutoff is summed by
/// the direct double loop over all pairs; from here on the Verlet list.
///
/// Measured on LJ clusters at liquid density (cubic lattice, spacing 1.1 σ,
/// cutoff 2.5 σ; `cargo xtask bench potentials`, rows "crossover"): the
/// direct loop takes 3.2 µs at 64 atoms, 11.0 µs at 125 and 31 µs at 216,
/// the reused Verlet list 5.3, 12.2 and 22 µs, building the list 13, 47 and
/// 131 µs. A relaxation reuses its list for many steps, so the list wins
/// from about 150 atoms.
pub const DIRECT_LOOP_LIMIT: usize = 150;

thread_local! {
    static NEIGHBOURS: RefCell<VerletList> = RefCell::new(VerletList::default());
    static DIRECT: RefCell<Columns> = RefCell::new(Columns::default());
}

/// Positions and forces as columns (x, y, z apart), so that the inner loop
/// over j reads and writes contiguous memory and vectorizes.
#[derive(Default)]
struct Columns {
    x: [Vec<f64>; 3],
    f: [Vec<f64>; 3],
}

/// The direct double loop with forces: energy returned, forces (eV/Å) into
/// `forces`; on a CPU with AVX2 the same loop in AVX2 vectors (four lanes in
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
    direct_with_forces_lanes::<Portable, F>(function, positions, cutoff2, forces, columns)
}

/// [`direct_with_forces_lanes`] in AVX2 vectors.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn direct_with_forces_avx2<F: PairFunction>(
    function: &F,
    positions: &[[f64; 3]],
    cutoff2: f64,
    forces: &mut [[f64; 3]],
    columns: &mut Columns,
) -> f64 {
    direct_with_forces_lanes::<Avx2, F>(function, positions, cutoff2, forces, columns)
}

/// The direct double loop in [`LANES`] lanes of `V`, two rows at a time.
///
/// Rows i and i + 1 share their columns from i + 2 on: each chunk of
/// columns is loaded once for both, and its forces are read and written
/// once, not twice; the rows' loop runs half as many times, and each of
/// its ends (a mispredicted branch, the rows' sums across lanes) serves two
/// rows. Against one row at a time this took a 38-atom Lennard-Jones call
/// from 2.4 to 2.0 µs on an AMD EPYC (Zen 2; 400 000 calls on the LJ38
/// start). The pair (i, i + 1) goes first, in lane 0 of row i and of the
/// energy.
///
/// The columns are padded by `LANES − 1` entries, so that each row's last
/// partial chunk goes through the same lane code as the others, its lanes
/// past the last atom masked to contribute +0: a scalar remainder loop took
/// about a quarter of the time at 38 atoms (one pair in twelve, at a quarter
/// of the vector rate). Adding +0 leaves a sum's value unchanged, so the
/// result is that of a remainder loop summing into the same lanes.
#[inline(always)]
fn direct_with_forces_lanes<V: Lanes, F: PairFunction>(
    function: &F,
    positions: &[[f64; 3]],
    cutoff2: f64,
    forces: &mut [[f64; 3]],
    columns: &mut Columns,
) -> f64 {
    let n = positions.len();
    let padded = n + LANES - 1;
    for k in 0..3 {
        columns.x[k].clear();
        columns.x[k].extend(positions.iter().map(|p| p[k]));
        columns.x[k].resize(padded, 0.0);
        columns.f[k].clear();
        columns.f[k].resize(padded, 0.0);
    }
    let [x, y, z] = &columns.x;
    let (x, y, z) = (x.as_slice(), y.as_slice(), z.as_slice());
    let [fx, fy, fz] = &mut columns.f;
    let (fx, fy, fz) = (fx.as_mut_slice(), fy.as_mut_slice(), fz.as_mut_slice());
    let lane_index = V::load(&std::array::from_fn(|l| l as f64));
    let zero = V::splat(0.0);
    // Without a cutoff every finite r² is inside it: the selects go.
    let has_cutoff = cutoff2.is_finite();
    let cutoff2 = V::splat(cutoff2);
    let mut energy = zero;
    let mut i = 0;
    while i + 1 < n {
        let next = i + 1;
        let xi = [V::splat(x[i]), V::splat(y[i]), V::splat(z[i])];
        let xn = [V::splat(x[next]), V::splat(y[next]), V::splat(z[next])];
        // The pair (i, i + 1) in lane 0 (every lane computes it, one keeps it).
        let d = [xn[0] - xi[0], xn[1] - xi[1], xn[2] - xi[2]];
        let (e, g) = pair(function, &d, has_cutoff, cutoff2);
        let first = V::splat(1.0);
        let (e, g) = (
            e.keep_where_less(lane_index, first),
            g.keep_where_less(lane_index, first),
        );
        energy = energy + e;
        // 0 + g·d: +0, not −0, in the other lanes, as a sum from zero has.
        let mut fi = [zero + g * d[0], zero + g * d[1], zero + g * d[2]];
        for (k, column) in [&mut *fx, &mut *fy, &mut *fz].into_iter().enumerate() {
            column[next] -= fi[k].to_array()[0];
        }
        let mut f_next = [zero; 3];
        let start = i + 2;
        if start < n {
            let whole = (n - start) / LANES;
            let end = start + (n - start).div_ceil(LANES) * LANES;
            let (xs, _) = x[start..end].as_chunks::<LANES>();
            let (ys, _) = y[start..end].as_chunks::<LANES>();
            let (zs, _) = z[start..end].as_chunks::<LANES>();
            let (fxs, _) = fx[start..end].as_chunks_mut::<LANES>();
            let (fys, _) = fy[start..end].as_chunks_mut::<LANES>();
            let (fzs, _) = fz[start..end].as_chunks_mut::<LANES>();
            let chunks = xs.iter().zip(ys).zip(zs).zip(fxs).zip(fys).zip(fzs);
            for (c, (((((xj, yj), zj), fxj), fyj), fzj)) in chunks.enumerate() {
                let xj = [V::load(xj), V::load(yj), V::load(zj)];
                let di = [xj[0] - xi[0], xj[1] - xi[1], xj[2] - xi[2]];
                let dn = [xj[0] - xn[0], xj[1] - xn[1], xj[2] - xn[2]];
                let (mut ei, mut gi) = pair(function, &di, has_cutoff, cutoff2);
                let (mut en, mut gn) = pair(function, &dn, has_cutoff, cutoff2);
                if c >= whole {
                    let atoms_left = V::splat((n - start - c * LANES) as f64);
                    ei = ei.keep_where_less(lane_index, atoms_left);
                    gi = gi.keep_where_less(lane_index, atoms_left);
                    en = en.keep_where_less(lane_index, atoms_left);
                    gn = gn.keep_where_less(lane_index, atoms_left);
                }
                energy = energy + ei;
                energy = energy + en;
                // F_i = (dE/dr)/r · (r_j − r_i); F_j the opposite.
                for (k, fj) in [fxj, fyj, fzj].into_iter().enumerate() {
                    let (gdi, gdn) = (gi * di[k], gn * dn[k]);
                    fi[k] = fi[k] + gdi;
                    f_next[k] = f_next[k] + gdn;
                    ((V::load(fj) - gdi) - gdn).store(fj);
                }
            }
        }
        for (k, column) in [&mut *fx, &mut *fy, &mut *fz].into_iter().enumerate() {
            column[i] += fi[k].sum();
            column[next] += f_next[k].sum();
        }
        i += 2;
    }
    for (i, force) in forces.iter_mut().enumerate() {
        *force = [fx[i], fy[i], fz[i]];
    }
    energy.sum()
}

/// Energy and (dE/dr)/r of the pairs with separations `d`, zero beyond
/// the cutoff when there is one (a function, not a closure: a closure
/// does not inherit its caller's target features, and the vector code
/// became calls, ten times slower).
#[inline(always)]
fn pair<V: Lanes, F: PairFunction>(
    function: &F,
    d: &[V; 3],
    has_cutoff: bool,
    cutoff2: V,
) -> (V, V) {
    let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let (e, g) = function.evaluate_lanes(r2);
    if has_cutoff {
        // Selects, not branches: the lanes stay in step.
        (
            e.keep_where_less(r2, cutoff2),
            g.keep_where_less(r2, cutoff2),
        )
    } else {
        (e, g)
    }
}

/// A radial pair function.
pub(crate) trait PairFunction {
    /// Energy and (dE/dr)/r at squared distance `r2` (both already shifted by
    /// the cutoff shift if there is one).
    fn evaluate(&self, r2: f64) -> (f64, f64);

    /// [`PairFunction::evaluate`] on [`LANES`] squared distances at once; a
    /// function overrides it with the same arithmetic in `V`'s operations,
    /// which run as vector instructions.
    #[inline(always)]
    fn evaluate_lanes<V: Lanes>(&self, r2: V) -> (V, V) {
        let r2 = r2.to_array();
        let mut e = [0.0; LANES];
        let mut g = [0.0; LANES];
        for l in 0..LANES {
            (e[l], g[l]) = self.evaluate(r2[l]);
        }
        (V::load(&e), V::load(&g))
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
        // The direct loop writes every force itself.
        if method != Method::Direct {
            forces.fill([0.0; 3]);
        }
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
    // One pass without early exit: it vectorizes, and a bad force is rare.
    let finite_forces = forces.as_deref().is_none_or(|f| {
        f.as_flattened()
            .iter()
            .fold(true, |finite, x| finite & x.is_finite())
    });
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
pub(crate) mod tests {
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

    /// The direct loop written plainly, in the kernel's order: rows in
    /// twos (i, i + 1); first the pair (i, i + 1) in lane 0 of row i's sum
    /// and of the energy, then for each chunk of four columns from i + 2 on
    /// row i's pairs and row i + 1's, pair (i, j) in lane (j − start) mod
    /// [`LANES`]; lanes added in the fixed tree at the end.
    fn lane_by_lane<F: PairFunction>(
        function: &F,
        positions: &[[f64; 3]],
        cutoff2: f64,
        forces: &mut [[f64; 3]],
    ) -> f64 {
        let n = positions.len();
        forces.fill([0.0; 3]);
        let mut energy = [0.0; LANES];
        let mut i = 0;
        while i + 1 < n {
            let rows = [i, i + 1];
            let mut sums = [[[0.0; LANES]; 3]; 2];
            let mut add = |row: usize, j: usize, lane: usize, sums: &mut [[[f64; LANES]; 3]; 2]| {
                let a = rows[row];
                let d: [f64; 3] = std::array::from_fn(|k| positions[j][k] - positions[a][k]);
                let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                if r2 >= cutoff2 {
                    return;
                }
                let (e, g) = function.evaluate(r2);
                energy[lane] += e;
                for k in 0..3 {
                    sums[row][k][lane] += g * d[k];
                    forces[j][k] -= g * d[k];
                }
            };
            add(0, i + 1, 0, &mut sums);
            let start = i + 2;
            let mut chunk = start;
            while chunk < n {
                for row in 0..2 {
                    for j in chunk..(chunk + LANES).min(n) {
                        add(row, j, (j - start) % LANES, &mut sums);
                    }
                }
                chunk += LANES;
            }
            for (row, &a) in rows.iter().enumerate() {
                for k in 0..3 {
                    forces[a][k] += Portable::load(&sums[row][k]).sum();
                }
            }
            i += 2;
        }
        Portable::load(&energy).sum()
    }

    /// `lane_by_lane` against the dispatched and the portable loop, to the bit.
    pub(crate) fn check_direct_loop<F: PairFunction>(
        function: &F,
        positions: &[[f64; 3]],
        cutoff2: f64,
    ) -> Result<(), TestCaseError> {
        let n = positions.len();
        let mut expected = vec![[0.0; 3]; n];
        let e0 = lane_by_lane(function, positions, cutoff2, &mut expected);
        let mut columns = Columns::default();
        for portable in [false, true] {
            let mut forces = vec![[0.0; 3]; n];
            let e = if portable {
                direct_with_forces_lanes::<Portable, _>(
                    function,
                    positions,
                    cutoff2,
                    &mut forces,
                    &mut columns,
                )
            } else {
                direct_with_forces(function, positions, cutoff2, &mut forces, &mut columns)
            };
            prop_assert_eq!(e.to_bits(), e0.to_bits(), "portable {}", portable);
            for (a, b) in forces.iter().flatten().zip(expected.iter().flatten()) {
                prop_assert_eq!(a.to_bits(), b.to_bits(), "portable {}", portable);
            }
        }
        Ok(())
    }

    proptest! {
        /// The loop the CPU's instruction set selects (AVX2 where there is
        /// one) and the portable loop both give the plain lane-by-lane sum's
        /// energy and forces to the bit, with and without a cutoff, for
        /// every remainder of n modulo the lanes (the padded, masked last
        /// chunk of each row).
        #[test]
        fn the_dispatched_and_portable_loops_equal_the_plain_sum_to_the_bit(
            positions in prop::collection::vec(prop::array::uniform3(-3.0..3.0f64), 1..24),
            cutoff in prop_oneof![Just(f64::INFINITY), 1.0..3.0f64],
        ) {
            check_direct_loop(&Plain, &positions, cutoff * cutoff)?;
        }
    }
}
