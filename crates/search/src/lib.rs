//! Global structure search: basin hopping with Cartesian and curvilinear trial
//! moves, local optimizers, dissociation and duplicate detection, the minima
//! store, checkpoints and observers.
//!
//! The search loop is a step function plus observers; it knows nothing of files.

pub mod basin;
pub mod classify;
pub mod config;
pub mod geometry;
pub mod moves;
pub mod observe;
pub mod output;
pub mod relax;
pub mod rng;
pub mod select;
pub mod sites;
pub mod store;

pub use basin::{
    Acceptance, BasinSettings, Checkpoint, EngineUnavailable, NewContacts, Search, SearchError,
    StepRecord, Summary, Totals, WalkerState,
};
pub use observe::{NoOutput, Observer, ObserverError};
pub use relax::{
    FireOptions, OptimizerKind, Progress, RelaxError, RelaxOptions, Relaxed, relax, relax_further,
    relax_observed,
};
