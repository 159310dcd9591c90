//! Basin hopping on Lennard-Jones clusters: the global minimum of LJ13 from
//! random starts, reproducibility by seed (also with several walkers, one
//! of them slowed down), and exact continuation from a checkpoint.

use std::sync::atomic::AtomicBool;

use atoms::Structure;
use constraints::Constraint;
use curvhop_search::moves::{CartesianMove, TrialMove};
use curvhop_search::{
    Acceptance, BasinSettings, Checkpoint, Observer, ObserverError, Search, SearchError, StepRecord,
};
use minima::classify::Molecules;
use minima::store::DuplicateOptions;
use potentials::{LennardJones, Potential, PotentialError};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

/// A constraint as a config file writes it.
fn constraint(text: &str) -> Constraint {
    match text.parse() {
        Ok(c) => c,
        Err(e) => panic!("{text}: {e}"),
    }
}

/// Cambridge Cluster Database global minimum of LJ13 (ε = σ = 1).
const LJ13_GLOBAL_MINIMUM: f64 = -44.326801;

/// `n` argon-labelled atoms placed uniformly in a cube of side `side` σ, no
/// two closer than 0.9 σ.
fn random_cluster(n: usize, side: f64, seed: u64) -> Structure {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut positions: Vec<[f64; 3]> = Vec::new();
    while positions.len() < n {
        let p: [f64; 3] = std::array::from_fn(|_| rng.random_range(0.0..side));
        let far = positions.iter().all(|q| {
            let d: f64 = (0..3).map(|k| (p[k] - q[k]).powi(2)).sum();
            d > 0.81
        });
        if far {
            positions.push(p);
        }
    }
    Structure::new(vec![18; n], positions)
}

fn settings(steps: u64, walkers: usize, seed: u64, acceptance: Acceptance) -> BasinSettings {
    BasinSettings {
        steps,
        kt: 0.8,
        acceptance,
        walkers,
        dissociation_check: false,
        accept_dissociated: true,
        new_contacts: curvhop_search::NewContacts::Reject,
        dissociation: curvhop_search::Dissociation::Bonds,
        seed,
    }
}

fn movers(walkers: usize, step_width: f64) -> Vec<Box<dyn TrialMove>> {
    (0..walkers)
        .map(|_| -> Box<dyn TrialMove> {
            match CartesianMove::new(step_width) {
                Ok(m) => Box::new(m),
                Err(e) => panic!("{e}"),
            }
        })
        .collect()
}

fn new_search<'p>(
    potential: &'p dyn Potential,
    start: &Structure,
    settings: BasinSettings,
) -> Result<Search<'p>, SearchError> {
    Search::new(
        potential,
        start.clone(),
        curvhop_search::config::relax_defaults(),
        Molecules::detect(start, 0.5)?,
        DuplicateOptions::default(),
        settings,
        serde_json::Value::Null,
    )
}

/// Stops the search at the first step that reaches `target`, remembering that step.
struct StopAt {
    target: f64,
    hit: Option<u64>,
    stop: std::sync::Arc<AtomicBool>,
}

impl Observer for StopAt {
    fn step(&mut self, record: &StepRecord, _: &Search<'_>) -> Result<(), ObserverError> {
        if self.hit.is_none() && record.trial_energy.is_some_and(|e| e < self.target + 1e-4) {
            self.hit = Some(record.step);
            self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        }
        Ok(())
    }
}

#[test]
fn lj13_reaches_its_global_minimum_from_random_starts_within_150_steps() -> Result<(), SearchError>
{
    let lj = LennardJones::default();
    let mut hits = Vec::new();
    for seed in 1..=5u64 {
        let start = random_cluster(13, 2.6, 100 + seed);
        let mut search = new_search(&lj, &start, settings(150, 1, seed, Acceptance::Current))?;
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let mut observer = StopAt {
            target: LJ13_GLOBAL_MINIMUM,
            hit: None,
            stop: stop.clone(),
        };
        search.run(&mut movers(1, 0.4), &mut [&mut observer], &stop)?;
        eprintln!(
            "LJ13 seed {seed}: global minimum at step {:?}",
            observer.hit
        );
        if observer.hit.is_some() {
            let lowest = search.summary().lowest_energy;
            assert!((lowest - LJ13_GLOBAL_MINIMUM).abs() < 1e-4, "{lowest}");
        }
        hits.push(observer.hit);
    }
    let found = hits.iter().filter(|h| h.is_some()).count();
    assert!(
        found >= 4,
        "LJ13 global minimum within 150 steps in {found} of 5 seeds: {hits:?}"
    );
    Ok(())
}

/// Records every checkpoint and every step.
#[derive(Default)]
struct Recorder {
    checkpoints: Vec<Checkpoint>,
    records: Vec<StepRecord>,
}

impl Observer for Recorder {
    fn step(&mut self, record: &StepRecord, _: &Search<'_>) -> Result<(), ObserverError> {
        self.records.push(record.clone());
        Ok(())
    }

    fn round(&mut self, search: &Search<'_>) -> Result<(), ObserverError> {
        self.checkpoints.push(search.checkpoint());
        Ok(())
    }
}

/// What must agree between runs: everything but timing.
fn outcome(search: &Search<'_>) -> String {
    let mut checkpoint = search.checkpoint();
    checkpoint.elapsed_seconds = 0.0;
    checkpoint.totals.move_seconds = 0.0;
    let mut summary = search.summary();
    summary.wall_seconds = 0.0;
    summary.move_seconds = 0.0;
    format!(
        "{}\n{}",
        serde_json::to_string(&checkpoint).unwrap_or_default(),
        serde_json::to_string(&summary).unwrap_or_default()
    )
}

fn untimed(records: &[StepRecord]) -> Vec<StepRecord> {
    records
        .iter()
        .map(|r| StepRecord {
            seconds: 0.0,
            move_seconds: 0.0,
            ..r.clone()
        })
        .collect()
}

#[test]
fn lj38_runs_are_reproducible_by_seed_with_one_and_several_walkers() -> Result<(), SearchError> {
    let lj = LennardJones::default();
    let start = random_cluster(38, 3.6, 38);
    let never = AtomicBool::new(false);
    for walkers in [1, 3] {
        let mut runs = Vec::new();
        for seed in [5, 5, 6] {
            let mut search =
                new_search(&lj, &start, settings(12, walkers, seed, Acceptance::Lowest))?;
            let mut recorder = Recorder::default();
            search.run(&mut movers(walkers, 0.4), &mut [&mut recorder], &never)?;
            assert_eq!(search.summary().steps, 12);
            assert_eq!(recorder.records.len(), 13);
            runs.push((outcome(&search), untimed(&recorder.records)));
        }
        assert_eq!(runs[0], runs[1], "same seed, {walkers} walkers");
        assert_ne!(runs[0].0, runs[2].0, "another seed must give another run");
    }
    Ok(())
}

/// Lennard-Jones that sleeps before every relaxation begun on the thread
/// named `slow` (a walker's: `walker-0`, `walker-1`, …), and records how many
/// relaxations walker 0 had begun beyond walker 1 at most.
struct SlowWalker {
    model: LennardJones,
    slow: &'static str,
    begun: [std::sync::atomic::AtomicI64; 2],
    lead: std::sync::atomic::AtomicI64,
}

impl SlowWalker {
    fn new(slow: &'static str) -> Self {
        Self {
            model: LennardJones::default(),
            slow,
            begun: Default::default(),
            lead: Default::default(),
        }
    }
}

impl Potential for SlowWalker {
    fn name(&self) -> &str {
        "slow-walker-lj"
    }

    fn begin_relaxation(&self, _start: &Structure) {
        use std::sync::atomic::Ordering::SeqCst;
        let thread = std::thread::current();
        let name = thread.name().unwrap_or_default();
        if name == self.slow {
            std::thread::sleep(std::time::Duration::from_millis(4));
        }
        let walker = match name {
            "walker-0" => 0,
            "walker-1" => 1,
            _ => return,
        };
        self.begun[walker].fetch_add(1, SeqCst);
        let lead = self.begun[0].load(SeqCst) - self.begun[1].load(SeqCst);
        self.lead.fetch_max(lead, SeqCst);
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        self.model.energy_forces(structure, forces)
    }
}

#[test]
fn two_walkers_give_the_same_search_when_one_of_them_is_slowed_down() -> Result<(), SearchError> {
    let start = random_cluster(13, 2.6, 21);
    let never = AtomicBool::new(false);
    let mut runs = Vec::new();
    for slow in ["none", "walker-0", "walker-1"] {
        let potential = SlowWalker::new(slow);
        let mut search = new_search(&potential, &start, settings(60, 2, 3, Acceptance::Current))?;
        let mut recorder = Recorder::default();
        search.run(&mut movers(2, 0.4), &mut [&mut recorder], &never)?;
        assert_eq!(recorder.records.len(), 61);
        let lead = potential.lead.load(std::sync::atomic::Ordering::SeqCst);
        eprintln!("slowed {slow}: walker 0 began at most {lead} relaxations ahead of walker 1");
        if slow == "walker-1" {
            // Lock-step rounds would keep the lead at 1: walker 0 ran ahead.
            assert!(lead > 1, "walker 0 never ran ahead of the slowed walker 1");
        }
        runs.push((outcome(&search), untimed(&recorder.records)));
    }
    assert_eq!(runs[0], runs[1], "walker 0 slowed down");
    assert_eq!(runs[0], runs[2], "walker 1 slowed down");
    Ok(())
}

#[test]
fn a_search_resumed_from_any_checkpoint_ends_as_the_uninterrupted_one() -> Result<(), SearchError> {
    let lj = LennardJones::default();
    let start = random_cluster(13, 2.6, 7);
    let never = AtomicBool::new(false);
    for walkers in [1, 2] {
        let s = settings(10, walkers, 9, Acceptance::Lowest);
        let mut full = new_search(&lj, &start, s.clone())?;
        let mut recorder = Recorder::default();
        full.run(&mut movers(walkers, 0.4), &mut [&mut recorder], &never)?;
        let expected = outcome(&full);
        for checkpoint in [&recorder.checkpoints[0], &recorder.checkpoints[2]] {
            // Through JSON, as the checkpoint file goes.
            let text = serde_json::to_string(checkpoint).unwrap_or_default();
            let restored: Checkpoint = match serde_json::from_str(&text) {
                Ok(c) => c,
                Err(e) => panic!("{e}"),
            };
            assert_eq!(&restored, checkpoint);
            let molecules = Molecules::detect(&restored.reference, 0.5)?;
            let mut resumed = Search::resume(
                &lj,
                restored,
                curvhop_search::config::relax_defaults(),
                molecules,
                s.clone(),
            )?;
            let mut tail = Recorder::default();
            resumed.run(&mut movers(walkers, 0.4), &mut [&mut tail], &never)?;
            assert_eq!(outcome(&resumed), expected);
            let skipped = recorder.records.len() - tail.records.len();
            assert_eq!(
                untimed(&tail.records),
                untimed(&recorder.records[skipped..])
            );
        }
    }
    Ok(())
}

#[test]
fn the_starting_minimum_is_minimum_zero_and_revisits_are_counted() -> Result<(), SearchError> {
    let lj = LennardJones::default();
    let start = random_cluster(7, 2.0, 3);
    // Tiny moves: most relaxations fall back into the start's basin.
    let mut search = new_search(&lj, &start, settings(20, 1, 1, Acceptance::Current))?;
    let mut recorder = Recorder::default();
    search.run(
        &mut movers(1, 0.05),
        &mut [&mut recorder],
        &AtomicBool::new(false),
    )?;
    let back = recorder.records[1..]
        .iter()
        .filter(|r| r.minimum == Some(0))
        .count() as u64;
    assert!(back > 0);
    assert_eq!(search.summary().revisits_of_start, back);
    assert_eq!(recorder.records[0].minimum, Some(0));
    assert_eq!(recorder.records[0].move_kind, "start");
    let store = search.store().map_or(0, |s| s.minima()[0].visits);
    assert_eq!(store, back + 1);
    Ok(())
}

#[test]
fn lj38_from_a_uniform_random_start_with_a_close_pair_relaxes_and_searches()
-> Result<(), SearchError> {
    // Uniform in a cube with no distance check, then one pair put 0.1 σ
    // apart: the energy starts near 1e12 ε and falls by as much on the way
    // down, which is relaxation, not divergence.
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(38);
    let mut positions: Vec<[f64; 3]> = (0..38)
        .map(|_| std::array::from_fn(|_| rng.random_range(0.0..3.5)))
        .collect();
    positions[1] = [positions[0][0] + 0.1, positions[0][1], positions[0][2]];
    let start = Structure::new(vec![18; 38], positions);
    let lj = LennardJones::default();
    let mut search = new_search(&lj, &start, settings(20, 1, 3, Acceptance::Current))?;
    search.run(&mut movers(1, 0.4), &mut [], &AtomicBool::new(false))?;
    let summary = search.summary();
    assert_eq!(summary.steps, 20);
    assert_eq!(summary.failed_steps, 0, "{summary:?}");
    // LJ38's global minimum is −173.928 ε; any relaxed 38-atom cluster lies
    // below −140 ε, the start far above 1e11 ε.
    let start_energy = search.store().map(|s| s.minima()[0].energy);
    assert!(start_energy.is_some_and(|e| e < -140.0), "{start_energy:?}");
    assert!(summary.lowest_energy < -150.0, "{}", summary.lowest_energy);
    Ok(())
}

/// Water with its stretches frozen at dr 30 Å: every draw asks the bend to
/// pass 0 or π. Without shortening each step fails with a reason that says
/// so, the search finishes, and the counts say what happened.
#[test]
fn steps_whose_every_draw_hits_a_wall_fail_with_a_reason() -> Result<(), SearchError> {
    let water = Structure::new(
        vec![8, 1, 1],
        vec![
            [0.0, 0.0, 0.0],
            [0.7572, 0.5865, 0.0],
            [-0.7572, 0.5865, 0.0],
        ],
    );
    let valence = match potentials::Valence::new(&water) {
        Ok(v) => v,
        Err(e) => panic!("{e}"),
    };
    let options = curvhop_search::moves::MoveOptions {
        constrain: vec![constraint("stretches")],
        step_width: 30.0,
        max_redraws: 2,
        shorten_last: false,
        ..curvhop_search::moves::MoveOptions::default()
    };
    let mover = match curvhop_search::moves::build_move(&options, &water) {
        Ok(m) => m,
        Err(e) => panic!("{e}"),
    };
    let mut search = Search::new(
        &valence,
        water.clone(),
        curvhop_search::config::relax_defaults(),
        Molecules::detect(&water, 0.5)?,
        DuplicateOptions::default(),
        BasinSettings {
            dissociation_check: true,
            accept_dissociated: false,
            ..settings(4, 1, 1, Acceptance::Lowest)
        },
        serde_json::Value::Null,
    )?;
    let mut recorder = Recorder::default();
    search.run(&mut [mover], &mut [&mut recorder], &AtomicBool::new(false))?;
    let summary = search.summary();
    assert_eq!(summary.steps, 4);
    assert_eq!(summary.failed_steps, 4, "{summary:?}");
    assert_eq!(summary.redrawn_moves, 4);
    assert_eq!(summary.redraws, 8);
    for record in recorder.records.iter().filter(|r| r.step > 0) {
        let error = record.error.as_deref().unwrap_or("");
        assert!(
            error.starts_with("trial move: no realizable step in 3 draws;"),
            "{error}"
        );
        assert_eq!(record.draws, 3);
        assert!(record.minimum.is_none());
    }
    Ok(())
}

/// Fuzz finding (search_dir target): a checkpoint whose only walker is
/// numbered 1 panicked (an index out of bounds) in the first resumed step.
/// Such a checkpoint is refused when the search is resumed.
#[test]
fn a_checkpoint_whose_walkers_are_misnumbered_is_refused() -> Result<(), SearchError> {
    let potential = LennardJones::default();
    let start = random_cluster(7, 2.5, 4);
    for walkers in [1, 2] {
        let settings = settings(3, walkers, 5, Acceptance::Lowest);
        let mut search = new_search(&potential, &start, settings.clone())?;
        search.run(&mut movers(walkers, 0.3), &mut [], &AtomicBool::new(false))?;
        let mut checkpoint = search.checkpoint();
        checkpoint.walkers[0].index = walkers;
        let resumed = Search::resume(
            &potential,
            checkpoint,
            curvhop_search::config::relax_defaults(),
            Molecules::detect(&start, 0.5)?,
            settings,
        );
        match resumed {
            Err(SearchError::Settings(message)) => assert_eq!(
                message,
                format!("the checkpoint's walker 0 is numbered {walkers}")
            ),
            Err(other) => panic!("{walkers} walker(s): {other}"),
            Ok(_) => panic!("{walkers} walker(s): a misnumbered walker was resumed"),
        }
    }
    Ok(())
}

/// What a damaged checkpoint's error starts with, and the damage.
type Damage = (&'static str, fn(&mut Checkpoint));

/// Regression test of a search_dir fuzz finding: a stored minimum with
/// fewer positions than atoms (edited in minima.jsonl) panicked with an
/// index out of bounds in the store's fingerprint on `--resume`. Each such
/// damage is now refused by name.
#[test]
fn a_checkpoint_with_unusable_structures_is_refused() -> Result<(), SearchError> {
    let potential = LennardJones::default();
    let start = random_cluster(7, 2.5, 4);
    let settings = settings(3, 1, 5, Acceptance::Lowest);
    let mut search = new_search(&potential, &start, settings.clone())?;
    search.run(&mut movers(1, 0.3), &mut [], &AtomicBool::new(false))?;
    let damages: [Damage; 5] = [
        ("the checkpoint's minimum 0: ", |c| {
            c.minima[0].structure.positions.pop();
        }),
        ("the checkpoint's walker 0's structure: ", |c| {
            c.walkers[0].current.positions[1][0] = f64::NAN;
        }),
        (
            "the checkpoint's minimum 0 has other atoms than its reference",
            |c| {
                c.minima[0].structure.numbers[0] = 1;
            },
        ),
        ("the checkpoint's walker 0 is at minimum 99", |c| {
            c.walkers[0].current_id = 99;
        }),
        ("the checkpoint's reference structure: ", |c| {
            c.reference.tags.clear();
        }),
    ];
    for (expected, damage) in damages {
        let mut checkpoint = search.checkpoint();
        damage(&mut checkpoint);
        let resumed = Search::resume(
            &potential,
            checkpoint,
            curvhop_search::config::relax_defaults(),
            Molecules::detect(&start, 0.5)?,
            settings.clone(),
        );
        match resumed {
            Err(SearchError::Settings(message)) => {
                assert!(message.starts_with(expected), "{expected}: {message}")
            }
            Err(other) => panic!("{expected}: {other}"),
            Ok(_) => panic!("{expected}: resumed"),
        }
    }
    Ok(())
}
