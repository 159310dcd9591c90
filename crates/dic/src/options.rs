//! Settings of the DIC construction and of the back-transformation.

use crate::error::DicError;

/// Default relative eigenvalue threshold: eigenvectors of G with
/// λ > 1e-12 · λ_max are kept (see [`DicOptions::eigenvalue_threshold`]).
pub const DEFAULT_EIGENVALUE_THRESHOLD: f64 = 1e-12;

/// How the iterative back-transformation decides it is done, and when it gives up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BackTransformOptions {
    /// Converged when every residual of the curvilinear coordinates (and of
    /// the held primitives) is below this in magnitude (Å or rad; default 1e-10).
    pub residual_tolerance: f64,
    /// … and the last Cartesian correction moved no component by more than
    /// this (Å; default 1e-8).
    pub step_tolerance: f64,
    /// Newton iterations allowed (default 50).
    pub max_iterations: usize,
    /// Times a Newton step may be halved when it would increase the residual
    /// norm before the back-transformation gives up (default 12).
    pub max_halvings: usize,
    /// The continuation along d₀ + t Δd stops when the part of the step it
    /// tries falls below this fraction (default 1/1024): the step is then
    /// unreachable from the last point reached. A coarser value finds a wall
    /// sooner (fewer Newton solves close to it) and reports the reached
    /// fraction less precisely.
    pub min_portion: f64,
}

impl Default for BackTransformOptions {
    fn default() -> Self {
        Self {
            residual_tolerance: 1e-10,
            step_tolerance: 1e-8,
            max_iterations: 50,
            max_halvings: 12,
            min_portion: 1.0 / 1024.0,
        }
    }
}

/// Options for building delocalized internal coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct DicOptions {
    /// How bonds and primitives are found (the paper's recipe by default).
    /// `atoms` is set per block and `join_fragments` is always on, so that a
    /// disconnected set of atoms still gets a complete set of DICs.
    pub internals: internals::Options,
    /// Relative eigenvalue threshold: an eigenvector of G is a DIC when its
    /// eigenvalue exceeds this times the largest eigenvalue (default 1e-12).
    ///
    /// The rigid-body modes are projected out of G exactly, so the redundant
    /// null space sits at round-off level (measured: ≤ 5e-17 λ_max). Genuine
    /// internal motions can be far softer than a "1e-6" rule assumes: the
    /// softest DIC of retinoic acid is 6e-5 λ_max, of a 152-atom alkane
    /// 6e-7 λ_max and of a 500-atom alkane 5e-9 λ_max (chain bending, ∝ N⁻⁴),
    /// so a 1e-6 threshold would silently drop coordinates of large
    /// molecules. 1e-12 keeps three decades of margin on both sides up to
    /// about a thousand atoms.
    pub eigenvalue_threshold: f64,
    /// Convergence test and limits of the back-transformation.
    pub back_transform: BackTransformOptions,
}

impl Default for DicOptions {
    fn default() -> Self {
        Self {
            internals: internals::Options::default(),
            eigenvalue_threshold: DEFAULT_EIGENVALUE_THRESHOLD,
            back_transform: BackTransformOptions::default(),
        }
    }
}

impl DicOptions {
    /// Check that every number is in its range.
    pub fn validate(&self) -> Result<(), DicError> {
        let t = self.eigenvalue_threshold;
        if !(t.is_finite() && t > 0.0 && t < 1.0) {
            return Err(DicError::InvalidOption {
                name: "eigenvalue_threshold",
                value: t,
                expected: "a relative threshold in (0, 1)",
            });
        }
        let b = &self.back_transform;
        for (name, value) in [
            ("residual_tolerance", b.residual_tolerance),
            ("step_tolerance", b.step_tolerance),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(DicError::InvalidOption {
                    name,
                    value,
                    expected: "a positive tolerance",
                });
            }
        }
        if b.max_iterations == 0 {
            return Err(DicError::InvalidOption {
                name: "max_iterations",
                value: 0.0,
                expected: "at least one iteration",
            });
        }
        if !(b.min_portion > 0.0 && b.min_portion <= 0.5) {
            return Err(DicError::InvalidOption {
                name: "min_portion",
                value: b.min_portion,
                expected: "a fraction of the step in (0, 0.5]",
            });
        }
        self.internals.validate()?;
        Ok(())
    }
}
