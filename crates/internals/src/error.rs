//! The error type of this crate.

use std::fmt;

use atoms::{CellError, NeighbourError, StructureError};

use crate::primitives::Kind;

/// Why a primitive has no value or no derivative at a geometry.
#[derive(Debug, Clone, PartialEq)]
pub enum Degeneracy {
    /// Two atoms (or periodic images) of the primitive sit on top of each other.
    CoincidentAtoms {
        /// First atom.
        first: usize,
        /// Second atom.
        second: usize,
        /// Their distance in Å.
        distance: f64,
    },
    /// Three atoms that must span an angle are collinear (angle 0 or π): a
    /// bend has no derivative there, a torsion or out-of-plane angle no value.
    Collinear {
        /// The three atoms, centre in the middle.
        atoms: [usize; 3],
        /// The angle in rad.
        angle: f64,
    },
    /// An out-of-plane angle of ±π/2, where its derivative is undefined.
    Perpendicular {
        /// The out-of-plane angle in rad.
        angle: f64,
    },
    /// The reference direction of a linear bend has become parallel to the
    /// linear axis, so the bending planes are undefined.
    ReferenceOnAxis,
    /// An arm of a linear bend is perpendicular to both the axis and the
    /// bending plane, so its angle in that plane is undefined.
    ArmOutOfPlane,
}

impl fmt::Display for Degeneracy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Degeneracy::CoincidentAtoms {
                first,
                second,
                distance,
            } => write!(
                f,
                "atoms {first} and {second} are only {distance:.2e} Å apart"
            ),
            Degeneracy::Collinear { atoms, angle } => write!(
                f,
                "atoms {}-{}-{} are collinear (angle {:.6}°)",
                atoms[0],
                atoms[1],
                atoms[2],
                angle.to_degrees()
            ),
            Degeneracy::Perpendicular { angle } => write!(
                f,
                "the out-of-plane angle is {:.6}°, where its derivative is undefined",
                angle.to_degrees()
            ),
            Degeneracy::ReferenceOnAxis => {
                write!(f, "the reference direction lies on the linear axis")
            }
            Degeneracy::ArmOutOfPlane => write!(
                f,
                "an arm is perpendicular to the bending plane of the linear bend"
            ),
        }
    }
}

/// Everything that can go wrong when building or evaluating internal coordinates.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InternalsError {
    /// The structure itself is inconsistent (array lengths, unknown element, cell).
    #[error("invalid structure: {0}")]
    Structure(StructureError),
    /// The cell cannot be used for periodic images.
    #[error("invalid cell: {0}")]
    Cell(CellError),
    /// The neighbour list cannot be built (more periodic images within the
    /// bond cutoff than fit in memory).
    #[error("neighbour list: {0}")]
    Neighbours(NeighbourError),
    /// A structure with a different number of atoms than the coordinates were built for.
    #[error("the coordinates were built for {expected} atoms but the structure has {found}")]
    AtomCount {
        /// Atoms at build time.
        expected: usize,
        /// Atoms now.
        found: usize,
    },
    /// An atom index beyond the structure.
    #[error("atom index {index} is out of range for a structure of {n_atoms} atoms")]
    AtomIndex {
        /// The index given.
        index: usize,
        /// Number of atoms in the structure.
        n_atoms: usize,
    },
    /// A vector of values with the wrong length.
    #[error("{what} has {found} entries, expected {expected}")]
    Length {
        /// Which argument.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Length found.
        found: usize,
    },
    /// An option outside its allowed range.
    #[error("option `{name}` = {value} is invalid: expected {expected}")]
    InvalidOption {
        /// The option's name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What is allowed.
        expected: &'static str,
    },
    /// Atoms closer than any chemical bond (below 1e-4 Å) found while bonding.
    #[error("atoms {first} and {second} coincide ({distance:.2e} Å apart)")]
    CoincidentAtoms {
        /// First atom.
        first: usize,
        /// Second atom.
        second: usize,
        /// Their distance in Å.
        distance: f64,
    },
    /// Fragments that could not be joined (only for non-finite positions).
    #[error("could not join {fragments} fragments through auxiliary bonds")]
    JoinFailed {
        /// Fragments left.
        fragments: usize,
    },
    /// A primitive whose value or derivative is undefined at this geometry.
    #[error("{kind} over atoms {atoms:?} is undefined: {reason}")]
    Degenerate {
        /// The primitive's kind.
        kind: Kind,
        /// Its atoms (global indices).
        atoms: Vec<usize>,
        /// What is degenerate.
        reason: Degeneracy,
    },
}

// Wrapped errors are part of the message, not a `source()`, so a chain
// printed with `{:#}` says each thing once (one policy in every crate).
impl From<StructureError> for InternalsError {
    fn from(error: StructureError) -> Self {
        InternalsError::Structure(error)
    }
}

impl From<CellError> for InternalsError {
    fn from(error: CellError) -> Self {
        InternalsError::Cell(error)
    }
}

impl From<NeighbourError> for InternalsError {
    /// Cell and structure problems keep their own variants.
    fn from(error: NeighbourError) -> Self {
        match error {
            NeighbourError::Cell(error) => InternalsError::Cell(error),
            NeighbourError::PeriodicWithoutCell { axis } => {
                InternalsError::Structure(StructureError::PeriodicWithoutCell { axis })
            }
            NeighbourError::NonFinite { index } => {
                InternalsError::Structure(StructureError::NonFinite { index })
            }
            other => InternalsError::Neighbours(other),
        }
    }
}
