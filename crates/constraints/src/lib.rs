//! Constraints on curvilinear coordinates.
//!
//! Constrained primitives (bond stretches, bends, torsions, or single ones) are
//! unit vectors in primitive space, projected on the DIC basis and removed from
//! it by Gram-Schmidt orthogonalization ([`project_out`]), so no remaining
//! coordinate moves them to first order; the back-transformation holds them
//! at their values as extra Newton rows, and a SHAKE-style iteration
//! ([`shake()`]) restores them exactly after any finite step. Constraints on
//! subsystem translations or rotations take those coordinates out of the
//! moves; Cartesian constraints (`atoms:SEL`) exclude atoms altogether.
//!
//! [`ConstrainedSystem::build`] turns what a user writes (`--coords cdic
//! --subsystem tag:0 --constrain stretches`) into the coordinate system.
//!
//! ```
//! use atoms::Structure;
//! use curvhop_constraints::{ConstrainedSystem, Constraint, CoordinateKind};
//! use dic::DicOptions;
//!
//! // Water has 3 DICs; with both O–H stretches held, only the bend is left.
//! let water = Structure::new(
//!     vec![8, 1, 1],
//!     vec![[0.0, 0.0, 0.0], [0.9572, 0.0, 0.0], [-0.24, 0.9266, 0.0]],
//! );
//! let system = ConstrainedSystem::build(
//!     &water,
//!     CoordinateKind::Dic,
//!     &[],
//!     &[Constraint::parse("stretches")?],
//!     &DicOptions::default(),
//! )?;
//! assert_eq!(system.summary().unconstrained_dic_count, 3);
//! assert_eq!(system.summary().count, 1);
//! # Ok::<(), curvhop_constraints::ConstraintError>(())
//! ```

pub mod error;
pub mod parse;
pub mod project;
pub mod shake;
pub mod system;

pub use error::ConstraintError;
pub use parse::Constraint;
pub use project::{Projection, project_out};
pub use shake::{ShakeOptions, deviations, shake};
pub use system::{ConstrainedSystem, CoordinateKind, Summary};
