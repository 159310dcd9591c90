//! Gradients per second for retinoic acid with GFN-FF and GFN2-xTB: curvhop
//! calling libxtb in-process against the xtb program run once per gradient
//! by a file-based, ASE-style Python driver (`peers/xtb_program.py`).
//!
//! Both compute the same frames: retinoic acid rattled by up to 0.02 Å, as
//! consecutive steps of a local optimization look to the engine. curvhop
//! keeps its calculator (GFN-FF topology, xTB density) between frames; the
//! driver runs in one directory, so the program reads the previous run's
//! `gfnff_topo` and `xtbrestart` as well. The energies of the two must agree
//! to 1e-6 Hartree, or the group fails.
//!
//! The cost of isolation: the same frames through libxtb in this process
//! and through a worker process of the curvhop program
//! (`potentials::worker`, what `isolate = true` runs; the program is built
//! with `cargo build --release -p curvhop-cli` first), by wall clock and by CPU
//! time (this process's plus the worker's), as medians over rounds that
//! alternate the two, so that the shared machine's changing load falls on
//! both alike. Their energies must agree to 1e-6 Hartree, or the group fails.

use std::fmt::Write as _;
use std::time::Instant;

use anyhow::{Context, Result, bail, ensure};
use atoms::Structure;
use potentials::worker::{WorkerCommand, WorkerPotential};
use potentials::xtb::{HARTREE_IN_EV, Method, Xtb, XtbOptions};
use potentials::{Potential, PotentialConfig};

use crate::bench::{Row, curvhop_program, project_root, run_peer};

/// How many rattled frames each pass computes.
const FRAMES: usize = 8;

/// One of the shared molecules of `tests/data`.
fn read_molecule(name: &str) -> Result<Structure> {
    let path = project_root()
        .join("tests")
        .join("data")
        .join(format!("{name}.extxyz"));
    Ok(atoms::io::read_first(&path)?)
}

/// `FRAMES` copies of `structure`, each atom moved by up to 0.02 Å per axis.
fn rattled_frames(structure: &Structure) -> Vec<Structure> {
    let mut seed: u64 = 2024;
    let mut uniform = || {
        // A fixed linear congruential sequence: the benchmark needs fixed,
        // not random, geometries.
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    (0..FRAMES)
        .map(|_| {
            let mut frame = structure.clone();
            for p in &mut frame.positions {
                for x in p.iter_mut() {
                    *x += 0.04 * uniform();
                }
            }
            frame
        })
        .collect()
}

fn write_xyz(frames: &[Structure]) -> String {
    let mut text = String::new();
    for frame in frames {
        let _ = writeln!(text, "{}\n", frame.len());
        for (p, symbol) in frame.positions.iter().zip(frame.symbols()) {
            let _ = writeln!(text, "{symbol} {:.10} {:.10} {:.10}", p[0], p[1], p[2]);
        }
    }
    text
}

/// Wall-clock and CPU time per gradient.
struct Timing {
    wall: f64,
    cpu: f64,
}

/// User + system CPU seconds of this process so far, from `/proc/self/stat`
/// (in clock ticks of 1/100 s, Linux's fixed USER_HZ).
fn process_cpu_seconds() -> Result<f64> {
    cpu_seconds_of("self")
}

/// User + system CPU seconds of process `pid` (`"self"` for this one) so far.
fn cpu_seconds_of(pid: &str) -> Result<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))?;
    let after_name = stat.rsplit_once(')').context("/proc/self/stat")?.1;
    let fields: Vec<&str> = after_name.split_whitespace().collect();
    // Fields 14 (utime) and 15 (stime) of proc(5); field 3 comes first here.
    let ticks: f64 = fields
        .get(11..13)
        .context("/proc/self/stat")?
        .iter()
        .map(|field| field.parse::<f64>())
        .sum::<Result<f64, _>>()?;
    Ok(ticks / 100.0)
}

/// Time per gradient through the library over at least `passes` passes,
/// more until three seconds are filled (a pass is short), and the energies
/// (Hartree) of the last pass.
fn time_library(method: Method, frames: &[Structure], passes: usize) -> Result<(Timing, Vec<f64>)> {
    let xtb = Xtb::with_method(method)?;
    let (timing, energies) = time_model(&xtb, frames, passes)?;
    ensure!(
        xtb.setups() == 1,
        "the calculator was set up {} times",
        xtb.setups()
    );
    Ok((timing, energies))
}

/// [`time_library`] for any model.
fn time_model(
    xtb: &dyn Potential,
    frames: &[Structure],
    passes: usize,
) -> Result<(Timing, Vec<f64>)> {
    let mut forces = vec![[0.0; 3]; frames[0].len()];
    // The first call sets the calculator up; the driver's first run does the
    // same work, and is timed, in its own first pass.
    xtb.energy_forces(&frames[0], &mut forces)?;
    let mut energies = Vec::new();
    let mut count = 0;
    let wall = Instant::now();
    let cpu = process_cpu_seconds()?;
    while count < passes * frames.len() || wall.elapsed().as_secs_f64() < 3.0 {
        energies.clear();
        for frame in frames {
            energies.push(xtb.energy_forces(frame, &mut forces)? / HARTREE_IN_EV);
            count += 1;
        }
    }
    let timing = Timing {
        wall: wall.elapsed().as_secs_f64() / count as f64,
        cpu: (process_cpu_seconds()? - cpu) / count as f64,
    };
    Ok((timing, energies))
}

/// Seconds per gradient (wall, CPU of this process plus process `worker`)
/// over `repeats` passes through `frames`, and the last pass's energies (Eh).
fn time_block(
    model: &dyn Potential,
    frames: &[Structure],
    repeats: usize,
    worker: Option<u32>,
) -> Result<(Timing, Vec<f64>)> {
    let cpu_now = || -> Result<f64> {
        let worker = match worker {
            Some(pid) => cpu_seconds_of(&pid.to_string())?,
            None => 0.0,
        };
        Ok(process_cpu_seconds()? + worker)
    };
    let mut forces = vec![[0.0; 3]; frames[0].len()];
    let mut energies = Vec::new();
    let wall = Instant::now();
    let cpu = cpu_now()?;
    for _ in 0..repeats {
        energies.clear();
        for frame in frames {
            energies.push(model.energy_forces(frame, &mut forces)? / HARTREE_IN_EV);
        }
    }
    let count = (repeats * frames.len()) as f64;
    let timing = Timing {
        wall: wall.elapsed().as_secs_f64() / count,
        cpu: (cpu_now()? - cpu) / count,
    };
    Ok((timing, energies))
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Gradients per second in-process and in a worker process, by wall clock
/// and by CPU time (this process's plus the worker's), and the overhead per
/// gradient: medians over `rounds` rounds that alternate the two, so that
/// the machine's changing load falls on both alike.
fn worker_overhead(method: Method, label: &str, repeats: usize, rounds: usize) -> Result<Vec<Row>> {
    let molecule = read_molecule("retinoic_acid")?;
    let frames = rattled_frames(&molecule);
    let xtb = Xtb::with_method(method)?;
    let config = PotentialConfig::Xtb(XtbOptions {
        isolate: false,
        ..XtbOptions::new(method)
    });
    let worker = WorkerPotential::new(
        WorkerCommand::curvhop(curvhop_program()?),
        &config,
        &molecule,
    )?;
    let pid = worker
        .worker_pid()
        .context("the worker potential has no worker on this thread")?;
    // Set both up (the first call does) before timing.
    time_block(&xtb, &frames, 1, None)?;
    time_block(&worker, &frames, 1, Some(pid))?;
    let mut samples: [Vec<f64>; 6] = Default::default();
    for _ in 0..rounds {
        let (in_process, expected) = time_block(&xtb, &frames, repeats, None)?;
        let (isolated, energies) = time_block(&worker, &frames, repeats, Some(pid))?;
        // GFN-FF agrees to the last bit; xTB's SCF starts from the density
        // of the previous call, which is the same on both sides here.
        for (a, b) in energies.iter().zip(&expected) {
            ensure!(
                (a - b).abs() <= 1e-6,
                "{label}: worker energy {a} Eh differs from in-process {b} Eh"
            );
        }
        for (k, value) in [
            in_process.wall,
            isolated.wall,
            isolated.wall - in_process.wall,
            in_process.cpu,
            isolated.cpu,
            isolated.cpu - in_process.cpu,
        ]
        .into_iter()
        .enumerate()
        {
            samples[k].push(value);
        }
    }
    let [
        mut wall_in,
        mut wall_iso,
        mut wall_extra,
        mut cpu_in,
        mut cpu_iso,
        mut cpu_extra,
    ] = samples;
    let mut rows = Vec::new();
    for (clock, in_process, isolated, extra) in [
        (
            "wall clock",
            median(&mut wall_in),
            median(&mut wall_iso),
            median(&mut wall_extra),
        ),
        (
            "CPU time",
            median(&mut cpu_in),
            median(&mut cpu_iso),
            median(&mut cpu_extra),
        ),
    ] {
        let case = format!(
            "retinoic acid (50 atoms), {label}, {clock}, isolation (medians of {rounds} alternating rounds)"
        );
        rows.push(Row {
            case: case.clone(),
            code: "curvhop, libxtb in-process (isolate = false)".into(),
            value: 1.0 / in_process,
            unit: "gradients/s".into(),
        });
        rows.push(Row {
            case: case.clone(),
            code: "curvhop, libxtb in a worker process (isolate = true)".into(),
            value: 1.0 / isolated,
            unit: "gradients/s".into(),
        });
        rows.push(Row {
            case: case.clone(),
            code: "worker overhead per gradient".into(),
            value: 1e6 * extra,
            unit: "µs".into(),
        });
        rows.push(Row {
            case,
            code: "worker overhead".into(),
            value: 100.0 * extra / in_process,
            unit: "%".into(),
        });
    }
    Ok(rows)
}

/// Time library and program for one method; return the rows.
fn compare(method: Method, label: &str, flags: &str, passes: usize) -> Result<Vec<Row>> {
    let molecule = read_molecule("retinoic_acid")?;
    let frames = rattled_frames(&molecule);
    let input = std::env::temp_dir().join("curvhop-bench-xtb-frames.xyz");
    std::fs::write(&input, write_xyz(&frames))?;
    let (library, library_energies) = time_library(method, &frames, passes)?;
    let output = run_peer(
        "xtb_program.py",
        &[
            input.to_str().context("temp path")?,
            flags,
            &passes.to_string(),
        ],
    )?;
    let peer: serde_json::Value =
        serde_json::from_str(output.trim()).with_context(|| format!("peer output {output:?}"))?;
    let program = Timing {
        wall: peer["wall_seconds"].as_f64().context("peer wall_seconds")?,
        cpu: peer["cpu_seconds"].as_f64().context("peer cpu_seconds")?,
    };
    let program_energies: Vec<f64> = peer["energies"]
        .as_array()
        .context("peer energies")?
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .collect();
    ensure!(
        program_energies.len() == library_energies.len(),
        "peer returned {} energies for {} frames",
        program_energies.len(),
        library_energies.len()
    );
    for (i, (a, b)) in library_energies.iter().zip(&program_energies).enumerate() {
        if (a - b).abs() > 1e-6 {
            bail!("{label} frame {i}: library {a} Eh, program {b} Eh");
        }
    }
    let mut rows = Vec::new();
    for (clock, library, program) in [
        ("wall clock", library.wall, program.wall),
        ("CPU time", library.cpu, program.cpu),
    ] {
        let case = format!("retinoic acid (50 atoms), {label}, {clock}");
        rows.push(Row {
            case: case.clone(),
            code: "curvhop (libxtb in-process)".into(),
            value: 1.0 / library,
            unit: "gradients/s".into(),
        });
        rows.push(Row {
            case: case.clone(),
            code: "xtb 6.5.1 program, one run per gradient".into(),
            value: 1.0 / program,
            unit: "gradients/s".into(),
        });
        rows.push(Row {
            case,
            code: "ratio curvhop / program".into(),
            value: program / library,
            unit: "×".into(),
        });
    }
    Ok(rows)
}

/// The `xtb` group: GFN-FF and GFN2-xTB.
pub fn run() -> Result<Vec<Row>> {
    // The peer's xtb runs write into the working directory: keep them out
    // of the source tree (curvhop's own setups use a private directory).
    let previous = std::env::current_dir()?;
    let scratch = project_root().join("target").join("bench");
    std::fs::create_dir_all(&scratch)?;
    std::env::set_current_dir(&scratch)?;
    let rows = worker_overhead(Method::GfnFf, "GFN-FF", 50, 15).and_then(|mut rows| {
        rows.extend(worker_overhead(Method::Gfn2, "GFN2-xTB", 1, 15)?);
        rows.extend(compare(Method::GfnFf, "GFN-FF", "--gfnff", 5)?);
        rows.extend(compare(Method::Gfn2, "GFN2-xTB", "--gfn 2", 3)?);
        Ok(rows)
    });
    std::env::set_current_dir(previous)?;
    rows
}
