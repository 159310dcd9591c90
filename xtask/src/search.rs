//! Basin-hopping steps per second on LJ38 against ASE's `BasinHopping` and
//! scipy's `basinhopping`: same start, 200 steps, k_B·T 0.8 ε, step width
//! 0.4 σ, fmax 0.025, L-BFGS relaxations in all three (ASE: the first
//! 10 steps; its figure is a rate per step).

use std::sync::atomic::AtomicBool;
use std::time::Instant;

use anyhow::{Context, Result};
use potentials::LennardJones;
use search::classify::Molecules;
use search::moves::{CartesianMove, TrialMove};
use search::output::RunDirectory;
use search::store::DuplicateOptions;
use search::{Acceptance, BasinSettings, NoOutput, Observer, Search};

use crate::bench::{Row, project_root, run_peer};

const STEPS: u64 = 200;
const KT: f64 = 0.8;
const STEP_WIDTH: f64 = 0.4;
const FMAX: f64 = 0.025;
/// Steps ASE runs: its rate is per step. Runs of 200 and 20 ASE steps did
/// not finish within 30 and 4 minutes on the benchmark machine (a
/// relaxation that does not end), 10 steps take seconds.
const ASE_STEPS: u64 = 10;

/// One 200-step search; (seconds, lowest energy, mean relaxation steps).
fn one_search(start: &atoms::Structure, with_files: bool) -> Result<(f64, f64, f64)> {
    let lj = LennardJones::default();
    let mut relax = search::config::relax_defaults();
    relax.fmax = FMAX;
    let settings = BasinSettings {
        steps: STEPS,
        kt: KT,
        acceptance: Acceptance::Current,
        walkers: 1,
        dissociation_check: false,
        accept_dissociated: true,
        new_contacts: search::NewContacts::Reject,
        seed: 1,
    };
    let began = Instant::now();
    let mut search = Search::new(
        &lj,
        start.clone(),
        relax,
        Molecules::detect(start, 0.5)?,
        DuplicateOptions::default(),
        settings,
        serde_json::Value::Null,
    )?;
    let mut movers: Vec<Box<dyn TrialMove>> = vec![Box::new(CartesianMove::new(STEP_WIDTH)?)];
    let never = AtomicBool::new(false);
    if with_files {
        let dir = std::env::temp_dir().join(format!("curvhop-bench-search-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut directory = RunDirectory::open(
            &dir,
            false,
            search::config::SearchOptions::default().group_commit(),
        )?;
        let mut observers: Vec<&mut dyn Observer> = vec![&mut directory];
        search.run(&mut movers, &mut observers, &never)?;
        let _ = std::fs::remove_dir_all(&dir);
    } else {
        search.run(&mut movers, &mut [&mut NoOutput], &never)?;
    }
    let seconds = began.elapsed().as_secs_f64();
    let summary = search.summary();
    Ok((seconds, summary.lowest_energy, summary.mean_relax_steps))
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Time curvhop's loop (without and with its output files) and both peers.
pub fn run() -> Result<Vec<Row>> {
    let path = project_root().join("examples").join("lj38_random.extxyz");
    let start = atoms::io::read_first(&path)?;
    let mut runs = Vec::new();
    for _ in 0..5 {
        runs.push(one_search(&start, false)?);
    }
    let (_, lowest, mean_steps) = runs[0];
    let seconds = median(runs.iter().map(|r| r.0).collect());
    let with_files = median(
        (0..3)
            .map(|_| one_search(&start, true).map(|r| r.0))
            .collect::<Result<Vec<_>>>()?,
    );
    let peer = run_peer(
        "search.py",
        &[
            path.to_str().context("path")?,
            &STEPS.to_string(),
            &KT.to_string(),
            &STEP_WIDTH.to_string(),
            &FMAX.to_string(),
            &ASE_STEPS.to_string(),
        ],
    )?;
    let case = format!("LJ38, {STEPS} steps, kT {KT}, dr {STEP_WIDTH}, fmax {FMAX}");
    let rate = STEPS as f64 / seconds;
    let mut rows = vec![
        Row {
            case: case.clone(),
            code: format!("curvhop (lowest {lowest:.4}, {mean_steps:.0} L-BFGS steps/relaxation)"),
            value: rate,
            unit: "steps/s".into(),
        },
        Row {
            case: case.clone(),
            code: "curvhop with steps.jsonl (fsync per step), checkpoints, minima".into(),
            value: STEPS as f64 / with_files,
            unit: "steps/s".into(),
        },
    ];
    for line in peer.lines().filter(|l| !l.trim().is_empty()) {
        let value: serde_json::Value = serde_json::from_str(line)?;
        let code = value["code"].as_str().unwrap_or("peer").to_string();
        let peer_rate = value["steps_per_second"]
            .as_f64()
            .context("peer steps_per_second")?;
        let peer_lowest = value["lowest"].as_f64().unwrap_or(f64::NAN);
        rows.push(Row {
            case: case.clone(),
            code: format!("{code} (lowest {peer_lowest:.4})"),
            value: peer_rate,
            unit: "steps/s".into(),
        });
        rows.push(Row {
            case: case.clone(),
            code: format!("ratio curvhop / {code}"),
            value: rate / peer_rate,
            unit: "×".into(),
        });
    }
    Ok(rows)
}
