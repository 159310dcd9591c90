//! End-to-end tests: the `curvhop` program run as a user runs it, on the data
//! bundled under `tests/data`.

mod common;
mod coords;
mod energy;
mod exit_codes;
mod hostile;
mod ipi;
mod moves;
mod relax;
mod reliability;
mod search;
mod valence;
mod version;
mod xtb;
