//! `curvhop relax FILE`: a local relaxation of one structure.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use atoms::{PerAtom, Structure};
use clap::builder::{PossibleValuesParser, TypedValueParser};
use relax::{OptimizerKind, RelaxOptions, relax_observed};
use search::config::ModelTables;

use crate::potential_args::PotentialArgs;

/// Relax the first structure in FILE to a local minimum; atoms fixed in the file stay put.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Structure file (extended XYZ as ASE writes it; the first frame is used).
    pub file: PathBuf,
    /// The energy model.
    #[command(flatten)]
    pub potential: PotentialArgs,
    /// Build the energy model from this structure instead of FILE (e.g. a search's start: the valence model takes its bonds, reference lengths and angles from it).
    #[arg(long, value_name = "STRUCTURE")]
    pub reference: Option<PathBuf>,
    /// Converged when the largest force on a free atom is below this (eV/Å) [default: 0.025, or the config's [relax] table].
    #[arg(long, value_name = "EV_PER_Å", allow_negative_numbers = true)]
    pub fmax: Option<f64>,
    /// Local optimizer [default: lbfgs].
    #[arg(long, value_name = "NAME", value_parser = optimizer_parser())]
    pub optimizer: Option<OptimizerKind>,
    /// Most optimizer steps; reaching it reports `converged: false` [default: 1000].
    #[arg(long, value_name = "N")]
    pub steps: Option<usize>,
    /// Largest displacement of one atom per step (Å) [default: 0.2].
    #[arg(long, value_name = "Å", allow_negative_numbers = true)]
    pub max_step: Option<f64>,
    /// Write the relaxed structure here (extended XYZ with energy and forces, written atomically).
    #[arg(long, value_name = "OUT")]
    pub out: Option<PathBuf>,
    /// Write every step's structure here (multi-frame extended XYZ, written atomically at the end).
    #[arg(long, value_name = "FILE")]
    pub trajectory: Option<PathBuf>,
    /// Print JSON on stdout: `energy` (eV), `steps`, `converged`, `fmax` (eV/Å), `evaluations`, ….
    #[arg(long)]
    pub json: bool,
}

fn optimizer_parser() -> impl TypedValueParser<Value = OptimizerKind> {
    PossibleValuesParser::new(OptimizerKind::ALL.map(OptimizerKind::name))
        // The parser above only lets the three names through.
        .map(|name| name.parse::<OptimizerKind>().unwrap_or_default())
}

/// The relaxation options: the config's `[relax]` table (if any), then the flags.
fn options(args: &Args) -> Result<RelaxOptions> {
    let mut options = match &args.potential.config {
        Some(path) => ModelTables::read(path)?.relax.unwrap_or_default(),
        None => RelaxOptions::default(),
    };
    if let Some(fmax) = args.fmax {
        options.fmax = fmax;
    }
    if let Some(optimizer) = args.optimizer {
        options.optimizer = optimizer;
    }
    if let Some(steps) = args.steps {
        options.max_steps = steps;
    }
    if let Some(max_step) = args.max_step {
        options.max_step = max_step;
    }
    options.validate()?;
    Ok(options)
}

/// Run `curvhop relax`.
pub fn run(args: Args) -> Result<()> {
    let start = atoms::io::read_first(&args.file)?;
    let options = options(&args)?;
    let reference = match &args.reference {
        Some(path) => atoms::io::read_first(path)?,
        None => start.clone(),
    };
    if reference.numbers != start.numbers {
        anyhow::bail!(
            "{}: --reference {} has other atoms than the structure",
            args.file.display(),
            args.reference
                .as_deref()
                .map_or_else(String::new, |p| p.display().to_string())
        );
    }
    let potential = args
        .potential
        .build(&reference)
        .with_context(|| format!("{}: choosing the energy model", args.file.display()))?;
    let mut frames: Vec<Structure> = Vec::new();
    let mut first_energy = f64::NAN;
    let relaxed = relax_observed(potential.as_ref(), &start, &options, &mut |progress| {
        if progress.step == 0 {
            first_energy = progress.energy;
        }
        if args.trajectory.is_some() {
            frames.push(with_results(
                progress.structure,
                progress.energy,
                progress.forces,
            ));
        }
    })
    .with_context(|| {
        format!(
            "{}: relaxing with {} and {}",
            args.file.display(),
            potential.name(),
            options.optimizer
        )
    })?;

    if let Some(path) = &args.trajectory {
        atoms::io::write_file_atomic(path, &frames)?;
    }
    if let Some(path) = &args.out {
        let structure = with_results(&relaxed.structure, relaxed.energy, &relaxed.forces);
        atoms::io::write_file_atomic(path, std::slice::from_ref(&structure))?;
    }

    let mut text = String::new();
    if args.json {
        let output = serde_json::json!({
            "energy": relaxed.energy,
            "steps": relaxed.steps,
            "converged": relaxed.converged,
            "fmax": relaxed.fmax,
            "evaluations": relaxed.evaluations,
            "initial_energy": first_energy,
            "optimizer": options.optimizer.name(),
            "fmax_threshold": options.fmax,
            "potential": potential.name(),
            "n_atoms": relaxed.structure.len(),
            "n_fixed": relaxed.structure.fixed.iter().filter(|&&f| f).count(),
        });
        writeln!(text, "{output}")?;
    } else {
        let fixed = relaxed.structure.fixed.iter().filter(|&&f| f).count();
        writeln!(
            text,
            "{}: {} atoms ({}, {fixed} fixed), potential {}, optimizer {}",
            args.file.display(),
            start.len(),
            start.formula(),
            potential.name(),
            options.optimizer
        )?;
        writeln!(
            text,
            "energy     {:.8} eV (start {first_energy:.8} eV)",
            relaxed.energy
        )?;
        writeln!(
            text,
            "fmax       {:.6} eV/Å (threshold {} eV/Å)",
            relaxed.fmax, options.fmax
        )?;
        writeln!(
            text,
            "steps      {} ({} energy evaluations)",
            relaxed.steps, relaxed.evaluations
        )?;
        if relaxed.converged {
            writeln!(text, "converged  yes")?;
        } else {
            writeln!(
                text,
                "converged  no: reached the step limit {} (raise it with --steps)",
                options.max_steps
            )?;
        }
        if let Some(path) = &args.out {
            writeln!(text, "wrote      {}", path.display())?;
        }
    }
    crate::print_stdout(&text)?;
    Ok(())
}

/// `structure` carrying `energy` (eV) in its info and `forces` (eV/Å) as a per-atom array, as ASE writes results.
fn with_results(structure: &Structure, energy: f64, forces: &[[f64; 3]]) -> Structure {
    let mut structure = structure.clone();
    structure
        .info
        .insert("energy".into(), atoms::InfoValue::Real(energy));
    structure.arrays.insert(
        "forces".into(),
        PerAtom::Real {
            columns: 3,
            values: forces.iter().flatten().copied().collect(),
        },
    );
    structure
}
