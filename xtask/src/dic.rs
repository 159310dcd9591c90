//! DIC and CDIC bases and one back-transformed trial move — retinoic acid
//! (50 atoms), β-acid over a fixed Au(111) slab (the adsorbate's CDICs) and
//! a 500-atom alkane — against geomeTRIC's `DelocalizedInternalCoordinates`
//! (DLC, or TRIC for the adsorbate) and its `newCartesian` on the same
//! molecules.

use anyhow::{Context, Result, bail};
use atoms::Structure;
use constraints::{ConstrainedSystem, CoordinateKind};
use dic::DicOptions;
use search::moves::{CurvilinearMove, MoveCoordinates, MoveOptions, TrialMove};

use crate::bench::{Row, median_seconds, project_root, run_peer};

struct Case {
    name: String,
    structure: Structure,
    coords: MoveCoordinates,
    subsystems: Vec<atoms::Selection>,
    constrain: Vec<constraints::Constraint>,
    step_width: f64,
    /// The peer's coordinates (`dlc` or `tric`), or none for curvhop-only rows.
    peer: Option<&'static str>,
}

fn data(name: &str) -> Result<Structure> {
    let path = project_root().join("tests").join("data").join(name);
    atoms::io::read_first(&path).with_context(|| format!("reading {}", path.display()))
}

fn options(case: &Case) -> MoveOptions {
    MoveOptions {
        coords: case.coords,
        fraction: 0.25,
        step_width: case.step_width,
        constrain: case.constrain.clone(),
        subsystems: case.subsystems.clone(),
        ..MoveOptions::default()
    }
}

/// The first seed whose move is realizable (large random steps may not be).
fn realizable_seed(case: &Case) -> Result<u64> {
    let mut mover = CurvilinearMove::new(options(case), &case.structure)?;
    for seed in 0..50 {
        let mut rng = search::rng::step_rng(seed, 0, 1);
        match mover.propose(&case.structure, &mut rng) {
            Ok(_) => return Ok(seed),
            Err(e) if e.is_unrealizable() => continue,
            Err(e) => return Err(e.into()),
        }
    }
    bail!("{}: no realizable move among 50 seeds", case.name)
}

/// The adsorbate (tag 0) alone, as the peer sees it.
fn adsorbate(s: &Structure) -> Structure {
    let keep: Vec<usize> = (0..s.len()).filter(|&i| s.tags[i] == 0).collect();
    Structure::new(
        keep.iter().map(|&i| s.numbers[i]).collect(),
        keep.iter().map(|&i| s.positions[i]).collect(),
    )
}

fn write_xyz(s: &Structure, path: &std::path::Path) -> Result<()> {
    let mut text = format!("{}\n\n", s.len());
    for (symbol, p) in s.symbols().iter().zip(&s.positions) {
        text.push_str(&format!(
            "{symbol} {:.10} {:.10} {:.10}\n",
            p[0], p[1], p[2]
        ));
    }
    std::fs::write(path, text)?;
    Ok(())
}

/// Time curvhop and geomeTRIC on each case.
pub fn run() -> Result<Vec<Row>> {
    let retinoic = data("retinoic_acid.extxyz")?;
    let beta = data("beta_acid_au111_5x5x6.extxyz")?;
    let alkane = crate::internals::alkane(166);
    anyhow::ensure!(alkane.len() == 500, "the alkane has {} atoms", alkane.len());
    let cases = [
        Case {
            name: "retinoic acid (50 atoms), DIC, dr 1.0".into(),
            structure: retinoic.clone(),
            coords: MoveCoordinates::Dic,
            subsystems: vec![],
            constrain: vec![],
            step_width: 1.0,
            peer: Some("dlc"),
        },
        Case {
            name: "retinoic acid, DIC with stretches constrained, dr 1.0".into(),
            structure: retinoic,
            coords: MoveCoordinates::Dic,
            subsystems: vec![],
            constrain: vec![constraints::Constraint::AllOf(internals::Kind::Stretch)],
            step_width: 1.0,
            peer: None,
        },
        Case {
            name: "β-acid (39 atoms) over fixed Au(111) (150 atoms), CDIC, dr 1.5".into(),
            structure: beta.clone(),
            coords: MoveCoordinates::Cdic,
            subsystems: vec![atoms::Selection::Tags(vec![(0, 0)])],
            constrain: vec![],
            step_width: 1.5,
            peer: Some("tric"),
        },
        Case {
            name: "β-acid over Au(111), CDIC with stretches constrained, dr 1.5".into(),
            structure: beta,
            coords: MoveCoordinates::Cdic,
            subsystems: vec![atoms::Selection::Tags(vec![(0, 0)])],
            constrain: vec![constraints::Constraint::AllOf(internals::Kind::Stretch)],
            step_width: 1.5,
            peer: None,
        },
        Case {
            name: "C166H334 alkane (500 atoms), DIC, dr 1.0".into(),
            structure: alkane,
            coords: MoveCoordinates::Dic,
            subsystems: vec![],
            constrain: vec![],
            step_width: 1.0,
            peer: Some("dlc"),
        },
    ];

    let mut peer_args: Vec<String> = Vec::new();
    let mut measured = Vec::new();
    for (k, case) in cases.iter().enumerate() {
        let kind = match case.coords {
            MoveCoordinates::Cdic => CoordinateKind::Cdic,
            _ => CoordinateKind::Dic,
        };
        let dic_options = DicOptions::default();
        let budget = if case.structure.len() > 200 && case.coords == MoveCoordinates::Dic {
            4.0
        } else {
            1.5
        };
        let mut count = 0;
        let build = median_seconds(budget, || {
            count = ConstrainedSystem::build(
                &case.structure,
                kind,
                &case.subsystems,
                &case.constrain,
                &dic_options,
            )
            .map_or(0, |s| s.summary().count);
        });
        anyhow::ensure!(count > 0, "{}: no coordinates built", case.name);
        let seed = realizable_seed(case)?;
        // The basis of `case.structure` is built here and reused by every
        // timed proposal, which starts from that same structure.
        let mut mover = CurvilinearMove::new(options(case), &case.structure)?;
        let mut failed = false;
        let movement = median_seconds(budget, || {
            let mut rng = search::rng::step_rng(seed, 0, 1);
            failed |= mover.propose(&case.structure, &mut rng).is_err();
        });
        anyhow::ensure!(!failed, "{}: the timed move failed", case.name);
        if let Some(peer) = case.peer {
            let molecule = if case.coords == MoveCoordinates::Cdic {
                adsorbate(&case.structure)
            } else {
                case.structure.clone()
            };
            let path = std::env::temp_dir().join(format!("curvhop-bench-dic-{k}.xyz"));
            write_xyz(&molecule, &path)?;
            peer_args.push(peer.into());
            peer_args.push(path.to_str().context("temp path")?.into());
            peer_args.push(format!("{}", case.step_width));
        }
        measured.push((
            format!("{} [{count} coordinates]", case.name),
            build,
            movement,
        ));
    }
    let arguments: Vec<&str> = peer_args.iter().map(String::as_str).collect();
    let output = run_peer("dic.py", &arguments)?;
    let mut peer_lines = output.lines();

    let mut rows = Vec::new();
    for (case, (label, build, movement)) in cases.iter().zip(measured) {
        let peer = match case.peer {
            None => None,
            Some(_) => {
                let line = peer_lines
                    .next()
                    .context("geomeTRIC printed too few lines")?;
                let fields: Vec<f64> = line
                    .split_whitespace()
                    .map(str::parse)
                    .collect::<Result<_, _>>()
                    .with_context(|| format!("peer output `{line}`"))?;
                anyhow::ensure!(fields.len() >= 3, "peer output `{line}`");
                Some((fields[0], fields[1], fields[2]))
            }
        };
        for (what, mine, theirs) in [
            ("basis", build, peer.map(|p| p.0)),
            ("one back-transformed move", movement, peer.map(|p| p.1)),
            ("basis + move", build + movement, peer.map(|p| p.0 + p.1)),
        ] {
            let case = format!("{label}: {what}");
            rows.push(Row {
                case: case.clone(),
                code: "curvhop".into(),
                value: mine * 1e3,
                unit: "ms".into(),
            });
            if let (Some(theirs), Some(p)) = (theirs, peer) {
                rows.push(Row {
                    case: case.clone(),
                    code: format!("geomeTRIC 1.1 ({} coordinates)", p.2),
                    value: theirs * 1e3,
                    unit: "ms".into(),
                });
                rows.push(Row {
                    case,
                    code: "ratio geomeTRIC / curvhop".into(),
                    value: theirs / mine,
                    unit: "×".into(),
                });
            }
        }
    }
    Ok(rows)
}
