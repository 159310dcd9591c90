//! Engine faults (issue 14): a wrapper model injects, at a chosen
//! evaluation of a chosen relaxation, a NaN energy, NaN forces, an engine
//! error (as an SCF that does not converge) or a panic. Each costs only its
//! step: the step is recorded with the reason, every other step is the
//! undisturbed run's, nothing non-finite reaches the store or the
//! checkpoint, and `max_engine_failures` failed steps in a row stop the
//! search resumably. A panic while the start is relaxed (before any step)
//! ends the search with an error naming it. Hangs need an engine with a timeout (the xtb worker):
//! `tests/e2e/xtb.rs`; a real SCF failure of xtb is there too.

use std::cell::Cell;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use atoms::Structure;
use curvhop_search::moves::{CartesianMove, TrialMove};
use curvhop_search::{
    Acceptance, BasinSettings, Checkpoint, Observer, ObserverError, Search, SearchError, StepRecord,
};
use potentials::{LennardJones, Potential, PotentialError};

mod common;
use common::cluster_search;

/// What the wrapper does at its chosen evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Fault {
    /// The energy comes back NaN.
    NanEnergy,
    /// One force component comes back NaN.
    NanForces,
    /// The engine reports an error, as xtb does when its SCF does not converge.
    Error,
    /// The engine panics.
    Panic,
}

/// The evaluation of a relaxation at which a fault is injected (1 is the
/// relaxation's first).
const AT_EVALUATION: usize = 3;

thread_local! {
    /// The relaxation this thread computes (numbered by `begin_relaxation`
    /// calls over all threads) and its evaluations so far.
    static CURRENT: Cell<(usize, usize)> = const { Cell::new((usize::MAX, 0)) };
}

/// Lennard-Jones that injects `faults[r]` at evaluation [`AT_EVALUATION`]
/// of relaxation `r` (0 is the start's; with one walker relaxation `r` is
/// step `r`).
struct Faulty {
    model: LennardJones,
    faults: BTreeMap<usize, Fault>,
    relaxations: AtomicUsize,
}

impl Faulty {
    fn new(faults: &[(usize, Fault)]) -> Self {
        Self {
            model: LennardJones::default(),
            faults: faults.iter().copied().collect(),
            relaxations: AtomicUsize::new(0),
        }
    }
}

impl Potential for Faulty {
    fn name(&self) -> &str {
        "faulty-lj"
    }

    fn begin_relaxation(&self, _start: &Structure) {
        let index = self.relaxations.fetch_add(1, Ordering::SeqCst);
        CURRENT.with(|c| c.set((index, 0)));
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        let (relaxation, evaluations) = CURRENT.with(|c| {
            let (r, n) = c.get();
            c.set((r, n + 1));
            (r, n + 1)
        });
        let fault = self
            .faults
            .get(&relaxation)
            .filter(|_| evaluations == AT_EVALUATION);
        let energy = self.model.energy_forces(structure, forces)?;
        match fault {
            None => Ok(energy),
            Some(Fault::NanEnergy) => Ok(f64::NAN),
            Some(Fault::NanForces) => {
                forces[0][0] = f64::NAN;
                Ok(energy)
            }
            Some(Fault::Error) => Err(PotentialError::Engine {
                model: "faulty-lj".into(),
                message: "SCF did not converge in 3 iterations".into(),
            }),
            Some(Fault::Panic) => panic!("injected panic in relaxation {relaxation}"),
        }
    }
}

/// The step records as the observers see them.
#[derive(Default)]
struct Seen {
    records: Vec<StepRecord>,
    finished: usize,
}

impl Observer for Seen {
    fn step(&mut self, record: &StepRecord, _search: &Search<'_>) -> Result<(), ObserverError> {
        self.records.push(record.clone());
        Ok(())
    }

    fn finished(&mut self, _search: &Search<'_>) -> Result<(), ObserverError> {
        self.finished += 1;
        Ok(())
    }
}

fn settings(steps: u64, walkers: usize) -> BasinSettings {
    BasinSettings {
        steps,
        // Cold enough that some steps are rejected (the victim below is one).
        kt: 0.1,
        acceptance: Acceptance::Lowest,
        walkers,
        dissociation_check: false,
        accept_dissociated: true,
        new_contacts: curvhop_search::NewContacts::Reject,
        dissociation: curvhop_search::Dissociation::Bonds,
        seed: 11,
    }
}

/// What one run gave.
struct Run {
    result: Result<(), SearchError>,
    seen: Seen,
    checkpoint: Checkpoint,
}

/// Run a new search (or resume `checkpoint`) to `steps` with `walkers` and
/// the limit `limit` of engine failures in a row.
fn run(
    potential: &Faulty,
    checkpoint: Option<Checkpoint>,
    steps: u64,
    walkers: usize,
    limit: u32,
) -> Run {
    let mut search = cluster_search(potential, checkpoint, settings(steps, walkers));
    search.set_max_engine_failures(limit);
    let mut movers: Vec<Box<dyn TrialMove>> = (0..walkers)
        .map(|_| Box::new(CartesianMove::new(0.3).expect("move")) as Box<dyn TrialMove>)
        .collect();
    let mut seen = Seen::default();
    let result = {
        let mut observers: Vec<&mut dyn Observer> = vec![&mut seen];
        search.run(&mut movers, &mut observers, &AtomicBool::new(false))
    };
    Run {
        result,
        seen,
        checkpoint: search.checkpoint(),
    }
}

/// A record as JSON without its timing fields and, with `ids` false, the
/// minimum's id and "new" flag (which shift once a minimum is not stored).
fn comparable(record: &StepRecord, ids: bool) -> serde_json::Value {
    let mut value = serde_json::to_value(record).expect("json");
    if let Some(map) = value.as_object_mut() {
        for key in ["seconds", "move_seconds"] {
            map.remove(key);
        }
        if !ids {
            map.remove("minimum");
            map.remove("new_minimum");
        }
    }
    value
}

/// The checkpoint holds finite numbers only: no fault's NaN got in.
fn assert_finite(checkpoint: &Checkpoint) {
    for m in &checkpoint.minima {
        assert!(m.energy.is_finite(), "minimum {}: {}", m.id, m.energy);
        assert!(
            m.structure
                .positions
                .iter()
                .flatten()
                .all(|x| x.is_finite()),
            "minimum {}",
            m.id
        );
    }
    for w in &checkpoint.walkers {
        assert!(w.current_energy.is_finite() && w.lowest_energy.is_finite());
        assert!(w.current.positions.iter().flatten().all(|x| x.is_finite()));
    }
}

#[test]
fn each_fault_costs_only_its_step_and_is_recorded_with_its_reason() {
    let steps = 40;
    let undisturbed = run(&Faulty::new(&[]), None, steps, 1, 20);
    assert!(undisturbed.result.is_ok(), "{:?}", undisturbed.result);
    let reference = &undisturbed.seen.records;
    // The victim: a rejected step (the walker stays where it was) whose
    // relaxation has more evaluations than the fault's, not the last one.
    let victim = (1..reference.len() - 1)
        .find(|&k| {
            let r = &reference[k];
            !r.accepted && r.error.is_none() && r.energy_evaluations > AT_EVALUATION + 1
        })
        .unwrap_or_else(|| panic!("no rejected step to disturb"));
    let cases = [
        (Fault::NanEnergy, "non-finite energy"),
        (Fault::NanForces, "non-finite force"),
        (Fault::Error, "SCF did not converge"),
        (Fault::Panic, "panic: injected panic"),
    ];
    for (fault, reason) in cases {
        let disturbed = run(&Faulty::new(&[(victim, fault)]), None, steps, 1, 20);
        assert!(
            disturbed.result.is_ok(),
            "{fault:?}: {:?}",
            disturbed.result
        );
        let records = &disturbed.seen.records;
        assert_eq!(records.len(), reference.len(), "{fault:?}: every step made");
        let error = records[victim].error.as_deref().unwrap_or_default();
        assert!(error.contains(reason), "{fault:?}: step {victim}: {error}");
        eprintln!("{fault:?} at step {victim}: {error}");
        assert_eq!(records[victim].minimum, None, "{fault:?}");
        assert!(!records[victim].accepted, "{fault:?}");
        for (k, (record, expected)) in records.iter().zip(reference).enumerate() {
            if k != victim {
                assert_eq!(
                    comparable(record, k < victim),
                    comparable(expected, k < victim),
                    "{fault:?}: step {k} is the undisturbed run's"
                );
            }
        }
        let (a, b) = (&undisturbed.checkpoint, &disturbed.checkpoint);
        assert_eq!(b.totals.failed, a.totals.failed + 1, "{fault:?}");
        assert_eq!(b.steps_done, a.steps_done);
        assert_eq!(b.walkers[0].lowest_energy, a.walkers[0].lowest_energy);
        assert_eq!(b.engine_failures, 0, "{fault:?}: the streak ended");
        assert_finite(b);
    }
}

#[test]
fn a_panic_in_one_walker_thread_fails_that_step_alone() {
    let steps = 12;
    let run = run(&Faulty::new(&[(5, Fault::Panic)]), None, steps, 2, 20);
    assert!(run.result.is_ok(), "{:?}", run.result);
    assert_eq!(run.checkpoint.steps_done, steps);
    let panicked: Vec<u64> = run
        .seen
        .records
        .iter()
        .filter(|r| {
            r.error
                .as_deref()
                .is_some_and(|e| e.contains("panic: injected panic"))
        })
        .map(|r| r.step)
        .collect();
    assert_eq!(panicked.len(), 1, "{panicked:?}");
    assert_eq!(run.checkpoint.totals.failed, 1);
    assert_finite(&run.checkpoint);
}

#[test]
fn a_panic_while_relaxing_the_start_is_an_error_naming_it() {
    // Relaxation 0 is the start's, made before any step or walker thread.
    for walkers in [1, 2] {
        let run = run(&Faulty::new(&[(0, Fault::Panic)]), None, 5, walkers, 20);
        match &run.result {
            Err(error @ SearchError::StartPanicked(message)) => {
                assert_eq!(message, "injected panic in relaxation 0");
                assert_eq!(
                    error.to_string(),
                    "relaxing the starting structure: panic: injected panic in relaxation 0"
                );
            }
            other => panic!("{walkers} walker(s): expected StartPanicked, got {other:?}"),
        }
        assert!(run.seen.records.is_empty(), "no step was made");
        assert_eq!(run.seen.finished, 0, "nothing was written");
        assert!(run.checkpoint.minima.is_empty() && run.checkpoint.walkers.is_empty());
    }
    // The same fault one relaxation later costs step 1 alone: the start is
    // the only relaxation whose panic ends the search.
    let later = run(&Faulty::new(&[(1, Fault::Panic)]), None, 5, 1, 20);
    assert!(later.result.is_ok(), "{:?}", later.result);
    assert_eq!(later.checkpoint.totals.failed, 1);
}

#[test]
fn failed_steps_in_a_row_stop_the_search_resumably_with_the_last_error() {
    let steps = 10;
    let faults: Vec<(usize, Fault)> = (2..=5).map(|r| (r, Fault::Error)).collect();
    // Without a limit the search rides the faults out.
    let whole = run(&Faulty::new(&faults), None, steps, 1, 0);
    assert!(whole.result.is_ok(), "{:?}", whole.result);
    assert_eq!(whole.checkpoint.totals.failed, 4);
    // With limit 3, the third failure in a row (step 4) stops it, outputs first.
    let first = run(&Faulty::new(&faults), None, steps, 1, 3);
    match &first.result {
        Err(error @ SearchError::EngineFailures { count, limit, last }) => {
            assert_eq!((*count, *limit), (3, 3));
            assert!(last.contains("SCF did not converge"), "{last}");
            let text = error.to_string();
            assert!(
                text.contains("max_engine_failures") && text.contains("--resume"),
                "{text}"
            );
        }
        other => panic!("expected EngineFailures, got {other:?}"),
    }
    assert_eq!(first.checkpoint.steps_done, 4);
    assert_eq!(first.checkpoint.engine_failures, 3);
    assert_eq!(
        first.seen.finished, 1,
        "outputs and checkpoint written first"
    );
    // Resumed with the engine still failing (step 5 is the resumed run's
    // relaxation 0), the count goes on from the checkpoint: it stops at once.
    let second = run(
        &Faulty::new(&[(0, Fault::Error)]),
        Some(first.checkpoint),
        steps,
        1,
        3,
    );
    assert!(
        matches!(
            second.result,
            Err(SearchError::EngineFailures { count: 4, .. })
        ),
        "{:?}",
        second.result
    );
    assert_eq!(second.checkpoint.steps_done, 5);
    // Resumed with the engine repaired, it ends as the run without a limit.
    let third = run(&Faulty::new(&[]), Some(second.checkpoint), steps, 1, 3);
    assert!(third.result.is_ok(), "{:?}", third.result);
    let (a, b) = (&whole.checkpoint, &third.checkpoint);
    assert_eq!(a.minima, b.minima);
    assert_eq!(a.walkers, b.walkers);
    assert_eq!(a.steps_done, b.steps_done);
    assert_eq!(b.engine_failures, 0);
    let untimed = |c: &Checkpoint| curvhop_search::Totals {
        move_seconds: 0.0,
        ..c.totals.clone()
    };
    assert_eq!(untimed(a), untimed(b));
    // A checkpoint written before the count was kept reads as 0 failures.
    let mut json = serde_json::to_value(b).expect("json");
    json.as_object_mut()
        .expect("object")
        .remove("engine_failures")
        .expect("the count is written");
    let old: Checkpoint = serde_json::from_value(json).expect("an old checkpoint reads");
    assert_eq!(old.engine_failures, 0);
}
