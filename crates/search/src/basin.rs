//! The basin-hopping loop: displace, check, relax, classify, accept or reject, record.
//!
//! [`Search`] holds the state of all walkers, the minima store and the
//! running totals; [`Search::run`] advances it step by step and reports to
//! [`Observer`]s. Acceptance is Metropolis with k_B·T against either the
//! walker's lowest energy found (the seed paper's rule) or its current
//! minimum (classic basin hopping); an accepted minimum becomes the walker's
//! next starting point.
//!
//! **Determinism.** Step k of walker w draws only from `step_rng(seed, w, k)`,
//! and a walker's next step depends only on its own chain (its current and
//! lowest minimum: the trial, the relaxation and the Metropolis decision),
//! never on the store, which only assigns ids and counts visits. So with
//! several walkers each runs its chain on its own thread, up to
//! [`RUN_AHEAD`] steps ahead of the merge, and hands its finished steps
//! through a bounded channel to the calling thread, which merges them into
//! the one minima store in the fixed global order (global step g is walker
//! (g − 1) mod K's), round by round. Thread timing therefore never changes a
//! result, and the merged state after any round (the checkpoint) is all a
//! resumed run needs to continue exactly: the steps a walker had computed
//! beyond it are computed again, identically.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, sync_channel};
use std::time::Instant;

use atoms::Structure;
use potentials::Potential;
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::faults::DEFAULT_MAX_ENGINE_FAILURES;
use crate::moves::TrialMove;
use crate::observe::{Observer, ObserverError};
use crate::rng::step_rng;
use minima::classify::{Classification, ClassifyError, Molecules};
use minima::store::{
    Comparer, DuplicateOptions, MinimaStore, Minimum, StoreError, relax_polished,
    relax_polished_begun,
};
use relax::{OptimizerKind, RelaxError, RelaxOptions};

/// Why a search cannot go on.
#[derive(Debug, thiserror::Error)]
pub enum SearchError {
    /// The starting structure could not be relaxed.
    #[error("relaxing the starting structure: {0}")]
    Start(RelaxError),
    /// Setting the search up from the start (its relaxation by the model,
    /// its classification) panicked, with this message: there is no step
    /// whose failure it could be ([`crate::faults`]), so the search ends.
    #[error("relaxing the starting structure: panic: {0}")]
    StartPanicked(String),
    /// Molecules could not be classified.
    #[error("dissociation check: {0}")]
    Classify(ClassifyError),
    /// The minima store failed.
    #[error("minima store: {0}")]
    Store(StoreError),
    /// An observer failed (e.g. an output file could not be written).
    #[error("{0}")]
    Observer(ObserverError),
    /// The settings or the checkpoint do not fit together.
    #[error("{0}")]
    Settings(String),
    /// The model's engine is unavailable (see [`EngineUnavailable`]).
    #[error("{0}")]
    Engine(EngineUnavailable),
    /// The model's worker process died in this many steps in a row (the
    /// outputs and checkpoint are written first, so the search can resume).
    #[error(
        "the model's worker process died in {count} consecutive steps (limit max_worker_deaths = {limit}); last: {last}"
    )]
    WorkerDeaths {
        /// Consecutive steps whose worker died.
        count: u32,
        /// The limit that was reached.
        limit: u32,
        /// The last step's reason.
        last: String,
    },
    /// The model failed (an error, NaN, a panic) in this many steps in a
    /// row (the outputs and checkpoint are written first, so the search can
    /// resume); see [`crate::faults`].
    #[error(
        "the model failed in {count} consecutive steps (limit max_engine_failures = {limit}); the search stopped after writing its checkpoint: fix the engine, then continue with --resume; last error: {last}"
    )]
    EngineFailures {
        /// Consecutive steps whose model failed.
        count: u32,
        /// The limit that was reached.
        limit: u32,
        /// The last step's error.
        last: String,
    },
}

// Wrapped errors are part of the message, not a `source()`, so a chain
// printed with `{:#}` says each thing once (one policy in every crate).
impl From<ClassifyError> for SearchError {
    fn from(error: ClassifyError) -> Self {
        SearchError::Classify(error)
    }
}

impl From<EngineUnavailable> for SearchError {
    fn from(error: EngineUnavailable) -> Self {
        SearchError::Engine(error)
    }
}

impl From<StoreError> for SearchError {
    fn from(error: StoreError) -> Self {
        SearchError::Store(error)
    }
}
/// The model's engine is unavailable (no i-PI client connected within the
/// timeout); the outputs and checkpoint are written first, without the
/// round that met it, so `--resume` continues exactly.
#[derive(Debug, thiserror::Error)]
#[error(
    "{0}; the search stopped after writing its checkpoint: start the engine, then continue with --resume"
)]
pub struct EngineUnavailable(pub String);

/// Consecutive worker deaths after which a search stops, unless set otherwise.
pub const DEFAULT_MAX_WORKER_DEATHS: u32 = 5;

/// Against which energy the Metropolis criterion compares a new minimum.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Acceptance {
    /// The lowest energy found so far by the walker (the seed paper's rule).
    #[default]
    Lowest,
    /// The walker's current minimum (classic basin hopping, Wales & Doye 1997).
    Current,
}

/// What the search does with a displaced trial that broke no molecular bond
/// but brought two molecule atoms into a new bonding contact.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NewContacts {
    /// Reject it before relaxation, as a dissociation.
    Reject,
    /// Relax it; the relaxed minimum is classified as any other (the
    /// default: on retinoic acid it finds 3.4× the distinct minima per
    /// gradient evaluation, BENCHMARKS.md "defaults").
    #[default]
    Relax,
}

impl NewContacts {
    /// What a checkpoint written before the key existed did: it rejected them.
    fn before_the_key() -> Self {
        NewContacts::Reject
    }
}

/// Which displaced trials the dissociation check rejects before relaxation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Dissociation {
    /// A trial with a broken molecular bond (or, with `new_contacts =
    /// "reject"`, a new contact) is dissociated.
    #[default]
    Bonds,
    /// Only a trial whose molecule's bond graph falls into fragments is
    /// dissociated (the rule the seed paper's analysis applied to minima); every other trial
    /// is relaxed, whatever bonds it broke or formed.
    Fragments,
}

/// The loop's settings (the `[search]` table, resolved).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BasinSettings {
    /// Steps over all walkers.
    pub steps: u64,
    /// Metropolis k_B·T in the model's energy unit.
    pub kt: f64,
    /// Against which energy new minima are compared.
    pub acceptance: Acceptance,
    /// Number of walkers.
    pub walkers: usize,
    /// Reject trials whose molecular bonds changed, before relaxing them.
    pub dissociation_check: bool,
    /// May a walker move to a dissociated minimum?
    pub accept_dissociated: bool,
    /// With the dissociation check on: reject or relax a trial whose only
    /// change is a new contact.
    #[serde(default = "NewContacts::before_the_key")]
    pub new_contacts: NewContacts,
    /// With the dissociation check on: what makes a trial dissociated.
    #[serde(default)]
    pub dissociation: Dissociation,
    /// The run's seed.
    pub seed: u64,
}

/// One walker's chain: where it is and the lowest minimum it has found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WalkerState {
    /// Walker index.
    pub index: usize,
    /// The current minimum's structure.
    pub current: Structure,
    /// Its energy.
    pub current_energy: f64,
    /// Its id in the store.
    pub current_id: usize,
    /// The lowest acceptable energy this walker has found.
    pub lowest_energy: f64,
    /// That minimum's id.
    pub lowest_id: usize,
    /// Steps this walker has made.
    pub steps: u64,
    /// Steps it accepted.
    pub accepted: u64,
}

/// Running totals over all walkers.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Totals {
    /// Steps made (the start not counted).
    pub steps: u64,
    /// Steps whose minimum was accepted.
    pub accepted: u64,
    /// Trials rejected by the dissociation check before relaxation.
    pub rejected_before_relax: u64,
    /// Dissociated structures: trials rejected before relaxation plus dissociated minima.
    pub dissociated: u64,
    /// Relaxations that ended in the starting minimum (id 0).
    pub revisits_of_start: u64,
    /// Relaxations run (the start included).
    pub relaxations: u64,
    /// Optimizer steps over all relaxations.
    pub relax_steps: u64,
    /// Energy evaluations over all relaxations.
    pub energy_evaluations: u64,
    /// Steps lost to a failed move or relaxation, or an unconverged relaxation.
    pub failed: u64,
    /// Steps whose trial move needed more than one random draw.
    #[serde(default)]
    pub redrawn_moves: u64,
    /// Random draws beyond the first, over all steps.
    #[serde(default)]
    pub redraws: u64,
    /// Steps whose trial move is the reachable part of its last draw.
    #[serde(default)]
    pub shortened_moves: u64,
    /// Displaced trials (checked before relaxation) with a molecular bond broken.
    #[serde(default)]
    pub broken_bonds: u64,
    /// Displaced trials with no bond broken but a new contact between molecule atoms.
    #[serde(default)]
    pub new_contacts: u64,
    /// Wall time of the trial moves in seconds (a timing field).
    #[serde(default)]
    pub move_seconds: f64,
    /// Relaxations that restarted with the fallback optimizer (whether it
    /// then converged or not); 0 in checkpoints written before it existed.
    #[serde(default)]
    pub relax_fallbacks: u64,
}

/// What one step did: a line of `steps.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Global step (0 is the start's relaxation).
    pub step: u64,
    /// The walker that made it.
    pub walker: usize,
    /// The trial move's name (`start` for step 0).
    #[serde(rename = "move")]
    pub move_kind: String,
    /// Energy of the relaxed trial (null when not relaxed).
    pub trial_energy: Option<f64>,
    /// The walker moved to this minimum.
    pub accepted: bool,
    /// Molecules intact after relaxation (null when not relaxed).
    pub intact: Option<bool>,
    /// Dissociated: rejected before relaxation, or a dissociated minimum.
    pub dissociated: bool,
    /// Rejected by the dissociation check without relaxing.
    pub rejected_before_relax: bool,
    /// Molecular fragments of the trial (relaxed, or as displaced when rejected early).
    pub fragments: Vec<String>,
    /// Random draws the trial move took (1: the first was realized; 0 for the start).
    #[serde(default)]
    pub draws: usize,
    /// Fraction of the last draw's step applied when no draw was realizable (null: whole step).
    #[serde(default)]
    pub shortened: Option<f64>,
    /// Molecular bonds broken in the displaced trial (before relaxation; 0 without the check).
    #[serde(default)]
    pub broken_bonds: usize,
    /// New contacts between molecule atoms in the displaced trial (before relaxation).
    #[serde(default)]
    pub new_contacts: usize,
    /// Optimizer steps (of both attempts when the fallback optimizer ran).
    pub relax_steps: usize,
    /// Energy evaluations (of both attempts when the fallback optimizer ran).
    pub energy_evaluations: usize,
    /// The fallback optimizer the relaxation restarted with after the chosen
    /// one failed (null: not needed); `error` says when it failed too.
    #[serde(default)]
    pub relax_fallback: Option<OptimizerKind>,
    /// The minimum's id in the store (null when not relaxed).
    pub minimum: Option<usize>,
    /// The minimum was new.
    pub new_minimum: bool,
    /// Why the step failed, if it did.
    pub error: Option<String>,
    /// Wall time of the step in seconds (a timing field: differs between runs).
    pub seconds: f64,
    /// Wall time of the trial move alone (all its draws) in seconds (a timing field).
    #[serde(default)]
    pub move_seconds: f64,
}

/// Totals of a search: `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Steps made.
    pub steps: u64,
    /// Accepted steps.
    pub accepted: u64,
    /// Accepted / steps.
    pub acceptance_ratio: f64,
    /// Trials rejected before relaxation.
    pub rejected_before_relax: u64,
    /// Dissociated structures (early rejections plus dissociated minima).
    pub dissociated: u64,
    /// Relaxations that ended in the starting minimum.
    pub revisits_of_start: u64,
    /// Unique minima, the start included.
    pub unique_minima: usize,
    /// Unique minima with intact molecules.
    pub unique_intact_minima: usize,
    /// Lowest energy found (eV, or ε).
    pub lowest_energy: f64,
    /// Id of the lowest minimum.
    pub lowest_minimum: usize,
    /// Mean optimizer steps per relaxation.
    pub mean_relax_steps: f64,
    /// Energy evaluations over the whole search.
    pub energy_evaluations: u64,
    /// Steps that produced no relaxed minimum for a reason other than the
    /// dissociation check (a move not realizable even shortened, a failed or
    /// unconverged relaxation).
    pub failed_steps: u64,
    /// Steps whose trial move needed more than one random draw.
    pub redrawn_moves: u64,
    /// Random draws beyond the first, over all steps.
    pub redraws: u64,
    /// Steps whose trial move is the reachable part of its last draw.
    pub shortened_moves: u64,
    /// Displaced trials with a molecular bond broken (rejected before relaxation).
    pub broken_bonds: u64,
    /// Displaced trials with only a new contact (rejected, or relaxed with `new_contacts = "relax"`).
    pub new_contacts: u64,
    /// Number of walkers.
    pub walkers: usize,
    /// The seed.
    pub seed: u64,
    /// Wall time in seconds over all runs of this search (a timing field).
    pub wall_seconds: f64,
    /// Wall time of the trial moves (all draws) over all runs, in seconds (a timing field).
    pub move_seconds: f64,
    /// The model's engine counters, if it has any (the i-PI server's
    /// clients, evaluations per client, reconnects, requeues; this run only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engine: Option<serde_json::Value>,
    /// Relaxations that restarted with the fallback optimizer (`[relax] fallback`).
    #[serde(default)]
    pub relax_fallbacks: u64,
    /// Set when this run was asked to resume but found no checkpoint, so it
    /// started from the beginning: why (this run only; absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resume_skipped: Option<crate::output::NothingToResume>,
}

/// Everything needed to continue a search: `checkpoint.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Format version.
    pub format: u32,
    /// The caller's description of the run (e.g. the resolved config), checked on resume.
    pub context: serde_json::Value,
    /// The structure the molecules' reference bonds come from.
    pub reference: Structure,
    /// The loop's settings.
    pub settings: BasinSettings,
    /// Duplicate detection settings.
    pub duplicates: DuplicateOptions,
    /// Global steps completed.
    pub steps_done: u64,
    /// The walkers.
    pub walkers: Vec<WalkerState>,
    /// The unique minima by id (in `checkpoint.json` of format 2 left out:
    /// they are in `minima.jsonl`, see `minima_log`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub minima: Vec<Minimum>,
    /// Format 2: how many lines of `minima.jsonl` hold the minima, and their
    /// visit counts (the one thing about a minimum that changes once it is
    /// stored); `None` when `minima` holds them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub minima_log: Option<crate::output::MinimaLog>,
    /// The totals.
    pub totals: Totals,
    /// Wall seconds spent so far (a timing field).
    pub elapsed_seconds: f64,
    /// Steps in a row, up to the last one done, whose model worker died
    /// (see [`Search::set_max_worker_deaths`]); 0 in checkpoints written
    /// before it was recorded.
    #[serde(default)]
    pub worker_deaths: u32,
    /// Steps in a row, up to the last one done, whose model failed (see
    /// [`Search::set_max_engine_failures`]); 0 in checkpoints written
    /// before it was recorded.
    #[serde(default)]
    pub engine_failures: u32,
}

/// Refuse a checkpoint whose walkers or structures are not usable as they
/// are: the walkers numbered 0, 1, … in order (a step's outcome finds its
/// walker by this number) and at stored minima, and each structure (the
/// reference, the walkers', the minima's) valid, with the reference's atoms.
fn check_walkers_and_structures(checkpoint: &Checkpoint) -> Result<(), SearchError> {
    if let Some((k, w)) = checkpoint
        .walkers
        .iter()
        .enumerate()
        .find(|(k, w)| w.index != *k)
    {
        return Err(SearchError::Settings(format!(
            "the checkpoint's walker {k} is numbered {}",
            w.index
        )));
    }
    let atoms = &checkpoint.reference.numbers;
    let named = std::iter::once(("reference structure".to_string(), &checkpoint.reference))
        .chain(
            checkpoint
                .walkers
                .iter()
                .map(|w| (format!("walker {}'s structure", w.index), &w.current)),
        )
        .chain(
            checkpoint
                .minima
                .iter()
                .enumerate()
                .map(|(k, m)| (format!("minimum {k}"), &m.structure)),
        );
    for (what, structure) in named {
        structure
            .validate()
            .map_err(|e| SearchError::Settings(format!("the checkpoint's {what}: {e}")))?;
        if &structure.numbers != atoms {
            return Err(SearchError::Settings(format!(
                "the checkpoint's {what} has other atoms than its reference"
            )));
        }
    }
    let stored = checkpoint.minima.len();
    for w in &checkpoint.walkers {
        if w.current_id >= stored || w.lowest_id >= stored {
            return Err(SearchError::Settings(format!(
                "the checkpoint's walker {} is at minimum {} (lowest {}) of {stored} stored",
                w.index, w.current_id, w.lowest_id
            )));
        }
    }
    Ok(())
}

/// What the parallel part of a step hands to the merge.
struct Outcome {
    walker: usize,
    /// The walker's decision on the relaxed minimum, made on its own chain.
    decision: Decision,
    move_kind: String,
    relaxed: Option<(Structure, f64, bool)>,
    classification: Option<Classification>,
    rejected_before_relax: bool,
    early_fragments: Vec<String>,
    draws: usize,
    shortened: Option<f64>,
    broken_bonds: usize,
    new_contacts: usize,
    relax_steps: usize,
    evaluations: usize,
    /// The fallback optimizer, when the relaxation restarted with it.
    fallback: Option<OptimizerKind>,
    error: Option<String>,
    /// The model's worker process died during this step.
    worker_died: bool,
    /// The model failed (an error, NaN) or the step panicked.
    engine_failed: bool,
    /// The model's engine is unavailable: the round is not concluded.
    stop: Option<String>,
    seconds: f64,
    move_seconds: f64,
}

/// The immutable parts every walker's thread reads.
struct Shared<'a> {
    potential: &'a dyn Potential,
    relax: &'a RelaxOptions,
    molecules: &'a Molecules,
    settings: &'a BasinSettings,
    polish_fmax: f64,
}

impl Shared<'_> {
    /// Walker `walker`'s step; a panic in it fails the step alone
    /// ([`crate::faults`]): nothing of it is kept but the record.
    fn trial(&self, walker: &WalkerState, mover: &mut dyn TrialMove) -> Outcome {
        let started = Instant::now();
        crate::faults::catch_panic(|| self.trial_unguarded(walker, &mut *mover)).unwrap_or_else(
            |message| {
                let mut outcome = Outcome::new(walker.index, mover.name().to_string());
                outcome.error = Some(format!("panic: {message}"));
                outcome.engine_failed = true;
                outcome.seconds = started.elapsed().as_secs_f64();
                outcome
            },
        )
    }

    fn trial_unguarded(&self, walker: &WalkerState, mover: &mut dyn TrialMove) -> Outcome {
        let started = Instant::now();
        let mut rng = step_rng(self.settings.seed, walker.index, walker.steps + 1);
        let mut outcome = Outcome::new(walker.index, mover.name().to_string());
        let proposal = mover.propose(&walker.current, &mut rng);
        outcome.move_seconds = started.elapsed().as_secs_f64();
        match proposal {
            Err(error) => {
                if let crate::moves::MoveError::Exhausted { draws, .. } = &error {
                    outcome.draws = *draws;
                }
                outcome.error = Some(format!("trial move: {error}"));
            }
            Ok(trial) => {
                outcome.draws = trial.draws;
                outcome.shortened = trial.shortened;
                let early = if self.settings.dissociation_check {
                    match self.molecules.classify(&trial.structure) {
                        Ok(c) => Some(c),
                        Err(error) => {
                            outcome.error = Some(format!("dissociation check: {error}"));
                            None
                        }
                    }
                } else {
                    None
                };
                if let Some(c) = &early {
                    outcome.broken_bonds = c.broken.len();
                    outcome.new_contacts = c.formed.len();
                }
                let reject = early
                    .as_ref()
                    .is_some_and(|c| match self.settings.dissociation {
                        Dissociation::Bonds => {
                            !c.broken.is_empty()
                                || (!c.formed.is_empty()
                                    && self.settings.new_contacts == NewContacts::Reject)
                        }
                        // New contacts only join fragments, so the molecules
                        // fell apart exactly when there are more fragments than molecules.
                        Dissociation::Fragments => {
                            c.fragments.len() > self.molecules.groups().len()
                        }
                    });
                if let Some(c) = early.as_ref().filter(|_| reject) {
                    outcome.rejected_before_relax = true;
                    outcome.early_fragments = c.fragments.clone();
                } else if outcome.error.is_none() {
                    // A stateful model (xtb's GFN-FF topology) is set up at
                    // the minimum the trial was displaced from: the intact
                    // molecule its topology is meant for, not a torn trial.
                    self.potential.begin_relaxation(&walker.current);
                    match relax_polished_begun(
                        self.potential,
                        &trial.structure,
                        self.relax,
                        self.polish_fmax,
                    ) {
                        Err(error) => {
                            outcome.worker_died = error.is_worker_death();
                            outcome.engine_failed = error.is_engine_failure();
                            if let RelaxError::FallbackFailed { fallback, .. } = &error {
                                outcome.fallback = Some(*fallback);
                            }
                            if let RelaxError::Potential { error: source, .. } = &error
                                && source.stops_run()
                            {
                                outcome.stop = Some(source.to_string());
                            }
                            outcome.error = Some(format!("relaxation: {error}"));
                        }
                        Ok(relaxed) => {
                            outcome.relax_steps = relaxed.steps;
                            outcome.evaluations = relaxed.evaluations;
                            outcome.fallback = relaxed.fallback;
                            match self.molecules.classify(&relaxed.structure) {
                                Ok(c) => outcome.classification = Some(c),
                                Err(error) => {
                                    outcome.error = Some(format!("classification: {error}"))
                                }
                            }
                            if !relaxed.converged {
                                // Steps count both attempts when the fallback ran.
                                let after = relaxed.fallback.map_or_else(String::new, |kind| {
                                    format!(", both attempts: the fallback {kind} did not converge")
                                });
                                outcome.error = Some(format!(
                                    "relaxation not converged in {} steps (fmax {:.3e}{after})",
                                    relaxed.steps, relaxed.fmax
                                ));
                            }
                            outcome.relaxed =
                                Some((relaxed.structure, relaxed.energy, relaxed.converged));
                        }
                    }
                }
            }
        }
        // The Metropolis draw is always made, so the stream does not depend on the branch.
        let draw: f64 = rng.random();
        if let (Some((_, energy, true)), Some(classification), None) =
            (&outcome.relaxed, &outcome.classification, &outcome.error)
        {
            outcome.decision = Decision::new(self.settings, walker, *energy, classification, draw);
        }
        outcome.seconds = started.elapsed().as_secs_f64();
        outcome
    }

    /// Walker `walker`'s steps `walker.steps + 1 ..= walker.steps + count`
    /// on its own chain, each handed to `merge` (in order) as it is done.
    /// Stops early when `halt` is set or the merge has hung up.
    fn run_ahead(
        &self,
        mut walker: WalkerState,
        mover: &mut dyn TrialMove,
        count: u64,
        merge: std::sync::mpsc::SyncSender<Outcome>,
        halt: &AtomicBool,
    ) {
        for _ in 0..count {
            if halt.load(Ordering::Relaxed) {
                return;
            }
            let outcome = self.trial(&walker, mover);
            // The ids are the store's, known to the merge only: this copy of
            // the chain needs the structure and energies to go on.
            let energy = outcome.relaxed.as_ref().map_or(f64::NAN, |(_, e, _)| *e);
            walker.follow(outcome.decision, energy, usize::MAX, || {
                outcome.relaxed.as_ref().map(|(s, _, _)| s.clone())
            });
            if merge.send(outcome).is_err() {
                return;
            }
        }
    }
}

/// Most steps a walker computes ahead of the merge (the capacity of its
/// channel): enough to even out steps of unequal length, few enough that a
/// stop or a crash throws little work away.
pub const RUN_AHEAD: usize = 64;

/// A walker's decision on its step's relaxed minimum: a function of its own
/// chain (current and lowest energy) and the step's Metropolis draw alone.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Decision {
    /// The walker moves to the minimum.
    accepted: bool,
    /// The minimum is the walker's new lowest.
    lowest: bool,
}

impl Decision {
    fn new(
        settings: &BasinSettings,
        walker: &WalkerState,
        energy: f64,
        classification: &Classification,
        draw: f64,
    ) -> Self {
        let acceptable = classification.intact || settings.accept_dissociated;
        let reference = match settings.acceptance {
            Acceptance::Lowest => walker.lowest_energy,
            Acceptance::Current => walker.current_energy,
        };
        let metropolis = energy <= reference || draw < (-(energy - reference) / settings.kt).exp();
        Self {
            accepted: acceptable && metropolis,
            lowest: acceptable && energy < walker.lowest_energy,
        }
    }
}

impl WalkerState {
    /// Advance the chain by one step as `decision` says about its minimum
    /// of `energy`: `id` is the minimum's id in the store, `structure` gives
    /// its structure (called only when the walker moves there). The one rule for the
    /// merged state and for a walker's own copy running ahead of it.
    fn follow(
        &mut self,
        decision: Decision,
        energy: f64,
        id: usize,
        structure: impl FnOnce() -> Option<Structure>,
    ) {
        self.steps += 1;
        if decision.accepted {
            if let Some(structure) = structure() {
                self.current = structure;
            }
            self.current_energy = energy;
            self.current_id = id;
            self.accepted += 1;
        }
        if decision.lowest {
            self.lowest_energy = energy;
            self.lowest_id = id;
        }
    }
}

impl Outcome {
    /// Nothing done yet: walker `walker`'s step by the move `move_kind`.
    fn new(walker: usize, move_kind: String) -> Self {
        Outcome {
            walker,
            decision: Decision::default(),
            move_kind,
            relaxed: None,
            classification: None,
            rejected_before_relax: false,
            early_fragments: Vec::new(),
            draws: 0,
            shortened: None,
            broken_bonds: 0,
            new_contacts: 0,
            relax_steps: 0,
            evaluations: 0,
            fallback: None,
            error: None,
            worker_died: false,
            engine_failed: false,
            stop: None,
            seconds: 0.0,
            move_seconds: 0.0,
        }
    }
}

/// A basin-hopping search in progress.
pub struct Search<'p> {
    potential: &'p dyn Potential,
    relax: RelaxOptions,
    molecules: Molecules,
    settings: BasinSettings,
    duplicates: DuplicateOptions,
    reference: Structure,
    store: Option<MinimaStore>,
    walkers: Vec<WalkerState>,
    totals: Totals,
    steps_done: u64,
    elapsed_before: f64,
    started: Instant,
    context: serde_json::Value,
    /// Why a run asked to resume started from the beginning (see [`Search::set_resume_skipped`]).
    resume_skipped: Option<crate::output::NothingToResume>,
    /// Steps in a row whose worker died, and the limit (see [`Search::set_max_worker_deaths`]).
    worker_deaths: (u32, u32),
    /// Steps in a row whose model failed, and the limit (see [`Search::set_max_engine_failures`]).
    engine_failures: (u32, u32),
}

impl<'p> Search<'p> {
    /// A new search from `reference` (relaxed in the first call to [`Search::run`]).
    pub fn new(
        potential: &'p dyn Potential,
        reference: Structure,
        relax: RelaxOptions,
        molecules: Molecules,
        duplicates: DuplicateOptions,
        settings: BasinSettings,
        context: serde_json::Value,
    ) -> Result<Self, SearchError> {
        if settings.walkers == 0 {
            return Err(SearchError::Settings("walkers must be at least 1".into()));
        }
        Ok(Self {
            potential,
            relax,
            molecules,
            settings,
            duplicates,
            reference,
            store: None,
            walkers: Vec::new(),
            totals: Totals::default(),
            steps_done: 0,
            elapsed_before: 0.0,
            started: Instant::now(),
            context,
            resume_skipped: None,
            worker_deaths: (0, DEFAULT_MAX_WORKER_DEATHS),
            engine_failures: (0, DEFAULT_MAX_ENGINE_FAILURES),
        })
    }

    /// Continue from `checkpoint` with `settings` (which may ask for more steps,
    /// but must otherwise be the checkpoint's).
    pub fn resume(
        potential: &'p dyn Potential,
        checkpoint: Checkpoint,
        relax: RelaxOptions,
        molecules: Molecules,
        settings: BasinSettings,
    ) -> Result<Self, SearchError> {
        let same = BasinSettings {
            steps: checkpoint.settings.steps,
            ..settings.clone()
        };
        if same != checkpoint.settings {
            return Err(SearchError::Settings(format!(
                "the checkpoint was written with other search settings ({:?}) than these ({:?})",
                checkpoint.settings, settings
            )));
        }
        if checkpoint.walkers.len() != settings.walkers || checkpoint.minima.is_empty() {
            return Err(SearchError::Settings(
                "the checkpoint's walkers or minima are missing".into(),
            ));
        }
        check_walkers_and_structures(&checkpoint)?;
        let comparer = Comparer::for_molecules(
            &checkpoint.minima[0].structure,
            &molecules,
            checkpoint.duplicates.clone(),
        )?;
        let store = MinimaStore::restore(comparer, checkpoint.minima)?;
        Ok(Self {
            potential,
            relax,
            molecules,
            settings,
            duplicates: checkpoint.duplicates,
            reference: checkpoint.reference,
            store: Some(store),
            walkers: checkpoint.walkers,
            totals: checkpoint.totals,
            steps_done: checkpoint.steps_done,
            elapsed_before: checkpoint.elapsed_seconds,
            started: Instant::now(),
            context: checkpoint.context,
            resume_skipped: None,
            worker_deaths: (checkpoint.worker_deaths, DEFAULT_MAX_WORKER_DEATHS),
            engine_failures: (checkpoint.engine_failures, DEFAULT_MAX_ENGINE_FAILURES),
        })
    }

    /// Stop with [`SearchError::WorkerDeaths`] after `limit` consecutive
    /// steps whose model worker died (default [`DEFAULT_MAX_WORKER_DEATHS`];
    /// 0 never stops). The count goes on across a resume (it is in the
    /// checkpoint). A death in the start's relaxation counts too: the start
    /// is relaxed again, with a new worker, until the count reaches the
    /// limit (with limit 0, [`DEFAULT_MAX_WORKER_DEATHS`]), and only then
    /// fails the search.
    pub fn set_max_worker_deaths(&mut self, limit: u32) {
        self.worker_deaths.1 = limit;
    }

    /// Stop with [`SearchError::EngineFailures`] after `limit` consecutive
    /// steps whose model failed or that panicked (default
    /// [`DEFAULT_MAX_ENGINE_FAILURES`]; 0 never stops). The count goes on
    /// across a resume (it is in the checkpoint).
    pub fn set_max_engine_failures(&mut self, limit: u32) {
        self.engine_failures.1 = limit;
    }

    /// Record that this run was asked to resume but found nothing to
    /// continue, for `reason`, and so starts from the beginning: the
    /// summary's `resume_skipped` (not in the checkpoint; no result changes).
    pub fn set_resume_skipped(&mut self, reason: crate::output::NothingToResume) {
        self.resume_skipped = Some(reason);
    }

    /// The loop's settings.
    pub fn settings(&self) -> &BasinSettings {
        &self.settings
    }

    /// The molecules that the dissociation check watches.
    pub fn molecules(&self) -> &Molecules {
        &self.molecules
    }

    /// The minima store (`None` before the start is relaxed).
    pub fn store(&self) -> Option<&MinimaStore> {
        self.store.as_ref()
    }

    /// The walkers.
    pub fn walkers(&self) -> &[WalkerState] {
        &self.walkers
    }

    /// The running totals.
    pub fn totals(&self) -> &Totals {
        &self.totals
    }

    /// Global steps completed.
    pub fn steps_done(&self) -> u64 {
        self.steps_done
    }

    /// Wall seconds over all runs of this search.
    pub fn wall_seconds(&self) -> f64 {
        self.elapsed_before + self.started.elapsed().as_secs_f64()
    }

    /// The totals as `summary.json` reports them.
    pub fn summary(&self) -> Summary {
        let minima = self.store.as_ref().map_or(&[][..], |s| s.minima());
        let lowest = minima
            .iter()
            .min_by(|a, b| a.energy.total_cmp(&b.energy).then(a.id.cmp(&b.id)));
        let t = &self.totals;
        Summary {
            steps: t.steps,
            accepted: t.accepted,
            acceptance_ratio: if t.steps > 0 {
                t.accepted as f64 / t.steps as f64
            } else {
                0.0
            },
            rejected_before_relax: t.rejected_before_relax,
            dissociated: t.dissociated,
            revisits_of_start: t.revisits_of_start,
            unique_minima: minima.len(),
            unique_intact_minima: minima.iter().filter(|m| m.classification.intact).count(),
            lowest_energy: lowest.map_or(f64::NAN, |m| m.energy),
            lowest_minimum: lowest.map_or(0, |m| m.id),
            mean_relax_steps: if t.relaxations > 0 {
                t.relax_steps as f64 / t.relaxations as f64
            } else {
                0.0
            },
            energy_evaluations: t.energy_evaluations,
            failed_steps: t.failed,
            redrawn_moves: t.redrawn_moves,
            redraws: t.redraws,
            shortened_moves: t.shortened_moves,
            broken_bonds: t.broken_bonds,
            new_contacts: t.new_contacts,
            walkers: self.settings.walkers,
            seed: self.settings.seed,
            wall_seconds: self.wall_seconds(),
            move_seconds: t.move_seconds,
            engine: self.potential.statistics(),
            relax_fallbacks: t.relax_fallbacks,
            resume_skipped: self.resume_skipped,
        }
    }

    /// The state to continue from.
    pub fn checkpoint(&self) -> Checkpoint {
        let minima = self
            .store
            .as_ref()
            .map_or_else(Vec::new, |s| s.minima().to_vec());
        self.checkpoint_with(minima, None)
    }

    /// [`Search::checkpoint`] with the minima left to `minima.jsonl`
    /// (format 2): what a commit writes, in time that does not grow with
    /// the minima's structures.
    pub(crate) fn checkpoint_logged(&self, log: crate::output::MinimaLog) -> Checkpoint {
        self.checkpoint_with(Vec::new(), Some(log))
    }

    fn checkpoint_with(
        &self,
        minima: Vec<Minimum>,
        minima_log: Option<crate::output::MinimaLog>,
    ) -> Checkpoint {
        Checkpoint {
            format: if minima_log.is_some() { 2 } else { 1 },
            context: self.context.clone(),
            reference: self.reference.clone(),
            settings: self.settings.clone(),
            duplicates: self.duplicates.clone(),
            steps_done: self.steps_done,
            walkers: self.walkers.clone(),
            minima,
            minima_log,
            totals: self.totals.clone(),
            elapsed_seconds: self.wall_seconds(),
            worker_deaths: self.worker_deaths.0,
            engine_failures: self.engine_failures.0,
        }
    }

    /// `true` when every step is done.
    pub fn is_done(&self) -> bool {
        self.store.is_some() && self.steps_done >= self.settings.steps
    }

    fn notify(
        observers: &mut [&mut dyn Observer],
        mut call: impl FnMut(&mut dyn Observer) -> Result<(), ObserverError>,
    ) -> Result<(), SearchError> {
        for observer in observers.iter_mut() {
            call(&mut **observer).map_err(SearchError::Observer)?;
        }
        Ok(())
    }

    /// Relax the start: minimum 0, where every walker begins.
    fn start(&mut self) -> Result<StepRecord, SearchError> {
        let started = Instant::now();
        let limit = match self.worker_deaths.1 {
            0 => DEFAULT_MAX_WORKER_DEATHS,
            limit => limit,
        };
        let relaxed = loop {
            // A dead worker is replaced at the next call, so the start is
            // simply relaxed again: it has nothing else to go on with.
            match relax_polished(
                self.potential,
                &self.reference,
                &self.relax,
                self.duplicates.polish_fmax,
            ) {
                Err(error) if error.is_worker_death() && self.worker_deaths.0 + 1 < limit => {
                    self.worker_deaths.0 += 1;
                }
                result => break result.map_err(SearchError::Start)?,
            }
        };
        self.worker_deaths.0 = 0;
        if !relaxed.converged {
            return Err(SearchError::Start(RelaxError::InvalidOption {
                key: "max_steps",
                value: self.relax.max_steps.to_string(),
                expected: "enough steps to relax the starting structure",
            }));
        }
        let classification = self.molecules.classify(&relaxed.structure)?;
        let comparer =
            Comparer::for_molecules(&relaxed.structure, &self.molecules, self.duplicates.clone())?;
        let mut store = MinimaStore::new(comparer);
        store.record(&relaxed.structure, relaxed.energy, &classification, 0, 0)?;
        self.walkers = (0..self.settings.walkers)
            .map(|index| WalkerState {
                index,
                current: relaxed.structure.clone(),
                current_energy: relaxed.energy,
                current_id: 0,
                lowest_energy: relaxed.energy,
                lowest_id: 0,
                steps: 0,
                accepted: 0,
            })
            .collect();
        self.store = Some(store);
        self.totals.relaxations += 1;
        self.totals.relax_steps += relaxed.steps as u64;
        self.totals.energy_evaluations += relaxed.evaluations as u64;
        self.totals.relax_fallbacks += u64::from(relaxed.fallback.is_some());
        Ok(StepRecord {
            step: 0,
            walker: 0,
            move_kind: "start".into(),
            trial_energy: Some(relaxed.energy),
            accepted: true,
            intact: Some(classification.intact),
            dissociated: !classification.intact,
            rejected_before_relax: false,
            fragments: classification.fragments,
            draws: 0,
            shortened: None,
            broken_bonds: 0,
            new_contacts: 0,
            relax_steps: relaxed.steps,
            energy_evaluations: relaxed.evaluations,
            relax_fallback: relaxed.fallback,
            minimum: Some(0),
            new_minimum: true,
            error: None,
            seconds: started.elapsed().as_secs_f64(),
            move_seconds: 0.0,
        })
    }

    /// Merge one walker's outcome into the store, decide, and update the totals.
    fn conclude(&mut self, mut outcome: Outcome, step: u64) -> Result<StepRecord, SearchError> {
        let store = self
            .store
            .as_mut()
            .ok_or_else(|| SearchError::Settings("search not started".into()))?;
        let walker = &mut self.walkers[outcome.walker];
        let totals = &mut self.totals;
        totals.steps += 1;
        let mut record = StepRecord {
            step,
            walker: outcome.walker,
            // Moved, not cloned: the outcome is consumed here.
            move_kind: std::mem::take(&mut outcome.move_kind),
            trial_energy: None,
            accepted: false,
            intact: None,
            dissociated: outcome.rejected_before_relax,
            rejected_before_relax: outcome.rejected_before_relax,
            fragments: std::mem::take(&mut outcome.early_fragments),
            draws: outcome.draws,
            shortened: outcome.shortened,
            broken_bonds: outcome.broken_bonds,
            new_contacts: outcome.new_contacts,
            relax_steps: outcome.relax_steps,
            energy_evaluations: outcome.evaluations,
            relax_fallback: outcome.fallback,
            minimum: None,
            new_minimum: false,
            error: outcome.error.clone(),
            seconds: outcome.seconds,
            move_seconds: outcome.move_seconds,
        };
        totals.move_seconds += outcome.move_seconds;
        if outcome.relax_steps > 0 || outcome.evaluations > 0 {
            totals.relaxations += 1;
            totals.relax_steps += outcome.relax_steps as u64;
            totals.energy_evaluations += outcome.evaluations as u64;
        }
        totals.relax_fallbacks += u64::from(outcome.fallback.is_some());
        if outcome.rejected_before_relax {
            totals.rejected_before_relax += 1;
            totals.dissociated += 1;
        }
        if outcome.draws > 1 {
            totals.redrawn_moves += 1;
            totals.redraws += outcome.draws as u64 - 1;
        }
        if outcome.shortened.is_some() {
            totals.shortened_moves += 1;
        }
        if outcome.broken_bonds > 0 {
            totals.broken_bonds += 1;
        } else if outcome.new_contacts > 0 {
            totals.new_contacts += 1;
        }
        let mut id = usize::MAX;
        match (
            outcome.relaxed.as_ref(),
            &outcome.classification,
            &outcome.error,
        ) {
            (Some((structure, energy, true)), Some(classification), None) => {
                let visit =
                    store.record(structure, *energy, classification, step, outcome.walker)?;
                id = visit.id;
                record.trial_energy = Some(*energy);
                record.intact = Some(classification.intact);
                record.dissociated = !classification.intact;
                record.fragments = classification.fragments.clone();
                record.minimum = Some(visit.id);
                record.new_minimum = visit.new;
                if !classification.intact {
                    totals.dissociated += 1;
                }
                if visit.id == 0 {
                    totals.revisits_of_start += 1;
                }
                record.accepted = outcome.decision.accepted;
                totals.accepted += u64::from(outcome.decision.accepted);
            }
            (relaxed, _, _) => {
                if outcome.error.is_some() {
                    totals.failed += 1;
                }
                if let Some((_, energy, _)) = relaxed {
                    record.trial_energy = Some(*energy);
                }
            }
        }
        // The relaxed structure is moved into the walker on acceptance, not cloned.
        let energy = outcome.relaxed.as_ref().map_or(f64::NAN, |(_, e, _)| *e);
        let relaxed = outcome.relaxed.take();
        walker.follow(outcome.decision, energy, id, || relaxed.map(|(s, _, _)| s));
        Ok(record)
    }

    /// Run until all steps are done or `stop` is set (checked between rounds),
    /// reporting to `observers`. `movers` holds one trial move per walker.
    pub fn run(
        &mut self,
        movers: &mut [Box<dyn TrialMove>],
        observers: &mut [&mut dyn Observer],
        stop: &AtomicBool,
    ) -> Result<(), SearchError> {
        if movers.len() != self.settings.walkers {
            return Err(SearchError::Settings(format!(
                "{} trial moves for {} walkers",
                movers.len(),
                self.settings.walkers
            )));
        }
        self.started = Instant::now();
        let first_record = if self.store.is_none() {
            // Nothing of a start that panicked is kept: `start` sets the
            // walkers and the store only once everything has succeeded.
            let start = crate::faults::catch_panic(|| self.start());
            Some(start.map_err(SearchError::StartPanicked)??)
        } else {
            None
        };
        Self::notify(observers, |o| o.started(self))?;
        if let Some(record) = first_record {
            Self::notify(observers, |o| o.step(&record, self))?;
            Self::notify(observers, |o| o.round(self))?;
        }
        if self.settings.walkers == 1 {
            // One walker: its steps on the calling thread, nothing to wait for.
            let mover = movers[0].as_mut();
            return self.merge(observers, stop, &mut |search, _| {
                Ok(search.shared().trial(&search.walkers[0], mover))
            });
        }
        // The walkers' threads read owned copies, so the merge may change the search.
        let (relax, molecules, settings) = (
            self.relax.clone(),
            self.molecules.clone(),
            self.settings.clone(),
        );
        let shared = Shared {
            potential: self.potential,
            relax: &relax,
            molecules: &molecules,
            settings: &settings,
            polish_fmax: self.duplicates.polish_fmax,
        };
        let halt = AtomicBool::new(false);
        let k = self.settings.walkers as u64;
        // Steps j + 1 for j in [0, n) that walker w makes: j ≡ w (mod K).
        let made = |n: u64, w: u64| n / k + u64::from(n % k > w);
        std::thread::scope(|scope| {
            let mut receivers: Vec<Receiver<Outcome>> = Vec::with_capacity(movers.len());
            let mut handles = Vec::with_capacity(movers.len());
            let mut spawned = Ok(());
            for (walker, mover) in self.walkers.iter().zip(movers.iter_mut()) {
                let w = walker.index as u64;
                let count = made(self.settings.steps, w)
                    - made(self.steps_done.min(self.settings.steps), w);
                let (sender, receiver) = sync_channel(RUN_AHEAD);
                let (walker, shared, halt) = (walker.clone(), &shared, &halt);
                match std::thread::Builder::new()
                    .name(format!("walker-{w}"))
                    .spawn_scoped(scope, move || {
                        shared.run_ahead(walker, mover.as_mut(), count, sender, halt)
                    }) {
                    Ok(handle) => {
                        handles.push(handle);
                        receivers.push(receiver);
                    }
                    Err(error) => {
                        spawned = Err(SearchError::Settings(format!(
                            "cannot start a walker's thread: {error}"
                        )));
                        break;
                    }
                }
            }
            let result = spawned.and_then(|()| {
                self.merge(observers, stop, &mut |_, w| {
                    receivers[w]
                        .recv()
                        .map_err(|_| SearchError::Settings("a walker's thread panicked".into()))
                })
            });
            // Walkers still running ahead stop at their next step or send.
            halt.store(true, Ordering::Relaxed);
            drop(receivers);
            let panicked = handles.into_iter().any(|h| h.join().is_err());
            match result {
                Ok(()) if panicked => {
                    Err(SearchError::Settings("a walker's thread panicked".into()))
                }
                result => result,
            }
        })
    }

    /// The parts of the search a step reads.
    fn shared(&self) -> Shared<'_> {
        Shared {
            potential: self.potential,
            relax: &self.relax,
            molecules: &self.molecules,
            settings: &self.settings,
            polish_fmax: self.duplicates.polish_fmax,
        }
    }

    /// Merge the walkers' steps in global order, round by round, until all
    /// steps are done or `stop` is set: `next(search, w)` gives walker w's
    /// next finished step.
    fn merge(
        &mut self,
        observers: &mut [&mut dyn Observer],
        stop: &AtomicBool,
        next: &mut dyn FnMut(&Self, usize) -> Result<Outcome, SearchError>,
    ) -> Result<(), SearchError> {
        let k = self.settings.walkers as u64;
        while self.steps_done < self.settings.steps && !stop.load(Ordering::Relaxed) {
            // Global step g (1-based) belongs to walker (g − 1) mod K. A round
            // merges the walkers of the steps up to the next multiple of K, so
            // a run stopped mid-round resumes with the same walker order.
            let first = (self.steps_done % k) as usize;
            let active = (self.settings.steps - self.steps_done).min(k - first as u64) as usize;
            let mut outcomes = Vec::with_capacity(active);
            for w in first..first + active {
                outcomes.push(next(self, w)?);
            }
            if let Some(reason) = outcomes.iter().find_map(|o| o.stop.clone()) {
                // The state before this round is the checkpoint: a resumed
                // run makes the round again, as an uninterrupted one would.
                Self::notify(observers, |o| o.finished(self))?;
                return Err(EngineUnavailable(reason).into());
            }
            let mut records = Vec::with_capacity(active);
            for (offset, outcome) in outcomes.into_iter().enumerate() {
                let step = self.steps_done + 1 + offset as u64;
                let died = outcome.worker_died;
                let failed = outcome.engine_failed;
                let record = self.conclude(outcome, step)?;
                self.worker_deaths.0 = if died { self.worker_deaths.0 + 1 } else { 0 };
                self.engine_failures.0 = if failed {
                    self.engine_failures.0 + 1
                } else {
                    0
                };
                records.push(record);
            }
            self.steps_done += active as u64;
            for record in &records {
                Self::notify(observers, |o| o.step(record, self))?;
            }
            Self::notify(observers, |o| o.round(self))?;
            let (deaths, limit) = self.worker_deaths;
            if limit > 0 && deaths >= limit {
                // Outputs and checkpoint first, so that --resume continues from here.
                Self::notify(observers, |o| o.finished(self))?;
                let last = crate::faults::last_error(&records);
                return Err(SearchError::WorkerDeaths {
                    count: deaths,
                    limit,
                    last,
                });
            }
            let (failures, limit) = self.engine_failures;
            if limit > 0 && failures >= limit {
                Self::notify(observers, |o| o.finished(self))?;
                let last = crate::faults::last_error(&records);
                return Err(SearchError::EngineFailures {
                    count: failures,
                    limit,
                    last,
                });
            }
        }
        Self::notify(observers, |o| o.finished(self))?;
        Ok(())
    }
}
