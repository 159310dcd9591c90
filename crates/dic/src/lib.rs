//! Delocalized internal coordinates (DICs) and complete DICs (CDICs).
//!
//! A DIC basis U is the set of eigenvectors of G = B Bᵀ with non-zero
//! eigenvalue (Baker 1996); B̃ = Uᵀ B maps Cartesian displacements to DIC
//! displacements and its generalized inverse B̃ᵀ(B̃ B̃ᵀ)⁻¹ maps them back. CDICs
//! add rigid translations and rotations per subsystem (Krautgasser et al.
//! 2016). Finite steps are back-transformed iteratively (Baker 1999);
//! non-convergence is an error value.
//!
//! ```
//! use atoms::Structure;
//! use curvhop_dic::{CoordinateSystem, DicOptions};
//!
//! let water = Structure::new(
//!     vec![8, 1, 1],
//!     vec![[0.0, 0.0, 0.0], [0.9572, 0.0, 0.0], [-0.24, 0.9266, 0.0]],
//! );
//! let system = CoordinateSystem::dic(&water, &DicOptions::default())?;
//! assert_eq!(system.len(), 3); // 3N − 6
//! let mut step = vec![0.0; 3];
//! step[0] = 0.05;
//! let moved = system.back_transform(&water, &step)?;
//! let d = system.values(&moved.structure)?;
//! assert!((d[0] - 0.05).abs() < 1e-10 && d[1].abs() < 1e-10);
//! # Ok::<(), curvhop_dic::DicError>(())
//! ```
//!
//! **The main design choice: which matrix to decompose.** G = B Bᵀ is
//! M × M with M ≈ 3–6 N primitives (bonds, bends, torsions); Bᵀ B is 3N × 3N
//! and has the same non-zero eigenvalues, with eigenvectors V related by
//! U = B V Λ^(−1/2). A dense symmetric eigendecomposition costs ∝ size³, so
//! Bᵀ B is 10–100 times cheaper than B Bᵀ and several times cheaper than a
//! thin SVD of B (which costs more than an eigendecomposition of the same
//! order); Bᵀ B itself is summed from B's sparse rows in O(M). The rigid-body
//! modes are projected out of Bᵀ B before the decomposition, so the count is
//! exactly 3N − 6 (3N − 5 linear) even with primitives that are not
//! rotation-invariant (lab-fixed linear bends). Eigenvalues above
//! [`DicOptions::eigenvalue_threshold`] × λ_max (default 1e-6) are kept.
//!
//! **Back-transformation.** The basis U (and so the definition of d) is fixed
//! when built; B is recomputed at every Newton iteration, and the least-norm
//! step Jᵀ(J Jᵀ)⁻¹ r is found by a Cholesky factorization of J Jᵀ. Constraints
//! (primitives held at their values, see the `constraints` crate) enter the
//! same Newton system as extra rows, so a converged step satisfies both the
//! requested coordinates and the constraints.

pub mod basis;
pub mod error;
pub mod frame;
pub mod options;
pub mod rigid;
pub mod system;

pub use basis::DicBasis;
pub use error::DicError;
pub use options::{BackTransformOptions, DEFAULT_EIGENVALUE_THRESHOLD, DicOptions};
pub use rigid::RigidBody;
pub use system::{
    BackTransform, Block, BlockKind, Coordinate, CoordinateSystem, Counts, Linearization,
    free_fragments, generalized_inverse,
};
