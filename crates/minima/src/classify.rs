//! Is the molecule still the molecule? Dissociation checks before and after relaxation.
//!
//! The molecules of a search are groups of atoms (e.g. the adsorbate, tag 0).
//! Their bonds — pairs closer than the sum of covalent radii plus a tolerance,
//! 0.5 Å by default (the seed paper's rule), minimum image under periodic
//! boundaries — are taken from the reference structure. Only bonds among
//! molecule atoms count: an adsorbate touching the surface is not dissociated.
//! A structure is *intact* when its molecular bond graph equals the
//! reference's; otherwise it is *dissociated* and reported with the formulas
//! of its molecular fragments, e.g. `CH3 + H` (a rearranged but connected
//! molecule, e.g. an isomer, is reported as dissociated with one fragment).

use atoms::{Selection, SelectionError, Structure};
use serde::{Deserialize, Serialize};

/// Why molecules could not be set up or checked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ClassifyError {
    /// A molecule selection is bad.
    #[error("molecule selection: {0}")]
    Selection(SelectionError),
    /// An atom belongs to two molecules.
    #[error("atom {atom} is in two molecule selections")]
    Overlap {
        /// The atom's index.
        atom: usize,
    },
    /// Bonds could not be found (unusable cell, coincident atoms …).
    #[error("connectivity: {0}")]
    Connectivity(internals::InternalsError),
    /// The structure has a different number of atoms than the reference.
    #[error("structure has {found} atoms, the reference {expected}")]
    AtomCount {
        /// Atoms in the reference.
        expected: usize,
        /// Atoms in the structure.
        found: usize,
    },
    /// The bond tolerance is not a finite number ≥ 0.
    #[error("bond tolerance {0} Å: expected a finite number ≥ 0")]
    Tolerance(f64),
}

// Wrapped errors are part of the message, not a `source()`, so a chain
// printed with `{:#}` says each thing once (one policy in every crate).
impl From<SelectionError> for ClassifyError {
    fn from(error: SelectionError) -> Self {
        ClassifyError::Selection(error)
    }
}

impl From<internals::InternalsError> for ClassifyError {
    fn from(error: internals::InternalsError) -> Self {
        ClassifyError::Connectivity(error)
    }
}

/// Elements whose compounds are covalent molecules: H, B, C, N, O, F, Si, P,
/// S, Cl, As, Se, Br, Te, I. Metals and noble gases are never auto-detected
/// as molecules (a metal slab or an argon cluster has no molecular bonds).
pub const MOLECULAR_ELEMENTS: [u8; 15] = [1, 5, 6, 7, 8, 9, 14, 15, 16, 17, 33, 34, 35, 52, 53];

/// How a structure's molecules compare with the reference.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Classification {
    /// `true` when every molecular bond of the reference is there and no new one formed.
    pub intact: bool,
    /// Formulas of the molecular fragments, largest first, e.g. `["CH3", "H"]`.
    pub fragments: Vec<String>,
    /// Reference bonds that are broken, as atom pairs.
    pub broken: Vec<[usize; 2]>,
    /// Bonds among molecule atoms that the reference does not have.
    pub formed: Vec<[usize; 2]>,
}

impl Classification {
    /// The fragments joined as chemists write them, e.g. `CH3 + H`.
    pub fn fragments_text(&self) -> String {
        self.fragments.join(" + ")
    }
}

/// The molecules of a search and their reference bonds.
#[derive(Clone, Debug, PartialEq)]
pub struct Molecules {
    groups: Vec<Vec<usize>>,
    atoms: Vec<usize>,
    n_atoms: usize,
    bond_tolerance: f64,
    reference_bonds: Vec<[usize; 2]>,
}

/// Covalent bonds among `atoms` of `structure` (pairs i < j, sorted): closer
/// than r_cov(i) + r_cov(j) + `tolerance` Å, minimum image (internals' connectivity).
pub fn bonds_among(
    structure: &Structure,
    atoms: &[usize],
    tolerance: f64,
) -> Result<Vec<[usize; 2]>, ClassifyError> {
    if atoms.len() < 2 {
        return Ok(Vec::new());
    }
    let options = internals::Options {
        bond_tolerance: tolerance,
        atoms: Some(atoms.to_vec()),
        ..internals::Options::default()
    };
    Ok(internals::Connectivity::build(structure, &options)?.bond_pairs())
}

/// Connected components of `atoms` over `bonds`, each sorted, ordered by first atom.
pub fn components(atoms: &[usize], bonds: &[[usize; 2]]) -> Vec<Vec<usize>> {
    let position = |atom: usize| atoms.binary_search(&atom).ok();
    let mut parent: Vec<usize> = (0..atoms.len()).collect();
    fn find(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    for &[a, b] in bonds {
        if let (Some(i), Some(j)) = (position(a), position(b)) {
            let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
            if ri != rj {
                parent[ri.max(rj)] = ri.min(rj);
            }
        }
    }
    let mut groups: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for i in 0..atoms.len() {
        let root = find(&mut parent, i);
        groups.entry(root).or_default().push(atoms[i]);
    }
    let mut groups: Vec<Vec<usize>> = groups.into_values().collect();
    groups.sort_by_key(|g| g[0]);
    groups
}

fn sorted_unique(mut atoms: Vec<usize>) -> Vec<usize> {
    atoms.sort_unstable();
    atoms.dedup();
    atoms
}

impl Molecules {
    /// Molecules given by selections of `reference` (each selection one molecule).
    pub fn from_selections(
        reference: &Structure,
        selections: &[Selection],
        bond_tolerance: f64,
    ) -> Result<Self, ClassifyError> {
        let groups = selections
            .iter()
            .map(|s| s.indices(reference))
            .collect::<Result<Vec<_>, _>>()?;
        Self::from_groups(reference, groups, bond_tolerance)
    }

    /// Molecules found automatically: the bonded fragments of the reference's
    /// atoms of [`MOLECULAR_ELEMENTS`] (metal surfaces and noble-gas or metal
    /// clusters have none).
    pub fn detect(reference: &Structure, bond_tolerance: f64) -> Result<Self, ClassifyError> {
        check_tolerance(bond_tolerance)?;
        let candidates: Vec<usize> = (0..reference.len())
            .filter(|&i| MOLECULAR_ELEMENTS.contains(&reference.numbers[i]))
            .collect();
        let bonds = bonds_among(reference, &candidates, bond_tolerance)?;
        Self::from_groups(reference, components(&candidates, &bonds), bond_tolerance)
    }

    /// Molecules from explicit atom groups of `reference`.
    pub fn from_groups(
        reference: &Structure,
        groups: Vec<Vec<usize>>,
        bond_tolerance: f64,
    ) -> Result<Self, ClassifyError> {
        check_tolerance(bond_tolerance)?;
        let n_atoms = reference.len();
        let mut owner = vec![false; n_atoms];
        for group in &groups {
            for &atom in group {
                if atom >= n_atoms {
                    return Err(SelectionError::IndexOutOfRange {
                        text: format!("index:{atom}"),
                        index: atom,
                        n_atoms,
                    }
                    .into());
                }
                if owner[atom] {
                    return Err(ClassifyError::Overlap { atom });
                }
                owner[atom] = true;
            }
        }
        let groups: Vec<Vec<usize>> = groups
            .into_iter()
            .map(sorted_unique)
            .filter(|g| !g.is_empty())
            .collect();
        let atoms = sorted_unique(groups.iter().flatten().copied().collect());
        let reference_bonds = bonds_among(reference, &atoms, bond_tolerance)?;
        Ok(Self {
            groups,
            atoms,
            n_atoms,
            bond_tolerance,
            reference_bonds,
        })
    }

    /// The molecules' atom groups.
    pub fn groups(&self) -> &[Vec<usize>] {
        &self.groups
    }

    /// Every molecule atom, ascending.
    pub fn atoms(&self) -> &[usize] {
        &self.atoms
    }

    /// `true` when the search has no molecules (e.g. a bare cluster).
    pub fn is_empty(&self) -> bool {
        self.atoms.is_empty()
    }

    /// The reference's molecular bonds.
    pub fn reference_bonds(&self) -> &[[usize; 2]] {
        &self.reference_bonds
    }

    /// Compare `structure`'s molecular bonds and fragments with the reference's.
    pub fn classify(&self, structure: &Structure) -> Result<Classification, ClassifyError> {
        if structure.len() != self.n_atoms {
            return Err(ClassifyError::AtomCount {
                expected: self.n_atoms,
                found: structure.len(),
            });
        }
        let bonds = bonds_among(structure, &self.atoms, self.bond_tolerance)?;
        let broken: Vec<[usize; 2]> = self
            .reference_bonds
            .iter()
            .filter(|b| bonds.binary_search(b).is_err())
            .copied()
            .collect();
        let formed: Vec<[usize; 2]> = bonds
            .iter()
            .filter(|b| self.reference_bonds.binary_search(b).is_err())
            .copied()
            .collect();
        let mut fragments: Vec<(usize, String)> = components(&self.atoms, &bonds)
            .into_iter()
            .map(|g| {
                (
                    g.len(),
                    atoms::structure::formula_of(g.iter().map(|&a| structure.numbers[a])),
                )
            })
            .collect();
        fragments.sort_by(|a, b| b.0.cmp(&a.0).then_with(|| a.1.cmp(&b.1)));
        Ok(Classification {
            intact: broken.is_empty() && formed.is_empty(),
            fragments: fragments.into_iter().map(|(_, f)| f).collect(),
            broken,
            formed,
        })
    }
}

fn check_tolerance(tolerance: f64) -> Result<(), ClassifyError> {
    if tolerance.is_finite() && tolerance >= 0.0 {
        Ok(())
    } else {
        Err(ClassifyError::Tolerance(tolerance))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use atoms::Cell;

    fn methane() -> Structure {
        let d = 1.09 / 3f64.sqrt();
        Structure::new(
            vec![6, 1, 1, 1, 1],
            vec![
                [0.0, 0.0, 0.0],
                [d, d, d],
                [-d, -d, d],
                [-d, d, -d],
                [d, -d, -d],
            ],
        )
    }

    /// Methane 2.2 Å above a 2×2 layer of silver, in a periodic cell.
    fn methane_on_silver() -> Structure {
        let a = 2.889;
        let mut numbers = vec![47; 4];
        let mut positions = vec![
            [0.0, 0.0, 0.0],
            [a, 0.0, 0.0],
            [a / 2.0, a * 0.75f64.sqrt(), 0.0],
            [1.5 * a, a * 0.75f64.sqrt(), 0.0],
        ];
        for p in methane().positions {
            positions.push([p[0], p[1], p[2] + 3.2]);
        }
        numbers.extend(methane().numbers);
        let cell = Cell::new([
            [2.0 * a, 0.0, 0.0],
            [a, 2.0 * a * 0.75f64.sqrt(), 0.0],
            [0.0, 0.0, 20.0],
        ]);
        let mut s = Structure::new(numbers, positions).with_cell(cell, [true, true, false]);
        s.tags = vec![1, 1, 1, 1, 0, 0, 0, 0, 0];
        s
    }

    #[test]
    fn methane_with_one_hydrogen_pulled_off_is_ch3_plus_h() -> Result<(), ClassifyError> {
        let reference = methane();
        let molecules = Molecules::detect(&reference, 0.5)?;
        assert_eq!(molecules.groups(), &[vec![0, 1, 2, 3, 4]]);
        assert_eq!(molecules.reference_bonds().len(), 4);
        let same = molecules.classify(&reference)?;
        assert!(same.intact);
        assert_eq!(same.fragments_text(), "CH4");

        let mut pulled = reference.clone();
        pulled.positions[1] = [3.0, 3.0, 3.0];
        let c = molecules.classify(&pulled)?;
        assert!(!c.intact);
        assert_eq!(c.fragments, vec!["CH3".to_string(), "H".to_string()]);
        assert_eq!(c.broken, vec![[0, 1]]);
        assert_eq!(c.fragments_text(), "CH3 + H");
        Ok(())
    }

    #[test]
    fn a_new_bond_is_not_intact_and_two_hydrogens_make_h2() -> Result<(), ClassifyError> {
        let reference = methane();
        let molecules = Molecules::detect(&reference, 0.5)?;
        let mut s = reference.clone();
        s.positions[1] = [3.0, 3.0, 3.0];
        s.positions[2] = [3.0, 3.0, 3.74];
        let c = molecules.classify(&s)?;
        assert!(!c.intact);
        assert_eq!(c.formed, vec![[1, 2]]);
        assert_eq!(c.fragments_text(), "CH2 + H2");
        Ok(())
    }

    #[test]
    fn surface_contacts_are_not_molecular_bonds() -> Result<(), ClassifyError> {
        let reference = methane_on_silver();
        let molecules = Molecules::detect(&reference, 0.5)?;
        assert_eq!(molecules.groups(), &[vec![4, 5, 6, 7, 8]]);
        let by_tag = Molecules::from_selections(&reference, &["tag:0".parse()?], 0.5)?;
        assert_eq!(by_tag.groups(), molecules.groups());
        // Push the molecule down onto the silver (H–Ag and C–Ag well inside
        // bonding range): still intact.
        let mut touching = reference.clone();
        for p in &mut touching.positions[4..] {
            p[2] -= 1.6;
        }
        let c = molecules.classify(&touching)?;
        assert!(c.intact, "{c:?}");
        // A hydrogen moved across the periodic boundary stays bonded (minimum image).
        let mut wrapped = reference.clone();
        let cell = reference.cell.map(|c| *c.vectors()).unwrap_or_default();
        for k in 0..3 {
            wrapped.positions[5][k] += cell[0][k];
        }
        assert!(molecules.classify(&wrapped)?.intact);
        Ok(())
    }

    #[test]
    fn clusters_have_no_molecules_and_overlaps_are_errors() -> Result<(), ClassifyError> {
        let argon = Structure::new(
            vec![18; 3],
            vec![[0.0; 3], [1.1, 0.0, 0.0], [0.0, 1.1, 0.0]],
        );
        let molecules = Molecules::detect(&argon, 0.5)?;
        assert!(molecules.is_empty());
        assert!(molecules.classify(&argon)?.intact);
        assert!(matches!(
            Molecules::from_groups(&argon, vec![vec![0, 1], vec![1, 2]], 0.5),
            Err(ClassifyError::Overlap { atom: 1 })
        ));
        assert!(Molecules::detect(&argon, f64::NAN).is_err());
        Ok(())
    }
}
