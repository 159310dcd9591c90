//! Choosing and configuring an energy model: the `[potential]` table of a
//! config file, the `--potential SPEC` flag and parameter overrides.
//!
//! ```toml
//! [potential]
//! kind = "lj"        # "lj" | "morse" | "emt" | "valence" | "composite" | "xtb" | "ipi"
//! epsilon = 1.0      # eV (reduced units by default)
//! sigma = 1.0        # Å
//! cutoff = 2.5       # Å; omitted: every pair (clusters only)
//! ```
//!
//! The valence force field takes its options (all optional, defaults shown):
//!
//! ```toml
//! [potential]
//! kind = "valence"
//! bond_tolerance = 0.5   # Å added to the covalent radii for bonding
//! break_start = 0.75     # Å of stretch where a bond starts to break …
//! break_end = 1.5        # … and where it is broken
//! cutoff = 12.0          # Å, van der Waals
//! switch_start = 10.0    # Å, van der Waals switched to zero from here
//! ```
//!
//! A composite model names its parts by atom selection (`all`, `tag:K`,
//! `tag:0-2`, `index:0-3,7`, `element:C,H`, `fixed`, `free`; the grammar of
//! [`atoms::selection`]), each with a model and
//! that model's options, and the coupling between parts (Lennard-Jones with
//! UFF/INTERFACE parameters by default; `kind = "none"` for none):
//!
//! ```toml
//! [potential]
//! kind = "composite"
//! [[potential.parts]]
//! atoms = "tag:0"
//! kind = "valence"
//! [[potential.parts]]
//! atoms = "element:Ag"
//! kind = "emt"
//! # periodic = false   # a part may ignore the cell (isolated molecule)
//! [potential.coupling]
//! kind = "lj"
//! cutoff = 12.0          # Å
//! switch_start = 10.0    # Å
//! epsilon_scale = 1.0    # factor on every mixed ε
//! ```
//!
//! xtb (the xtb program's library, loaded at run time; see [`crate::xtb`])
//! takes the method and the program's options (all optional, defaults shown;
//! `accuracy` unset keeps the library's default, 1 for the xTB methods and
//! 0.1 for GFN-FF as the program uses):
//!
//! ```toml
//! [potential]
//! kind = "xtb"
//! method = "gfn2"              # "gfnff" | "gfn2" | "gfn1" | "gfn0"
//! charge = 0                   # e
//! unpaired_electrons = 0
//! electronic_temperature = 300.0   # K
//! max_iterations = 250         # SCF
//! persistent = true            # keep the calculator between calls
//! isolate = true               # compute in a worker process (curvhop program)
//! # timeout = 60.0             # s per evaluation in the worker, then kill it (default: none)
//! # accuracy = 1.0             # 1e-4 … 1e3
//! # log = "xtb.log"            # the library's printout (default: muted)
//! # library = "/usr/lib/x86_64-linux-gnu/libxtb.so.6"
//! ```
//!
//! An i-PI socket server (see [`crate::ipi`]): the engine is whatever
//! client connects to `address`:
//!
//! ```toml
//! [potential]
//! kind = "ipi"
//! address = "unix:curvhop"     # /tmp/ipi_curvhop; or "tcp:31415", "tcp:HOST:PORT"
//! clients = 1                  # how many to expect (and launch with `command`)
//! timeout = 600.0              # s per evaluation, and without any client
//! # command = "python ../../client.py {name}"   # launched per client, restarted
//! # init = ""                  # the INIT string for clients that ask
//! ```
//!
//! Misspelt keys are errors naming the key and the allowed ones. New models
//! (valence, composite, xtb, i-PI) are added as new variants of
//! [`PotentialConfig`] with their own parameter struct, a name in
//! [`PotentialConfig::KINDS`], an arm in [`PotentialConfig::from_spec`] and
//! one in [`PotentialConfig::build`].

use atoms::Structure;
use serde::{Deserialize, Serialize};

use crate::composite::{Composite, CouplingOptions, LennardJonesCoupling, Part, sub_structure};
use crate::ipi::{IpiOptions, IpiServer};
use crate::valence::{Valence, ValenceOptions};
use crate::worker::{WorkerCommand, WorkerPotential};
use crate::xtb::{Method, Xtb, XtbOptions};
use crate::{Emt, LennardJones, Morse, Potential, PotentialError};

/// Which energy model, with its parameters: the `[potential]` table of a config file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind")]
#[non_exhaustive]
pub enum PotentialConfig {
    /// Lennard-Jones (`kind = "lj"`).
    #[serde(rename = "lj")]
    LennardJones(LennardJonesConfig),
    /// Morse, Cambridge Cluster Database form (`kind = "morse"`).
    #[serde(rename = "morse")]
    Morse(MorseConfig),
    /// Effective-medium theory as ASE's EMT (`kind = "emt"`).
    #[serde(rename = "emt")]
    Emt(EmtConfig),
    /// The embedded valence force field with breakable bonds (`kind = "valence"`).
    #[serde(rename = "valence")]
    Valence(ValenceOptions),
    /// A sum of models over atom selections plus their coupling (`kind = "composite"`).
    #[serde(rename = "composite")]
    Composite(CompositeConfig),
    /// GFN-FF or GFN2/GFN1/GFN0-xTB through libxtb (`kind = "xtb"`).
    #[serde(rename = "xtb")]
    Xtb(XtbOptions),
    /// Any engine connected as a client to curvhop's i-PI socket server (`kind = "ipi"`).
    #[serde(rename = "ipi")]
    Ipi(IpiOptions),
}

/// Parameters of `kind = "composite"`: the parts and the coupling between them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CompositeConfig {
    /// The parts (`[[potential.parts]]`), each an atom selection and a model.
    pub parts: Vec<PartConfig>,
    /// The coupling between parts (`[potential.coupling]`; default Lennard-Jones).
    #[serde(default)]
    pub coupling: CouplingConfig,
}

/// One `[[potential.parts]]` table: `atoms = SEL`, `kind = …` and that model's options.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartConfig {
    /// The atom selection, e.g. `"tag:0"` or `"element:Ag"` (the grammar of [`atoms::selection`]).
    pub atoms: atoms::Selection,
    /// `false` to evaluate the part without the structure's cell and
    /// periodicity (an isolated molecule; default `true`).
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    pub periodic: bool,
    /// The model for those atoms, with its options.
    #[serde(flatten)]
    pub model: PotentialConfig,
}

/// The `[potential.coupling]` table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind")]
pub enum CouplingConfig {
    /// 12-6 Lennard-Jones, UFF for non-metals and INTERFACE for fcc metals (`kind = "lj"`).
    #[serde(rename = "lj")]
    LennardJones(CouplingOptions),
    /// Parts do not interact (`kind = "none"`).
    #[serde(rename = "none")]
    None,
}

impl Default for CouplingConfig {
    fn default() -> Self {
        CouplingConfig::LennardJones(CouplingOptions::default())
    }
}

/// Parameters of `kind = "lj"`; defaults are reduced units without a cutoff.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LennardJonesConfig {
    /// Well depth ε in eV (default 1).
    #[serde(default = "one")]
    pub epsilon: f64,
    /// Size σ in Å (default 1).
    #[serde(default = "one")]
    pub sigma: f64,
    /// Cutoff in Å, energy shifted to zero there (default: none, every pair).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cutoff: Option<f64>,
}

/// Parameters of `kind = "morse"`; defaults ε = r₀ = 1, ρ = 6, no cutoff.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MorseConfig {
    /// Well depth ε in eV (default 1).
    #[serde(default = "one")]
    pub epsilon: f64,
    /// Equilibrium distance r₀ in Å (default 1).
    #[serde(default = "one")]
    pub r0: f64,
    /// Range parameter ρ, dimensionless (default 6).
    #[serde(default = "six")]
    pub rho: f64,
    /// Cutoff in Å, energy shifted to zero there (default: none, every pair).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cutoff: Option<f64>,
}

/// Parameters of `kind = "emt"`: none, ASE's table is built in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmtConfig {}

fn yes() -> bool {
    true
}

fn is_true(value: &bool) -> bool {
    *value
}

fn one() -> f64 {
    1.0
}

fn six() -> f64 {
    6.0
}

impl Default for LennardJonesConfig {
    fn default() -> Self {
        Self {
            epsilon: 1.0,
            sigma: 1.0,
            cutoff: None,
        }
    }
}

impl Default for MorseConfig {
    fn default() -> Self {
        Self {
            epsilon: 1.0,
            r0: 1.0,
            rho: 6.0,
            cutoff: None,
        }
    }
}

/// Parameter values given on the command line (`--epsilon` …), applied over a config.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ParameterOverrides {
    /// Well depth ε in eV.
    pub epsilon: Option<f64>,
    /// Lennard-Jones σ in Å.
    pub sigma: Option<f64>,
    /// Pair cutoff in Å.
    pub cutoff: Option<f64>,
    /// Morse equilibrium distance r₀ in Å.
    pub r0: Option<f64>,
    /// Morse range ρ.
    pub rho: Option<f64>,
}

impl PotentialConfig {
    /// The names `kind` (and `--potential`) accepts.
    pub const KINDS: &'static [&'static str] =
        &["lj", "morse", "emt", "valence", "composite", "xtb", "ipi"];

    /// The model's name as in `kind`, e.g. `"lj"`.
    pub fn kind(&self) -> &'static str {
        match self {
            PotentialConfig::LennardJones(_) => "lj",
            PotentialConfig::Morse(_) => "morse",
            PotentialConfig::Emt(_) => "emt",
            PotentialConfig::Valence(_) => "valence",
            PotentialConfig::Composite(_) => "composite",
            PotentialConfig::Xtb(_) => "xtb",
            PotentialConfig::Ipi(_) => "ipi",
        }
    }

    /// The model named by a `--potential` SPEC (`lj`, `morse`, `emt`,
    /// `valence`, `xtb[:gfnff|gfn2|gfn1|gfn0]`), with default parameters;
    /// `composite` needs its parts from a config file and is an error saying so.
    ///
    /// A SPEC is `NAME` or `NAME:ARGUMENTS`; xtb takes its method (GFN2-xTB
    /// when omitted), ipi its address (`ipi:unix:NAME`, `ipi:unix:/PATH`,
    /// `ipi:tcp:PORT`, `ipi:tcp:HOST:PORT`) and the other options' defaults.
    pub fn from_spec(spec: &str) -> Result<Self, PotentialError> {
        let spec = spec.trim();
        let (name, arguments) = match spec.split_once(':') {
            Some((name, arguments)) => (name, Some(arguments)),
            None => (spec, None),
        };
        let config = match name.to_ascii_lowercase().as_str() {
            "lj" => PotentialConfig::LennardJones(LennardJonesConfig::default()),
            "morse" => PotentialConfig::Morse(MorseConfig::default()),
            "emt" => PotentialConfig::Emt(EmtConfig::default()),
            "valence" => PotentialConfig::Valence(ValenceOptions::default()),
            "xtb" => {
                let method = match arguments {
                    None => Method::default(),
                    Some(method) => {
                        method
                            .parse()
                            .map_err(|error| PotentialError::InvalidParameter {
                                model: "xtb".into(),
                                name: "method".into(),
                                reason: format!("`{spec}`: {error}"),
                            })?
                    }
                };
                return Ok(PotentialConfig::Xtb(XtbOptions::new(method)));
            }
            "ipi" => {
                let Some(address) = arguments else {
                    return Err(PotentialError::InvalidParameter {
                        model: "ipi".into(),
                        name: "address".into(),
                        reason:
                            "`ipi` needs an address: ipi:unix:NAME (the socket /tmp/ipi_NAME), \
                                 ipi:unix:/PATH, ipi:tcp:PORT or ipi:tcp:HOST:PORT"
                                .into(),
                    });
                };
                crate::ipi::Address::parse(address)?;
                return Ok(PotentialConfig::Ipi(IpiOptions::new(address)));
            }
            "composite" => {
                return Err(PotentialError::InvalidParameter {
                    model: "composite".into(),
                    name: "spec".into(),
                    reason: "a composite model needs its parts: give them in a config file \
                             (--config FILE with [potential] kind = \"composite\" and \
                             [[potential.parts]] tables, each with atoms = SEL and kind = …)"
                        .into(),
                });
            }
            _ => {
                return Err(PotentialError::UnknownModel {
                    found: spec.to_string(),
                    allowed: Self::KINDS.join(", "),
                });
            }
        };
        if let Some(arguments) = arguments {
            return Err(PotentialError::InvalidParameter {
                model: config.kind().into(),
                name: "spec".into(),
                reason: format!(
                    "`{spec}`: {} takes no `:{arguments}` (set its parameters with flags or in [potential])",
                    config.kind()
                ),
            });
        }
        Ok(config)
    }

    /// This config with the parameters in `overrides` replaced; a parameter
    /// the model does not have is an error naming the model's parameters.
    pub fn apply(&mut self, overrides: &ParameterOverrides) -> Result<(), PotentialError> {
        let kind = self.kind();
        let given = [
            ("epsilon", overrides.epsilon),
            ("sigma", overrides.sigma),
            ("cutoff", overrides.cutoff),
            ("r0", overrides.r0),
            ("rho", overrides.rho),
        ];
        let accepted: &[&str] = match self {
            PotentialConfig::LennardJones(_) => &["epsilon", "sigma", "cutoff"],
            PotentialConfig::Morse(_) => &["epsilon", "r0", "rho", "cutoff"],
            PotentialConfig::Emt(_)
            | PotentialConfig::Valence(_)
            | PotentialConfig::Composite(_)
            | PotentialConfig::Xtb(_)
            | PotentialConfig::Ipi(_) => &[],
        };
        if let Some((name, _)) = given
            .iter()
            .find(|(name, value)| value.is_some() && !accepted.contains(name))
        {
            return Err(PotentialError::InvalidParameter {
                model: kind.into(),
                name: (*name).into(),
                reason: if accepted.is_empty() {
                    format!("{kind} takes no parameters")
                } else {
                    format!(
                        "{kind} has no parameter `{name}`; its parameters: {}",
                        accepted.join(", ")
                    )
                },
            });
        }
        let set = |slot: &mut f64, value: Option<f64>| {
            if let Some(value) = value {
                *slot = value;
            }
        };
        match self {
            PotentialConfig::LennardJones(c) => {
                set(&mut c.epsilon, overrides.epsilon);
                set(&mut c.sigma, overrides.sigma);
                c.cutoff = overrides.cutoff.or(c.cutoff);
            }
            PotentialConfig::Morse(c) => {
                set(&mut c.epsilon, overrides.epsilon);
                set(&mut c.r0, overrides.r0);
                set(&mut c.rho, overrides.rho);
                c.cutoff = overrides.cutoff.or(c.cutoff);
            }
            PotentialConfig::Emt(_)
            | PotentialConfig::Valence(_)
            | PotentialConfig::Composite(_)
            | PotentialConfig::Xtb(_)
            | PotentialConfig::Ipi(_) => {}
        }
        Ok(())
    }

    /// The model, checked against `reference` (the structure it will be used
    /// on): parameters in range, every element covered, periodicity supported.
    /// Every model runs in this process (xtb's `isolate` is for
    /// [`PotentialConfig::build_with`]).
    pub fn build(&self, reference: &Structure) -> Result<Box<dyn Potential>, PotentialError> {
        self.build_with(reference, None)
    }

    /// [`PotentialConfig::build`], but an xtb model with `isolate = true`
    /// (also a composite's xtb part) runs in a worker process started with
    /// `worker` (see [`crate::worker`]) when one is given.
    pub fn build_with(
        &self,
        reference: &Structure,
        worker: Option<&WorkerCommand>,
    ) -> Result<Box<dyn Potential>, PotentialError> {
        match self {
            PotentialConfig::LennardJones(c) => {
                let model = LennardJones {
                    epsilon: c.epsilon,
                    sigma: c.sigma,
                    cutoff: c.cutoff,
                };
                model.validate()?;
                require_cutoff_if_periodic("lj", reference, c.cutoff)?;
                Ok(Box::new(model))
            }
            PotentialConfig::Morse(c) => {
                let model = Morse {
                    epsilon: c.epsilon,
                    r0: c.r0,
                    rho: c.rho,
                    cutoff: c.cutoff,
                };
                model.validate()?;
                require_cutoff_if_periodic("morse", reference, c.cutoff)?;
                Ok(Box::new(model))
            }
            PotentialConfig::Emt(_) => {
                let model = Emt::new();
                model.check_elements(reference)?;
                Ok(Box::new(model))
            }
            PotentialConfig::Valence(options) => {
                Ok(Box::new(Valence::with_options(reference, options.clone())?))
            }
            PotentialConfig::Composite(config) => {
                Ok(Box::new(config.build_with(reference, worker)?))
            }
            PotentialConfig::Xtb(options) if options.isolate && worker.is_some() => {
                let command = worker.ok_or_else(|| PotentialError::Engine {
                    model: "xtb".into(),
                    message: "no worker program".into(),
                })?;
                // The worker checks the rest, but never sees the timeout.
                options.validate()?;
                // The worker computes in-process what it is sent.
                let inner = PotentialConfig::Xtb(XtbOptions {
                    isolate: false,
                    timeout: None,
                    ..options.clone()
                });
                let timeout = options.timeout.map(std::time::Duration::from_secs_f64);
                Ok(Box::new(
                    WorkerPotential::new(command.clone(), &inner, reference)?.with_timeout(timeout),
                ))
            }
            PotentialConfig::Ipi(options) => Ok(Box::new(IpiServer::new(options, reference)?)),
            PotentialConfig::Xtb(options) => {
                let model = Xtb::new(options.clone())?;
                model.check_structure(reference)?;
                Ok(Box::new(model))
            }
        }
    }
}

impl CompositeConfig {
    /// The composite model for `reference`: each part's selection resolved
    /// on it and its model built for that sub-structure.
    pub fn build(&self, reference: &Structure) -> Result<Composite, PotentialError> {
        self.build_with(reference, None)
    }

    /// [`CompositeConfig::build`] with the parts built by [`PotentialConfig::build_with`].
    pub fn build_with(
        &self,
        reference: &Structure,
        worker: Option<&WorkerCommand>,
    ) -> Result<Composite, PotentialError> {
        let mut parts = Vec::with_capacity(self.parts.len());
        for (p, part) in self.parts.iter().enumerate() {
            let invalid = |reason: String| PotentialError::InvalidParameter {
                model: "composite".into(),
                name: format!("parts[{p}].atoms"),
                reason,
            };
            if matches!(part.model, PotentialConfig::Composite(_)) {
                return Err(PotentialError::InvalidParameter {
                    model: "composite".into(),
                    name: format!("parts[{p}].kind"),
                    reason: "a part cannot itself be a composite model".into(),
                });
            }
            let atoms = part
                .atoms
                .indices(reference)
                .map_err(|error| invalid(error.to_string()))?;
            let label = format!("{} on {}", part.model.kind(), part.atoms);
            let mut sub = sub_structure(reference, &atoms);
            if !part.periodic {
                sub.cell = None;
                sub.pbc = [false; 3];
            }
            let model = part.model.build_with(&sub, worker).map_err(|error| {
                PotentialError::InvalidParameter {
                    model: "composite".into(),
                    name: format!("parts[{p}]"),
                    reason: format!("{label}: {error}"),
                }
            })?;
            parts.push(Part {
                label,
                atoms,
                model,
                periodic: part.periodic,
            });
        }
        let coupling = match &self.coupling {
            CouplingConfig::LennardJones(options) => {
                Some(LennardJonesCoupling::new(reference, options.clone())?)
            }
            CouplingConfig::None => None,
        };
        Composite::new(reference, parts, coupling)
    }
}

fn require_cutoff_if_periodic(
    model: &str,
    reference: &Structure,
    cutoff: Option<f64>,
) -> Result<(), PotentialError> {
    if reference.is_periodic() && cutoff.is_none() {
        return Err(PotentialError::Unsupported {
            model: model.into(),
            reason:
                "the structure is periodic: set a cutoff (`--cutoff` or `cutoff` in [potential])"
                    .into(),
        });
    }
    Ok(())
}
