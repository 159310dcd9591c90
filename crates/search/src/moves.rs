//! Trial moves: how basin hopping displaces the current minimum.
//!
//! Every move follows the seed paper's normalization: a raw Cartesian
//! displacement is divided by its largest absolute component and multiplied
//! by the step width dr, so that the largest Cartesian component of any move
//! is dr Å. Fixed atoms never move. All randomness comes from the `rng`
//! argument, so one seeded generator reproduces a whole search.
//!
//! Curvilinear moves ([`CurvilinearMove`]) follow the paper's recipe: a
//! random subset of round(f × available) coordinates (at least one), each
//! scaled by a uniform factor in [−1, 1], is the step Δd; its first-order
//! Cartesian image B̃⁻¹Δd fixes the normalization factor dr / max|B̃⁻¹Δd|.
//! The `linear` realization applies that Cartesian displacement as it is
//! (the paper's code: constrained primitives hold to first order only); the
//! default `curvilinear` realization scales Δd by the same factor, reaches
//! d₀ + Δd by the iterative back-transformation and restores constrained
//! primitives by SHAKE, so they hold exactly. [`build_move`] makes any move
//! from [`MoveOptions`], the `[moves]` part of a search config.
//!
//! **Every step gives a trial.** At large step widths a drawn step Δd may
//! ask for coordinates that no geometry has (a bend through 180°, a bond
//! through zero length, a fold of the coordinate map). The move then draws
//! again from the same random stream — a new subset and new amplitudes —
//! up to [`MoveOptions::max_redraws`] times. When every draw fails, the
//! reachable part of the last one is taken ([`MoveOptions::shorten_last`]):
//! 90 % of the fraction of the step that the back-transformation reached
//! exactly before the wall, halved again up to three times, or for a failure
//! that reports no such fraction half the step, halved down to 1/256. Only when that fails too
//! is the move an error ([`MoveError::Exhausted`]). [`Trial::draws`] and
//! [`Trial::shortened`] say what happened; the draws come from the step's
//! generator, so a search and its resumption make the same moves.

use atoms::Structure;
use constraints::{ConstrainedSystem, Constraint, ConstraintError, CoordinateKind};
use dic::{DicError, DicOptions};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// Why a trial move could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MoveError {
    /// Every atom is fixed or the coordinate set is empty: nothing can move.
    #[error(
        "no free coordinates to move (all atoms fixed, a single free atom in DICs, or every coordinate constrained)"
    )]
    NoFreeCoordinates,
    /// The random displacement came out as exactly zero and cannot be normalized.
    #[error("the random displacement is zero and cannot be normalized to the step width")]
    ZeroDisplacement,
    /// The step width or fraction is outside its allowed range.
    #[error("invalid move setting: {0}")]
    InvalidSetting(String),
    /// The curvilinear coordinates could not be built (bad selection or
    /// constraint, incomplete subsystem, degenerate geometry).
    #[error("building the curvilinear coordinates: {0}")]
    Coordinates(ConstraintError),
    /// Converting the step to Cartesian coordinates failed (e.g. the
    /// back-transformation did not converge); no trial structure is made.
    #[error("{0}")]
    BackTransform(DicError),
    /// SHAKE could not restore the constrained primitives after the step.
    #[error("restoring the constraints: {0}")]
    Constraints(ConstraintError),
    /// No draw could be realized, nor the reachable part of the last one.
    #[error(
        "no realizable step in {draws} draw{}{}; the last: {last}",
        if *draws == 1 { "" } else { "s" },
        if *shortened { ", nor a shortened one" } else { "" }
    )]
    Exhausted {
        /// Draws made.
        draws: usize,
        /// Shortened forms of the last draw were tried too.
        shortened: bool,
        /// Why the last draw (or its shortened form) could not be realized.
        last: Box<MoveError>,
    },
}

// Wrapped errors are part of the message, not a `source()`: a search log
// printing `{error}` shows the reason, and anyhow chains show it once.
impl From<ConstraintError> for MoveError {
    fn from(error: ConstraintError) -> Self {
        MoveError::Coordinates(error)
    }
}

impl MoveError {
    /// `true` when this particular random step could not be turned into a
    /// structure (too large to realize in curvilinear coordinates, or its
    /// constraints could not be restored): draw another step. `false` for
    /// errors of the settings, which every step would repeat.
    pub fn is_unrealizable(&self) -> bool {
        matches!(
            self,
            MoveError::ZeroDisplacement
                | MoveError::BackTransform(_)
                | MoveError::Constraints(_)
                | MoveError::Exhausted { .. }
        )
    }
}

/// A displaced structure, ready for local relaxation.
#[derive(Clone, Debug, PartialEq)]
pub struct Trial {
    /// The displaced structure.
    pub structure: Structure,
    /// The Cartesian displacement applied to each atom in Å (zero for fixed atoms).
    pub displacement: Vec<[f64; 3]>,
    /// Random steps drawn to make this trial (1 when the first was realized).
    pub draws: usize,
    /// The fraction of the last draw's step that was applied, when every
    /// draw was unrealizable and its reachable part was taken; `None` for a
    /// whole step.
    pub shortened: Option<f64>,
}

impl Trial {
    /// The largest absolute Cartesian component of the displacement, in Å.
    pub fn largest_component(&self) -> f64 {
        largest_component(&self.displacement)
    }
}

/// A way of generating trial structures from the current one.
pub trait TrialMove: Send {
    /// Short name for logs and `steps.jsonl`, e.g. `"cartesian"`.
    fn name(&self) -> &str;

    /// A trial structure displaced from `current`, drawing randomness from `rng`.
    fn propose(&mut self, current: &Structure, rng: &mut dyn Rng) -> Result<Trial, MoveError>;
}

/// The largest absolute component of a per-atom displacement, in Å.
pub fn largest_component(displacement: &[[f64; 3]]) -> f64 {
    displacement
        .iter()
        .flat_map(|d| d.iter())
        .fold(0.0_f64, |largest, x| largest.max(x.abs()))
}

/// The factor that scales `displacement` so its largest absolute Cartesian
/// component equals `step_width` (the seed paper's normalization).
pub fn normalization_factor(displacement: &[[f64; 3]], step_width: f64) -> Result<f64, MoveError> {
    let largest = largest_component(displacement);
    if largest > 0.0 && largest.is_finite() {
        Ok(step_width / largest)
    } else {
        Err(MoveError::ZeroDisplacement)
    }
}

/// Check a step width dr (Å, positive and finite).
pub fn check_step_width(step_width: f64) -> Result<(), MoveError> {
    if step_width.is_finite() && step_width > 0.0 {
        Ok(())
    } else {
        Err(MoveError::InvalidSetting(format!(
            "step width must be a positive number of Å, got {step_width}"
        )))
    }
}

/// Random Cartesian moves: every free x, y, z drawn uniformly from [−1, 1],
/// then normalized to the step width.
#[derive(Clone, Debug, PartialEq)]
pub struct CartesianMove {
    /// Step width dr in Å: the largest Cartesian component of every move.
    pub step_width: f64,
}

impl CartesianMove {
    /// A Cartesian move with step width `step_width` Å.
    pub fn new(step_width: f64) -> Result<Self, MoveError> {
        check_step_width(step_width)?;
        Ok(Self { step_width })
    }
}

impl TrialMove for CartesianMove {
    fn name(&self) -> &str {
        "cartesian"
    }

    fn propose(&mut self, current: &Structure, rng: &mut dyn Rng) -> Result<Trial, MoveError> {
        if current.fixed.iter().all(|&fixed| fixed) {
            return Err(MoveError::NoFreeCoordinates);
        }
        let mut displacement: Vec<[f64; 3]> = current
            .fixed
            .iter()
            .map(|&fixed| {
                if fixed {
                    [0.0; 3]
                } else {
                    std::array::from_fn(|_| rng.random_range(-1.0..=1.0))
                }
            })
            .collect();
        let factor = normalization_factor(&displacement, self.step_width)?;
        let mut structure = current.clone();
        for (position, d) in structure.positions.iter_mut().zip(displacement.iter_mut()) {
            for k in 0..3 {
                d[k] *= factor;
                position[k] += d[k];
            }
        }
        Ok(Trial {
            structure,
            displacement,
            draws: 1,
            shortened: None,
        })
    }
}

/// Which coordinates a move displaces.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MoveCoordinates {
    /// Random Cartesian displacements of every free atom.
    Cartesian,
    /// Delocalized internal coordinates of all free atoms (default).
    #[default]
    Dic,
    /// Complete DICs: subsystem translations, rotations and DICs, plus
    /// Cartesian coordinates of free atoms in no subsystem.
    Cdic,
}

impl MoveCoordinates {
    /// The name used in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            MoveCoordinates::Cartesian => "cartesian",
            MoveCoordinates::Dic => "dic",
            MoveCoordinates::Cdic => "cdic",
        }
    }
}

/// How a curvilinear step becomes a Cartesian one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Realization {
    /// Iterative back-transformation to d₀ + Δd, then SHAKE (default).
    #[default]
    Curvilinear,
    /// The first-order Cartesian displacement B̃⁻¹Δd, applied as it is.
    Linear,
}

impl Realization {
    /// The name used in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Realization::Curvilinear => "curvilinear",
            Realization::Linear => "linear",
        }
    }
}

/// Settings of a trial move (the `[moves]` table of a search config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MoveOptions {
    /// Coordinates to move in (default `dic`).
    pub coords: MoveCoordinates,
    /// Fraction f of the available curvilinear coordinates displaced per
    /// move, in (0, 1] (default 0.25; at least one coordinate moves).
    pub fraction: f64,
    /// Step width dr in Å: the largest Cartesian component of the
    /// (first-order) displacement (default 1.0).
    pub step_width: f64,
    /// Constraints (`stretches`, `bends`, `torsions`, `stretch:I-J`,
    /// `translations`, `rotations`, `atoms:SEL`, …; default none).
    pub constrain: Vec<Constraint>,
    /// Subsystem selections for CDICs (`tag:0`, …, the grammar of
    /// [`atoms::selection`]; default: every connected
    /// fragment of free atoms).
    pub subsystems: Vec<atoms::Selection>,
    /// How a curvilinear step is realized (default `curvilinear`).
    pub realize: Realization,
    /// Keep the coordinates built from the first structure for every move
    /// instead of rebuilding them from each current structure, as the
    /// paper does (default false). Only for structures that stay unwrapped:
    /// primitives refer to the periodic images chosen when they were built.
    pub reuse_basis: bool,
    /// Further random steps drawn when a drawn curvilinear step cannot be
    /// realized, before its reachable part is taken (default
    /// [`DEFAULT_MAX_REDRAWS`]; 0: one draw only).
    pub max_redraws: usize,
    /// When every draw is unrealizable, apply the reachable part of the last
    /// one instead of failing the step (default true).
    pub shorten_last: bool,
}

/// The continuation's smallest part of a step in trial moves (see
/// `dic::BackTransformOptions::min_portion`).
pub const MOVE_MIN_PORTION: f64 = 1.0 / 16.0;

/// Redraws allowed by default: measured on retinoic acid (constrained DIC
/// 25 %, dr 2.5) and CH4/Ag(111) (constrained CDIC), where more than 99 %
/// of the steps are realized within this many draws (BENCHMARKS.md).
pub const DEFAULT_MAX_REDRAWS: usize = 20;

impl Default for MoveOptions {
    fn default() -> Self {
        Self {
            coords: MoveCoordinates::Dic,
            fraction: 0.25,
            step_width: 1.0,
            constrain: Vec::new(),
            subsystems: Vec::new(),
            realize: Realization::Curvilinear,
            reuse_basis: false,
            max_redraws: DEFAULT_MAX_REDRAWS,
            shorten_last: true,
        }
    }
}

impl MoveOptions {
    /// Check ranges and combinations.
    pub fn validate(&self) -> Result<(), MoveError> {
        check_step_width(self.step_width)?;
        if !(self.fraction.is_finite() && self.fraction > 0.0 && self.fraction <= 1.0) {
            return Err(MoveError::InvalidSetting(format!(
                "fraction must be in (0, 1], got {}",
                self.fraction
            )));
        }
        if self.coords != MoveCoordinates::Cdic && !self.subsystems.is_empty() {
            return Err(MoveError::InvalidSetting(format!(
                "subsystems need coords = cdic (coords is {})",
                self.coords.name()
            )));
        }
        if self.coords == MoveCoordinates::Cartesian {
            for constraint in &self.constrain {
                if !matches!(constraint, Constraint::Atoms(_)) {
                    return Err(MoveError::InvalidSetting(format!(
                        "constraint `{constraint}` needs curvilinear coordinates (coords = dic or cdic); \
                         Cartesian moves take only atoms:SEL"
                    )));
                }
            }
        }
        Ok(())
    }
}

/// The trial move described by `options`, checked against `reference` (the
/// starting structure): selections, constraints and subsystems are resolved
/// now, so a bad option is an error before the search starts.
pub fn build_move(
    options: &MoveOptions,
    reference: &Structure,
) -> Result<Box<dyn TrialMove>, MoveError> {
    options.validate()?;
    match options.coords {
        MoveCoordinates::Cartesian => {
            let mut excluded = Vec::new();
            for constraint in &options.constrain {
                if let Constraint::Atoms(selection) = constraint {
                    excluded.extend(selection.indices(reference).map_err(|e| {
                        MoveError::Coordinates(ConstraintError::Parse {
                            text: constraint.to_string(),
                            reason: e.reason(),
                        })
                    })?);
                }
            }
            excluded.sort_unstable();
            excluded.dedup();
            let movable = (0..reference.len())
                .any(|i| !reference.fixed[i] && excluded.binary_search(&i).is_err());
            if !movable {
                return Err(MoveError::NoFreeCoordinates);
            }
            Ok(Box::new(ExcludingAtoms {
                inner: CartesianMove::new(options.step_width)?,
                excluded,
            }))
        }
        MoveCoordinates::Dic | MoveCoordinates::Cdic => {
            Ok(Box::new(CurvilinearMove::new(options.clone(), reference)?))
        }
    }
}

/// A Cartesian move that leaves some free atoms in place (`atoms:SEL`).
struct ExcludingAtoms {
    inner: CartesianMove,
    excluded: Vec<usize>,
}

impl TrialMove for ExcludingAtoms {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn propose(&mut self, current: &Structure, rng: &mut dyn Rng) -> Result<Trial, MoveError> {
        if self.excluded.is_empty() {
            return self.inner.propose(current, rng);
        }
        let mut masked = current.clone();
        for &a in &self.excluded {
            if let Some(f) = masked.fixed.get_mut(a) {
                *f = true;
            }
        }
        let mut trial = self.inner.propose(&masked, rng)?;
        trial.structure.fixed = current.fixed.clone();
        Ok(trial)
    }
}

/// A trial move in DICs or CDICs (see the module documentation).
#[derive(Clone, Debug)]
pub struct CurvilinearMove {
    options: MoveOptions,
    dic: DicOptions,
    cached: Option<(Structure, ConstrainedSystem)>,
}

impl CurvilinearMove {
    /// A curvilinear move with `options`; the coordinates of `reference` are
    /// built now (and reused while the current structure is `reference`).
    pub fn new(options: MoveOptions, reference: &Structure) -> Result<Self, MoveError> {
        options.validate()?;
        if options.coords == MoveCoordinates::Cartesian {
            return Err(MoveError::InvalidSetting(
                "a curvilinear move needs coords = dic or cdic".into(),
            ));
        }
        let mut dic = DicOptions::default();
        // A draw that runs into a wall is drawn again, so the wall need not
        // be located to 1/1024 of the step: 1/16 finds it in a third of the
        // Newton solves (BENCHMARKS.md, moves) and still gives the reached
        // fraction that a shortened last draw uses.
        dic.back_transform.min_portion = MOVE_MIN_PORTION;
        let mut mover = Self {
            options,
            dic,
            cached: None,
        };
        let system = mover.build(reference)?;
        // Refused now rather than in every step: with no coordinate to
        // displace (all atoms fixed, one free atom in DICs, everything
        // constrained) a search would only record failed steps.
        if system.available().is_empty() {
            return Err(MoveError::NoFreeCoordinates);
        }
        mover.cached = Some((reference.clone(), system));
        Ok(mover)
    }

    /// The options of this move.
    pub fn options(&self) -> &MoveOptions {
        &self.options
    }

    fn build(&self, structure: &Structure) -> Result<ConstrainedSystem, MoveError> {
        let kind = match self.options.coords {
            MoveCoordinates::Cdic => CoordinateKind::Cdic,
            _ => CoordinateKind::Dic,
        };
        Ok(ConstrainedSystem::build(
            structure,
            kind,
            &self.options.subsystems,
            &self.options.constrain,
            &self.dic,
        )?)
    }

    /// Make the cached coordinate system the one for a move from `current`.
    fn prepare(&mut self, current: &Structure) -> Result<(), MoveError> {
        if let Some((structure, _)) = &self.cached {
            let same_atoms =
                structure.numbers == current.numbers && structure.fixed == current.fixed;
            if same_atoms && (self.options.reuse_basis || structure.positions == current.positions)
            {
                return Ok(());
            }
        }
        let system = self.build(current)?;
        self.cached = Some((current.clone(), system));
        Ok(())
    }

    /// The random coordinate step Δd (before normalization) and the
    /// coordinates it moves, drawn from `rng`.
    fn draw_step(
        &self,
        system: &ConstrainedSystem,
        rng: &mut dyn Rng,
    ) -> Result<Vec<f64>, MoveError> {
        let mut pool = system.available();
        if pool.is_empty() {
            return Err(MoveError::NoFreeCoordinates);
        }
        let count =
            ((self.options.fraction * pool.len() as f64).round() as usize).clamp(1, pool.len());
        let mut delta = vec![0.0; system.system().len()];
        // Partial Fisher-Yates: the first `count` entries become the subset.
        for i in 0..count {
            let j = rng.random_range(i..pool.len());
            pool.swap(i, j);
            delta[pool[i]] = rng.random_range(-1.0..=1.0);
        }
        Ok(delta)
    }
}

/// A drawn coordinate step Δd normalized to the step width, with its
/// first-order Cartesian image B̃⁻¹Δd (Å), which the normalization needs and
/// the linear realization applies.
struct Step {
    delta: Vec<f64>,
    linear: Vec<[f64; 3]>,
}

impl Step {
    /// This step times `fraction` (a shortened step).
    fn scaled(&self, fraction: f64) -> Self {
        Self {
            delta: self.delta.iter().map(|x| fraction * x).collect(),
            linear: self
                .linear
                .iter()
                .map(|d| d.map(|x| fraction * x))
                .collect(),
        }
    }
}

impl CurvilinearMove {
    /// The trial for `step`, realized as the options say.
    fn realize(
        &self,
        system: &ConstrainedSystem,
        current: &Structure,
        linearization: &dic::Linearization,
        step: &Step,
    ) -> Result<Trial, MoveError> {
        let coordinates = system.system();
        let mut structure = current.clone();
        let displacement: Vec<[f64; 3]> = match self.options.realize {
            Realization::Linear => {
                for (p, d) in structure.positions.iter_mut().zip(&step.linear) {
                    for k in 0..3 {
                        p[k] += d[k];
                    }
                }
                step.linear.clone()
            }
            Realization::Curvilinear => {
                let result = coordinates
                    .back_transform_linearized(current, &step.delta, linearization)
                    .map_err(MoveError::BackTransform)?;
                structure.positions = result.structure.positions;
                system
                    .shake(current, &mut structure)
                    .map_err(MoveError::Constraints)?;
                structure
                    .positions
                    .iter()
                    .zip(&current.positions)
                    .map(|(p, q)| [p[0] - q[0], p[1] - q[1], p[2] - q[2]])
                    .collect()
            }
        };
        Ok(Trial {
            structure,
            displacement,
            draws: 1,
            shortened: None,
        })
    }

    /// A drawn step scaled by the paper's normalization: its first-order
    /// Cartesian image has largest component dr.
    fn normalized_step(
        &self,
        system: &ConstrainedSystem,
        linearization: &dic::Linearization,
        rng: &mut dyn Rng,
    ) -> Result<Step, MoveError> {
        let delta = self.draw_step(system, rng)?;
        let linear = system
            .system()
            .linear_step(linearization, &delta)
            .map_err(MoveError::BackTransform)?;
        let factor = normalization_factor(&linear, self.options.step_width)?;
        Ok(Step { linear, delta }.scaled(factor))
    }
}

/// The fractions of an unrealizable step to try, largest first: 90 % of
/// what the back-transformation reached before the wall, halved up to three
/// times; without a reached fraction (the wall lies within the
/// continuation's first part), one half down to 1/256.
fn shortened_fractions(error: &MoveError) -> Vec<f64> {
    match error {
        MoveError::BackTransform(DicError::Unreachable { reached, .. }) if *reached > 0.0 => {
            (0..4).map(|k| 0.9 * reached / f64::from(1 << k)).collect()
        }
        _ => (1..=8).map(|k| 1.0 / f64::from(1 << k)).collect(),
    }
}

impl TrialMove for CurvilinearMove {
    fn name(&self) -> &str {
        self.options.coords.name()
    }

    fn propose(&mut self, current: &Structure, rng: &mut dyn Rng) -> Result<Trial, MoveError> {
        self.prepare(current)?;
        let Some((_, system)) = &self.cached else {
            return Err(MoveError::NoFreeCoordinates);
        };
        let linearization = system
            .system()
            .linearize(current)
            .map_err(MoveError::BackTransform)?;
        let draws = self.options.max_redraws + 1;
        let mut error = MoveError::ZeroDisplacement;
        let mut last_step: Option<Step> = None;
        for draw in 1..=draws {
            let step = match self.normalized_step(system, &linearization, rng) {
                Ok(step) => step,
                Err(e) if e.is_unrealizable() => {
                    (error, last_step) = (e, None);
                    continue;
                }
                Err(e) => return Err(e),
            };
            match self.realize(system, current, &linearization, &step) {
                Ok(trial) => {
                    return Ok(Trial {
                        draws: draw,
                        ..trial
                    });
                }
                Err(e) if e.is_unrealizable() => (error, last_step) = (e, Some(step)),
                Err(e) => return Err(e),
            }
        }
        if draws == 1 && !self.options.shorten_last {
            // One draw and nothing else tried: its own error says it all.
            return Err(error);
        }
        let shorten = last_step.filter(|_| self.options.shorten_last);
        let shortened = shorten.is_some();
        if let Some(step) = shorten {
            for fraction in shortened_fractions(&error) {
                match self.realize(system, current, &linearization, &step.scaled(fraction)) {
                    Ok(trial) => {
                        return Ok(Trial {
                            draws,
                            shortened: Some(fraction),
                            ..trial
                        });
                    }
                    Err(e) if e.is_unrealizable() => error = e,
                    Err(e) => return Err(e),
                }
            }
        }
        Err(MoveError::Exhausted {
            draws,
            shortened,
            last: Box::new(error),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::Xoshiro256PlusPlus;

    fn water_on_fixed_atom() -> Structure {
        let mut s = Structure::new(
            vec![8, 1, 1, 79],
            vec![
                [0.0, 0.0, 3.0],
                [0.76, 0.59, 3.0],
                [-0.76, 0.59, 3.0],
                [0.0, 0.0, 0.0],
            ],
        );
        s.fixed[3] = true;
        s
    }

    #[test]
    fn cartesian_move_is_normalized_and_leaves_fixed_atoms() -> Result<(), MoveError> {
        let start = water_on_fixed_atom();
        let mut mover = CartesianMove::new(0.4)?;
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        for _ in 0..50 {
            let trial = mover.propose(&start, &mut rng)?;
            assert!((trial.largest_component() - 0.4).abs() < 1e-12);
            assert_eq!(trial.structure.positions[3], start.positions[3]);
            for (i, (p, q)) in trial
                .structure
                .positions
                .iter()
                .zip(&start.positions)
                .enumerate()
            {
                for k in 0..3 {
                    assert!((p[k] - q[k] - trial.displacement[i][k]).abs() < 1e-15);
                }
            }
        }
        Ok(())
    }

    #[test]
    fn same_seed_gives_the_same_move() -> Result<(), MoveError> {
        let start = water_on_fixed_atom();
        let mut mover = CartesianMove::new(1.0)?;
        let a = mover.propose(&start, &mut Xoshiro256PlusPlus::seed_from_u64(42))?;
        let b = mover.propose(&start, &mut Xoshiro256PlusPlus::seed_from_u64(42))?;
        let c = mover.propose(&start, &mut Xoshiro256PlusPlus::seed_from_u64(43))?;
        assert_eq!(a, b);
        assert_ne!(a, c);
        Ok(())
    }

    #[test]
    fn a_move_with_nothing_to_displace_is_refused_at_setup() {
        let mut fixed = water_on_fixed_atom();
        fixed.fixed = vec![true; 4];
        let single = Structure::new(vec![18], vec![[0.0; 3]]);
        for coords in [
            MoveCoordinates::Cartesian,
            MoveCoordinates::Dic,
            MoveCoordinates::Cdic,
        ] {
            let options = MoveOptions {
                coords,
                ..MoveOptions::default()
            };
            assert_eq!(
                build_move(&options, &fixed).err(),
                Some(MoveError::NoFreeCoordinates),
                "{coords:?}"
            );
        }
        let dic = MoveOptions {
            coords: MoveCoordinates::Dic,
            ..MoveOptions::default()
        };
        assert_eq!(
            build_move(&dic, &single).err(),
            Some(MoveError::NoFreeCoordinates)
        );
        // One atom still translates.
        let cdic = MoveOptions {
            coords: MoveCoordinates::Cdic,
            ..MoveOptions::default()
        };
        assert!(build_move(&cdic, &single).is_ok());
    }

    #[test]
    fn all_fixed_and_bad_step_width_are_errors() {
        let mut start = water_on_fixed_atom();
        start.fixed = vec![true; 4];
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        assert_eq!(
            CartesianMove { step_width: 0.4 }.propose(&start, &mut rng),
            Err(MoveError::NoFreeCoordinates)
        );
        assert!(CartesianMove::new(0.0).is_err());
        assert!(CartesianMove::new(f64::NAN).is_err());
    }
}
