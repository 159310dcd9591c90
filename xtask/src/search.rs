//! Basin-hopping steps per second on LJ clusters against pele, ASE's
//! `BasinHopping` and scipy's `basinhopping`, all in the same run.
//!
//! - pele (C++ LJ and L-BFGS under a Python loop): LJ38 and LJ75 from the
//!   same random starts, 3000 steps, k_B·T 0.8 ε, step width 0.4 σ,
//!   curvhop at fmax 1e-3 ε/σ and pele at RMS gradient 1e-3/√3 (see
//!   `peers/search_pele.py`); curvhop with one and two walkers, writing its
//!   search directory to disk (group commits at the defaults). Then steps/s
//!   against cluster size (13 to 150 atoms, 500 steps), the energy and
//!   forces of LJ38 against pele's C++ LJ, the time per step against the
//!   number of stored minima over a 20 000-step LJ38 run, and the walker
//!   scaling on CH4/Ag(111) with the composite model.
//! - ASE and scipy: LJ38, 200 steps, fmax 0.025 (ASE: the first 10 steps;
//!   its figure is a rate per step).

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use anyhow::{Context, Result, ensure};
use atoms::Structure;
use minima::classify::Molecules;
use minima::store::DuplicateOptions;
use potentials::{LennardJones, Potential};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use search::config::{Config, SearchOptions};
use search::moves::{CartesianMove, TrialMove};
use search::output::RunDirectory;
use search::{Acceptance, BasinSettings, NoOutput, Observer, ObserverError, Search};

use crate::bench::{Row, median_seconds, project_root, run_peer};

const STEPS: u64 = 200;
const KT: f64 = 0.8;
const STEP_WIDTH: f64 = 0.4;
const FMAX: f64 = 0.025;
/// Steps ASE runs: its rate is per step, at about a second each here. Runs
/// of 200 and 20 ASE steps once did not finish within 30 and 4 minutes (a
/// relaxation that does not end); the peer now stops a relaxation at 1000
/// LBFGS steps (`xtask/peers/search.py`).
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
        dissociation: search::Dissociation::Bonds,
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

/// Steps of the pele comparison (the runs).
const PELE_STEPS: u64 = 3000;
/// curvhop's force threshold in the pele comparison (ε/σ); pele's RMS tolerance is this / √3.
const PELE_FMAX: f64 = 1e-3;
/// Steps per size in the scan against the number of atoms.
const SCAN_STEPS: u64 = 500;
/// Steps of the run that measures time per step against stored minima.
const LONG_STEPS: u64 = 20_000;
/// Block length (steps) of that measurement.
const LONG_BLOCK: u64 = 2000;
/// Steps of each CH4/Ag(111) run of the walker scaling.
const CH4_STEPS: u64 = 600;
/// Global minima of LJ_n (Cambridge Cluster Database), ε.
const GLOBAL_MINIMA: [(usize, f64); 5] = [
    (13, -44.326801),
    (38, -173.928427),
    (75, -397.492331),
    (100, -557.039820),
    (150, -893.310258),
];

/// A lowest energy within this of the global minimum counts as finding it (ε).
const FOUND_TOLERANCE: f64 = 1e-4;

/// `n` atoms uniformly in a cube at LJ38's start density (side 3.6 σ for 38),
/// no pair closer than 0.9 σ, from a fixed seed: the same start for every code.
fn random_start(n: usize) -> Structure {
    let side = 3.6 * (n as f64 / 38.0).cbrt();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(n as u64);
    let mut positions: Vec<[f64; 3]> = Vec::with_capacity(n);
    while positions.len() < n {
        let p: [f64; 3] = std::array::from_fn(|_| rng.random_range(0.0..side));
        let far = positions.iter().all(|q| {
            let d: f64 = (0..3).map(|k| (p[k] - q[k]).powi(2)).sum();
            d > 0.81
        });
        if far {
            positions.push(p);
        }
    }
    Structure::new(vec![18; n], positions)
}

/// The start of LJ_n as a file both codes read: LJ38 the example, others generated.
fn start_file(n: usize) -> Result<(PathBuf, Structure)> {
    if n == 38 {
        let path = project_root().join("examples").join("lj38_random.extxyz");
        let start = atoms::io::read_first(&path)?;
        return Ok((path, start));
    }
    let path = bench_dir()?.join(format!("lj{n}_random.extxyz"));
    let start = random_start(n);
    atoms::io::write_file_atomic(&path, std::slice::from_ref(&start))?;
    Ok((path, start))
}

/// `target/bench`, on the project's disk (not tmpfs).
fn bench_dir() -> Result<PathBuf> {
    let dir = project_root().join("target").join("bench");
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}

/// A fresh directory `NAME-PID-K` in [`bench_dir`], K counting up, so that
/// searches on two threads of this process never share one.
fn scratch_dir(name: &str) -> Result<PathBuf> {
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let k = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = bench_dir()?.join(format!("{name}-{}-{k}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    Ok(dir)
}

/// What a measured search gave.
struct Measured {
    seconds: f64,
    lowest: f64,
    relax_steps: f64,
    minima: usize,
}

/// Records the mean wall time per step of each block of `every` steps and
/// the number of stored minima at its end.
struct Blocks {
    every: u64,
    last: Instant,
    rows: Vec<(u64, usize, f64)>,
}

impl Observer for Blocks {
    fn started(&mut self, _search: &Search<'_>) -> Result<(), ObserverError> {
        self.last = Instant::now();
        Ok(())
    }

    fn round(&mut self, search: &Search<'_>) -> Result<(), ObserverError> {
        let done = search.steps_done();
        if done > 0 && done % self.every == 0 {
            let minima = search.store().map_or(0, |s| s.len());
            let per_step = self.last.elapsed().as_secs_f64() / self.every as f64;
            self.rows.push((done, minima, per_step));
            self.last = Instant::now();
        }
        Ok(())
    }
}

/// An LJ search as `curvhop search` runs it with a Cartesian move, Metropolis
/// against the current minimum (pele's and scipy's rule), writing its search
/// directory under `target/bench` with the default group commits.
fn lj_search(
    start: &Structure,
    steps: u64,
    fmax: f64,
    walkers: usize,
    extra: Option<&mut dyn Observer>,
) -> Result<Measured> {
    lj_search_with(start, steps, fmax, walkers, None, 1, extra)
}

/// [`lj_search`] with L-BFGS keeping `memory` pairs instead of the
/// default, and the search's `seed`.
#[allow(clippy::too_many_arguments)]
fn lj_search_with(
    start: &Structure,
    steps: u64,
    fmax: f64,
    walkers: usize,
    memory: Option<usize>,
    seed: u64,
    extra: Option<&mut dyn Observer>,
) -> Result<Measured> {
    let lj = LennardJones::default();
    let mut relax = search::config::relax_defaults();
    relax.fmax = fmax;
    if let Some(memory) = memory {
        relax.memory = memory;
    }
    let settings = BasinSettings {
        steps,
        kt: KT,
        acceptance: Acceptance::Current,
        walkers,
        dissociation_check: false,
        accept_dissociated: true,
        new_contacts: search::NewContacts::Reject,
        dissociation: search::Dissociation::Bonds,
        seed,
    };
    let dir = scratch_dir("search-scratch")?;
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
    let mut movers: Vec<Box<dyn TrialMove>> = (0..walkers)
        .map(|_| CartesianMove::new(STEP_WIDTH).map(|m| Box::new(m) as Box<dyn TrialMove>))
        .collect::<Result<_, _>>()?;
    let never = AtomicBool::new(false);
    let mut directory = RunDirectory::open(&dir, false, SearchOptions::default().group_commit())?;
    let mut observers: Vec<&mut dyn Observer> = vec![&mut directory];
    if let Some(extra) = extra {
        observers.push(extra);
    }
    search.run(&mut movers, &mut observers, &never)?;
    let seconds = began.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(&dir);
    let summary = search.summary();
    ensure!(
        summary.failed_steps == 0,
        "{} failed steps in a bench search",
        summary.failed_steps
    );
    Ok(Measured {
        seconds,
        lowest: summary.lowest_energy,
        relax_steps: summary.mean_relax_steps,
        minima: summary.unique_minima,
    })
}

/// pele's search on the start in `path`: (steps/s, lowest, relaxation steps per step).
fn pele_search(path: &Path, steps: u64) -> Result<(String, f64, f64, f64)> {
    pele_search_seeded(path, steps, 1)
}

/// [`pele_search`] with numpy's random numbers seeded by `seed`.
fn pele_search_seeded(path: &Path, steps: u64, seed: u64) -> Result<(String, f64, f64, f64)> {
    let out = run_peer(
        "search_pele.py",
        &[
            path.to_str().context("path")?,
            &steps.to_string(),
            &KT.to_string(),
            &STEP_WIDTH.to_string(),
            &PELE_FMAX.to_string(),
            &seed.to_string(),
        ],
    )?;
    let value: serde_json::Value = serde_json::from_str(out.trim())?;
    ensure!(
        value["unconverged"].as_u64() == Some(0),
        "pele quenches did not converge: {value}"
    );
    Ok((
        value["code"].as_str().unwrap_or("pele").to_string(),
        value["steps_per_second"]
            .as_f64()
            .context("pele steps_per_second")?,
        value["lowest"].as_f64().context("pele lowest")?,
        value["relax_steps_per_step"]
            .as_f64()
            .context("pele relax steps")?,
    ))
}

fn global_minimum(n: usize) -> Option<f64> {
    GLOBAL_MINIMA.iter().find(|(m, _)| *m == n).map(|(_, e)| *e)
}

fn found(n: usize, lowest: f64) -> &'static str {
    match global_minimum(n) {
        Some(e) if lowest <= e + FOUND_TOLERANCE => "global minimum found",
        Some(_) => "global minimum not found",
        None => "",
    }
}

fn row(case: &str, code: String, value: f64, unit: &str) -> Row {
    Row {
        case: case.to_string(),
        code,
        value,
        unit: unit.to_string(),
    }
}

/// curvhop (1 and 2 walkers, on disk) against pele on LJ38 and LJ75.
fn against_pele(rows: &mut Vec<Row>) -> Result<()> {
    for n in [38, 75] {
        let (path, start) = start_file(n)?;
        let case = format!(
            "LJ{n}, {PELE_STEPS} steps, kT {KT}, dr {STEP_WIDTH}, fmax {PELE_FMAX} (pele: RMS {:.3e})",
            PELE_FMAX / 3f64.sqrt()
        );
        let one = lj_search(&start, PELE_STEPS, PELE_FMAX, 1, None)?;
        let two = lj_search(&start, PELE_STEPS, PELE_FMAX, 2, None)?;
        // pele's L-BFGS keeps 4 pairs, curvhop's 20 by default.
        let m4 = lj_search_with(&start, PELE_STEPS, PELE_FMAX, 1, Some(4), 1, None)?;
        let (code, pele_rate, pele_lowest, pele_relax) = pele_search(&path, PELE_STEPS)?;
        let rate = PELE_STEPS as f64 / one.seconds;
        let rate2 = PELE_STEPS as f64 / two.seconds;
        rows.push(row(
            &case,
            format!(
                "curvhop, 1 walker, on disk (lowest {:.6}, {}; {:.1} L-BFGS steps/BH step; {} minima)",
                one.lowest,
                found(n, one.lowest),
                one.relax_steps,
                one.minima
            ),
            rate,
            "steps/s",
        ));
        rows.push(row(
            &case,
            format!(
                "curvhop, 2 walkers, on disk (lowest {:.6}, {}; {:.1} L-BFGS steps/BH step)",
                two.lowest,
                found(n, two.lowest),
                two.relax_steps
            ),
            rate2,
            "steps/s",
        ));
        let rate_m4 = PELE_STEPS as f64 / m4.seconds;
        rows.push(row(
            &case,
            format!(
                "curvhop, 1 walker, on disk, [relax] memory = 4 (lowest {:.6}, {}; {:.1} L-BFGS steps/BH step)",
                m4.lowest,
                found(n, m4.lowest),
                m4.relax_steps
            ),
            rate_m4,
            "steps/s",
        ));
        rows.push(row(
            &case,
            format!(
                "{code} (lowest {pele_lowest:.6}, {}; {pele_relax:.1} L-BFGS steps/BH step)",
                found(n, pele_lowest)
            ),
            pele_rate,
            "steps/s",
        ));
        rows.push(row(
            &case,
            "ratio curvhop 1 walker / pele".into(),
            rate / pele_rate,
            "×",
        ));
        rows.push(row(
            &case,
            "ratio curvhop 2 walkers / pele".into(),
            rate2 / pele_rate,
            "×",
        ));
        rows.push(row(
            &case,
            "ratio curvhop 1 walker, memory 4 / pele".into(),
            rate_m4 / pele_rate,
            "×",
        ));
        rows.push(row(
            &case,
            "ratio curvhop 2 walkers / 1 walker".into(),
            rate2 / rate,
            "×",
        ));
    }
    Ok(())
}

/// Seeds of [`against_pele_seeds`].
const SEEDS: u64 = 5;

/// curvhop (1 walker, on disk) and pele on LJ38 and LJ75 with the move
/// seeds 1 to [`SEEDS`], run alternately: a basin-hopping trajectory is
/// chaotic, so the last bits of any change send it elsewhere, and with it
/// the relaxation steps per basin-hopping step (several per cent from one
/// seed to another); the medians compare the codes, not two trajectories.
fn against_pele_seeds(rows: &mut Vec<Row>) -> Result<()> {
    for n in [38, 75] {
        let (path, start) = start_file(n)?;
        let case = format!(
            "LJ{n}, {PELE_STEPS} steps, seeds 1–{SEEDS}, kT {KT}, dr {STEP_WIDTH}, fmax {PELE_FMAX}"
        );
        let (mut ours, mut theirs) = (Vec::new(), Vec::new());
        let (mut our_steps, mut their_steps) = (Vec::new(), Vec::new());
        let (mut our_found, mut their_found) = (0, 0);
        let mut code = String::new();
        for seed in 1..=SEEDS {
            let one = lj_search_with(&start, PELE_STEPS, PELE_FMAX, 1, None, seed, None)?;
            ours.push(PELE_STEPS as f64 / one.seconds);
            our_steps.push(one.relax_steps);
            our_found += usize::from(found(n, one.lowest) == "global minimum found");
            let (name, rate, lowest, relax) = pele_search_seeded(&path, PELE_STEPS, seed)?;
            code = name;
            theirs.push(rate);
            their_steps.push(relax);
            their_found += usize::from(found(n, lowest) == "global minimum found");
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let range = |v: &[f64]| {
            let (lo, hi) = v.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &x| {
                (lo.min(x), hi.max(x))
            });
            format!("{lo:.0}–{hi:.0}")
        };
        let (our_median, their_median) = (median(ours.clone()), median(theirs.clone()));
        rows.push(row(
            &case,
            format!(
                "curvhop, 1 walker, on disk: median (range {}; {:.1} L-BFGS steps/BH step on average; global minimum in {our_found} of {SEEDS})",
                range(&ours),
                mean(&our_steps)
            ),
            our_median,
            "steps/s",
        ));
        rows.push(row(
            &case,
            format!(
                "{code}: median (range {}; {:.1} L-BFGS steps/BH step on average; global minimum in {their_found} of {SEEDS})",
                range(&theirs),
                mean(&their_steps)
            ),
            their_median,
            "steps/s",
        ));
        rows.push(row(
            &case,
            "ratio of the medians, curvhop 1 walker / pele".into(),
            our_median / their_median,
            "×",
        ));
    }
    Ok(())
}

/// Steps per second against the number of atoms, both codes.
fn size_scan(rows: &mut Vec<Row>) -> Result<()> {
    for (n, _) in GLOBAL_MINIMA {
        let (path, start) = start_file(n)?;
        let case = format!("LJ{n}, {SCAN_STEPS} steps, fmax {PELE_FMAX}: steps/s against atoms");
        let one = lj_search(&start, SCAN_STEPS, PELE_FMAX, 1, None)?;
        let (code, pele_rate, pele_lowest, _) = pele_search(&path, SCAN_STEPS)?;
        let rate = SCAN_STEPS as f64 / one.seconds;
        rows.push(row(
            &case,
            format!("curvhop, 1 walker, on disk (lowest {:.6})", one.lowest),
            rate,
            "steps/s",
        ));
        rows.push(row(
            &case,
            format!("{code} (lowest {pele_lowest:.6})"),
            pele_rate,
            "steps/s",
        ));
        rows.push(row(
            &case,
            "ratio curvhop / pele".into(),
            rate / pele_rate,
            "×",
        ));
    }
    Ok(())
}

/// LJ38 energy + forces: curvhop, a plain reference loop, pele's C++ LJ.
fn energy_forces(rows: &mut Vec<Row>) -> Result<()> {
    let (path, start) = start_file(38)?;
    let case = "LJ38 energy + forces (703 pairs)";
    let lj = LennardJones::default();
    let mut forces = vec![[0.0; 3]; start.len()];
    let mut energy = 0.0;
    let curvhop = median_seconds(1.0, || {
        energy = lj.energy_forces(&start, &mut forces).unwrap_or(f64::NAN);
    });
    let mut reference_energy = 0.0;
    let reference = median_seconds(1.0, || {
        reference_energy = reference_lj(&start.positions, &mut forces);
    });
    ensure!(
        (energy - reference_energy).abs() < 1e-9 * energy.abs(),
        "LJ energies differ: {energy} against the reference loop's {reference_energy}"
    );
    let pairs = 703.0;
    rows.push(row(
        case,
        "curvhop LennardJones".into(),
        1e9 * curvhop / pairs,
        "ns/pair",
    ));
    rows.push(row(
        case,
        "reference loop (scalar, one running sum)".into(),
        1e9 * reference / pairs,
        "ns/pair",
    ));
    let out = run_peer(
        "search_pele.py",
        &[path.to_str().context("path")?, "--lj-batch", "20000"],
    )?;
    let value: serde_json::Value = serde_json::from_str(out.trim())?;
    let pele = value["ns_per_pair"].as_f64().context("pele ns_per_pair")?;
    let per_call = value["seconds_per_call"]
        .as_f64()
        .context("pele seconds_per_call")?;
    rows.push(row(
        case,
        "pele LJ.getEnergyGradient, C++ part (call on LJ38 − call on 2 atoms, 20 000 calls)".into(),
        pele,
        "ns/pair",
    ));
    rows.push(row(
        case,
        "pele LJ.getEnergyGradient per call from Python".into(),
        1e9 * per_call / pairs,
        "ns/pair",
    ));
    rows.push(row(
        case,
        "ratio pele C++ / curvhop".into(),
        pele * pairs / (1e9 * curvhop),
        "×",
    ));
    Ok(())
}

/// The plain double loop over pairs: one running energy sum, forces as it goes.
fn reference_lj(positions: &[[f64; 3]], forces: &mut [[f64; 3]]) -> f64 {
    forces.fill([0.0; 3]);
    let mut energy = 0.0;
    for i in 0..positions.len() {
        for j in i + 1..positions.len() {
            let d: [f64; 3] = std::array::from_fn(|k| positions[j][k] - positions[i][k]);
            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            let s6 = 1.0 / (r2 * r2 * r2);
            energy += 4.0 * (s6 * s6 - s6);
            let g = -24.0 * (2.0 * s6 * s6 - s6) / r2;
            for k in 0..3 {
                forces[i][k] += g * d[k];
                forces[j][k] -= g * d[k];
            }
        }
    }
    energy
}

/// Time per step against the number of stored minima over a long LJ38 run.
fn per_step_against_minima(rows: &mut Vec<Row>) -> Result<()> {
    let (_, start) = start_file(38)?;
    let mut blocks = Blocks {
        every: LONG_BLOCK,
        last: Instant::now(),
        rows: Vec::new(),
    };
    let run = lj_search(&start, LONG_STEPS, PELE_FMAX, 1, Some(&mut blocks))?;
    let case = format!(
        "LJ38, {LONG_STEPS} steps, 1 walker, on disk: time per step by block of {LONG_BLOCK}"
    );
    for (done, minima, per_step) in &blocks.rows {
        rows.push(row(
            &case,
            format!(
                "steps {}–{done}, {minima} minima stored at the end",
                done - LONG_BLOCK + 1
            ),
            1e3 * per_step,
            "ms/step",
        ));
    }
    rows.push(row(
        &case,
        format!(
            "whole run ({} minima, lowest {:.6})",
            run.minima, run.lowest
        ),
        1e3 * run.seconds / LONG_STEPS as f64,
        "ms/step",
    ));
    Ok(())
}

/// CH4/Ag(111) with the composite model (examples/ch4_ag111.toml): 1 and 2 walkers.
/// Alternating runs per walker-scaling case: the machine's speed drifts
/// between runs by more than the effect measured, so medians of several.
const SCALING_RUNS: usize = 5;

/// One search of the walker-scaling cases: `walkers` walkers, or (`None`)
/// two independent one-walker searches at once on two threads, the
/// machine's own ceiling for two threads of this work. Wall seconds.
type ScalingRun<'a> = dyn Fn(Option<usize>) -> Result<f64> + 'a;

/// Wall seconds of `search(walkers)`, or with `None` of two `search(1)` at
/// once, on the calling thread and a new one.
fn timed(walkers: Option<usize>, search: &(dyn Fn(usize) -> Result<()> + Sync)) -> Result<f64> {
    let began = Instant::now();
    match walkers {
        Some(w) => search(w)?,
        None => std::thread::scope(|scope| -> Result<()> {
            let other = scope.spawn(|| search(1));
            search(1)?;
            other
                .join()
                .map_err(|_| anyhow::anyhow!("a search thread panicked"))?
        })?,
    }
    Ok(began.elapsed().as_secs_f64())
}

/// Steps/s with 1 and 2 walkers and of two independent searches at once,
/// medians of [`SCALING_RUNS`] alternating runs, on LJ38 and CH4/Ag(111).
fn walker_scaling(rows: &mut Vec<Row>) -> Result<()> {
    let lj38 = project_root().join("examples").join("lj38_random.extxyz");
    let start = atoms::io::read_first(&lj38)?;
    let lj_search_of = |walkers: usize| -> Result<()> {
        lj_search(&start, PELE_STEPS, PELE_FMAX, walkers, None).map(|_| ())
    };
    let lj = |walkers: Option<usize>| timed(walkers, &lj_search_of);
    let config_path = project_root().join("examples").join("ch4_ag111.toml");
    let config = Config::read(&config_path)?;
    let structure = atoms::io::read_first(&config.structure_path(&config_path))?;
    let potential = config.potential.build(&structure)?;
    let molecules = config.molecules(&structure)?;
    let ch4_search = |walkers: usize| -> Result<()> {
        let mut config = config.clone();
        config.search.steps = CH4_STEPS;
        config.search.walkers = walkers;
        let dir = scratch_dir("search-ch4")?;
        let mut search = config.search(
            potential.as_ref(),
            structure.clone(),
            molecules.clone(),
            serde_json::Value::Null,
        )?;
        let mut movers = config.movers(&structure)?;
        let mut directory = RunDirectory::open(&dir, false, config.search.group_commit())?;
        search.run(&mut movers, &mut [&mut directory], &AtomicBool::new(false))?;
        drop(directory);
        let _ = std::fs::remove_dir_all(&dir);
        Ok(())
    };
    let ch4 = |walkers: Option<usize>| timed(walkers, &ch4_search);
    let cases: [(String, u64, &ScalingRun<'_>); 2] = [
        (
            format!("LJ38, {PELE_STEPS} steps, fmax {PELE_FMAX}, on disk"),
            PELE_STEPS,
            &lj,
        ),
        (
            format!("CH4/Ag(111), composite model, {CH4_STEPS} steps, on disk"),
            CH4_STEPS,
            &ch4,
        ),
    ];
    for (case, steps, run) in cases {
        let (mut one, mut two, mut apart) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..SCALING_RUNS {
            one.push(run(Some(1))?);
            two.push(run(Some(2))?);
            apart.push(run(None)?);
        }
        let rate = |seconds: Vec<f64>, searches: f64| searches * steps as f64 / median(seconds);
        let (one, two, apart) = (rate(one, 1.0), rate(two, 1.0), rate(apart, 2.0));
        let medians = format!("median of {SCALING_RUNS} alternating runs");
        rows.push(row(
            &case,
            format!("curvhop, 1 walker ({medians})"),
            one,
            "steps/s",
        ));
        rows.push(row(
            &case,
            format!("curvhop, 2 walkers ({medians})"),
            two,
            "steps/s",
        ));
        rows.push(row(
            &case,
            format!("two 1-walker searches at once on two threads, together ({medians})"),
            apart,
            "steps/s",
        ));
        rows.push(row(
            &case,
            "ratio 2 walkers / 1 walker".into(),
            two / one,
            "×",
        ));
        rows.push(row(
            &case,
            "ratio two searches at once / one (the machine's ceiling for two threads)".into(),
            apart / one,
            "×",
        ));
    }
    Ok(())
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Time curvhop against pele, ASE and scipy.
pub fn run() -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    against_pele(&mut rows)?;
    against_pele_seeds(&mut rows)?;
    size_scan(&mut rows)?;
    energy_forces(&mut rows)?;
    per_step_against_minima(&mut rows)?;
    walker_scaling(&mut rows)?;
    rows.extend(against_ase_and_scipy()?);
    Ok(rows)
}

/// curvhop's loop (without and with its output files) against ASE and scipy.
fn against_ase_and_scipy() -> Result<Vec<Row>> {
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
            code: "curvhop with steps.jsonl, checkpoints, minima (group commits)".into(),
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
