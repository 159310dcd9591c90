//! Global structure search: basin hopping with Cartesian and curvilinear trial
//! moves, walkers, checkpoints and observers. Local relaxation comes from the
//! `relax` layer, the identity and store of minima from the `minima` layer.
//!
//! The search loop is a step function plus observers; it knows nothing of files.

pub mod basin;
pub mod config;
pub mod moves;
pub mod observe;
pub mod output;
pub mod report;
pub mod rng;

pub use basin::{
    Acceptance, BasinSettings, Checkpoint, NewContacts, Search, SearchError, StepRecord, Summary,
    Totals, WalkerState,
};
pub use observe::{NoOutput, Observer, ObserverError};
