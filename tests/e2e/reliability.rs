//! Issue 14: `curvhop search` under signals, on bad or full output places,
//! and with two runs on one directory.
//!
//! The tests that mount a file system (a small tmpfs that fills up, a
//! read-only one) need root; without it they print why they are skipped,
//! and `CURVHOP_REQUIRE_ROOT=1` turns the skip into a failure.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common::curvhop;
use crate::search::{
    assert_same_outputs, json, lj38_config, read, run_ok, scratch, search_quietly, uninterrupted,
};

/// `curvhop search CONFIG --out OUT --quiet [--resume]` started in the background.
fn spawn_search(config: &Path, out: &Path, resume: bool) -> Child {
    let mut command = Command::new(env!("CARGO_BIN_EXE_curvhop-under-test"));
    command.args([
        "search",
        config.to_str().unwrap_or(""),
        "--out",
        out.to_str().unwrap_or(""),
        "--quiet",
    ]);
    if resume {
        command.arg("--resume");
    }
    command
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"))
}

/// The checkpoint's `steps_done` in `out` (0 while there is none).
fn steps_done(out: &Path) -> u64 {
    std::fs::read_to_string(out.join("checkpoint.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["steps_done"].as_u64())
        .unwrap_or(0)
}

/// Wait until `out` has a checkpoint of at least `steps` steps.
fn wait_for_checkpoint(out: &Path, steps: u64) {
    let started = Instant::now();
    while steps_done(out) < steps {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "search did not get going"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Send `signal` (e.g. `TERM`) to `child` with kill(1).
fn signal(child: &Child, signal: &str) {
    let status = Command::new("kill")
        .args([format!("-{signal}"), child.id().to_string()])
        .status()
        .unwrap_or_else(|e| panic!("kill: {e}"));
    assert!(status.success(), "kill -{signal} {}", child.id());
}

/// `curvhop search CONFIG --out OUT --resume` to the end gives `whole`'s files.
fn resume_to_the_uninterrupted_outputs(config: &Path, out: &Path, whole: &Path) {
    search_quietly(config, out, &["--resume"]);
    assert_same_outputs(whole, out);
}

fn finish(child: Child) -> Output {
    child.wait_with_output().unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn sigint_and_sigterm_stop_at_a_round_with_a_checkpoint_and_say_how_to_resume() {
    let steps = 400;
    let (dir, config, whole) = uninterrupted("signals", steps);
    for name in ["INT", "TERM"] {
        let out = dir.join(format!("stopped-{name}"));
        let child = spawn_search(&config, &out, false);
        wait_for_checkpoint(&out, 20);
        signal(&child, name);
        let output = finish(child);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(output.status.success(), "SIG{name}: {stderr}");
        let done = steps_done(&out);
        assert!(
            done < steps,
            "SIG{name}: the run finished before the signal; nothing was tested"
        );
        // A clean stop commits at the round it stopped at: the log has one
        // line per checkpointed step, none beyond.
        let lines = read(&out.join("steps.jsonl")).lines().count() as u64;
        assert_eq!(lines, done + 1, "SIG{name}");
        assert!(
            stderr.contains(&format!("stopped after {done} of {steps} steps"))
                && stderr.contains("--resume")
                && stderr.contains(&out.display().to_string()),
            "SIG{name}: {stderr}"
        );
        resume_to_the_uninterrupted_outputs(&config, &out, &whole);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_second_run_on_a_directory_in_use_is_refused_and_a_killed_runs_lock_is_no_obstacle() {
    let dir = scratch("lock");
    let config = lj38_config(&dir, 100_000);
    let c = config.to_str().unwrap_or("");
    let out = dir.join("out");
    let mut first = spawn_search(&config, &out, false);
    wait_for_checkpoint(&out, 1);
    for resume in [false, true] {
        let mut args = vec!["search", c, "--out", out.to_str().unwrap_or(""), "--quiet"];
        if resume {
            args.push("--resume");
        }
        let second = curvhop(&args);
        let stderr = String::from_utf8_lossy(&second.stderr);
        assert_eq!(second.status.code(), Some(1), "resume {resume}: {stderr}");
        assert!(
            stderr.contains(&out.display().to_string())
                && stderr.contains("in use by another run")
                && stderr.contains(&format!("pid {}", first.id())),
            "resume {resume}: {stderr}"
        );
    }
    let lines = read(&out.join("steps.jsonl")).lines().count();
    assert!(lines >= 2, "the first run went on writing");
    first.kill().unwrap_or_else(|e| panic!("{e}")); // SIGKILL
    let _ = first.wait();
    assert!(out.join(".lock").exists(), "the lock file stays behind");
    // The kernel dropped the lock with the process: a resume may run.
    let resumed = curvhop(&[
        "search",
        c,
        "--out",
        out.to_str().unwrap_or(""),
        "--resume",
        "--quiet",
        "--steps",
        &(steps_done(&out) + 4).to_string(),
    ]);
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `curvhop search CONFIG --out OUT` fails (exit code 4: an output place
/// that cannot be written) with an error
/// naming `out` and saying `reason`, and writes no steps log.
fn assert_refused(config: &Path, out: &Path, reason: &str) {
    let output = curvhop(&[
        "search",
        config.to_str().unwrap_or(""),
        "--out",
        out.to_str().unwrap_or(""),
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(4), "{stderr}");
    assert!(
        stderr.contains(&out.display().to_string()) && stderr.contains(reason),
        "{stderr}"
    );
    assert!(!out.join("steps.jsonl").exists(), "no step was made");
}

#[test]
fn an_out_that_is_a_file_is_refused_before_the_first_step() {
    let dir = scratch("out-file");
    let config = lj38_config(&dir, 4);
    let file = dir.join("taken");
    std::fs::write(&file, "not a directory\n").unwrap_or_else(|e| panic!("{e}"));
    assert_refused(&config, &file, "not a directory");
    assert_eq!(read(&file), "not a directory\n");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Whether this process may mount a tmpfs (root, and a system that lets
/// it: a container may not); prints why not, or panics when
/// `CURVHOP_REQUIRE_ROOT=1`.
fn can_mount(test: &str) -> bool {
    let uid = Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    let reason = if uid == "0" {
        let probe = scratch(&format!("mount-probe-{test}"));
        let mounted = Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=64k", "tmpfs"])
            .arg(&probe)
            .output();
        let reason = match mounted {
            Ok(output) if output.status.success() => {
                let _ = Command::new("umount").arg(&probe).status();
                None
            }
            Ok(output) => Some(format!(
                "mount -t tmpfs failed: {}",
                String::from_utf8_lossy(&output.stderr).trim()
            )),
            Err(error) => Some(format!("mount could not be run: {error}")),
        };
        let _ = std::fs::remove_dir_all(&probe);
        reason
    } else {
        Some(format!("mounting a tmpfs needs root (uid {uid:?})"))
    };
    let Some(reason) = reason else {
        return true;
    };
    if std::env::var("CURVHOP_REQUIRE_ROOT").is_ok_and(|v| v == "1") {
        panic!("CURVHOP_REQUIRE_ROOT=1 but {test} cannot run: {reason}");
    }
    use std::io::Write as _;
    let _ = writeln!(
        std::io::stderr(),
        "SKIPPED {test}: {reason}; set CURVHOP_REQUIRE_ROOT=1 to fail instead"
    );
    false
}

/// A tmpfs mounted at a directory for one test, unmounted when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, options: &str) -> Self {
        std::fs::create_dir_all(at).unwrap_or_else(|e| panic!("{}: {e}", at.display()));
        let status = Command::new("mount")
            .args(["-t", "tmpfs", "-o", options, "tmpfs"])
            .arg(at)
            .status()
            .unwrap_or_else(|e| panic!("mount: {e}"));
        assert!(
            status.success(),
            "mount -t tmpfs -o {options} at {}",
            at.display()
        );
        Self(at.to_path_buf())
    }

    fn remount(&self, options: &str) {
        let status = Command::new("mount")
            .args(["-o", &format!("remount,{options}")])
            .arg(&self.0)
            .status()
            .unwrap_or_else(|e| panic!("mount: {e}"));
        assert!(status.success(), "remount {options}");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn an_unwritable_out_is_refused_before_the_first_step() {
    if !can_mount("an_unwritable_out_is_refused_before_the_first_step") {
        return;
    }
    let dir = scratch("out-readonly");
    let config = lj38_config(&dir, 4);
    let place = dir.join("readonly");
    let mount = Tmpfs::mount(&place, "ro,size=1m");
    for out in [place.clone(), place.join("new")] {
        assert_refused(&config, &out, "Read-only file system");
    }
    drop(mount);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A run on a 1 MiB tmpfs fills it: it stops with an error saying the disk
/// is full and naming the file, the last checkpoint, its minima and the
/// minima file are readable, and once the file system is larger `--resume` ends with the
/// files of a run that never ran out of space.
#[test]
fn a_full_disk_stops_the_search_resumably_and_loses_no_minimum() {
    if !can_mount("a_full_disk_stops_the_search_resumably_and_loses_no_minimum") {
        return;
    }
    let steps = 400;
    let (dir, config, whole) = uninterrupted("disk-full", steps);
    let c = config.to_str().unwrap_or("");
    let place = dir.join("small");
    let mount = Tmpfs::mount(&place, "size=1m");
    let out = place.join("out");
    let full = curvhop(&["search", c, "--out", out.to_str().unwrap_or(""), "--quiet"]);
    let stderr = String::from_utf8_lossy(&full.stderr);
    assert_eq!(full.status.code(), Some(4), "{stderr}");
    assert!(
        stderr.contains("no space left on device")
            && stderr.contains(&out.display().to_string())
            && stderr.contains("--resume"),
        "{stderr}"
    );
    let checkpoint = json(&read(&out.join("checkpoint.json")));
    let done = checkpoint["steps_done"].as_u64().unwrap_or(steps);
    assert!(done < steps, "the disk did not fill; nothing was tested");
    let committed = checkpoint["minima_log"]["count"].as_u64().unwrap_or(0) as usize;
    // The minima log is synced before the checkpoint in each commit: it holds
    // at least the checkpoint's minima, each a complete line.
    let logged: Vec<serde_json::Value> = read(&out.join("minima.jsonl"))
        .lines()
        .take(committed)
        .map(json)
        .collect();
    assert!(
        logged.len() == committed && committed > 1,
        "{} minima in minima.jsonl, {committed} in the checkpoint",
        logged.len()
    );
    assert!(
        logged
            .iter()
            .all(|m| m["energy"].as_f64().is_some_and(f64::is_finite))
    );
    // minima.extxyz (rewritten at most 1/20 of the time) is complete too.
    let minima = curvhop_atoms::io::read_file(&out.join("minima.extxyz"))
        .unwrap_or_else(|e| panic!("minima.extxyz after the full disk: {e}"));
    assert!(
        !minima.is_empty()
            && minima
                .iter()
                .all(|m| m.energy().is_some_and(f64::is_finite))
    );
    eprintln!(
        "disk full after {done} committed steps of {steps}: {committed} minima committed, {} in minima.extxyz; {}",
        minima.len(),
        stderr.trim()
    );
    mount.remount("size=64m");
    resume_to_the_uninterrupted_outputs(&config, &out, &whole);
    drop(mount);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A run whose disk is full before its first checkpoint exists has nothing
/// to resume: the error says so instead of sending the user to `--resume`,
/// and once there is space the same command, run again, ends with the
/// files of a run that never ran out of space.
#[test]
fn a_disk_full_before_the_first_checkpoint_says_to_run_again_not_to_resume() {
    if !can_mount("a_disk_full_before_the_first_checkpoint_says_to_run_again_not_to_resume") {
        return;
    }
    let steps = 8;
    let (dir, config, whole) = uninterrupted("disk-full-fresh", steps);
    let place = dir.join("tiny");
    // Four pages: the lock file and the first commit's steps log, minima and
    // summary (each under a page) take them all, leaving none for its checkpoint.
    let mount = Tmpfs::mount(&place, "size=16k");
    let out = place.join("out");
    let args = [
        "search",
        config.to_str().unwrap_or(""),
        "--out",
        out.to_str().unwrap_or(""),
        "--quiet",
    ];
    let full = curvhop(&args);
    let stderr = String::from_utf8_lossy(&full.stderr);
    assert_eq!(full.status.code(), Some(4), "{stderr}");
    assert!(
        stderr.contains("no space left on device")
            && stderr.contains(&out.display().to_string())
            && stderr.contains("nothing to resume")
            && !stderr.contains("--resume"),
        "{stderr}"
    );
    assert!(
        !out.join("checkpoint.json").exists(),
        "a checkpoint was written; the disk filled too late to test this"
    );
    eprintln!("disk full before the first checkpoint: {}", stderr.trim());
    mount.remount("size=64m");
    run_ok(&args);
    assert_same_outputs(&whole, &out);
    drop(mount);
    let _ = std::fs::remove_dir_all(&dir);
}
