//! `curvhop coords FILE`: the bonds, fragments and primitive internal
//! coordinates curvhop builds for a structure, and the curvilinear
//! coordinates (DICs, or CDICs with `--subsystem`) made from them.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use constraints::{ConstrainedSystem, CoordinateKind, Summary};
use dic::DicOptions;
use internals::{LinearReference, Options, Primitive, PrimitiveSet};
use serde_json::{Value, json};

/// Print the coordinate system built for a structure.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Structure file (extended XYZ or XYZ; the first frame is used).
    pub file: PathBuf,
    /// Bond when closer than the sum of covalent radii plus this (Å).
    #[arg(long, value_name = "Å", default_value_t = 0.5)]
    pub bond_tolerance: f64,
    /// Angles at or above this become a pair of linear bends (degrees).
    #[arg(long, value_name = "DEG", default_value_t = 170.0)]
    pub linear_angle: f64,
    /// Skip torsions with a bend at or above this (degrees).
    #[arg(long, value_name = "DEG", default_value_t = 160.0)]
    pub torsion_max_bend: f64,
    /// Join disconnected fragments through their closest atom pairs (auxiliary bonds).
    #[arg(long)]
    pub join_fragments: bool,
    /// A subsystem for CDICs (atom selection: all, tag:K, tag:0-2, index:0-3,7,
    /// element:C,H, fixed, free); repeat for several. Without any, DICs of
    /// all free atoms are built.
    #[arg(long = "subsystem", value_name = "SEL")]
    pub subsystems: Vec<String>,
    /// A constraint: stretches, bends, torsions, stretch:I-J, bend:I-J-K,
    /// torsion:I-J-K-L, translations, rotations or atoms:SEL; repeatable.
    #[arg(long = "constrain", value_name = "WHAT")]
    pub constrain: Vec<String>,
    /// Machine-readable JSON on stdout (values in Å and rad).
    #[arg(long)]
    pub json: bool,
}

/// Build the coordinates of `args.file` and print them.
pub fn run(args: Args) -> Result<()> {
    let structure = atoms::io::read_first(&args.file)?;
    // Refused before the primitives are built: their number grows with the
    // neighbours of every atom (10⁵ bonded metal atoms: over 20 GB and many
    // minutes) only for the DICs to be refused afterwards.
    let free = structure.free_indices().len();
    if args.subsystems.is_empty() && free > dic::basis::MAX_BLOCK_ATOMS {
        return Err(dic::DicError::TooLarge {
            atoms: free,
            limit: dic::basis::MAX_BLOCK_ATOMS,
        })
        .with_context(|| {
            format!(
                "building curvilinear coordinates for {}",
                args.file.display()
            )
        });
    }
    let options = Options {
        bond_tolerance: args.bond_tolerance,
        linear_angle: args.linear_angle.to_radians(),
        torsion_max_bend: args.torsion_max_bend.to_radians(),
        join_fragments: args.join_fragments,
        ..Options::default()
    };
    let set = PrimitiveSet::build(&structure, &options)
        .with_context(|| format!("building coordinates for {}", args.file.display()))?;
    let values = set
        .values(&structure)
        .with_context(|| format!("evaluating coordinates of {}", args.file.display()))?;
    let kind = if args.subsystems.is_empty() {
        CoordinateKind::Dic
    } else {
        CoordinateKind::Cdic
    };
    let dic_options = DicOptions {
        internals: options.clone(),
        ..DicOptions::default()
    };
    let system = ConstrainedSystem::build(
        &structure,
        kind,
        &crate::selections(&args.subsystems)?,
        &crate::constraints(&args.constrain)?,
        &dic_options,
    )
    .with_context(|| {
        format!(
            "building curvilinear coordinates for {}",
            args.file.display()
        )
    })?;
    let summary = system.summary();
    let text = if args.json {
        let mut document = to_json(&set, &values, args.join_fragments);
        add_curvilinear(&mut document, summary);
        let mut text = serde_json::to_string(&document)?;
        text.push('\n');
        text
    } else {
        let mut text = to_text(&args, &structure, &set, &values);
        text.push_str(&curvilinear_text(kind, summary));
        text
    };
    crate::print_stdout(&text)
}

/// The `dic` and `coordinates` keys of DESIGN.md.
fn add_curvilinear(document: &mut Value, summary: &Summary) {
    document["dic"] = json!({
        "count": summary.dic_count,
        "eigenvalue_threshold": summary.eigenvalue_threshold,
        "unconstrained_count": summary.unconstrained_dic_count,
    });
    document["coordinates"] = json!({
        "count": summary.count,
        "translations": summary.translations,
        "rotations": summary.rotations,
        "internal": summary.internal,
        "cartesian": summary.cartesian,
        "constrained": summary.constrained,
    });
}

fn curvilinear_text(kind: CoordinateKind, summary: &Summary) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "\n{}: {} coordinates = {} translations + {} rotations + {} DICs + {} Cartesian; \
         {} degrees of freedom constrained",
        match kind {
            CoordinateKind::Dic => "DICs",
            CoordinateKind::Cdic => "CDICs",
        },
        summary.count,
        summary.translations,
        summary.rotations,
        summary.internal,
        summary.cartesian,
        summary.constrained
    );
    let _ = writeln!(
        out,
        "DICs: {} ({} before constraints), eigenvalues of G above {:e} × λ_max",
        summary.dic_count, summary.unconstrained_dic_count, summary.eigenvalue_threshold
    );
    out
}

/// The JSON document of DESIGN.md: `n_atoms`, `bonds`, `fragments`,
/// `primitives` (plus `auxiliary_bonds` when fragments were joined).
fn to_json(set: &PrimitiveSet, values: &[f64], joined: bool) -> Value {
    let connectivity = set.connectivity();
    let primitives: Vec<Value> = set
        .primitives()
        .iter()
        .zip(values)
        .map(|(p, &value)| {
            let mut object = json!({
                "kind": p.kind().name(),
                "atoms": p.atoms(),
                "value": value,
            });
            if let Primitive::LinearBend(bend) = p {
                object["axis"] = json!(bend.axis());
                if let LinearReference::Direction(d) = bend.reference() {
                    object["reference"] = json!(d);
                }
            }
            if p.sites().iter().any(|s| s.shift != [0; 3]) {
                let shifts: Vec<[i32; 3]> = p.sites().iter().map(|s| s.shift).collect();
                object["shifts"] = json!(shifts);
            }
            object
        })
        .collect();
    let mut document = json!({
        "n_atoms": set.n_atoms(),
        "bonds": connectivity.bond_pairs(),
        "fragments": connectivity.fragments(),
        "primitives": primitives,
    });
    if joined {
        document["auxiliary_bonds"] = json!(connectivity.auxiliary_pairs());
    }
    document
}

fn to_text(
    args: &Args,
    structure: &atoms::Structure,
    set: &PrimitiveSet,
    values: &[f64],
) -> String {
    let connectivity = set.connectivity();
    let bonds = connectivity.bond_pairs();
    let fragments = connectivity.fragments();
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{}: {} atoms ({}){}, {} bonds, {} fragment{}",
        args.file.display(),
        structure.len(),
        structure.formula(),
        if structure.is_periodic() {
            format!(", periodic {:?}", structure.pbc)
        } else {
            String::new()
        },
        bonds.len(),
        fragments.len(),
        if fragments.len() == 1 { "" } else { "s" }
    );
    let _ = writeln!(out, "\nfragments:");
    for (k, fragment) in fragments.iter().enumerate() {
        let _ = writeln!(
            out,
            "  {k}: {} ({} atoms)",
            ranges(fragment),
            fragment.len()
        );
    }
    let auxiliary = connectivity.auxiliary_pairs();
    if !auxiliary.is_empty() {
        let list: Vec<String> = auxiliary.iter().map(|[i, j]| format!("{i}-{j}")).collect();
        let _ = writeln!(out, "auxiliary bonds: {}", list.join(" "));
    }
    let mut counts = Vec::new();
    for kind in internals::Kind::ALL {
        let n = set.indices_of(kind).len();
        if n > 0 {
            counts.push(format!("{n} {kind}"));
        }
    }
    let _ = writeln!(
        out,
        "\nprimitives: {} ({})",
        set.len(),
        if counts.is_empty() {
            "none".to_string()
        } else {
            counts.join(", ")
        }
    );
    let _ = writeln!(
        out,
        "  {:>5}  {:<13} {:<22} {:>12}",
        "#", "kind", "atoms", "value"
    );
    for (r, (p, &value)) in set.primitives().iter().zip(values).enumerate() {
        let atoms: Vec<String> = p.atoms().iter().map(usize::to_string).collect();
        let mut label = p.kind().name().to_string();
        if let Primitive::LinearBend(bend) = p {
            label.push_str(if bend.axis() == 0 { " x" } else { " y" });
        }
        let shown = if p.kind().is_angle() {
            format!("{:.4}°", value.to_degrees())
        } else {
            format!("{value:.5} Å")
        };
        let _ = writeln!(
            out,
            "  {r:>5}  {label:<13} {:<22} {shown:>12}",
            atoms.join(" ")
        );
    }
    out
}

/// Sorted indices as compact ranges, e.g. `0-3 7 9-10`.
fn ranges(indices: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut k = 0;
    while k < indices.len() {
        let start = indices[k];
        let mut end = start;
        while k + 1 < indices.len() && indices[k + 1] == end + 1 {
            k += 1;
            end = indices[k];
        }
        parts.push(if start == end {
            format!("{start}")
        } else {
            format!("{start}-{end}")
        });
        k += 1;
    }
    parts.join(" ")
}
