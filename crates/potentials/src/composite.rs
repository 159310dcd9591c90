//! Composite models: a sum of models over atom selections (e.g. a molecule
//! under the valence force field and a metal slab under EMT) plus a
//! Lennard-Jones coupling between the selections.
//!
//! Each part is evaluated on its own sub-structure (its atoms, in the order
//! given, with the full structure's cell and periodicity unless the part is
//! marked non-periodic) and its forces are scattered back. The coupling acts between every pair of atoms in
//! different parts, over periodic images within its cutoff.
//!
//! **Fixed parts.** A part whose atoms are all fixed contributes a constant.
//! It is still included in the energy, so that E(slab + molecule) −
//! E(slab) − E(molecule) can be formed from the same models, but it is
//! evaluated only once: its energy and forces are cached and reused for as
//! long as its atoms' positions, the cell and the periodicity stay bitwise
//! the same.
//!
//! **Coupling parameters.** 12-6 Lennard-Jones ε [(r₀/r)¹² − 2(r₀/r)⁶] with
//! Lorentz–Berthelot mixing, r₀,ij = (r₀,i + r₀,j)/2 and ε_ij = √(ε_i ε_j):
//! UFF's x_i and D_i (Rappé et al. 1992, Table 1) for non-metals and the
//! INTERFACE force field's 12-6 σ (the pair minimum distance r₀) and ε for
//! fcc metals (Heinz, Vaia, Farmer & Naik, J. Phys. Chem. C 112, 17281,
//! 2008, Table 1). A quintic switch takes the interaction smoothly to zero
//! between `switch_start` and `cutoff`. `epsilon_scale` multiplies every
//! mixed ε (default 1); measured against experiment these published
//! parameters overbind physisorbed organics on coinage metals (see
//! BENCHMARKS.md), and the factor lets a user calibrate.

use std::sync::Mutex;

use atoms::{Cell, Structure};
use serde::{Deserialize, Serialize};

use crate::valence::geometry::{add_to, dot, scale};
use crate::valence::lennard_jones_switched;
use crate::valence::parameters::{KCAL_PER_MOL, UFF_TYPES};
use crate::{Potential, PotentialError, check_buffer};

/// INTERFACE force field 12-6 parameters for fcc metals (Heinz et al. 2008,
/// Table 1): (Z, σ = r₀ in Å, ε in kcal/mol), for E = ε[(σ/r)¹² − 2(σ/r)⁶].
pub const INTERFACE_METALS: [(u8, f64, f64); 8] = [
    (13, 2.925, 4.02), // Al
    (28, 2.552, 5.65), // Ni
    (29, 2.616, 4.72), // Cu
    (46, 2.819, 6.15), // Pd
    (47, 2.955, 4.56), // Ag
    (78, 2.845, 7.80), // Pt
    (79, 2.951, 5.29), // Au
    (82, 3.565, 2.93), // Pb
];

/// One element's Lennard-Jones coupling parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CouplingParameters {
    /// Pair minimum distance r₀ in Å.
    pub distance: f64,
    /// Well depth ε in eV.
    pub depth: f64,
    /// Where the numbers come from.
    pub source: &'static str,
}

/// The coupling parameters of element `number`: INTERFACE for the fcc
/// metals in [`INTERFACE_METALS`], UFF for the valence model's elements.
pub fn coupling_parameters(number: u8) -> Option<CouplingParameters> {
    if let Some(&(_, sigma, epsilon)) = INTERFACE_METALS.iter().find(|m| m.0 == number) {
        return Some(CouplingParameters {
            distance: sigma,
            depth: epsilon * KCAL_PER_MOL,
            source: "INTERFACE FF (Heinz et al. 2008)",
        });
    }
    UFF_TYPES
        .iter()
        .find(|t| t.number == number)
        .map(|t| CouplingParameters {
            distance: t.vdw_distance,
            depth: t.vdw_depth * KCAL_PER_MOL,
            source: "UFF (Rappé et al. 1992)",
        })
}

/// Options of the Lennard-Jones coupling (`[potential.coupling]`, `kind = "lj"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CouplingOptions {
    /// Cutoff in Å.
    pub cutoff: f64,
    /// The switch to zero starts here (Å).
    pub switch_start: f64,
    /// Factor on every mixed ε (default 1: the UFF/INTERFACE values as
    /// published), for calibrating physisorption energies against a reference.
    pub epsilon_scale: f64,
}

impl Default for CouplingOptions {
    fn default() -> Self {
        Self {
            cutoff: 12.0,
            switch_start: 10.0,
            epsilon_scale: 1.0,
        }
    }
}

impl CouplingOptions {
    /// Check that 0 ≤ switch_start < cutoff, both finite.
    pub fn validate(&self) -> Result<(), PotentialError> {
        if !(self.cutoff.is_finite() && self.cutoff > 0.0) {
            return Err(PotentialError::InvalidParameter {
                model: "lj coupling".into(),
                name: "cutoff".into(),
                reason: format!("expected a finite cutoff > 0 Å, got {}", self.cutoff),
            });
        }
        if !(self.switch_start.is_finite()
            && self.switch_start >= 0.0
            && self.switch_start < self.cutoff)
        {
            return Err(PotentialError::InvalidParameter {
                model: "lj coupling".into(),
                name: "switch_start".into(),
                reason: format!(
                    "expected 0 ≤ switch_start < cutoff = {} Å, got {}",
                    self.cutoff, self.switch_start
                ),
            });
        }
        if !(self.epsilon_scale.is_finite() && self.epsilon_scale >= 0.0) {
            return Err(PotentialError::InvalidParameter {
                model: "lj coupling".into(),
                name: "epsilon_scale".into(),
                reason: format!("expected a finite factor ≥ 0, got {}", self.epsilon_scale),
            });
        }
        Ok(())
    }
}

/// The most periodic images per atom pair the coupling sums over (a cutoff
/// of about 150 plane spacings on each of two periodic axes).
const MAX_IMAGES_PER_PAIR: f64 = 1e5;

/// The lattice the coupling sums images over (`None` for a cluster), or
/// why the structure's cell cannot be used.
fn coupling_lattice(structure: &Structure) -> Result<Option<atoms::Lattice>, PotentialError> {
    structure
        .lattice()
        .map_err(|error| PotentialError::Unsupported {
            model: "lj coupling".into(),
            reason: error.to_string(),
        })
}

/// Lennard-Jones interaction between atoms of different parts.
#[derive(Clone, Debug)]
pub struct LennardJonesCoupling {
    options: CouplingOptions,
    /// (r₀ in Å, ε in eV) per atom of the reference.
    parameters: Vec<(f64, f64)>,
}

impl LennardJonesCoupling {
    /// The coupling for the atoms of `reference`, with UFF/INTERFACE parameters per element.
    pub fn new(reference: &Structure, options: CouplingOptions) -> Result<Self, PotentialError> {
        options.validate()?;
        let lattice = coupling_lattice(reference)?;
        if let Some(lattice) = lattice {
            // Every pair is summed over the images within the cutoff: a cutoff
            // of many cells would make each evaluation last for hours.
            let images = lattice.images_within(options.cutoff);
            if images > MAX_IMAGES_PER_PAIR {
                return Err(PotentialError::InvalidParameter {
                    model: "lj coupling".into(),
                    name: "cutoff".into(),
                    reason: format!(
                        "{} Å reaches {images:.3e} periodic images of every atom pair in this \
                         cell (at most {MAX_IMAGES_PER_PAIR:.0e}): use a cutoff of a few cells",
                        options.cutoff
                    ),
                });
            }
        }
        let mut parameters = Vec::with_capacity(reference.len());
        for (index, &number) in reference.numbers.iter().enumerate() {
            let Some(p) = coupling_parameters(number) else {
                return Err(PotentialError::UnknownElement {
                    model: "lj coupling".into(),
                    symbol: atoms::elements::by_number(number)
                        .map_or_else(|| number.to_string(), |e| e.symbol.to_string()),
                    index,
                });
            };
            parameters.push((p.distance, p.depth));
        }
        Ok(Self {
            options,
            parameters,
        })
    }

    /// The options.
    pub fn options(&self) -> &CouplingOptions {
        &self.options
    }

    /// The coupling energy (eV) between the atom groups `groups` (atom
    /// indices of each part), adding its forces (eV/Å) to `forces`.
    pub fn energy_forces(
        &self,
        structure: &Structure,
        groups: &[&[usize]],
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        let (start, cutoff) = (self.options.switch_start, self.options.cutoff);
        let cutoff2 = cutoff * cutoff;
        let images = coupling_lattice(structure)?;
        let positions = &structure.positions;
        let mut energy = 0.0;
        for p in 0..groups.len() {
            for q in p + 1..groups.len() {
                for &a in groups[p] {
                    for &b in groups[q] {
                        let (ra, ea) = self.parameters[a];
                        let (rb, eb) = self.parameters[b];
                        let distance = 0.5 * (ra + rb);
                        let depth = self.options.epsilon_scale * (ea * eb).sqrt();
                        let (pa, pb) = (positions[a], positions[b]);
                        let d = [pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]];
                        let mut pair = |v: [f64; 3], _shift: [i32; 3]| {
                            let r2 = dot(v, v);
                            if r2 < cutoff2 {
                                let (e, de_dr) =
                                    lennard_jones_switched(r2, distance, depth, start, cutoff);
                                energy += e;
                                let g = scale(v, de_dr / r2.sqrt());
                                add_to(&mut forces[a], g);
                                add_to(&mut forces[b], scale(g, -1.0));
                            }
                        };
                        match &images {
                            None => pair(d, [0; 3]),
                            Some(lattice) => lattice.for_each_image(d, cutoff, &mut pair),
                        }
                    }
                }
            }
        }
        Ok(energy)
    }
}

/// One part of a composite model: a model for some of the atoms.
pub struct Part {
    /// A label for messages, e.g. `"valence on tag:0"`.
    pub label: String,
    /// The atoms (indices into the full structure) the model sees, in its order.
    pub atoms: Vec<usize>,
    /// The model, built for the sub-structure of these atoms.
    pub model: Box<dyn Potential>,
    /// `true`: the part sees the structure's cell and periodicity (its
    /// periodic images); `false`: it is evaluated as an isolated cluster or
    /// molecule, e.g. for an engine that cannot treat a slab's 2-D periodicity.
    pub periodic: bool,
}

impl std::fmt::Debug for Part {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Part")
            .field("label", &self.label)
            .field("atoms", &self.atoms)
            .field("model", &self.model.name())
            .field("periodic", &self.periodic)
            .finish()
    }
}

/// A cached evaluation of an all-fixed part.
#[derive(Clone, Debug)]
struct Cached {
    positions: Vec<[f64; 3]>,
    cell: Option<Cell>,
    pbc: [bool; 3],
    energy: f64,
    forces: Vec<[f64; 3]>,
}

/// A composite model's energy split into its parts and the coupling (eV).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CompositeEnergy {
    /// Each part's energy, in the order of the parts.
    pub parts: Vec<f64>,
    /// The coupling energy between parts.
    pub coupling: f64,
}

impl CompositeEnergy {
    /// The total energy (eV).
    pub fn total(&self) -> f64 {
        self.parts.iter().sum::<f64>() + self.coupling
    }
}

/// A sum of models over disjoint atom selections plus a coupling between them.
#[derive(Debug)]
pub struct Composite {
    numbers: Vec<u8>,
    parts: Vec<Part>,
    caches: Vec<Mutex<Option<Cached>>>,
    coupling: Option<LennardJonesCoupling>,
}

/// The sub-structure of `structure` made of `atoms` (in that order), with its cell and periodicity.
pub fn sub_structure(structure: &Structure, atoms: &[usize]) -> Structure {
    let mut sub = Structure::new(
        atoms.iter().map(|&a| structure.numbers[a]).collect(),
        atoms.iter().map(|&a| structure.positions[a]).collect(),
    );
    sub.cell = structure.cell;
    sub.pbc = structure.pbc;
    sub.fixed = atoms.iter().map(|&a| structure.fixed[a]).collect();
    sub.tags = atoms.iter().map(|&a| structure.tags[a]).collect();
    sub
}

impl Composite {
    /// A composite of `parts` for structures like `reference`: every atom in
    /// exactly one part; `coupling` between parts (none: parts do not interact).
    pub fn new(
        reference: &Structure,
        parts: Vec<Part>,
        coupling: Option<LennardJonesCoupling>,
    ) -> Result<Self, PotentialError> {
        let n = reference.len();
        let invalid = |reason: String| PotentialError::InvalidParameter {
            model: "composite".into(),
            name: "parts".into(),
            reason,
        };
        if parts.is_empty() {
            return Err(invalid("a composite model needs at least one part".into()));
        }
        let mut owner: Vec<Option<usize>> = vec![None; n];
        for (p, part) in parts.iter().enumerate() {
            if part.atoms.is_empty() {
                return Err(invalid(format!(
                    "part {p} ({}) selects no atoms",
                    part.label
                )));
            }
            for &a in &part.atoms {
                if a >= n {
                    return Err(invalid(format!(
                        "part {p} ({}) selects atom {a}, but the structure has {n} atoms",
                        part.label
                    )));
                }
                if let Some(q) = owner[a] {
                    return Err(invalid(format!(
                        "atom {a} is in part {q} ({}) and part {p} ({}); parts must not overlap",
                        parts[q].label, part.label
                    )));
                }
                owner[a] = Some(p);
            }
        }
        if let Some(a) = owner.iter().position(Option::is_none) {
            return Err(invalid(format!(
                "atom {a} ({}) is in no part; every atom needs a model",
                reference.element(a).symbol
            )));
        }
        let caches = parts.iter().map(|_| Mutex::new(None)).collect();
        Ok(Self {
            numbers: reference.numbers.clone(),
            parts,
            caches,
            coupling,
        })
    }

    /// The parts.
    pub fn parts(&self) -> &[Part] {
        &self.parts
    }

    /// The coupling, if any.
    pub fn coupling(&self) -> Option<&LennardJonesCoupling> {
        self.coupling.as_ref()
    }

    /// The energy split into parts and coupling (eV), writing the forces (eV/Å) into `forces`.
    pub fn energy_terms(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<CompositeEnergy, PotentialError> {
        check_buffer(structure, forces)?;
        if structure.numbers != self.numbers {
            return Err(PotentialError::Unsupported {
                model: "composite".into(),
                reason: format!(
                    "the model was built for {} atoms ({}) and is given {} ({})",
                    self.numbers.len(),
                    atoms::structure::formula_of(self.numbers.iter().copied()),
                    structure.len(),
                    structure.formula()
                ),
            });
        }
        forces.fill([0.0; 3]);
        let mut energies = Vec::with_capacity(self.parts.len());
        for (part, cache) in self.parts.iter().zip(&self.caches) {
            let all_fixed = part.atoms.iter().all(|&a| structure.fixed[a]);
            let positions: Vec<[f64; 3]> =
                part.atoms.iter().map(|&a| structure.positions[a]).collect();
            // The cache is locked only to look and to store, never while a
            // part is computed: walkers on other threads compute in parallel.
            // Only a part with every atom fixed is cached (the slab).
            let lock = || match cache.lock() {
                Ok(guard) => guard,
                Err(poisoned) => poisoned.into_inner(),
            };
            if all_fixed {
                let guard = lock();
                if let Some(cached) = guard.as_ref().filter(|c| {
                    c.positions == positions && c.cell == structure.cell && c.pbc == structure.pbc
                }) {
                    scatter(cached, &part.atoms, forces);
                    energies.push(cached.energy);
                    continue;
                }
            }
            let mut sub = sub_structure(structure, &part.atoms);
            if !part.periodic {
                sub.cell = None;
                sub.pbc = [false; 3];
            }
            let mut part_forces = vec![[0.0; 3]; sub.len()];
            let energy = part
                .model
                .energy_forces(&sub, &mut part_forces)
                .map_err(|error| match error {
                    // Kept as it is, so that the search sees a worker's death.
                    PotentialError::WorkerDied { model, pid, status } => {
                        PotentialError::WorkerDied {
                            model: format!("composite part {}: {model}", part.label),
                            pid,
                            status,
                        }
                    }
                    error => PotentialError::Engine {
                        model: "composite".into(),
                        message: format!("part {}: {error}", part.label),
                    },
                })?;
            let cached = Cached {
                positions,
                cell: structure.cell,
                pbc: structure.pbc,
                energy,
                forces: part_forces,
            };
            scatter(&cached, &part.atoms, forces);
            energies.push(energy);
            if all_fixed {
                *lock() = Some(cached);
            }
        }
        let coupling = match &self.coupling {
            None => 0.0,
            Some(coupling) => {
                let groups: Vec<&[usize]> = self.parts.iter().map(|p| p.atoms.as_slice()).collect();
                coupling.energy_forces(structure, &groups, forces)?
            }
        };
        let result = CompositeEnergy {
            parts: energies,
            coupling,
        };
        if !result.total().is_finite() || forces.iter().flatten().any(|f| !f.is_finite()) {
            return Err(PotentialError::NonFinite {
                model: "composite".into(),
            });
        }
        Ok(result)
    }
}

fn scatter(cached: &Cached, atoms: &[usize], forces: &mut [[f64; 3]]) {
    for (&a, f) in atoms.iter().zip(&cached.forces) {
        add_to(&mut forces[a], *f);
    }
}

impl Potential for Composite {
    fn name(&self) -> &str {
        "composite"
    }

    fn begin_relaxation(&self, start: &Structure) {
        if start.len() != self.numbers.len() {
            // energy_terms reports the mismatch at the first evaluation.
            return;
        }
        for part in &self.parts {
            let mut sub = sub_structure(start, &part.atoms);
            if !part.periodic {
                sub.cell = None;
                sub.pbc = [false; 3];
            }
            part.model.begin_relaxation(&sub);
        }
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        Ok(self.energy_terms(structure, forces)?.total())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interface_and_uff_parameters_are_found() {
        let au = coupling_parameters(79).map(|p| p.distance);
        assert_eq!(au, Some(2.951));
        let c = coupling_parameters(6).map(|p| p.distance);
        assert_eq!(c, Some(3.851));
        assert!(coupling_parameters(11).is_none());
    }

    #[test]
    fn interface_sigma_is_the_pair_minimum_distance() {
        // For a 12-6 fcc crystal the nearest-neighbour distance is 0.9715 r₀
        // (full lattice sums); INTERFACE fits densities at 298 K, so r₀
        // times that factor lands within 1.2 % of the experimental
        // nearest-neighbour distances (Au 2.884, Ag 2.889, Cu 2.556,
        // Ni 2.492, Pd 2.751, Pt 2.775, Al 2.864, Pb 3.500 Å).
        let experiment = [
            (79, 2.884),
            (47, 2.889),
            (29, 2.556),
            (28, 2.492),
            (46, 2.751),
            (78, 2.775),
            (13, 2.864),
            (82, 3.500),
        ];
        for (z, nn) in experiment {
            let r0 = coupling_parameters(z).map_or(0.0, |p| p.distance);
            let predicted: f64 = 0.9715 * r0;
            assert!(
                ((predicted - nn) / nn).abs() < 0.012,
                "Z = {z}: {predicted} vs {nn}"
            );
        }
    }

    #[test]
    fn coupling_options_are_validated() {
        let bad = CouplingOptions {
            cutoff: 5.0,
            switch_start: 6.0,
            ..CouplingOptions::default()
        };
        assert!(bad.validate().is_err());
        let bad = CouplingOptions {
            epsilon_scale: f64::NAN,
            ..CouplingOptions::default()
        };
        assert!(bad.validate().is_err());
        assert!(CouplingOptions::default().validate().is_ok());
    }
}
