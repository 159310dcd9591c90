//! `curvhop move FILE --coords …`: one trial move of a structure, written
//! to a file (no relaxation), exactly as a basin-hopping step would make it.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use search::moves::{MoveCoordinates, MoveOptions, Realization, build_move};
use serde_json::json;

/// Coordinates of the move, as given on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CoordsArg {
    /// Uniform random Cartesian displacements of the free atoms.
    Cartesian,
    /// Delocalized internal coordinates of all free atoms.
    Dic,
    /// Complete DICs: subsystem translations, rotations and DICs.
    Cdic,
}

/// How a curvilinear step becomes Cartesian, as given on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RealizeArg {
    /// Iterative back-transformation to the curvilinear target, then SHAKE.
    Curvilinear,
    /// The first-order Cartesian displacement as it is (the paper's code).
    Linear,
}

/// Make one trial move of the first structure in FILE and write it to OUT.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Structure file (extended XYZ as ASE writes it; the first frame is used).
    pub file: PathBuf,
    /// Coordinates to move in.
    #[arg(long, value_enum)]
    pub coords: CoordsArg,
    /// Fraction of the available curvilinear coordinates displaced, in (0, 1].
    #[arg(
        long,
        value_name = "F",
        default_value_t = 0.25,
        allow_negative_numbers = true
    )]
    pub fraction: f64,
    /// Step width dr (Å): the largest Cartesian component of the first-order displacement.
    #[arg(
        long,
        value_name = "DR",
        default_value_t = 1.0,
        allow_negative_numbers = true
    )]
    pub step_width: f64,
    /// A constraint: stretches, bends, torsions, stretch:I-J, bend:I-J-K,
    /// torsion:I-J-K-L, translations, rotations or atoms:SEL; repeatable.
    #[arg(long = "constrain", value_name = "WHAT")]
    pub constrain: Vec<String>,
    /// A CDIC subsystem (atom selection, e.g. tag:0); repeatable. Without
    /// any, each connected fragment of free atoms is one.
    #[arg(long = "subsystem", value_name = "SEL")]
    pub subsystems: Vec<String>,
    /// Seed of the random move: the same seed gives the same move, byte for
    /// byte (drawn from the generator of step 1 of walker 0 in a search with this seed).
    #[arg(long, value_name = "S", default_value_t = 0)]
    pub seed: u64,
    /// How a curvilinear step is realized.
    #[arg(long, value_enum, default_value_t = RealizeArg::Curvilinear)]
    pub realize: RealizeArg,
    /// Further random steps drawn when a curvilinear step cannot be
    /// realized, before the reachable part of the last one is taken.
    #[arg(long, value_name = "N", default_value_t = search::moves::DEFAULT_MAX_REDRAWS)]
    pub max_redraws: usize,
    /// Fail instead of taking the reachable part of the last draw when no draw is realizable.
    #[arg(long)]
    pub no_shorten: bool,
    /// Write the displaced structure here (extended XYZ, written atomically).
    #[arg(long, value_name = "OUT")]
    pub out: PathBuf,
    /// Print JSON on stdout: `largest_component` (Å), `moved_atoms`, `draws`,
    /// `shortened` (fraction of the last draw applied, or null), `displacement` ([[dx, dy, dz], …] Å), ….
    #[arg(long)]
    pub json: bool,
}

/// Info keys and per-atom arrays that describe the input geometry's
/// energy and forces; they are wrong for the displaced one.
const STALE_INFO: [&str; 4] = ["energy", "free_energy", "stress", "virial"];
const STALE_ARRAYS: [&str; 2] = ["forces", "energies"];

/// Make the move and write it.
pub fn run(args: Args) -> Result<()> {
    let start = atoms::io::read_first(&args.file)?;
    let options = MoveOptions {
        coords: match args.coords {
            CoordsArg::Cartesian => MoveCoordinates::Cartesian,
            CoordsArg::Dic => MoveCoordinates::Dic,
            CoordsArg::Cdic => MoveCoordinates::Cdic,
        },
        fraction: args.fraction,
        step_width: args.step_width,
        constrain: crate::constraints(&args.constrain)?,
        subsystems: crate::selections(&args.subsystems)?,
        realize: match args.realize {
            RealizeArg::Curvilinear => Realization::Curvilinear,
            RealizeArg::Linear => Realization::Linear,
        },
        reuse_basis: false,
        max_redraws: args.max_redraws,
        shorten_last: !args.no_shorten,
    };
    let mut mover = build_move(&options, &start)
        .with_context(|| format!("setting up the move for {}", args.file.display()))?;
    let mut rng = search::rng::step_rng(args.seed, 0, 1);
    let trial = mover
        .propose(&start, &mut rng)
        .with_context(|| format!("moving {} (seed {})", args.file.display(), args.seed))?;
    let mut structure = trial.structure.clone();
    for key in STALE_INFO {
        structure.info.remove(key);
    }
    for key in STALE_ARRAYS {
        structure.arrays.remove(key);
    }
    atoms::io::write_file_atomic(&args.out, std::slice::from_ref(&structure))
        .with_context(|| format!("writing {}", args.out.display()))?;

    let largest = trial.largest_component();
    let moved = trial
        .displacement
        .iter()
        .filter(|d| d.iter().any(|&x| x != 0.0))
        .count();
    let rms = (trial
        .displacement
        .iter()
        .flatten()
        .map(|x| x * x)
        .sum::<f64>()
        / (3 * trial.displacement.len().max(1)) as f64)
        .sqrt();
    let text = if args.json {
        let document = json!({
            "out": args.out.display().to_string(),
            "coords": options.coords.name(),
            "realize": options.realize.name(),
            "seed": args.seed,
            "fraction": options.fraction,
            "step_width": options.step_width,
            "largest_component": largest,
            "rms_displacement": rms,
            "moved_atoms": moved,
            "draws": trial.draws,
            "shortened": trial.shortened,
            "displacement": trial.displacement,
        });
        let mut text = serde_json::to_string(&document)?;
        text.push('\n');
        text
    } else {
        let mut text = String::new();
        let _ = writeln!(
            text,
            "wrote {}: {} move ({}), step width {} Å, largest component {:.4} Å, \
             RMS {:.4} Å, {} of {} atoms moved",
            args.out.display(),
            options.coords.name(),
            options.realize.name(),
            options.step_width,
            largest,
            rms,
            moved,
            start.len()
        );
        let _ = match (trial.draws, trial.shortened) {
            (1, None) => writeln!(text, "the first draw was realized"),
            (draws, None) => writeln!(text, "realized at draw {draws}"),
            (draws, Some(fraction)) => writeln!(
                text,
                "no draw of {draws} was realizable; applied {:.1} % of the last one's step",
                100.0 * fraction
            ),
        };
        text
    };
    crate::print_stdout(&text)
}
