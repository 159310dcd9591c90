//! Limited-memory BFGS (Nocedal, Math. Comp. 35, 773 (1980)) shaped for atoms,
//! as in GMIN and pele: no line search, a per-atom maximum step, and
//! backtracking when a step raises the energy.
//!
//! The direction is −H g from the two-loop recursion over the last `memory`
//! pairs (s, y), with H₀ = γ I, γ = sᵀy / yᵀy of the newest pair (1/α before
//! the first). The step is scaled so that no atom moves more than max_step.
//! A step that raises the energy by more than max_energy_rise is shortened
//! tenfold up to [`BACKTRACKS`] times; if that fails the memory is dropped and
//! steepest descent is tried the same way; if that fails too, the relaxation
//! stops with an error: shorter probe steps tell a singularity of the model
//! (the forces match the energy, which falls into a pole faster than the
//! shortest step can follow) from forces that do not match the energy.
//! A pair with non-positive curvature sᵀy (uphill curvature, which would make
//! H indefinite) also drops the memory, as does a direction that is not downhill.

use super::{Objective, Point, RelaxError, RelaxOptions, dot, dot_lanes, largest_atom_norm};

/// How often a rejected step is shortened tenfold before the memory is dropped.
const BACKTRACKS: usize = 5;

/// How many tenfold shorter steps [`Lbfgs::no_descent`] tries at most.
const PROBES: usize = 10;

/// Largest relative difference between an energy change and the forces'
/// first-order prediction that counts as agreement.
const CONSISTENT: f64 = 0.1;

pub(super) struct Lbfgs {
    memory: usize,
    max_step: f64,
    max_energy_rise: f64,
    initial_inverse_curvature: f64,
    /// Ring buffers of the last `memory` displacement and gradient-change pairs.
    s: Vec<Vec<f64>>,
    y: Vec<Vec<f64>>,
    rho: Vec<f64>,
    /// yᵀy of each pair (kept from [`Lbfgs::remember`] for the scale γ).
    yy: Vec<f64>,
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
            yy: vec![0.0; memory],
            oldest: 0,
            stored: 0,
            coefficients: vec![0.0; memory],
            direction: vec![0.0; n],
            trial: Point::zeros(n),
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
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            #[allow(unsafe_code)]
            // SAFETY: the CPU has AVX2, the only feature the function enables.
            unsafe {
                self.compute_direction_avx2(gradient)
            };
            return;
        }
        self.compute_direction_lanes(gradient);
    }

    /// [`Lbfgs::compute_direction_lanes`] compiled with AVX2 enabled (four
    /// lanes per instruction instead of two, the same result to the bit).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn compute_direction_avx2(&mut self, gradient: &[f64]) {
        self.compute_direction_lanes(gradient);
    }

    /// The two-loop recursion, for any instruction set.
    #[inline(always)]
    fn compute_direction_lanes(&mut self, gradient: &[f64]) {
        let q = &mut self.direction;
        q.copy_from_slice(gradient);
        for k in (0..self.stored).rev() {
            let slot = (self.oldest + k) % self.memory;
            let a = self.rho[slot] * dot_lanes(&self.s[slot], q);
            self.coefficients[slot] = a;
            for (qi, yi) in q.iter_mut().zip(&self.y[slot]) {
                *qi -= a * yi;
            }
        }
        let gamma = if self.stored > 0 {
            let newest = (self.oldest + self.stored - 1) % self.memory;
            // sᵀy / yᵀy = 1 / (ρ yᵀy), yᵀy kept from when the pair was stored.
            1.0 / (self.rho[newest] * self.yy[newest])
        } else {
            self.initial_inverse_curvature
        };
        q.iter_mut().for_each(|qi| *qi *= gamma);
        for k in 0..self.stored {
            let slot = (self.oldest + k) % self.memory;
            let b = self.rho[slot] * dot_lanes(&self.y[slot], q);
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
        for (s, (new, old)) in s.iter_mut().zip(self.trial.x.iter().zip(&point.x)) {
            *s = new - old;
        }
        for (y, (new, old)) in y
            .iter_mut()
            .zip(self.trial.gradient.iter().zip(&point.gradient))
        {
            *y = new - old;
        }
        let curvature = dot(s, y);
        let yy = dot(y, y);
        let scale = dot(s, s).sqrt() * yy.sqrt();
        if curvature > 1e-12 * scale && curvature.is_finite() {
            self.rho[slot] = 1.0 / curvature;
            self.yy[slot] = yy;
            self.stored += 1;
        } else {
            self.forget();
        }
    }

    /// Why even the shortest steepest-descent step, `10 · scale` times the
    /// direction, went uphill: shorter steps, tenfold each, tell a pole of
    /// the model (one of them lowers the energy by what the forces predict,
    /// to [`CONSISTENT`]) from forces that do not match the energy (none
    /// does, down to the energy's rounding). `longest` is the direction's
    /// largest atom displacement (Å). Probe evaluations are counted.
    fn no_descent(
        &mut self,
        objective: &mut Objective<'_>,
        point: &Point,
        mut scale: f64,
        longest: f64,
    ) -> Result<RelaxError, RelaxError> {
        let slope = dot(&self.direction, &point.gradient);
        let fmax = largest_atom_norm(&point.gradient);
        let smallest_step = 10.0 * scale * longest;
        // Energy changes below this are rounding (≈ 1e4 ulps of the energy).
        let resolution = 1e-12 * point.energy.abs().max(1.0);
        for _ in 0..PROBES {
            let predicted = scale * slope;
            if predicted.abs() <= resolution {
                break;
            }
            for ((t, x), d) in self.trial.x.iter_mut().zip(&point.x).zip(&self.direction) {
                *t = x + scale * d;
            }
            let energy = objective.evaluate(&self.trial.x, &mut self.trial.gradient)?;
            let change = energy - point.energy;
            if change < 0.0 && (change / predicted - 1.0).abs() <= CONSISTENT {
                return Ok(RelaxError::Singularity {
                    step: objective.step,
                    fmax,
                    energy: point.energy,
                    smallest_step,
                    probe_step: scale * longest,
                });
            }
            scale *= 0.1;
        }
        Ok(RelaxError::NoDescent {
            step: objective.step,
            fmax,
        })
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
                return Err(self.no_descent(objective, point, scale, longest)?);
            }
            self.forget();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The two-loop recursion the CPU's instruction set selects (AVX2
        /// where there is one) gives the portable one's direction to the bit.
        #[test]
        fn the_dispatched_recursion_equals_the_portable_one_to_the_bit(
            pairs in prop::collection::vec(
                (prop::collection::vec(-1.0..1.0f64, 37), prop::collection::vec(-1.0..1.0f64, 37)),
                0..8,
            ),
            gradient in prop::collection::vec(-1.0..1.0f64, 37),
        ) {
            let options = RelaxOptions { memory: 5, ..RelaxOptions::default() };
            let mut lbfgs = Lbfgs::new(&options, gradient.len());
            // More pairs than the memory: the ring buffer wraps.
            for (k, (s, y)) in pairs.iter().enumerate() {
                let slot = k % lbfgs.memory;
                lbfgs.s[slot].clone_from(s);
                lbfgs.y[slot].clone_from(y);
                lbfgs.rho[slot] = 1.0 / (dot(s, y).abs() + 0.1);
                lbfgs.yy[slot] = dot(y, y);
            }
            lbfgs.stored = pairs.len().min(lbfgs.memory);
            lbfgs.oldest = pairs.len().saturating_sub(lbfgs.memory) % lbfgs.memory;
            lbfgs.compute_direction(&gradient);
            let dispatched = lbfgs.direction.clone();
            lbfgs.compute_direction_lanes(&gradient);
            for (a, b) in dispatched.iter().zip(&lbfgs.direction) {
                prop_assert_eq!(a.to_bits(), b.to_bits());
            }
        }
    }
}
