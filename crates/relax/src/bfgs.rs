//! ASE's `BFGS` (ase/optimize/bfgs.py with ase/_4/optimize/bfgs.py), step for step.
//!
//! The Hessian starts as α·I (α = 70 eV/Å²) and takes the BFGS update
//! H ← H + y yᵀ/(yᵀs) − (Hs)(Hs)ᵀ/(sᵀHs); the step is −Σ vᵢ (vᵢ·g)/|ωᵢ| over
//! its eigenpairs, and the whole step is scaled down when one atom would move
//! max_step or more. ASE keeps the fixed atoms' rows in its Hessian; their
//! gradient and displacement are zero, so the Hessian stays block-diagonal and
//! working on the free coordinates alone gives the same steps.

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{ComputeEigenvectors, self_adjoint_evd, self_adjoint_evd_scratch};
use faer::{Mat, Par};

use super::{Objective, Point, RelaxError, RelaxOptions, largest_atom_norm};

/// ASE skips the update when no coordinate moved more than this (Å): a repeated configuration.
const SAME_CONFIGURATION: f64 = 1e-7;

pub(super) struct Bfgs {
    max_step: f64,
    hessian: Mat<f64>,
    eigenvectors: Mat<f64>,
    eigenvalues: Diag<f64>,
    scratch: MemBuffer,
    /// Previous point's coordinates and gradient; `None` before the first step.
    previous: Option<(Vec<f64>, Vec<f64>)>,
    hessian_times_s: Vec<f64>,
    projection: Vec<f64>,
    trial: Point,
}

impl Bfgs {
    pub(super) fn new(options: &RelaxOptions, n: usize) -> Self {
        let scratch = MemBuffer::new(self_adjoint_evd_scratch::<f64>(
            n,
            ComputeEigenvectors::Yes,
            Par::Seq,
            Default::default(),
        ));
        Self {
            max_step: options.max_step,
            hessian: Mat::from_fn(n, n, |i, j| if i == j { options.alpha } else { 0.0 }),
            eigenvectors: Mat::zeros(n, n),
            eigenvalues: Diag::zeros(n),
            scratch,
            previous: None,
            hessian_times_s: vec![0.0; n],
            projection: vec![0.0; n],
            trial: Point::zeros(n),
        }
    }

    pub(super) fn step(
        &mut self,
        objective: &mut Objective<'_>,
        point: &mut Point,
    ) -> Result<(), RelaxError> {
        let n = point.x.len();
        match &mut self.previous {
            None => self.previous = Some((point.x.clone(), point.gradient.clone())),
            Some((x0, g0)) => {
                update(&mut self.hessian, &mut self.hessian_times_s, point, x0, g0);
                x0.copy_from_slice(&point.x);
                g0.copy_from_slice(&point.gradient);
            }
        }

        self_adjoint_evd(
            self.hessian.as_ref(),
            self.eigenvalues.as_mut(),
            Some(self.eigenvectors.as_mut()),
            Par::Seq,
            MemStack::new(&mut self.scratch),
            Default::default(),
        )
        .map_err(|_| RelaxError::SingularHessian {
            step: objective.step,
        })?;

        // dx = −V (Vᵀ g / |ω|); ASE takes |ω| so that a negative curvature still steps downhill.
        for j in 0..n {
            let column = self.eigenvectors.col(j);
            let mut vg = 0.0;
            for i in 0..n {
                vg += column[i] * point.gradient[i];
            }
            let omega = self.eigenvalues[j].abs();
            self.projection[j] = vg / omega;
        }
        let dx = &mut self.trial.x;
        dx.fill(0.0);
        for j in 0..n {
            let column = self.eigenvectors.col(j);
            let p = self.projection[j];
            for i in 0..n {
                dx[i] -= column[i] * p;
            }
        }
        if dx.iter().any(|d| !d.is_finite()) {
            return Err(RelaxError::SingularHessian {
                step: objective.step,
            });
        }
        let longest = largest_atom_norm(dx);
        if longest >= self.max_step {
            let scale = self.max_step / longest;
            dx.iter_mut().for_each(|d| *d *= scale);
        }
        for (d, x) in dx.iter_mut().zip(&point.x) {
            *d += x;
        }

        self.trial.energy = objective.evaluate(&self.trial.x, &mut self.trial.gradient)?;
        std::mem::swap(point, &mut self.trial);
        Ok(())
    }
}

/// The BFGS update of `hessian` from the previous point (x0, g0) to `point`, as ASE does it.
fn update(hessian: &mut Mat<f64>, hs: &mut [f64], point: &Point, x0: &[f64], g0: &[f64]) {
    let n = point.x.len();
    let moved = point
        .x
        .iter()
        .zip(x0)
        .map(|(x, x0)| (x - x0).abs())
        .fold(0.0, f64::max);
    if moved < SAME_CONFIGURATION {
        return;
    }
    // s and y are formed on the fly from the two points.
    let s = |i: usize| point.x[i] - x0[i];
    let y = |i: usize| point.gradient[i] - g0[i];
    let mut a = 0.0;
    for i in 0..n {
        a += s(i) * y(i);
    }
    for i in 0..n {
        // H is symmetric: row i is column i, which is contiguous.
        let column = hessian.col(i);
        let mut sum = 0.0;
        for j in 0..n {
            sum += column[j] * s(j);
        }
        hs[i] = sum;
    }
    let mut b = 0.0;
    for i in 0..n {
        b += s(i) * hs[i];
    }
    // ASE divides unconditionally; a zero denominator would fill the Hessian
    // with infinities, so that update is skipped instead.
    if a == 0.0 || b == 0.0 || !a.is_finite() || !b.is_finite() {
        return;
    }
    for j in 0..n {
        let yj = y(j) / a;
        let hsj = hs[j] / b;
        let column = hessian.col_mut(j);
        for (i, h) in column.iter_mut().enumerate() {
            *h += y(i) * yj - hs[i] * hsj;
        }
    }
}
