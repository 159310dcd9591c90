//! The minima store: unique minima, their visits, and duplicate detection.
//!
//! # What makes two relaxed structures one minimum
//!
//! Every relaxed structure is first *polished*: the search relaxes it on to
//! `polish_fmax` (default 3e-4 eV/Å) before it is compared or stored, so two
//! relaxations into one basin that stopped at the search's `fmax` (0.025 eV/Å,
//! the seed paper's) on different sides of a flat minimum end up next to each
//! other ([`relax_polished`], called by the search for every relaxation; the
//! polish steps count as relaxation steps and energy evaluations). Two polished structures are then the same minimum when their
//! energies agree within `energy_tolerance` (default 1e-3 eV) and their
//! geometries match under the problem's symmetry. What "match" means depends
//! on whether the system has molecules ([`Identity`]):
//!
//! - **Conformers** (systems with molecules: a molecule in the gas phase, an
//!   adsorbate on a surface): every atom of the molecules is compared,
//!   hydrogens included, and the root-mean-square deviation must be at most
//!   `rmsd_tolerance` (default 0.125 Å) under some permutation that maps the
//!   molecules' bond graph (the reference's molecular bonds) onto itself —
//!   so a methyl group turned by 120° or a carboxylate's two oxygens swapped
//!   are one conformer, while a methyl turned by 60° (staggered against
//!   eclipsed) or an OH turned to the other side is another, as the seed
//!   paper counts conformers — and
//!   - in the gas phase, the best rigid superposition (Horn's quaternion
//!     method), and with `mirror_images` the mirror image too; atoms outside
//!     the molecules, if any, are compared as well;
//!   - under periodic boundaries, one of the substrate's symmetry operations
//!     (see below) with the lattice translations (minimum image): site and
//!     orientation identity, the seed paper's "symmetry-inequivalent positions
//!     and orientations". The substrate itself (the atoms outside the
//!     molecules) is not compared, so its own relaxation never makes two
//!     minima different.
//! - **Atoms** (no molecules: Lennard-Jones or metal clusters, bare slabs):
//!   every atom (every free atom under periodic boundaries) must lie within
//!   `position_tolerance` (default 0.1 Å, or σ) of its partner after the best
//!   symmetry operation and permutation of like atoms; in the gas phase any
//!   rigid motion (and, with `mirror_images`, inversion); under periodic
//!   boundaries the substrate symmetries below.
//!
//! The substrate symmetries (periodic systems with atoms outside the
//! molecules, e.g. a slab) are found once from the reference (the relaxed
//! start): rotations about the surface normal and mirror planes containing it
//! that map the lattice and the substrate onto themselves, every atom within
//! `symmetry_tolerance` (default 0.3 Å, so that the surface's relaxation under
//! the start's adsorbate does not hide them), combined with the translations
//! that do so (for a (2×2) fcc(111) slab: C3v times four primitive
//! translations).
//!
//! The start (minimum 0) is stored like any other minimum, so a relaxation
//! that ends in the start's basin is a revisit of the start by this same
//! definition.
//!
//! # How it is computed
//!
//! A cheap fingerprint screens candidates first: for each pair of elements,
//! the sorted list of (minimum-image) distances between compared atoms (all
//! pairs but fixed–fixed ones for atom identity). It is invariant under all
//! the operations above, and the screen never discards a true duplicate: two
//! structures within `position_tolerance` of each other have sorted lists that
//! differ by at most twice that per entry; two structures m atoms of which lie
//! within an RMSD δ have lists whose squared differences sum to at most
//! 2(m − 1)·m·δ² (rearrangement inequality). Survivors are superposed: in the
//! gas phase, starting rotations come from the atoms' own order (atoms keep
//! their indices during a search; conformers only) and from matching an
//! anchor pair of atoms, each refined by alternating optimal assignment
//! (Hungarian, within classes of equivalent atoms) and superposition; under
//! periodic boundaries every substrate symmetry is tried with an optimal
//! assignment. Equivalent atoms are those of one element for atom identity,
//! and one colour of the bond graph's colour refinement (Weisfeiler–Lehman:
//! element, then the multiset of neighbours' colours, repeated) for
//! conformers; a conformer match counts only when its permutation maps every
//! compared bond onto a compared bond, i.e. is a graph automorphism.

use atoms::{CellError, Structure};
use serde::{Deserialize, Serialize};

use potentials::Potential;

use crate::classify::{self, Classification, ClassifyError, Molecules};
use crate::geometry::{self, assignment};
use atoms::Lattice;
use atoms::superpose::best_rotation;
use atoms::vector::{IDENTITY, apply, cross, dot, matmul, norm, sub};
use relax::{RelaxError, RelaxOptions, Relaxed};

/// Default `energy_tolerance` (eV, or ε).
pub const DEFAULT_ENERGY_TOLERANCE: f64 = 1e-3;
/// Default `position_tolerance` of atom identity (Å, or σ).
pub const DEFAULT_POSITION_TOLERANCE: f64 = 0.1;
/// Default `rmsd_tolerance` of conformer identity (Å).
pub const DEFAULT_RMSD_TOLERANCE: f64 = 0.125;
/// Default `polish_fmax` (eV/Å, or ε/σ).
pub const DEFAULT_POLISH_FMAX: f64 = 3e-4;
/// Default `symmetry_tolerance` (Å, or σ).
pub const DEFAULT_SYMMETRY_TOLERANCE: f64 = 0.3;

/// Bond tolerance used by [`Comparer::new`] to find the molecular graph (Å; the seed paper's 0.5).
const BOND_TOLERANCE: f64 = 0.5;

/// Settings of duplicate detection (the config's `[duplicates]` table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DuplicateOptions {
    /// Energies closer than this are candidates for the same minimum (eV, or ε in reduced units).
    pub energy_tolerance: f64,
    /// Atom identity (no molecules): largest displacement of any atom between two
    /// structures of the same minimum after the best symmetry operation and permutation (Å, or σ).
    pub position_tolerance: f64,
    /// Conformer identity (molecules): largest root-mean-square deviation of the
    /// compared atoms (every molecule atom) within one minimum (Å).
    pub rmsd_tolerance: f64,
    /// Gas phase only: a minimum and its mirror image count as one (as GMIN counts them).
    pub mirror_images: bool,
    /// Every relaxed structure is relaxed on to this largest force before it is
    /// compared and stored (eV/Å, or ε/σ); a value ≥ the `[relax]` fmax polishes nothing.
    pub polish_fmax: f64,
    /// A substrate symmetry must map every substrate atom of the reference within
    /// this of a like atom (Å, or σ): loose enough that the surface's relaxation
    /// under the adsorbate does not hide its symmetry, tight enough to tell
    /// stacking sites apart (≥ 1.5 Å on close-packed metal surfaces).
    pub symmetry_tolerance: f64,
}

impl Default for DuplicateOptions {
    fn default() -> Self {
        Self {
            energy_tolerance: DEFAULT_ENERGY_TOLERANCE,
            position_tolerance: DEFAULT_POSITION_TOLERANCE,
            rmsd_tolerance: DEFAULT_RMSD_TOLERANCE,
            mirror_images: true,
            polish_fmax: DEFAULT_POLISH_FMAX,
            symmetry_tolerance: DEFAULT_SYMMETRY_TOLERANCE,
        }
    }
}

impl DuplicateOptions {
    /// Check that every tolerance is a finite number > 0, naming the first that is not.
    pub fn validate(&self) -> Result<(), StoreError> {
        check_positive("energy_tolerance", self.energy_tolerance)?;
        check_positive("position_tolerance", self.position_tolerance)?;
        check_positive("rmsd_tolerance", self.rmsd_tolerance)?;
        check_positive("polish_fmax", self.polish_fmax)?;
        check_positive("symmetry_tolerance", self.symmetry_tolerance)
    }
}

/// Why duplicate detection could not be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StoreError {
    /// A tolerance is not a positive finite number.
    #[error("duplicate option `{key}` = {value}: expected a finite number > 0")]
    Tolerance {
        /// The option's name.
        key: &'static str,
        /// Its value.
        value: f64,
    },
    /// The reference's cell is unusable.
    #[error("cell: {0}")]
    Cell(CellError),
    /// The molecular bonds of the reference could not be found.
    #[error("molecular graph: {0}")]
    Bonds(ClassifyError),
    /// A structure does not match the reference's atoms.
    #[error("structure has atoms {found:?}, the reference {expected:?}")]
    Atoms {
        /// The reference's atomic numbers summary.
        expected: String,
        /// The structure's.
        found: String,
    },
}

// Wrapped errors are part of the message, not a `source()` (see dic::DicError).
impl From<CellError> for StoreError {
    fn from(error: CellError) -> Self {
        StoreError::Cell(error)
    }
}

impl From<ClassifyError> for StoreError {
    fn from(error: ClassifyError) -> Self {
        StoreError::Bonds(error)
    }
}

/// How structures are compared: decided by whether the system has molecules.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Identity {
    /// No molecules: every (free) atom within `position_tolerance`, like atoms interchangeable.
    Atoms,
    /// Molecules: every molecule atom within `rmsd_tolerance` RMSD under the
    /// bond graph's automorphisms.
    Conformers,
}

/// A rigid operation x → R x + t (Å).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SymmetryOp {
    /// The rotation or reflection R.
    pub rotation: [[f64; 3]; 3],
    /// The translation t in Å.
    pub translation: [f64; 3],
}

impl SymmetryOp {
    /// R x + t.
    pub fn apply(&self, x: [f64; 3]) -> [f64; 3] {
        let r = apply(&self.rotation, x);
        [
            r[0] + self.translation[0],
            r[1] + self.translation[1],
            r[2] + self.translation[2],
        ]
    }
}

/// Per element pair, the sorted interatomic distances: a screen for duplicates.
#[derive(Clone, Debug, PartialEq)]
pub struct Fingerprint {
    lists: Vec<((u8, u8), Vec<f64>)>,
}

/// An optimal assignment of compared atoms of one structure to another's.
struct Matching {
    /// Largest distance of an assigned pair (Å).
    worst: f64,
    /// Sum of squared distances (Å²).
    sum_sq: f64,
    /// (atom of the moved structure, atom of the target).
    pairs: Vec<(usize, usize)>,
}

/// Decides whether two relaxed structures of one system are the same minimum.
#[derive(Clone, Debug)]
pub struct Comparer {
    options: DuplicateOptions,
    numbers: Vec<u8>,
    fixed: Vec<bool>,
    lattice: Option<Lattice>,
    /// Substrate symmetries (periodic systems with a substrate); empty otherwise.
    operations: Vec<SymmetryOp>,
    substrate: Vec<usize>,
    identity: Identity,
    /// The atoms compared, ascending.
    compared: Vec<usize>,
    /// Per atom, its class of interchangeable atoms (`u32::MAX` when not compared).
    class: Vec<u32>,
    /// Bonds among compared atoms (conformer identity), pairs i < j, sorted.
    bonds: Vec<[usize; 2]>,
}

fn check_positive(key: &'static str, value: f64) -> Result<(), StoreError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(StoreError::Tolerance { key, value })
    }
}

/// Rotation by `angle` rad about unit axis `n` (Rodrigues).
fn rotation_about(n: [f64; 3], angle: f64) -> [[f64; 3]; 3] {
    let (s, c) = angle.sin_cos();
    let mut r = [[0.0; 3]; 3];
    let cross = [[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = (1.0 - c) * n[i] * n[j] + s * cross[i][j] + if i == j { c } else { 0.0 };
        }
    }
    r
}

/// Sort `list` as `sort_unstable_by(f64::total_cmp)` does. Distances have
/// no sign bit set (they are +0 or more, or a positive NaN), and for such
/// values the order of total_cmp is that of their bits as unsigned
/// integers, which compare without total_cmp's work per comparison (the
/// sort took 3.2 % of an LJ38 search, of the duplicate check's 11.3 %; 4.5
/// against 6.1 µs for 703 distances, 20.9 against 27.8 for 2775, where a
/// byte-wise radix sort took 7.9 and 30.6). Values equal under total_cmp
/// have the same bits, so the unstable sort gives the same list.
fn sort_distances(list: &mut [f64]) {
    if list.iter().any(|d| d.is_sign_negative()) {
        list.sort_unstable_by(f64::total_cmp);
        return;
    }
    list.sort_unstable_by_key(|d| d.to_bits());
}

/// Colour refinement of the graph on `atoms` with `bonds`, starting from
/// `initial` colours: per atom of the structure (length `n`), the stable
/// colour, `u32::MAX` for atoms not in `atoms`. Automorphic atoms always share
/// a colour.
fn refine_colours(n: usize, atoms: &[usize], bonds: &[[usize; 2]], initial: &[u64]) -> Vec<u32> {
    let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); n];
    for &[i, j] in bonds {
        neighbours[i].push(j);
        neighbours[j].push(i);
    }
    let rank = |signatures: &[(usize, Vec<u64>)]| -> Vec<u32> {
        let mut distinct: Vec<&Vec<u64>> = signatures.iter().map(|(_, s)| s).collect();
        distinct.sort();
        distinct.dedup();
        let mut colours = vec![u32::MAX; n];
        for (atom, signature) in signatures {
            colours[*atom] = distinct.binary_search(&signature).unwrap_or(0) as u32;
        }
        colours
    };
    let first: Vec<(usize, Vec<u64>)> = atoms.iter().map(|&i| (i, vec![initial[i]])).collect();
    let mut colours = rank(&first);
    let count = |c: &[u32]| {
        let mut v: Vec<u32> = atoms.iter().map(|&i| c[i]).collect();
        v.sort_unstable();
        v.dedup();
        v.len()
    };
    let mut classes = count(&colours);
    loop {
        let signatures: Vec<(usize, Vec<u64>)> = atoms
            .iter()
            .map(|&i| {
                let mut around: Vec<u64> =
                    neighbours[i].iter().map(|&j| colours[j] as u64).collect();
                around.sort_unstable();
                let mut signature = vec![colours[i] as u64];
                signature.extend(around);
                (i, signature)
            })
            .collect();
        let next = rank(&signatures);
        let next_classes = count(&next);
        colours = next;
        if next_classes == classes {
            return colours;
        }
        classes = next_classes;
    }
}

impl Comparer {
    /// A comparer for structures like `reference` (ideally the relaxed start),
    /// whose molecules are `molecule_atoms` (their bonds found with the seed
    /// paper's 0.5 Å tolerance); the other atoms are the substrate.
    pub fn new(
        reference: &Structure,
        molecule_atoms: &[usize],
        options: DuplicateOptions,
    ) -> Result<Self, StoreError> {
        let mut atoms = molecule_atoms.to_vec();
        atoms.sort_unstable();
        atoms.dedup();
        let bonds = classify::bonds_among(reference, &atoms, BOND_TOLERANCE)?;
        Self::with_bonds(reference, &atoms, &bonds, options)
    }

    /// A comparer for the search's `molecules` (their atoms and reference bonds).
    pub fn for_molecules(
        reference: &Structure,
        molecules: &Molecules,
        options: DuplicateOptions,
    ) -> Result<Self, StoreError> {
        Self::with_bonds(
            reference,
            molecules.atoms(),
            molecules.reference_bonds(),
            options,
        )
    }

    /// A comparer for molecules made of `molecule_atoms` bonded by
    /// `bonds` (atom pairs); the other atoms are the substrate.
    pub fn with_bonds(
        reference: &Structure,
        molecule_atoms: &[usize],
        bonds: &[[usize; 2]],
        options: DuplicateOptions,
    ) -> Result<Self, StoreError> {
        options.validate()?;
        let mut sorted = molecule_atoms.to_vec();
        sorted.sort_unstable();
        sorted.dedup();
        let molecule_atoms = &sorted[..];
        let n = reference.len();
        let lattice = reference.lattice()?;
        let in_molecule = |i: usize| molecule_atoms.binary_search(&i).is_ok();
        let substrate: Vec<usize> = (0..n).filter(|&i| !in_molecule(i)).collect();
        let (identity, compared, class, compared_bonds) = if molecule_atoms.is_empty() {
            let compared: Vec<usize> = if lattice.is_some() {
                (0..n).filter(|&i| !reference.fixed[i]).collect()
            } else {
                (0..n).collect()
            };
            let class = reference.numbers.iter().map(|&z| z as u32).collect();
            (Identity::Atoms, compared, class, Vec::new())
        } else {
            // Every atom of the molecules, hydrogens too: an OH turned to the
            // other side or a methyl turned by 60° is another conformer (the
            // seed paper counts them), while the automorphisms below make a
            // methyl turned by 120° the same one.
            let mut compared = molecule_atoms.to_vec();
            if lattice.is_none() {
                compared.extend(substrate.iter().copied());
            }
            compared.sort_unstable();
            let is_compared = |i: usize| compared.binary_search(&i).is_ok();
            let mut kept: Vec<[usize; 2]> = bonds
                .iter()
                .map(|&[i, j]| [i.min(j), i.max(j)])
                .filter(|&[i, j]| is_compared(i) && is_compared(j))
                .collect();
            kept.sort_unstable();
            kept.dedup();
            let initial: Vec<u64> = (0..n)
                .map(|i| 2 * reference.numbers[i] as u64 + u64::from(in_molecule(i)))
                .collect();
            let class = refine_colours(n, &compared, &kept, &initial);
            (Identity::Conformers, compared, class, kept)
        };
        let mut comparer = Self {
            options,
            numbers: reference.numbers.clone(),
            fixed: reference.fixed.clone(),
            lattice,
            operations: Vec::new(),
            substrate,
            identity,
            compared,
            class,
            bonds: compared_bonds,
        };
        if comparer.lattice.is_some() && !comparer.substrate.is_empty() {
            comparer.operations = comparer.substrate_symmetries(reference);
        }
        Ok(comparer)
    }

    /// The duplicate settings.
    pub fn options(&self) -> &DuplicateOptions {
        &self.options
    }

    /// Atom or conformer identity.
    pub fn identity(&self) -> Identity {
        self.identity
    }

    /// The atoms whose positions are compared, ascending.
    pub fn compared_atoms(&self) -> &[usize] {
        &self.compared
    }

    /// The substrate's symmetry operations found (periodic systems; identity first).
    pub fn operations(&self) -> &[SymmetryOp] {
        &self.operations
    }

    /// The tolerance of the deviation [`Comparer::superpose`] reports (Å, or σ).
    fn tolerance(&self) -> f64 {
        match self.identity {
            Identity::Atoms => self.options.position_tolerance,
            Identity::Conformers => self.options.rmsd_tolerance,
        }
    }

    /// Rotations and reflections keeping the surface normal (for two periodic
    /// axes; only the identity otherwise), combined with every translation
    /// that maps the reference's substrate onto itself.
    fn substrate_symmetries(&self, reference: &Structure) -> Vec<SymmetryOp> {
        let Some(lattice) = &self.lattice else {
            return Vec::new();
        };
        let tolerance = self.options.symmetry_tolerance;
        let vectors = lattice.periodic_vectors();
        let mut rotations = vec![IDENTITY];
        if vectors.len() == 2 {
            let (a, b) = (vectors[0], vectors[1]);
            let normal = cross(a, b);
            let n = normal.map(|x| x / norm(normal));
            let e1 = a.map(|x| x / norm(a));
            let e2 = cross(n, e1);
            let mut mirror = IDENTITY;
            for i in 0..3 {
                for j in 0..3 {
                    mirror[i][j] -= 2.0 * e2[i] * e2[j];
                }
            }
            let is_lattice_vector = |v: [f64; 3]| {
                let f = lattice.fractional(v);
                f.iter().all(|x| (x - x.round()).abs() < 1e-3)
            };
            for k in 0..12 {
                let r = rotation_about(n, k as f64 * std::f64::consts::PI / 6.0);
                for candidate in [r, matmul(&r, &mirror)] {
                    if candidate
                        .iter()
                        .flatten()
                        .zip(IDENTITY.iter().flatten())
                        .all(|(x, y)| (x - y).abs() < 1e-9)
                    {
                        continue;
                    }
                    if is_lattice_vector(apply(&candidate, a))
                        && is_lattice_vector(apply(&candidate, b))
                    {
                        rotations.push(candidate);
                    }
                }
            }
        }
        let first = self.substrate[0];
        let mut operations = Vec::new();
        for rotation in rotations {
            let image_of_first = apply(&rotation, reference.positions[first]);
            for &j in &self.substrate {
                if self.numbers[j] != self.numbers[first] {
                    continue;
                }
                let op = SymmetryOp {
                    rotation,
                    translation: sub(reference.positions[j], image_of_first),
                };
                let maps_substrate = self.substrate.iter().all(|&i| {
                    let p = op.apply(reference.positions[i]);
                    self.substrate.iter().any(|&k| {
                        self.numbers[k] == self.numbers[i]
                            && norm(lattice.minimum_image(sub(reference.positions[k], p)).0)
                                <= tolerance
                    })
                });
                let known = operations.iter().any(|known: &SymmetryOp| {
                    known.rotation == op.rotation
                        && norm(
                            lattice
                                .minimum_image(sub(known.translation, op.translation))
                                .0,
                        ) < 1e-6
                });
                if maps_substrate && !known {
                    operations.push(op);
                }
            }
        }
        operations
    }

    fn check_atoms(&self, structure: &Structure) -> Result<(), StoreError> {
        if structure.numbers != self.numbers {
            return Err(StoreError::Atoms {
                expected: atoms::structure::formula_of(self.numbers.iter().copied()),
                found: atoms::structure::formula_of(structure.numbers.iter().copied()),
            });
        }
        Ok(())
    }

    /// The distance fingerprint of `structure`: distances between compared
    /// atoms (for atom identity all pairs but those of two fixed atoms).
    pub fn fingerprint(&self, structure: &Structure) -> Result<Fingerprint, StoreError> {
        self.check_atoms(structure)?;
        let n = structure.len();
        let all: Vec<usize> = (0..n).collect();
        let atoms = match self.identity {
            Identity::Atoms => &all,
            Identity::Conformers => &self.compared,
        };
        let pairs = atoms.len() * atoms.len().saturating_sub(1) / 2;
        if let [first, _, ..] = atoms[..]
            && self.lattice.is_none()
            && atoms
                .iter()
                .all(|&i| self.numbers[i] == self.numbers[first])
            && !(self.identity == Identity::Atoms && atoms.iter().any(|&i| self.fixed[i]))
        {
            // Two atoms or more of one element in free space, no fixed
            // pair to leave out (a cluster): the one list the loop below
            // would make, each row of distances in a plain loop, the same
            // values (displacement without a lattice is b − a).
            let mut list = Vec::with_capacity(pairs);
            for (a, &i) in atoms.iter().enumerate() {
                let p = structure.positions[i];
                list.extend(
                    atoms[a + 1..]
                        .iter()
                        .map(|&j| norm(sub(structure.positions[j], p))),
                );
            }
            sort_distances(&mut list);
            let z = self.numbers[first];
            return Ok(Fingerprint {
                lists: vec![((z, z), list)],
            });
        }
        // A few element pairs at most, so a list searched in order; the
        // first list gets room for every pair (one element: no regrowth).
        let mut lists: Vec<((u8, u8), Vec<f64>)> = Vec::new();
        for (a, &i) in atoms.iter().enumerate() {
            for &j in &atoms[a + 1..] {
                if self.fixed[i] && self.fixed[j] && self.identity == Identity::Atoms {
                    continue;
                }
                let (zi, zj) = (self.numbers[i], self.numbers[j]);
                let key = (zi.min(zj), zi.max(zj));
                let d = norm(geometry::displacement(
                    self.lattice.as_ref(),
                    structure.positions[i],
                    structure.positions[j],
                ));
                match lists.iter_mut().find(|(k, _)| *k == key) {
                    Some((_, list)) => list.push(d),
                    None => {
                        let mut list = Vec::with_capacity(if lists.is_empty() { pairs } else { 0 });
                        list.push(d);
                        lists.push((key, list));
                    }
                }
            }
        }
        lists.sort_unstable_by_key(|(key, _)| *key);
        for (_, list) in &mut lists {
            sort_distances(list);
        }
        Ok(Fingerprint { lists })
    }

    /// `true` when the fingerprints allow the structures to be the same minimum.
    pub fn fingerprints_match(&self, a: &Fingerprint, b: &Fingerprint) -> bool {
        if a.lists.len() != b.lists.len()
            || a.lists
                .iter()
                .zip(&b.lists)
                .any(|((ka, la), (kb, lb))| ka != kb || la.len() != lb.len())
        {
            return false;
        }
        let differences = a
            .lists
            .iter()
            .zip(&b.lists)
            .flat_map(|((_, la), (_, lb))| la.iter().zip(lb).map(|(x, y)| (x - y).abs()));
        match self.identity {
            Identity::Atoms => {
                let limit = 2.0 * self.options.position_tolerance;
                differences.into_iter().all(|d| d <= limit)
            }
            Identity::Conformers => {
                let m = self.compared.len() as f64;
                let limit = 2.0 * (m - 1.0).max(0.0) * m * self.options.rmsd_tolerance.powi(2);
                differences.map(|d| d * d).sum::<f64>() <= limit
            }
        }
    }

    /// The deviation between `a` and `b` after the best symmetry operation and
    /// permutation found, if within tolerance: the largest atom displacement
    /// for atom identity, the RMSD of the compared atoms for conformers (Å).
    pub fn superpose(&self, a: &Structure, b: &Structure) -> Option<f64> {
        self.superpose_until(a, b, 0.25 * self.tolerance())
    }

    /// `true` when `a` and `b` superpose within tolerance: [`Comparer::superpose`]
    /// `.is_some()`, with the search ended at the first acceptable match
    /// instead of going on for a closer one.
    pub fn superposes(&self, a: &Structure, b: &Structure) -> bool {
        self.superpose_until(a, b, self.tolerance()).is_some()
    }

    /// The best deviation found by a search that ends at the first one
    /// within `enough` (Å).
    fn superpose_until(&self, a: &Structure, b: &Structure, enough: f64) -> Option<f64> {
        match &self.lattice {
            None => self.superpose_gas(a, b, enough),
            Some(lattice) => self.superpose_periodic(lattice, a, b, enough),
        }
    }

    /// `true` when `a` and `b` (energies `ea`, `eb`) are the same minimum.
    pub fn same(&self, a: &Structure, ea: f64, b: &Structure, eb: f64) -> Result<bool, StoreError> {
        if (ea - eb).abs() > self.options.energy_tolerance {
            return Ok(false);
        }
        if !self.fingerprints_match(&self.fingerprint(a)?, &self.fingerprint(b)?) {
            return Ok(false);
        }
        Ok(self.superposes(a, b))
    }

    /// Assign the compared atoms of `moved` to those of `target` class by class
    /// (squared distance, minimum image); `None` when an atom has no partner
    /// near enough for any assignment to be within tolerance.
    fn assign(&self, moved: &[[f64; 3]], target: &[[f64; 3]]) -> Option<Matching> {
        let tolerance = self.tolerance();
        // The farthest any one atom may be from its partner.
        let reach = match self.identity {
            Identity::Atoms => tolerance,
            Identity::Conformers => tolerance * (self.compared.len() as f64).sqrt(),
        };
        let mut classes: Vec<u32> = self.compared.iter().map(|&i| self.class[i]).collect();
        classes.sort_unstable();
        classes.dedup();
        let mut matching = Matching {
            worst: 0.0,
            sum_sq: 0.0,
            pairs: Vec::with_capacity(self.compared.len()),
        };
        for class in classes {
            let group: Vec<usize> = self
                .compared
                .iter()
                .copied()
                .filter(|&i| self.class[i] == class)
                .collect();
            let m = group.len();
            let mut cost = vec![0.0; m * m];
            for (r, &i) in group.iter().enumerate() {
                let mut nearest = f64::INFINITY;
                for (c, &j) in group.iter().enumerate() {
                    let d = geometry::displacement(self.lattice.as_ref(), target[j], moved[i]);
                    cost[r * m + c] = dot(d, d);
                    nearest = nearest.min(cost[r * m + c]);
                }
                if nearest.sqrt() > reach {
                    return None;
                }
            }
            let columns = if m == 1 {
                vec![0]
            } else {
                assignment(&cost, m)
            };
            for (r, &c) in columns.iter().enumerate() {
                let squared = cost[r * m + c];
                matching.worst = matching.worst.max(squared.sqrt());
                matching.sum_sq += squared;
                matching.pairs.push((group[r], group[c]));
            }
        }
        Some(matching)
    }

    /// The deviation a matching stands for (largest distance or RMSD, Å).
    fn deviation(&self, matching: &Matching) -> f64 {
        match self.identity {
            Identity::Atoms => matching.worst,
            Identity::Conformers => (matching.sum_sq / self.compared.len().max(1) as f64).sqrt(),
        }
    }

    /// `true` when the matching's permutation maps every compared bond onto a compared bond.
    fn is_automorphism(&self, pairs: &[(usize, usize)]) -> bool {
        if self.bonds.is_empty() {
            return true;
        }
        let mut image = vec![usize::MAX; self.numbers.len()];
        for &(i, j) in pairs {
            image[i] = j;
        }
        self.bonds.iter().all(|&[i, j]| {
            let (p, q) = (image[i], image[j]);
            self.bonds.binary_search(&[p.min(q), p.max(q)]).is_ok()
        })
    }

    /// The deviation of a matching if it is an acceptable match.
    fn accepted(&self, matching: &Matching) -> Option<f64> {
        let deviation = self.deviation(matching);
        (deviation <= self.tolerance() && self.is_automorphism(&matching.pairs))
            .then_some(deviation)
    }

    fn superpose_periodic(
        &self,
        lattice: &Lattice,
        a: &Structure,
        b: &Structure,
        enough: f64,
    ) -> Option<f64> {
        if self.compared.is_empty() {
            return Some(0.0);
        }
        let translations;
        let operations: &[SymmetryOp] = if self.operations.is_empty() {
            // No substrate: try the translations that bring a first compared atom onto a like one.
            let first = self.compared[0];
            translations = self
                .compared
                .iter()
                .filter(|&&j| self.class[j] == self.class[first])
                .map(|&j| SymmetryOp {
                    rotation: IDENTITY,
                    translation: lattice
                        .minimum_image(sub(b.positions[j], a.positions[first]))
                        .0,
                })
                .collect::<Vec<_>>();
            &translations
        } else {
            &self.operations
        };
        let mut moved = a.positions.clone();
        let mut best: Option<f64> = None;
        for op in operations {
            for &i in &self.compared {
                moved[i] = op.apply(a.positions[i]);
            }
            if let Some(deviation) = self
                .assign(&moved, &b.positions)
                .and_then(|m| self.accepted(&m))
            {
                best = Some(best.map_or(deviation, |d: f64| d.min(deviation)));
                if deviation <= enough {
                    break;
                }
            }
        }
        best
    }

    /// Refine a starting rotation of centred `xa` onto centred `xb` by
    /// alternating assignment and superposition; the best accepted
    /// deviation, returned as soon as one is within `enough` (Å).
    fn refine(
        &self,
        xa: &[[f64; 3]],
        xb: &[[f64; 3]],
        start: [[f64; 3]; 3],
        enough: f64,
    ) -> Option<f64> {
        let tolerance = self.tolerance();
        let mut rotation = start;
        let mut moved = xa.to_vec();
        let mut best: Option<f64> = None;
        let mut previous: Option<Vec<(usize, usize)>> = None;
        for _ in 0..4 {
            for &i in &self.compared {
                moved[i] = apply(&rotation, xa[i]);
            }
            let matching = self.assign(&moved, xb)?;
            let deviation = self.deviation(&matching);
            if let Some(d) = self.accepted(&matching) {
                best = Some(best.map_or(d, |b: f64| b.min(d)));
                if d <= enough {
                    break;
                }
            }
            if deviation > 3.0 * tolerance || previous.as_ref() == Some(&matching.pairs) {
                break;
            }
            let x: Vec<[f64; 3]> = matching.pairs.iter().map(|&(i, _)| xa[i]).collect();
            let y: Vec<[f64; 3]> = matching.pairs.iter().map(|&(_, j)| xb[j]).collect();
            rotation = best_rotation(&x, &y);
            previous = Some(matching.pairs);
        }
        best
    }

    fn superpose_gas(&self, a: &Structure, b: &Structure, enough: f64) -> Option<f64> {
        let tolerance = self.tolerance();
        let atoms = &self.compared;
        let n = atoms.len();
        if n <= 1 {
            return Some(0.0);
        }
        let centred = |s: &Structure, sign: f64| -> Vec<[f64; 3]> {
            let mut c = [0.0; 3];
            for &i in atoms {
                for k in 0..3 {
                    c[k] += s.positions[i][k] / n as f64;
                }
            }
            s.positions
                .iter()
                .map(|&p| sub(p, c).map(|x| sign * x))
                .collect()
        };
        let xb = centred(b, 1.0);
        let mut best: Option<f64> = None;
        let mut keep = |found: Option<f64>| -> bool {
            if let Some(d) = found {
                best = Some(best.map_or(d, |b: f64| b.min(d)));
            }
            best.is_some_and(|d| d <= enough)
        };
        let mirrors: &[f64] = if self.options.mirror_images {
            &[1.0, -1.0]
        } else {
            &[1.0]
        };
        // How far one atom's distances may differ between two structures of one minimum.
        let slack = match self.identity {
            Identity::Atoms => 2.0 * tolerance,
            Identity::Conformers => 2.0 * tolerance * (n as f64).sqrt(),
        };
        for &sign in mirrors {
            let xa = centred(a, sign);
            // The atoms' own order first: atoms keep their indices during a
            // search, so a revisit matches at once, where the anchor search
            // below may try many pairs of anchors first.
            let x: Vec<[f64; 3]> = atoms.iter().map(|&i| xa[i]).collect();
            let y: Vec<[f64; 3]> = atoms.iter().map(|&i| xb[i]).collect();
            if keep(self.refine(&xa, &xb, best_rotation(&x, &y), enough)) {
                return best;
            }
            // Anchors in a: the atom farthest from the centre, then the atom
            // farthest from the line through the centre and that atom.
            let radius = |p: [f64; 3]| norm(p);
            let first = atoms
                .iter()
                .copied()
                .max_by(|&i, &j| radius(xa[i]).total_cmp(&radius(xa[j])))
                .unwrap_or(atoms[0]);
            let axis = xa[first].map(|x| x / radius(xa[first]).max(1e-12));
            let off_axis = |p: [f64; 3]| norm(cross(p, axis));
            let second = atoms
                .iter()
                .copied()
                .filter(|&i| i != first)
                .max_by(|&i, &j| off_axis(xa[i]).total_cmp(&off_axis(xa[j])))
                .unwrap_or(first);
            // The anchor pairs (f, s) of b whose distances agree with a's
            // within the slack, the closest agreement first: the true
            // partners are usually among the first, while the order of
            // atoms would try each shell's atoms in turn.
            let (r_first, r_second) = (radius(xa[first]), radius(xa[second]));
            let d_anchors = norm(sub(xa[second], xa[first]));
            let mut anchors: Vec<(f64, usize, usize)> = Vec::new();
            for &f in atoms {
                let df = (radius(xb[f]) - r_first).abs();
                if self.class[f] != self.class[first] || df > slack {
                    continue;
                }
                for &s in atoms {
                    if s == f || self.class[s] != self.class[second] {
                        continue;
                    }
                    let ds = (radius(xb[s]) - r_second).abs();
                    let dfs = (norm(sub(xb[s], xb[f])) - d_anchors).abs();
                    if ds <= slack && dfs <= slack {
                        anchors.push((df.max(ds).max(dfs), f, s));
                    }
                }
            }
            anchors.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2).cmp(&(b.1, b.2))));
            for (_, f, s) in anchors {
                let rotation = best_rotation(&[xa[first], xa[second]], &[xb[f], xb[s]]);
                if keep(self.refine(&xa, &xb, rotation, enough)) {
                    return best;
                }
            }
        }
        best
    }
}

/// Relax `structure`, then, when converged and `polish_fmax` is below the
/// relaxation's fmax, relax on to `polish_fmax` (the polish of every minimum before it is compared;
/// its steps and evaluations are added). A polish that stops at `max_steps` keeps its
/// last structure when that still meets the relaxation's fmax.
pub fn relax_polished(
    potential: &dyn Potential,
    structure: &Structure,
    options: &RelaxOptions,
    polish_fmax: f64,
) -> Result<Relaxed, RelaxError> {
    potential.begin_relaxation(structure);
    relax_polished_begun(potential, structure, options, polish_fmax)
}

/// [`relax_polished`] as part of a relaxation the caller has begun
/// ([`Potential::begin_relaxation`]), e.g. with the minimum a trial was
/// displaced from, so that a stateful model keeps the state it set up there.
pub fn relax_polished_begun(
    potential: &dyn Potential,
    structure: &Structure,
    options: &RelaxOptions,
    polish_fmax: f64,
) -> Result<Relaxed, RelaxError> {
    let relaxed = relax::relax_further(potential, structure, options)?;
    if !relaxed.converged || polish_fmax >= options.fmax {
        return Ok(relaxed);
    }
    let polish = RelaxOptions {
        fmax: polish_fmax,
        ..options.clone()
    };
    let polished = relax::relax_further(potential, &relaxed.structure, &polish)?;
    let (steps, evaluations, fallback) = (
        relaxed.steps + polished.steps,
        relaxed.evaluations + polished.evaluations,
        // Either stage may have needed the fallback optimizer.
        relaxed.fallback.or(polished.fallback),
    );
    let best = if polished.fmax <= options.fmax {
        Relaxed {
            converged: true,
            ..polished
        }
    } else {
        relaxed
    };
    Ok(Relaxed {
        steps,
        evaluations,
        fallback,
        ..best
    })
}

/// One unique minimum and its history.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Minimum {
    /// Its number in order of discovery (0 is the relaxed start).
    pub id: usize,
    /// Energy (eV, or ε).
    pub energy: f64,
    /// The first relaxed structure found in this basin.
    pub structure: Structure,
    /// The global step that first found it (0 for the start).
    pub first_step: u64,
    /// The walker that first found it.
    pub first_walker: usize,
    /// How often a relaxation ended here, the first time included.
    pub visits: u64,
    /// Intact or dissociated, with fragments.
    pub classification: Classification,
}

/// The result of recording a relaxed structure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Visit {
    /// The minimum's id.
    pub id: usize,
    /// `true` when the minimum is new.
    pub new: bool,
}

/// All unique minima found so far.
#[derive(Clone, Debug)]
pub struct MinimaStore {
    comparer: Comparer,
    minima: Vec<Minimum>,
    fingerprints: Vec<Fingerprint>,
    /// Ids sorted by energy, for the energy window.
    by_energy: Vec<usize>,
}

impl MinimaStore {
    /// An empty store that compares with `comparer`.
    pub fn new(comparer: Comparer) -> Self {
        Self {
            comparer,
            minima: Vec::new(),
            fingerprints: Vec::new(),
            by_energy: Vec::new(),
        }
    }

    /// A store holding `minima` (e.g. from a checkpoint), ids 0, 1, … in order.
    pub fn restore(comparer: Comparer, minima: Vec<Minimum>) -> Result<Self, StoreError> {
        let mut store = Self::new(comparer);
        for minimum in minima {
            store.push(minimum)?;
        }
        Ok(store)
    }

    fn push(&mut self, minimum: Minimum) -> Result<(), StoreError> {
        let fingerprint = self.comparer.fingerprint(&minimum.structure)?;
        self.push_with(minimum, fingerprint);
        Ok(())
    }

    /// [`MinimaStore::push`] with the minimum's fingerprint already made.
    fn push_with(&mut self, minimum: Minimum, fingerprint: Fingerprint) {
        let id = self.minima.len();
        let at = self
            .by_energy
            .partition_point(|&k| self.minima[k].energy <= minimum.energy);
        self.by_energy.insert(at, id);
        self.fingerprints.push(fingerprint);
        self.minima.push(Minimum { id, ..minimum });
    }

    /// The comparer in use.
    pub fn comparer(&self) -> &Comparer {
        &self.comparer
    }

    /// The minima by id.
    pub fn minima(&self) -> &[Minimum] {
        &self.minima
    }

    /// The minima, lowest energy first (ties by id).
    pub fn lowest_first(&self) -> Vec<&Minimum> {
        self.by_energy.iter().map(|&k| &self.minima[k]).collect()
    }

    /// Number of unique minima.
    pub fn len(&self) -> usize {
        self.minima.len()
    }

    /// `true` before the first minimum.
    pub fn is_empty(&self) -> bool {
        self.minima.is_empty()
    }

    /// The stored minimum that `structure` (energy `energy`) duplicates, if any (lowest id).
    pub fn find(&self, structure: &Structure, energy: f64) -> Result<Option<usize>, StoreError> {
        let candidates = self.candidates(energy);
        if candidates.is_empty() {
            return Ok(None);
        }
        let fingerprint = self.comparer.fingerprint(structure)?;
        Ok(self.duplicated(structure, &fingerprint, candidates))
    }

    /// The stored minima within `energy_tolerance` of `energy` (eV), lowest id first.
    fn candidates(&self, energy: f64) -> Vec<usize> {
        let tolerance = self.comparer.options.energy_tolerance;
        let low = self
            .by_energy
            .partition_point(|&k| self.minima[k].energy < energy - tolerance);
        let high = self
            .by_energy
            .partition_point(|&k| self.minima[k].energy <= energy + tolerance);
        let mut candidates: Vec<usize> = self.by_energy[low..high].to_vec();
        candidates.sort_unstable();
        candidates
    }

    /// The first of `candidates` that `structure` (with its `fingerprint`) duplicates.
    fn duplicated(
        &self,
        structure: &Structure,
        fingerprint: &Fingerprint,
        candidates: Vec<usize>,
    ) -> Option<usize> {
        candidates.into_iter().find(|&k| {
            self.comparer
                .fingerprints_match(fingerprint, &self.fingerprints[k])
                && self
                    .comparer
                    .superposes(structure, &self.minima[k].structure)
        })
    }

    /// Record a relaxed structure found at `step` by `walker`: a visit of a
    /// stored minimum, or a new one.
    pub fn record(
        &mut self,
        structure: &Structure,
        energy: f64,
        classification: &Classification,
        step: u64,
        walker: usize,
    ) -> Result<Visit, StoreError> {
        // Needed either way: to compare with the candidates, or to store a new minimum.
        let fingerprint = self.comparer.fingerprint(structure)?;
        let candidates = self.candidates(energy);
        if let Some(id) = self.duplicated(structure, &fingerprint, candidates) {
            self.minima[id].visits += 1;
            return Ok(Visit { id, new: false });
        }
        let id = self.minima.len();
        self.push_with(
            Minimum {
                id,
                energy,
                structure: structure.clone(),
                first_step: step,
                first_walker: walker,
                visits: 1,
                classification: classification.clone(),
            },
            fingerprint,
        );
        Ok(Visit { id, new: true })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::classify::Molecules;
    use atoms::Cell;
    use rand::rngs::Xoshiro256PlusPlus;
    use rand::{RngExt, SeedableRng};

    proptest::proptest! {
        /// The distances' sort gives total_cmp's order, bit for bit, with
        /// zeros, repeats, infinity and positive NaN among them, and falls
        /// back to it when a value has its sign bit set.
        #[test]
        fn distances_sort_as_by_total_cmp(
            values in proptest::collection::vec(
                proptest::prop_oneof![
                    0.0..50.0f64,
                    proptest::strategy::Just(0.0),
                    proptest::strategy::Just(2.5),
                    proptest::strategy::Just(f64::INFINITY),
                    proptest::strategy::Just(f64::NAN),
                    proptest::strategy::Just(-0.0),
                ],
                0..800,
            )
        ) {
            let mut expected = values.clone();
            expected.sort_unstable_by(f64::total_cmp);
            let mut sorted = values;
            sort_distances(&mut sorted);
            let bits = |v: &[f64]| v.iter().map(|d| d.to_bits()).collect::<Vec<_>>();
            proptest::prop_assert_eq!(bits(&sorted), bits(&expected));
        }
    }

    /// CH4 on a top site of a (2×2) four-layer Ag(111) slab, bottom two layers
    /// fixed, one H pointing up: the geometry of `tests/data/ch4_ag111_2x2x4.extxyz`.
    pub(crate) fn methane_on_silver() -> Structure {
        let nn = 2.892_066_735_052_98;
        let a1 = [nn, 0.0, 0.0];
        let a2 = [nn / 2.0, nn * 0.75f64.sqrt(), 0.0];
        let spacing = 2.361_362_6;
        let mut numbers = Vec::new();
        let mut positions = Vec::new();
        let mut fixed = Vec::new();
        let mut tags = Vec::new();
        for layer in 0..4 {
            // Stacking A (bottom), B, C, A (top): offsets 0, 1/3, 2/3, 0 of a1 + a2.
            let offset = [0.0, 1.0 / 3.0, 2.0 / 3.0, 0.0][layer];
            for (i, j) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
                let f = [i + offset, j + offset];
                positions.push([
                    f[0] * a1[0] + f[1] * a2[0],
                    f[0] * a1[1] + f[1] * a2[1],
                    12.0 + layer as f64 * spacing,
                ]);
                numbers.push(47);
                fixed.push(layer < 2);
                tags.push(4 - layer as i32);
            }
        }
        let top = 12.0 + 3.0 * spacing;
        let methane = [
            (6, [0.0, 0.0, top + 2.6]),
            (1, [0.0, 0.0, top + 2.6 + 1.089_664]),
            (1, [-0.726_442_89, -0.726_442_89, top + 2.236_778_56]),
            (1, [0.992_339_45, -0.265_896_55, top + 2.236_778_56]),
            (1, [-0.265_896_55, 0.992_339_45, top + 2.236_778_56]),
        ];
        for (z, p) in methane {
            numbers.push(z);
            positions.push(p);
            fixed.push(false);
            tags.push(0);
        }
        let mut s = Structure::new(numbers, positions).with_cell(
            Cell::new([
                [2.0 * a1[0], 0.0, 0.0],
                [2.0 * a2[0], 2.0 * a2[1], 0.0],
                [0.0, 0.0, 31.084],
            ]),
            [true, true, false],
        );
        s.fixed = fixed;
        s.tags = tags;
        s
    }

    fn molecule_atoms(s: &Structure) -> Vec<usize> {
        (0..s.len()).filter(|&i| s.tags[i] == 0).collect()
    }

    fn random_rotation(rng: &mut Xoshiro256PlusPlus) -> [[f64; 3]; 3] {
        let axis: [f64; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
        let n = axis.map(|x| x / norm(axis));
        rotation_about(n, rng.random_range(0.0..std::f64::consts::TAU))
    }

    /// A compact random molecule-like cluster of C, H and O.
    fn random_cluster(rng: &mut Xoshiro256PlusPlus) -> Structure {
        let numbers = vec![6, 6, 8, 1, 1, 1, 1, 6];
        let mut positions: Vec<[f64; 3]> = Vec::new();
        while positions.len() < numbers.len() {
            let p: [f64; 3] = std::array::from_fn(|_| rng.random_range(-2.0..2.0));
            if positions.iter().all(|q| norm(sub(p, *q)) > 1.0) {
                positions.push(p);
            }
        }
        Structure::new(numbers, positions)
    }

    fn permuted(s: &Structure, order: &[usize]) -> Structure {
        let mut t = s.clone();
        for (new, &old) in order.iter().enumerate() {
            t.numbers[new] = s.numbers[old];
            t.positions[new] = s.positions[old];
            t.fixed[new] = s.fixed[old];
            t.tags[new] = s.tags[old];
        }
        t
    }

    #[test]
    fn gas_phase_minimum_rotated_translated_and_permuted_is_the_same() -> Result<(), StoreError> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
        for _ in 0..10 {
            let a = random_cluster(&mut rng);
            let comparer = Comparer::new(&a, &[], DuplicateOptions::default())?;
            let r = random_rotation(&mut rng);
            let shift: [f64; 3] = std::array::from_fn(|_| rng.random_range(-5.0..5.0));
            let mut b = a.clone();
            for p in &mut b.positions {
                let q = apply(&r, *p);
                *p = [q[0] + shift[0], q[1] + shift[1], q[2] + shift[2]];
            }
            // Swap like atoms: the two hydrogens 3 and 6, the carbons 0 and 7.
            let b = permuted(&b, &[7, 1, 2, 6, 4, 5, 3, 0]);
            assert!(comparer.same(&a, -1.0, &b, -1.0005)?);
            // A different energy is a different minimum.
            assert!(!comparer.same(&a, -1.0, &b, -1.1)?);
            // One atom moved by 0.5 Å is a different structure.
            let mut c = b.clone();
            c.positions[2][0] += 0.5;
            assert!(!comparer.same(&a, -1.0, &c, -1.0)?);
            // Mirror images: the same by default, different when asked.
            let mut mirror = a.clone();
            for p in &mut mirror.positions {
                p[0] = -p[0];
            }
            assert!(comparer.same(&a, -1.0, &mirror, -1.0)?);
            let chiral = Comparer::new(
                &a,
                &[],
                DuplicateOptions {
                    mirror_images: false,
                    ..DuplicateOptions::default()
                },
            )?;
            assert!(!chiral.same(&a, -1.0, &mirror, -1.0)?);
        }
        Ok(())
    }

    #[test]
    fn slab_symmetries_are_the_c3v_group_times_four_translations() -> Result<(), StoreError> {
        let s = methane_on_silver();
        let comparer = Comparer::new(&s, &molecule_atoms(&s), DuplicateOptions::default())?;
        // (2×2) cell: 4 primitive translations × 6 operations of C3v (p3m1).
        assert_eq!(comparer.operations().len(), 24);
        Ok(())
    }

    #[test]
    fn a_surface_relaxed_under_the_adsorbate_keeps_its_symmetries() -> Result<(), StoreError> {
        // As the relaxed start of examples/ch4_ag111_cdic.toml: the top-layer
        // atom under CH4 0.17 Å down, the other top-layer atoms 0.05 Å.
        let mut s = methane_on_silver();
        s.positions[12][2] -= 0.17;
        for i in 13..16 {
            s.positions[i][2] -= 0.05;
        }
        let comparer = Comparer::new(&s, &molecule_atoms(&s), DuplicateOptions::default())?;
        assert_eq!(comparer.operations().len(), 24);
        // With the tolerance of atom positions, only the site's own C3v is left.
        let strict = DuplicateOptions {
            symmetry_tolerance: 0.1,
            ..DuplicateOptions::default()
        };
        let comparer = Comparer::new(&s, &molecule_atoms(&s), strict)?;
        assert_eq!(comparer.operations().len(), 6);
        Ok(())
    }

    fn move_molecule(s: &Structure, op: &dyn Fn([f64; 3]) -> [f64; 3]) -> Structure {
        let mut t = s.clone();
        for i in molecule_atoms(s) {
            t.positions[i] = op(s.positions[i]);
        }
        t
    }

    #[test]
    fn adsorbate_moved_by_a_surface_symmetry_is_the_same_minimum() -> Result<(), StoreError> {
        let s = methane_on_silver();
        let comparer = Comparer::new(&s, &molecule_atoms(&s), DuplicateOptions::default())?;
        let nn = 2.892_066_735_052_98;
        let a2 = [nn / 2.0, nn * 0.75f64.sqrt(), 0.0];
        // By a primitive lattice vector (not a vector of the 2×2 cell).
        let shifted = move_molecule(&s, &|p| [p[0] + a2[0], p[1] + a2[1], p[2]]);
        assert!(comparer.same(&s, -1.0, &shifted, -1.0)?);
        // By a vector of the cell itself, with atoms listed in another order.
        let cell = s.cell.map(|c| *c.vectors()).unwrap_or_default();
        let wrapped = move_molecule(&s, &|p| [p[0] - cell[1][0], p[1] - cell[1][1], p[2]]);
        let mut order: Vec<usize> = (0..s.len()).collect();
        order.swap(12, 15); // two free top-layer silver atoms
        order.swap(17, 19); // two hydrogens
        assert!(comparer.same(&s, -1.0, &permuted(&wrapped, &order), -1.0)?);
        // Rotated by 120° about the top site's normal: the same.
        let z = [0.0, 0.0, 1.0];
        let r120 = rotation_about(z, 2.0 * std::f64::consts::PI / 3.0);
        let rotated = move_molecule(&s, &|p| apply(&r120, p));
        assert!(comparer.same(&s, -1.0, &rotated, -1.0)?);
        // Rotated by 60°: the hydrogens point to the other hollows (fcc ↔ hcp): different.
        let r60 = rotation_about(z, std::f64::consts::PI / 3.0);
        let turned = move_molecule(&s, &|p| apply(&r60, p));
        assert!(!comparer.same(&s, -1.0, &turned, -1.0)?);
        // Moved to the hcp hollow: different.
        let third = [(nn + a2[0]) / 3.0, a2[1] / 3.0, 0.0];
        let hollow = move_molecule(&s, &|p| [p[0] + third[0], p[1] + third[1], p[2]]);
        assert!(!comparer.same(&s, -1.0, &hollow, -1.0)?);
        Ok(())
    }

    #[test]
    fn store_counts_visits_and_sorts_by_energy() -> Result<(), StoreError> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        let a = random_cluster(&mut rng);
        let b = random_cluster(&mut rng);
        let mut store = MinimaStore::new(Comparer::new(&a, &[], DuplicateOptions::default())?);
        let intact = Classification {
            intact: true,
            ..Classification::default()
        };
        assert_eq!(
            store.record(&a, -2.0, &intact, 0, 0)?,
            Visit { id: 0, new: true }
        );
        assert_eq!(
            store.record(&b, -3.0, &intact, 1, 0)?,
            Visit { id: 1, new: true }
        );
        let mut a_again = a.clone();
        for p in &mut a_again.positions {
            p[1] += 3.0;
        }
        assert_eq!(
            store.record(&a_again, -2.0002, &intact, 2, 0)?,
            Visit { id: 0, new: false }
        );
        assert_eq!(store.minima()[0].visits, 2);
        let order: Vec<usize> = store.lowest_first().iter().map(|m| m.id).collect();
        assert_eq!(order, vec![1, 0]);
        let restored = MinimaStore::restore(store.comparer().clone(), store.minima().to_vec())?;
        assert_eq!(restored.find(&a_again, -2.0)?, Some(0));
        Ok(())
    }

    fn retinoic_acid() -> Structure {
        let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/data/retinoic_acid.extxyz");
        match atoms::io::read_first(&path) {
            Ok(s) => s,
            Err(e) => panic!("reading {}: {e}", path.display()),
        }
    }

    /// Rotate `atoms` of `s` by `angle` rad about the axis through atoms `from` → `to`.
    fn rotate_about_bond(s: &mut Structure, from: usize, to: usize, atoms: &[usize], angle: f64) {
        let axis = sub(s.positions[to], s.positions[from]);
        let r = rotation_about(axis.map(|x| x / norm(axis)), angle);
        let origin = s.positions[to];
        for &i in atoms {
            let p = apply(&r, sub(s.positions[i], origin));
            s.positions[i] = [p[0] + origin[0], p[1] + origin[1], p[2] + origin[2]];
        }
    }

    fn neighbours(bonds: &[[usize; 2]], atom: usize) -> Vec<usize> {
        bonds
            .iter()
            .filter_map(|&[i, j]| {
                if i == atom {
                    Some(j)
                } else if j == atom {
                    Some(i)
                } else {
                    None
                }
            })
            .collect()
    }

    #[test]
    fn conformer_with_methyls_turned_by_120_degrees_is_one_minimum_and_by_60_or_an_oh_flip_another()
    -> Result<(), StoreError> {
        let a = retinoic_acid();
        let all: Vec<usize> = (0..a.len()).collect();
        let comparer = Comparer::new(&a, &all, DuplicateOptions::default())?;
        assert_eq!(comparer.identity(), Identity::Conformers);
        assert_eq!(
            comparer.compared_atoms(),
            &all[..],
            "hydrogens are compared too"
        );
        let bonds = classify::bonds_among(&a, &all, 0.5)?;
        let hydrogens = |atom: usize| -> Vec<usize> {
            neighbours(&bonds, atom)
                .into_iter()
                .filter(|&j| a.numbers[j] == 1)
                .collect()
        };
        let heavy_neighbour = |atom: usize| -> Option<usize> {
            neighbours(&bonds, atom)
                .into_iter()
                .find(|&j| a.numbers[j] > 1)
        };
        // Every methyl's hydrogens turned by 120° about its C–C bond.
        let methyls: Vec<usize> = (0..a.len())
            .filter(|&i| a.numbers[i] == 6 && hydrogens(i).len() == 3)
            .collect();
        assert_eq!(methyls.len(), 5, "retinoic acid has five methyl groups");
        let turned_methyls = |angle: f64, which: &[usize]| {
            let mut b = a.clone();
            for &c in which {
                let Some(x) = heavy_neighbour(c) else {
                    panic!("methyl {c} without a carbon neighbour");
                };
                rotate_about_bond(&mut b, x, c, &hydrogens(c), angle);
            }
            b
        };
        let b = turned_methyls(2.0 * std::f64::consts::PI / 3.0, &methyls);
        assert!(comparer.same(&a, -1.0, &b, -1.0)?);
        // One methyl turned by 60° (staggered ↔ eclipsed): another conformer.
        let staggered = turned_methyls(std::f64::consts::PI / 3.0, &methyls[..1]);
        assert!(!comparer.same(&a, -1.0, &staggered, -1.0)?);
        // The same, moved rigidly.
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let r = random_rotation(&mut rng);
        let mut moved = b.clone();
        for p in &mut moved.positions {
            let q = apply(&r, *p);
            *p = [q[0] + 4.0, q[1] - 2.0, q[2] + 1.0];
        }
        assert!(comparer.same(&a, -1.0, &moved, -1.0)?);
        let oxygens: Vec<usize> = (0..a.len()).filter(|&i| a.numbers[i] == 8).collect();
        assert_eq!(oxygens.len(), 2);
        let Some(carboxyl) = (0..a.len()).find(|&i| {
            let around = neighbours(&bonds, i);
            a.numbers[i] == 6 && oxygens.iter().all(|o| around.contains(o))
        }) else {
            panic!("no carboxyl carbon");
        };
        let Some(chain) = neighbours(&bonds, carboxyl)
            .into_iter()
            .find(|&j| a.numbers[j] == 6)
        else {
            panic!("no chain carbon");
        };
        // The hydroxyl hydrogen turned to the other side of its C–O bond: another conformer.
        let Some(&hydroxyl) = oxygens.iter().find(|&&o| !hydrogens(o).is_empty()) else {
            panic!("no hydroxyl oxygen");
        };
        let mut oh_flipped = a.clone();
        rotate_about_bond(
            &mut oh_flipped,
            carboxyl,
            hydroxyl,
            &hydrogens(hydroxyl),
            std::f64::consts::PI,
        );
        assert!(!comparer.same(&a, -1.0, &oh_flipped, -1.0)?);
        // The whole COOH turned by 180° about its C–C bond (the oxygens trade
        // places, the hydroxyl hydrogen goes to the other side): another
        // conformer, though its heavy atoms alone superpose.
        let mut group = oxygens.clone();
        for &o in &oxygens {
            group.extend(hydrogens(o));
        }
        let mut flipped = a.clone();
        rotate_about_bond(&mut flipped, chain, carboxyl, &group, std::f64::consts::PI);
        assert!(!comparer.same(&a, -1.0, &flipped, -1.0)?);
        let atom_identity = Comparer::new(&a, &[], DuplicateOptions::default())?;
        assert_eq!(atom_identity.identity(), Identity::Atoms);
        assert!(!atom_identity.same(&a, -1.0, &flipped, -1.0)?);
        // A real conformer change: the chain beyond the carboxyl's neighbour
        // turned by 90° about a chain single bond is another minimum.
        let Some(beyond) = neighbours(&bonds, chain)
            .into_iter()
            .find(|&j| j != carboxyl && a.numbers[j] == 6 && hydrogens(j).is_empty())
        else {
            panic!("no chain carbon beyond");
        };
        let mut turned = a.clone();
        let tail: Vec<usize> = classify::components(
            &all,
            &bonds
                .iter()
                .copied()
                .filter(|&[i, j]| !(i.min(j) == chain.min(beyond) && i.max(j) == chain.max(beyond)))
                .collect::<Vec<_>>(),
        )
        .into_iter()
        .find(|g| g.contains(&chain))
        .unwrap_or_default();
        rotate_about_bond(
            &mut turned,
            beyond,
            chain,
            &tail,
            std::f64::consts::FRAC_PI_2,
        );
        assert!(!comparer.same(&a, -1.0, &turned, -1.0)?);
        // A different energy is a different minimum.
        assert!(!comparer.same(&a, -1.0, &b, -1.01)?);
        // Mirror images: one conformer by default, two when asked.
        let mut mirror = a.clone();
        for p in &mut mirror.positions {
            p[2] = -p[2];
        }
        let chiral = Comparer::new(
            &a,
            &all,
            DuplicateOptions {
                mirror_images: false,
                ..DuplicateOptions::default()
            },
        )?;
        assert!(comparer.same(&a, -1.0, &mirror, -1.0)?);
        // Retinoic acid is nearly planar in its chain but its ring is not: the
        // mirror image is no rigid copy.
        assert!(!chiral.same(&a, -1.0, &mirror, -1.0)?);
        Ok(())
    }

    #[test]
    fn methane_on_a_hollow_turned_by_a_surface_symmetry_is_one_minimum() -> Result<(), StoreError> {
        let top = methane_on_silver();
        let comparer = Comparer::new(&top, &molecule_atoms(&top), DuplicateOptions::default())?;
        assert_eq!(comparer.identity(), Identity::Conformers);
        // CH4 has one heavy atom: all five of its atoms are compared, the silver none.
        assert_eq!(comparer.compared_atoms(), &[16, 17, 18, 19, 20]);
        let nn = 2.892_066_735_052_98;
        let (a1, a2) = ([nn, 0.0, 0.0], [nn / 2.0, nn * 0.75f64.sqrt(), 0.0]);
        let hollow = [(a1[0] + a2[0]) / 3.0, (a1[1] + a2[1]) / 3.0, 0.0];
        // CH4 on the hollow, its three lower hydrogens turned by 10° off the
        // top-site orientation so that no extra symmetry helps.
        let tilt = rotation_about([0.0, 0.0, 1.0], 10f64.to_radians());
        let s = move_molecule(&top, &|p| {
            let q = apply(&tilt, p);
            [q[0] + hollow[0], q[1] + hollow[1], q[2]]
        });
        // About the hollow's normal: rotation by 120°, and the mirror plane through
        // the hollow and a top site: both symmetries of the surface.
        let about_hollow = |m: [[f64; 3]; 3]| {
            move_molecule(&s, &|p| {
                let q = apply(&m, sub(p, hollow));
                [q[0] + hollow[0], q[1] + hollow[1], q[2]]
            })
        };
        let z = [0.0, 0.0, 1.0];
        let r120 = rotation_about(z, 2.0 * std::f64::consts::PI / 3.0);
        let rotated = about_hollow(r120);
        assert!(comparer.same(&s, -1.0, &rotated, -1.0)?);
        // The mirror x → −x … composed with the plane through a top site and the hollow
        // (direction 30° from a1): reflection across the line at 30°.
        let (c, sn) = (60f64.to_radians().cos(), 60f64.to_radians().sin());
        let mirror = [[c, sn, 0.0], [sn, -c, 0.0], [0.0, 0.0, 1.0]];
        let reflected = about_hollow(mirror);
        assert!(comparer.same(&s, -1.0, &reflected, -1.0)?);
        // Hydrogens relabelled and the molecule in the next primitive cell's hollow:
        // still the same.
        let mut shifted = move_molecule(&rotated, &|p| [p[0] + a1[0], p[1] + a1[1], p[2]]);
        shifted.positions.swap(18, 20);
        assert!(comparer.same(&s, -1.0, &shifted, -1.0)?);
        // The substrate's own relaxation does not make a minimum different.
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
        let mut relaxed_slab = rotated.clone();
        for i in 0..16 {
            if !relaxed_slab.fixed[i] {
                for k in 0..3 {
                    relaxed_slab.positions[i][k] += rng.random_range(-0.08..0.08);
                }
            }
        }
        assert!(comparer.same(&s, -1.0, &relaxed_slab, -1.0)?);
        // Turned by 60° about the hollow (not a symmetry of the hollow, C3v): different.
        let r60 = rotation_about(z, std::f64::consts::PI / 3.0);
        assert!(!comparer.same(&s, -1.0, &about_hollow(r60), -1.0)?);
        // Turned by a few degrees only: within 0.125 Å RMSD, the same.
        let r3 = rotation_about(z, 3f64.to_radians());
        assert!(comparer.same(&s, -1.0, &about_hollow(r3), -1.0)?);
        // On the other hollow: different.
        let other = move_molecule(&s, &|p| [p[0] + hollow[0], p[1] + hollow[1], p[2]]);
        assert!(!comparer.same(&s, -1.0, &other, -1.0)?);
        Ok(())
    }

    #[test]
    fn two_relaxations_of_one_basin_from_either_side_are_one_minimum()
    -> Result<(), Box<dyn std::error::Error>> {
        let start = retinoic_acid();
        let potential = potentials::valence::Valence::new(&start)?;
        let options = relax::RelaxOptions::default();
        assert_eq!(options.fmax, 0.025);
        // The valence model's own minimum, then two copies displaced along ±v.
        let centre = relax::relax(&potential, &start, &options)?;
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
        let v: Vec<[f64; 3]> = (0..start.len())
            .map(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0)))
            .collect();
        let side = |sign: f64| {
            let mut s = centre.structure.clone();
            for (p, d) in s.positions.iter_mut().zip(&v) {
                for k in 0..3 {
                    p[k] += sign * 0.15 * d[k];
                }
            }
            s
        };
        let molecules = Molecules::detect(&start, 0.5)?;
        let record_both =
            |polish_fmax: f64| -> Result<(Visit, Visit, f64), Box<dyn std::error::Error>> {
                let duplicates = DuplicateOptions {
                    polish_fmax,
                    ..DuplicateOptions::default()
                };
                let one = relax_polished(&potential, &side(1.0), &options, polish_fmax)?;
                let two = relax_polished(&potential, &side(-1.0), &options, polish_fmax)?;
                assert!(one.converged && two.converged);
                let comparer = Comparer::for_molecules(&one.structure, &molecules, duplicates)?;
                let mut store = MinimaStore::new(comparer);
                let c1 = molecules.classify(&one.structure)?;
                let c2 = molecules.classify(&two.structure)?;
                assert!(c1.intact && c2.intact);
                let first = store.record(&one.structure, one.energy, &c1, 1, 0)?;
                let second = store.record(&two.structure, two.energy, &c2, 2, 0)?;
                Ok((first, second, (one.energy - two.energy).abs()))
            };
        // Polished (the default 3e-4 eV/Å): one minimum, visited twice.
        let (first, second, gap) = record_both(DEFAULT_POLISH_FMAX)?;
        assert_eq!(first, Visit { id: 0, new: true });
        assert_eq!(
            second,
            Visit { id: 0, new: false },
            "energies {gap:e} eV apart"
        );
        // Unpolished, the energies of the two stops differ by more than the
        // 1 meV tolerance: two "minima" — why the polish exists.
        let (_, unpolished, gap) = record_both(options.fmax)?;
        assert!(gap > DEFAULT_ENERGY_TOLERANCE, "{gap:e}");
        assert!(unpolished.new);
        Ok(())
    }

    #[test]
    fn bad_tolerances_are_errors_naming_the_key() {
        let s = methane_on_silver();
        let bad = DuplicateOptions {
            rmsd_tolerance: 0.0,
            ..DuplicateOptions::default()
        };
        assert_eq!(
            Comparer::new(&s, &molecule_atoms(&s), bad).err(),
            Some(StoreError::Tolerance {
                key: "rmsd_tolerance",
                value: 0.0
            })
        );
        let bad = DuplicateOptions {
            polish_fmax: f64::NAN,
            ..DuplicateOptions::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(StoreError::Tolerance {
                key: "polish_fmax",
                ..
            })
        ));
    }
}
