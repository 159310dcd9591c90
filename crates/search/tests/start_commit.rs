//! When the start's relaxation is committed: at once, before the first
//! step, when it took the group commit's `seconds` (an expensive start is
//! then never relaxed again after a crash: a resume from that checkpoint
//! goes on with step 1); with the first group of steps otherwise (it costs
//! no more than `seconds` to redo, and a short run commits once, at its end).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

use atoms::Structure;
use curvhop_search::moves::{CartesianMove, TrialMove};
use curvhop_search::output::{GroupCommit, RunDirectory, read_checkpoint};
use curvhop_search::{Acceptance, BasinSettings, Observer, ObserverError, Search};
use potentials::{LennardJones, Potential, PotentialError};

mod common;
use common::cluster_search;

/// Lennard-Jones that counts its calls, each taking at least `delay`.
struct Slow {
    model: LennardJones,
    delay: Duration,
    calls: AtomicUsize,
}

impl Slow {
    fn new(delay: Duration) -> Self {
        Self {
            model: LennardJones::default(),
            delay,
            calls: AtomicUsize::new(0),
        }
    }
}

impl Potential for Slow {
    fn name(&self) -> &str {
        "slow-lj"
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        self.calls.fetch_add(1, Ordering::SeqCst);
        std::thread::sleep(self.delay);
        self.model.energy_forces(structure, forces)
    }
}

/// Watches the directory after the run directory's first round (the
/// start's): copies what a kill at that instant would leave into `crashed`.
struct AfterStart {
    directory: PathBuf,
    crashed: PathBuf,
    /// The checkpoint's `steps_done` at the first round, if one existed.
    checkpointed: Option<Option<u64>>,
}

impl Observer for AfterStart {
    fn round(&mut self, _search: &Search<'_>) -> Result<(), ObserverError> {
        if self.checkpointed.is_none() {
            let checkpoint = read_checkpoint(&self.directory).ok();
            self.checkpointed = Some(checkpoint.map(|c| c.steps_done));
            std::fs::create_dir_all(&self.crashed)?;
            for entry in std::fs::read_dir(&self.directory)? {
                let entry = entry?;
                std::fs::copy(entry.path(), self.crashed.join(entry.file_name()))?;
            }
        }
        Ok(())
    }
}

fn settings(steps: u64) -> BasinSettings {
    BasinSettings {
        steps,
        kt: 0.8,
        acceptance: Acceptance::Current,
        walkers: 1,
        dissociation_check: false,
        accept_dissociated: true,
        new_contacts: curvhop_search::NewContacts::Reject,
        dissociation: curvhop_search::Dissociation::Bonds,
        seed: 4,
    }
}

fn movers() -> Vec<Box<dyn TrialMove>> {
    vec![Box::new(CartesianMove::new(0.3).expect("move"))]
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "curvhop-search-start-commit-{name}-{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// A new search of `steps` in `dir`, committing as `commit` says, watched by
/// [`AfterStart`]: the checkpoint's `steps_done` right after the start.
fn run_watched(
    potential: &dyn Potential,
    dir: &Path,
    steps: u64,
    commit: GroupCommit,
) -> Option<u64> {
    let mut search = cluster_search(potential, None, settings(steps));
    let mut directory = RunDirectory::open(&dir.join("out"), false, commit).expect("open out");
    let mut watch = AfterStart {
        directory: directory.directory().to_path_buf(),
        crashed: dir.join("crashed"),
        checkpointed: None,
    };
    {
        let mut observers: Vec<&mut dyn Observer> = vec![&mut directory, &mut watch];
        search
            .run(&mut movers(), &mut observers, &AtomicBool::new(false))
            .expect("search");
    }
    watch.checkpointed.expect("a round after the start")
}

#[test]
fn an_expensive_start_is_committed_before_the_first_step_and_never_relaxed_again() {
    let dir = scratch("expensive");
    let steps = 6;
    // Each call sleeps 2 ms, so the start's relaxation (tens of calls)
    // takes far longer than the 10 ms between commits.
    let commit = GroupCommit {
        seconds: 0.01,
        steps: 1000,
    };
    let potential = Slow::new(Duration::from_millis(2));
    assert_eq!(run_watched(&potential, &dir, steps, commit), Some(0));
    let whole_calls = potential.calls.load(Ordering::SeqCst);

    // Resume from what a kill right after that commit leaves: the start is
    // not relaxed again, and the run ends with the uninterrupted files.
    let crashed = dir.join("crashed");
    let checkpoint = read_checkpoint(&crashed).expect("the start's checkpoint");
    let start_calls = checkpoint.totals.energy_evaluations as usize;
    assert!(start_calls > 0);
    let resumed = Slow::new(Duration::ZERO);
    let mut search = cluster_search(&resumed, Some(checkpoint), settings(steps));
    let mut directory = RunDirectory::open(&crashed, true, commit).expect("open crashed");
    {
        let mut observers: Vec<&mut dyn Observer> = vec![&mut directory];
        search
            .run(&mut movers(), &mut observers, &AtomicBool::new(false))
            .expect("resumed search");
    }
    assert_eq!(
        resumed.calls.load(Ordering::SeqCst),
        whole_calls - start_calls,
        "the resumed run relaxed the start again"
    );
    let read =
        |path: PathBuf| std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    for file in ["minima.extxyz", "minima.jsonl"] {
        assert_eq!(
            read(crashed.join(file)),
            read(dir.join("out").join(file)),
            "{file}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_cheap_start_is_committed_with_the_first_group_of_steps() {
    let dir = scratch("cheap");
    let commit = GroupCommit {
        seconds: 1000.0,
        steps: 4,
    };
    let potential = Slow::new(Duration::ZERO);
    assert_eq!(run_watched(&potential, &dir, 6, commit), None);
    let checkpoint = read_checkpoint(&dir.join("out")).expect("the last checkpoint");
    assert_eq!(checkpoint.steps_done, 6);
    let _ = std::fs::remove_dir_all(&dir);
}
