//! A model whose engine goes away (an i-PI server without clients:
//! `PotentialError::NoClient`) stops the search with its outputs and a
//! checkpoint from before that round, and `--resume` then continues exactly
//! as an uninterrupted run.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use atoms::Structure;
use curvhop_search::moves::{CartesianMove, TrialMove};
use curvhop_search::{
    Acceptance, BasinSettings, Checkpoint, NoOutput, Observer, Search, SearchError,
};
use potentials::{LennardJones, Potential, PotentialError};

mod common;
use common::cluster_search;

/// Lennard-Jones whose engine is gone for each walker from its relaxation
/// `gone` on (0 is its first step's): counted per walker's thread
/// (`walker-0`, `walker-1`), as walkers run ahead of each other, so which
/// steps meet the missing engine does not depend on thread timing.
struct Vanishing {
    model: LennardJones,
    gone: usize,
    relaxations: [AtomicUsize; 2],
}

impl Vanishing {
    /// The counter of the calling walker's thread (none for the start's relaxation).
    fn counter(&self) -> Option<&AtomicUsize> {
        match std::thread::current().name() {
            Some("walker-0") => Some(&self.relaxations[0]),
            Some("walker-1") => Some(&self.relaxations[1]),
            _ => None,
        }
    }
}

impl Potential for Vanishing {
    fn name(&self) -> &str {
        "vanishing-lj"
    }

    fn begin_relaxation(&self, _start: &Structure) {
        if let Some(counter) = self.counter() {
            counter.fetch_add(1, Ordering::SeqCst);
        }
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        if self
            .counter()
            .is_some_and(|c| c.load(Ordering::SeqCst) > self.gone)
        {
            return Err(PotentialError::NoClient {
                model: "ipi".into(),
                address: "unix:/tmp/ipi_test".into(),
                seconds: 1.0,
                hint: "a client".into(),
            });
        }
        self.model.energy_forces(structure, forces)
    }
}

fn settings() -> BasinSettings {
    BasinSettings {
        steps: 8,
        kt: 0.8,
        acceptance: Acceptance::Lowest,
        walkers: 2,
        dissociation_check: false,
        accept_dissociated: true,
        new_contacts: curvhop_search::NewContacts::Reject,
        dissociation: curvhop_search::Dissociation::Bonds,
        seed: 11,
    }
}

fn movers() -> Vec<Box<dyn TrialMove>> {
    (0..2)
        .map(|_| Box::new(CartesianMove::new(0.3).expect("move")) as Box<dyn TrialMove>)
        .collect()
}

/// Run `search` to its end; its minima energies and the checkpoint.
fn finish(mut search: Search<'_>) -> (Result<(), SearchError>, Checkpoint) {
    let mut none = NoOutput;
    let result = {
        let mut observers: Vec<&mut dyn Observer> = vec![&mut none];
        search.run(&mut movers(), &mut observers, &AtomicBool::new(false))
    };
    (result, search.checkpoint())
}

fn energies(checkpoint: &Checkpoint) -> Vec<f64> {
    checkpoint.minima.iter().map(|m| m.energy).collect()
}

#[test]
fn no_client_stops_before_the_round_and_resume_continues_exactly() {
    let new = |potential: &'static dyn Potential| cluster_search(potential, None, settings());
    let lj: &'static LennardJones = Box::leak(Box::new(LennardJones::default()));
    let (result, straight) = finish(new(lj));
    assert!(result.is_ok(), "{result:?}");

    // Gone from each walker's second relaxation: the start and round 1
    // (steps 1, 2) are relaxed; round 2 (steps 3, 4) meets the missing engine.
    let vanishing: &'static Vanishing = Box::leak(Box::new(Vanishing {
        model: LennardJones::default(),
        gone: 1,
        relaxations: Default::default(),
    }));
    let (result, checkpoint) = finish(new(vanishing));
    match &result {
        Err(error @ SearchError::Engine(_)) => {
            let text = error.to_string();
            assert!(text.contains("no client connected"), "{text}");
            assert!(text.contains("--resume"), "{text}");
        }
        other => panic!("expected the engine error, got {other:?}"),
    }
    assert_eq!(
        checkpoint.steps_done, 2,
        "the round that met it is not counted"
    );

    let resumed = cluster_search(lj, Some(checkpoint), settings());
    let (result, resumed) = finish(resumed);
    assert!(result.is_ok(), "{result:?}");
    assert_eq!(resumed.steps_done, 8);
    assert_eq!(energies(&resumed), energies(&straight));
}
