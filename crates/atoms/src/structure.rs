//! The [`Structure`] type: one atomic configuration, ASE's `Atoms` in Rust.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::cell::{Cell, CellError, Lattice};
use crate::elements::{self, Element};

/// A structure whose fields do not fit together.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StructureError {
    /// A per-atom array has a length other than the number of atoms.
    #[error("per-atom array `{name}` has {found} entries but the structure has {expected} atoms")]
    LengthMismatch {
        /// The array's name (`positions`, `fixed`, `tags` or an extra property).
        name: String,
        /// The number of atoms.
        expected: usize,
        /// The array's length.
        found: usize,
    },
    /// An atomic number outside the element table.
    #[error("atom {index} has atomic number {number}, which curvhop does not know (H to Cm)")]
    UnknownElement {
        /// The atom's index.
        index: usize,
        /// The atomic number found.
        number: u8,
    },
    /// A periodic axis without a usable cell.
    #[error("periodic boundary conditions need a cell: {0}")]
    Cell(CellError),
    /// Periodic boundaries requested without any cell.
    #[error("axis {axis} is periodic but the structure has no cell")]
    PeriodicWithoutCell {
        /// The axis index.
        axis: usize,
    },
    /// An atom index beyond the end of the structure.
    #[error("atom index {index} is out of range for a structure of {atoms} atoms")]
    IndexOutOfRange {
        /// The index asked for.
        index: usize,
        /// The number of atoms.
        atoms: usize,
    },
    /// A coordinate that is NaN or infinite.
    #[error("atom {index} has a non-finite position")]
    NonFinite {
        /// The atom's index.
        index: usize,
    },
}

// Wrapped errors are part of the message, not a `source()`, so a chain
// printed with `{:#}` says each thing once (one policy in every crate).
impl From<CellError> for StructureError {
    fn from(error: CellError) -> Self {
        StructureError::Cell(error)
    }
}

/// A value in a structure's info map (the key=value pairs of an extended XYZ comment line).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum InfoValue {
    /// `T`/`F` or `True`/`False`.
    Bool(bool),
    /// An integer.
    Int(i64),
    /// A real number.
    Real(f64),
    /// A string (quoted in the file when it contains spaces).
    Str(String),
    /// Several booleans, e.g. `pbc="T T F"`.
    BoolArray(Vec<bool>),
    /// Several integers.
    IntArray(Vec<i64>),
    /// Several reals, e.g. a stress tensor.
    RealArray(Vec<f64>),
}

/// A per-atom property other than species, positions, the fixed mask and tags
/// (e.g. `forces:R:3`), kept so that files round-trip.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum PerAtom {
    /// Real values, `columns` per atom, row-major.
    Real {
        /// Values per atom.
        columns: usize,
        /// `columns × n_atoms` values, atom by atom.
        values: Vec<f64>,
    },
    /// Integer values, `columns` per atom, row-major.
    Int {
        /// Values per atom.
        columns: usize,
        /// `columns × n_atoms` values, atom by atom.
        values: Vec<i64>,
    },
    /// Logical values, `columns` per atom, row-major.
    Bool {
        /// Values per atom.
        columns: usize,
        /// `columns × n_atoms` values, atom by atom.
        values: Vec<bool>,
    },
    /// String values, `columns` per atom, row-major.
    Str {
        /// Values per atom.
        columns: usize,
        /// `columns × n_atoms` values, atom by atom.
        values: Vec<String>,
    },
}

impl PerAtom {
    /// Values per atom.
    pub fn columns(&self) -> usize {
        match self {
            PerAtom::Real { columns, .. }
            | PerAtom::Int { columns, .. }
            | PerAtom::Bool { columns, .. }
            | PerAtom::Str { columns, .. } => *columns,
        }
    }

    /// Number of atoms the array covers.
    pub fn atoms(&self) -> usize {
        let total = match self {
            PerAtom::Real { values, .. } => values.len(),
            PerAtom::Int { values, .. } => values.len(),
            PerAtom::Bool { values, .. } => values.len(),
            PerAtom::Str { values, .. } => values.len(),
        };
        total.checked_div(self.columns()).unwrap_or(0)
    }
}

/// One atomic configuration: ASE's `Atoms` fields, positions in Å.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Structure {
    /// Atomic numbers Z, one per atom.
    pub numbers: Vec<u8>,
    /// Cartesian positions in Å, one per atom.
    pub positions: Vec<[f64; 3]>,
    /// The cell (rows are lattice vectors in Å), if any.
    pub cell: Option<Cell>,
    /// Periodic boundary conditions along a, b, c.
    pub pbc: [bool; 3],
    /// `true` for atoms that never move (ASE's FixAtoms; `move_mask` false in extended XYZ).
    pub fixed: Vec<bool>,
    /// Integer tags per atom (ASE: 0 adsorbate, 1 top layer, …).
    pub tags: Vec<i32>,
    /// Key-value pairs of the extended XYZ comment line other than Lattice, Properties and pbc.
    pub info: BTreeMap<String, InfoValue>,
    /// Other per-atom properties (e.g. `forces`), by name.
    pub arrays: BTreeMap<String, PerAtom>,
}

impl Structure {
    /// A gas-phase structure (no cell, no periodicity, nothing fixed, tags 0).
    pub fn new(numbers: Vec<u8>, positions: Vec<[f64; 3]>) -> Self {
        let n = numbers.len();
        Self {
            numbers,
            positions,
            cell: None,
            pbc: [false; 3],
            fixed: vec![false; n],
            tags: vec![0; n],
            info: BTreeMap::new(),
            arrays: BTreeMap::new(),
        }
    }

    /// This structure with `cell` and periodicity `pbc`.
    pub fn with_cell(mut self, cell: Cell, pbc: [bool; 3]) -> Self {
        self.cell = Some(cell);
        self.pbc = pbc;
        self
    }

    /// Number of atoms.
    pub fn len(&self) -> usize {
        self.numbers.len()
    }

    /// `true` when the structure has no atoms.
    pub fn is_empty(&self) -> bool {
        self.numbers.is_empty()
    }

    /// `true` when any axis is periodic.
    pub fn is_periodic(&self) -> bool {
        self.pbc.iter().any(|&p| p)
    }

    /// Check that arrays have one entry per atom, elements are known, positions
    /// are finite and periodic axes have a usable cell.
    pub fn validate(&self) -> Result<(), StructureError> {
        self.check_lengths()?;
        for (index, &number) in self.numbers.iter().enumerate() {
            if elements::by_number(number).is_none() {
                return Err(StructureError::UnknownElement { index, number });
            }
        }
        for (index, p) in self.positions.iter().enumerate() {
            if p.iter().any(|x| !x.is_finite()) {
                return Err(StructureError::NonFinite { index });
            }
        }
        if self.is_periodic() {
            match &self.cell {
                None => {
                    let axis = self.pbc.iter().position(|&p| p).unwrap_or(0);
                    return Err(StructureError::PeriodicWithoutCell { axis });
                }
                Some(cell) => {
                    cell.completed(self.pbc)?;
                }
            }
        }
        Ok(())
    }

    /// Check that every per-atom array has one entry (row) per atom.
    fn check_lengths(&self) -> Result<(), StructureError> {
        let n = self.len();
        let lengths = [
            ("positions", self.positions.len()),
            ("fixed", self.fixed.len()),
            ("tags", self.tags.len()),
        ];
        for (name, found) in lengths {
            if found != n {
                return Err(StructureError::LengthMismatch {
                    name: name.into(),
                    expected: n,
                    found,
                });
            }
        }
        for (name, array) in &self.arrays {
            if array.atoms() != n || array.columns() == 0 {
                return Err(StructureError::LengthMismatch {
                    name: name.clone(),
                    expected: n,
                    found: array.atoms(),
                });
            }
        }
        Ok(())
    }

    /// The atoms at `indices` (in that order, repeats allowed) with all their
    /// per-atom data, the same cell and pbc, and the info map without the
    /// whole-structure results `energy`, `free_energy`, `stress` and `virial`
    /// (ASE drops those with the calculator when it slices `Atoms`).
    pub fn select(&self, indices: &[usize]) -> Result<Structure, StructureError> {
        self.check_lengths()?;
        let atoms = self.len();
        if let Some(&index) = indices.iter().find(|&&i| i >= atoms) {
            return Err(StructureError::IndexOutOfRange { index, atoms });
        }
        fn pick<T: Clone>(values: &[T], columns: usize, indices: &[usize]) -> Vec<T> {
            indices
                .iter()
                .flat_map(|&i| values[i * columns..(i + 1) * columns].iter().cloned())
                .collect()
        }
        let arrays = self
            .arrays
            .iter()
            .map(|(name, array)| {
                let selected = match array {
                    PerAtom::Real { columns, values } => PerAtom::Real {
                        columns: *columns,
                        values: pick(values, *columns, indices),
                    },
                    PerAtom::Int { columns, values } => PerAtom::Int {
                        columns: *columns,
                        values: pick(values, *columns, indices),
                    },
                    PerAtom::Bool { columns, values } => PerAtom::Bool {
                        columns: *columns,
                        values: pick(values, *columns, indices),
                    },
                    PerAtom::Str { columns, values } => PerAtom::Str {
                        columns: *columns,
                        values: pick(values, *columns, indices),
                    },
                };
                (name.clone(), selected)
            })
            .collect();
        let mut info = self.info.clone();
        for key in ["energy", "free_energy", "stress", "virial"] {
            info.remove(key);
        }
        Ok(Structure {
            numbers: pick(&self.numbers, 1, indices),
            positions: pick(&self.positions, 1, indices),
            cell: self.cell,
            pbc: self.pbc,
            fixed: pick(&self.fixed, 1, indices),
            tags: pick(&self.tags, 1, indices),
            info,
            arrays,
        })
    }

    /// The element of atom `index`.
    ///
    /// # Panics
    /// If the atomic number is not in the table; [`Structure::validate`] rules that out.
    pub fn element(&self, index: usize) -> &'static Element {
        match elements::by_number(self.numbers[index]) {
            Some(element) => element,
            None => panic!(
                "atom {index} has unknown atomic number {}",
                self.numbers[index]
            ),
        }
    }

    /// Chemical symbols, one per atom.
    pub fn symbols(&self) -> Vec<&'static str> {
        (0..self.len()).map(|i| self.element(i).symbol).collect()
    }

    /// Atomic masses in amu, one per atom.
    pub fn masses(&self) -> Vec<f64> {
        (0..self.len()).map(|i| self.element(i).mass).collect()
    }

    /// Indices of atoms that may move.
    pub fn free_indices(&self) -> Vec<usize> {
        (0..self.len()).filter(|&i| !self.fixed[i]).collect()
    }

    /// The chemical formula in Hill order (C, H, then alphabetical), e.g. `CH4`.
    pub fn formula(&self) -> String {
        formula_of(self.numbers.iter().copied())
    }

    /// The energy in eV stored in the info map under `energy`, if any.
    pub fn energy(&self) -> Option<f64> {
        match self.info.get("energy") {
            Some(InfoValue::Real(e)) => Some(*e),
            Some(InfoValue::Int(e)) => Some(*e as f64),
            _ => None,
        }
    }

    /// Displacement r_j − r_i in Å, the minimum image under periodic boundaries.
    pub fn displacement(&self, i: usize, j: usize) -> Result<[f64; 3], CellError> {
        let pi = self.positions[i];
        let pj = self.positions[j];
        let d = [pj[0] - pi[0], pj[1] - pi[1], pj[2] - pi[2]];
        match (&self.cell, self.is_periodic()) {
            (Some(cell), true) => Ok(cell.minimum_image(d, self.pbc)?.0),
            _ => Ok(d),
        }
    }

    /// Distance between atoms `i` and `j` in Å (minimum image).
    pub fn distance(&self, i: usize, j: usize) -> Result<f64, CellError> {
        Ok(crate::vector::norm(self.displacement(i, j)?))
    }

    /// Mass-weighted centre of the atoms in `indices`, in Å (positions as stored, no wrapping).
    pub fn center_of_mass(&self, indices: &[usize]) -> [f64; 3] {
        crate::vector::centre_of_mass(
            indices
                .iter()
                .map(|&i| (self.positions[i], self.element(i).mass)),
        )
    }

    /// Move every atom into the cell along the periodic axes (fractional coordinates in [0, 1)).
    pub fn wrap(&mut self) -> Result<(), CellError> {
        let Some(lattice) = self.lattice()? else {
            return Ok(());
        };
        for p in &mut self.positions {
            let mut f = lattice.fractional(*p);
            for k in 0..3 {
                if self.pbc[k] {
                    f[k] -= f[k].floor();
                }
            }
            *p = lattice.cartesian(f);
        }
        Ok(())
    }

    /// The lattice of this structure's cell and periodicity, `None` when no
    /// axis is periodic or there is no cell.
    pub fn lattice(&self) -> Result<Option<Lattice>, CellError> {
        match (&self.cell, self.is_periodic()) {
            (Some(cell), true) => Ok(Some(cell.lattice(self.pbc)?)),
            _ => Ok(None),
        }
    }
}

/// The Hill-order formula of a multiset of atomic numbers, e.g. `CH3` or `H`.
pub fn formula_of(numbers: impl IntoIterator<Item = u8>) -> String {
    let mut counts: BTreeMap<&'static str, usize> = BTreeMap::new();
    let mut has_carbon = false;
    for z in numbers {
        let symbol = elements::by_number(z).map_or("X", |e| e.symbol);
        has_carbon |= z == 6;
        *counts.entry(symbol).or_default() += 1;
    }
    let mut order: Vec<&'static str> = Vec::new();
    if has_carbon {
        order.push("C");
        if counts.contains_key("H") {
            order.push("H");
        }
    }
    order.extend(
        counts
            .keys()
            .copied()
            .filter(|s| !(has_carbon && (*s == "C" || *s == "H"))),
    );
    order
        .into_iter()
        .map(|s| match counts[s] {
            1 => s.to_string(),
            n => format!("{s}{n}"),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hill_formula() {
        assert_eq!(formula_of([6, 1, 1, 1, 1]), "CH4");
        assert_eq!(formula_of([1]), "H");
        assert_eq!(formula_of([8, 1, 1]), "H2O");
        assert_eq!(formula_of([79, 79, 6, 8, 1]), "CHAu2O");
    }

    #[test]
    fn select_keeps_per_atom_data_in_the_order_asked() -> Result<(), StructureError> {
        let mut s = Structure::new(
            vec![6, 1, 8],
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]],
        )
        .with_cell(Cell::orthorhombic(5.0, 5.0, 5.0), [true, true, false]);
        s.fixed = vec![false, true, false];
        s.tags = vec![0, 1, 2];
        s.info.insert("energy".into(), InfoValue::Real(-1.0));
        s.info.insert("label".into(), InfoValue::Str("x".into()));
        s.arrays.insert(
            "forces".into(),
            PerAtom::Real {
                columns: 3,
                values: (0..9).map(f64::from).collect(),
            },
        );
        let sub = s.select(&[2, 0, 2])?;
        assert_eq!(sub.numbers, vec![8, 6, 8]);
        assert_eq!(sub.positions[0], [2.0, 0.0, 0.0]);
        assert_eq!(sub.fixed, vec![false, false, false]);
        assert_eq!(sub.tags, vec![2, 0, 2]);
        assert_eq!(sub.cell, s.cell);
        assert_eq!(sub.pbc, s.pbc);
        assert_eq!(sub.energy(), None);
        assert_eq!(sub.info.get("label"), Some(&InfoValue::Str("x".into())));
        assert_eq!(
            sub.arrays.get("forces"),
            Some(&PerAtom::Real {
                columns: 3,
                values: vec![6.0, 7.0, 8.0, 0.0, 1.0, 2.0, 6.0, 7.0, 8.0]
            })
        );
        sub.validate()?;
        assert_eq!(
            s.select(&[0, 3]),
            Err(StructureError::IndexOutOfRange { index: 3, atoms: 3 })
        );
        assert!(s.select(&[]).is_ok_and(|e| e.is_empty()));
        Ok(())
    }

    #[test]
    fn validate_catches_mismatched_arrays_and_missing_cells() {
        let mut s = Structure::new(vec![1, 1], vec![[0.0; 3], [0.74, 0.0, 0.0]]);
        assert!(s.validate().is_ok());
        s.pbc = [true, false, false];
        assert_eq!(
            s.validate(),
            Err(StructureError::PeriodicWithoutCell { axis: 0 })
        );
        s.pbc = [false; 3];
        s.tags.push(3);
        assert!(matches!(
            s.validate(),
            Err(StructureError::LengthMismatch { .. })
        ));
    }
}
