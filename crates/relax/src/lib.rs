//! Local relaxation: L-BFGS (default), ASE's BFGS and FIRE, and a
//! quasi-Newton optimizer in (C)DICs (`internal`), converging on ASE's
//! criterion (largest per-atom force norm over free atoms below `fmax`).
//!
//! The optimizers work on the free atoms' coordinates only, so atoms marked
//! fixed in [`Structure::fixed`] never move: their positions are never
//! written, not even with a zero step. Each optimizer is a state with a step
//! function (as in argmin); an `Objective` wraps the potential, writes the
//! free coordinates into a working structure and counts energy evaluations.
//! Buffers are allocated once per relaxation, so the step loop does not
//! allocate (basin hopping spends nearly all its time there).
//!
//! ```
//! use atoms::Structure;
//! use potentials::LennardJones;
//! use curvhop_relax::{OptimizerKind, RelaxOptions, relax};
//!
//! // A Lennard-Jones dimer (ε = σ = 1) relaxes to r = 2^(1/6), E = −1.
//! let dimer = Structure::new(vec![18, 18], vec![[0.0; 3], [1.3, 0.0, 0.0]]);
//! let options = RelaxOptions { fmax: 1e-8, ..RelaxOptions::default() };
//! let relaxed = relax(&LennardJones::default(), &dimer, &options)?;
//! assert!(relaxed.converged);
//! assert!((relaxed.energy + 1.0).abs() < 1e-12);
//! assert_eq!(options.optimizer, OptimizerKind::Lbfgs);
//! # Ok::<(), curvhop_relax::RelaxError>(())
//! ```

mod bfgs;
mod fire;
mod internal;
mod lbfgs;

use std::fmt;
use std::str::FromStr;

use atoms::{InfoValue, Structure, StructureError};
use potentials::{Potential, PotentialError};
use serde::{Deserialize, Serialize};

/// The local optimizer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OptimizerKind {
    /// Limited-memory BFGS with a per-atom maximum step and energy backtracking (the default).
    #[default]
    Lbfgs,
    /// ASE's `BFGS`: dense Hessian from 70 eV/Å² · I, eigen-decomposition step, per-atom maximum step.
    Bfgs,
    /// ASE's `FIRE` (fast inertial relaxation engine) with ASE's defaults.
    Fire,
    /// Quasi-Newton in complete delocalized internal coordinates (CDICs with a model Hessian; see `internal.rs`),
    /// after Cartesian L-BFGS steps while the largest force is at or above [`RelaxOptions::internal_from_fmax`].
    Internal,
}

impl OptimizerKind {
    /// All optimizers, in the order the CLI lists them.
    pub const ALL: [OptimizerKind; 4] = [
        OptimizerKind::Lbfgs,
        OptimizerKind::Bfgs,
        OptimizerKind::Fire,
        OptimizerKind::Internal,
    ];

    /// The name used on the command line and in config files (`lbfgs`, `bfgs`, `fire`, `internal`).
    pub fn name(self) -> &'static str {
        match self {
            OptimizerKind::Lbfgs => "lbfgs",
            OptimizerKind::Bfgs => "bfgs",
            OptimizerKind::Fire => "fire",
            OptimizerKind::Internal => "internal",
        }
    }
}

impl fmt::Display for OptimizerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An optimizer name that is not `lbfgs`, `bfgs`, `fire` or `internal`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown optimizer `{0}`; expected one of lbfgs, bfgs, fire, internal")]
pub struct UnknownOptimizer(pub String);

impl FromStr for OptimizerKind {
    type Err = UnknownOptimizer;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        OptimizerKind::ALL
            .into_iter()
            .find(|kind| kind.name().eq_ignore_ascii_case(text.trim()))
            .ok_or_else(|| UnknownOptimizer(text.to_string()))
    }
}

/// The optimizer a relaxation restarts with when its own ends on a
/// [`RelaxError::Singularity`] or [`RelaxError::NoDescent`] (`[relax] fallback`).
///
/// L-BFGS's energy backtracking can walk it into a narrow well just above a
/// pole of the model (GFN-FF's electrostatics at a bond squeezed to ~40 %);
/// FIRE and BFGS take their first steps whatever the energy does and mostly
/// step over it to a normal minimum.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Fallback {
    /// No second attempt: the first optimizer's error is the result.
    None,
    /// Restart with L-BFGS.
    Lbfgs,
    /// Restart with ASE's BFGS.
    Bfgs,
    /// Restart with FIRE (the default).
    #[default]
    Fire,
}

impl Fallback {
    /// The optimizer to restart with, if any.
    pub fn optimizer(self) -> Option<OptimizerKind> {
        match self {
            Fallback::None => None,
            Fallback::Lbfgs => Some(OptimizerKind::Lbfgs),
            Fallback::Bfgs => Some(OptimizerKind::Bfgs),
            Fallback::Fire => Some(OptimizerKind::Fire),
        }
    }
}

/// FIRE's parameters (Bitzek et al., PRL 97, 170201 (2006)); the defaults are ASE's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FireOptions {
    /// Initial time step (ASE's units: Å √(amu/eV) with unit masses).
    pub dt: f64,
    /// Largest time step.
    pub dt_max: f64,
    /// Downhill steps to wait before the time step may grow (ASE's `Nmin`).
    pub n_min: usize,
    /// Factor by which the time step grows.
    pub f_inc: f64,
    /// Factor by which the time step shrinks after an uphill step.
    pub f_dec: f64,
    /// Initial velocity-mixing coefficient α.
    pub alpha_start: f64,
    /// Factor by which α shrinks on each accelerated step.
    pub f_alpha: f64,
}

impl Default for FireOptions {
    fn default() -> Self {
        Self {
            dt: 0.1,
            dt_max: 1.0,
            n_min: 5,
            f_inc: 1.1,
            f_dec: 0.5,
            alpha_start: 0.1,
            f_alpha: 0.99,
        }
    }
}

/// The largest force (eV/Å) below which the internal optimizer leaves its
/// Cartesian L-BFGS steps for CDIC steps ([`RelaxOptions::internal_from_fmax`]).
///
/// A basin-hopping trial starts far from any minimum, often with atoms
/// pressed together. Quasi-Newton steps in CDICs with a model Hessian then
/// resolve the clash by turning whole torsions, mostly back towards the
/// minimum the trial came from; Cartesian L-BFGS pushes the atoms in contact
/// apart, closer to the steepest-descent path into the trial's own basin.
/// Once the forces are small, CDIC steps converge the soft torsional end of
/// the relaxation in far fewer gradients (BENCHMARKS.md, "relax: basin fidelity").
pub const DEFAULT_INTERNAL_FROM_FMAX: f64 = 0.5;

/// How to relax: optimizer, convergence threshold and safeguards.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RelaxOptions {
    /// Which optimizer.
    pub optimizer: OptimizerKind,
    /// Converged when the largest force norm on a free atom is below this (eV/Å); the paper's 0.025.
    pub fmax: f64,
    /// Most optimizer steps; reaching it returns `converged: false`, not an error.
    pub max_steps: usize,
    /// Largest displacement of one atom in one step (Å); ASE's `maxstep`. FIRE, as in
    /// ASE, applies it to the norm of the whole step.
    pub max_step: f64,
    /// Initial Hessian guess (eV/Å²) of BFGS, and of L-BFGS's first step; ASE's `alpha`.
    pub alpha: f64,
    /// Correction pairs L-BFGS keeps.
    pub memory: usize,
    /// Largest energy rise (eV) an L-BFGS step may cause before it is shortened.
    pub max_energy_rise: f64,
    /// The relaxation has diverged when the energy rises this far (eV per atom)
    /// above its start; a fall, however large, is never divergence.
    pub divergence_per_atom: f64,
    /// FIRE's parameters.
    pub fire: FireOptions,
    /// The internal optimizer takes L-BFGS steps in Cartesian coordinates
    /// until the largest force on a free atom falls below this (eV/Å), then
    /// quasi-Newton steps in CDICs; 0: CDIC steps from the start; at or
    /// below `fmax`: L-BFGS to the end.
    pub internal_from_fmax: f64,
    /// The optimizer to restart with, from the same start, when `optimizer`
    /// ends on a singularity or finds no downhill step; none when it is
    /// `optimizer` itself (the same deterministic walk would fail again).
    /// Absent in configs and checkpoints written before it existed: FIRE.
    pub fallback: Fallback,
}

impl Default for RelaxOptions {
    fn default() -> Self {
        Self {
            optimizer: OptimizerKind::Lbfgs,
            fmax: 0.025,
            max_steps: 1000,
            max_step: 0.2,
            alpha: 70.0,
            memory: 20,
            max_energy_rise: 1e-4,
            divergence_per_atom: 1e3,
            fire: FireOptions::default(),
            internal_from_fmax: DEFAULT_INTERNAL_FROM_FMAX,
            fallback: Fallback::default(),
        }
    }
}

impl RelaxOptions {
    /// These options with another optimizer.
    pub fn with_optimizer(mut self, optimizer: OptimizerKind) -> Self {
        self.optimizer = optimizer;
        self
    }

    /// Check that every number is usable, naming the first that is not.
    pub fn validate(&self) -> Result<(), RelaxError> {
        let positive = [
            ("fmax", self.fmax),
            ("max_step", self.max_step),
            ("alpha", self.alpha),
            ("divergence_per_atom", self.divergence_per_atom),
            ("fire.dt", self.fire.dt),
            ("fire.dt_max", self.fire.dt_max),
            ("fire.f_inc", self.fire.f_inc),
            ("fire.f_dec", self.fire.f_dec),
            ("fire.f_alpha", self.fire.f_alpha),
        ];
        for (key, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(RelaxError::InvalidOption {
                    key,
                    value: value.to_string(),
                    expected: "a finite number > 0",
                });
            }
        }
        for (key, value) in [
            ("max_energy_rise", self.max_energy_rise),
            ("internal_from_fmax", self.internal_from_fmax),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(RelaxError::InvalidOption {
                    key,
                    value: value.to_string(),
                    expected: "a finite number ≥ 0",
                });
            }
        }
        if !(0.0..=1.0).contains(&self.fire.alpha_start) {
            return Err(RelaxError::InvalidOption {
                key: "fire.alpha_start",
                value: self.fire.alpha_start.to_string(),
                expected: "a number in [0, 1]",
            });
        }
        if self.memory == 0 {
            return Err(RelaxError::InvalidOption {
                key: "memory",
                value: "0".into(),
                expected: "an integer ≥ 1",
            });
        }
        Ok(())
    }
}

/// Why a relaxation stopped without a result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RelaxError {
    /// The starting structure is inconsistent.
    #[error("invalid starting structure: {0}")]
    Structure(StructureError),
    /// An option has an unusable value.
    #[error("relax option `{key}` = {value}: expected {expected}")]
    InvalidOption {
        /// The option's name.
        key: &'static str,
        /// The value given.
        value: String,
        /// What is allowed.
        expected: &'static str,
    },
    /// The potential failed.
    #[error("energy evaluation {evaluation} failed: {error}")]
    Potential {
        /// Which evaluation (1 is the starting structure).
        evaluation: usize,
        /// The potential's error.
        error: PotentialError,
    },
    /// The energy or a force came out NaN or infinite.
    #[error("energy evaluation {evaluation} gave a non-finite {what} (step {step})")]
    NonFinite {
        /// Which evaluation (1 is the starting structure).
        evaluation: usize,
        /// The optimizer step being taken (0 is the start).
        step: usize,
        /// `"energy"` or `"force"`.
        what: &'static str,
    },
    /// The energy rose far above its starting value.
    #[error(
        "relaxation diverged at step {step}: the energy rose from {start_energy} eV to \
         {energy} eV (more than {limit_per_atom} eV per atom above the start)"
    )]
    Diverged {
        /// The optimizer step.
        step: usize,
        /// The starting energy (eV).
        start_energy: f64,
        /// The energy reached (eV).
        energy: f64,
        /// The limit in eV per atom.
        limit_per_atom: f64,
    },
    /// Even a tiny steepest-descent step raised the energy: the forces are not minus its gradient.
    #[error(
        "no downhill step at step {step} (largest force {fmax} eV/Å): the forces do not \
         match the energy, or the energy is too noisy for fmax"
    )]
    NoDescent {
        /// The optimizer step.
        step: usize,
        /// The largest free-atom force norm there (eV/Å).
        fmax: f64,
    },
    /// No step the optimizer takes goes downhill, but a shorter one does, by
    /// as much as the forces predict: they match the energy, which changes
    /// too steeply for the optimizer to follow (a pole of the model, e.g. the
    /// diverging charges of GFN-FF's electrostatics at a bond compressed to
    /// about 40 % of its length). The relaxation has no minimum to reach.
    #[error(
        "the energy has a singularity at step {step}: {energy:.6e} eV with a largest force of \
         {fmax:.3e} eV/Å; no step down to {smallest_step:.1e} Å goes downhill, but one of \
         {probe_step:.1e} Å lowers the energy as the forces predict (the model is outside its \
         domain here)"
    )]
    Singularity {
        /// The optimizer step.
        step: usize,
        /// The largest free-atom force norm there (eV/Å).
        fmax: f64,
        /// The energy there (eV).
        energy: f64,
        /// The shortest step the optimizer tried (Å, largest atom displacement).
        smallest_step: f64,
        /// The shorter step that went downhill as predicted (Å, largest atom displacement).
        probe_step: f64,
    },
    /// The BFGS Hessian became unusable (non-finite entries or a zero eigenvalue).
    #[error("BFGS Hessian became singular or non-finite at step {step}")]
    SingularHessian {
        /// The optimizer step.
        step: usize,
    },
    /// Not even Cartesian coordinates could be set up for the internal-coordinate optimizer.
    #[error("internal coordinates failed at step {step}: {error}")]
    Coordinates {
        /// The optimizer step.
        step: usize,
        /// The coordinates' error.
        error: dic::DicError,
    },
    /// The optimizer failed (`first`, the reason the relaxation failed) and
    /// the fallback optimizer restarted from the same start failed too.
    #[error("{first}; the fallback {fallback} failed too: {error}")]
    FallbackFailed {
        /// The first optimizer's error.
        first: Box<RelaxError>,
        /// The fallback optimizer.
        fallback: OptimizerKind,
        /// The fallback's error.
        error: Box<RelaxError>,
    },
}

impl RelaxError {
    /// Whether the model's worker process died in this relaxation (in the
    /// first attempt or in the fallback's).
    pub fn is_worker_death(&self) -> bool {
        match self {
            RelaxError::Potential { error, .. } => error.is_worker_death(),
            RelaxError::FallbackFailed { first, error, .. } => {
                first.is_worker_death() || error.is_worker_death()
            }
            _ => false,
        }
    }

    /// Whether the model failed in this relaxation (in the first attempt or
    /// in the fallback's): an error from the engine (a worker death or a
    /// timeout included) or a NaN or infinite energy or force — not the
    /// optimizer's own troubles (divergence, no downhill step, …).
    pub fn is_engine_failure(&self) -> bool {
        match self {
            RelaxError::Potential { .. } | RelaxError::NonFinite { .. } => true,
            RelaxError::FallbackFailed { first, error, .. } => {
                first.is_engine_failure() || error.is_engine_failure()
            }
            _ => false,
        }
    }

    /// Whether a second optimizer, restarted from the same start, may succeed:
    /// the first ended on the energy's shape along its own path, not on the model.
    fn calls_for_fallback(&self) -> bool {
        matches!(
            self,
            RelaxError::Singularity { .. } | RelaxError::NoDescent { .. }
        )
    }
}

// Wrapped errors are part of the message, not a `source()`, so a chain
// printed with `{:#}` says each thing once (one policy in every crate).
impl From<StructureError> for RelaxError {
    fn from(error: StructureError) -> Self {
        RelaxError::Structure(error)
    }
}

/// The outcome of a relaxation.
#[derive(Clone, Debug, PartialEq)]
pub struct Relaxed {
    /// The final structure (only free atoms moved); `info["energy"]` holds its energy.
    pub structure: Structure,
    /// Its energy (eV).
    pub energy: f64,
    /// The potential's forces on every atom, fixed ones included (eV/Å).
    pub forces: Vec<[f64; 3]>,
    /// Optimizer steps taken (ASE's `nsteps`).
    pub steps: usize,
    /// Energy-and-force evaluations, the starting structure included.
    pub evaluations: usize,
    /// `true` when the largest free-atom force norm is below the requested fmax.
    pub converged: bool,
    /// The largest force norm on a free atom (eV/Å).
    pub fmax: f64,
    /// The fallback optimizer this result came from, when the chosen one
    /// failed ([`RelaxOptions::fallback`]); `steps` and `evaluations` then
    /// count both attempts (`converged` and `fmax` are the fallback's).
    pub fallback: Option<OptimizerKind>,
}

/// What an observer sees after each step (and once for the start, step 0).
#[derive(Clone, Copy, Debug)]
pub struct Progress<'a> {
    /// Optimizer steps taken so far.
    pub step: usize,
    /// Energy of the current structure (eV).
    pub energy: f64,
    /// Largest free-atom force norm (eV/Å).
    pub fmax: f64,
    /// Energy evaluations so far.
    pub evaluations: usize,
    /// The current structure.
    pub structure: &'a Structure,
    /// The potential's forces on every atom (eV/Å).
    pub forces: &'a [[f64; 3]],
}

/// Relax `start` with `potential` until the largest free-atom force norm is below `options.fmax`.
///
/// Tells the model first ([`Potential::begin_relaxation`]), so that a model
/// with state keeps it fixed for this relaxation (xtb's GFN-FF topology).
pub fn relax(
    potential: &dyn Potential,
    start: &Structure,
    options: &RelaxOptions,
) -> Result<Relaxed, RelaxError> {
    relax_observed(potential, start, options, &mut |_| {})
}

/// [`relax`], calling `observer` with the start (step 0) and after every step (e.g. for a trajectory).
///
/// When the fallback optimizer restarts the relaxation, the observer sees its
/// start (step 0 again) and steps after those of the failed attempt.
pub fn relax_observed(
    potential: &dyn Potential,
    start: &Structure,
    options: &RelaxOptions,
    observer: &mut dyn FnMut(&Progress<'_>),
) -> Result<Relaxed, RelaxError> {
    // Models with state (xtb's GFN-FF topology) keep it fixed from here to the end.
    options.validate()?;
    start.validate()?;
    potential.begin_relaxation(start);
    relax_from(potential, start, options, observer)
}

/// Relax on from `start`, the end of a relaxation just made with the same
/// model, as part of that relaxation: the model is not told that a new one
/// begins, so a stateful model keeps its state (the polish of a minimum sees
/// the same GFN-FF topology as the relaxation that found it).
pub fn relax_further(
    potential: &dyn Potential,
    start: &Structure,
    options: &RelaxOptions,
) -> Result<Relaxed, RelaxError> {
    options.validate()?;
    start.validate()?;
    relax_from(potential, start, options, &mut |_| {})
}

/// The chosen optimizer, then, if it fails in a way another may not, the
/// fallback from the same start. Neither attempt tells the model that a
/// relaxation begins: the restart is part of the same relaxation, so a
/// stateful model keeps its state (the GFN-FF topology the caller set up,
/// e.g. at the minimum a trial was displaced from, not one of the trial).
fn relax_from(
    potential: &dyn Potential,
    start: &Structure,
    options: &RelaxOptions,
    observer: &mut dyn FnMut(&Progress<'_>),
) -> Result<Relaxed, RelaxError> {
    let mut spent = Spent::default();
    let first = relax_once(potential, start, options, observer, &mut spent);
    let first = match first {
        Err(error) if error.calls_for_fallback() => error,
        result => return result,
    };
    let Some(fallback) = options
        .fallback
        .optimizer()
        .filter(|&kind| kind != options.optimizer)
    else {
        return Err(first);
    };
    let before = spent;
    let second = options.clone().with_optimizer(fallback);
    match relax_once(potential, start, &second, observer, &mut spent) {
        Ok(relaxed) => Ok(Relaxed {
            // Both attempts cost their steps and evaluations.
            steps: before.steps + relaxed.steps,
            evaluations: before.evaluations + relaxed.evaluations,
            fallback: Some(fallback),
            ..relaxed
        }),
        Err(error) => Err(RelaxError::FallbackFailed {
            first: Box::new(first),
            fallback,
            error: Box::new(error),
        }),
    }
}

/// Optimizer steps and energy evaluations one attempt made.
#[derive(Clone, Copy, Debug, Default)]
struct Spent {
    steps: usize,
    evaluations: usize,
}

/// One optimizer's walk from `start`; `spent` is set to what it cost, also
/// when it fails (the fallback's result counts both attempts).
fn relax_once(
    potential: &dyn Potential,
    start: &Structure,
    options: &RelaxOptions,
    observer: &mut dyn FnMut(&Progress<'_>),
    spent: &mut Spent,
) -> Result<Relaxed, RelaxError> {
    let mut objective = Objective::new(potential, start);
    let mut step = 0;
    let walked = walk(&mut objective, options, observer, &mut step);
    *spent = Spent {
        steps: step,
        evaluations: objective.evaluations,
    };
    let (point, fmax) = walked?;
    let Objective {
        mut structure,
        forces,
        ..
    } = objective;
    structure
        .info
        .insert("energy".into(), InfoValue::Real(point.energy));
    Ok(Relaxed {
        structure,
        energy: point.energy,
        forces,
        steps: spent.steps,
        evaluations: spent.evaluations,
        converged: fmax < options.fmax,
        fmax,
        fallback: None,
    })
}

/// The optimizer's steps until converged or `max_steps`, counted in `step`;
/// the final point and its largest free-atom force norm.
fn walk(
    objective: &mut Objective<'_>,
    options: &RelaxOptions,
    observer: &mut dyn FnMut(&Progress<'_>),
    step: &mut usize,
) -> Result<(Point, f64), RelaxError> {
    let mut point = objective.start_point()?;
    let start_energy = point.energy;
    let limit = options.divergence_per_atom * objective.structure.len().max(1) as f64;
    let mut fmax = largest_atom_norm(&point.gradient);
    observer(&objective.progress(0, &point, fmax));

    // Built on the first step only: with every atom fixed there is nothing to optimize.
    let mut method = None;
    while fmax >= options.fmax && *step < options.max_steps {
        objective.step = *step;
        method
            .get_or_insert_with(|| Method::new(options, point.x.len()))
            .step(objective, &mut point)?;
        *step += 1;
        // Only a rise is divergence: a start with atoms almost on top of each
        // other falls by many orders of magnitude on its way down, and every
        // step is capped at max_step, so a fall cannot run away.
        if point.energy - start_energy > limit {
            return Err(RelaxError::Diverged {
                step: *step,
                start_energy,
                energy: point.energy,
                limit_per_atom: options.divergence_per_atom,
            });
        }
        fmax = largest_atom_norm(&point.gradient);
        observer(&objective.progress(*step, &point, fmax));
    }
    Ok((point, fmax))
}

/// A point of the search: free coordinates (Å), gradient (eV/Å) and energy (eV).
///
/// Coordinates are laid out atom by atom, `x[3 k + c]` for the k-th free atom.
#[derive(Clone, Debug)]
struct Point {
    x: Vec<f64>,
    gradient: Vec<f64>,
    energy: f64,
}

impl Point {
    /// A point of `n` coordinates, all zero (a buffer an optimizer fills).
    fn zeros(n: usize) -> Self {
        Point {
            x: vec![0.0; n],
            gradient: vec![0.0; n],
            energy: 0.0,
        }
    }
}

/// The potential seen by an optimizer: energy and gradient of the free
/// coordinates, with an evaluation counter.
///
/// Invariant kept by every method: when a step returns `Ok`, the last
/// evaluation was at the accepted point, so `structure` and `forces` describe it.
struct Objective<'a> {
    potential: &'a dyn Potential,
    structure: Structure,
    free: Vec<usize>,
    forces: Vec<[f64; 3]>,
    evaluations: usize,
    step: usize,
}

impl<'a> Objective<'a> {
    fn new(potential: &'a dyn Potential, start: &Structure) -> Self {
        Self {
            potential,
            structure: start.clone(),
            free: start.free_indices(),
            forces: vec![[0.0; 3]; start.len()],
            evaluations: 0,
            step: 0,
        }
    }

    /// The starting point, evaluated.
    fn start_point(&mut self) -> Result<Point, RelaxError> {
        let mut x = Vec::with_capacity(3 * self.free.len());
        for &i in &self.free {
            x.extend_from_slice(&self.structure.positions[i]);
        }
        let mut gradient = vec![0.0; x.len()];
        let energy = self.evaluate(&x, &mut gradient)?;
        Ok(Point {
            x,
            gradient,
            energy,
        })
    }

    /// Energy (eV) at free coordinates `x`, writing the gradient (eV/Å) into `gradient`.
    fn evaluate(&mut self, x: &[f64], gradient: &mut [f64]) -> Result<f64, RelaxError> {
        // Every atom free (a cluster): the coordinates are the positions.
        let all_free = self.free.len() == self.structure.len();
        if all_free {
            self.structure
                .positions
                .as_flattened_mut()
                .copy_from_slice(x);
        } else {
            for (k, &i) in self.free.iter().enumerate() {
                self.structure.positions[i].copy_from_slice(&x[3 * k..3 * k + 3]);
            }
        }
        self.evaluations += 1;
        let energy = self
            .potential
            .energy_forces(&self.structure, &mut self.forces)
            .map_err(|source| match source {
                PotentialError::NonFinite { .. } => RelaxError::NonFinite {
                    evaluation: self.evaluations,
                    step: self.step,
                    what: "energy or force",
                },
                source => RelaxError::Potential {
                    evaluation: self.evaluations,
                    error: source,
                },
            })?;
        if !energy.is_finite() {
            return Err(RelaxError::NonFinite {
                evaluation: self.evaluations,
                step: self.step,
                what: "energy",
            });
        }
        // One pass without early exit: it vectorizes, and a bad force is rare.
        let finite = self
            .forces
            .as_flattened()
            .iter()
            .fold(true, |finite, f| finite & f.is_finite());
        if !finite {
            return Err(RelaxError::NonFinite {
                evaluation: self.evaluations,
                step: self.step,
                what: "force",
            });
        }
        if all_free {
            for (g, f) in gradient.iter_mut().zip(self.forces.as_flattened()) {
                *g = -f;
            }
        } else {
            for (k, &i) in self.free.iter().enumerate() {
                for c in 0..3 {
                    gradient[3 * k + c] = -self.forces[i][c];
                }
            }
        }
        Ok(energy)
    }

    fn progress<'s>(&'s self, step: usize, point: &Point, fmax: f64) -> Progress<'s> {
        Progress {
            step,
            energy: point.energy,
            fmax,
            evaluations: self.evaluations,
            structure: &self.structure,
            forces: &self.forces,
        }
    }
}

/// The optimizer states behind [`OptimizerKind`].
enum Method {
    Lbfgs(lbfgs::Lbfgs),
    Bfgs(Box<bfgs::Bfgs>),
    Fire(fire::Fire),
    Internal(Box<internal::Internal>),
}

impl Method {
    fn new(options: &RelaxOptions, dimension: usize) -> Self {
        match options.optimizer {
            OptimizerKind::Lbfgs => Method::Lbfgs(lbfgs::Lbfgs::new(options, dimension)),
            OptimizerKind::Bfgs => Method::Bfgs(Box::new(bfgs::Bfgs::new(options, dimension))),
            OptimizerKind::Fire => Method::Fire(fire::Fire::new(options, dimension)),
            OptimizerKind::Internal => {
                Method::Internal(Box::new(internal::Internal::new(options, dimension)))
            }
        }
    }

    /// Move `point` to the next accepted point.
    fn step(&mut self, objective: &mut Objective<'_>, point: &mut Point) -> Result<(), RelaxError> {
        match self {
            Method::Lbfgs(method) => method.step(objective, point),
            Method::Bfgs(method) => method.step(objective, point),
            Method::Fire(method) => method.step(objective, point),
            Method::Internal(method) => method.step(objective, point),
        }
    }
}

/// Largest Euclidean norm of the per-atom 3-vectors in `v` (0 when empty;
/// atoms whose norm is NaN are passed over, as by `f64::max`).
///
/// The largest squared norm is found first and its root taken once: the
/// square root is monotonic and correctly rounded, so this is the largest
/// of the roots to the bit. Four running maxima let the comparisons of
/// different atoms overlap; the maximum does not depend on their order.
fn largest_atom_norm(v: &[f64]) -> f64 {
    let squared = |a: &[f64]| a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
    let mut largest = [0.0f64; 4];
    let mut blocks = v.chunks_exact(12);
    for block in &mut blocks {
        for (lane, atom) in largest.iter_mut().zip(block.chunks_exact(3)) {
            *lane = lane.max(squared(atom));
        }
    }
    for atom in blocks.remainder().chunks_exact(3) {
        largest[0] = largest[0].max(squared(atom));
    }
    largest[0]
        .max(largest[1])
        .max(largest[2].max(largest[3]))
        .sqrt()
}

/// Partial sums of [`dot`]: enough independent additions in flight to hide
/// the latency of each (four cycles) on two, four or eight lanes per
/// instruction.
const DOT_LANES: usize = 16;

/// aᵀb with [`DOT_LANES`] partial sums, added in a fixed tree at the end:
/// one running sum makes every addition wait for the previous one; with
/// sixteen, the two-loop recursion's forty dot products per L-BFGS step run
/// at the arithmetic's rate, with the same result on every instruction set.
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    dot_lanes(a, b)
}

/// [`dot`], always inlined: the body for callers compiled for wider vectors.
#[inline(always)]
fn dot_lanes(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut sums = [0.0; DOT_LANES];
    let whole = n / DOT_LANES * DOT_LANES;
    for (x, y) in a[..whole]
        .chunks_exact(DOT_LANES)
        .zip(b[..whole].chunks_exact(DOT_LANES))
    {
        for l in 0..DOT_LANES {
            sums[l] += x[l] * y[l];
        }
    }
    for (l, (x, y)) in a[whole..].iter().zip(&b[whole..]).enumerate() {
        sums[l] += x * y;
    }
    lane_tree(sums)
}

/// (aᵀq, bᵀq) in one pass over q, each with [`dot`]'s partial sums and tree,
/// so each equals [`dot`] to the bit.
#[inline(always)]
fn dot_pair(a: &[f64], b: &[f64], q: &[f64]) -> (f64, f64) {
    let n = a.len().min(b.len()).min(q.len());
    let (a, b, q) = (&a[..n], &b[..n], &q[..n]);
    let mut sa = [0.0; DOT_LANES];
    let mut sb = [0.0; DOT_LANES];
    let whole = n / DOT_LANES * DOT_LANES;
    for ((x, y), z) in a[..whole]
        .chunks_exact(DOT_LANES)
        .zip(b[..whole].chunks_exact(DOT_LANES))
        .zip(q[..whole].chunks_exact(DOT_LANES))
    {
        for l in 0..DOT_LANES {
            sa[l] += x[l] * z[l];
            sb[l] += y[l] * z[l];
        }
    }
    for (l, ((x, y), z)) in a[whole..]
        .iter()
        .zip(&b[whole..])
        .zip(&q[whole..])
        .enumerate()
    {
        sa[l] += x * z;
        sb[l] += y * z;
    }
    (lane_tree(sa), lane_tree(sb))
}

/// The partial sums of a dot product added in [`dot`]'s fixed tree.
#[inline(always)]
fn lane_tree(mut sums: [f64; DOT_LANES]) -> f64 {
    let mut width = DOT_LANES;
    while width > 1 {
        width /= 2;
        for l in 0..width {
            sums[l] += sums[l + width];
        }
    }
    sums[0]
}

#[cfg(test)]
mod tests;
