//! Local minima and their identity: structure comparison under atom
//! permutations, rigid motion and surface symmetry, the store of distinct
//! minima, dissociation classification and adsorption sites.
//!
//! ```
//! use atoms::Structure;
//! use curvhop_minima::store::{Comparer, DuplicateOptions};
//!
//! let water = Structure::new(
//!     vec![8, 1, 1],
//!     vec![[0.0, 0.0, 0.0], [0.9572, 0.0, 0.0], [-0.24, 0.9266, 0.0]],
//! );
//! let comparer = Comparer::new(&water, &[0, 1, 2], DuplicateOptions::default())?;
//! // The same molecule, turned 90° about z, moved, its hydrogens swapped, is
//! // the same minimum…
//! let turned = Structure::new(
//!     vec![8, 1, 1],
//!     vec![[5.0, 1.0, 0.0], [4.0734, 0.76, 0.0], [5.0, 1.9572, 0.0]],
//! );
//! assert!(comparer.same(&water, -14.0, &turned, -14.0)?);
//! // …and a wider H–O–H angle is not.
//! let wide = Structure::new(
//!     vec![8, 1, 1],
//!     vec![[0.0, 0.0, 0.0], [0.9572, 0.0, 0.0], [-0.9572, 0.0, 0.0]],
//! );
//! assert!(!comparer.same(&water, -14.0, &wide, -14.0)?);
//! # Ok::<(), curvhop_minima::store::StoreError>(())
//! ```

pub mod classify;
pub mod geometry;
pub mod sites;
pub mod store;
