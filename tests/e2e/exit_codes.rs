//! The exit codes of the README's "Exit codes": 0 success, 1 input, 2 usage,
//! 3 engine, 4 output; never Rust's panic code 101.

use std::process::{Command, Stdio};

use crate::common::{curvhop, data};

fn code(args: &[&str]) -> (Option<i32>, String) {
    let output = curvhop(args);
    (
        output.status.code(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[test]
fn success_input_and_usage() {
    let methane = data("methane.extxyz").to_string_lossy().into_owned();
    assert_eq!(code(&["coords", &methane]).0, Some(0));
    assert_eq!(code(&["--version"]).0, Some(0));
    let (missing, stderr) = code(&["coords", "no/such/file.xyz"]);
    assert_eq!(missing, Some(1), "{stderr}");
    let (bad_selection, stderr) = code(&["coords", &methane, "--subsystem", "tag:x"]);
    assert_eq!(bad_selection, Some(1), "{stderr}");
    let (unknown_flag, stderr) = code(&["coords", &methane, "--no-such-flag"]);
    assert_eq!(unknown_flag, Some(2), "{stderr}");
    let (no_command, stderr) = code(&[]);
    assert_eq!(no_command, Some(2), "{stderr}");
}

#[test]
fn an_engine_that_never_connects_is_exit_code_3() {
    let dir = std::env::temp_dir().join(format!("curvhop-e2e-exit-{}-engine", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    assert!(std::fs::create_dir_all(&dir).is_ok());
    let config = dir.join("ipi.toml");
    let socket = dir.join("ipi.sock");
    let written = std::fs::write(
        &config,
        format!(
            "[potential]\nkind = \"ipi\"\naddress = \"unix:{}\"\ntimeout = 0.5\n",
            socket.display()
        ),
    );
    assert!(written.is_ok());
    let methane = data("methane.extxyz").to_string_lossy().into_owned();
    let (status, stderr) = code(&["energy", &methane, "--config", &config.to_string_lossy()]);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(status, Some(3), "{stderr}");
    assert!(stderr.contains("no client connected"), "{stderr}");
}

#[test]
fn an_output_that_cannot_be_written_is_exit_code_4() {
    let methane = data("methane.extxyz").to_string_lossy().into_owned();
    // A file in a directory that does not exist.
    let out = std::env::temp_dir()
        .join(format!(
            "curvhop-e2e-exit-{}-no-such-dir",
            std::process::id()
        ))
        .join("relaxed.xyz");
    let (status, stderr) = code(&[
        "relax",
        &methane,
        "--potential",
        "emt",
        "--out",
        &out.to_string_lossy(),
    ]);
    assert_eq!(status, Some(4), "{stderr}");
    assert!(stderr.contains("relaxed.xyz"), "{stderr}");
    // A full disk: stdout is /dev/full.
    let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") else {
        return;
    };
    let output = Command::new(env!("CARGO_BIN_EXE_curvhop-under-test"))
        .args(["coords", &methane])
        .stdout(Stdio::from(full))
        .output();
    let Ok(output) = output else {
        panic!("could not start curvhop");
    };
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(4), "{stderr}");
    assert!(stderr.starts_with("curvhop: error:"), "{stderr}");
}
