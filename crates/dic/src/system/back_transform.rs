//! The iterative back-transformation (Baker 1999): Newton solves with step
//! halving along the straight line in the coordinates, and the walls of the
//! coordinate map where it stops.

use atoms::Structure;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::linalg::solvers::Llt;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, Par, Side};

use crate::error::DicError;

use super::block::{Block, Tracked};
use super::{BackTransform, BlockKind, CoordinateSystem, Linearization};

/// J and the Cholesky factor of J Jᵀ: the least-norm solutions of J x = r.
#[derive(Clone, Debug)]
pub(crate) struct Factor {
    pub(super) j: Mat<f64>,
    pub(super) llt: Option<Llt<f64>>,
    pub(super) block: usize,
}

impl Factor {
    /// Factor J Jᵀ (only its lower half is formed: half the work of J · Jᵀ).
    pub(super) fn new(j: Mat<f64>, block: usize) -> Result<Self, DicError> {
        if j.nrows() == 0 {
            return Ok(Self {
                j,
                llt: None,
                block,
            });
        }
        let mut gram = Mat::<f64>::zeros(j.nrows(), j.nrows());
        triangular::matmul(
            gram.as_mut(),
            BlockStructure::TriangularLower,
            Accum::Replace,
            j.as_ref(),
            BlockStructure::Rectangular,
            j.transpose(),
            BlockStructure::Rectangular,
            1.0,
            Par::Seq,
        );
        let llt = gram
            .llt(Side::Lower)
            .map_err(|_| DicError::SingularJacobian { block })?;
        Ok(Self {
            j,
            llt: Some(llt),
            block,
        })
    }

    /// x = Jᵀ (J Jᵀ)⁻¹ r.
    pub(super) fn solve(&self, r: &[f64]) -> Result<Vec<f64>, DicError> {
        let Some(llt) = &self.llt else {
            return Ok(vec![0.0; self.j.ncols()]);
        };
        let rhs = Mat::<f64>::from_fn(r.len(), 1, |i, _| r[i]);
        let y = llt.solve(&rhs);
        let x = self.j.transpose() * &y;
        let x: Vec<f64> = (0..x.nrows()).map(|i| x[(i, 0)]).collect();
        if x.iter().any(|v| !v.is_finite()) {
            return Err(DicError::SingularJacobian { block: self.block });
        }
        Ok(x)
    }
}

/// Intermediate targets of the continuation are reached to this (Å, rad):
/// they only need to be close enough for the next Newton solve to start from.
const INTERMEDIATE_TOLERANCE: f64 = 1e-6;

/// A failed Newton solve: iterations used, the residual left, and how much
/// longer the last correction was than that residual.
struct Failure {
    used: usize,
    residual: f64,
    amplification: f64,
}

/// Where one Newton solve of the back-transformation is going: the DIC
/// values `target`, the held (constrained) primitives `held` at the values
/// `held_target`, and when it has arrived (largest residual below
/// `residual_tolerance`, last Cartesian step below `step_tolerance`, Å).
#[derive(Clone, Copy)]
struct NewtonGoal<'a> {
    target: &'a [f64],
    held: &'a [usize],
    held_target: &'a [f64],
    residual_tolerance: f64,
    step_tolerance: f64,
}

impl CoordinateSystem {
    pub(super) fn back_transform_with(
        &self,
        structure: &Structure,
        delta: &[f64],
        linearization: Option<&Linearization>,
    ) -> Result<BackTransform, DicError> {
        self.check(structure)?;
        self.check_step(delta)?;
        let mut positions = structure.positions.clone();
        let mut iterations = 0;
        let mut residual: f64 = 0.0;
        for (index, block) in self.blocks.iter().enumerate() {
            let range = self.block_range(index);
            let first = linearization.and_then(|l| l.factors[index].as_ref());
            let (i, r) =
                self.back_transform_block(index, block, &mut positions, &delta[range], first)?;
            iterations = iterations.max(i);
            residual = residual.max(r);
        }
        let mut out = structure.clone();
        out.positions = positions;
        Ok(BackTransform {
            structure: out,
            iterations,
            residual,
        })
    }

    fn back_transform_block(
        &self,
        index: usize,
        block: &Block,
        positions: &mut [[f64; 3]],
        delta: &[f64],
        first: Option<&Factor>,
    ) -> Result<(usize, f64), DicError> {
        if block.kind == BlockKind::Cartesian {
            // Cartesian coordinates are linear: one exact step.
            for (l, &a) in block.atoms.iter().enumerate() {
                for c in 0..3 {
                    positions[a][c] += delta[3 * l + c];
                }
            }
            return Ok((0, 0.0));
        }
        let options = &self.back_transform;
        let start = block.evaluate(positions, None)?;
        let held: Vec<usize> = block.dic.as_ref().map_or(Vec::new(), |d| d.held().to_vec());
        let held_target: Vec<f64> = held.iter().map(|&h| start.dq[h]).collect();
        // Continuation along the straight line d(t) = d₀ + t Δd: the whole
        // step first; when Newton fails (a strongly curved stretch of the
        // path, or the first linear step running into a degenerate
        // primitive), the remaining part is halved and the intermediate
        // targets are reached one after the other, each from the last.
        let mut x = positions.to_vec();
        let mut tracked = start.clone();
        let mut done = 0.0_f64;
        let mut portion = 1.0_f64;
        let mut iterations = 0;
        loop {
            let t = (done + portion).min(1.0);
            let last = t >= 1.0;
            let target: Vec<f64> = start
                .values
                .iter()
                .zip(delta)
                .map(|(v, d)| v + t * d)
                .collect();
            let tolerance = if last {
                (options.residual_tolerance, options.step_tolerance)
            } else {
                (INTERMEDIATE_TOLERANCE, f64::INFINITY)
            };
            let mut trial_x = x.clone();
            // The factorization at the start serves while x is the start.
            let start_factor = if done == 0.0 { first } else { None };
            let goal = NewtonGoal {
                target: &target,
                held: &held,
                held_target: &held_target,
                residual_tolerance: tolerance.0,
                step_tolerance: tolerance.1,
            };
            let outcome = self.newton(index, block, &mut trial_x, &tracked, &goal, start_factor);
            match outcome {
                Ok((used, residual, reached)) => {
                    iterations += used;
                    x = trial_x;
                    tracked = reached;
                    done = t;
                    if last {
                        positions.copy_from_slice(&x);
                        return Ok((iterations, residual));
                    }
                    portion = (2.0 * portion).min(1.0 - done);
                }
                Err(Failure {
                    used,
                    residual,
                    amplification,
                }) => {
                    iterations += used;
                    portion *= 0.5;
                    // Stalled: not even 1/1024 of the rest can be followed
                    // from the last point reached. That point is exact, so
                    // the step is unreachable along its path from there.
                    if portion < options.min_portion && done > 0.0 {
                        return Err(DicError::Unreachable {
                            reached: done,
                            reason: block.wall(&x, amplification),
                        });
                    }
                    if portion < options.min_portion || iterations >= options.max_iterations * 8 {
                        return Err(DicError::NoConvergence {
                            iterations,
                            residual,
                        });
                    }
                }
            }
        }
    }

    /// Newton iterations from `positions` towards `target` (and the held
    /// primitives at `held_target`), with step halving.
    fn newton(
        &self,
        index: usize,
        block: &Block,
        positions: &mut [[f64; 3]],
        from: &Tracked,
        goal: &NewtonGoal<'_>,
        first: Option<&Factor>,
    ) -> Result<(usize, f64, Tracked), Failure> {
        let NewtonGoal {
            target,
            held,
            held_target,
            residual_tolerance,
            step_tolerance,
        } = *goal;
        let options = &self.back_transform;
        let residual_of = |t: &Tracked| -> Vec<f64> {
            let mut r: Vec<f64> = target.iter().zip(&t.values).map(|(a, b)| a - b).collect();
            r.extend(held.iter().zip(held_target).map(|(&h, x)| x - t.dq[h]));
            r
        };
        let max_abs = |r: &[f64]| r.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        let norm = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>().sqrt();
        let mut current = from.clone();
        let mut r = residual_of(&current);
        let mut last_step = f64::INFINITY;
        for iteration in 0..options.max_iterations {
            if max_abs(&r) < residual_tolerance && last_step < step_tolerance {
                return Ok((iteration, max_abs(&r), current));
            }
            let fail = |residual, amplification| Failure {
                used: iteration + 1,
                residual,
                amplification,
            };
            let dx = match (iteration, first) {
                (0, Some(factor)) => factor.solve(&r),
                _ => block
                    .jacobian(positions)
                    .and_then(|j| Factor::new(j, index))
                    .and_then(|factor| factor.solve(&r)),
            }
            .map_err(|_| fail(max_abs(&r), f64::INFINITY))?;
            let mut alpha = 1.0;
            let mut halvings = 0;
            loop {
                let mut trial = positions.to_vec();
                for (l, &a) in block.atoms.iter().enumerate() {
                    for c in 0..3 {
                        trial[a][c] += alpha * dx[3 * l + c];
                    }
                }
                // A primitive that becomes undefined on the way counts as a
                // step too long, as does a residual that grows.
                if let Ok(t) = block.evaluate(&trial, Some(&current)) {
                    let rt = residual_of(&t);
                    if norm(&rt) < norm(&r) || max_abs(&rt) < residual_tolerance {
                        positions.copy_from_slice(&trial);
                        current = t;
                        r = rt;
                        break;
                    }
                }
                halvings += 1;
                if halvings > options.max_halvings {
                    return Err(fail(max_abs(&r), norm(&dx) / norm(&r).max(1e-300)));
                }
                alpha *= 0.5;
            }
            last_step = alpha * dx.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        }
        if max_abs(&r) < residual_tolerance && last_step < step_tolerance {
            return Ok((options.max_iterations, max_abs(&r), current));
        }
        Err(Failure {
            used: options.max_iterations,
            residual: max_abs(&r),
            amplification: 0.0,
        })
    }
}
