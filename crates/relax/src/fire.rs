//! ASE's `FIRE` (ase/optimize/fire.py without its optional downhill check), step for step.
//!
//! Velocities mix towards the force direction while the power F·v stays
//! positive; after Nmin such steps the time step grows and the mixing
//! shrinks. An uphill step (F·v ≤ 0) stops the motion and halves the time
//! step. As in ASE, masses are one and `max_step` bounds the norm of the whole
//! displacement, not of each atom's.

use super::{FireOptions, Objective, Point, RelaxError, RelaxOptions, dot};

pub(super) struct Fire {
    parameters: FireOptions,
    max_step: f64,
    dt: f64,
    alpha: f64,
    /// Downhill steps since the last uphill one (ASE's `Nsteps`).
    downhill: usize,
    velocity: Vec<f64>,
    started: bool,
    trial: Point,
}

impl Fire {
    pub(super) fn new(options: &RelaxOptions, n: usize) -> Self {
        Self {
            parameters: options.fire.clone(),
            max_step: options.max_step,
            dt: options.fire.dt,
            alpha: options.fire.alpha_start,
            downhill: 0,
            velocity: vec![0.0; n],
            started: false,
            trial: Point::zeros(n),
        }
    }

    pub(super) fn step(
        &mut self,
        objective: &mut Objective<'_>,
        point: &mut Point,
    ) -> Result<(), RelaxError> {
        let p = &self.parameters;
        let gradient = &point.gradient;
        if self.started {
            // Power F·v with F = −g.
            let power = -dot(gradient, &self.velocity);
            if power > 0.0 {
                let force_norm = dot(gradient, gradient).sqrt();
                let speed = dot(&self.velocity, &self.velocity).sqrt();
                let mix = self.alpha * speed / force_norm;
                for (v, g) in self.velocity.iter_mut().zip(gradient) {
                    *v = (1.0 - self.alpha) * *v - mix * g;
                }
                if self.downhill > p.n_min {
                    self.dt = (self.dt * p.f_inc).min(p.dt_max);
                    self.alpha *= p.f_alpha;
                }
                self.downhill += 1;
            } else {
                self.velocity.fill(0.0);
                self.alpha = p.alpha_start;
                self.dt *= p.f_dec;
                self.downhill = 0;
            }
        }
        self.started = true;

        // Euler step: v += dt F, dr = dt v.
        for (v, g) in self.velocity.iter_mut().zip(gradient) {
            *v -= self.dt * g;
        }
        let dr = &mut self.trial.x;
        for (d, v) in dr.iter_mut().zip(&self.velocity) {
            *d = self.dt * v;
        }
        let length = dot(dr, dr).sqrt();
        let scale = if length > self.max_step {
            self.max_step / length
        } else {
            1.0
        };
        for (d, x) in dr.iter_mut().zip(&point.x) {
            *d = x + scale * *d;
        }

        self.trial.energy = objective.evaluate(&self.trial.x, &mut self.trial.gradient)?;
        std::mem::swap(point, &mut self.trial);
        Ok(())
    }
}
