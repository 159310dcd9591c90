//! `cargo xtask fuzz [--seconds S] [--runs N] [TARGET…]`: every libFuzzer
//! target of `fuzz/` (or the ones named), one after another, for S seconds
//! each (and at most N executions), from seed corpora made of the project's
//! own files; prints the executions and findings of each target and fails
//! when any target found something.
//!
//! Needs the nightly toolchain and cargo-fuzz (`.ci/run` installs both when
//! missing). Each target runs under libFuzzer's limits: 2048 MB resident
//! memory, no single allocation of 512 MB or more, 10 s per input. New
//! interesting inputs go to `fuzz/corpus/TARGET`, findings to
//! `fuzz/artifacts/TARGET` (both ignored by git): each finding is to become a
//! regression test in the crate that owns the parser.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, bail};

use crate::bench::project_root;

/// libFuzzer's limits for every target (see the module documentation).
const LIMITS: [&str; 3] = ["-rss_limit_mb=2048", "-malloc_limit_mb=512", "-timeout=10"];

/// What one target's run came to.
struct Outcome {
    target: String,
    seconds: f64,
    executions: u64,
    findings: Vec<PathBuf>,
}

/// Run `cargo xtask fuzz`.
pub fn run(args: &[String]) -> Result<()> {
    let mut seconds: u64 = 60;
    let mut runs: Option<u64> = None;
    let mut chosen = Vec::new();
    let mut args = args.iter();
    while let Some(arg) = args.next() {
        let mut number = |flag: &str| -> Result<u64> {
            let value = args
                .next()
                .with_context(|| format!("{flag} needs a number"))?;
            value
                .parse()
                .with_context(|| format!("{flag} {value}: not a whole number"))
        };
        match arg.as_str() {
            "--seconds" => seconds = number("--seconds")?,
            "--runs" => runs = Some(number("--runs")?),
            "--help" | "-h" => {
                println!(
                    "usage: cargo xtask fuzz [--seconds S] [--runs N] [TARGET...]\n\
                     Runs each fuzz target of fuzz/ for S seconds (default 60) and at most N\n\
                     executions; prints executions and findings per target."
                );
                return Ok(());
            }
            flag if flag.starts_with('-') => bail!("unknown option `{flag}`"),
            target => chosen.push(target.to_string()),
        }
    }
    let fuzz_dir = project_root().join("fuzz");
    let all = list_targets(&fuzz_dir)?;
    let targets = if chosen.is_empty() {
        all
    } else {
        for target in &chosen {
            if !all.contains(target) {
                bail!(
                    "unknown fuzz target `{target}`; targets: {}",
                    all.join(", ")
                );
            }
        }
        chosen
    };

    let started = Instant::now();
    let status = cargo_fuzz(&fuzz_dir)
        .arg("build")
        .status()
        .context("running cargo +nightly fuzz build")?;
    if !status.success() {
        bail!("cargo +nightly fuzz build failed");
    }
    println!(
        "built the fuzz targets in {:.0} s",
        started.elapsed().as_secs_f64()
    );

    let mut outcomes = Vec::new();
    for target in &targets {
        let seeds = seed_corpus(target)?;
        outcomes.push(fuzz_one(&fuzz_dir, target, &seeds, seconds, runs)?);
    }

    println!("\n| target | seconds | executions | executions/s | findings |");
    println!("| --- | ---: | ---: | ---: | ---: |");
    for o in &outcomes {
        println!(
            "| {} | {:.0} | {} | {:.0} | {} |",
            o.target,
            o.seconds,
            o.executions,
            o.executions as f64 / o.seconds.max(1e-9),
            o.findings.len()
        );
    }
    let findings: Vec<&PathBuf> = outcomes.iter().flat_map(|o| &o.findings).collect();
    if findings.is_empty() {
        println!("\nno findings");
        Ok(())
    } else {
        for path in &findings {
            println!("finding: {}", path.display());
        }
        bail!(
            "{} finding(s); reproduce one with `cargo +nightly fuzz run TARGET FILE` in fuzz/",
            findings.len()
        )
    }
}

/// `cargo +nightly fuzz …` in `fuzz_dir`, without the variables of the
/// stable cargo that runs this task (they would pin its toolchain).
fn cargo_fuzz(fuzz_dir: &Path) -> Command {
    let mut command = Command::new("cargo");
    command
        .args(["+nightly", "fuzz"])
        .current_dir(fuzz_dir)
        .env_remove("CARGO")
        .env_remove("RUSTUP_TOOLCHAIN")
        .env_remove("RUSTC")
        .env_remove("CARGO_TARGET_DIR");
    command
}

/// The targets `cargo fuzz list` names.
fn list_targets(fuzz_dir: &Path) -> Result<Vec<String>> {
    let output = cargo_fuzz(fuzz_dir)
        .arg("list")
        .output()
        .context("running cargo +nightly fuzz list (is cargo-fuzz installed?)")?;
    if !output.status.success() {
        bail!(
            "cargo +nightly fuzz list failed: {}",
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    Ok(String::from_utf8_lossy(&output.stdout)
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(String::from)
        .collect())
}

/// A directory of seed inputs for `target`, from the project's files:
/// structures of `tests/data` and `examples` (xyz), the example configs
/// (config), the written seeds of `fuzz/seeds/TARGET` (SPEC, SEL, WHAT) and
/// a real search directory made by `curvhop search` (search_dir).
fn seed_corpus(target: &str) -> Result<PathBuf> {
    let root = project_root();
    let dir = root.join("target").join("fuzz-seeds").join(target);
    if dir.exists() {
        std::fs::remove_dir_all(&dir).with_context(|| format!("clearing {}", dir.display()))?;
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("making {}", dir.display()))?;
    let copy_matching = |from: &Path, endings: &[&str]| -> Result<()> {
        for entry in
            std::fs::read_dir(from).with_context(|| format!("reading {}", from.display()))?
        {
            let path = entry?.path();
            let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
            if let Some(name) = name.filter(|n| endings.iter().any(|e| n.ends_with(e))) {
                std::fs::copy(&path, dir.join(&name))
                    .with_context(|| format!("copying {}", path.display()))?;
            }
        }
        Ok(())
    };
    let resume = root.join("fuzz").join("resume");
    match target {
        "xyz" => {
            copy_matching(&root.join("tests").join("data"), &[".xyz", ".extxyz"])?;
            copy_matching(&root.join("examples"), &[".xyz", ".extxyz"])?;
            copy_matching(&resume, &[".xyz"])?;
        }
        "config" => {
            copy_matching(&root.join("examples"), &[".toml"])?;
            copy_matching(&resume, &[".toml"])?;
        }
        "search_dir" => search_dir_seeds(&resume, &dir)?,
        other => copy_matching(&root.join("fuzz").join("seeds").join(other), &[""])?,
    }
    Ok(dir)
}

/// Seeds for the search_dir target: a two-step search of the target's own
/// LJ3 config (`fuzz/resume`), its four files joined by NUL bytes behind a
/// mode byte, once for analyze (0) and once for resume (1).
fn search_dir_seeds(resume: &Path, seeds: &Path) -> Result<()> {
    let work = project_root()
        .join("target")
        .join("fuzz-seeds")
        .join("lj3-run");
    if work.exists() {
        std::fs::remove_dir_all(&work)?;
    }
    std::fs::create_dir_all(&work)?;
    for file in ["lj3.toml", "lj3.xyz"] {
        std::fs::copy(resume.join(file), work.join(file))
            .with_context(|| format!("copying {file}"))?;
    }
    let out = work.join("run");
    let code = cli::run([
        "curvhop".as_ref(),
        "search".as_ref(),
        work.join("lj3.toml").as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--steps".as_ref(),
        "2".as_ref(),
        "--quiet".as_ref(),
    ]);
    if code != std::process::ExitCode::SUCCESS {
        bail!("the seed search of {} failed", work.display());
    }
    let mut joined = Vec::new();
    for (i, file) in [
        "checkpoint.json",
        "steps.jsonl",
        "summary.json",
        "minima.jsonl",
    ]
    .iter()
    .enumerate()
    {
        if i > 0 {
            joined.push(0);
        }
        let path = out.join(file);
        joined.extend(std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?);
    }
    for mode in [0u8, 1] {
        let mut seed = vec![mode];
        seed.extend(&joined);
        std::fs::write(seeds.join(format!("lj3-mode{mode}")), seed)?;
    }
    Ok(())
}

/// Fuzz `target` for `seconds` (and at most `runs` executions) from `seeds`.
fn fuzz_one(
    fuzz_dir: &Path,
    target: &str,
    seeds: &Path,
    seconds: u64,
    runs: Option<u64>,
) -> Result<Outcome> {
    let corpus = fuzz_dir.join("corpus").join(target);
    let artifacts = fuzz_dir.join("artifacts").join(target);
    std::fs::create_dir_all(&corpus)?;
    std::fs::create_dir_all(&artifacts)?;
    let before = files_in(&artifacts)?;
    let log = project_root()
        .join("target")
        .join("fuzz-logs")
        .join(format!("{target}.log"));
    if let Some(parent) = log.parent() {
        std::fs::create_dir_all(parent)?;
    }
    let mut command = cargo_fuzz(fuzz_dir);
    // The search_dir target writes and fsyncs a search directory per input:
    // in memory (tmpfs) that costs microseconds instead of a disk's milliseconds.
    if Path::new("/dev/shm").is_dir() {
        command.env("TMPDIR", "/dev/shm");
    }
    command
        .args(["run", target])
        .arg(&corpus)
        .arg(seeds)
        .arg("--")
        .args(LIMITS)
        .arg(format!("-max_total_time={seconds}"))
        .arg("-print_final_stats=1");
    if let Some(runs) = runs {
        command.arg(format!("-runs={runs}"));
    }
    println!("fuzzing {target} (log: {})", log.display());
    let started = Instant::now();
    let output = command
        .output()
        .with_context(|| format!("running cargo +nightly fuzz run {target}"))?;
    let elapsed = started.elapsed().as_secs_f64();
    let mut text = output.stdout.clone();
    text.extend(&output.stderr);
    std::fs::write(&log, &text).with_context(|| format!("writing {}", log.display()))?;
    let text = String::from_utf8_lossy(&text);
    let executions = text
        .lines()
        .rev()
        .find_map(|l| l.strip_prefix("stat::number_of_executed_units:"))
        .and_then(|n| n.trim().parse().ok())
        .with_context(|| {
            format!(
                "{target}: libFuzzer printed no execution count (see {})",
                log.display()
            )
        })?;
    let findings: Vec<PathBuf> = files_in(&artifacts)?.difference(&before).cloned().collect();
    if !output.status.success() && findings.is_empty() {
        bail!(
            "{target}: the fuzzer failed without a finding (see {})",
            log.display()
        );
    }
    println!(
        "{target}: {executions} executions in {elapsed:.0} s, {} finding(s)",
        findings.len()
    );
    Ok(Outcome {
        target: target.to_string(),
        seconds: elapsed,
        executions,
        findings,
    })
}

/// The files in `dir`.
fn files_in(dir: &Path) -> Result<BTreeSet<PathBuf>> {
    let mut files = BTreeSet::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let path = entry?.path();
        if path.is_file() {
            files.insert(path);
        }
    }
    Ok(files)
}
