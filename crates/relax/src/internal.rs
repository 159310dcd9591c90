//! Quasi-Newton relaxation in complete delocalized internal coordinates
//! (TRIC-like CDICs), after geomeTRIC (Wang & Song, J. Chem. Phys. 144,
//! 214108 (2016)).
//!
//! **Cartesian start.** While the largest force on a free atom is at or
//! above `RelaxOptions::internal_from_fmax` (0.5 eV/Å by default) the steps
//! are L-BFGS steps in Cartesian coordinates (with its energy backtracking
//! and per-atom maximum step); from the first step below it on, the steps
//! below. A basin-hopping trial often starts with atoms pressed together:
//! CDIC steps with the model Hessian resolve that clash by turning whole
//! torsions, mostly back to the minimum the trial was made from, where
//! Cartesian descent pushes the atoms in contact apart and stays in the
//! trial's own basin more often (BENCHMARKS.md, "relax: basin fidelity").
//!
//! **Coordinates.** The free atoms of elements that form covalent molecules
//! (H, B, C, N, O, F, Si, P, S, Cl, As, Se, Br, Te, I) are split into
//! fragments over their covalent bonds; each fragment of two or more atoms
//! is a CDIC subsystem (3 translations, its rotations, its DICs), so one or
//! several molecules, also over a slab, are described by their internal
//! motions plus their rigid motions. Every other free atom (metals, noble
//! gases: Lennard-Jones clusters and metal slabs have no covalent bonds to
//! build internals from) keeps its Cartesian x, y, z. The set is complete:
//! exactly 3 coordinates per free atom, so B̃ restricted to the free atoms'
//! columns is square and invertible, and fixed atoms have no coordinate at
//! all. A cluster of metal or noble-gas atoms alone is thus relaxed in
//! Cartesian coordinates by the same trust-radius quasi-Newton method.
//!
//! **Model Hessian.** geomeTRIC's diagonal guess in the primitives
//! (Schlegel's bond rule A/(r − B)³ with r in bohr, 0.160/0.250 Eₕ/rad² for
//! bends, 0.023 for torsions, 0.045 for out-of-plane angles), all times 0.7,
//! taken to the DICs as Uᵀ H U. The factor is measured: on the basin-hopping
//! trials of retinoic acid (`cargo xtask bench relax`) the BFGS updates find
//! the curvature along the steps at 0.55–0.6 of the model's (yᵀs / sᵀHs),
//! and 0.7 cut the mean gradient evaluations with GFN-FF from 37.6 to 32.0,
//! neutral on the other systems (0.5 was worse with the valence model).
//! Then 0.05 Eₕ/bohr² for translations, the same times the
//! fragment's mean squared radius for its rotations (rad); 0.05 Eₕ/bohr² for
//! Cartesian atoms too, as geomeTRIC has for its Cartesian primitives (ASE's
//! 70 eV/Å² is an order of magnitude stiffer than a metal surface atom's
//! bonds: with it the free Ag atoms of CH4/Ag(111) crept, and the
//! relaxations needed 1.7× the gradient evaluations).
//!
//! **Surroundings.** What holds a fragment or a Cartesian atom in place is
//! its contacts with other atoms, which the diagonal above knows nothing
//! of. So every pair of atoms not in one subsystem (adsorbate–metal,
//! metal–metal, free–fixed, fragment–fragment) closer than 2 r₀ (r₀ the sum
//! of covalent radii) gets the stretch-like Cartesian curvature
//! μ exp(−A (r/r₀ − 1)) u uᵀ of the exponential preconditioner of Packwood
//! et al. (J. Chem. Phys. 144, 164109 (2016); their A = 3 and cutoff, μ =
//! 1 eV/Å²), a fixed partner holding the free atom on its own diagonal
//! block; the sum is taken to the coordinates as (B̃⁻¹)ᵀ H_x B̃⁻¹. With it,
//! the Cartesian atoms' own curvature and the rigid-body curvatures of a
//! subsystem with an atom outside it within 5 Å are 0.1 of the above: an
//! adsorbate slides and turns over a surface with far less curvature than
//! 0.05 Eₕ/bohr² (on CH4/Ag(111) the lateral translations and the turn
//! about the surface normal are flat to within 0.02 eV/Å² at the minimum).
//! A lone molecule keeps the full rigid curvatures and gets no pair terms.
//! Measured on the trials of `cargo xtask bench relax` (BENCHMARKS.md):
//! mean gradient evaluations CH4/Ag(111) 30.0 → 21.6, β-acid/Au(111)
//! 43.0 → 36.6, valence 46.7 → 47.4, GFN-FF 21.1 → 20.4, GFN2-xTB 20.8
//! → 21.2 (the last three move only where a trial's molecule falls into
//! fragments).
//!
//! **Hessian.** Every step the Hessian is made anew: the model Hessian at
//! the current structure (Schlegel's stretch curvatures follow the bond
//! lengths) with the BFGS updates of all accepted steps so far replayed in
//! order, rather than one dense BFGS matrix updated from the model at the
//! start. A basin-hopping trial begins with stretched and compressed bonds;
//! a model frozen there keeps their curvatures for the whole relaxation.
//! When the coordinates are rebuilt, the steps and gradient changes are
//! carried into the new coordinates (a step s by its Cartesian image,
//! B̃_new B̃_old⁻¹ s; a gradient change y by Mᵀ y, M = B̃_old B̃_new⁻¹) and
//! replayed onto the new coordinates' model Hessian. Measured on the trials
//! of `cargo xtask bench relax` (BENCHMARKS.md): mean gradient evaluations
//! with GFN-FF 32.0 → 20.0, valence 72.4 → 63.3, β-acid/Au(111) 40.9 →
//! 39.5, CH4/Ag(111) 30.0 → 30.0. After `HISTORY` steps the Hessian so far
//! becomes the fixed base of the following updates.
//!
//! Only the updates of steps begun within `TRUST_MAX` (root-mean-square over
//! the free atoms) of the current structure are replayed, the newest always:
//! a secant pair measures the curvature where its step was made, and one
//! from outside the largest region the quadratic model is ever trusted over
//! is not the curvature here. Replaying every update kept, for the whole
//! relaxation, the curvatures a trial measured while it was pressed against
//! a repulsive wall (yᵀs up to 500 times sᵀHs on CH4/Ag(111)): on those
//! trials, finite differences at the late steps put the Hessian's curvature
//! along the Ag part of the step at 2–6 times the true one, and the Newton
//! steps fell short (energy falls 1.3–1.5 times the predicted ones).
//!
//! **Step.** g_q = (B̃ᵀ)⁻¹ g_x (B̃⁻¹ by LU: B̃ is square); Newton step in q
//! (by Cholesky when the Hessian is positive definite and the step within
//! the trust radius, as it mostly is; otherwise from the eigen-decomposition
//! with |eigenvalues|, so that a negative curvature still steps downhill), shifted
//! when its first-order Cartesian image B̃⁻¹ Δq moves the free atoms by more
//! than the trust radius (root-mean-square over free atoms); the step is
//! back-transformed iteratively (`dic`). The energy change against the
//! quadratic prediction sets the trust radius (geomeTRIC's rule: grow by √2
//! above 0.75, halve below 0.25, reject below −1 while the trust radius is
//! above its minimum) and the BFGS updates work on the coordinate
//! displacements and gradient changes. The trust radius starts at its
//! largest value (0.3 Å; ASE's BFGS too takes its largest step from the
//! start): a trial's first steps, which the trust radius limits, have step
//! quality 0.4–1.0, so the first poor step halves it, while a start of
//! 0.1 Å spent the first steps growing it by √2 each.
//!
//! Measured on the trials of `cargo xtask bench relax` (BENCHMARKS.md), the
//! two together, mean gradient evaluations: CH4/Ag(111) 21.6 → 14.5,
//! β-acid/Au(111) 36.6 → 29.1, valence 47.4 → 30.9, GFN-FF 20.4 → 16.1,
//! GFN2-xTB 21.2 → 19.0 (not on every start: methane pressed into the
//! slab in `tests/internal.rs` took 20 → 33, the start at 0.3 Å costing it;
//! see BENCHMARKS.md).
//!
//! **Robustness.** The coordinates are rebuilt (the history carried over,
//! see above; where B̃ is singular in one of the two sets, the Hessian by
//! congruence (B̃ B̃′⁻¹)ᵀ H (B̃ B̃′⁻¹) and the history restarted) when the covalent bonds change, when B̃ turns
//! singular, or when a back-transformation fails; when the rebuilt
//! coordinates fail too, the step is taken as its first-order Cartesian
//! image instead of stopping.

use atoms::Structure;
use dic::{BlockKind, CoordinateSystem, DicError, DicOptions, generalized_inverse};
use faer::linalg::solvers::{DenseSolveCore, PartialPivLu, Solve};
use faer::{Mat, Side};
use internals::{Connectivity, Geometry, Kind, PrimitiveSet};

use super::lbfgs::Lbfgs;
use super::{Objective, Point, RelaxError, RelaxOptions};

/// Hartree in eV.
const HARTREE: f64 = 27.211_386_245_988;
/// Bohr in Å.
const BOHR: f64 = 0.529_177_210_903;
/// Largest trust radius (Å, root-mean-square displacement of the free
/// atoms); also the starting one, and the reach of a step's secant pair.
const TRUST_MAX: f64 = 0.3;
/// Smallest trust radius (Å): steps are no longer rejected below it.
const TRUST_MIN: f64 = 1.2e-3;
/// Curvature of a rigid translation and of a Cartesian coordinate (eV/Å²): geomeTRIC's 0.05 Eₕ/bohr².
const RIGID_CURVATURE: f64 = 0.05 * HARTREE / (BOHR * BOHR);
/// Factor on the rigid-body curvatures of a subsystem with surroundings and
/// on a Cartesian atom's own curvature, whose environment the pair
/// curvatures describe (see the module documentation).
const SURROUNDED_SCALE: f64 = 0.1;
/// A subsystem has surroundings when an atom outside it lies within this distance (Å).
const SURROUNDINGS: f64 = 5.0;
/// Pair curvature at r = r₀, the sum of covalent radii (eV/Å²): μ of the exponential preconditioner.
const PAIR_CURVATURE: f64 = 1.0;
/// Decay A of the pair curvature μ exp(−A (r/r₀ − 1)) (Packwood et al.'s default).
const PAIR_DECAY: f64 = 3.0;
/// Pairs from this multiple of r₀ on have no curvature (Packwood et al.'s 2 r_nn).
const PAIR_RANGE: f64 = 2.0;
/// Factor on Schlegel's primitive curvatures (see the module documentation).
const MODEL_SCALE: f64 = 0.7;
/// Smallest |eigenvalue| of the Hessian used in a step (eV per coordinate unit²).
const CURVATURE_FLOOR: f64 = 1e-3;
/// Steps whose BFGS updates are replayed onto the model Hessian; beyond
/// them the Hessian so far becomes the fixed base of the next ones (more
/// than any relaxation of `cargo xtask bench relax` takes; it bounds the
/// work per step of very long relaxations).
const HISTORY: usize = 200;

/// `true` for elements that form covalent molecules (non-metals and metalloids without the noble gases).
fn molecular_element(number: u8) -> bool {
    matches!(
        number,
        1 | 5 | 6 | 7 | 8 | 9 | 14 | 15 | 16 | 17 | 33 | 34 | 35 | 52 | 53
    )
}

/// A complete coordinate system of the free atoms and what it was built from.
struct Coordinates {
    system: CoordinateSystem,
    /// Covalent bonds (i < j) among the molecular free atoms when built.
    bonds: Vec<[usize; 2]>,
}

/// Fragments (atom lists) and bonds (i < j) of the molecular free atoms.
type Fragments = (Vec<Vec<usize>>, Vec<[usize; 2]>);

/// The covalent fragments (two atoms or more) of the molecular free atoms, and their bonds.
fn molecular_fragments(structure: &Structure, options: &DicOptions) -> Result<Fragments, DicError> {
    let molecular: Vec<usize> = structure
        .free_indices()
        .into_iter()
        .filter(|&a| molecular_element(structure.numbers[a]))
        .collect();
    if molecular.len() < 2 {
        return Ok((Vec::new(), Vec::new()));
    }
    let internals = internals::Options {
        atoms: Some(molecular),
        join_fragments: false,
        ..options.internals.clone()
    };
    let connectivity = Connectivity::build(structure, &internals)?;
    let fragments = connectivity
        .fragments()
        .iter()
        .filter(|f| f.len() >= 2)
        .cloned()
        .collect();
    let mut bonds = connectivity.bond_pairs();
    bonds.sort_unstable();
    bonds.dedup();
    Ok((fragments, bonds))
}

impl Coordinates {
    /// CDICs of the molecular fragments of `structure`, Cartesian for the other free atoms.
    ///
    /// A fragment whose coordinates cannot be built (incomplete DICs, a
    /// degenerate primitive) keeps Cartesian coordinates instead.
    fn build(structure: &Structure, options: &DicOptions) -> Result<Self, DicError> {
        // Without a connectivity every free atom keeps Cartesian coordinates.
        let (mut subsystems, bonds) = molecular_fragments(structure, options).unwrap_or_default();
        loop {
            match CoordinateSystem::cdic(structure, &subsystems, options) {
                Ok(system) => return Ok(Self { system, bonds }),
                Err(DicError::SubsystemIncomplete { subsystem, .. })
                    if subsystem < subsystems.len() =>
                {
                    subsystems.remove(subsystem);
                }
                Err(_) if !subsystems.is_empty() => {
                    // Find the fragment that fails on its own; drop it.
                    let bad = (0..subsystems.len()).find(|&s| {
                        CoordinateSystem::cdic(structure, &subsystems[s..=s], options).is_err()
                    });
                    match bad {
                        Some(s) => {
                            subsystems.remove(s);
                        }
                        None => subsystems.clear(),
                    }
                }
                Err(error) => return Err(error),
            }
        }
    }

    /// `true` when the covalent bonds of the molecular free atoms of `structure` differ from those at build time.
    fn bonds_changed(&self, structure: &Structure, options: &DicOptions) -> bool {
        match molecular_fragments(structure, options) {
            Ok((_, bonds)) => bonds != self.bonds,
            Err(_) => true,
        }
    }

    /// B̃ at `structure` restricted to the free atoms' columns (coordinates × 3 free atoms).
    fn free_b(&self, structure: &Structure, free: &[usize]) -> Result<Mat<f64>, DicError> {
        let full = self.system.wilson_b(structure)?;
        Ok(Mat::from_fn(full.nrows(), 3 * free.len(), |r, c| {
            full[(r, 3 * free[c / 3] + c % 3)]
        }))
    }
}

/// geomeTRIC's diagonal model curvature of each primitive (eV/Å² for
/// stretches, eV/rad² for angles) at `structure`.
fn primitive_curvatures(set: &PrimitiveSet, structure: &Structure) -> Result<Vec<f64>, DicError> {
    let geometry = Geometry::of(structure);
    let row_of = |z: u8| -> u8 {
        if z <= 2 {
            1
        } else if z <= 10 {
            2
        } else {
            3
        }
    };
    let mut k = Vec::with_capacity(set.len());
    for p in set.primitives() {
        let atoms = p.atoms();
        let z: Vec<u8> = atoms.iter().map(|&a| structure.numbers[a]).collect();
        k.push(match p.kind() {
            Kind::Stretch => {
                let r = p.value(&geometry)?;
                let (r1, r2) = (row_of(z[0].min(z[1])), row_of(z[0].max(z[1])));
                let b = match (r1, r2) {
                    (1, 1) => -0.244,
                    (1, 2) => 0.352,
                    (1, _) => 0.660,
                    (2, 2) => 1.085,
                    (2, _) => 1.522,
                    _ => 2.068,
                };
                let covalent = structure.element(atoms[0]).covalent_radius
                    + structure.element(atoms[1]).covalent_radius;
                if r < 1.2 * covalent {
                    // A bond compressed to r − B < 0.5 bohr would get an absurd stiffness.
                    1.734 / (r / BOHR - b).max(0.5).powi(3) * HARTREE / (BOHR * BOHR)
                } else {
                    0.1 * HARTREE / (BOHR * BOHR)
                }
            }
            Kind::Bend | Kind::LinearBend => {
                let hydrogen = z.iter().take(3).any(|&z| z <= 2);
                (if hydrogen { 0.160 } else { 0.250 }) * HARTREE
            }
            Kind::Torsion => 0.023 * HARTREE,
            Kind::OutOfPlane => 0.045 * HARTREE,
        });
    }
    for x in &mut k {
        *x *= MODEL_SCALE;
    }
    Ok(k)
}

/// What the model Hessian takes from the atoms around each subsystem.
struct Surroundings {
    /// Per block: `true` for a subsystem with an atom outside it within `SURROUNDINGS` Å.
    surrounded: Vec<bool>,
    /// The pair curvatures in the free atoms' Cartesian components (3 per free
    /// atom, eV/Å²); `None` without any pair.
    pairs: Option<Mat<f64>>,
}

/// The pair model of the atoms not bonded within one subsystem (see the
/// module documentation): every pair closer than `PAIR_RANGE` r₀ whose atoms
/// are not in the same subsystem and not both fixed gets the stretch-like
/// curvature μ exp(−A (r/r₀ − 1)) u uᵀ, r₀ the sum of covalent radii.
fn surroundings(
    system: &CoordinateSystem,
    structure: &Structure,
    free: &[usize],
) -> Result<Surroundings, DicError> {
    let mut subsystem = vec![usize::MAX; structure.len()];
    for (b, block) in system.blocks().iter().enumerate() {
        if block.kind() != BlockKind::Cartesian {
            for &a in block.atoms() {
                subsystem[a] = b;
            }
        }
    }
    let mut slot = vec![usize::MAX; structure.len()];
    for (k, &a) in free.iter().enumerate() {
        slot[a] = k;
    }
    let largest_radius = (0..structure.len())
        .map(|a| structure.element(a).covalent_radius)
        .fold(0.0, f64::max);
    let cutoff = SURROUNDINGS.max(PAIR_RANGE * 2.0 * largest_radius);
    let pairs = atoms::neighbour_pairs(structure, cutoff)
        .map_err(|error| DicError::Internals(error.into()))?;
    let mut surrounded = vec![false; system.blocks().len()];
    let n = 3 * free.len();
    let mut hessian = Mat::<f64>::zeros(n, n);
    let mut any = false;
    for p in pairs {
        let (bi, bj) = (subsystem[p.i], subsystem[p.j]);
        if p.i == p.j || (bi != usize::MAX && bi == bj) {
            continue;
        }
        if p.distance < SURROUNDINGS {
            for b in [bi, bj] {
                if b != usize::MAX {
                    surrounded[b] = true;
                }
            }
        }
        let (si, sj) = (slot[p.i], slot[p.j]);
        let r0 = structure.element(p.i).covalent_radius + structure.element(p.j).covalent_radius;
        // No radius (r₀ = 0) means no known bonding length to scale by.
        if (si == usize::MAX && sj == usize::MAX) || r0 <= 0.0 || p.distance >= PAIR_RANGE * r0 {
            continue;
        }
        any = true;
        let k = PAIR_CURVATURE * (-PAIR_DECAY * (p.distance / r0 - 1.0)).exp();
        let u = p.vector.map(|x| x / p.distance);
        for c in 0..3 {
            for d in 0..3 {
                let kuu = k * u[c] * u[d];
                // A fixed partner holds the free atom in place: only its own block.
                if si != usize::MAX {
                    hessian[(3 * si + c, 3 * si + d)] += kuu;
                }
                if sj != usize::MAX {
                    hessian[(3 * sj + c, 3 * sj + d)] += kuu;
                }
                if si != usize::MAX && sj != usize::MAX {
                    hessian[(3 * si + c, 3 * sj + d)] -= kuu;
                    hessian[(3 * sj + c, 3 * si + d)] -= kuu;
                }
            }
        }
    }
    Ok(Surroundings {
        surrounded,
        pairs: any.then_some(hessian),
    })
}

/// The model Hessian of `system` at `structure` (see the module
/// documentation); `inverse` is B̃⁻¹ there (free Cartesian components ×
/// coordinates), which takes the pair curvatures to the coordinates.
fn model_hessian(
    system: &CoordinateSystem,
    structure: &Structure,
    inverse: &Mat<f64>,
    free: &[usize],
) -> Result<Mat<f64>, DicError> {
    let around = surroundings(system, structure, free)?;
    let mut h = own_curvatures(system, structure, &around.surrounded)?;
    if let Some(pairs) = around.pairs {
        if pairs.nrows() != inverse.nrows() {
            return Err(DicError::Length {
                what: "rows of B̃⁻¹ (free Cartesian components)",
                expected: pairs.nrows(),
                found: inverse.nrows(),
            });
        }
        if h.nrows() != inverse.ncols() {
            return Err(DicError::Length {
                what: "columns of B̃⁻¹ (coordinates)",
                expected: h.nrows(),
                found: inverse.ncols(),
            });
        }
        // E(q) ≈ ½ dxᵀ H_x dx with dx = B̃⁻¹ dq.
        h += inverse.transpose() * &pairs * inverse;
    }
    Ok(h)
}

/// The model curvatures of each block's own coordinates: DICs from the
/// primitives, rigid motions and Cartesian atoms on the diagonal (softened
/// where `surrounded`, and for every Cartesian atom, see the module documentation).
fn own_curvatures(
    system: &CoordinateSystem,
    structure: &Structure,
    surrounded: &[bool],
) -> Result<Mat<f64>, DicError> {
    let n = system.len();
    let mut h = Mat::<f64>::zeros(n, n);
    for (b, block) in system.blocks().iter().enumerate() {
        let range = system.block_range(b);
        if block.kind() == BlockKind::Cartesian {
            for i in range {
                h[(i, i)] = RIGID_CURVATURE * SURROUNDED_SCALE;
            }
            continue;
        }
        let rigid = if surrounded.get(b).copied().unwrap_or(false) {
            RIGID_CURVATURE * SURROUNDED_SCALE
        } else {
            RIGID_CURVATURE
        };
        let mut at = range.start;
        for _ in 0..block.n_translations() {
            h[(at, at)] = rigid;
            at += 1;
        }
        if block.n_rotations() > 0 {
            // A rotation by θ moves the atoms by about r θ: the translation's
            // curvature times the mean squared distance from the centroid.
            let offsets = block.dic().map(|d| d.offsets());
            let whole: Vec<[f64; 3]> = block
                .atoms()
                .iter()
                .enumerate()
                .map(|(l, &a)| {
                    let p = structure.positions[a];
                    let o = offsets.and_then(|o| o.get(l)).copied().unwrap_or([0.0; 3]);
                    [p[0] + o[0], p[1] + o[1], p[2] + o[2]]
                })
                .collect();
            let count = whole.len().max(1) as f64;
            let mut centre = [0.0; 3];
            for p in &whole {
                for c in 0..3 {
                    centre[c] += p[c] / count;
                }
            }
            let spread = whole
                .iter()
                .map(|p| (0..3).map(|c| (p[c] - centre[c]).powi(2)).sum::<f64>())
                .sum::<f64>()
                / count;
            for _ in 0..block.n_rotations() {
                h[(at, at)] = rigid * spread.max(0.25);
                at += 1;
            }
        }
        if let Some(dic) = block.dic() {
            let k = primitive_curvatures(dic.primitives(), structure)?;
            let u = dic.vectors();
            let size = dic.len();
            for i in 0..size {
                for j in 0..=i {
                    let mut sum = 0.0;
                    for (r, kr) in k.iter().enumerate() {
                        sum += u[(r, i)] * kr * u[(r, j)];
                    }
                    h[(at + i, at + j)] = sum;
                    h[(at + j, at + i)] = sum;
                }
            }
        }
    }
    Ok(h)
}

/// One accepted step's secant pair and where it was measured.
struct Secant {
    /// The coordinate step.
    s: Vec<f64>,
    /// The gradient change along it (eV per coordinate unit).
    y: Vec<f64>,
    /// The free atoms' Cartesian positions where the step began (Å, 3 per free atom).
    origin: Vec<f64>,
}

/// The coordinates and quasi-Newton state at the current (accepted) point.
struct State {
    coordinates: Coordinates,
    /// The current structure (free atoms at the current point).
    structure: Structure,
    /// Hessian in the coordinates (eV per coordinate unit²).
    hessian: Mat<f64>,
    /// B̃⁻¹ at the current structure: free Cartesian components × coordinates.
    inverse: Mat<f64>,
    /// Gradient in the coordinates (eV per Å or rad).
    gradient: Vec<f64>,
    /// The accepted steps in the current coordinates, oldest first: the
    /// Hessian is the model Hessian at the current structure with the BFGS
    /// updates of those begun within `TRUST_MAX` of it replayed.
    history: Vec<Secant>,
    /// The Hessian the history is replayed onto once it has been folded
    /// (after `HISTORY` steps); `None`: the model Hessian at the current structure.
    base: Option<Mat<f64>>,
}

/// y = A x for a dense matrix and a slice.
fn mul(a: &Mat<f64>, x: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; a.nrows()];
    for (j, &xj) in x.iter().enumerate() {
        if xj != 0.0 {
            for (yi, aij) in y.iter_mut().zip(a.col_as_slice(j)) {
                *yi += aij * xj;
            }
        }
    }
    y
}

/// y = Aᵀ x.
fn mul_transposed(a: &Mat<f64>, x: &[f64]) -> Vec<f64> {
    (0..a.ncols())
        .map(|j| super::dot(a.col_as_slice(j), x))
        .collect()
}

/// The free atoms' Cartesian positions of `structure`, 3 per free atom (Å).
fn free_positions(structure: &Structure, free: &[usize]) -> Vec<f64> {
    free.iter().flat_map(|&a| structure.positions[a]).collect()
}

/// Root-mean-square per-atom norm of a Cartesian step over its atoms.
fn rms(dx: &[f64]) -> f64 {
    let atoms = (dx.len() / 3).max(1) as f64;
    (super::dot(dx, dx) / atoms).sqrt()
}

impl State {
    /// Coordinates, model Hessian and gradient at `structure` with Cartesian gradient `gx`.
    fn new(
        structure: &Structure,
        free: &[usize],
        gx: &[f64],
        dic_options: &DicOptions,
    ) -> Result<Self, DicError> {
        let coordinates = Coordinates::build(structure, dic_options)?;
        let (coordinates, inverse) = Self::invertible(coordinates, structure, free, dic_options)?;
        let hessian = model_hessian(&coordinates.system, structure, &inverse, free)?;
        let gradient = mul_transposed(&inverse, gx);
        Ok(Self {
            coordinates,
            structure: structure.clone(),
            hessian,
            inverse,
            gradient,
            history: Vec::new(),
            base: None,
        })
    }

    /// `coordinates` with B̃⁻¹ at `structure`; Cartesian coordinates when B̃ is singular there.
    fn invertible(
        coordinates: Coordinates,
        structure: &Structure,
        free: &[usize],
        dic_options: &DicOptions,
    ) -> Result<(Coordinates, Mat<f64>), DicError> {
        let attempt = coordinates
            .free_b(structure, free)
            .and_then(|b| check_square(&b).and_then(|()| generalized_inverse(b.as_ref())));
        match attempt {
            Ok(inverse) => Ok((coordinates, inverse)),
            Err(_) => {
                let cartesian = Coordinates {
                    system: CoordinateSystem::cdic(structure, &[], dic_options)?,
                    bonds: coordinates.bonds,
                };
                let b = cartesian.free_b(structure, free)?;
                let inverse = generalized_inverse(b.as_ref())?;
                Ok((cartesian, inverse))
            }
        }
    }

    /// New coordinates at the current structure, the Hessian carried over.
    fn rebuild(
        &mut self,
        free: &[usize],
        gx: &[f64],
        dic_options: &DicOptions,
    ) -> Result<(), DicError> {
        let old_b = self.coordinates.free_b(&self.structure, free);
        let coordinates = Coordinates::build(&self.structure, dic_options)?;
        let (coordinates, inverse) =
            Self::invertible(coordinates, &self.structure, free, dic_options)?;
        let new_b = coordinates.free_b(&self.structure, free);
        match (old_b, new_b) {
            (Ok(old_b), Ok(new_b))
                if old_b.ncols() == inverse.nrows() && new_b.nrows() == inverse.ncols() =>
            {
                // The history in the new coordinates: a step's Cartesian image
                // B̃_old⁻¹ s taken by B̃_new, a gradient change by Mᵀ with
                // M = B̃_old B̃_new⁻¹ (as dq_old = M dq_new); then the model
                // Hessian of the new coordinates with the updates replayed.
                let m = &old_b * &inverse;
                self.base = self.base.take().map(|b| m.transpose() * &b * &m);
                let history = self
                    .history
                    .drain(..)
                    .map(|secant| Secant {
                        s: mul(&new_b, &mul(&self.inverse, &secant.s)),
                        y: mul_transposed(&m, &secant.y),
                        origin: secant.origin,
                    })
                    .collect();
                self.history = history;
                self.coordinates = coordinates;
                self.inverse = inverse;
                self.refresh(free)?;
            }
            (old_b, _) => {
                // Without B̃ in both coordinate sets the history cannot be
                // carried over: the Hessian by congruence (H_new = Mᵀ H_old M)
                // where B̃_old exists, else the model's; the history restarts.
                let hessian = match old_b {
                    Ok(b) if b.ncols() == inverse.nrows() => {
                        let m = &b * &inverse;
                        m.transpose() * &self.hessian * &m
                    }
                    _ => model_hessian(&coordinates.system, &self.structure, &inverse, free)?,
                };
                self.history.clear();
                self.base = None;
                self.coordinates = coordinates;
                self.inverse = inverse;
                self.hessian = hessian;
            }
        }
        self.gradient = mul_transposed(&self.inverse, gx);
        Ok(())
    }

    /// The Hessian anew: the model Hessian at the current structure with
    /// the BFGS updates of the history replayed in order, those of steps
    /// begun farther than `TRUST_MAX` from the current structure left out
    /// (the newest always replayed).
    fn refresh(&mut self, free: &[usize]) -> Result<(), DicError> {
        let mut hessian = match &self.base {
            Some(base) => base.clone(),
            None => model_hessian(
                &self.coordinates.system,
                &self.structure,
                &self.inverse,
                free,
            )?,
        };
        let here = free_positions(&self.structure, free);
        let newest = self.history.len().saturating_sub(1);
        for (k, secant) in self.history.iter().enumerate() {
            // A curvature measured outside the largest region the quadratic
            // model is ever trusted over is not the curvature here.
            let apart: Vec<f64> = secant
                .origin
                .iter()
                .zip(&here)
                .map(|(a, b)| a - b)
                .collect();
            if k == newest || rms(&apart) <= TRUST_MAX {
                bfgs_update(&mut hessian, &secant.s, &secant.y);
            }
        }
        self.hessian = hessian;
        Ok(())
    }

    /// The Newton step in the coordinates whose first-order Cartesian image
    /// stays within `trust` (root-mean-square over free atoms, Å).
    fn step(&self, trust: f64) -> Option<Vec<f64>> {
        let n = self.gradient.len();
        if n == 0 {
            return None;
        }
        // Mostly the Hessian is positive definite and the Newton step within
        // the trust radius: a Cholesky solve then gives the step without the
        // eigen-decomposition (most of the optimizer's own work per step).
        if let Ok(llt) = self.hessian.llt(Side::Lower) {
            let rhs = Mat::<f64>::from_fn(n, 1, |i, _| -self.gradient[i]);
            let solved = llt.solve(&rhs);
            let newton: Vec<f64> = (0..n).map(|i| solved[(i, 0)]).collect();
            if newton.iter().all(|x| x.is_finite()) && rms(&mul(&self.inverse, &newton)) <= trust {
                return Some(newton);
            }
        }
        let evd = self.hessian.self_adjoint_eigen(Side::Lower).ok()?;
        let s = evd.S().column_vector();
        let v = evd.U().to_owned();
        let curvature: Vec<f64> = (0..n).map(|i| s[i].abs().max(CURVATURE_FLOOR)).collect();
        let projected = mul_transposed(&v, &self.gradient);
        // The Cartesian image of each eigenvector, so that a trial shift
        // costs one matrix-vector product (the shift search takes dozens).
        let image = &self.inverse * &v;
        let coefficients = |shift: f64| -> Vec<f64> {
            (0..n)
                .map(|i| -projected[i] / (curvature[i] + shift))
                .collect()
        };
        let at = |shift: f64| -> Vec<f64> { mul(&v, &coefficients(shift)) };
        let length = |shift: f64| rms(&mul(&image, &coefficients(shift)));
        if length(0.0) <= trust {
            let newton = at(0.0);
            return newton.iter().all(|x| x.is_finite()).then_some(newton);
        }
        // A level shift μ ≥ 0 shortens the step monotonically; bracket it, then bisect.
        let (mut low, mut high) = (0.0, curvature.iter().copied().fold(1.0, f64::max));
        for _ in 0..60 {
            if length(high) <= trust {
                break;
            }
            low = high;
            high *= 4.0;
        }
        let mut shift = high;
        for _ in 0..60 {
            let middle = 0.5 * (low + high);
            let l = length(middle);
            if l > trust {
                low = middle;
            } else {
                high = middle;
                shift = middle;
                if l > 0.99 * trust {
                    break;
                }
            }
        }
        let dq = at(shift);
        dq.iter().all(|x| x.is_finite()).then_some(dq)
    }

    /// ΔE = gᵀ Δq + ½ Δqᵀ H Δq.
    fn predicted(&self, dq: &[f64]) -> f64 {
        let hd = mul(&self.hessian, dq);
        super::dot(&self.gradient, dq) + 0.5 * super::dot(dq, &hd)
    }

    /// The structure at the first-order Cartesian image of `dq`.
    fn linear(&self, dq: &[f64], free: &[usize]) -> Structure {
        let dx = mul(&self.inverse, dq);
        let mut out = self.structure.clone();
        for (k, &a) in free.iter().enumerate() {
            for c in 0..3 {
                out.positions[a][c] += dx[3 * k + c];
            }
        }
        out
    }

    /// Move to `structure` with Cartesian gradient `gx`, reached by the coordinate step `s`.
    fn accept(
        &mut self,
        structure: Structure,
        gx: &[f64],
        s: &[f64],
        free: &[usize],
        dic_options: &DicOptions,
    ) -> Result<(), DicError> {
        let origin = free_positions(&self.structure, free);
        self.structure = structure;
        let inverse = self
            .coordinates
            .free_b(&self.structure, free)
            .and_then(|b| square_inverse(&b));
        match inverse {
            Ok(inverse) => {
                let gradient = mul_transposed(&inverse, gx);
                let y: Vec<f64> = gradient
                    .iter()
                    .zip(&self.gradient)
                    .map(|(a, b)| a - b)
                    .collect();
                if self.history.len() == HISTORY {
                    self.base = Some(self.hessian.clone());
                    self.history.clear();
                }
                self.history.push(Secant {
                    s: s.to_vec(),
                    y,
                    origin,
                });
                self.inverse = inverse;
                self.gradient = gradient;
                if self.coordinates.bonds_changed(&self.structure, dic_options) {
                    self.rebuild(free, gx, dic_options)
                } else {
                    self.refresh(free)
                }
            }
            // B̃ turned singular: the coordinates no longer describe the structure.
            Err(_) => self.rebuild(free, gx, dic_options),
        }
    }
}

/// B̃⁻¹ of a square B̃ by LU with partial pivoting: a quarter of the work of
/// the generalized inverse Bᵀ(B Bᵀ)⁻¹, which it equals for a square B̃.
///
/// A pivot below 1e-10 of the largest (B̃ numerically singular) is an error,
/// as the generalized inverse's failed Cholesky factor is.
fn square_inverse(b: &Mat<f64>) -> Result<Mat<f64>, DicError> {
    check_square(b)?;
    let lu = PartialPivLu::new(b.as_ref());
    let u = lu.U();
    let pivots: Vec<f64> = (0..u.nrows()).map(|i| u[(i, i)].abs()).collect();
    let largest = pivots.iter().copied().fold(0.0, f64::max);
    if !largest.is_finite() || pivots.iter().any(|&p| p.is_nan() || p <= 1e-10 * largest) {
        return Err(DicError::SingularJacobian { block: 0 });
    }
    let inverse = lu.inverse();
    if (0..inverse.ncols()).any(|j| inverse.col_as_slice(j).iter().any(|x| !x.is_finite())) {
        return Err(DicError::SingularJacobian { block: 0 });
    }
    Ok(inverse)
}

/// B̃ must be square: one coordinate per free Cartesian component.
fn check_square(b: &Mat<f64>) -> Result<(), DicError> {
    if b.nrows() == b.ncols() {
        Ok(())
    } else {
        Err(DicError::Length {
            what: "complete coordinates",
            expected: b.ncols(),
            found: b.nrows(),
        })
    }
}

/// H ← H + y yᵀ/(yᵀs) − (Hs)(Hs)ᵀ/(sᵀHs), skipped unless yᵀs > 0 (which keeps H positive definite).
fn bfgs_update(hessian: &mut Mat<f64>, s: &[f64], y: &[f64]) {
    let ys = super::dot(y, s);
    let hs = mul(hessian, s);
    let shs = super::dot(s, &hs);
    let scale = super::dot(s, s).sqrt() * super::dot(y, y).sqrt();
    if !(ys > 1e-12 * scale && shs > 0.0 && ys.is_finite() && shs.is_finite()) {
        return;
    }
    let n = s.len();
    for j in 0..n {
        let (yj, hsj) = (y[j] / ys, hs[j] / shs);
        let column = hessian.col_as_slice_mut(j);
        for i in 0..n {
            column[i] += y[i] * yj - hs[i] * hsj;
        }
    }
}

/// The internal-coordinate optimizer's state across steps.
pub(super) struct Internal {
    dic: DicOptions,
    trust: f64,
    state: Option<State>,
    trial: Point,
    /// The Cartesian L-BFGS of the first steps, until the largest force falls below `from_fmax`.
    cartesian: Option<Box<Lbfgs>>,
    /// The largest force (eV/Å) below which the CDIC steps begin.
    from_fmax: f64,
}

impl Internal {
    pub(super) fn new(options: &RelaxOptions, n: usize) -> Self {
        Self {
            dic: DicOptions::default(),
            trust: TRUST_MAX,
            state: None,
            trial: Point::zeros(n),
            cartesian: (options.internal_from_fmax > 0.0).then(|| Box::new(Lbfgs::new(options, n))),
            from_fmax: options.internal_from_fmax,
        }
    }

    pub(super) fn step(
        &mut self,
        objective: &mut Objective<'_>,
        point: &mut Point,
    ) -> Result<(), RelaxError> {
        if let Some(cartesian) = &mut self.cartesian {
            if super::largest_atom_norm(&point.gradient) >= self.from_fmax {
                return cartesian.step(objective, point);
            }
            // Once in CDICs the relaxation stays there, also if a force grows again.
            self.cartesian = None;
        }
        let coordinates_error =
            |step: usize| move |error: DicError| RelaxError::Coordinates { step, error };
        let step_index = objective.step;
        let free = objective.free.clone();
        let state = match &mut self.state {
            Some(state) => state,
            None => {
                // The objective's structure is the current point (its last evaluation).
                let state = State::new(&objective.structure, &free, &point.gradient, &self.dic)
                    .map_err(coordinates_error(step_index))?;
                self.state.insert(state)
            }
        };
        let mut rebuilt = false;
        loop {
            let Some(dq) = state.step(self.trust) else {
                // No usable Newton step (a broken Hessian): start again from the model.
                state
                    .rebuild(&free, &point.gradient, &self.dic)
                    .map_err(coordinates_error(step_index))?;
                state.history.clear();
                state.base = None;
                state.hessian = model_hessian(
                    &state.coordinates.system,
                    &state.structure,
                    &state.inverse,
                    &free,
                )
                .map_err(coordinates_error(step_index))?;
                if rebuilt {
                    return Err(RelaxError::SingularHessian { step: step_index });
                }
                rebuilt = true;
                continue;
            };
            let predicted = state.predicted(&dq);
            let (trial_structure, exact) = match state
                .coordinates
                .system
                .back_transform(&state.structure, &dq)
            {
                Ok(done) => (done.structure, true),
                Err(_) if !rebuilt => {
                    state
                        .rebuild(&free, &point.gradient, &self.dic)
                        .map_err(coordinates_error(step_index))?;
                    rebuilt = true;
                    continue;
                }
                Err(_) => (state.linear(&dq, &free), false),
            };
            for (k, &a) in free.iter().enumerate() {
                self.trial.x[3 * k..3 * k + 3].copy_from_slice(&trial_structure.positions[a]);
            }
            self.trial.energy = objective.evaluate(&self.trial.x, &mut self.trial.gradient)?;
            let change = self.trial.energy - point.energy;
            let quality = if predicted < 0.0 {
                change / predicted
            } else if change <= 0.0 {
                1.0
            } else {
                -f64::INFINITY
            };
            let moved: Vec<f64> = self
                .trial
                .x
                .iter()
                .zip(&point.x)
                .map(|(a, b)| a - b)
                .collect();
            let length = rms(&moved);
            if quality < -1.0 && self.trust > TRUST_MIN && length > 1.2 * TRUST_MIN {
                // Rejected: the energy rose by more than the predicted fall.
                self.trust = (self.trust.min(length) / 2.0).max(TRUST_MIN);
                continue;
            }
            if quality > 0.75 {
                self.trust = (self.trust * std::f64::consts::SQRT_2).min(TRUST_MAX);
            } else if quality < 0.25 {
                self.trust = (self.trust.min(length) / 2.0).max(TRUST_MIN);
            }
            let s = if exact {
                dq
            } else {
                // The coordinate step actually made (the map is not exact to first order).
                match (
                    state.coordinates.system.values(&trial_structure),
                    state.coordinates.system.values(&state.structure),
                ) {
                    (Ok(new), Ok(old)) => new.iter().zip(&old).map(|(a, b)| a - b).collect(),
                    _ => vec![0.0; dq.len()],
                }
            };
            state
                .accept(trial_structure, &self.trial.gradient, &s, &free, &self.dic)
                .map_err(coordinates_error(step_index))?;
            std::mem::swap(point, &mut self.trial);
            return Ok(());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use potentials::{Potential, Valence};
    use proptest::prelude::*;

    fn ethane_over_a_fixed_atom() -> Structure {
        // Ethane and one fixed oxygen atom below it: a molecule (one CDIC
        // subsystem with translations and rotations) next to a fixed atom
        // that moves the energy minimum off rigid-motion invariance.
        let mut s = Structure::new(
            vec![6, 6, 1, 1, 1, 1, 1, 1, 8],
            vec![
                [0.0, 0.0, 0.765],
                [0.0, 0.0, -0.765],
                [1.018, 0.0, 1.16],
                [-0.509, 0.882, 1.16],
                [-0.509, -0.882, 1.16],
                [-1.018, 0.0, -1.16],
                [0.509, -0.882, -1.16],
                [0.509, 0.882, -1.16],
                [0.0, 0.0, -3.8],
            ],
        );
        s.fixed[8] = true;
        s
    }

    fn energy_gradient(model: &dyn Potential, s: &Structure, free: &[usize]) -> (f64, Vec<f64>) {
        let mut forces = vec![[0.0; 3]; s.len()];
        let e = model.energy_forces(s, &mut forces).expect("energy");
        let g = free.iter().flat_map(|&a| forces[a].map(|f| -f)).collect();
        (e, g)
    }

    #[test]
    fn coordinates_are_complete_and_the_model_hessian_positive_definite() {
        let s = ethane_over_a_fixed_atom();
        let free = s.free_indices();
        let model = Valence::new(&s).expect("valence");
        let (_, g) = energy_gradient(&model, &s, &free);
        let state = State::new(&s, &free, &g, &DicOptions::default()).expect("state");
        let counts = state.coordinates.system.counts();
        // Ethane is one subsystem; the fixed oxygen has no coordinate.
        assert_eq!((counts.translations, counts.rotations), (3, 3));
        assert_eq!(counts.internal, 3 * 8 - 6);
        assert_eq!(counts.cartesian, 0);
        let evd = state.hessian.self_adjoint_eigen(Side::Lower).expect("evd");
        let s = evd.S().column_vector();
        assert!((0..s.nrows()).all(|i| s[i] > 0.0));
    }

    /// Ethane over three free silver atoms and a fixed one: a molecule with
    /// surroundings, and Cartesian atoms bonded to a fixed atom.
    fn ethane_over_silver() -> Structure {
        let ethane = ethane_over_a_fixed_atom();
        // A triangle of side 2.89 Å (Ag–Ag) 3 Å under the molecule, the fixed
        // atom 2.89 Å from each of its corners.
        let mut numbers = ethane.numbers;
        numbers[8] = 47;
        let mut positions = ethane.positions;
        positions[8] = [0.0, 0.0, -6.36];
        for (x, y) in [(1.669, 0.0), (-0.834, 1.445), (-0.834, -1.445)] {
            numbers.push(47);
            positions.push([x, y, -4.0]);
        }
        let mut s = Structure::new(numbers, positions);
        s.fixed[8] = true;
        s
    }

    fn state_of(s: &Structure) -> State {
        let free = s.free_indices();
        let gx = vec![0.0; 3 * free.len()];
        State::new(s, &free, &gx, &DicOptions::default()).expect("state")
    }

    /// The smallest and largest eigenvalue of a symmetric matrix.
    fn extreme_eigenvalues(h: &Mat<f64>) -> (f64, f64) {
        let evd = h.self_adjoint_eigen(Side::Lower).expect("evd");
        let s = evd.S().column_vector();
        (s[0], s[s.nrows() - 1])
    }

    #[test]
    fn an_isolated_molecule_keeps_its_rigid_curvatures_and_has_no_pairs() {
        let mut s = ethane_over_a_fixed_atom();
        s.positions[8] = [0.0, 0.0, -30.0];
        let state = state_of(&s);
        let around =
            surroundings(&state.coordinates.system, &s, &s.free_indices()).expect("surroundings");
        assert_eq!(around.surrounded, vec![false]);
        assert!(around.pairs.is_none());
        // The first coordinate is a translation: the full rigid curvature.
        assert_eq!(state.hessian[(0, 0)], RIGID_CURVATURE);
    }

    #[test]
    fn a_molecule_over_metal_atoms_gets_soft_rigid_motions_and_pair_curvatures() {
        let s = ethane_over_silver();
        let free = s.free_indices();
        let state = state_of(&s);
        let system = &state.coordinates.system;
        let counts = system.counts();
        assert_eq!((counts.translations, counts.cartesian), (3, 9));
        let around = surroundings(system, &s, &free).expect("surroundings");
        assert_eq!(around.surrounded, vec![true, false]);
        let pairs = around.pairs.expect("pairs");
        // Symmetric and positive semi-definite, nothing between two atoms of
        // the molecule (its own primitives model those).
        for i in 0..pairs.nrows() {
            for j in 0..pairs.ncols() {
                assert!((pairs[(i, j)] - pairs[(j, i)]).abs() < 1e-12);
            }
        }
        assert!(extreme_eigenvalues(&pairs).0 > -1e-10);
        assert_eq!(pairs[(0, 3)], 0.0);
        // The fixed silver atom holds the free ones: a uniform shift of the
        // free atoms costs curvature (it would not without a fixed atom).
        let shift: Vec<f64> = (0..pairs.nrows()).map(|i| f64::from(i % 3 == 2)).collect();
        assert!(super::super::dot(&shift, &mul(&pairs, &shift)) > 1e-3);
        let (low, _) = extreme_eigenvalues(&state.hessian);
        assert!(low > 0.0, "model Hessian not positive definite: {low}");
        assert!(state.hessian[(0, 0)] < RIGID_CURVATURE);
    }

    /// A secant pair whose step began farther than `TRUST_MAX` from the
    /// current structure is left out of the replay; within reach it is replayed.
    #[test]
    fn secants_measured_far_away_are_not_replayed() {
        let s = ethane_over_silver();
        let free = s.free_indices();
        let mut state = state_of(&s);
        let model = state.hessian.clone();
        let n = model.nrows();
        let unit = |i: usize| -> Vec<f64> { (0..n).map(|j| f64::from(i == j)).collect() };
        let here = free_positions(&s, &free);
        // 0.5 Å along x for every free atom: rms 0.5 Å > TRUST_MAX.
        let far: Vec<f64> = here
            .iter()
            .enumerate()
            .map(|(k, x)| if k % 3 == 0 { x + 0.5 } else { *x })
            .collect();
        let stiff: Vec<f64> = unit(0).iter().map(|x| 100.0 * x).collect();
        let newest_y: Vec<f64> = mul(&model, &unit(7)).iter().map(|x| 0.5 * x).collect();
        let history = |origin: Vec<f64>| {
            vec![
                Secant {
                    s: unit(0),
                    y: stiff.clone(),
                    origin,
                },
                Secant {
                    s: unit(7),
                    y: newest_y.clone(),
                    origin: far.clone(),
                },
            ]
        };
        // Only the newest pair (always replayed, though begun far away).
        let mut expected = model.clone();
        bfgs_update(&mut expected, &unit(7), &newest_y);
        state.history = history(far.clone());
        state.refresh(&free).expect("refresh");
        for i in 0..n {
            for j in 0..n {
                assert!((state.hessian[(i, j)] - expected[(i, j)]).abs() < 1e-9);
            }
        }
        // Begun here, the stiff pair is replayed: its curvature holds along its step.
        state.history = history(here);
        state.refresh(&free).expect("refresh");
        assert!(state.hessian[(0, 0)] > 10.0 * expected[(0, 0)]);
    }

    #[test]
    fn without_fixed_atoms_a_uniform_shift_costs_no_pair_curvature() {
        let mut s = ethane_over_silver();
        s.fixed[8] = false;
        let free = s.free_indices();
        let state = state_of(&s);
        let pairs = surroundings(&state.coordinates.system, &s, &free)
            .expect("surroundings")
            .pairs
            .expect("pairs");
        for axis in 0..3 {
            let shift: Vec<f64> = (0..pairs.nrows())
                .map(|i| f64::from(i % 3 == axis))
                .collect();
            let image = mul(&pairs, &shift);
            assert!(image.iter().all(|x| x.abs() < 1e-12), "{image:?}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// The pair curvatures turn with the structure: H(R x) = R H(x) Rᵀ
        /// atom block by atom block (a non-periodic structure).
        #[test]
        fn pair_curvatures_rotate_with_the_structure(
            axis in proptest::collection::vec(-1.0f64..1.0, 3),
            angle in -3.0f64..3.0,
            rattle in proptest::collection::vec(-0.2f64..0.2, 36),
        ) {
            let norm = axis.iter().map(|x| x * x).sum::<f64>().sqrt();
            prop_assume!(norm > 1e-3);
            let (sin, cos) = (0.5 * angle).sin_cos();
            let r = atoms::superpose::rotation_matrix([
                cos,
                sin * axis[0] / norm,
                sin * axis[1] / norm,
                sin * axis[2] / norm,
            ]);
            let mut s = ethane_over_silver();
            for (a, p) in s.positions.iter_mut().enumerate() {
                for c in 0..3 {
                    p[c] += rattle[3 * a + c];
                }
            }
            let mut turned = s.clone();
            for p in &mut turned.positions {
                let q = *p;
                *p = [0, 1, 2].map(|i| (0..3).map(|j| r[i][j] * q[j]).sum());
            }
            let free = s.free_indices();
            let system = CoordinateSystem::cdic(&s, &[(0..8).collect()], &DicOptions::default())
                .expect("coordinates");
            let h = surroundings(&system, &s, &free).expect("pairs").pairs.expect("pairs");
            let turned_system =
                CoordinateSystem::cdic(&turned, &[(0..8).collect()], &DicOptions::default())
                    .expect("coordinates");
            let g = surroundings(&turned_system, &turned, &free)
                .expect("pairs")
                .pairs
                .expect("pairs");
            for a in 0..free.len() {
                for b in 0..free.len() {
                    for i in 0..3 {
                        for j in 0..3 {
                            let rotated: f64 = (0..3)
                                .map(|k| {
                                    (0..3)
                                        .map(|l| r[i][k] * h[(3 * a + k, 3 * b + l)] * r[j][l])
                                        .sum::<f64>()
                                })
                                .sum();
                            prop_assert!((g[(3 * a + i, 3 * b + j)] - rotated).abs() < 1e-9);
                        }
                    }
                }
            }
        }

        /// g_q = (B̃ᵀ)⁻¹ g_x is the derivative of the energy along each
        /// coordinate: central differences of E at back-transformed
        /// displacements ± h δ agree with g_q · δ.
        #[test]
        fn coordinate_gradient_matches_finite_differences(
            direction in proptest::collection::vec(-1.0f64..1.0, 24),
            rattle in proptest::collection::vec(-0.1f64..0.1, 27),
        ) {
            let mut s = ethane_over_a_fixed_atom();
            for a in 0..8 {
                for c in 0..3 {
                    s.positions[a][c] += rattle[3 * a + c];
                }
            }
            let free = s.free_indices();
            let model = Valence::new(&ethane_over_a_fixed_atom()).expect("valence");
            let (_, g) = energy_gradient(&model, &s, &free);
            let state = State::new(&s, &free, &g, &DicOptions::default())
                .expect("state");
            let h = 1e-5;
            let energy_at = |sign: f64| {
                let step: Vec<f64> = direction.iter().map(|d| sign * h * d).collect();
                let moved = state.coordinates.system.back_transform(&s, &step).expect("back-transform");
                energy_gradient(&model, &moved.structure, &free).0
            };
            let numeric = (energy_at(1.0) - energy_at(-1.0)) / (2.0 * h);
            let analytic = super::super::dot(&state.gradient, &direction);
            let scale = analytic.abs().max(1e-2);
            prop_assert!((numeric - analytic).abs() < 1e-5 * scale.max(1.0), "{numeric} vs {analytic}");
        }
    }
}
