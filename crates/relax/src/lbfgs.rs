//! Limited-memory BFGS (Nocedal, Math. Comp. 35, 773 (1980)) shaped for atoms,
//! as in GMIN and pele: no line search, a per-atom maximum step, and
//! backtracking when a step raises the energy.
//!
//! The direction is −H g from the two-loop recursion over the last `memory`
//! pairs (s, y), with H₀ = γ I, γ = sᵀy / yᵀy of the newest pair (1/α before
//! the first). The step is scaled so that no atom moves more than max_step.
//! A step that raises the energy by more than max_energy_rise is shortened
//! tenfold up to [`BACKTRACKS`] times; if that fails the memory is dropped and
//! steepest descent is tried the same way; if that fails too, the forces are
//! inconsistent with the energy and the relaxation stops with an error.
//! A pair with non-positive curvature sᵀy (uphill curvature, which would make
//! H indefinite) also drops the memory, as does a direction that is not downhill.

use super::{Objective, Point, RelaxError, RelaxOptions, dot, largest_atom_norm};

/// How often a rejected step is shortened tenfold before the memory is dropped.
const BACKTRACKS: usize = 5;

pub(super) struct Lbfgs {
    memory: usize,
    max_step: f64,
    max_energy_rise: f64,
    initial_inverse_curvature: f64,
    /// Ring buffers of the last `memory` displacement and gradient-change pairs.
    s: Vec<Vec<f64>>,
    y: Vec<Vec<f64>>,
    rho: Vec<f64>,
    /// Index of the oldest pair and number of stored pairs.
    oldest: usize,
    stored: usize,
    coefficients: Vec<f64>,
    direction: Vec<f64>,
    trial: Point,
}

impl Lbfgs {
    pub(super) fn new(options: &RelaxOptions, n: usize) -> Self {
        let memory = options.memory;
        Self {
            memory,
            max_step: options.max_step,
            max_energy_rise: options.max_energy_rise,
            initial_inverse_curvature: 1.0 / options.alpha,
            s: vec![vec![0.0; n]; memory],
            y: vec![vec![0.0; n]; memory],
            rho: vec![0.0; memory],
            oldest: 0,
            stored: 0,
            coefficients: vec![0.0; memory],
            direction: vec![0.0; n],
            trial: Point {
                x: vec![0.0; n],
                gradient: vec![0.0; n],
                energy: 0.0,
            },
        }
    }

    fn forget(&mut self) {
        self.oldest = 0;
        self.stored = 0;
    }

    /// Slot of the k-th stored pair, oldest first.
    fn slot(&self, k: usize) -> usize {
        (self.oldest + k) % self.memory
    }

    /// `direction` ← −H g by the two-loop recursion.
    fn compute_direction(&mut self, gradient: &[f64]) {
        let q = &mut self.direction;
        q.copy_from_slice(gradient);
        for k in (0..self.stored).rev() {
            let slot = (self.oldest + k) % self.memory;
            let a = self.rho[slot] * dot(&self.s[slot], q);
            self.coefficients[slot] = a;
            for (qi, yi) in q.iter_mut().zip(&self.y[slot]) {
                *qi -= a * yi;
            }
        }
        let gamma = if self.stored > 0 {
            let newest = (self.oldest + self.stored - 1) % self.memory;
            let y = &self.y[newest];
            // sᵀy / yᵀy = 1 / (ρ yᵀy).
            1.0 / (self.rho[newest] * dot(y, y))
        } else {
            self.initial_inverse_curvature
        };
        q.iter_mut().for_each(|qi| *qi *= gamma);
        for k in 0..self.stored {
            let slot = (self.oldest + k) % self.memory;
            let b = self.rho[slot] * dot(&self.y[slot], q);
            let a = self.coefficients[slot];
            for (qi, si) in q.iter_mut().zip(&self.s[slot]) {
                *qi += (a - b) * si;
            }
        }
        q.iter_mut().for_each(|qi| *qi = -*qi);
    }

    /// Store the pair from `point` to the accepted trial, or forget all on uphill curvature.
    fn remember(&mut self, point: &Point) {
        let slot = if self.stored < self.memory {
            self.slot(self.stored)
        } else {
            let slot = self.oldest;
            self.oldest = (self.oldest + 1) % self.memory;
            self.stored -= 1;
            slot
        };
        let s = &mut self.s[slot];
        let y = &mut self.y[slot];
        for i in 0..s.len() {
            s[i] = self.trial.x[i] - point.x[i];
            y[i] = self.trial.gradient[i] - point.gradient[i];
        }
        let curvature = dot(s, y);
        let scale = dot(s, s).sqrt() * dot(y, y).sqrt();
        if curvature > 1e-12 * scale && curvature.is_finite() {
            self.rho[slot] = 1.0 / curvature;
            self.stored += 1;
        } else {
            self.forget();
        }
    }

    pub(super) fn step(
        &mut self,
        objective: &mut Objective<'_>,
        point: &mut Point,
    ) -> Result<(), RelaxError> {
        loop {
            let steepest = self.stored == 0;
            self.compute_direction(&point.gradient);
            if !steepest && dot(&self.direction, &point.gradient) >= 0.0 {
                // Not a descent direction: the curvature model is broken.
                self.forget();
                continue;
            }
            let longest = largest_atom_norm(&self.direction);
            let mut scale = if longest >= self.max_step {
                self.max_step / longest
            } else {
                1.0
            };
            for _ in 0..=BACKTRACKS {
                for ((t, x), d) in self.trial.x.iter_mut().zip(&point.x).zip(&self.direction) {
                    *t = x + scale * d;
                }
                self.trial.energy = objective.evaluate(&self.trial.x, &mut self.trial.gradient)?;
                if self.trial.energy - point.energy <= self.max_energy_rise {
                    self.remember(point);
                    std::mem::swap(point, &mut self.trial);
                    return Ok(());
                }
                scale *= 0.1;
            }
            if steepest {
                return Err(RelaxError::NoDescent {
                    step: objective.step,
                    fmax: largest_atom_norm(&point.gradient),
                });
            }
            self.forget();
        }
    }
}
