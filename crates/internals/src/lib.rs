//! Primitive internal coordinates of a structure and their Wilson B matrix.
//!
//! From a [`atoms::Structure`] this crate finds the bonds (covalent radii plus
//! a tolerance, minimum image under periodic boundaries), the fragments, and the
//! redundant primitive set — bond stretches, bends, linear bends, torsions and
//! out-of-plane angles — with their values (Å, rad) and analytic first
//! derivatives, the rows of B = dq/dx (Å⁻¹ or rad/Å).
//!
//! ```
//! use atoms::Structure;
//! use curvhop_internals::{Options, PrimitiveSet};
//!
//! let water = Structure::new(
//!     vec![8, 1, 1],
//!     vec![[0.0, 0.0, 0.0], [0.9572, 0.0, 0.0], [-0.24, 0.9266, 0.0]],
//! );
//! let set = PrimitiveSet::build(&water, &Options::default())?;
//! assert_eq!(set.len(), 3); // two stretches and one bend
//! let b = set.b_matrix(&water)?; // 3 × 9
//! assert_eq!((b.nrows(), b.ncols()), (3, 9));
//! # Ok::<(), curvhop_internals::InternalsError>(())
//! ```
//!
//! The main design choice: every primitive refers to atom *sites* — an atom
//! and a lattice shift — fixed when the set is built, so that the same
//! coordinates can be evaluated along a whole trajectory, smoothly also
//! under periodic boundaries, and so that geometric degeneracies are typed
//! errors ([`InternalsError::Degenerate`]) rather than NaN.
//!
//! **Architecture invariant:** `internals` knows nothing of potentials or search.

pub mod connectivity;
pub mod error;
pub mod geometry;
pub mod options;
pub mod primitives;
pub mod set;
pub mod sparse;

pub use connectivity::{Bond, Connectivity};
pub use error::{Degeneracy, InternalsError};
pub use geometry::{Geometry, Shift, Site};
pub use options::{Kinds, Options};
pub use primitives::{
    Bend, Gradient, Kind, LinearBend, LinearReference, OutOfPlane, Primitive, Stretch, Torsion,
    UnknownKind, wrap_angle,
};
pub use set::PrimitiveSet;
pub use sparse::SparseB;
