//! Global structure search: basin hopping with Cartesian and curvilinear trial
//! moves, walkers, checkpoints and observers. Local relaxation comes from the
//! `relax` layer, the identity and store of minima from the `minima` layer.
//!
//! The search loop is a step function plus observers; it knows nothing of files.
//!
//! ```
//! use std::sync::atomic::AtomicBool;
//!
//! use atoms::Structure;
//! use curvhop_search::moves::{CartesianMove, TrialMove};
//! use curvhop_search::{Acceptance, BasinSettings, Dissociation, NewContacts, Search, config};
//! use minima::classify::Molecules;
//! use minima::store::DuplicateOptions;
//! use potentials::LennardJones;
//!
//! // Seven Lennard-Jones atoms (ε = σ = 1) on a line, 200 basin-hopping steps
//! // with Cartesian moves: the pentagonal bipyramid, E = −16.505384, is found.
//! let start = Structure::new(vec![18; 7], (0..7).map(|i| [1.2 * i as f64, 0.0, 0.0]).collect());
//! let settings = BasinSettings {
//!     steps: 200,
//!     kt: 0.8,
//!     acceptance: Acceptance::Current,
//!     walkers: 1,
//!     dissociation_check: false,
//!     accept_dissociated: true,
//!     new_contacts: NewContacts::Relax,
//!     dissociation: Dissociation::Bonds,
//!     seed: 7,
//! };
//! let potential = LennardJones::default();
//! let molecules = Molecules::detect(&start, 0.5)?; // argon: none
//! let mut search = Search::new(
//!     &potential,
//!     start,
//!     config::relax_defaults(),
//!     molecules,
//!     DuplicateOptions::default(),
//!     settings,
//!     serde_json::Value::Null,
//! )?;
//! let mut movers: Vec<Box<dyn TrialMove>> = vec![Box::new(CartesianMove::new(0.4)?)];
//! search.run(&mut movers, &mut [], &AtomicBool::new(false))?;
//! let summary = search.summary();
//! assert_eq!(summary.steps, 200);
//! assert!((summary.lowest_energy + 16.505384).abs() < 1e-5);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod basin;
pub mod config;
pub mod faults;
pub mod lock;
pub mod moves;
pub mod observe;
pub mod output;
pub mod report;
pub mod rng;

pub use basin::{
    Acceptance, BasinSettings, Checkpoint, Dissociation, EngineUnavailable, NewContacts, Search,
    SearchError, StepRecord, Summary, Totals, WalkerState,
};
pub use observe::{NoOutput, Observer, ObserverError};
