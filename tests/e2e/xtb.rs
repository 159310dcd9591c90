//! `curvhop energy` and `relax` with `--potential xtb:…` against the xtb
//! program, on molecules that none of the library's tests use
//! (`tests/data/unseen`, made from SMILES by RDKit's ETKDG, not optimized),
//! and the CLI's xtb errors.
//!
//! Skips with a message where libxtb or the program is missing, unless
//! `CURVHOP_REQUIRE_XTB=1` (set by `.ci/run`).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::common::data;

/// Hartree in eV and Bohr in Å, as `ase.units` (and `curvhop_potentials::xtb`).
const HARTREE: f64 = 27.211386024367243;
const BOHR: f64 = 0.5291772105638411;

const UNSEEN: &[&str] = &["ethanol", "acetone", "glycine", "pyridine", "caffeine"];

/// A fresh scratch directory: GFN-FF's setup writes `gfnff_topo` into the
/// working directory of whoever runs it.
fn scratch() -> PathBuf {
    static COUNT: AtomicUsize = AtomicUsize::new(0);
    let directory = std::env::temp_dir().join(format!(
        "curvhop-e2e-xtb-{}-{}",
        std::process::id(),
        COUNT.fetch_add(1, Ordering::Relaxed)
    ));
    if let Err(error) = std::fs::create_dir_all(&directory) {
        panic!("cannot create {}: {error}", directory.display());
    }
    directory
}

/// `curvhop ARGS` run in `directory`, with extra environment variables.
fn curvhop_in(directory: &Path, args: &[&str], environment: &[(&str, &str)]) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_curvhop-under-test"));
    command.args(args).current_dir(directory);
    for (name, value) in environment {
        command.env(name, value);
    }
    match command.output() {
        Ok(output) => output,
        Err(error) => panic!("could not start curvhop: {error}"),
    }
}

fn json_of(output: &Output, what: &str) -> serde_json::Value {
    assert!(
        output.status.success(),
        "{what} failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    match serde_json::from_slice(&output.stdout) {
        Ok(value) => value,
        Err(error) => panic!(
            "{what}: {error}: {}",
            String::from_utf8_lossy(&output.stdout)
        ),
    }
}

/// Whether libxtb and the xtb program are there; prints why not, or panics
/// when `CURVHOP_REQUIRE_XTB=1`.
fn xtb_available() -> bool {
    let directory = scratch();
    let library = curvhop_in(
        &directory,
        &[
            "energy",
            data("methane.extxyz").to_str().unwrap_or_default(),
            "--potential",
            "xtb:gfnff",
        ],
        &[],
    );
    let program = Command::new("xtb").arg("--version").output();
    let reason = if !library.status.success() {
        Some(String::from_utf8_lossy(&library.stderr).trim().to_string())
    } else {
        match program {
            Ok(output) if output.status.success() => None,
            Ok(output) => Some(format!("`xtb --version` failed: {}", output.status)),
            Err(error) => Some(format!("the xtb program could not be run: {error}")),
        }
    };
    let _ = std::fs::remove_dir_all(&directory);
    match reason {
        None => true,
        Some(reason) => {
            if std::env::var("CURVHOP_REQUIRE_XTB").is_ok_and(|v| v == "1") {
                panic!("CURVHOP_REQUIRE_XTB=1 but xtb is not usable: {reason}");
            }
            // Straight to stderr, past the test harness's capture, once per
            // process: the skip must be seen.
            static TOLD: std::sync::Once = std::sync::Once::new();
            TOLD.call_once(|| {
                use std::io::Write as _;
                let _ = writeln!(
                    std::io::stderr(),
                    "SKIPPED xtb tests (xtb not usable: {reason}); `apt-get install xtb libxtb-dev`, \
                     or set CURVHOP_REQUIRE_XTB=1 to fail instead"
                );
            });
            false
        }
    }
}

/// The program's energy (Hartree) and gradient (Hartree/Bohr) for `file`,
/// written as plain XYZ with every digit the extended XYZ file has.
fn program(file: &Path, flags: &[&str]) -> (f64, Vec<[f64; 3]>) {
    let structure = match curvhop_atoms::io::read_first(file) {
        Ok(structure) => structure,
        Err(error) => panic!("{error}"),
    };
    let directory = scratch();
    let mut text = format!("{}\n\n", structure.len());
    for (p, symbol) in structure.positions.iter().zip(structure.symbols()) {
        text += &format!("{symbol} {:.12} {:.12} {:.12}\n", p[0], p[1], p[2]);
    }
    let input = directory.join("input.xyz");
    if let Err(error) = std::fs::write(&input, text) {
        panic!("{error}");
    }
    let output = Command::new("xtb")
        .arg("input.xyz")
        .args(flags)
        .arg("--grad")
        .current_dir(&directory)
        .env("OMP_NUM_THREADS", "1")
        .output();
    match output {
        Ok(output) if output.status.success() => {}
        Ok(output) => panic!(
            "xtb {flags:?} failed: {}",
            String::from_utf8_lossy(&output.stderr)
        ),
        Err(error) => panic!("xtb: {error}"),
    }
    let read = |name: &str| std::fs::read_to_string(directory.join(name)).unwrap_or_default();
    let energy: f64 = read("energy")
        .lines()
        .nth(1)
        .and_then(|line| line.split_whitespace().nth(1))
        .and_then(|field| field.parse().ok())
        .unwrap_or(f64::NAN);
    let n = structure.len();
    let gradient_text = read("gradient");
    let gradient: Vec<[f64; 3]> = gradient_text
        .lines()
        .skip(2 + n)
        .take(n)
        .map(|line| {
            let v: Vec<f64> = line
                .split_whitespace()
                .map(|f| f.replace('D', "E").parse().unwrap_or(f64::NAN))
                .collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    assert_eq!(gradient.len(), n, "gradient file: {gradient_text}");
    let _ = std::fs::remove_dir_all(&directory);
    (energy, gradient)
}

#[test]
fn energy_with_xtb_equals_the_program_on_unseen_molecules() {
    if !xtb_available() {
        return;
    }
    for name in UNSEEN {
        let file = data(&format!("unseen/{name}.extxyz"));
        for (spec, flags) in [
            ("xtb:gfnff", &["--gfnff"][..]),
            ("xtb:gfn2", &["--gfn", "2"][..]),
        ] {
            let directory = scratch();
            let ours = json_of(
                &curvhop_in(
                    &directory,
                    &[
                        "energy",
                        file.to_str().unwrap_or_default(),
                        "--potential",
                        spec,
                        "--json",
                    ],
                    &[],
                ),
                &format!("curvhop energy {name} {spec}"),
            );
            let _ = std::fs::remove_dir_all(&directory);
            let (energy, gradient) = program(&file, flags);
            let ours_energy = ours["energy"].as_f64().unwrap_or(f64::NAN) / HARTREE;
            let forces = ours["forces"].as_array().cloned().unwrap_or_default();
            assert_eq!(forces.len(), gradient.len(), "{name} {spec}");
            let mut largest = 0.0f64;
            for (force, g) in forces.iter().zip(&gradient) {
                for k in 0..3 {
                    let ours_gradient = -force[k].as_f64().unwrap_or(f64::NAN) * BOHR / HARTREE;
                    largest = largest.max((ours_gradient - g[k]).abs());
                }
            }
            let difference = (ours_energy - energy).abs();
            eprintln!(
                "{name} {spec}: E = {energy:.10} Eh, |ΔE| = {difference:.1e} Eh, \
                 max |ΔF| = {largest:.1e} Eh/Bohr"
            );
            assert!(
                difference < 1e-6,
                "{name} {spec}: {ours_energy} vs {energy} Eh"
            );
            assert!(
                largest < 1e-6,
                "{name} {spec}: forces differ by {largest:e} Eh/Bohr"
            );
            assert_eq!(ours["potential"], spec);
        }
    }
}

#[test]
fn relax_with_gfnff_reaches_a_minimum() {
    if !xtb_available() {
        return;
    }
    let directory = scratch();
    let file = data("unseen/glycine.extxyz");
    let out = directory.join("relaxed.extxyz");
    let start = json_of(
        &curvhop_in(
            &directory,
            &[
                "energy",
                file.to_str().unwrap_or_default(),
                "--potential",
                "xtb:gfnff",
                "--json",
            ],
            &[],
        ),
        "curvhop energy",
    );
    let relaxed = json_of(
        &curvhop_in(
            &directory,
            &[
                "relax",
                file.to_str().unwrap_or_default(),
                "--potential",
                "xtb:gfnff",
                "--fmax",
                "0.01",
                "--out",
                out.to_str().unwrap_or_default(),
                "--json",
            ],
            &[],
        ),
        "curvhop relax",
    );
    assert_eq!(relaxed["converged"], true, "{relaxed}");
    assert!(
        relaxed["fmax"].as_f64().unwrap_or(f64::NAN) < 0.01,
        "{relaxed}"
    );
    let (before, after) = (
        start["energy"].as_f64().unwrap_or(f64::NAN),
        relaxed["energy"].as_f64().unwrap_or(f64::NAN),
    );
    assert!(after < before, "relaxed {after} eV, start {before} eV");
    assert!(out.exists(), "no relaxed structure written");
    let _ = std::fs::remove_dir_all(&directory);
}

#[test]
fn a_missing_library_names_the_packages_to_install() {
    let directory = scratch();
    let output = curvhop_in(
        &directory,
        &[
            "energy",
            data("methane.extxyz").to_str().unwrap_or_default(),
            "--potential",
            "xtb:gfnff",
        ],
        &[("CURVHOP_LIBXTB", "/nonexistent/libxtb.so.6")],
    );
    let _ = std::fs::remove_dir_all(&directory);
    assert_eq!(
        output.status.code(),
        Some(3),
        "a missing engine library is an engine failure (exit code 3)"
    );
    assert!(output.stdout.is_empty());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.starts_with("curvhop: error:"), "{stderr}");
    assert!(stderr.contains("/nonexistent/libxtb.so.6"), "{stderr}");
    assert!(
        stderr.contains("apt-get install xtb libxtb-dev"),
        "{stderr}"
    );
}

#[test]
fn an_unknown_method_lists_the_methods() {
    let directory = scratch();
    let output = curvhop_in(
        &directory,
        &[
            "energy",
            data("methane.extxyz").to_str().unwrap_or_default(),
            "--potential",
            "xtb:gfn3",
        ],
        &[],
    );
    let _ = std::fs::remove_dir_all(&directory);
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("gfn3"), "{stderr}");
    assert!(stderr.contains("gfnff, gfn2, gfn1, gfn0"), "{stderr}");
}

#[test]
fn a_slab_gets_the_vacuum_padded_cell_advice() {
    if !xtb_available() {
        return;
    }
    let directory = scratch();
    let output = curvhop_in(
        &directory,
        &[
            "energy",
            data("ch4_ag111_2x2x4.extxyz").to_str().unwrap_or_default(),
            "--potential",
            "xtb:gfn1",
        ],
        &[],
    );
    let _ = std::fs::remove_dir_all(&directory);
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("2-D periodicity"), "{stderr}");
    assert!(stderr.contains("vacuum"), "{stderr}");
}

/// A GFN-FF search config of glycine with Cartesian moves in `directory`;
/// at 1 K a walker leaves its minimum only for a lower one.
fn glycine_search(directory: &Path, steps: u64, extra_search: &str) -> PathBuf {
    let structure = data("unseen/glycine.extxyz");
    if let Err(error) = std::fs::copy(&structure, directory.join("glycine.extxyz")) {
        panic!("{}: {error}", structure.display());
    }
    let config = directory.join("run.toml");
    let text = format!(
        "structure = \"glycine.extxyz\"\nseed = 1\n[potential]\nkind = \"xtb\"\n\
         method = \"gfnff\"\n[search]\nsteps = {steps}\ntemperature = 0.001\ncheckpoint_seconds = 0.05\n\
         {extra_search}\n[moves]\ncoords = \"cartesian\"\nstep_width = 0.2\n"
    );
    if let Err(error) = std::fs::write(&config, text) {
        panic!("{}: {error}", config.display());
    }
    config
}

/// Run the search of `config` undisturbed into `DIRECTORY/OUT`; its step lines.
fn undisturbed_steps(directory: &Path, config: &str, out: &str) -> Vec<serde_json::Value> {
    let undisturbed = curvhop_in(directory, &["search", config, "--out", out, "--quiet"], &[]);
    assert!(
        undisturbed.status.success(),
        "{}",
        String::from_utf8_lossy(&undisturbed.stderr)
    );
    step_lines(&directory.join(out))
}

/// Run the search of `config` into `DIRECTORY/b` with the worker test hook
/// `hook` (variable, value) whose marker file is `marker`; its step lines.
fn disturbed_steps(
    directory: &Path,
    config: &str,
    hook: (&str, &str),
    marker: &Path,
) -> Vec<serde_json::Value> {
    let disturbed = curvhop_in(
        directory,
        &["search", config, "--out", "b", "--quiet"],
        &[hook],
    );
    assert!(
        disturbed.status.success(),
        "the search finishes: {}",
        String::from_utf8_lossy(&disturbed.stderr)
    );
    assert!(marker.exists(), "the hook fired");
    step_lines(&directory.join("b"))
}

/// The lines of `DIR/steps.jsonl` without their timing field.
fn step_lines(directory: &Path) -> Vec<serde_json::Value> {
    let path = directory.join("steps.jsonl");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|error| panic!("{}: {error}", path.display()));
    text.lines()
        .map(|line| {
            let mut value: serde_json::Value =
                serde_json::from_str(line).unwrap_or_else(|error| panic!("{error}: {line}"));
            if let serde_json::Value::Object(map) = &mut value {
                map.remove("seconds");
                map.remove("move_seconds");
            }
            value
        })
        .collect()
}

/// The summaries of the runs in `DIRECTORY/a` and `DIRECTORY/b`, checked
/// to differ by one failed step (b's).
fn one_failed_step_more(directory: &Path) -> (serde_json::Value, serde_json::Value) {
    let (a, b) = (
        summary_of(&directory.join("a")),
        summary_of(&directory.join("b")),
    );
    assert_eq!(
        b["failed_steps"].as_u64(),
        a["failed_steps"].as_u64().map(|f| f + 1)
    );
    (a, b)
}

fn summary_of(directory: &Path) -> serde_json::Value {
    let path = directory.join("summary.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|error| panic!("{}: {error}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|error| panic!("{error}: {text}"))
}

/// Issue 16: the xtb worker is killed by a real SIGSEGV in the middle of a
/// relaxation; that step fails with the signal named, the search finishes,
/// and every other step is exactly the undisturbed run's (the lost minimum
/// aside: later minima are numbered one lower).
#[test]
fn a_worker_killed_by_sigsegv_fails_one_step_and_the_search_goes_on() {
    if !xtb_available() {
        return;
    }
    let directory = scratch();
    let config = glycine_search(&directory, 12, "");
    let config = config.to_str().unwrap_or_default();
    let reference = undisturbed_steps(&directory, config, "a");
    // The victim: a rejected step (the walker stays where it was) that
    // relaxed with at least 4 evaluations; the crash comes at its middle.
    let evaluations = |line: &serde_json::Value| line["energy_evaluations"].as_u64().unwrap_or(0);
    let victim = (1..reference.len())
        .find(|&k| {
            let line = &reference[k];
            line["accepted"] == false && line["error"].is_null() && evaluations(line) >= 4
        })
        .unwrap_or_else(|| panic!("no rejected step to crash in: {reference:?}"));
    let before: u64 = reference[..victim].iter().map(evaluations).sum();
    let at = before + evaluations(&reference[victim]) / 2;
    let marker = directory.join("crashed");
    let hook = format!("{at}:{}", marker.display());
    let lines = disturbed_steps(
        &directory,
        config,
        ("CURVHOP_WORKER_SEGV_AT", &hook),
        &marker,
    );
    assert_eq!(lines.len(), reference.len());
    let error = lines[victim]["error"].as_str().unwrap_or_default();
    assert!(
        error.contains("xtb:gfnff") && error.contains("SIGSEGV") && error.contains("died"),
        "step {victim}: {error}"
    );
    assert_eq!(lines[victim]["minimum"], serde_json::Value::Null);
    // Minimum ids and "new" flags may shift after the victim (its minimum
    // was not stored); everything else, trial energies included, is equal.
    let without_ids = |line: &serde_json::Value| {
        let mut line = line.clone();
        if let serde_json::Value::Object(map) = &mut line {
            map.remove("minimum");
            map.remove("new_minimum");
        }
        line
    };
    for (k, (line, expected)) in lines.iter().zip(&reference).enumerate() {
        if k < victim {
            assert_eq!(line, expected, "step {k} is the undisturbed run's");
        } else if k > victim {
            assert_eq!(
                without_ids(line),
                without_ids(expected),
                "step {k} is the undisturbed run's"
            );
        }
    }
    let (a, b) = one_failed_step_more(&directory);
    for key in ["steps", "accepted", "lowest_energy", "lowest_minimum"] {
        assert_eq!(a[key], b[key], "{key}");
    }
    let _ = std::fs::remove_dir_all(&directory);
}

/// Workers that die in `max_worker_deaths` consecutive steps stop the
/// search with an error after its checkpoint is written; it resumes.
#[test]
fn consecutive_worker_deaths_stop_a_resumable_search() {
    if !xtb_available() {
        return;
    }
    let directory = scratch();
    let config = glycine_search(&directory, 2, "max_worker_deaths = 3");
    let config = config.to_str().unwrap_or_default();
    let first = curvhop_in(
        &directory,
        &["search", config, "--out", "run", "--quiet"],
        &[],
    );
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    // Every worker now crashes at its first evaluation.
    let stopped = curvhop_in(
        &directory,
        &[
            "search", config, "--out", "run", "--resume", "--steps", "8", "--quiet",
        ],
        &[("CURVHOP_WORKER_SEGV_AT", "1")],
    );
    let stderr = String::from_utf8_lossy(&stopped.stderr);
    assert_eq!(stopped.status.code(), Some(3), "engine failure: {stderr}");
    assert!(
        stderr.contains("3 consecutive steps") && stderr.contains("SIGSEGV"),
        "{stderr}"
    );
    let lines = step_lines(&directory.join("run"));
    assert_eq!(lines.len(), 1 + 2 + 3, "start, 2 steps, 3 failed ones");
    let summary = summary_of(&directory.join("run"));
    assert_eq!(summary["steps"].as_u64(), Some(5));
    let resumed = curvhop_in(
        &directory,
        &[
            "search", config, "--out", "run", "--resume", "--steps", "8", "--quiet",
        ],
        &[],
    );
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    assert_eq!(
        summary_of(&directory.join("run"))["steps"].as_u64(),
        Some(8)
    );
    let _ = std::fs::remove_dir_all(&directory);
}

/// Issue 16: on this input libxtb 6.5.1's GFN-FF uses uninitialised atom
/// indices (`abhgfnff_eg3`, a carbonyl oxygen whose carbon has no other
/// neighbour) and corrupts its heap. Computed in a worker, that is an
/// error naming the worker's death, never a crash of curvhop itself.
#[test]
fn a_libxtb_crash_is_an_error_not_a_crash_of_curvhop() {
    use std::os::unix::process::ExitStatusExt;
    if !xtb_available() {
        return;
    }
    let directory = scratch();
    let file = data("co_water_hbond.extxyz");
    let output = curvhop_in(
        &directory,
        &[
            "energy",
            file.to_str().unwrap_or_default(),
            "--potential",
            "xtb:gfnff",
        ],
        &[],
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.signal(), None, "curvhop died: {stderr}");
    // Uninitialised memory decides whether libxtb dies; when it does, the
    // error says how.
    if !output.status.success() {
        assert_eq!(output.status.code(), Some(3), "engine failure: {stderr}");
        assert!(
            stderr.contains("xtb:gfnff")
                && stderr.contains("worker process")
                && stderr.contains("signal"),
            "{stderr}"
        );
    }
    let _ = std::fs::remove_dir_all(&directory);
}

/// Two walkers each compute on a worker of their own, in parallel: the
/// search gives the same steps as with libxtb in-process.
#[test]
fn two_walkers_with_workers_give_the_in_process_steps() {
    if !xtb_available() {
        return;
    }
    let directory = scratch();
    let isolated = glycine_search(&directory, 6, "walkers = 2");
    let text = std::fs::read_to_string(&isolated).unwrap_or_default();
    let in_process = directory.join("in_process.toml");
    let changed = text.replace("method = \"gfnff\"", "method = \"gfnff\"\nisolate = false");
    assert_ne!(changed, text);
    if let Err(error) = std::fs::write(&in_process, changed) {
        panic!("{}: {error}", in_process.display());
    }
    for (config, out) in [
        (isolated.as_path(), "isolated"),
        (in_process.as_path(), "in_process"),
    ] {
        let output = curvhop_in(
            &directory,
            &[
                "search",
                config.to_str().unwrap_or_default(),
                "--out",
                out,
                "--quiet",
            ],
            &[],
        );
        assert!(
            output.status.success(),
            "{out}: {}",
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let isolated = step_lines(&directory.join("isolated"));
    assert_eq!(isolated.len(), 7);
    assert_eq!(isolated, step_lines(&directory.join("in_process")));
    let _ = std::fs::remove_dir_all(&directory);
}

/// Issue 14: a worker that hangs (the test hook `CURVHOP_WORKER_HANG_AT`)
/// is killed at `[potential] timeout`; that step alone fails, with the
/// timeout named, and the search finishes as the undisturbed one, one
/// failed step more.
#[test]
fn a_hanging_worker_costs_one_step_at_the_timeout() {
    if !xtb_available() {
        return;
    }
    let directory = scratch();
    let config = glycine_search(&directory, 8, "");
    let text = std::fs::read_to_string(&config).unwrap_or_default();
    let text = text.replace(
        "method = \"gfnff\"\n",
        "method = \"gfnff\"\ntimeout = 2.0\n",
    );
    if let Err(error) = std::fs::write(&config, text) {
        panic!("{}: {error}", config.display());
    }
    let config = config.to_str().unwrap_or_default();
    let reference = undisturbed_steps(&directory, config, "a");
    let evaluations = |line: &serde_json::Value| line["energy_evaluations"].as_u64().unwrap_or(0);
    // The victim: the first step after the start with a few evaluations.
    let victim = (1..reference.len())
        .find(|&k| reference[k]["error"].is_null() && evaluations(&reference[k]) >= 4)
        .unwrap_or_else(|| panic!("no step to hang in: {reference:?}"));
    let before: u64 = reference[..victim].iter().map(evaluations).sum();
    let marker = directory.join("hung");
    let hook = format!("{}:{}", before + 2, marker.display());
    let lines = disturbed_steps(
        &directory,
        config,
        ("CURVHOP_WORKER_HANG_AT", &hook),
        &marker,
    );
    assert_eq!(lines.len(), reference.len());
    let failed: Vec<usize> = (0..lines.len())
        .filter(|&k| !lines[k]["error"].is_null() && reference[k]["error"].is_null())
        .collect();
    assert_eq!(failed, vec![victim], "only the hung step fails");
    let error = lines[victim]["error"].as_str().unwrap_or_default();
    assert!(
        error.contains("timeout of 2 s") && error.contains("killed by curvhop"),
        "step {victim}: {error}"
    );
    eprintln!("hung worker, step {victim}: {error}");
    let (a, b) = one_failed_step_more(&directory);
    assert_eq!(a["steps"], b["steps"]);
    let _ = std::fs::remove_dir_all(&directory);
}

/// A GFN2 search of methane with Cartesian moves of 0.5 Å and an SCF
/// limit of 8 iterations: the start converges, stretched trials do not.
fn methane_scf_search(directory: &Path, name: &str, extra_search: &str) -> PathBuf {
    let structure = data("methane.extxyz");
    if let Err(error) = std::fs::copy(&structure, directory.join("methane.extxyz")) {
        panic!("{}: {error}", structure.display());
    }
    let config = directory.join(format!("{name}.toml"));
    let text = format!(
        "structure = \"methane.extxyz\"\nseed = 1\n[potential]\nkind = \"xtb\"\nmethod = \"gfn2\"\n\
         max_iterations = 8\n[search]\nsteps = 10\ntemperature = 300.0\ncheckpoint_seconds = 0.05\n\
         {extra_search}\n[moves]\ncoords = \"cartesian\"\nstep_width = 0.5\n"
    );
    if let Err(error) = std::fs::write(&config, text) {
        panic!("{}: {error}", config.display());
    }
    config
}

/// Issue 14: xtb's real SCF non-convergence fails the steps it happens in
/// and the search goes on; with `max_engine_failures = 3` three in a row
/// stop it, resumably, naming the SCF error, and the resumed run ends as
/// the run without a limit.
#[test]
fn xtb_scf_failures_cost_their_steps_and_too_many_in_a_row_stop_the_search() {
    if !xtb_available() {
        return;
    }
    let directory = scratch();
    let whole = methane_scf_search(&directory, "whole", "max_engine_failures = 0");
    let whole = whole.to_str().unwrap_or_default();
    let lines = undisturbed_steps(&directory, whole, "whole");
    let scf_failed = |line: &serde_json::Value| {
        line["error"]
            .as_str()
            .is_some_and(|e| e.contains("did not converge") && e.contains("max_iterations = 8"))
    };
    let failed: Vec<usize> = (1..lines.len())
        .filter(|&k| scf_failed(&lines[k]))
        .collect();
    assert!(!failed.is_empty(), "no SCF failed; nothing was tested");
    assert_eq!(
        summary_of(&directory.join("whole"))["failed_steps"].as_u64(),
        Some(failed.len() as u64)
    );
    // The step at which the third failure in a row comes.
    let third = (3..lines.len())
        .find(|&k| (k - 2..=k).all(|j| scf_failed(&lines[j])))
        .unwrap_or_else(|| panic!("no three SCF failures in a row: {failed:?}"));
    let limited = methane_scf_search(&directory, "limited", "max_engine_failures = 3");
    let limited = limited.to_str().unwrap_or_default();
    let stopped = curvhop_in(
        &directory,
        &["search", limited, "--out", "parts", "--quiet"],
        &[],
    );
    let stderr = String::from_utf8_lossy(&stopped.stderr);
    assert_eq!(stopped.status.code(), Some(3), "engine failures: {stderr}");
    assert!(
        stderr.contains("3 consecutive steps")
            && stderr.contains("max_engine_failures = 3")
            && stderr.contains("did not converge")
            && stderr.contains("--resume"),
        "{stderr}"
    );
    let summary = summary_of(&directory.join("parts"));
    assert_eq!(summary["steps"].as_u64(), Some(third as u64));
    eprintln!(
        "SCF failed in steps {failed:?} of {}; with max_engine_failures = 3: {}",
        lines.len() - 1,
        stderr.trim()
    );
    // The limit may change on --resume: without one the run ends as the whole.
    let resumed = curvhop_in(
        &directory,
        &["search", whole, "--out", "parts", "--resume", "--quiet"],
        &[],
    );
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    crate::search::assert_same_outputs(&directory.join("whole"), &directory.join("parts"));
    let _ = std::fs::remove_dir_all(&directory);
}
