//! The energy-model options shared by every subcommand that evaluates
//! energies: `--potential SPEC`, `--config FILE` and parameter flags.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use atoms::Structure;
use potentials::{ParameterOverrides, Potential, PotentialConfig};
use search::config::ModelTables;

/// How to choose the energy model (flatten into a subcommand's `Args`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct PotentialArgs {
    /// Energy model: lj, morse, emt, valence, xtb[:gfnff|gfn2|gfn1|gfn0] (the xtb library; gfn2 by default) or ipi:unix:NAME, ipi:tcp:PORT or ipi:tcp:HOST:PORT (curvhop as an i-PI server; the engine connects as a client) (composite: use --config) [default: emt when it has parameters for every element].
    #[arg(long, value_name = "SPEC", conflicts_with = "config")]
    pub potential: Option<String>,
    /// Take the model from the `[potential]` table of this TOML config file (e.g. kind = "composite" with [[potential.parts]]).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Well depth ε in eV (lj, morse).
    #[arg(long, value_name = "EV", allow_negative_numbers = true)]
    pub epsilon: Option<f64>,
    /// Lennard-Jones σ in Å (lj).
    #[arg(long, value_name = "Å", allow_negative_numbers = true)]
    pub sigma: Option<f64>,
    /// Pair cutoff in Å, energy shifted to zero there; periodic structures need one (lj, morse).
    #[arg(long, value_name = "Å", allow_negative_numbers = true)]
    pub cutoff: Option<f64>,
    /// Morse equilibrium distance r₀ in Å (morse).
    #[arg(long, value_name = "Å", allow_negative_numbers = true)]
    pub r0: Option<f64>,
    /// Morse range parameter ρ (morse).
    #[arg(long, value_name = "RHO", allow_negative_numbers = true)]
    pub rho: Option<f64>,
}

impl PotentialArgs {
    /// The model's configuration: from `--potential` or `--config`, else the
    /// default for `structure`, with the parameter flags applied on top.
    pub fn config(&self, structure: &Structure) -> Result<PotentialConfig> {
        let mut config = match (&self.potential, &self.config) {
            (Some(spec), _) => PotentialConfig::from_spec(spec)?,
            (None, Some(path)) => read_config(path)?,
            (None, None) => default_for(structure)?,
        };
        config.apply(&ParameterOverrides {
            epsilon: self.epsilon,
            sigma: self.sigma,
            cutoff: self.cutoff,
            r0: self.r0,
            rho: self.rho,
        })?;
        Ok(config)
    }

    /// The model for `structure`, checked against it.
    pub fn build(&self, structure: &Structure) -> Result<Box<dyn Potential>> {
        let config = self.config(structure)?;
        Ok(config.build_with(structure, Some(&crate::worker::command()?))?)
    }
}

/// EMT when it covers every element of `structure`; otherwise the user must choose.
fn default_for(structure: &Structure) -> Result<PotentialConfig> {
    let emt = potentials::Emt::new();
    match emt.check_elements(structure) {
        Ok(()) => Ok(PotentialConfig::from_spec("emt")?),
        Err(error) => bail!(
            "no --potential given and the default, emt, does not apply ({error}); \
             choose one of {} with --potential",
            PotentialConfig::KINDS.join(", ")
        ),
    }
}

/// The `[potential]` table of the TOML file at `path`.
pub fn read_config(path: &Path) -> Result<PotentialConfig> {
    ModelTables::read(path)?.potential.with_context(|| {
        format!(
            "{} has no [potential] table (expected e.g. `[potential]` and `kind = \"emt\"`)",
            path.display()
        )
    })
}
