//! `curvhop search`: outputs, resumption after a clean stop and after
//! SIGKILL (identical files but for the timing fields), and config errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::curvhop;

/// A fresh scratch directory for one test.
pub(crate) fn scratch(name: &str) -> PathBuf {
    let dir =
        std::env::temp_dir().join(format!("curvhop-e2e-search-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    if let Err(e) = std::fs::create_dir_all(&dir) {
        panic!("{}: {e}", dir.display());
    }
    dir
}

fn repo_file(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

/// An LJ38 search config in `dir` (structure copied beside it), checkpoints every 0.05 s.
pub(crate) fn lj38_config(dir: &Path, steps: u64) -> PathBuf {
    lj38_config_committing(dir, steps, "checkpoint_seconds = 0.05")
}

/// An LJ38 search config in `dir` with `commit` (group-commit keys) in `[search]`.
pub(crate) fn lj38_config_committing(dir: &Path, steps: u64, commit: &str) -> PathBuf {
    let structure = repo_file("examples/lj38_random.extxyz");
    if let Err(e) = std::fs::copy(&structure, dir.join("lj38.extxyz")) {
        panic!("{}: {e}", structure.display());
    }
    let config = dir.join("run.toml");
    let text = format!(
        "structure = \"lj38.extxyz\"\nseed = 3\n[potential]\nkind = \"lj\"\n[search]\nsteps = {steps}\nkT = 0.8\nwalkers = 2\n{commit}\n[moves]\ncoords = \"cartesian\"\nstep_width = 0.4\n"
    );
    if let Err(e) = std::fs::write(&config, text) {
        panic!("{e}");
    }
    config
}

pub(crate) fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

pub(crate) fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("{e}: {text}"))
}

/// Remove the timing fields (`seconds`, `move_seconds`, `wall_seconds`, `elapsed_seconds`) at any depth.
fn untimed(mut value: serde_json::Value) -> serde_json::Value {
    if let serde_json::Value::Object(map) = &mut value {
        for key in ["seconds", "move_seconds", "wall_seconds", "elapsed_seconds"] {
            map.remove(key);
        }
        for v in map.values_mut() {
            *v = untimed(v.take());
        }
    }
    value
}

/// Assert that two search directories hold the same results, timing aside.
pub(crate) fn assert_same_outputs(a: &Path, b: &Path) {
    assert_same_outputs_but_summary_keys(a, b, &[]);
}

/// [`assert_same_outputs`] with `keys` left out of both summaries.
fn assert_same_outputs_but_summary_keys(a: &Path, b: &Path, keys: &[&str]) {
    for file in ["minima.extxyz", "minima.jsonl"] {
        assert_eq!(read(&a.join(file)), read(&b.join(file)), "{file}");
    }
    for file in ["summary.json", "checkpoint.json"] {
        let contents = |dir: &Path| {
            let mut value = untimed(json(&read(&dir.join(file))));
            if let (Some(map), "summary.json") = (value.as_object_mut(), file) {
                for key in keys {
                    map.remove(*key);
                }
            }
            value
        };
        assert_eq!(contents(a), contents(b), "{file}");
    }
    let lines = |dir: &Path| -> Vec<serde_json::Value> {
        read(&dir.join("steps.jsonl"))
            .lines()
            .map(|l| untimed(json(l)))
            .collect()
    };
    assert_eq!(lines(a), lines(b), "steps.jsonl");
}

/// A scratch directory `name` with an LJ38 config of `steps` steps and the
/// search run uninterrupted into `DIR/whole`: (directory, config, whole).
pub(crate) fn uninterrupted(name: &str, steps: u64) -> (PathBuf, PathBuf, PathBuf) {
    let dir = scratch(name);
    let config = lj38_config(&dir, steps);
    let whole = dir.join("whole");
    search_quietly(&config, &whole, &[]);
    (dir, config, whole)
}

/// `curvhop search CONFIG --out OUT EXTRA… --quiet`, which must succeed.
pub(crate) fn search_quietly(config: &Path, out: &Path, extra: &[&str]) {
    let mut args = vec![
        "search",
        config.to_str().unwrap_or(""),
        "--out",
        out.to_str().unwrap_or(""),
    ];
    args.extend(extra);
    args.push("--quiet");
    run_ok(&args);
}

pub(crate) fn run_ok(args: &[&str]) {
    let output = curvhop(args);
    assert!(
        output.status.success(),
        "curvhop {args:?}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
}

#[test]
fn search_writes_every_output_file() {
    let dir = scratch("outputs");
    let config = lj38_config(&dir, 6);
    let out = dir.join("out");
    let output = curvhop(&[
        "search",
        config.to_str().unwrap_or(""),
        "--out",
        out.to_str().unwrap_or(""),
        "--json",
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = json(&String::from_utf8_lossy(&output.stdout));
    for key in [
        "steps",
        "accepted",
        "rejected_before_relax",
        "dissociated",
        "revisits_of_start",
        "unique_minima",
        "unique_intact_minima",
        "lowest_energy",
        "mean_relax_steps",
        "energy_evaluations",
        "wall_seconds",
    ] {
        assert!(summary.get(key).is_some(), "summary lacks {key}");
    }
    assert_eq!(summary["steps"], 6);
    assert_eq!(
        untimed(summary.clone()),
        untimed(json(&read(&out.join("summary.json"))))
    );
    let steps: Vec<serde_json::Value> = read(&out.join("steps.jsonl")).lines().map(json).collect();
    assert_eq!(steps.len(), 7);
    for (i, step) in steps.iter().enumerate() {
        assert_eq!(step["step"], i as u64);
        for key in [
            "walker",
            "move",
            "trial_energy",
            "accepted",
            "intact",
            "dissociated",
            "rejected_before_relax",
            "relax_steps",
            "energy_evaluations",
            "minimum",
            "seconds",
        ] {
            assert!(step.get(key).is_some(), "step {i} lacks {key}");
        }
    }
    let minima =
        curvhop_atoms::io::read_file(&out.join("minima.extxyz")).unwrap_or_else(|e| panic!("{e}"));
    let energies: Vec<f64> = minima.iter().filter_map(|m| m.energy()).collect();
    assert_eq!(energies.len(), minima.len());
    assert!(
        energies.windows(2).all(|w| w[0] <= w[1]),
        "lowest first: {energies:?}"
    );
    assert_eq!(summary["unique_minima"], minima.len());
    // The checkpoint keeps the minima in minima.jsonl, one line each in the
    // order found, and only their visits itself.
    let logged: Vec<serde_json::Value> =
        read(&out.join("minima.jsonl")).lines().map(json).collect();
    let checkpoint = json(&read(&out.join("checkpoint.json")));
    assert_eq!(logged.len(), minima.len());
    assert_eq!(checkpoint["minima_log"]["count"], minima.len());
    assert!(checkpoint.get("minima").is_none());
    for (k, line) in logged.iter().enumerate() {
        assert_eq!(line["id"], k);
        let int = |m: &curvhop_atoms::Structure, key: &str| match m.info.get(key) {
            Some(curvhop_atoms::InfoValue::Int(v)) => Some(*v as u64),
            _ => None,
        };
        let frame = minima
            .iter()
            .find(|m| int(m, "minimum") == Some(k as u64))
            .unwrap_or_else(|| panic!("minimum {k} is not in minima.extxyz"));
        assert_eq!(line["energy"].as_f64(), frame.energy());
        assert_eq!(
            checkpoint["minima_log"]["visits"][k].as_u64(),
            int(frame, "visits")
        );
    }
    // A second fresh run into the same directory is refused, leaving it as it was.
    let again = curvhop(&[
        "search",
        config.to_str().unwrap_or(""),
        "--out",
        out.to_str().unwrap_or(""),
    ]);
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resume_after_a_clean_stop_gives_the_uninterrupted_outputs() {
    let dir = scratch("clean");
    let config = lj38_config(&dir, 24);
    let whole = dir.join("whole");
    let parts = dir.join("parts");
    search_quietly(&config, &whole, &[]);
    search_quietly(&config, &parts, &["--steps", "9"]);
    search_quietly(&config, &parts, &["--resume"]);
    assert_same_outputs(&whole, &parts);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A stopped run's checkpoint rewritten as format 1 wrote it: the minima
/// inline (from minima.jsonl, with the checkpoint's visits), no
/// minima_log, no minima.jsonl.
fn rewrite_as_format_1(out: &Path) {
    let path = out.join("checkpoint.json");
    let mut checkpoint = json(&read(&path));
    let log = checkpoint["minima_log"].clone();
    let minima: Vec<serde_json::Value> = read(&out.join("minima.jsonl"))
        .lines()
        .take(log["count"].as_u64().unwrap_or(0) as usize)
        .enumerate()
        .map(|(k, line)| {
            let mut m = json(line);
            m["visits"] = log["visits"][k].clone();
            m
        })
        .collect();
    assert!(!minima.is_empty());
    let map = checkpoint
        .as_object_mut()
        .unwrap_or_else(|| panic!("not an object"));
    map.remove("minima_log");
    map.insert("minima".into(), serde_json::Value::Array(minima));
    map.insert("format".into(), 1.into());
    if let Err(e) = std::fs::write(&path, checkpoint.to_string()) {
        panic!("{e}");
    }
    if let Err(e) = std::fs::remove_file(out.join("minima.jsonl")) {
        panic!("{e}");
    }
}

#[test]
fn a_checkpoint_of_format_1_with_its_minima_inline_resumes_to_the_same_outputs() {
    let dir = scratch("format1");
    let config = lj38_config(&dir, 16);
    let c = config.to_str().unwrap_or("");
    let (whole, parts) = (dir.join("whole"), dir.join("parts"));
    let w = whole.to_str().unwrap_or("");
    let p = parts.to_str().unwrap_or("");
    run_ok(&["search", c, "--out", w, "--quiet"]);
    run_ok(&["search", c, "--out", p, "--steps", "7", "--quiet"]);
    rewrite_as_format_1(&parts);
    run_ok(&["search", c, "--out", p, "--resume", "--quiet"]);
    assert_same_outputs(&whole, &parts);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_damaged_minima_log_is_an_error_naming_its_line() {
    let dir = scratch("minima-log");
    let config = lj38_config(&dir, 6);
    let c = config.to_str().unwrap_or("");
    let out = dir.join("out");
    let o = out.to_str().unwrap_or("");
    run_ok(&["search", c, "--out", o, "--steps", "4", "--quiet"]);
    let log = out.join("minima.jsonl");
    let lines: Vec<String> = read(&log).lines().map(String::from).collect();
    assert!(lines.len() >= 2, "{} minima", lines.len());
    let cases = [
        // Cut short: the checkpoint covers lines the file lacks.
        (lines[..1].join("\n") + "\n", ":2: missing".to_string()),
        // A line that is not a minimum.
        (
            format!("{}\n{{\"id\": 1}}\n{}\n", lines[0], lines[2..].join("\n")),
            ":2: not a stored minimum".to_string(),
        ),
        // Minima out of order.
        (
            format!("{}\n{}\n{}\n", lines[1], lines[0], lines[2..].join("\n")),
            ":1: minimum 1 where minimum 0 belongs".to_string(),
        ),
    ];
    for (text, expected) in cases {
        if let Err(e) = std::fs::write(&log, text.replace("\n\n", "\n")) {
            panic!("{e}");
        }
        for args in [
            vec!["search", c, "--out", o, "--resume", "--quiet"],
            vec!["analyze", o],
        ] {
            let output = curvhop(&args);
            let stderr = String::from_utf8_lossy(&output.stderr);
            assert_eq!(output.status.code(), Some(1), "{args:?}: {stderr}");
            assert!(
                stderr.contains("minima.jsonl") && stderr.contains(&expected),
                "{args:?}: expected `{expected}`: {stderr}"
            );
            assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resume_after_sigkill_gives_the_uninterrupted_outputs() {
    let dir = scratch("kill");
    let steps = 400;
    let config = lj38_config(&dir, steps);
    let c = config.to_str().unwrap_or("");
    let whole = dir.join("whole");
    let killed = dir.join("killed");
    search_quietly(&config, &whole, &[]);

    let mut child = Command::new(env!("CARGO_BIN_EXE_curvhop-under-test"))
        .args([
            "search",
            c,
            "--out",
            killed.to_str().unwrap_or(""),
            "--quiet",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    // Kill mid-run: once a checkpoint exists and a good part of the steps are logged.
    let started = Instant::now();
    loop {
        let lines =
            std::fs::read_to_string(killed.join("steps.jsonl")).map_or(0, |t| t.lines().count());
        if lines > 60 && killed.join("checkpoint.json").exists() {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "search did not get going"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap_or_else(|e| panic!("{e}")); // SIGKILL on Unix
    let _ = child.wait();
    let checkpoint = json(&read(&killed.join("checkpoint.json")));
    let done = checkpoint["steps_done"].as_u64().unwrap_or(steps);
    assert!(
        done < steps,
        "the run finished before the kill; nothing was tested"
    );
    eprintln!("killed after {done} checkpointed steps of {steps}");

    search_quietly(&config, &killed, &["--resume"]);
    assert_same_outputs(&whole, &killed);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Run `curvhop search` on a config text; return (exit code, stderr).
fn search_error(name: &str, config_text: &str) -> (Option<i32>, String, PathBuf) {
    let dir = scratch(name);
    lj38_config(&dir, 1);
    let config = dir.join("bad.toml");
    if let Err(e) = std::fs::write(&config, config_text) {
        panic!("{e}");
    }
    let out = dir.join("out");
    let output = curvhop(&[
        "search",
        config.to_str().unwrap_or(""),
        "--out",
        out.to_str().unwrap_or(""),
    ]);
    (
        output.status.code(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
        out,
    )
}

#[test]
fn bad_configs_and_files_are_one_line_errors_naming_the_key_or_line() {
    let cases = [
        (
            "misspelt",
            "structure = \"lj38.extxyz\"\n[search]\nsteps = 3\ntemprature = 300\n",
            vec![
                "bad.toml:4:",
                "unknown key `temprature` in [search]",
                "did you mean `temperature`?",
            ],
        ),
        (
            "value",
            "structure = \"lj38.extxyz\"\n[search]\nwalkers = 0\n",
            vec!["bad.toml:3:", "search.walkers"],
        ),
        (
            "table",
            "structure = \"lj38.extxyz\"\n[serch]\nsteps = 3\n",
            vec!["bad.toml:2:", "`serch`", "did you mean `search`?"],
        ),
        (
            "missing",
            "structure = \"nowhere.extxyz\"\n",
            vec!["nowhere.extxyz"],
        ),
    ];
    for (name, text, expected) in cases {
        let (code, stderr, out) = search_error(name, text);
        assert_eq!(code, Some(1), "{name}: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{name}: {stderr}");
        assert!(stderr.starts_with("curvhop: error: "), "{name}: {stderr}");
        for part in expected {
            assert!(stderr.contains(part), "{name}: `{part}` not in {stderr}");
        }
        assert!(!out.exists(), "{name}: an output directory was created");
    }
    // A broken structure file: the error names the file and its line.
    let dir = scratch("broken");
    std::fs::write(
        dir.join("broken.extxyz"),
        "2\ncomment\nAr 0 0 0\nAr 1 1 x\n",
    )
    .unwrap_or_default();
    std::fs::write(dir.join("run.toml"), "structure = \"broken.extxyz\"\n").unwrap_or_default();
    let output = curvhop(&[
        "search",
        dir.join("run.toml").to_str().unwrap_or(""),
        "--out",
        dir.join("out").to_str().unwrap_or(""),
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1));
    assert!(stderr.contains("broken.extxyz:4"), "{stderr}");
    assert!(!dir.join("out").exists());
}

#[test]
fn analyze_writes_a_report_with_plots_and_a_site_map_for_slabs() {
    let dir = scratch("analyze");
    let structure = repo_file("tests/data/ch4_ag111_2x2x4.extxyz");
    if let Err(e) = std::fs::copy(&structure, dir.join("ch4.extxyz")) {
        panic!("{e}");
    }
    // EMT for the whole system keeps this quick; the site map only needs a slab.
    let config = dir.join("ch4.toml");
    std::fs::write(
        &config,
        "structure = \"ch4.extxyz\"\n[potential]\nkind = \"emt\"\n[search]\nsteps = 4\nmolecules = [\"tag:0\"]\n[relax]\nfmax = 0.1\n[moves]\ncoords = \"cartesian\"\nstep_width = 0.2\n",
    )
    .unwrap_or_default();
    let out = dir.join("out");
    search_quietly(&config, &out, &[]);
    let output = curvhop(&["analyze", out.to_str().unwrap_or(""), "--json"]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let report = json(&String::from_utf8_lossy(&output.stdout));
    let sites = &report["sites"];
    let counted: u64 = ["top", "bridge", "fcc", "hcp"]
        .iter()
        .map(|k| sites[*k].as_u64().unwrap_or(0))
        .sum();
    let intact = read(&out.join("steps.jsonl"))
        .lines()
        .map(json)
        .filter(|s| s["intact"] == true && s["minimum"].is_u64())
        .count() as u64;
    assert_eq!(
        counted, intact,
        "every intact relaxation is counted at one site"
    );
    let text = read(&out.join("report.md"));
    for part in [
        "unique_minima.svg",
        "energies.svg",
        "sites.svg",
        "`unique_minima`",
        "| top |",
    ] {
        assert!(text.contains(part), "report.md lacks {part}");
    }
    for svg in ["unique_minima.svg", "energies.svg", "sites.svg"] {
        let s = read(&out.join(svg));
        assert!(
            s.starts_with("<svg") && s.trim_end().ends_with("</svg>"),
            "{svg}"
        );
    }
    // A directory that is not a search is a clear error.
    let bad = curvhop(&["analyze", dir.to_str().unwrap_or("")]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("checkpoint.json"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Constrained DIC moves at the paper's largest step width redraw most
/// steps; a run stopped after 7 steps and resumed gives the uninterrupted
/// run's files, redraw counts included.
#[test]
fn resume_with_redrawn_curvilinear_moves_gives_the_uninterrupted_outputs() {
    let dir = scratch("redraw");
    let structure = repo_file("examples/retinoic_acid.extxyz");
    if let Err(e) = std::fs::copy(&structure, dir.join("ra.extxyz")) {
        panic!("{}: {e}", structure.display());
    }
    let config = dir.join("run.toml");
    let text = "structure = \"ra.extxyz\"\nseed = 2\n[potential]\nkind = \"valence\"\n[search]\nsteps = 16\n[moves]\ncoords = \"dic\"\nfraction = 0.25\nstep_width = 2.5\nconstrain = [\"stretches\"]\n";
    if let Err(e) = std::fs::write(&config, text) {
        panic!("{e}");
    }
    let c = config.to_str().unwrap_or("");
    let (whole, parts) = (dir.join("whole"), dir.join("parts"));
    let (w, p) = (whole.to_str().unwrap_or(""), parts.to_str().unwrap_or(""));
    run_ok(&["search", c, "--out", w, "--quiet"]);
    run_ok(&["search", c, "--out", p, "--steps", "7", "--quiet"]);
    run_ok(&["search", c, "--out", p, "--resume", "--quiet"]);
    assert_same_outputs(&whole, &parts);
    let summary = json(&read(&whole.join("summary.json")));
    assert_eq!(summary["failed_steps"], 0, "{summary}");
    assert!(
        summary["redrawn_moves"].as_u64().is_some_and(|n| n > 0),
        "{summary}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The number of complete lines in `path` (0 when it does not exist).
fn line_count(path: &Path) -> u64 {
    std::fs::read(path).map_or(0, |b| b.iter().filter(|&&c| c == b'\n').count() as u64)
}

/// A run committing every 40 steps (never by time) is killed between two
/// commits: the log holds no line beyond the last commit but those of a
/// commit under way, and the resumed run recomputes the lost steps into the
/// uninterrupted run's files.
#[test]
fn resume_after_sigkill_between_group_commits_gives_the_uninterrupted_outputs() {
    let dir = scratch("group");
    // Enough steps that a loaded machine cannot finish the run before the kill.
    let (steps, every) = (1500, 40);
    let commit = format!("checkpoint_seconds = 1000.0\ncheckpoint_steps = {every}");
    let config = lj38_config_committing(&dir, steps, &commit);
    let c = config.to_str().unwrap_or("");
    let whole = dir.join("whole");
    let killed = dir.join("killed");
    search_quietly(&config, &whole, &[]);

    let mut child = Command::new(env!("CARGO_BIN_EXE_curvhop-under-test"))
        .args([
            "search",
            c,
            "--out",
            killed.to_str().unwrap_or(""),
            "--quiet",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    // Wait for the third commit, then kill while the next group is computed.
    let started = Instant::now();
    loop {
        let done = std::fs::read_to_string(killed.join("checkpoint.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| v["steps_done"].as_u64())
            .unwrap_or(0);
        if done >= 2 * every {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "search did not get going"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_millis(20));
    child.kill().unwrap_or_else(|e| panic!("{e}")); // SIGKILL on Unix
    let _ = child.wait();
    let checkpoint = json(&read(&killed.join("checkpoint.json")));
    let done = checkpoint["steps_done"].as_u64().unwrap_or(steps);
    assert!(
        done < steps,
        "the run finished before the kill; nothing was tested"
    );
    assert_eq!(done % every, 0, "commits come every {every} steps");
    let lines = line_count(&killed.join("steps.jsonl"));
    // The start's line plus one per committed step; a kill between syncing
    // the log and renaming the checkpoint leaves one group more.
    assert!(
        lines == done + 1 || lines == done + 1 + every,
        "{lines} lines in steps.jsonl for {done} committed steps"
    );
    eprintln!("killed with {done} committed steps of {steps}, {lines} lines logged");

    search_quietly(&config, &killed, &["--resume"]);
    assert_same_outputs(&whole, &killed);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--resume` where there is no checkpoint: one line on stderr saying so
/// and why, then the search from the beginning, ending with the files of an
/// uninterrupted run (the summary's `resume_skipped` aside, which says why).
fn resume_without_a_checkpoint(whole: &Path, config: &Path, out: &Path, why: &str, reason: &str) {
    let output = curvhop(&[
        "search",
        config.to_str().unwrap_or(""),
        "--out",
        out.to_str().unwrap_or(""),
        "--resume",
        "--quiet",
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with(&format!("curvhop: {}", out.display()))
            && stderr.contains(why)
            && stderr.contains("nothing to resume, starting the search from the beginning"),
        "expected `{why}`: {stderr}"
    );
    assert_eq!(
        json(&read(&out.join("summary.json")))["resume_skipped"],
        reason
    );
    assert!(
        json(&read(&whole.join("summary.json")))
            .get("resume_skipped")
            .is_none()
    );
    assert_same_outputs_but_summary_keys(whole, out, &["resume_skipped"]);
}

#[test]
fn resume_in_an_empty_directory_starts_the_search() {
    let (dir, config, whole) = uninterrupted("resume-empty", 10);
    let out = dir.join("empty");
    if let Err(e) = std::fs::create_dir(&out) {
        panic!("{e}");
    }
    resume_without_a_checkpoint(&whole, &config, &out, "is empty", "empty_directory");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resume_in_a_missing_directory_starts_the_search() {
    let (dir, config, whole) = uninterrupted("resume-missing", 10);
    let out = dir.join("new").join("out");
    resume_without_a_checkpoint(&whole, &config, &out, "does not exist", "missing_directory");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The outputs of a run killed before its first checkpoint (another seed's,
/// so that any of them kept would show; the steps log cut mid-line, a
/// write's temporary file left, the lock file there) are replaced, none
/// mixed into the new run's.
#[test]
fn resume_where_a_run_died_before_its_first_checkpoint_starts_the_search_afresh() {
    let (dir, config, whole) = uninterrupted("resume-dead", 10);
    let out = dir.join("dead");
    search_quietly(&config, &out, &["--seed", "11", "--steps", "14"]);
    if let Err(e) = std::fs::remove_file(out.join("checkpoint.json")) {
        panic!("{e}");
    }
    let steps = read(&out.join("steps.jsonl"));
    let cut = &steps[..steps.len() - steps.len() / 3];
    let temporary = out.join(".summary.json.99999.0.tmp");
    for (path, text) in [(out.join("steps.jsonl"), cut), (temporary.clone(), "{")] {
        if let Err(e) = std::fs::write(&path, text) {
            panic!("{}: {e}", path.display());
        }
    }
    assert!(out.join(".lock").exists());
    assert_ne!(
        read(&out.join("minima.extxyz")),
        read(&whole.join("minima.extxyz"))
    );
    resume_without_a_checkpoint(
        &whole,
        &config,
        &out,
        "has no checkpoint.json, only steps.jsonl, minima.jsonl, minima.extxyz, summary.json",
        "no_checkpoint",
    );
    assert!(!temporary.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A run that has not committed yet holds its directory: `--resume` there
/// finds no checkpoint but is refused by the lock, saying so and not that
/// it starts anew, and the live run's files are left to it.
#[test]
fn resume_beside_a_live_run_without_a_checkpoint_is_refused_by_the_lock() {
    let dir = scratch("resume-live");
    let commit = "checkpoint_seconds = 1000.0\ncheckpoint_steps = 1000000";
    let config = lj38_config_committing(&dir, 1_000_000, commit);
    let c = config.to_str().unwrap_or("");
    let out = dir.join("out");
    let o = out.to_str().unwrap_or("");
    let mut live = Command::new(env!("CARGO_BIN_EXE_curvhop-under-test"))
        .args(["search", c, "--out", o, "--quiet"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    // The steps log is created once the start is relaxed, under the lock.
    let started = Instant::now();
    while !out.join("steps.jsonl").exists() {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "search did not get going"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    let second = curvhop(&["search", c, "--out", o, "--resume", "--quiet"]);
    let stderr = String::from_utf8_lossy(&second.stderr);
    let checkpointed = out.join("checkpoint.json").exists();
    live.kill().unwrap_or_else(|e| panic!("{e}")); // SIGKILL
    let _ = live.wait();
    assert!(!checkpointed, "the live run committed; nothing was tested");
    assert_eq!(second.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("in use by another run") && !stderr.contains("nothing to resume"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
