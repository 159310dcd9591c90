//! Atomic structures as ASE users know them.
//!
//! A [`Structure`] holds atomic numbers, positions (Å), an optional [`Cell`]
//! whose rows are the lattice vectors, periodicity per axis, the fixed-atom
//! mask, tags and an info map — the fields of ASE's `Atoms`, so that extended
//! XYZ files round-trip between ASE and curvhop. Per-atom vectors are
//! `[f64; 3]`: linear algebra on whole matrices lives in the crates above.

pub mod cell;
pub mod elements;
pub mod io;
pub mod neighbours;
pub mod selection;
pub mod structure;
pub mod superpose;
pub mod vector;

pub use cell::{Cell, CellError, Lattice};
pub use elements::{ELEMENTS, Element};
pub use io::ReadError;
pub use neighbours::{CellList, ListedPair, NeighbourError, Pair, VerletList, neighbour_pairs};
pub use selection::{Selection, SelectionError, select};
pub use structure::{InfoValue, PerAtom, Structure, StructureError};
