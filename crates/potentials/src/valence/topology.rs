//! The valence model's topology: bonds found in the reference structure,
//! UFF atom types read off each atom's coordination, and every bend,
//! torsion, inversion and non-bonded exclusion with its parameters.

use std::collections::HashSet;

use atoms::vector::norm;
use atoms::{Lattice, Structure, neighbour_pairs};

use super::geometry::{cos_angle, sin_out_of_plane};
use super::parameters::{
    KCAL_PER_MOL, UFF_FORCE_PREFACTOR, UFF_INVERSION_CARBONYL, UFF_INVERSION_SP2,
    UFF_SP2_TORSION_BOND_ORDER, UFF_SP2_TORSION_PREFACTOR, UFF_TORSION_SP3_SP2,
    UFF_TORSION_SP3_SP2_CONJUGATED, UffType, bond_energy, bond_order_from_length,
    uff_group16_barrier, uff_type,
};
pub use super::parameters::{
    LINEAR_BEND_DEGREES, LINEAR_CENTRE_DEGREES, LINEARITY_END_DEGREES, LINEARITY_START_DEGREES,
    PLANAR_NITROGEN_DEGREES,
};
use crate::PotentialError;

/// An atom's hybridization, read off its UFF type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Hybridization {
    /// Terminal atoms (H, halogens) and anything that is never a torsion centre.
    None,
    /// Linear (C_1, N_1, O_1).
    Sp,
    /// Trigonal (C_2, N_R, N_2, O_2, S_2), including conjugated O/S for torsions.
    Sp2,
    /// Tetrahedral (C_3, N_3, O_3, Si3, P_3, S_3).
    Sp3,
}

/// One bond vector of a term, r_b − r_a for the term's atoms a → b: `sign` × the bond's vector.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Arm {
    /// Index into [`Topology::bonds`].
    pub bond: usize,
    /// +1 when the arm runs from the bond's `i` to its `j`, −1 the other way.
    pub sign: f64,
}

/// A Morse bond stretch that can dissociate.
#[derive(Clone, Debug, PartialEq)]
pub struct Bond {
    /// First atom (the lower index).
    pub i: usize,
    /// Second atom.
    pub j: usize,
    /// Reference (equilibrium) length r₀ in Å.
    pub length: f64,
    /// Bond order estimated from r₀ with UFF's natural-length relation.
    pub order: f64,
    /// Well depth D (dissociation energy) in eV.
    pub depth: f64,
    /// Harmonic force constant k = 664.12 Z_i Z_j / r₀³ in eV/Å².
    pub force_constant: f64,
    /// Morse range parameter α = √(k / 2D) in 1/Å.
    pub alpha: f64,
}

/// A harmonic-cosine bend i-j-k about its reference angle.
#[derive(Clone, Debug, PartialEq)]
pub struct Bend {
    /// The atoms i, j (centre), k.
    pub atoms: [usize; 3],
    /// j → i and j → k.
    pub arms: [Arm; 2],
    /// Reference angle θ₀ in rad.
    pub angle: f64,
    /// UFF force constant K in eV/rad² (the curvature at θ₀).
    pub force_constant: f64,
    /// `true` for θ₀ above [`LINEAR_BEND_DEGREES`]: E = K (1 + cos θ).
    pub linear: bool,
}

/// A UFF torsion i-j-k-l: E = ½ V [1 − cos(nφ₀) cos(nφ)].
#[derive(Clone, Debug, PartialEq)]
pub struct Torsion {
    /// The atoms i, j, k, l.
    pub atoms: [usize; 4],
    /// i → j, j → k, k → l.
    pub arms: [Arm; 3],
    /// Periodicity n (2, 3 or 6).
    pub periodicity: u8,
    /// cos(nφ₀), +1 or −1.
    pub phase: f64,
    /// Barrier V in eV, already divided by the number of torsions about the j-k bond.
    pub barrier: f64,
}

/// An inversion (out-of-plane) term at a planar three-coordinate centre.
#[derive(Clone, Debug, PartialEq)]
pub struct Inversion {
    /// The centre, the two atoms spanning the plane and the out-of-plane atom.
    pub atoms: [usize; 4],
    /// centre → plane atom 1, centre → plane atom 2, centre → axis atom.
    pub arms: [Arm; 3],
    /// sin ω in the reference structure.
    pub reference: f64,
    /// Force constant in eV (UFF's K / 3, the curvature in ω at ω₀).
    pub force_constant: f64,
}

/// A pair of atoms whose Lennard-Jones interaction is excluded: 1-2 (bonded) or 1-3 (sharing a neighbour).
#[derive(Clone, Debug, PartialEq)]
pub struct Exclusion {
    /// First atom.
    pub a: usize,
    /// Second atom.
    pub b: usize,
    /// The path a → … → b (one or two arms), which fixes the periodic image.
    pub path: Vec<Arm>,
}

/// Everything the valence model knows about a structure's bonding.
#[derive(Clone, Debug)]
pub struct Topology {
    /// Atomic numbers the topology was built for.
    pub numbers: Vec<u8>,
    /// UFF type of each atom.
    pub types: Vec<&'static UffType>,
    /// Hybridization each atom has in the torsion rules.
    pub hybridization: Vec<Hybridization>,
    /// Bonds.
    pub bonds: Vec<Bond>,
    /// Bends.
    pub bends: Vec<Bend>,
    /// Torsions.
    pub torsions: Vec<Torsion>,
    /// Inversions.
    pub inversions: Vec<Inversion>,
    /// Excluded non-bonded pairs (1-2 and 1-3).
    pub exclusions: Vec<Exclusion>,
}

/// The lattice of `structure`'s cell (the minimum image of its bond
/// vectors), `None` without periodic axes.
pub(crate) fn lattice_of(
    structure: &Structure,
    model: &str,
) -> Result<Option<Lattice>, PotentialError> {
    structure
        .lattice()
        .map_err(|error| PotentialError::Unsupported {
            model: model.into(),
            reason: error.to_string(),
        })
}

/// r_j − r_i in Å, the minimum image when `lattice` is given, and its lattice shift.
#[inline]
pub(crate) fn bond_vector(
    positions: &[[f64; 3]],
    i: usize,
    j: usize,
    lattice: Option<&Lattice>,
) -> ([f64; 3], [i32; 3]) {
    let (a, b) = (positions[i], positions[j]);
    let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    match lattice {
        Some(lattice) => lattice.minimum_image(d),
        None => (d, [0; 3]),
    }
}

/// Neighbours of one atom: (other atom, arm from this atom to it).
type Neighbours = Vec<(usize, Arm)>;

impl Topology {
    /// Build the topology of `reference`: atoms i and j are bonded when
    /// |r_ij| < r_cov,i + r_cov,j + `tolerance` (ASE's covalent radii, the
    /// rule of curvhop's `internals` connectivity), minimum image under
    /// periodic boundaries.
    pub fn build(reference: &Structure, tolerance: f64) -> Result<Topology, PotentialError> {
        let model = "valence";
        let n = reference.len();
        let unsupported = |reason: String| PotentialError::Unsupported {
            model: model.into(),
            reason,
        };
        reference
            .validate()
            .map_err(|error| unsupported(error.to_string()))?;
        // Elements first: a structure with, say, a metal slab should hear
        // that the valence model has no parameters for it, not about its bonds.
        for (index, &number) in reference.numbers.iter().enumerate() {
            if !super::parameters::UFF_TYPES
                .iter()
                .any(|t| t.number == number)
            {
                return Err(PotentialError::UnknownElement {
                    model: model.into(),
                    symbol: reference.element(index).symbol.into(),
                    index,
                });
            }
        }
        let images = lattice_of(reference, model)?;
        let radii: Vec<f64> = (0..n)
            .map(|i| reference.element(i).covalent_radius)
            .collect();
        let largest = radii.iter().copied().fold(0.0, f64::max);
        let pairs = neighbour_pairs(reference, 2.0 * largest + tolerance)
            .map_err(|error| unsupported(error.to_string()))?;

        let mut bonds_found: Vec<(usize, usize, f64)> = Vec::new();
        let mut seen = HashSet::new();
        for pair in &pairs {
            if pair.distance >= radii[pair.i] + radii[pair.j] + tolerance {
                continue;
            }
            if pair.i == pair.j {
                return Err(unsupported(format!(
                    "atom {} is bonded to its own periodic image; the cell is too small for a bonded model",
                    pair.i
                )));
            }
            if !seen.insert((pair.i, pair.j)) {
                return Err(unsupported(format!(
                    "atoms {} and {} are bonded through two periodic images; the cell is too small",
                    pair.i, pair.j
                )));
            }
            if let Some(images) = &images {
                let (wrapped, _) = bond_vector(&reference.positions, pair.i, pair.j, Some(images));
                let differs = (0..3).any(|k| (wrapped[k] - pair.vector[k]).abs() > 1e-8);
                if differs || pair.distance >= images.half_spacing() {
                    return Err(unsupported(format!(
                        "bond {}-{} ({:.3} Å) is longer than half the cell's smallest lattice-plane spacing ({:.3} Å)",
                        pair.i,
                        pair.j,
                        pair.distance,
                        images.half_spacing()
                    )));
                }
            }
            bonds_found.push((pair.i, pair.j, pair.distance));
        }
        bonds_found.sort_by_key(|b| (b.0, b.1));

        // Reference bond vectors and each atom's neighbours.
        let vectors: Vec<[f64; 3]> = bonds_found
            .iter()
            .map(|&(i, j, _)| bond_vector(&reference.positions, i, j, images.as_ref()).0)
            .collect();
        let mut neighbours: Vec<Neighbours> = vec![Vec::new(); n];
        for (b, &(i, j, _)) in bonds_found.iter().enumerate() {
            neighbours[i].push((j, Arm { bond: b, sign: 1.0 }));
            neighbours[j].push((
                i,
                Arm {
                    bond: b,
                    sign: -1.0,
                },
            ));
        }
        let arm_vector = |arm: Arm| -> [f64; 3] { vectors[arm.bond].map(|x| arm.sign * x) };

        // UFF types from element and coordination.
        let mut types = Vec::with_capacity(n);
        for a in 0..n {
            let label = type_label(reference.numbers[a], &neighbours[a], &arm_vector);
            let Some(label) = label else {
                return Err(PotentialError::UnknownElement {
                    model: model.into(),
                    symbol: reference.element(a).symbol.into(),
                    index: a,
                });
            };
            let Some(t) = uff_type(label) else {
                return Err(PotentialError::UnknownElement {
                    model: model.into(),
                    symbol: reference.element(a).symbol.into(),
                    index: a,
                });
            };
            types.push(t);
        }
        let base: Vec<Hybridization> = types.iter().map(|t| hybridization_of(t.label)).collect();
        // Two-coordinate O and S next to an sp2 or sp atom are conjugated and
        // planar (as RDKit's UFF typing has it): sp2 in the torsion rules, so
        // that a carboxylic O–H prefers the molecular plane.
        let hybridization: Vec<Hybridization> = (0..n)
            .map(|a| {
                let group16 = matches!(reference.numbers[a], 8 | 16);
                let conjugated = neighbours[a]
                    .iter()
                    .any(|&(b, _)| matches!(base[b], Hybridization::Sp2 | Hybridization::Sp));
                if group16
                    && base[a] == Hybridization::Sp3
                    && neighbours[a].len() == 2
                    && conjugated
                {
                    Hybridization::Sp2
                } else {
                    base[a]
                }
            })
            .collect();

        // Bonds.
        let bonds: Vec<Bond> = bonds_found
            .iter()
            .map(|&(i, j, length)| {
                let (ti, tj) = (types[i], types[j]);
                let order = bond_order_from_length(ti, tj, length);
                // A pair within the bonding rule is at least a single bond:
                // long single bonds (n < 1 by UFF's steep length relation)
                // keep the single-bond energy.
                let depth = bond_energy(reference.numbers[i], reference.numbers[j], order.max(1.0));
                let force_constant =
                    UFF_FORCE_PREFACTOR * ti.effective_charge * tj.effective_charge
                        / length.powi(3)
                        * KCAL_PER_MOL;
                Bond {
                    i,
                    j,
                    length,
                    order,
                    depth,
                    force_constant,
                    alpha: (force_constant / (2.0 * depth)).sqrt(),
                }
            })
            .collect();

        // Bends and 1-3 exclusions.
        let mut bends = Vec::new();
        let mut exclusions: Vec<Exclusion> = bonds
            .iter()
            .enumerate()
            .map(|(b, bond)| Exclusion {
                a: bond.i,
                b: bond.j,
                path: vec![Arm { bond: b, sign: 1.0 }],
            })
            .collect();
        for j in 0..n {
            let list = &neighbours[j];
            for p in 0..list.len() {
                for q in p + 1..list.len() {
                    let (i, u) = list[p];
                    let (k, v) = list[q];
                    let (u_ref, v_ref) = (arm_vector(u), arm_vector(v));
                    let (cos0, ..) = cos_angle(u_ref, v_ref);
                    let angle = cos0.clamp(-1.0, 1.0).acos();
                    let (r_ij, r_jk) = (norm(u_ref), norm(v_ref));
                    let r_ik2 = r_ij * r_ij + r_jk * r_jk - 2.0 * r_ij * r_jk * cos0;
                    let bracket = 3.0 * r_ij * r_jk * (1.0 - cos0 * cos0) - r_ik2 * cos0;
                    let force_constant =
                        UFF_FORCE_PREFACTOR * types[i].effective_charge * types[k].effective_charge
                            / r_ik2.powf(2.5)
                            * bracket
                            * KCAL_PER_MOL;
                    bends.push(Bend {
                        atoms: [i, j, k],
                        arms: [u, v],
                        angle,
                        force_constant,
                        linear: angle.to_degrees() > LINEAR_BEND_DEGREES,
                    });
                    if i != k {
                        exclusions.push(Exclusion {
                            a: i,
                            b: k,
                            path: vec![
                                Arm {
                                    bond: u.bond,
                                    sign: -u.sign,
                                },
                                v,
                            ],
                        });
                    }
                }
            }
        }

        // Torsions about every bond between two non-terminal, non-linear centres.
        let mut torsions = Vec::new();
        for (b, bond) in bonds.iter().enumerate() {
            let (j, k) = (bond.i, bond.j);
            let Some((periodicity, phase, barrier)) = torsion_rule(
                j,
                k,
                bond.order,
                reference,
                &types,
                &hybridization,
                &neighbours,
            ) else {
                continue;
            };
            let mut about_bond = Vec::new();
            for &(i, to_i) in &neighbours[j] {
                if to_i.bond == b {
                    continue;
                }
                for &(l, to_l) in &neighbours[k] {
                    if to_l.bond == b || l == i {
                        continue;
                    }
                    about_bond.push(Torsion {
                        atoms: [i, j, k, l],
                        arms: [
                            Arm {
                                bond: to_i.bond,
                                sign: -to_i.sign,
                            },
                            Arm { bond: b, sign: 1.0 },
                            to_l,
                        ],
                        periodicity,
                        phase,
                        barrier: 0.0,
                    });
                }
            }
            let count = about_bond.len() as f64;
            for mut torsion in about_bond {
                torsion.barrier = barrier * KCAL_PER_MOL / count;
                torsions.push(torsion);
            }
        }

        // Inversions at planar three-coordinate C and N.
        let mut inversions = Vec::new();
        for centre in 0..n {
            let label = types[centre].label;
            if neighbours[centre].len() != 3 || !matches!(label, "C_2" | "N_R") {
                continue;
            }
            let carbonyl = reference.numbers[centre] == 6
                && neighbours[centre]
                    .iter()
                    .any(|&(o, _)| types[o].label == "O_2");
            let constant = if carbonyl {
                UFF_INVERSION_CARBONYL
            } else {
                UFF_INVERSION_SP2
            };
            for axis in 0..3 {
                let (p, q) = ((axis + 1) % 3, (axis + 2) % 3);
                let list = &neighbours[centre];
                let arms = [list[p].1, list[q].1, list[axis].1];
                let (reference_sine, ..) = sin_out_of_plane(
                    arm_vector(arms[0]),
                    arm_vector(arms[1]),
                    arm_vector(arms[2]),
                );
                inversions.push(Inversion {
                    atoms: [centre, list[p].0, list[q].0, list[axis].0],
                    arms,
                    reference: reference_sine,
                    force_constant: constant / 3.0 * KCAL_PER_MOL,
                });
            }
        }

        Ok(Topology {
            numbers: reference.numbers.clone(),
            types,
            hybridization,
            bonds,
            bends,
            torsions,
            inversions,
            exclusions,
        })
    }

    /// Number of atoms.
    pub fn len(&self) -> usize {
        self.numbers.len()
    }

    /// `true` for a topology of no atoms.
    pub fn is_empty(&self) -> bool {
        self.numbers.is_empty()
    }

    /// Bonded pairs (i, j), i < j.
    pub fn bonded_pairs(&self) -> Vec<(usize, usize)> {
        self.bonds.iter().map(|b| (b.i, b.j)).collect()
    }
}

/// The UFF label for an atom of element `number` with these neighbours.
fn type_label(
    number: u8,
    neighbours: &Neighbours,
    arm_vector: &dyn Fn(Arm) -> [f64; 3],
) -> Option<&'static str> {
    let count = neighbours.len();
    // Bond angles at this atom, in degrees.
    let angles = || -> Vec<f64> {
        let mut angles = Vec::new();
        for p in 0..count {
            for q in p + 1..count {
                let (c, ..) = cos_angle(arm_vector(neighbours[p].1), arm_vector(neighbours[q].1));
                angles.push(c.clamp(-1.0, 1.0).acos().to_degrees());
            }
        }
        angles
    };
    let linear = || count == 2 && angles()[0] > LINEAR_CENTRE_DEGREES;
    let label = match number {
        1 => "H_",
        6 => match count {
            0 | 1 => "C_1",
            2 if linear() => "C_1",
            2 | 3 => "C_2",
            _ => "C_3",
        },
        7 => match count {
            0 | 1 => "N_1",
            2 if linear() => "N_1",
            2 => "N_2",
            3 if angles().iter().sum::<f64>() >= PLANAR_NITROGEN_DEGREES => "N_R",
            _ => "N_3",
        },
        8 => match count {
            0 | 1 => "O_2",
            2 if linear() => "O_1",
            _ => "O_3",
        },
        9 => "F_",
        14 => "Si3",
        15 => match count {
            0..=3 => "P_3+3",
            _ => "P_3+5",
        },
        16 => match count {
            0 | 1 => "S_2",
            2 => "S_3+2",
            3 => "S_3+4",
            _ => "S_3+6",
        },
        17 => "Cl",
        35 => "Br",
        53 => "I_",
        _ => return None,
    };
    Some(label)
}

/// Hybridization of a UFF type, from its label.
fn hybridization_of(label: &str) -> Hybridization {
    match label {
        "C_3" | "N_3" | "O_3" | "Si3" | "P_3+3" | "P_3+5" | "S_3+2" | "S_3+4" | "S_3+6" => {
            Hybridization::Sp3
        }
        "C_2" | "N_R" | "N_2" | "O_2" | "S_2" => Hybridization::Sp2,
        "C_1" | "N_1" | "O_1" => Hybridization::Sp,
        _ => Hybridization::None,
    }
}

/// UFF's torsion parameters (n, cos nφ₀, V in kcal/mol for the whole bond)
/// for the bond j-k, `None` when it has no torsion (a terminal or sp centre).
fn torsion_rule(
    j: usize,
    k: usize,
    order: f64,
    reference: &Structure,
    types: &[&'static UffType],
    hybridization: &[Hybridization],
    neighbours: &[Neighbours],
) -> Option<(u8, f64, f64)> {
    use Hybridization::{Sp2, Sp3};
    if neighbours[j].len() < 2 || neighbours[k].len() < 2 {
        return None;
    }
    let group16 = |a: usize| matches!(reference.numbers[a], 8 | 16 | 34 | 52);
    // An sp2 atom with another sp2 neighbour besides `other`.
    let conjugated = |a: usize, other: usize| {
        neighbours[a]
            .iter()
            .any(|&(b, _)| b != other && hybridization[b] == Sp2)
    };
    match (hybridization[j], hybridization[k]) {
        (Sp3, Sp3) => {
            if group16(j) && group16(k) {
                let v = (uff_group16_barrier(reference.numbers[j])
                    * uff_group16_barrier(reference.numbers[k]))
                .sqrt();
                // n = 2, φ₀ = 90°: cos(nφ₀) = −1.
                Some((2, -1.0, v))
            } else {
                // n = 3, φ₀ = 180°: staggered.
                let v = (types[j].sp3_torsion * types[k].sp3_torsion).sqrt();
                Some((3, -1.0, v))
            }
        }
        (Sp2, Sp2) => {
            // n = 2, φ₀ = 180°; UFF's bond-order dependence of the barrier.
            let v = UFF_SP2_TORSION_PREFACTOR
                * (types[j].sp2_torsion * types[k].sp2_torsion).sqrt()
                * (1.0 + UFF_SP2_TORSION_BOND_ORDER * order.ln());
            Some((2, 1.0, v.max(0.0)))
        }
        (Sp3, Sp2) | (Sp2, Sp3) => {
            let sp2 = if hybridization[j] == Sp2 { j } else { k };
            let sp3 = if sp2 == j { k } else { j };
            if conjugated(sp2, sp3) {
                // Propene-like: n = 3, φ₀ = 180°.
                Some((3, -1.0, UFF_TORSION_SP3_SP2_CONJUGATED))
            } else {
                // n = 6, φ₀ = 0°.
                Some((6, 1.0, UFF_TORSION_SP3_SP2))
            }
        }
        _ => None,
    }
}
