//! The error type of this crate.

use atoms::{CellError, StructureError};
use internals::InternalsError;

// The wrapped errors are part of the message (`{0}`), not a `source()`:
// callers that print `{error}` see the reason, and anyhow's `{error:#}`
// chains do not print it twice.
impl From<StructureError> for DicError {
    fn from(error: StructureError) -> Self {
        DicError::Structure(error)
    }
}

impl From<CellError> for DicError {
    fn from(error: CellError) -> Self {
        DicError::Cell(error)
    }
}

impl From<InternalsError> for DicError {
    fn from(error: InternalsError) -> Self {
        DicError::Internals(error)
    }
}

/// Everything that can go wrong when building curvilinear coordinates or
/// back-transforming a step in them.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DicError {
    /// The structure itself is inconsistent (array lengths, elements, cell).
    #[error("invalid structure: {0}")]
    Structure(StructureError),
    /// The cell cannot be used to make subsystems whole.
    #[error("invalid cell: {0}")]
    Cell(CellError),
    /// Building or evaluating the primitive internal coordinates failed
    /// (e.g. a torsion became undefined because three atoms turned collinear).
    #[error("primitive internal coordinates: {0}")]
    Internals(InternalsError),
    /// A dense decomposition (eigen, Cholesky) failed to converge in faer.
    #[error("the {what} of a {size} × {size} matrix failed")]
    Decomposition {
        /// Which decomposition.
        what: &'static str,
        /// The matrix size.
        size: usize,
    },
    /// The iterative back-transformation reached its iteration cap (or could
    /// not reduce the residual by step halving) before converging.
    #[error(
        "the back-transformation did not converge: after {iterations} iterations the largest \
         coordinate residual is {residual:.3e} (Å or rad)"
    )]
    NoConvergence {
        /// Iterations made.
        iterations: usize,
        /// Largest absolute residual of the curvilinear coordinates (and held primitives) left.
        residual: f64,
    },
    /// The requested coordinates belong to no geometry: following
    /// d₀ + t Δd, the back-transformation reached the fraction `reached` of
    /// the step, where a primitive hit the edge of its range.
    #[error(
        "the curvilinear step cannot be realized: only {:.1}% of it is reachable, then {reason}; \
         a smaller step width avoids this",
        (1000.0 * reached).floor() / 10.0
    )]
    Unreachable {
        /// Fraction t of the step that was reached exactly.
        reached: f64,
        /// Which primitive is at the edge of its range, and where.
        reason: String,
    },
    /// The Jacobian B̃ of the coordinates lost full row rank at a geometry, so
    /// no Cartesian step realizes the requested coordinate change.
    #[error("the coordinate Jacobian of block {block} is singular at this geometry")]
    SingularJacobian {
        /// Index of the coordinate block.
        block: usize,
    },
    /// A subsystem's orientation is undefined at this geometry (its atoms
    /// became collinear), so its rotations have no value or derivative.
    #[error(
        "the orientation of a subsystem is undefined at this geometry (its atoms are collinear)"
    )]
    UndefinedOrientation,
    /// A subsystem's internal coordinates plus its rigid motions do not span
    /// its 3 Nₐ Cartesian degrees of freedom.
    #[error(
        "subsystem {subsystem} ({atoms} atoms) is incomplete: {translations} translations + \
         {rotations} rotations + {internal} internal coordinates ≠ {expected}"
    )]
    SubsystemIncomplete {
        /// Subsystem index (in the order given).
        subsystem: usize,
        /// Free atoms in it.
        atoms: usize,
        /// Its translations.
        translations: usize,
        /// Its rotations.
        rotations: usize,
        /// Internal coordinates found above the eigenvalue threshold.
        internal: usize,
        /// 3 × atoms.
        expected: usize,
    },
    /// An atom belongs to two subsystems.
    #[error("atom {atom} is in subsystems {first} and {second}: subsystems must not overlap")]
    OverlappingSubsystems {
        /// The atom.
        atom: usize,
        /// The first subsystem containing it.
        first: usize,
        /// The second one.
        second: usize,
    },
    /// A subsystem with no free atom.
    #[error("subsystem {subsystem} contains no free atom")]
    EmptySubsystem {
        /// Subsystem index.
        subsystem: usize,
    },
    /// An atom index beyond the structure.
    #[error("atom index {index} is out of range for a structure of {n_atoms} atoms")]
    AtomIndex {
        /// The index given.
        index: usize,
        /// Atoms in the structure.
        n_atoms: usize,
    },
    /// A block has more atoms than its dense eigenproblem can be solved
    /// for in bounded time and memory ([`crate::basis::MAX_BLOCK_ATOMS`]).
    #[error(
        "{atoms} atoms in one block of curvilinear coordinates: at most {limit} are supported \
         (a dense 3n × 3n eigenproblem); fix atoms or split the free atoms into subsystems"
    )]
    TooLarge {
        /// Free atoms in the block.
        atoms: usize,
        /// The limit.
        limit: usize,
    },
    /// A vector of the wrong length (coordinates, displacements, atoms).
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
    /// Basis vectors that are not orthonormal columns in primitive space.
    #[error("basis vectors must be orthonormal columns of length {rows}: {reason}")]
    InvalidBasis {
        /// Primitives (rows) expected.
        rows: usize,
        /// What is wrong.
        reason: String,
    },
}
