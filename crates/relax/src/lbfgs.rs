//! Limited-memory BFGS (Nocedal, Math. Comp. 35, 773 (1980)) shaped for atoms,
//! as in GMIN and pele: no line search, a per-atom maximum step, and
//! backtracking when a step raises the energy.
//!
//! The direction is −H g from the two-loop recursion over the last `memory`
//! pairs (s, y), with H₀ = γ I, γ = sᵀy / yᵀy of the newest pair (1/α before
//! the first). The step is scaled so that no atom moves more than max_step.
//! A step that raises the energy by more than max_energy_rise is shortened
//! to the minimum of the parabola through the energy and slope at its start
//! and the energy at its end, to between a tenth and a half of it (Nocedal
//! and Wright, *Numerical Optimization*, 2nd ed., §3.5), until it is
//! 10^−[`BACKTRACKS`] of the first trial; if that fails the memory is dropped
//! and steepest descent is tried the same way; if that fails too, the relaxation
//! stops with an error: shorter probe steps tell a singularity of the model
//! (the forces match the energy, which falls into a pole faster than the
//! shortest step can follow) from forces that do not match the energy.
//! A pair with non-positive curvature sᵀy (uphill curvature, which would make
//! H indefinite) also drops the memory, as does a direction that is not downhill.

use super::{
    Objective, Point, RelaxError, RelaxOptions, dot, dot_lanes, dot_pair, largest_atom_norm,
};

/// A rejected step is shortened until it is 10^−BACKTRACKS of the first
/// trial before the memory is dropped (at most 18 trials, fractions ≥ 0.1
/// and ≤ 0.5, then one to the shortest).
const BACKTRACKS: usize = 5;

/// The largest fraction a rejected step is shortened to ([`shortened`]).
const SHORTEN_AT_LEAST: f64 = 0.5;
/// The smallest fraction a rejected step is shortened to ([`shortened`]).
const SHORTEN_AT_MOST: f64 = 0.1;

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
    /// s_{p−1}ᵀy_p of each pair p with the pair stored before it (the
    /// recursion takes two pairs per pass with it; unused for the oldest).
    cross: Vec<f64>,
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
            cross: vec![0.0; memory],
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
        if std::arch::is_x86_feature_detected!("avx512f") {
            #[allow(unsafe_code)]
            // SAFETY: the CPU has AVX-512F, the only feature the function enables.
            unsafe {
                self.compute_direction_avx512(gradient)
            };
            return;
        }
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

    /// [`Lbfgs::compute_direction_lanes`] compiled with AVX-512F enabled
    /// (eight lanes per instruction, the same result to the bit).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn compute_direction_avx512(&mut self, gradient: &[f64]) {
        self.compute_direction_lanes(gradient);
    }

    /// [`Lbfgs::compute_direction_lanes`] compiled with AVX2 enabled (four
    /// lanes per instruction instead of two, the same result to the bit).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn compute_direction_avx2(&mut self, gradient: &[f64]) {
        self.compute_direction_lanes(gradient);
    }

    /// The two-loop recursion, two pairs per pass over the vectors, for
    /// any instruction set.
    ///
    /// Each pair's coefficient waits for the dot product of the pair
    /// before it, so one pair per pass makes the recursion a chain of 2m
    /// dot products and their sums across lanes. Two consecutive pairs p−1,
    /// p share a pass: in the first loop s_{p−1}ᵀ(q − α_p y_p) is
    /// s_{p−1}ᵀq − α_p s_{p−1}ᵀy_p, in the second y_pᵀ(r + c s_{p−1}) is
    /// y_pᵀr + c s_{p−1}ᵀy_p, with s_{p−1}ᵀy_p kept from when pair p was
    /// stored ([`Lbfgs::remember`]). The same arithmetic, rounded
    /// differently in those two terms; the chain is half as long.
    #[inline(always)]
    fn compute_direction_lanes(&mut self, gradient: &[f64]) {
        let q = &mut self.direction;
        q.copy_from_slice(gradient);
        let (memory, oldest) = (self.memory, self.oldest);
        let slot = move |k: usize| (oldest + k) % memory;
        let mut k = self.stored;
        while k >= 2 {
            let (newer, older) = (slot(k - 1), slot(k - 2));
            let (dn, dold) = dot_pair(&self.s[newer], &self.s[older], q);
            let an = self.rho[newer] * dn;
            let ao = self.rho[older] * (dold - an * self.cross[newer]);
            self.coefficients[newer] = an;
            self.coefficients[older] = ao;
            for (qi, (yn, yo)) in q.iter_mut().zip(self.y[newer].iter().zip(&self.y[older])) {
                *qi = (*qi - an * yn) - ao * yo;
            }
            k -= 2;
        }
        if k == 1 {
            let oldest = slot(0);
            let a = self.rho[oldest] * dot_lanes(&self.s[oldest], q);
            self.coefficients[oldest] = a;
            for (qi, yi) in q.iter_mut().zip(&self.y[oldest]) {
                *qi -= a * yi;
            }
        }
        let gamma = if self.stored > 0 {
            let newest = slot(self.stored - 1);
            // sᵀy / yᵀy = 1 / (ρ yᵀy), yᵀy kept from when the pair was stored.
            1.0 / (self.rho[newest] * self.yy[newest])
        } else {
            self.initial_inverse_curvature
        };
        q.iter_mut().for_each(|qi| *qi *= gamma);
        let mut k = 0;
        while k + 2 <= self.stored {
            let (first, second) = (slot(k), slot(k + 1));
            let (d1, d2) = dot_pair(&self.y[first], &self.y[second], q);
            let c1 = self.coefficients[first] - self.rho[first] * d1;
            let b2 = self.rho[second] * (d2 + c1 * self.cross[second]);
            let c2 = self.coefficients[second] - b2;
            for (qi, (s1, s2)) in q.iter_mut().zip(self.s[first].iter().zip(&self.s[second])) {
                *qi = (*qi + c1 * s1) + c2 * s2;
            }
            k += 2;
        }
        if k < self.stored {
            let newest = slot(k);
            let b = self.rho[newest] * dot_lanes(&self.y[newest], q);
            let c = self.coefficients[newest] - b;
            for (qi, si) in q.iter_mut().zip(&self.s[newest]) {
                *qi += c * si;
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
            if self.stored > 0 {
                let previous = self.slot(self.stored - 1);
                self.cross[slot] = dot(&self.s[previous], &self.y[slot]);
            }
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
            // dE/dt along t · direction at t = 0 (eV per unit of t).
            let slope = dot(&self.direction, &point.gradient);
            if !steepest && slope >= 0.0 {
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
            // The shortest trial, tried whatever the parabola says: a
            // model that is steep at every scale still meets it.
            let shortest = scale * 0.1f64.powi(BACKTRACKS as i32);
            loop {
                for ((t, x), d) in self.trial.x.iter_mut().zip(&point.x).zip(&self.direction) {
                    *t = x + scale * d;
                }
                self.trial.energy = objective.evaluate(&self.trial.x, &mut self.trial.gradient)?;
                let rise = self.trial.energy - point.energy;
                if rise <= self.max_energy_rise {
                    self.remember(point);
                    std::mem::swap(point, &mut self.trial);
                    return Ok(());
                }
                if scale <= shortest {
                    break;
                }
                scale = (scale * shortened(scale * slope, rise)).max(shortest);
            }
            scale *= 0.1;
            if steepest {
                return Err(self.no_descent(objective, point, scale, longest)?);
            }
            self.forget();
        }
    }
}

/// The fraction of a rejected step to try next: where the parabola with
/// the start's energy change 0 and slope `slope` (eV per step) and the
/// energy change `rise` (eV) at the step's end has its minimum, kept
/// between [`SHORTEN_AT_MOST`] and [`SHORTEN_AT_LEAST`].
///
/// A tenfold cut whatever the energy said threw most of a step away when
/// it had overshot only a little: a 3000-step LJ38 search took 131
/// evaluations per relaxation for 123 accepted steps, with the parabola 115
/// for 111.
fn shortened(slope: f64, rise: f64) -> f64 {
    // E(t) = slope t + (rise − slope) t², least at t = −slope / (2 (rise − slope)).
    let minimum = -slope / (2.0 * (rise - slope));
    if minimum.is_nan() {
        SHORTEN_AT_MOST
    } else {
        minimum.clamp(SHORTEN_AT_MOST, SHORTEN_AT_LEAST)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The two-loop recursion one pair per pass, as Nocedal wrote it.
    fn plain_direction(lbfgs: &Lbfgs, gradient: &[f64]) -> Vec<f64> {
        let slot = |k: usize| (lbfgs.oldest + k) % lbfgs.memory;
        let mut q = gradient.to_vec();
        let mut alpha = vec![0.0; lbfgs.memory];
        for k in (0..lbfgs.stored).rev() {
            let p = slot(k);
            alpha[p] = lbfgs.rho[p] * dot(&lbfgs.s[p], &q);
            q.iter_mut()
                .zip(&lbfgs.y[p])
                .for_each(|(qi, yi)| *qi -= alpha[p] * yi);
        }
        let gamma = if lbfgs.stored > 0 {
            let p = slot(lbfgs.stored - 1);
            1.0 / (lbfgs.rho[p] * lbfgs.yy[p])
        } else {
            lbfgs.initial_inverse_curvature
        };
        q.iter_mut().for_each(|qi| *qi *= gamma);
        for k in 0..lbfgs.stored {
            let p = slot(k);
            let beta = lbfgs.rho[p] * dot(&lbfgs.y[p], &q);
            q.iter_mut()
                .zip(&lbfgs.s[p])
                .for_each(|(qi, si)| *qi += (alpha[p] - beta) * si);
        }
        q.iter().map(|qi| -qi).collect()
    }

    /// An L-BFGS memory filled with `pairs` as `remember` stores them
    /// (ρ, yᵀy and the cross products), the ring buffer wrapped.
    fn filled(pairs: &[(Vec<f64>, Vec<f64>)], memory: usize, n: usize) -> Lbfgs {
        let options = RelaxOptions {
            memory,
            ..RelaxOptions::default()
        };
        let mut lbfgs = Lbfgs::new(&options, n);
        for (k, (s, y)) in pairs.iter().enumerate() {
            let slot = k % lbfgs.memory;
            lbfgs.s[slot].clone_from(s);
            lbfgs.y[slot].clone_from(y);
            lbfgs.rho[slot] = 1.0 / (dot(s, y).abs() + 0.1);
            lbfgs.yy[slot] = dot(y, y);
            if k > 0 {
                lbfgs.cross[slot] = dot(&pairs[k - 1].0, y);
            }
        }
        lbfgs.stored = pairs.len().min(lbfgs.memory);
        lbfgs.oldest = pairs.len().saturating_sub(lbfgs.memory) % lbfgs.memory;
        lbfgs
    }

    /// A vector of 37 coordinates (not a multiple of any lane count).
    fn coordinates() -> impl Strategy<Value = Vec<f64>> {
        prop::collection::vec(-1.0..1.0f64, 37)
    }

    /// Up to `most − 1` pairs (s, y).
    fn pair_list(most: usize) -> impl Strategy<Value = Vec<(Vec<f64>, Vec<f64>)>> {
        prop::collection::vec((coordinates(), coordinates()), 0..most)
    }

    #[test]
    fn a_rejected_step_is_shortened_to_the_parabolas_minimum_within_bounds() {
        // E = (x − 1)² from x = 0, a step to x = 3: slope −6, rise 3; the
        // parabola is E itself, its minimum at x = 1, a third of the step.
        assert!((shortened(-6.0, 3.0) - 1.0 / 3.0).abs() < 1e-15);
        // Barely over: about half, never more; far over: at least a tenth.
        assert!((shortened(-1.0, 1e-6) - 0.5).abs() < 1e-6);
        assert_eq!(shortened(-1.0, -0.5), SHORTEN_AT_LEAST);
        assert_eq!(shortened(-1.0, 1e6), SHORTEN_AT_MOST);
        assert_eq!(shortened(-1.0, f64::INFINITY), SHORTEN_AT_MOST);
        // No slope (steepest descent on a zero gradient): a tenth.
        assert_eq!(shortened(0.0, 1.0), SHORTEN_AT_MOST);
        assert_eq!(shortened(f64::NAN, 1.0), SHORTEN_AT_MOST);
    }

    proptest! {
        /// Two pairs per pass give the one-pair-per-pass recursion's
        /// direction to rounding, for every count of pairs (odd and even)
        /// and with the ring buffer wrapped.
        #[test]
        fn the_recursion_in_pairs_equals_the_plain_one(
            pairs in pair_list(12),
            gradient in coordinates(),
            memory in 1..8usize,
        ) {
            let mut lbfgs = filled(&pairs, memory, gradient.len());
            let expected = plain_direction(&lbfgs, &gradient);
            lbfgs.compute_direction(&gradient);
            let scale = expected.iter().fold(1e-300f64, |m, x| m.max(x.abs()));
            for (a, b) in lbfgs.direction.iter().zip(&expected) {
                prop_assert!((a - b).abs() <= 1e-9 * scale, "{} against {}", a, b);
            }
        }

        /// The AVX-512F and AVX2 builds of the two-loop recursion (each
        /// where the CPU has it) give the portable one's direction to the bit.
        #[test]
        fn the_vector_builds_of_the_recursion_equal_the_portable_one_to_the_bit(
            pairs in pair_list(8),
            gradient in coordinates(),
        ) {
            let mut lbfgs = filled(&pairs, 5, gradient.len());
            lbfgs.compute_direction_lanes(&gradient);
            let portable = lbfgs.direction.clone();
            let mut builds = vec![];
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx512f") {
                    #[allow(unsafe_code)]
                    // SAFETY: the CPU has AVX-512F.
                    unsafe { lbfgs.compute_direction_avx512(&gradient) };
                    builds.push(("avx512f", lbfgs.direction.clone()));
                }
                if std::arch::is_x86_feature_detected!("avx2") {
                    #[allow(unsafe_code)]
                    // SAFETY: the CPU has AVX2.
                    unsafe { lbfgs.compute_direction_avx2(&gradient) };
                    builds.push(("avx2", lbfgs.direction.clone()));
                }
            }
            lbfgs.compute_direction(&gradient);
            builds.push(("dispatched", lbfgs.direction.clone()));
            for (build, direction) in builds {
                for (a, b) in direction.iter().zip(&portable) {
                    prop_assert_eq!(a.to_bits(), b.to_bits(), "{}", build);
                }
            }
        }
    }
}
