//! `curvhop analyze DIR`: a search directory turned into `report.md` with SVG plots.
//!
//! Plots are written as SVG directly (a few lines, axes, bars): no plotting
//! crate, no fonts or system libraries to install.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use search::StepRecord;

use crate::plot::{Frame, Svg};
use atoms::Selection;
use minima::sites::{SiteKind, SurfaceSites};
use search::report::SearchDirectory;

/// Write `report.md` and plots for a search directory.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The search directory (as written by `curvhop search`).
    pub dir: PathBuf,
    /// Atoms whose centre of mass is the adsorbate's position on the site map
    /// (default: the molecules' atoms), e.g. `element:C` or `index:16`.
    #[arg(long)]
    pub anchor: Option<String>,
    /// Print the site counts and file names as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

const BLUE: &str = "#3b6fb6";
const ORANGE: &str = "#e8893a";

/// Unique minima (all and intact) against the global step: the seed's fig-unique.
fn unique_plot(records: &[StepRecord]) -> String {
    let mut all = Vec::new();
    let mut intact = Vec::new();
    let (mut n, mut k) = (0usize, 0usize);
    for r in records {
        if r.new_minimum {
            n += 1;
            if r.intact == Some(true) {
                k += 1;
            }
        }
        all.push((r.step as f64, n as f64));
        intact.push((r.step as f64, k as f64));
    }
    let last = records.last().map_or(1.0, |r| r.step.max(1) as f64);
    let mut svg = Svg::new(640.0, 400.0);
    let frame = Frame {
        x: (0.0, last),
        y: (0.0, (n.max(1) as f64) * 1.08),
        left: 70.0,
        top: 40.0,
        width: 540.0,
        height: 290.0,
    };
    frame.axes(
        &mut svg,
        "global step",
        "unique minima",
        "Unique minima found",
    );
    let map = |points: &[(f64, f64)]| -> Vec<(f64, f64)> {
        points
            .iter()
            .map(|&(x, y)| (frame.px(x), frame.py(y)))
            .collect()
    };
    svg.polyline(&map(&all), &format!("stroke:{ORANGE};stroke-width:2"));
    svg.polyline(&map(&intact), &format!("stroke:{BLUE};stroke-width:2"));
    // The curves rise from the lower left: the legend goes top left.
    let orange = format!("stroke:{ORANGE};stroke-width:2");
    let blue = format!("stroke:{BLUE};stroke-width:2");
    svg.line(90.0, 60.0, 115.0, 60.0, &orange);
    svg.text(120.0, 64.0, "start", 12.0, "all minima");
    svg.line(90.0, 80.0, 115.0, 80.0, &blue);
    svg.text(120.0, 84.0, "start", 12.0, "intact minima");
    svg.finish()
}

/// Energies of every relaxed minimum (each visit), intact and dissociated stacked: the seed's fig-stacked.
fn energy_plot(records: &[StepRecord]) -> String {
    let visits: Vec<(f64, bool)> = records
        .iter()
        .filter(|r| r.minimum.is_some())
        .filter_map(|r| r.trial_energy.map(|e| (e, r.intact == Some(true))))
        .collect();
    let low = visits.iter().map(|v| v.0).fold(f64::INFINITY, f64::min);
    let high = visits.iter().map(|v| v.0).fold(f64::NEG_INFINITY, f64::max);
    let (low, high) = if high > low {
        (low, high)
    } else {
        (low - 0.5, low + 0.5)
    };
    let bins = 24;
    let width = (high - low) / bins as f64;
    let mut counts = vec![(0usize, 0usize); bins];
    for &(e, intact) in &visits {
        let b = (((e - low) / width) as usize).min(bins - 1);
        if intact {
            counts[b].0 += 1;
        } else {
            counts[b].1 += 1;
        }
    }
    let top = counts.iter().map(|c| c.0 + c.1).max().unwrap_or(1).max(1) as f64;
    let mut svg = Svg::new(640.0, 400.0);
    let frame = Frame {
        x: (low, high),
        y: (0.0, top * 1.08),
        left: 70.0,
        top: 40.0,
        width: 540.0,
        height: 290.0,
    };
    frame.axes(
        &mut svg,
        "energy of the minimum",
        "relaxations",
        "Minima found: intact and dissociated",
    );
    for (b, &(intact, broken)) in counts.iter().enumerate() {
        let x0 = frame.px(low + b as f64 * width) + 0.5;
        let w = (frame.px(low + (b + 1) as f64 * width) - x0 - 1.0).max(0.5);
        let y_intact = frame.py(intact as f64);
        let y_all = frame.py((intact + broken) as f64);
        svg.rect(x0, y_intact, w, frame.py(0.0) - y_intact, BLUE);
        svg.rect(x0, y_all, w, y_intact - y_all, ORANGE);
    }
    svg.rect(440.0, 52.0, 14.0, 10.0, BLUE);
    svg.text(460.0, 61.0, "start", 12.0, "intact");
    svg.rect(440.0, 72.0, 14.0, 10.0, ORANGE);
    svg.text(460.0, 81.0, "start", 12.0, "dissociated");
    svg.finish()
}

/// The anchor's lateral position of every intact relaxation folded into the
/// primitive cell, as a 2D histogram with the sites marked: the seed's fig-2dhist.
fn site_plot(
    sites: &SurfaceSites,
    points: &[[f64; 2]],
    counts: &BTreeMap<SiteKind, usize>,
) -> String {
    let [a, b] = sites.primitive;
    let corners = [[0.0, 0.0], a, [a[0] + b[0], a[1] + b[1]], b];
    let xs = corners.iter().map(|c| c[0]);
    let ys = corners.iter().map(|c| c[1]);
    let (x0, x1) = (
        xs.clone().fold(f64::INFINITY, f64::min),
        xs.fold(f64::NEG_INFINITY, f64::max),
    );
    let (y0, y1) = (
        ys.clone().fold(f64::INFINITY, f64::min),
        ys.fold(f64::NEG_INFINITY, f64::max),
    );
    let scale = 460.0 / (x1 - x0).max(y1 - y0);
    let (left, top) = (60.0, 50.0);
    let map = |p: [f64; 2]| (left + (p[0] - x0) * scale, top + (y1 - p[1]) * scale);
    let mut svg = Svg::new(640.0, top + (y1 - y0) * scale + 60.0);
    svg.text(
        320.0,
        28.0,
        "middle",
        14.0,
        "Adsorption sites visited (intact minima, every relaxation)",
    );
    // 2D histogram over a grid of the rhombus.
    let n = 18;
    let mut grid = vec![0usize; n * n];
    for p in points {
        let [u, v] = sites.fractional([p[0] + sites.origin[0], p[1] + sites.origin[1]]);
        let (i, j) = (
            ((u * n as f64) as usize).min(n - 1),
            ((v * n as f64) as usize).min(n - 1),
        );
        grid[i * n + j] += 1;
    }
    let most = grid.iter().copied().max().unwrap_or(0).max(1) as f64;
    for i in 0..n {
        for j in 0..n {
            let c = grid[i * n + j];
            if c == 0 {
                continue;
            }
            let at = |u: f64, v: f64| map([u * a[0] + v * b[0], u * a[1] + v * b[1]]);
            let (u0, v0, d) = (i as f64 / n as f64, j as f64 / n as f64, 1.0 / n as f64);
            let shade = c as f64 / most;
            // Light yellow (rare) to dark red (often), as the seed's figure.
            let colour = format!(
                "rgb({},{},{})",
                (255.0 - 75.0 * shade) as u8,
                (230.0 - 200.0 * shade) as u8,
                (150.0 - 130.0 * shade) as u8
            );
            svg.polygon(
                &[
                    at(u0, v0),
                    at(u0 + d, v0),
                    at(u0 + d, v0 + d),
                    at(u0, v0 + d),
                ],
                &format!("fill:{colour};stroke:none"),
            );
        }
    }
    let outline: Vec<(f64, f64)> = corners.iter().map(|&c| map(c)).collect();
    svg.polygon(&outline, "fill:none;stroke:black;stroke-width:1.5");
    // Sites, with their periodic copies on the cell's edges.
    for &(kind, s) in &sites.sites {
        let f = sites.fractional([s[0] + sites.origin[0], s[1] + sites.origin[1]]);
        // Rounding may put a corner site at 0.999…: snap it to 0.
        let f = f.map(|x| if x > 1.0 - 1e-6 { 0.0 } else { x });
        for (i, j) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
            if f[0] + i > 1.0 + 1e-6 || f[1] + j > 1.0 + 1e-6 {
                continue;
            }
            let (u, v) = (f[0] + i, f[1] + j);
            let p = [u * a[0] + v * b[0], u * a[1] + v * b[1]];
            let (x, y) = map(p);
            match kind {
                SiteKind::Top => {
                    svg.circle(x, y, 7.0, "fill:#9cc9f0;stroke:#1f4e79;stroke-width:1.5")
                }
                SiteKind::Bridge => svg.rect(x - 5.0, y - 5.0, 10.0, 10.0, "#1f4e79"),
                SiteKind::Fcc => svg.circle(x, y, 6.0, "fill:none;stroke:#f08080;stroke-width:2.5"),
                SiteKind::Hcp => svg.circle(x, y, 6.0, "fill:none;stroke:#8b0000;stroke-width:2.5"),
            }
        }
    }
    let legend_y = top + (y1 - y0) * scale + 30.0;
    let mut x = 60.0;
    for kind in [
        SiteKind::Top,
        SiteKind::Bridge,
        SiteKind::Fcc,
        SiteKind::Hcp,
    ] {
        match kind {
            SiteKind::Top => svg.circle(
                x,
                legend_y - 4.0,
                6.0,
                "fill:#9cc9f0;stroke:#1f4e79;stroke-width:1.5",
            ),
            SiteKind::Bridge => svg.rect(x - 5.0, legend_y - 9.0, 10.0, 10.0, "#1f4e79"),
            SiteKind::Fcc => svg.circle(
                x,
                legend_y - 4.0,
                6.0,
                "fill:none;stroke:#f08080;stroke-width:2.5",
            ),
            SiteKind::Hcp => svg.circle(
                x,
                legend_y - 4.0,
                6.0,
                "fill:none;stroke:#8b0000;stroke-width:2.5",
            ),
        }
        let count = counts.get(&kind).copied().unwrap_or(0);
        svg.text(
            x + 12.0,
            legend_y,
            "start",
            12.0,
            &format!("{} ({count})", kind.name()),
        );
        x += 130.0;
    }
    svg.finish()
}

fn write(path: &Path, text: &str) -> Result<()> {
    atoms::io::write_atomic(path, text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

/// Run `curvhop analyze`.
pub fn run(args: Args) -> Result<()> {
    let dir = &args.dir;
    let run = SearchDirectory::read(dir)?;
    let (checkpoint, records) = (&run.checkpoint, &run.records);
    let molecules = run.molecules()?;
    let anchor_atoms = match &args.anchor {
        Some(text) => text.parse::<Selection>()?.indices(&checkpoint.reference)?,
        None => molecules.atoms().to_vec(),
    };

    write(&dir.join("unique_minima.svg"), &unique_plot(records))?;
    write(&dir.join("energies.svg"), &energy_plot(records))?;
    let mut report = String::new();
    let _ = writeln!(report, "# Search report: {}\n", dir.display());
    let _ = writeln!(report, "| quantity | value |\n| --- | --- |");
    for (key, value) in &run.summary {
        let _ = writeln!(report, "| `{key}` | {value} |");
    }
    let _ = writeln!(
        report,
        "\n## Unique minima against step\n\n![unique minima](unique_minima.svg)\n"
    );
    let _ = writeln!(
        report,
        "## Energies of the minima found (every relaxation)\n\n![energies](energies.svg)\n"
    );

    let mut site_json = serde_json::Map::new();
    if let Some(visits) = run.site_visits(&anchor_atoms, molecules.atoms())? {
        write(
            &dir.join("sites.svg"),
            &site_plot(&visits.sites, &visits.points, &visits.counts),
        )?;
        let _ = writeln!(
            report,
            "## Adsorption sites\n\nThe anchor ({}) of every intact relaxation, folded into the primitive surface cell; each counted at its nearest high-symmetry site.\n\n![sites](sites.svg)\n\n| site | relaxations |\n| --- | ---: |",
            args.anchor
                .as_deref()
                .unwrap_or("centre of mass of the molecules")
        );
        for kind in [
            SiteKind::Top,
            SiteKind::Bridge,
            SiteKind::Fcc,
            SiteKind::Hcp,
        ] {
            let count = visits.counts.get(&kind).copied().unwrap_or(0);
            let _ = writeln!(report, "| {} | {count} |", kind.name());
            site_json.insert(kind.name().into(), count.into());
        }
        report.push('\n');
    }
    let _ = writeln!(
        report,
        "## Lowest minima\n\n| id | energy | first step | visits | intact | fragments |\n| ---: | ---: | ---: | ---: | --- | --- |"
    );
    let mut minima: Vec<&minima::store::Minimum> = checkpoint.minima.iter().collect();
    minima.sort_by(|x, y| x.energy.total_cmp(&y.energy).then(x.id.cmp(&y.id)));
    for m in minima.iter().take(15) {
        let _ = writeln!(
            report,
            "| {} | {:.6} | {} | {} | {} | {} |",
            m.id,
            m.energy,
            m.first_step,
            m.visits,
            if m.classification.intact { "yes" } else { "no" },
            m.classification.fragments_text()
        );
    }
    write(&dir.join("report.md"), &report)?;
    if args.json {
        let mut plots = vec!["unique_minima.svg", "energies.svg"];
        if !site_json.is_empty() {
            plots.push("sites.svg");
        }
        let out = serde_json::json!({
            "report": dir.join("report.md"),
            "plots": plots,
            "sites": site_json,
        });
        crate::print_stdout(&(serde_json::to_string_pretty(&out)? + "\n"))?;
    } else {
        eprintln!("curvhop: wrote {}", dir.join("report.md").display());
    }
    Ok(())
}
