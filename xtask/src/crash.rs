//! `cargo xtask crash [--kills N] [--seed S] [--case lj38|ch4] [--steps N]`:
//! a search killed with SIGKILL at random instants, resumed each time,
//! ends with the files of an uninterrupted run.
//!
//! The release `curvhop` first runs the case uninterrupted (the reference,
//! whose wall time T it measures). Then the same search runs again as a
//! chain: N kill instants are drawn from a generator seeded with S,
//! uniformly over (0, T) and sorted, and run k of the chain (a fresh start,
//! then `--resume` whenever a checkpoint exists) is killed with SIGKILL
//! when the (k+1)-th instant is reached, counted from the chain's start;
//! after the last kill a final `--resume` runs to the end. Commits come
//! every [`CHECKPOINT_STEPS`] steps (never by time) and the store grows to
//! hundreds of minima, so a good part of the wall time is spent writing
//! `minima.extxyz`, `summary.json` and `checkpoint.json`, and kills land
//! in those writes. A kill that leaves steps logged beyond the checkpoint
//! came inside a commit (between its append of the log and its rename of
//! the checkpoint); one that leaves a write's temporary file behind
//! (`.NAME.PID.N.tmp`) came during the write of a file.
//!
//! After every kill the directory is checked: the checkpoint (with its
//! minima from `minima.jsonl`) and the minima file read, and the steps log's first `steps_done + 1` lines are the
//! reference's (timing fields aside). At the end `minima.extxyz` and
//! `minima.jsonl` must be byte-identical to the reference's and
//! `summary.json`, `checkpoint.json`
//! and every line of `steps.jsonl` equal but for the timing fields (the
//! module docs of `search::output` list them). Any difference is an error.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

use crate::bench::{curvhop_program, project_root};

/// Steps between two commits: frequent, so that kills hit them.
const CHECKPOINT_STEPS: u64 = 4;

/// The fields that differ between two runs of one search.
const TIMING_FIELDS: [&str; 4] = ["seconds", "move_seconds", "wall_seconds", "elapsed_seconds"];

/// A case: its config file (written into the work directory) and default steps.
struct Case {
    name: &'static str,
    /// The example whose config and structure are used.
    example: &'static str,
    structure: &'static str,
    steps: u64,
}

const CASES: [Case; 2] = [
    Case {
        name: "lj38",
        example: "examples/lj38.toml",
        structure: "examples/lj38_random.extxyz",
        steps: 1500,
    },
    Case {
        name: "ch4",
        example: "examples/ch4_ag111_cdic.toml",
        structure: "examples/ch4_ag111_2x2x4.extxyz",
        steps: 300,
    },
];

/// The parsed command line.
struct Options {
    kills: usize,
    seed: u64,
    case: &'static Case,
    steps: Option<u64>,
}

fn parse(args: &[String]) -> Result<Options> {
    let mut options = Options {
        kills: 20,
        seed: 1,
        case: &CASES[0],
        steps: None,
    };
    let mut args = args.iter();
    while let Some(flag) = args.next() {
        let mut value = || {
            args.next()
                .with_context(|| format!("{flag} needs a value"))
                .cloned()
        };
        match flag.as_str() {
            "--kills" => options.kills = value()?.parse().context("--kills")?,
            "--seed" => options.seed = value()?.parse().context("--seed")?,
            "--steps" => options.steps = Some(value()?.parse().context("--steps")?),
            "--case" => {
                let name = value()?;
                options.case = CASES
                    .iter()
                    .find(|c| c.name == name)
                    .with_context(|| format!("--case {name}: expected lj38 or ch4"))?;
            }
            "--help" | "-h" => {
                println!(
                    "usage: cargo xtask crash [--kills N (20)] [--seed S (1)] [--case lj38|ch4] [--steps N]"
                );
                std::process::exit(0);
            }
            other => bail!("unknown argument `{other}`; see cargo xtask crash --help"),
        }
    }
    Ok(options)
}

/// The example's config with frequent commits, its structure copied beside it.
fn write_config(case: &Case, directory: &Path) -> Result<PathBuf> {
    let root = project_root();
    let text = std::fs::read_to_string(root.join(case.example))
        .with_context(|| format!("reading {}", case.example))?;
    ensure!(
        text.contains("\n[search]\n"),
        "{} has no [search] table",
        case.example
    );
    let commit = format!(
        "\n[search]\ncheckpoint_steps = {CHECKPOINT_STEPS}\ncheckpoint_seconds = 1000000.0\n"
    );
    let text = text.replacen("\n[search]\n", &commit, 1);
    let structure = root.join(case.structure);
    let name = structure.file_name().context("structure file name")?;
    std::fs::copy(&structure, directory.join(name))
        .with_context(|| format!("copying {}", structure.display()))?;
    let config = directory.join(format!("{}.toml", case.name));
    std::fs::write(&config, text)?;
    Ok(config)
}

/// `curvhop search CONFIG --out OUT --steps N --quiet [--resume]`, started.
fn start(program: &Path, config: &Path, out: &Path, steps: u64, resume: bool) -> Result<Child> {
    let mut command = Command::new(program);
    command
        .arg("search")
        .arg(config)
        .arg("--out")
        .arg(out)
        .args(["--steps", &steps.to_string(), "--quiet"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    if resume {
        command.arg("--resume");
    }
    command.spawn().context("starting curvhop search")
}

/// Wait for `child` and fail with its stderr unless it succeeded.
fn finish(child: Child, what: &str) -> Result<()> {
    let output = child.wait_with_output()?;
    ensure!(
        output.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&output.stderr).trim()
    );
    Ok(())
}

/// `value` without the timing fields, at any depth.
fn untimed(mut value: serde_json::Value) -> serde_json::Value {
    if let serde_json::Value::Object(map) = &mut value {
        for key in TIMING_FIELDS {
            map.remove(key);
        }
        for v in map.values_mut() {
            *v = untimed(v.take());
        }
    }
    value
}

fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).with_context(|| path.display().to_string())?;
    serde_json::from_str(&text).with_context(|| path.display().to_string())
}

/// The lines of `DIR/steps.jsonl` without timing fields; a last line cut
/// short by a kill is left out.
fn step_lines(directory: &Path) -> Result<Vec<serde_json::Value>> {
    let path = directory.join("steps.jsonl");
    let text = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
    let complete = text.rfind('\n').map_or("", |end| &text[..end]);
    complete
        .lines()
        .map(|line| {
            Ok(untimed(
                serde_json::from_str(line)
                    .with_context(|| format!("{}: {line}", path.display()))?,
            ))
        })
        .collect()
}

/// Temporary files of atomic writes in `directory` (a write under way).
fn temporaries(directory: &Path) -> usize {
    std::fs::read_dir(directory).map_or(0, |entries| {
        entries
            .filter_map(|e| e.ok())
            .filter(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                name.starts_with('.') && name.ends_with(".tmp")
            })
            .count()
    })
}

/// What one kill left.
struct Kill {
    /// Seconds after the chain's start.
    at: f64,
    /// The checkpoint's steps after the kill (0: none yet).
    steps_done: u64,
    /// Log lines beyond the checkpoint's (steps a resume recomputes).
    lines_beyond: usize,
    /// Temporary files of an atomic write were left: the kill came during a write.
    during_write: bool,
}

/// Check the directory a kill left against the reference: the committed
/// state reads and is the reference's prefix.
fn check_after_kill(out: &Path, reference: &[serde_json::Value], at: f64) -> Result<Kill> {
    let during_write = temporaries(out) > 0;
    if !out.join("checkpoint.json").exists() {
        return Ok(Kill {
            at,
            steps_done: 0,
            lines_beyond: 0,
            during_write,
        });
    }
    let checkpoint = read_json(&out.join("checkpoint.json"))?;
    let steps_done = checkpoint["steps_done"]
        .as_u64()
        .context("checkpoint without steps_done")?;
    atoms::io::read_file(&out.join("minima.extxyz"))
        .with_context(|| format!("minima.extxyz after the kill at {at:.3} s"))?;
    // The checkpoint's minima, from the lines of minima.jsonl it covers.
    search::output::read_checkpoint(out)
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("the checkpoint after the kill at {at:.3} s"))?;
    let lines = step_lines(out)?;
    let covered = steps_done as usize + 1;
    ensure!(
        lines.len() >= covered,
        "kill at {at:.3} s: {} log lines for {steps_done} checkpointed steps",
        lines.len()
    );
    for (k, (line, expected)) in lines.iter().zip(reference).take(covered).enumerate() {
        ensure!(
            line == expected,
            "kill at {at:.3} s: step {k} differs from the reference's"
        );
    }
    Ok(Kill {
        at,
        steps_done,
        lines_beyond: lines.len() - covered,
        during_write,
    })
}

/// Run `cargo xtask crash`.
pub fn run(args: &[String]) -> Result<()> {
    let options = parse(args)?;
    let case = options.case;
    let steps = options.steps.unwrap_or(case.steps);
    let program = curvhop_program()?;
    let work = project_root().join("target").join("crash").join(case.name);
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work)?;
    let config = write_config(case, &work)?;
    let reference = work.join("reference");
    let chain = work.join("killed");

    let started = Instant::now();
    finish(
        start(&program, &config, &reference, steps, false)?,
        "the reference run",
    )?;
    let wall = started.elapsed().as_secs_f64();
    let reference_lines = step_lines(&reference)?;
    let minima = atoms::io::read_file(&reference.join("minima.extxyz"))?.len();
    let store_bytes = std::fs::metadata(reference.join("checkpoint.json"))?.len()
        + std::fs::metadata(reference.join("minima.extxyz"))?.len();
    println!(
        "case {}: {steps} steps, reference {wall:.2} s, {minima} minima, commits every {CHECKPOINT_STEPS} steps of up to {:.1} MB",
        case.name,
        store_bytes as f64 / 1e6
    );

    let mut rng = Xoshiro256PlusPlus::seed_from_u64(options.seed);
    let mut instants: Vec<f64> = (0..options.kills)
        .map(|_| rng.random::<f64>() * wall)
        .collect();
    instants.sort_by(f64::total_cmp);
    let chain_start = Instant::now();
    let mut kills = Vec::new();
    let mut finished_early = 0;
    for &at in &instants {
        let resume = chain.join("checkpoint.json").exists();
        let mut child = start(&program, &config, &chain, steps, resume)?;
        let wait = at - chain_start.elapsed().as_secs_f64();
        if wait > 0.0 {
            std::thread::sleep(Duration::from_secs_f64(wait));
        }
        if child.try_wait()?.is_some() {
            // The chain got to the end before this instant: no kill.
            finish(child, "a run of the chain")?;
            finished_early += 1;
            continue;
        }
        child.kill()?; // SIGKILL
        child.wait()?;
        let kill = check_after_kill(&chain, &reference_lines, at)?;
        println!(
            "kill {:2} at {:6.3} s: {:5} steps committed, {:3} logged beyond{}",
            kills.len() + 1,
            kill.at,
            kill.steps_done,
            kill.lines_beyond,
            if kill.during_write {
                ", during a write"
            } else {
                ""
            }
        );
        kills.push(kill);
    }
    let resume = chain.join("checkpoint.json").exists();
    finish(
        start(&program, &config, &chain, steps, resume)?,
        "the last resume",
    )?;

    // The comparison.
    let mut differ = Vec::new();
    for file in ["minima.extxyz", "minima.jsonl"] {
        if std::fs::read(reference.join(file))? != std::fs::read(chain.join(file))? {
            differ.push(format!("{file} (bytes)"));
        }
    }
    for file in ["summary.json", "checkpoint.json"] {
        if untimed(read_json(&reference.join(file))?) != untimed(read_json(&chain.join(file))?) {
            differ.push(format!("{file} (timing fields aside)"));
        }
    }
    if step_lines(&chain)? != reference_lines {
        differ.push("steps.jsonl (timing fields aside)".into());
    }
    let during_write = kills.iter().filter(|k| k.during_write).count();
    // Log lines beyond the checkpoint exist only between a commit's append
    // of the log and its rename of the checkpoint.
    let in_commit = kills.iter().filter(|k| k.lines_beyond > 0).count();
    let before_first = kills.iter().filter(|k| k.steps_done == 0).count();
    println!(
        "{} kills ({in_commit} inside a commit, {during_write} during a file's write, {before_first} before the first checkpoint), {} resumes, {finished_early} instants after the chain's end; chain {:.2} s",
        kills.len(),
        kills.len(),
        chain_start.elapsed().as_secs_f64()
    );
    if !differ.is_empty() {
        bail!(
            "the killed and resumed run differs from the reference in {}",
            differ.join(", ")
        );
    }
    println!(
        "identical: minima.extxyz and minima.jsonl byte for byte; summary.json, checkpoint.json and steps.jsonl but for {}",
        TIMING_FIELDS.join(", ")
    );
    Ok(())
}
