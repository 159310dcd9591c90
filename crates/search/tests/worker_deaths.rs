//! The consecutive-death limit of `Search` (issue 16), with a model whose
//! "worker" dies on chosen relaxations: the real worker and a real SIGSEGV
//! are exercised end to end in `tests/e2e/xtb.rs`; here the counting.

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use atoms::Structure;
use curvhop_search::moves::{CartesianMove, TrialMove};
use curvhop_search::{
    Acceptance, BasinSettings, Checkpoint, Observer, ObserverError, Search, SearchError, StepRecord,
};
use potentials::{LennardJones, Potential, PotentialError};

mod common;
use common::cluster_search;

/// Lennard-Jones whose worker "dies" at the first evaluation of the
/// relaxations numbered in `deaths` (0 is the start's).
struct Dying {
    model: LennardJones,
    deaths: BTreeSet<usize>,
    relaxations: AtomicUsize,
    dying: AtomicBool,
}

impl Dying {
    fn new(deaths: &[usize]) -> Self {
        Self {
            model: LennardJones::default(),
            deaths: deaths.iter().copied().collect(),
            relaxations: AtomicUsize::new(0),
            dying: AtomicBool::new(false),
        }
    }
}

impl Potential for Dying {
    fn name(&self) -> &str {
        "dying-lj"
    }

    fn begin_relaxation(&self, _start: &Structure) {
        let index = self.relaxations.fetch_add(1, Ordering::SeqCst);
        self.dying
            .store(self.deaths.contains(&index), Ordering::SeqCst);
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        if self.dying.swap(false, Ordering::SeqCst) {
            return Err(PotentialError::WorkerDied {
                model: "dying-lj".into(),
                pid: 1,
                status: "killed by signal 11 (SIGSEGV)".into(),
            });
        }
        self.model.energy_forces(structure, forces)
    }
}

/// Counts what the observers see.
#[derive(Default)]
struct Seen {
    errors: Vec<Option<String>>,
    finished: usize,
}

impl Observer for Seen {
    fn step(&mut self, record: &StepRecord, _search: &Search<'_>) -> Result<(), ObserverError> {
        self.errors.push(record.error.clone());
        Ok(())
    }

    fn finished(&mut self, _search: &Search<'_>) -> Result<(), ObserverError> {
        self.finished += 1;
        Ok(())
    }
}

fn settings(steps: u64) -> BasinSettings {
    BasinSettings {
        steps,
        kt: 0.8,
        acceptance: Acceptance::Lowest,
        walkers: 1,
        dissociation_check: false,
        accept_dissociated: true,
        new_contacts: curvhop_search::NewContacts::Reject,
        dissociation: curvhop_search::Dissociation::Bonds,
        seed: 7,
    }
}

fn run(potential: &Dying, steps: u64, limit: u32) -> (Result<(), SearchError>, Seen, u64) {
    let (result, seen, done, _) = run_from(potential, None, steps, limit);
    (result, seen, done)
}

/// Run a new search, or resume `checkpoint`, to `steps`; also returns the final checkpoint.
fn run_from(
    potential: &Dying,
    checkpoint: Option<Checkpoint>,
    steps: u64,
    limit: u32,
) -> (Result<(), SearchError>, Seen, u64, Checkpoint) {
    let mut search = cluster_search(potential, checkpoint, settings(steps));
    search.set_max_worker_deaths(limit);
    let mut movers: Vec<Box<dyn TrialMove>> =
        vec![Box::new(CartesianMove::new(0.3).expect("move"))];
    let mut seen = Seen::default();
    let result = {
        let mut observers: Vec<&mut dyn Observer> = vec![&mut seen];
        search.run(&mut movers, &mut observers, &AtomicBool::new(false))
    };
    let done = search.steps_done();
    (result, seen, done, search.checkpoint())
}

fn died(error: &Option<String>) -> bool {
    error
        .as_deref()
        .is_some_and(|e| e.contains("worker process") && e.contains("SIGSEGV"))
}

#[test]
fn deaths_short_of_the_limit_fail_their_steps_and_the_search_finishes() {
    // Relaxations 2 and 3 are steps 2 and 3; then one that lives; then 5.
    let potential = Dying::new(&[2, 3, 5]);
    let (result, seen, done) = run(&potential, 8, 3);
    assert!(result.is_ok(), "{result:?}");
    assert_eq!(done, 8);
    let failed: Vec<usize> = (0..seen.errors.len())
        .filter(|&k| died(&seen.errors[k]))
        .collect();
    assert_eq!(failed, vec![2, 3, 5]);
    assert_eq!(seen.finished, 1);
}

#[test]
fn the_limit_of_consecutive_deaths_stops_the_search_after_the_outputs() {
    let potential = Dying::new(&[2, 3, 4, 5]);
    let (result, seen, done) = run(&potential, 8, 3);
    match result {
        Err(SearchError::WorkerDeaths { count, limit, last }) => {
            assert_eq!((count, limit), (3, 3));
            assert!(last.contains("SIGSEGV"), "{last}");
        }
        other => panic!("expected WorkerDeaths, got {other:?}"),
    }
    assert_eq!(done, 4, "stopped after step 4, the third death in a row");
    assert_eq!(seen.finished, 1, "outputs and checkpoint written first");
    // Limit 0 never stops.
    let potential = Dying::new(&[2, 3, 4, 5]);
    let (result, _, done) = run(&potential, 8, 0);
    assert!(result.is_ok(), "{result:?}");
    assert_eq!(done, 8);
}

#[test]
fn a_death_in_the_start_relaxation_is_retried_up_to_the_limit() {
    // Relaxations 0 and 1 are two tries of the start; the third lives.
    let potential = Dying::new(&[0, 1]);
    let (result, seen, done) = run(&potential, 4, 3);
    assert!(result.is_ok(), "{result:?}");
    assert_eq!(done, 4);
    assert_eq!(seen.errors.len(), 5, "the start and four steps");
    assert!(seen.errors.iter().all(Option::is_none), "{:?}", seen.errors);
    // Three deaths in a row reach the limit: the search cannot start.
    let potential = Dying::new(&[0, 1, 2]);
    let (result, seen, done) = run(&potential, 4, 3);
    match result {
        Err(SearchError::Start(error)) => {
            assert!(error.to_string().contains("SIGSEGV"), "{error}")
        }
        other => panic!("expected a failed start, got {other:?}"),
    }
    assert_eq!((done, seen.errors.len()), (0, 0));
}

#[test]
fn the_count_of_deaths_in_a_row_survives_a_resume() {
    // Steps 2 and 3 die; the run stops there (3 steps), two deaths in a row.
    let potential = Dying::new(&[2, 3]);
    let (result, _, done, checkpoint) = run_from(&potential, None, 3, 3);
    assert!(result.is_ok(), "{result:?}");
    assert_eq!((done, checkpoint.worker_deaths), (3, 2));
    // Resumed, the first step's death is the third in a row.
    let potential = Dying::new(&[0]);
    let (result, _, done, _) = run_from(&potential, Some(checkpoint.clone()), 8, 3);
    assert!(
        matches!(
            result,
            Err(SearchError::WorkerDeaths {
                count: 3,
                limit: 3,
                ..
            })
        ),
        "{result:?}"
    );
    assert_eq!(done, 4);
    // A checkpoint written before the count was kept reads as 0 deaths.
    let mut json = serde_json::to_value(&checkpoint).expect("json");
    json.as_object_mut()
        .expect("object")
        .remove("worker_deaths")
        .expect("the count is written");
    let old: Checkpoint = serde_json::from_value(json).expect("an old checkpoint reads");
    assert_eq!(old.worker_deaths, 0);
    let potential = Dying::new(&[0]);
    let (result, _, done, _) = run_from(&potential, Some(old), 8, 3);
    assert!(result.is_ok(), "{result:?}");
    assert_eq!(done, 8);
}
