//! xtb — GFN-FF, GFN2-xTB, GFN1-xTB and GFN0-xTB — through libxtb's C API.
//!
//! [`Xtb`] calls the library of the xtb program (Debian packages `xtb` and
//! `libxtb-dev`, xtb 6.5) in-process, which the ASE-style driver that runs
//! the `xtb` program once per gradient cannot: no process start-up, no
//! input and output files per call, the GFN-FF topology and the xTB
//! wavefunction kept between calls.
//!
//! **Loading.** libxtb is opened at run time (`libloading`), so curvhop
//! builds and tests without it. The library is looked for at
//! [`XtbOptions::library`], else at `$CURVHOP_LIBXTB`, else as
//! `libxtb.so.6` and `libxtb.so` on the loader's path. Without it every
//! constructor returns [`XtbError::LibraryNotFound`], whose message says to
//! `apt-get install xtb libxtb-dev`.
//!
//! **Environment.** Before the library is first loaded, curvhop sets
//! `OMP_NUM_THREADS`, `OPENBLAS_NUM_THREADS` and `MKL_NUM_THREADS` to 1
//! where they are unset (one thread per calculation, so that independent
//! walkers or jobs share the cores instead of oversubscribing them), and
//! `XTBPATH` to the package's parameter directory (`/usr/share/xtb` for the
//! Debian package; GFN0-xTB reads `param_gfn0-xtb.txt` from there) where it
//! is unset. Set them yourself to override.
//!
//! **Units.** The library works in Bohr and Hartree; positions are converted
//! on the way in and energy and gradient on the way out with
//! [`BOHR_IN_ANGSTROM`] and [`HARTREE_IN_EV`], the values of `ase.units`,
//! so numbers agree with ASE's xtb calculators.
//!
//! **The calculator persists.** One molecule, calculator and results object
//! live between calls behind a mutex; a call moves the atoms
//! (`xtb_updateMolecule`) and reruns the single point. xTB's SCF therefore
//! starts from the previous call's density. The calculator is set up anew
//! ([`Xtb::setups`] counts how often) when
//! - the atoms change (number, order or elements), or the periodicity;
//! - a call belongs to another relaxation than the one the calculator was
//!   set up for ([`Potential::begin_relaxation`], which the local
//!   optimizers of `relax` call at their start, and the basin-hopping
//!   step calls with the minimum its trial was displaced from, so that
//!   GFN-FF's topology is the intact molecule's, not a torn trial's). The
//!   calculator is then set up *at that structure* and moved to the
//!   call's positions, so within one relaxation GFN-FF's topology is the
//!   start's and never changes (a relaxation sees one smooth energy
//!   surface, whatever bonds break on the way), and every relaxation's
//!   result depends on its start alone, not on the calls before it (xTB's
//!   SCF starts from scratch in each relaxation). Walkers relaxing on
//!   several threads each have their own relaxation; calls from them
//!   alternating on one model set it up at each switch;
//! - outside any relaxation (a thread that never called
//!   `begin_relaxation`: single energies), for GFN-FF, when the bond graph
//!   changes. GFN-FF fixes its topology (bonds,
//!   rings, hybridization, topological charges) when the calculator is set
//!   up, as the xtb program does for an optimization; curvhop tracks the
//!   bonds it saw then, i–j bonded when r_ij < 1.2 (R_i + R_j) with Cordero's
//!   covalent radii R, and rebuilds when one of them stretches beyond
//!   1.5 (R_i + R_j) or a new pair comes closer than 1.1 (R_i + R_j). The gap
//!   between the thresholds keeps a bond near the cut-off from triggering a
//!   rebuild at every step;
//! - a call failed (the next one starts clean);
//! - always, when [`XtbOptions::persistent`] is `false`: each result is then
//!   exactly the xtb program's single point at that geometry, independent of
//!   the history of calls, at the cost of speed.
//!
//! Within one setup the energy is a smooth function of the positions, which
//! a local optimizer needs; across a rebuild the GFN-FF energy may jump (new
//! topology), as it does between separate runs of the program.
//!
//! **Periodicity.** Molecules (no periodic axis) with every method; 3-D
//! periodic cells with GFN0-xTB and GFN1-xTB only. libxtb rejects 1-D and
//! 2-D periodicity: for a slab, make all three axes periodic and pad the
//! cell with vacuum along the surface normal (e.g. c = slab thickness +
//! 20 Å) — [`Xtb`] says so when given a slab.
//!
//! **One process, GFN0 or GFN2.** Setting up GFN0-xTB in libxtb 6.5
//! changes the D4 dispersion reference data that every later GFN2-xTB setup
//! reads (GFN2 energies then differ from the program's by ~1e-5 Eh, measured
//! on methane and water; GFN2 set up earlier, and every other pair of
//! methods, are unaffected). So once GFN0-xTB has been set up in a process,
//! setting up GFN2-xTB is an error: run them in separate processes.
//!
//! **Files.** GFN-FF's setup writes `gfnff_topo` and `gfnff_adjacency`
//! into the working directory (libxtb 6.5 hard-codes the names; its C API
//! never reads them back) and would read fragment charges from a `.CHRG`
//! file there. libxtb has no setting for that directory, so each [`Xtb`]
//! makes a private scratch directory (`$TMPDIR/curvhop-xtb-PID-N`, removed
//! when the model is dropped) and every setup runs with the process's
//! working directory changed to it and back, under the library lock: the
//! files never land in the user's directory and a `.CHRG` there is not
//! read (set `charge` instead). The working directory is process-wide, so
//! another thread opening a *relative* path during a setup would resolve
//! it in the scratch directory; curvhop's search opens every output by
//! an absolute path for that reason (its outputs are written while walkers
//! compute). The scratch directory's own path is absolute too. A worker process
//! ([`crate::worker`]) runs in a scratch directory of its own anyway.
//!
//! **Output** is muted; [`XtbOptions::log`] sends the library's full
//! printout to a file instead (overwritten when the process first opens it,
//! then shared by every model logging there).
//!
//! **Threads.** The Fortran library keeps module-level settings, so all
//! calls into it are serialized by one process-wide lock: several [`Xtb`]
//! models may be shared between threads but compute one at a time.

mod ffi;

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Mutex;

use atoms::Structure;
use serde::{Deserialize, Serialize};

use crate::relaxation::RelaxationTracker;
use crate::{Potential, PotentialError, check_buffer};

/// One Bohr in Å (`ase.units.Bohr`, from CODATA 2014).
pub const BOHR_IN_ANGSTROM: f64 = 0.5291772105638411;

/// One Hartree in eV (`ase.units.Hartree`, from CODATA 2014).
pub const HARTREE_IN_EV: f64 = 27.211386024367243;

/// The environment variable naming the libxtb file to load.
pub const LIBRARY_VARIABLE: &str = "CURVHOP_LIBXTB";

/// The Debian packages that provide libxtb and the xtb program.
pub const DEBIAN_PACKAGES: &str = "xtb libxtb-dev";

/// The heaviest element the GFN methods are parametrized for (Rn, Z = 86).
pub const HEAVIEST_ELEMENT: u8 = 86;

/// An xtb Hamiltonian or force field.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Method {
    /// GFN-FF, the generic force field (Spicher and Grimme 2020).
    #[serde(rename = "gfnff")]
    GfnFf,
    /// GFN2-xTB, self-consistent tight binding with multipoles (Bannwarth et al. 2019).
    #[default]
    #[serde(rename = "gfn2")]
    Gfn2,
    /// GFN1-xTB, self-consistent tight binding (Grimme et al. 2017); molecules and 3-D cells.
    #[serde(rename = "gfn1")]
    Gfn1,
    /// GFN0-xTB, non-self-consistent tight binding (Pracht et al. 2019); molecules and 3-D cells.
    #[serde(rename = "gfn0")]
    Gfn0,
}

impl Method {
    /// Every method, in the order the docs list them.
    pub const ALL: [Method; 4] = [Method::GfnFf, Method::Gfn2, Method::Gfn1, Method::Gfn0];

    /// The name used in specs and config files: `gfnff`, `gfn2`, `gfn1`, `gfn0`.
    pub fn name(self) -> &'static str {
        match self {
            Method::GfnFf => "gfnff",
            Method::Gfn2 => "gfn2",
            Method::Gfn1 => "gfn1",
            Method::Gfn0 => "gfn0",
        }
    }

    /// Whether libxtb 6.5 can treat a 3-D periodic cell with this method.
    pub fn supports_periodic(self) -> bool {
        matches!(self, Method::Gfn0 | Method::Gfn1)
    }

    fn parametrization(self) -> ffi::Parametrization {
        match self {
            Method::GfnFf => ffi::Parametrization::GfnFf,
            Method::Gfn2 => ffi::Parametrization::Gfn2,
            Method::Gfn1 => ffi::Parametrization::Gfn1,
            Method::Gfn0 => ffi::Parametrization::Gfn0,
        }
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Method {
    type Err = XtbError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let wanted = text.trim().to_ascii_lowercase();
        Method::ALL
            .into_iter()
            .find(|method| method.name() == wanted)
            .ok_or_else(|| XtbError::UnknownMethod {
                name: text.to_string(),
            })
    }
}

/// Settings of an [`Xtb`] model; the `[potential]` table of a config file
/// with `kind = "xtb"`. Every field has the xtb program's default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct XtbOptions {
    /// The Hamiltonian or force field (default GFN2-xTB).
    pub method: Method,
    /// Total charge in e (the program's `--chrg`).
    pub charge: i32,
    /// Number of unpaired electrons (the program's `--uhf`).
    pub unpaired_electrons: u32,
    /// Numerical accuracy, 1e-4 (tightest) to 1e3; unset keeps the library's
    /// default for the method, which is the xtb program's: 1 for the xTB
    /// methods (`--acc 1`), 0.1 for GFN-FF.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub accuracy: Option<f64>,
    /// Electronic temperature for Fermi smearing in K (the program's `--etemp`, default 300).
    pub electronic_temperature: f64,
    /// SCF iteration limit (the program's `--iterations`, default 250); exceeding it is an error.
    pub max_iterations: u32,
    /// Keep the calculator between calls (default); `false` sets it up anew for every call.
    pub persistent: bool,
    /// Compute in a worker process of the curvhop program (default), so that
    /// a crash inside libxtb fails one step instead of killing the search;
    /// `false` calls libxtb in this process. Honoured where the program
    /// builds the model ([`crate::PotentialConfig::build_with`]).
    pub isolate: bool,
    /// With `isolate`, the longest one evaluation may take, in seconds; a
    /// worker that has not answered by then is killed and the evaluation
    /// fails as a worker death (it costs its step). Default: no limit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timeout: Option<f64>,
    /// A file for the library's printout (default: muted).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub log: Option<PathBuf>,
    /// The libxtb file to load (default: `$CURVHOP_LIBXTB`, then `libxtb.so.6`, `libxtb.so`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub library: Option<PathBuf>,
}

impl Default for XtbOptions {
    fn default() -> Self {
        Self {
            method: Method::Gfn2,
            charge: 0,
            unpaired_electrons: 0,
            accuracy: None,
            electronic_temperature: 300.0,
            max_iterations: 250,
            persistent: true,
            isolate: true,
            timeout: None,
            log: None,
            library: None,
        }
    }
}

impl XtbOptions {
    /// Default options for `method`.
    pub fn new(method: Method) -> Self {
        Self {
            method,
            ..Self::default()
        }
    }

    /// Check every value against the range the library accepts.
    pub fn validate(&self) -> Result<(), XtbError> {
        if let Some(accuracy) = self.accuracy
            && !(1e-4..=1e3).contains(&accuracy)
        {
            return Err(XtbError::InvalidOption {
                option: "accuracy",
                value: accuracy.to_string(),
                expected: "a number from 0.0001 to 1000",
            });
        }
        if !(self.electronic_temperature.is_finite() && self.electronic_temperature >= 0.0) {
            return Err(XtbError::InvalidOption {
                option: "electronic_temperature",
                value: self.electronic_temperature.to_string(),
                expected: "a temperature in K, zero or positive",
            });
        }
        if self.max_iterations == 0 || i32::try_from(self.max_iterations).is_err() {
            return Err(XtbError::InvalidOption {
                option: "max_iterations",
                value: self.max_iterations.to_string(),
                expected: "a positive number of SCF iterations",
            });
        }
        if let Some(timeout) = self.timeout
            && !(timeout.is_finite() && timeout > 0.0)
        {
            return Err(XtbError::InvalidOption {
                option: "timeout",
                value: timeout.to_string(),
                expected: "a time in seconds, greater than zero",
            });
        }
        if i32::try_from(self.unpaired_electrons).is_err() {
            return Err(XtbError::InvalidOption {
                option: "unpaired_electrons",
                value: self.unpaired_electrons.to_string(),
                expected: "a small non-negative number of unpaired electrons",
            });
        }
        Ok(())
    }
}

/// Why an [`Xtb`] model could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum XtbError {
    /// libxtb could not be loaded.
    #[error(
        "libxtb could not be loaded (tried {tried}): {reason}; install it with \
         `apt-get install {DEBIAN_PACKAGES}` (Debian/Ubuntu), or set {LIBRARY_VARIABLE} \
         to the path of libxtb.so"
    )]
    LibraryNotFound {
        /// The locations tried, comma-separated.
        tried: String,
        /// The dynamic loader's message for the last one.
        reason: String,
    },
    /// A method name other than gfnff, gfn2, gfn1, gfn0.
    #[error("unknown xtb method `{name}`; expected one of gfnff, gfn2, gfn1, gfn0")]
    UnknownMethod {
        /// The name given.
        name: String,
    },
    /// An option outside the range the library accepts.
    #[error("xtb option `{option}` = {value}: expected {expected}")]
    InvalidOption {
        /// The option's name, as in the config file.
        option: &'static str,
        /// The value given.
        value: String,
        /// What is accepted.
        expected: &'static str,
    },
    /// The library failed while setting up (e.g. the log file could not be opened).
    #[error("libxtb: {0}")]
    Library(String),
}

impl From<XtbError> for PotentialError {
    fn from(error: XtbError) -> Self {
        match error {
            XtbError::InvalidOption {
                option,
                value,
                expected,
            } => PotentialError::InvalidParameter {
                model: "xtb".into(),
                name: option.into(),
                reason: format!("{value}: expected {expected}"),
            },
            XtbError::UnknownMethod { .. } => PotentialError::InvalidParameter {
                model: "xtb".into(),
                name: "method".into(),
                reason: error.to_string(),
            },
            XtbError::LibraryNotFound { .. } | XtbError::Library(_) => PotentialError::Engine {
                model: "xtb".into(),
                message: error.to_string(),
            },
        }
    }
}

/// What the current calculator was set up for.
struct Setup {
    numbers: Vec<u8>,
    pbc: [bool; 3],
    /// GFN-FF only: the bonds (i < j) at setup, sorted.
    bonds: Vec<(usize, usize)>,
    /// The relaxation it was set up for ([`crate::Relaxation::token`]).
    relaxation: Option<u64>,
}

/// The mutable part of an [`Xtb`]: the library objects and reusable buffers.
struct State {
    engine: ffi::Engine,
    setup: Option<Setup>,
    setups: usize,
    positions: Vec<f64>,
    gradient: Vec<f64>,
}

/// An xtb model (GFN-FF, GFN2-xTB, GFN1-xTB or GFN0-xTB) computed by libxtb in-process.
///
/// ```no_run
/// use curvhop_potentials::Potential;
/// use curvhop_potentials::xtb::{Method, Xtb, XtbOptions};
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// let water = atoms::Structure::new(
///     vec![8, 1, 1],
///     vec![[0.0, 0.0, 0.0], [0.96, 0.0, 0.0], [-0.24, 0.93, 0.0]],
/// );
/// let xtb = Xtb::new(XtbOptions::new(Method::GfnFf))?;
/// let mut forces = vec![[0.0; 3]; water.len()];
/// let energy = xtb.energy_forces(&water, &mut forces)?; // eV, eV/Å
/// # let _ = energy;
/// # Ok(())
/// # }
/// ```
pub struct Xtb {
    options: XtbOptions,
    name: String,
    library: String,
    api_version: i32,
    state: Mutex<State>,
    relaxations: RelaxationTracker,
    scratch: PathBuf,
}

impl Drop for Xtb {
    fn drop(&mut self) {
        // Best effort: a leftover directory in $TMPDIR harms nothing.
        let _ = std::fs::remove_dir_all(&self.scratch);
    }
}

impl fmt::Debug for Xtb {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Xtb")
            .field("options", &self.options)
            .field("library", &self.library)
            .finish_non_exhaustive()
    }
}

/// Bonded at setup when r < this × (R_i + R_j).
const BOND_FACTOR: f64 = 1.2;
/// A setup bond counts as broken beyond this × (R_i + R_j).
const BROKEN_FACTOR: f64 = 1.5;
/// A new bond counts as formed below this × (R_i + R_j).
const FORMED_FACTOR: f64 = 1.1;

impl Xtb {
    /// Load libxtb and prepare a model with `options` (the calculator itself
    /// is set up at the first call, for that call's structure).
    pub fn new(options: XtbOptions) -> Result<Self, XtbError> {
        options.validate()?;
        let api = load_library(&options)?;
        let engine = {
            let lock = ffi::lock_library();
            ffi::Engine::new(api, &lock, options.log.as_deref()).map_err(XtbError::Library)?
        };
        let scratch = crate::new_scratch_directory("xtb").map_err(XtbError::Library)?;
        Ok(Self {
            name: format!("xtb:{}", options.method),
            library: api.location.clone(),
            api_version: api.api_version,
            options,
            state: Mutex::new(State {
                engine,
                setup: None,
                setups: 0,
                positions: Vec::new(),
                gradient: Vec::new(),
            }),
            relaxations: RelaxationTracker::new(),
            scratch,
        })
    }

    /// The private directory the library's setup files are written to (see the module docs).
    pub fn scratch_directory(&self) -> &Path {
        &self.scratch
    }

    /// A model with the default options for `method`.
    pub fn with_method(method: Method) -> Result<Self, XtbError> {
        Self::new(XtbOptions::new(method))
    }

    /// The options this model was made with.
    pub fn options(&self) -> &XtbOptions {
        &self.options
    }

    /// Where libxtb was loaded from.
    pub fn library_location(&self) -> &str {
        &self.library
    }

    /// libxtb's C API version (10000 · major + 100 · minor + patch).
    pub fn api_version(&self) -> i32 {
        self.api_version
    }

    /// How many times the calculator has been set up so far (see the module docs for when).
    pub fn setups(&self) -> usize {
        self.lock_state().setups
    }

    fn lock_state(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|poisoned| {
            // A panic mid-call may have left the library objects half
            // updated: forget the setup so that the next call starts clean.
            let mut state = poisoned.into_inner();
            state.setup = None;
            state
        })
    }

    fn engine_error(&self, message: String) -> PotentialError {
        PotentialError::Engine {
            model: self.name.clone(),
            message,
        }
    }

    fn unsupported(&self, reason: String) -> PotentialError {
        PotentialError::Unsupported {
            model: self.name.clone(),
            reason,
        }
    }

    /// Check that libxtb can treat `structure` with this method: atoms H to
    /// Rn, finite positions, no periodicity or 3-D periodicity with a cell
    /// (GFN1/GFN0 only).
    pub fn check_structure(&self, structure: &Structure) -> Result<(), PotentialError> {
        if structure.is_empty() {
            return Err(self.unsupported("the structure has no atoms".into()));
        }
        if structure.positions.len() != structure.len() {
            return Err(self.unsupported(format!(
                "{} positions for {} atoms",
                structure.positions.len(),
                structure.len()
            )));
        }
        if let Some(index) = structure
            .positions
            .iter()
            .position(|p| p.iter().any(|x| !x.is_finite()))
        {
            return Err(self.unsupported(format!("atom {index} has a non-finite position")));
        }
        if let Some((index, &number)) = structure
            .numbers
            .iter()
            .enumerate()
            .find(|&(_, &z)| z == 0 || z > HEAVIEST_ELEMENT)
        {
            return Err(PotentialError::UnknownElement {
                model: self.name.clone(),
                symbol: atoms::elements::by_number(number)
                    .map_or_else(|| format!("Z={number}"), |e| e.symbol.to_string()),
                index,
            });
        }
        let periodic_axes = structure.pbc.iter().filter(|&&p| p).count();
        match periodic_axes {
            0 => Ok(()),
            3 => {
                if !self.options.method.supports_periodic() {
                    return Err(self.unsupported(format!(
                        "libxtb 6.5 has no periodic {}; use gfn1 or gfn0 for a periodic cell",
                        self.options.method
                    )));
                }
                match &structure.cell {
                    Some(cell) if cell.volume().abs() > 1e-6 => Ok(()),
                    _ => Err(self.unsupported(
                        "the structure is periodic but has no cell of non-zero volume".into(),
                    )),
                }
            }
            _ => Err(self.unsupported(format!(
                "libxtb rejects {periodic_axes}-D periodicity (pbc = {:?}); it treats molecules \
                 (no periodic axis) or 3-D periodic cells only: for a slab, make all three axes \
                 periodic and pad the cell with vacuum along the surface normal \
                 (c = slab thickness + 20 Å or more), then use gfn1 or gfn0",
                structure.pbc
            ))),
        }
    }
}

/// Run `work` with the process's working directory changed to `directory`,
/// and back (see the module docs for why; the caller holds the library lock).
fn in_directory<T>(
    directory: &Path,
    _lock: &ffi::LibraryLock,
    work: impl FnOnce() -> Result<T, String>,
) -> Result<T, String> {
    let previous = std::env::current_dir()
        .map_err(|error| format!("cannot read the working directory: {error}"))?;
    std::env::set_current_dir(directory).map_err(|error| {
        format!(
            "cannot enter the scratch directory {}: {error}",
            directory.display()
        )
    })?;
    let result = work();
    std::env::set_current_dir(&previous).map_err(|error| {
        format!(
            "cannot return to the working directory {}: {error}",
            previous.display()
        )
    })?;
    result
}

/// Find and load libxtb as the options and environment say.
fn load_library(options: &XtbOptions) -> Result<&'static ffi::Api, XtbError> {
    let explicit = options
        .library
        .as_ref()
        .map(|path| path.to_string_lossy().into_owned())
        .or_else(|| {
            std::env::var_os(LIBRARY_VARIABLE)
                .filter(|value| !value.is_empty())
                .map(|value| value.to_string_lossy().into_owned())
        });
    let candidates: Vec<String> = match explicit {
        Some(location) => vec![location],
        None => ffi::DEFAULT_NAMES.iter().map(|s| s.to_string()).collect(),
    };
    let mut reason = String::new();
    for location in &candidates {
        match ffi::load(location) {
            Ok(api) => return Ok(api),
            Err(error) => reason = error,
        }
    }
    Err(XtbError::LibraryNotFound {
        tried: candidates.join(", "),
        reason,
    })
}

/// Covalent radius in Å (Cordero 2008) of atomic number `z`.
fn covalent_radius(z: u8) -> f64 {
    atoms::elements::by_number(z).map_or(1.5, |e| e.covalent_radius)
}

fn squared_distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum()
}

/// Pairs i < j closer than `factor` × (R_i + R_j), in order (molecules only).
fn bonds(structure: &Structure, factor: f64) -> Vec<(usize, usize)> {
    let radii: Vec<f64> = structure
        .numbers
        .iter()
        .map(|&z| covalent_radius(z))
        .collect();
    let mut bonds = Vec::new();
    for i in 0..structure.len() {
        for j in i + 1..structure.len() {
            let limit = factor * (radii[i] + radii[j]);
            if squared_distance(structure.positions[i], structure.positions[j]) < limit * limit {
                bonds.push((i, j));
            }
        }
    }
    bonds
}

/// Whether the bond graph of `structure` has left `setup_bonds` (see the module docs).
fn bond_graph_changed(structure: &Structure, setup_bonds: &[(usize, usize)]) -> bool {
    let radius = |i: usize| covalent_radius(structure.numbers[i]);
    let broken = setup_bonds.iter().any(|&(i, j)| {
        let limit = BROKEN_FACTOR * (radius(i) + radius(j));
        squared_distance(structure.positions[i], structure.positions[j]) > limit * limit
    });
    broken
        || bonds(structure, FORMED_FACTOR)
            .iter()
            .any(|bond| setup_bonds.binary_search(bond).is_err())
}

fn lattice_in_bohr(structure: &Structure) -> Option<[f64; 9]> {
    if !structure.is_periodic() {
        return None;
    }
    let cell = structure.cell.as_ref()?;
    let mut lattice = [0.0; 9];
    for (row, vector) in cell.vectors().iter().enumerate() {
        for k in 0..3 {
            lattice[3 * row + k] = vector[k] / BOHR_IN_ANGSTROM;
        }
    }
    Some(lattice)
}

impl Potential for Xtb {
    fn name(&self) -> &str {
        &self.name
    }

    fn begin_relaxation(&self, start: &Structure) {
        self.relaxations.begin(start);
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        check_buffer(structure, forces)?;
        self.check_structure(structure)?;
        let method = self.options.method;
        let mut guard = self.lock_state();
        let state = &mut *guard;
        state.positions.clear();
        state.positions.extend(
            structure
                .positions
                .iter()
                .flat_map(|p| p.map(|x| x / BOHR_IN_ANGSTROM)),
        );
        state.gradient.clear();
        state.gradient.resize(3 * structure.len(), 0.0);
        let lattice = lattice_in_bohr(structure);

        // The relaxation this call belongs to, if its start has these atoms.
        let relaxation = self.relaxations.current().filter(|r| {
            self.options.persistent
                && r.start.numbers == structure.numbers
                && r.start.pbc == structure.pbc
        });
        let reusable = self.options.persistent
            && state.engine.is_set_up()
            && state.setup.as_ref().is_some_and(|setup| {
                setup.numbers == structure.numbers
                    && setup.pbc == structure.pbc
                    && match &relaxation {
                        Some(r) => setup.relaxation == Some(r.token),
                        None => {
                            !(method == Method::GfnFf
                                && bond_graph_changed(structure, &setup.bonds))
                        }
                    }
            });

        let lock = ffi::lock_library();
        let prepared = if reusable {
            state.engine.update(&lock, &state.positions, lattice)
        } else {
            state.setup = None;
            // Set up at the relaxation's start (its topology), then move to this call's positions.
            let origin: &Structure = relaxation.as_ref().map_or(structure, |r| &r.start);
            let origin_positions: Vec<f64> = origin
                .positions
                .iter()
                .flat_map(|p| p.map(|x| x / BOHR_IN_ANGSTROM))
                .collect();
            let moved = origin.positions != structure.positions || origin.cell != structure.cell;
            let numbers: Vec<i32> = structure.numbers.iter().map(|&z| i32::from(z)).collect();
            let molecule = ffi::MoleculeInput {
                numbers: &numbers,
                positions: &origin_positions,
                charge: f64::from(self.options.charge),
                // Validated to fit by `XtbOptions::validate`.
                unpaired: i32::try_from(self.options.unpaired_electrons).unwrap_or(i32::MAX),
                lattice: lattice_in_bohr(origin),
                periodic: structure.pbc,
            };
            let settings = ffi::CalculatorSettings {
                accuracy: self.options.accuracy,
                electronic_temperature: self.options.electronic_temperature,
                max_iterations: i32::try_from(self.options.max_iterations).unwrap_or(i32::MAX),
            };
            let engine = &mut state.engine;
            in_directory(&self.scratch, &lock, || {
                engine.setup(&lock, &molecule, method.parametrization(), settings)
            })
            .and_then(|()| {
                state.setups += 1;
                state.setup = Some(Setup {
                    numbers: structure.numbers.clone(),
                    pbc: structure.pbc,
                    bonds: if method == Method::GfnFf {
                        bonds(origin, BOND_FACTOR)
                    } else {
                        Vec::new()
                    },
                    relaxation: relaxation.as_ref().map(|r| r.token),
                });
                if moved {
                    state.engine.update(&lock, &state.positions, lattice)
                } else {
                    Ok(())
                }
            })
        };
        let result = prepared.and_then(|()| state.engine.singlepoint(&lock, &mut state.gradient));
        let energy = match result {
            Ok(energy) => energy,
            Err(message) => {
                // Start clean next time: the SCF may have left a bad density.
                state.engine.clear(&lock);
                state.setup = None;
                let hint = if message.contains("did not converge") {
                    format!(
                        " (SCF limit max_iterations = {}; raise it or the electronic \
                         temperature, or check the geometry)",
                        self.options.max_iterations
                    )
                } else {
                    String::new()
                };
                return Err(self.engine_error(format!("{message}{hint}")));
            }
        };
        drop(lock);

        let force_unit = HARTREE_IN_EV / BOHR_IN_ANGSTROM;
        for (force, gradient) in forces.iter_mut().zip(state.gradient.chunks_exact(3)) {
            *force = [
                -gradient[0] * force_unit,
                -gradient[1] * force_unit,
                -gradient[2] * force_unit,
            ];
        }
        let energy = energy * HARTREE_IN_EV;
        if !energy.is_finite() || forces.iter().flatten().any(|f| !f.is_finite()) {
            state.setup = None;
            return Err(PotentialError::NonFinite {
                model: self.name.clone(),
            });
        }
        Ok(energy)
    }
}
