//! A basin-hopping search over the i-PI socket with a real engine: CH4 on
//! Ag(111) with tblite's GFN1-xTB (ASE `SocketClient`, one process per
//! client, `OMP_NUM_THREADS=1`), two walkers, once with one client and once
//! with two. Both runs start at the GFN1 minimum of `docs/engines` (so the
//! start's relaxation is short and the steps are what is timed) and make
//! the same steps: the speed-up is the 1-client wall time over the
//! 2-client one. The two runs must find the same minima (energies to
//! 1e-4 eV); their evaluation counts may differ by a few, since each
//! tblite process starts its SCF from its own previous density, so a
//! client's answer depends on what it computed before by ~1e-8 eV, which
//! can move where a relaxation stops below fmax.
//!
//! Steps per run: 20, or `CURVHOP_BENCH_IPI_STEPS`.

use std::path::Path;
use std::process::Command;

use anyhow::{Context, Result, bail};

use crate::bench::{Row, curvhop_program, peer_python, project_root, run_checked};

/// What one run's `summary.json` says.
struct Run {
    wall: f64,
    evaluations: u64,
    per_client: Vec<u64>,
    /// Energies of the minima (eV), in the store's order.
    minima: Vec<f64>,
    failed: u64,
}

fn search(program: &Path, python: &Path, clients: usize, steps: u64) -> Result<Run> {
    let root = project_root();
    let dir = root
        .join("target/bench/ipi-search")
        .join(format!("{clients}-clients"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let minimum = root.join("docs/engines/tblite_ch4_ag111_minima.extxyz");
    let client = root.join("examples/engines/tblite_gfn1.py");
    let name = format!("curvhop-bench-tblite-{}-{clients}", std::process::id());
    let config = format!(
        "structure = \"{}\"\nseed = 1\n\n[potential]\nkind = \"ipi\"\naddress = \"unix:{name}\"\nclients = {clients}\ntimeout = 600.0\ncommand = \"OMP_NUM_THREADS=1 exec {} {} {} unix:{{name}}\"\n\n[search]\nsteps = {steps}\nwalkers = 2\ntemperature = 300.0\nmolecules = [\"tag:0\"]\n\n[relax]\nfmax = 0.05\n\n[moves]\ncoords = \"cartesian\"\nstep_width = 0.4\n",
        minimum.display(),
        python.display(),
        client.display(),
        minimum.display(),
    );
    std::fs::write(dir.join("run.toml"), config)?;
    let output = Command::new(program)
        .args(["search", "run.toml", "--out", "out", "--quiet", "--json"])
        .current_dir(&dir)
        .output()
        .context("running curvhop search")?;
    if !output.status.success() {
        bail!(
            "curvhop search with {clients} client(s) failed: {}",
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let summary: serde_json::Value = serde_json::from_slice(&output.stdout)
        .context("the summary curvhop printed is not JSON")?;
    let per_client = summary["engine"]["clients"]
        .as_array()
        .map(|c| c.iter().filter_map(|c| c["evaluations"].as_u64()).collect())
        .unwrap_or_default();
    let minima = atoms::io::read_file(&dir.join("out/minima.extxyz"))?
        .iter()
        .map(|m| m.energy().unwrap_or(f64::NAN))
        .collect();
    Ok(Run {
        wall: summary["wall_seconds"].as_f64().unwrap_or(f64::NAN),
        evaluations: summary["energy_evaluations"].as_u64().unwrap_or(0),
        per_client,
        minima,
        failed: summary["failed_steps"].as_u64().unwrap_or(0),
    })
}

/// The rows: wall time with 1 and 2 clients, evaluations, the speed-up.
pub fn run() -> Result<Vec<Row>> {
    let steps = match std::env::var("CURVHOP_BENCH_IPI_STEPS") {
        Ok(text) => text
            .parse::<u64>()
            .with_context(|| format!("CURVHOP_BENCH_IPI_STEPS={text}: not a step count"))?,
        Err(_) => 20,
    };
    let python = peer_python()?;
    let has_tblite = Command::new(&python)
        .args(["-c", "import tblite.ase"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_tblite {
        run_checked(Command::new(&python).args(["-m", "pip", "install", "--quiet", "tblite"]))?;
    }
    let program = curvhop_program()?;
    let one = search(&program, &python, 1, steps)?;
    let two = search(&program, &python, 2, steps)?;
    let same = one.minima.len() == two.minima.len()
        && one
            .minima
            .iter()
            .zip(&two.minima)
            .all(|(a, b)| (a - b).abs() < 1e-4);
    if !same {
        bail!(
            "the 1- and 2-client runs found different minima: {:?} eV against {:?} eV",
            one.minima,
            two.minima
        );
    }
    let case = format!("CH4/Ag(111) tblite GFN1, {steps} steps, 2 walkers");
    let mut rows = Vec::new();
    for (clients, run) in [(1, &one), (2, &two)] {
        rows.push(Row {
            case: case.clone(),
            code: format!(
                "{clients} client(s): {} evaluations {:?}, {} failed steps",
                run.evaluations, run.per_client, run.failed
            ),
            value: run.wall,
            unit: "s wall".into(),
        });
    }
    rows.push(Row {
        case: case.clone(),
        code: "speed-up, 1 client's wall time / 2 clients'".into(),
        value: one.wall / two.wall,
        unit: "×".into(),
    });
    rows.push(Row {
        case,
        code: "speed-up per evaluation, (wall / evaluations) 1 client / 2 clients".into(),
        value: (one.wall / one.evaluations as f64) / (two.wall / two.evaluations as f64),
        unit: "×".into(),
    });
    Ok(rows)
}
