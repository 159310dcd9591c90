//! Local minima and their identity: structure comparison under atom
//! permutations, rigid motion and surface symmetry, the store of distinct
//! minima, dissociation classification and adsorption sites.

pub mod classify;
pub mod geometry;
pub mod sites;
pub mod store;
