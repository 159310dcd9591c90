//! Energy models behind one [`Potential`] trait: energy in eV, forces in eV/Å.
//!
//! Forces are written into a caller-provided buffer so that the local
//! optimizer's hot loop does not allocate. Every model is `Send + Sync` so that
//! independent walkers can share it.
//!
//! - [`LennardJones`] and [`Morse`] (Cambridge Cluster Database form): plain
//!   `Copy` parameter structs, reduced units by default, exact without a
//!   cutoff, energy shifted to zero at a cutoff if one is set (periodic
//!   structures need one). A direct O(N²) loop below [`DIRECT_LOOP_LIMIT`]
//!   atoms, a Verlet list above.
//! - [`Emt`]: ASE's EMT to the last digits, for Al Cu Ag Au Ni Pd Pt H C N O
//!   ([`EMT_PARAMETERS`]), periodic or not.
//! - [`Valence`]: an embedded UFF-style force field built from a reference
//!   structure's bonds (Morse stretches that can break, harmonic-cosine
//!   bends, UFF torsions and inversions, 12-6 van der Waals), for H C N O F
//!   Si P S Cl Br I; every constant in [`valence::parameters`].
//! - [`Composite`]: models over atom selections (e.g. valence molecule + EMT
//!   slab) plus a [`LennardJonesCoupling`] between them (UFF and INTERFACE-FF
//!   parameters, Lorentz–Berthelot mixing, periodic images).
//! - [`PotentialConfig`]: the `[potential]` table of a config file and the
//!   `--potential SPEC` of the command line, built into a `Box<dyn Potential>`.
//! - [`worker::WorkerPotential`]: any of these computed in a child process
//!   (a worker) over pipes, so that a crash of foreign code (libxtb) kills
//!   the worker, not the search; [`relaxation`]: which relaxation a call
//!   belongs to ([`Potential::begin_relaxation`]).
//! - [`ipi::IpiServer`]: curvhop as an i-PI socket server, the energy
//!   computed by whichever engine connects as a client (ASE calculators,
//!   CP2K, LAMMPS, i-PI's driver), over Unix or TCP sockets.
//! - Neighbour lists are [`atoms::neighbours`]' cell and Verlet lists, with
//!   a canonical pair order so that results are bit-for-bit reproducible;
//!   each model family keeps one list per thread (see `pair.rs`, `emt.rs`).
//!
//! ```
//! use atoms::Structure;
//! use curvhop_potentials::{LennardJones, Potential};
//!
//! // A Lennard-Jones dimer (ε = σ = 1) at r = 1.2 σ: E = 4(r⁻¹² − r⁻⁶),
//! // and the force on each atom is −dE/dr along the bond.
//! let r: f64 = 1.2;
//! let dimer = Structure::new(vec![18, 18], vec![[0.0; 3], [r, 0.0, 0.0]]);
//! let mut forces = vec![[0.0; 3]; 2];
//! let energy = LennardJones::default().energy_forces(&dimer, &mut forces)?;
//! assert!((energy - 4.0 * (r.powi(-12) - r.powi(-6))).abs() < 1e-12);
//! let de_dr = 4.0 * (-12.0 * r.powi(-13) + 6.0 * r.powi(-7));
//! assert!((forces[1][0] + de_dr).abs() < 1e-12 && (forces[0][0] - de_dr).abs() < 1e-12);
//! # Ok::<(), curvhop_potentials::PotentialError>(())
//! ```

use atoms::Structure;

pub mod composite;
pub mod config;
pub mod emt;
pub mod ipi;
mod lanes;
pub mod lennard_jones;
pub mod morse;
mod pair;
pub mod relaxation;
pub mod valence;
pub mod worker;
pub mod xtb;

pub use composite::{Composite, CouplingOptions, LennardJonesCoupling};
pub use config::{ParameterOverrides, PotentialConfig};
pub use emt::{EMT_PARAMETERS, Emt, EmtParameters};
pub use ipi::{IpiOptions, IpiServer};
pub use lennard_jones::LennardJones;
pub use morse::Morse;
pub use pair::DIRECT_LOOP_LIMIT;
pub use relaxation::{Relaxation, RelaxationTracker};
pub use valence::{Valence, ValenceOptions};
pub use worker::WorkerPotential;

/// A new private directory `$TMPDIR/curvhop-KIND-PID-N` for an engine's
/// files (unique in the process), by its absolute path: an in-process xtb
/// setup on another thread changes the working directory, so a relative
/// `TMPDIR` would be resolved again from elsewhere. The error names the
/// directory.
pub(crate) fn new_scratch_directory(kind: &str) -> Result<std::path::PathBuf, String> {
    static MADE: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = MADE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let directory = std::env::temp_dir().join(format!("curvhop-{kind}-{}-{n}", std::process::id()));
    std::fs::create_dir_all(&directory)
        .and_then(|()| std::path::absolute(&directory))
        .map_err(|error| format!("cannot make the directory {}: {error}", directory.display()))
}

impl From<atoms::NeighbourError> for PotentialError {
    fn from(error: atoms::NeighbourError) -> Self {
        PotentialError::Unsupported {
            model: "neighbour list".into(),
            reason: error.to_string(),
        }
    }
}

/// Why a model could not give an energy.
///
/// Serializable so that a worker process can hand its error to the parent
/// unchanged (see [`worker`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error, serde::Serialize, serde::Deserialize)]
pub enum PotentialError {
    /// The model has no parameters for an element in the structure.
    #[error("{model} has no parameters for element {symbol} (atom {index})")]
    UnknownElement {
        /// The model's name.
        model: String,
        /// The element's symbol.
        symbol: String,
        /// The first atom of that element.
        index: usize,
    },
    /// The structure cannot be treated by this model (e.g. a periodicity it does not support).
    #[error("{model} cannot treat this structure: {reason}")]
    Unsupported {
        /// The model's name.
        model: String,
        /// What is wrong, in words.
        reason: String,
    },
    /// A `--potential` SPEC or `kind` that names no model.
    #[error("unknown potential `{found}`; allowed: {allowed}")]
    UnknownModel {
        /// What was given.
        found: String,
        /// The model names accepted, comma-separated.
        allowed: String,
    },
    /// A model parameter is out of range (e.g. σ ≤ 0, a NaN cutoff).
    #[error("{model}: parameter `{name}`: {reason}")]
    InvalidParameter {
        /// The model's name.
        model: String,
        /// The parameter's name as in the config file.
        name: String,
        /// What is wrong and what was expected.
        reason: String,
    },
    /// The forces buffer does not have one entry per atom.
    #[error("forces buffer has {found} entries for {expected} atoms")]
    BufferLength {
        /// The number of atoms.
        expected: usize,
        /// The buffer's length.
        found: usize,
    },
    /// The energy or a force came out NaN or infinite.
    #[error("{model} returned a non-finite energy or force")]
    NonFinite {
        /// The model's name.
        model: String,
    },
    /// An external engine failed (library error, SCF not converged, socket closed …).
    #[error("{model}: {message}")]
    Engine {
        /// The model's name.
        model: String,
        /// The engine's message.
        message: String,
    },
    /// The worker process computing a model died (a signal such as SIGSEGV,
    /// an exit, or a broken pipe); the next call starts a new worker.
    #[error("{model}: worker process (pid {pid}) died: {status}")]
    WorkerDied {
        /// The model the worker computed, e.g. `xtb:gfnff`.
        model: String,
        /// The worker's process id.
        pid: u32,
        /// How it ended, e.g. `killed by signal 11 (SIGSEGV)`, with its last words on stderr.
        status: String,
    },
    /// No engine was connected to a socket server for this long: the run
    /// cannot go on until one is started.
    #[error("{model}: no client connected to {address} for {seconds:.0} s; start {hint}")]
    NoClient {
        /// The model's name.
        model: String,
        /// The address listened on, e.g. `unix:/tmp/ipi_curvhop`.
        address: String,
        /// Seconds waited without any client.
        seconds: f64,
        /// What to start, in words.
        hint: String,
    },
}

impl PotentialError {
    /// Whether this is the death of a worker process ([`PotentialError::WorkerDied`]).
    pub fn is_worker_death(&self) -> bool {
        matches!(self, PotentialError::WorkerDied { .. })
    }

    /// Whether the run cannot go on until the user acts ([`PotentialError::NoClient`]).
    pub fn stops_run(&self) -> bool {
        matches!(self, PotentialError::NoClient { .. })
    }
}

/// An energy model: energy in eV and forces in eV/Å for a [`Structure`].
///
/// Models in reduced units (Lennard-Jones, Morse with ε = σ = 1) return energies in units of ε.
pub trait Potential: Send + Sync {
    /// A short name for logs, e.g. `"emt"`.
    fn name(&self) -> &str;

    /// The interaction range in Å, if the model has one.
    fn cutoff(&self) -> Option<f64> {
        None
    }

    /// The energy (eV), writing the forces (eV/Å, one per atom) into `forces`.
    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError>;

    /// A relaxation starts at `start` on the calling thread; the evaluations
    /// this thread makes until its next call belong to it.
    ///
    /// Models with state between calls use it to keep that state fixed
    /// within one relaxation and history-independent across relaxations:
    /// xtb sets its calculator up anew here (GFN-FF's topology then comes
    /// from `start` and stays until the next relaxation). The default does
    /// nothing.
    fn begin_relaxation(&self, start: &Structure) {
        let _ = start;
    }

    /// Counters of an engine behind the model (e.g. the i-PI server's
    /// clients, evaluations, requeues), as `summary.json` shows them; `None`
    /// for models without any.
    fn statistics(&self) -> Option<serde_json::Value> {
        None
    }

    /// The energy alone (eV). Models that can skip the forces override this.
    fn energy(&self, structure: &Structure) -> Result<f64, PotentialError> {
        let mut forces = vec![[0.0; 3]; structure.len()];
        self.energy_forces(structure, &mut forces)
    }
}

/// Check that `forces` has one entry per atom of `structure`.
pub fn check_buffer(structure: &Structure, forces: &[[f64; 3]]) -> Result<(), PotentialError> {
    if forces.len() == structure.len() {
        Ok(())
    } else {
        Err(PotentialError::BufferLength {
            expected: structure.len(),
            found: forces.len(),
        })
    }
}
