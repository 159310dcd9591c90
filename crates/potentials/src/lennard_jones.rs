//! The Lennard-Jones pair potential V(r) = 4ε[(σ/r)¹² − (σ/r)⁶].

use atoms::Structure;

use crate::lanes::Lanes;
use crate::pair::{self, DIRECT_LOOP_LIMIT, PairFunction};
use crate::{Potential, PotentialError};

/// Lennard-Jones: V(r) = 4ε[(σ/r)¹² − (σ/r)⁶], summed over all pairs.
///
/// In reduced units by default (ε = σ = 1, energies in ε, lengths in σ), as
/// the Cambridge Cluster Database uses them. Without a cutoff (the default)
/// the sum is exact over every pair, which is what cluster benchmarks need;
/// periodic structures need a cutoff. With a cutoff r_c each pair closer than
/// r_c contributes V(r) − V(r_c), so the energy goes to zero continuously at
/// r_c; the force is not shifted and jumps by V'(r_c) there (about 1 % of the
/// well depth per σ at r_c = 2.5 σ), as in ASE's `LennardJones(smooth=False)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LennardJones {
    /// Well depth ε (eV, or 1 in reduced units).
    pub epsilon: f64,
    /// Distance σ where V = 0 (Å, or 1 in reduced units).
    pub sigma: f64,
    /// Interaction range r_c (Å); `None` sums every pair exactly.
    pub cutoff: Option<f64>,
}

impl Default for LennardJones {
    fn default() -> Self {
        Self {
            epsilon: 1.0,
            sigma: 1.0,
            cutoff: None,
        }
    }
}

impl LennardJones {
    /// Lennard-Jones with well depth `epsilon` (eV) and size `sigma` (Å), no cutoff.
    pub fn new(epsilon: f64, sigma: f64) -> Self {
        Self {
            epsilon,
            sigma,
            cutoff: None,
        }
    }

    /// This model with the energy shifted to zero at `cutoff` (Å) and nothing beyond.
    pub fn with_cutoff(mut self, cutoff: f64) -> Self {
        self.cutoff = Some(cutoff);
        self
    }

    /// Check that ε is finite, σ and the cutoff positive.
    pub fn validate(&self) -> Result<(), PotentialError> {
        pair::check_parameter("lj", "epsilon", self.epsilon, false)?;
        pair::check_parameter("lj", "sigma", self.sigma, true)?;
        if let Some(cutoff) = self.cutoff {
            pair::check_parameter("lj", "cutoff", cutoff, true)?;
        }
        Ok(())
    }

    /// The unshifted pair energy 4ε[(σ/r)¹² − (σ/r)⁶] at distance `r` (Å).
    pub fn pair_energy(&self, r: f64) -> f64 {
        let s6 = (self.sigma * self.sigma / (r * r)).powi(3);
        4.0 * self.epsilon * (s6 * s6 - s6)
    }

    fn function(&self) -> LennardJonesFunction {
        LennardJonesFunction {
            four_epsilon: 4.0 * self.epsilon,
            sigma2: self.sigma * self.sigma,
            shift: self.cutoff.map_or(0.0, |c| self.pair_energy(c)),
        }
    }

    fn sum(
        &self,
        structure: &Structure,
        forces: Option<&mut [[f64; 3]]>,
        direct_limit: usize,
    ) -> Result<f64, PotentialError> {
        self.validate()?;
        let method = pair::method_for("lj", structure, self.cutoff, direct_limit)?;
        pair::pair_sum(
            &self.function(),
            "lj",
            structure,
            self.cutoff,
            method,
            forces,
        )
    }

    /// The energy summed by a given method (for benchmarks and tests of the crossover).
    #[doc(hidden)]
    pub fn energy_forces_by(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
        neighbour_list: bool,
    ) -> Result<f64, PotentialError> {
        let limit = if neighbour_list { 0 } else { usize::MAX };
        self.sum(structure, Some(forces), limit)
    }
}

struct LennardJonesFunction {
    four_epsilon: f64,
    sigma2: f64,
    shift: f64,
}

impl PairFunction for LennardJonesFunction {
    #[inline(always)]
    fn evaluate(&self, r2: f64) -> (f64, f64) {
        let inverse_r2 = 1.0 / r2;
        let s2 = self.sigma2 * inverse_r2;
        let s6 = s2 * s2 * s2;
        let s12 = s6 * s6;
        let energy = self.four_epsilon * (s12 - s6) - self.shift;
        // dV/dr = −(4ε/r)(12 s¹² − 6 s⁶); divided by r once more.
        let gradient_over_r = -self.four_epsilon * (12.0 * s12 - 6.0 * s6) * inverse_r2;
        (energy, gradient_over_r)
    }

    /// [`PairFunction::evaluate`]'s arithmetic, without the products by
    /// σ² = 1 and the subtraction of a zero shift (each leaves every value
    /// as it is): the loop is bound by its vector operations, and the
    /// branches on them (the same way every time) cost none.
    #[inline(always)]
    fn evaluate_lanes<V: Lanes>(&self, r2: V) -> (V, V) {
        let inverse_r2 = V::splat(1.0) / r2;
        let s2 = if self.sigma2 == 1.0 {
            inverse_r2
        } else {
            V::splat(self.sigma2) * inverse_r2
        };
        let s6 = s2 * s2 * s2;
        let s12 = s6 * s6;
        let mut energy = V::splat(self.four_epsilon) * (s12 - s6);
        if self.shift != 0.0 {
            energy = energy - V::splat(self.shift);
        }
        let gradient_over_r =
            V::splat(-self.four_epsilon) * (V::splat(12.0) * s12 - V::splat(6.0) * s6) * inverse_r2;
        (energy, gradient_over_r)
    }
}

impl Potential for LennardJones {
    fn name(&self) -> &str {
        "lj"
    }

    fn cutoff(&self) -> Option<f64> {
        self.cutoff
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        self.sum(structure, Some(forces), DIRECT_LOOP_LIMIT)
    }

    fn energy(&self, structure: &Structure) -> Result<f64, PotentialError> {
        self.sum(structure, None, DIRECT_LOOP_LIMIT)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The lane form of the pair function (in the direct loop, with
        /// AVX2 where the CPU has it) gives the scalar form's energies and
        /// forces to the bit, with and without the cutoff's shift.
        #[test]
        fn the_direct_loop_equals_the_plain_sum_to_the_bit(
            positions in prop::collection::vec(prop::array::uniform3(-3.0..3.0f64), 1..24),
            epsilon in 0.01..2.0f64,
            sigma in 0.5..2.0f64,
            cutoff in prop_oneof![Just(None), (1.0..4.0f64).prop_map(Some)],
        ) {
            let model = LennardJones { epsilon, sigma, cutoff };
            let cutoff2 = cutoff.map_or(f64::INFINITY, |c| c * c);
            pair::tests::check_direct_loop(&model.function(), &positions, cutoff2)?;
        }
    }
}
