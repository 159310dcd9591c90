//! The search directory given by a relative path is written where it was
//! opened, whatever the process's working directory is later: libxtb's
//! setup changes the working directory on a walker's thread while the
//! outputs are written (a 2-walker GFN-FF search failed with "cannot write
//! out/minima.extxyz: No such file or directory" before this held).
//!
//! One test in its own binary: it changes the process's working directory.

use std::sync::atomic::{AtomicBool, Ordering};

use atoms::Structure;
use curvhop_search::moves::{CartesianMove, TrialMove};
use curvhop_search::output::{GroupCommit, RunDirectory, read_checkpoint};
use curvhop_search::{Acceptance, BasinSettings, Observer};
use potentials::{LennardJones, Potential, PotentialError};

mod common;
use common::cluster_search;

/// Lennard-Jones that moves the process into `elsewhere` at its first call
/// after the search directory was opened, as a libxtb setup would (without
/// moving back, so that every later relative path would miss).
struct Wandering {
    model: LennardJones,
    elsewhere: std::path::PathBuf,
    armed: AtomicBool,
}

impl Potential for Wandering {
    fn name(&self) -> &str {
        "wandering-lj"
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        if self.armed.swap(false, Ordering::SeqCst) {
            std::env::set_current_dir(&self.elsewhere).expect("enter elsewhere");
        }
        self.model.energy_forces(structure, forces)
    }
}

#[test]
fn a_relative_search_directory_survives_a_change_of_the_working_directory() {
    let root = std::env::temp_dir().join(format!(
        "curvhop-search-working-directory-{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&root);
    let elsewhere = root.join("elsewhere");
    std::fs::create_dir_all(&elsewhere).expect("make the directories");
    std::env::set_current_dir(&root).expect("enter root");
    let potential = Wandering {
        model: LennardJones::default(),
        elsewhere: elsewhere.clone(),
        armed: AtomicBool::new(false),
    };
    let settings = BasinSettings {
        steps: 12,
        kt: 0.8,
        acceptance: Acceptance::Current,
        walkers: 2,
        dissociation_check: false,
        accept_dissociated: true,
        new_contacts: curvhop_search::NewContacts::Reject,
        dissociation: curvhop_search::Dissociation::Bonds,
        seed: 5,
    };
    let mut search = cluster_search(&potential, None, settings);
    let mut directory = RunDirectory::open(
        std::path::Path::new("out"),
        false,
        GroupCommit {
            seconds: 0.0,
            steps: 1,
        },
    )
    .expect("open out");
    potential.armed.store(true, Ordering::SeqCst);
    let mut movers: Vec<Box<dyn TrialMove>> = (0..2)
        .map(|_| Box::new(CartesianMove::new(0.3).expect("move")) as Box<dyn TrialMove>)
        .collect();
    let result = {
        let mut observers: Vec<&mut dyn Observer> = vec![&mut directory];
        search.run(&mut movers, &mut observers, &AtomicBool::new(false))
    };
    drop(directory);
    assert!(result.is_ok(), "{result:?}");
    assert_eq!(
        std::env::current_dir().ok(),
        elsewhere.canonicalize().ok(),
        "the potential did not move the process"
    );
    let out = root.join("out");
    let checkpoint = read_checkpoint(&out).expect("the checkpoint in root/out");
    assert_eq!(checkpoint.steps_done, 12);
    let frames = atoms::io::read_file(&out.join("minima.extxyz")).expect("minima.extxyz");
    assert_eq!(frames.len(), checkpoint.minima.len());
    assert!(
        std::fs::read_dir(&elsewhere)
            .expect("elsewhere")
            .next()
            .is_none()
    );
    let _ = std::fs::remove_dir_all(&root);
}
