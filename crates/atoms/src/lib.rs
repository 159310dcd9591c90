//! Atomic structures as ASE users know them.
//!
//! A [`Structure`] holds atomic numbers, positions (Å), an optional [`Cell`]
//! whose rows are the lattice vectors, periodicity per axis, the fixed-atom
//! mask, tags and an info map — the fields of ASE's `Atoms`, so that extended
//! XYZ files round-trip between ASE and curvhop. Per-atom vectors are
//! `[f64; 3]`: linear algebra on whole matrices lives in the crates above.
//!
//! ```
//! use curvhop_atoms::{Structure, io};
//!
//! // Water as ASE writes it, one FixAtoms constraint on the oxygen.
//! let text = "3
//! Properties=species:S:1:pos:R:3:move_mask:L:1 energy=-14.2 pbc=\"F F F\"
//! O 0.0 0.0 0.0 F
//! H 0.9572 0.0 0.0 T
//! H -0.24 0.9266 0.0 T
//! ";
//! let frames = io::parse(text, "water.extxyz")?;
//! let water: &Structure = &frames[0];
//! assert_eq!(water.numbers, vec![8, 1, 1]);
//! assert_eq!(water.fixed, vec![true, false, false]);
//! assert!((water.distance(0, 1)? - 0.9572).abs() < 1e-12);
//! // Written back, the file reads as the same structure.
//! let again = io::parse(&io::to_extxyz_string(&frames)?, "again.extxyz")?;
//! assert_eq!(again[0].positions, water.positions);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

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
