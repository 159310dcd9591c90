//! curvhop as an i-PI server with real clients: ASE's `SocketClient` around
//! ASE's EMT (the example `examples/engines/ase_emt.py`) and i-PI's own
//! `i-pi-driver-py`.
//!
//! They need a Python with ASE 3.30 and i-PI (`.ci/run` makes one and sets
//! `CURVHOP_PYTHON` to it). Without one the tests say so and pass, unless
//! `CURVHOP_REQUIRE_ASE=1` (set by `.ci/run`) makes that a failure.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common::{curvhop, data};

/// The Python with ASE, or why there is none.
fn python() -> Option<PathBuf> {
    let candidate = std::env::var_os("CURVHOP_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("python3"));
    let works = Command::new(&candidate)
        .args(["-c", "import ase.calculators.socketio, ase.calculators.emt"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if works {
        return Some(candidate);
    }
    let reason = format!("{} cannot import ase", candidate.display());
    if std::env::var("CURVHOP_REQUIRE_ASE").is_ok_and(|v| v == "1") {
        panic!("CURVHOP_REQUIRE_ASE=1 but {reason}");
    }
    eprintln!(
        "skipped: {reason}; set CURVHOP_PYTHON to a Python with ASE, or CURVHOP_REQUIRE_ASE=1 to fail instead"
    );
    None
}

fn repo_file(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

/// A socket name unique to this process and test.
fn unique(label: &str) -> String {
    format!("curvhop-e2e-{}-{label}", std::process::id())
}

fn scratch(label: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(unique(label));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    dir
}

/// Start `curvhop ARGS` in `dir` without waiting.
fn spawn_curvhop(args: &[&str], dir: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_curvhop-under-test"))
        .args(args)
        .current_dir(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start curvhop: {e}"))
}

/// Wait until `path` exists (the server listens).
fn wait_for(path: &Path) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while !path.exists() {
        assert!(
            Instant::now() < deadline,
            "{} never appeared",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn json(output: &Output) -> serde_json::Value {
    assert!(
        output.status.success(),
        "curvhop failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&output.stdout)))
}

#[test]
fn relaxation_over_the_socket_equals_builtin_emt() {
    let Some(python) = python() else { return };
    let structure = data("ch4_ag111_2x2x4_rattled0.extxyz");
    let structure = structure.to_str().unwrap_or_default();
    let name = unique("relax");
    let socket = PathBuf::from(format!("/tmp/ipi_{name}"));
    let dir = scratch("relax");
    let spec = format!("ipi:unix:{name}");
    let server = spawn_curvhop(&["relax", structure, "--potential", &spec, "--json"], &dir);
    wait_for(&socket);
    let mode = std::os::unix::fs::PermissionsExt::mode(
        &std::fs::metadata(&socket)
            .unwrap_or_else(|e| panic!("{e}"))
            .permissions(),
    );
    assert_eq!(mode & 0o777, 0o600, "the socket is owner-only");
    let mut client = Command::new(&python)
        .arg(repo_file("examples/engines/ase_emt.py"))
        .args([structure, &format!("unix:{name}")])
        .stdout(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start the client: {e}"));
    let over_socket = json(&server.wait_with_output().unwrap_or_else(|e| panic!("{e}")));
    // EXIT ends the client, and the socket file is gone.
    let status = client.wait().unwrap_or_else(|e| panic!("{e}"));
    assert!(status.success(), "the client ended with {status}");
    assert!(!socket.exists());
    let builtin = json(&curvhop(&[
        "relax",
        structure,
        "--potential",
        "emt",
        "--json",
    ]));
    let energy = |v: &serde_json::Value| v["energy"].as_f64().unwrap_or(f64::NAN);
    assert!(
        (energy(&over_socket) - energy(&builtin)).abs() < 1e-8,
        "{over_socket} vs {builtin}"
    );
    assert_eq!(over_socket["steps"], builtin["steps"]);
    assert_eq!(over_socket["evaluations"], builtin["evaluations"]);
    assert_eq!(over_socket["converged"], serde_json::Value::Bool(true));
}

/// A minimum as the search identifies it: energy (eV), then first step,
/// visits and fragments, from `minima.extxyz`.
type MinimumKey = (f64, String);

/// What happens to a search mid-run.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Disturb {
    None,
    /// The first client is killed with SIGKILL.
    Kill,
    /// curvhop gets SIGINT (Ctrl-C), then the run is resumed.
    Interrupt,
}

/// A 2-walker search over 2 clients that curvhop launches, disturbed mid-run. The run's minima,
/// each step's acceptance and minimum, and its summary.
fn search(
    label: &str,
    python: &Path,
    disturb: Disturb,
) -> (Vec<MinimumKey>, Vec<String>, serde_json::Value) {
    let dir = scratch(label);
    let name = unique(label);
    std::fs::copy(data("ch4_ag111_2x2x4.extxyz"), dir.join("ch4.extxyz"))
        .unwrap_or_else(|e| panic!("{e}"));
    let command = format!(
        "exec {} {} {} unix:{{name}}",
        python.display(),
        repo_file("examples/engines/ase_emt.py").display(),
        dir.join("ch4.extxyz").display()
    );
    let config = format!(
        "structure = \"ch4.extxyz\"\nseed = 5\n[potential]\nkind = \"ipi\"\naddress = \"unix:{name}\"\nclients = 2\ntimeout = 60.0\ncommand = \"{command}\"\n[search]\nsteps = 16\nwalkers = 2\ncheckpoint_steps = 1\nmolecules = [\"tag:0\"]\n[relax]\nfmax = 0.05\n[moves]\ncoords = \"cartesian\"\nstep_width = 0.3\n"
    );
    std::fs::write(dir.join("run.toml"), config).unwrap_or_else(|e| panic!("{e}"));
    let run = spawn_curvhop(
        &["search", "run.toml", "--out", "out", "--quiet", "--json"],
        &dir,
    );
    let deadline = Instant::now() + Duration::from_secs(60);
    let pid_of = |k: usize| loop {
        // A client's pid, from its first line in its log.
        let text = std::fs::read_to_string(dir.join(format!("ipi-clients/{name}/{k}/client.log")))
            .unwrap_or_default();
        if let Some(pid) = text
            .split_whitespace()
            .skip_while(|w| *w != "pid")
            .nth(1)
            .map(|w| w.trim_end_matches(','))
        {
            break pid.to_string();
        }
        assert!(Instant::now() < deadline, "client {k} never started");
        std::thread::sleep(Duration::from_millis(20));
    };
    let signal = |signal: &str, pid: &str| {
        let sent = Command::new("kill")
            .args([signal, pid])
            .status()
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(sent.success(), "kill {signal} {pid}");
    };
    let mut clients = Vec::new();
    if disturb != Disturb::None {
        clients = vec![pid_of(1), pid_of(2)];
        // Mid-run: once the start and the first round are logged (the log
        // is committed every round here), while later rounds compute.
        let log = dir.join("out/steps.jsonl");
        while std::fs::read_to_string(&log)
            .unwrap_or_default()
            .lines()
            .count()
            < 3
        {
            assert!(Instant::now() < deadline, "the search logged no steps");
            std::thread::sleep(Duration::from_millis(10));
        }
        match disturb {
            Disturb::Kill => signal("-KILL", &clients[0]),
            _ => signal("-INT", &run.id().to_string()),
        }
    }
    let mut output = run.wait_with_output().unwrap_or_else(|e| panic!("{e}"));
    if disturb == Disturb::Interrupt {
        // Stopped after its round, with EXIT to the clients (which end) and
        // the socket removed; --resume (with new clients) finishes the run.
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(output.status.success(), "{stderr}");
        assert!(
            stderr.contains("stopped after") && stderr.contains("--resume"),
            "{stderr}"
        );
        assert!(!Path::new(&format!("/tmp/ipi_{name}")).exists());
        for pid in &clients {
            let alive = Command::new("kill")
                .args(["-0", pid])
                .stderr(Stdio::null())
                .status()
                .is_ok_and(|s| s.success());
            assert!(!alive, "client {pid} still runs after the end");
        }
        let checkpoint: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join("out/checkpoint.json")).unwrap_or_default(),
        )
        .unwrap_or(serde_json::Value::Null);
        let done = checkpoint["steps_done"].as_u64().unwrap_or(0);
        assert!((1..16).contains(&done), "steps_done {done}");
        output = spawn_curvhop(
            &[
                "search", "run.toml", "--out", "out", "--resume", "--quiet", "--json",
            ],
            &dir,
        )
        .wait_with_output()
        .unwrap_or_else(|e| panic!("{e}"));
    }
    let summary = json(&output);
    let minima = curvhop_atoms::io::read_file(&dir.join("out/minima.extxyz"))
        .unwrap_or_else(|e| panic!("{e}"))
        .iter()
        .map(|m| {
            let info = |key: &str| format!("{key}={:?}", m.info.get(key));
            (
                m.energy().unwrap_or(f64::NAN),
                [info("first_step"), info("visits"), info("fragments")].join(" "),
            )
        })
        .collect();
    let steps = std::fs::read_to_string(dir.join("out/steps.jsonl"))
        .unwrap_or_default()
        .lines()
        .map(|line| {
            let step: serde_json::Value =
                serde_json::from_str(line).unwrap_or(serde_json::Value::Null);
            format!(
                "step {} accepted {} minimum {} new {} error {}",
                step["step"], step["accepted"], step["minimum"], step["new_minimum"], step["error"]
            )
        })
        .collect();
    assert!(!Path::new(&format!("/tmp/ipi_{name}")).exists());
    (minima, steps, summary)
}

#[test]
fn a_search_survives_a_client_killed_mid_run_with_the_same_minima() {
    let Some(python) = python() else { return };
    let (minima, steps, summary) = search("undisturbed", &python, Disturb::None);
    let (minima_killed, steps_killed, summary_killed) = search("killed", &python, Disturb::Kill);
    let engine = &summary_killed["engine"];
    assert_eq!(
        engine["launched"], 3,
        "the killed client was launched again: {engine}"
    );
    assert!(
        engine["requeues"].as_u64().unwrap_or(0) >= 1,
        "the dead client's evaluation was requeued: {engine}"
    );
    assert!(summary["engine"]["requeues"] == 0, "{}", summary["engine"]);
    // The same minima, step for step. Not bit for bit: ASE's EMT keeps a
    // neighbour list with a 0.3 Å skin between calls, so a client's answer
    // depends on what it computed before by ~1e-10 eV, and a relaxation
    // stops anywhere below fmax; such differences are far below what tells
    // minima apart.
    assert!(!minima.is_empty());
    assert_eq!(minima.len(), minima_killed.len());
    for (a, b) in minima.iter().zip(&minima_killed) {
        assert!((a.0 - b.0).abs() < 1e-4, "{a:?} vs {b:?}");
        assert_eq!(a.1, b.1);
    }
    assert_eq!(steps, steps_killed);
    assert_eq!(summary["unique_minima"], summary_killed["unique_minima"]);
    assert_eq!(summary["failed_steps"], 0);
    assert_eq!(summary_killed["failed_steps"], 0);
    // Both clients computed.
    let per_client: Vec<u64> = summary["engine"]["clients"]
        .as_array()
        .map(|c| c.iter().filter_map(|c| c["evaluations"].as_u64()).collect())
        .unwrap_or_default();
    assert_eq!(per_client.len(), 2);
    assert!(per_client.iter().all(|&n| n > 0), "{per_client:?}");
}

#[test]
fn ctrl_c_sends_exit_removes_the_socket_and_resume_finds_the_same_minima() {
    let Some(python) = python() else { return };
    let (minima, steps, _) = search("straight", &python, Disturb::None);
    let (minima_resumed, steps_resumed, summary) =
        search("interrupted", &python, Disturb::Interrupt);
    assert_eq!(summary["steps"], 16, "{summary}");
    assert_eq!(minima.len(), minima_resumed.len());
    for (a, b) in minima.iter().zip(&minima_resumed) {
        assert!((a.0 - b.0).abs() < 1e-4, "{a:?} vs {b:?}");
        assert_eq!(a.1, b.1);
    }
    assert_eq!(steps, steps_resumed);
}

#[test]
fn ipi_s_own_python_driver_is_a_client_too() {
    let Some(python) = python() else { return };
    let driver = python.with_file_name("i-pi-driver-py");
    if !driver.exists() {
        let reason = format!("no {}", driver.display());
        if std::env::var("CURVHOP_REQUIRE_ASE").is_ok_and(|v| v == "1") {
            panic!("CURVHOP_REQUIRE_ASE=1 but {reason}");
        }
        eprintln!("skipped: {reason}");
        return;
    }
    let structure = data("methane.extxyz");
    let name = unique("driver");
    let socket = PathBuf::from(format!("/tmp/ipi_{name}"));
    let dir = scratch("driver");
    let spec = format!("ipi:unix:{name}");
    let server = spawn_curvhop(
        &[
            "energy",
            structure.to_str().unwrap_or_default(),
            "--potential",
            &spec,
            "--json",
        ],
        &dir,
    );
    wait_for(&socket);
    let k = 1.3;
    let mut client = Command::new(&driver)
        .args(["-u", "-a", &name, "-m", "harmonic", "-o", &k.to_string()])
        .stdout(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start i-pi-driver-py: {e}"));
    let result = json(&server.wait_with_output().unwrap_or_else(|e| panic!("{e}")));
    let _ = client.wait();
    // The driver's harmonic model: E = ½ k Σ x² in atomic units.
    let (bohr, hartree) = (
        curvhop_potentials::ipi::BOHR,
        curvhop_potentials::ipi::HARTREE,
    );
    let atoms = curvhop_atoms::io::read_first(&structure).unwrap_or_else(|e| panic!("{e}"));
    let expected: f64 = 0.5
        * k
        * atoms
            .positions
            .iter()
            .flatten()
            .map(|x| (x / bohr).powi(2))
            .sum::<f64>()
        * hartree;
    let energy = result["energy"].as_f64().unwrap_or(f64::NAN);
    assert!(
        (energy - expected).abs() < 1e-9 * expected.abs(),
        "{energy} vs {expected}"
    );
    let forces = result["forces"].as_array().cloned().unwrap_or_default();
    let fx0 = forces[0][0].as_f64().unwrap_or(f64::NAN);
    let want = -k * atoms.positions[0][0] / bohr * hartree / bohr;
    assert!(
        (fx0 - want).abs() < 1e-9 * want.abs().max(1.0),
        "{fx0} vs {want}"
    );
}

/// An i-PI client in plain Python (no ASE): energy −1 Ha and zero forces.
/// Mode `hang`: its first launch in a directory hangs at its sixth
/// `GETFORCE`; later launches there (a marker file says so) answer every
/// time. Mode `garbage`: the first launch answers its sixth `GETFORCE`
/// with bytes that are no header and then sleeps without exiting. Mode
/// `warn`: it prints CP2K's warning before its sixth answer. Mode `die`:
/// the sixth geometry that any client in the directory of this script
/// gets (`evaluations.txt` there lists them) is doomed (`doomed.txt`):
/// every client that gets it appends its pid to `died.txt` there and
/// raises, as an engine whose SCC does not converge does.
const TEST_CLIENT: &str = r#"
import hashlib, os, socket, struct, sys, time
address, mode = sys.argv[1], sys.argv[2]
shared = os.path.dirname(os.path.abspath(__file__))
if address.startswith("/"):
    s = socket.socket(socket.AF_UNIX)
    s.connect(address)
else:
    host, port = address.rsplit(":", 1)
    s = socket.create_connection((host, int(port)))
def receive(n):
    data = b""
    while len(data) < n:
        chunk = s.recv(n - len(data))
        if not chunk:
            sys.exit(0)
        data += chunk
    return data
first = not os.path.exists("launched-before")
open("launched-before", "w").close()
hang = mode == "hang" and first
garbage = mode == "garbage" and first
have, n, answered = False, 0, 0
while True:
    header = receive(12).strip()
    if header == b"STATUS":
        s.sendall((b"HAVEDATA" if have else b"READY").ljust(12))
    elif header == b"POSDATA":
        receive(8 * 18)
        n = struct.unpack("<i", receive(4))[0]
        positions = receive(8 * 3 * n)
        have = True
        if mode == "die":
            key = hashlib.sha1(positions).hexdigest()
            with open(os.path.join(shared, "evaluations.txt"), "a") as f:
                f.write(key + "\n")
            with open(os.path.join(shared, "evaluations.txt")) as f:
                count = len(f.readlines())
            doomed = os.path.join(shared, "doomed.txt")
            if count == 6 and not os.path.exists(doomed):
                with open(doomed, "w") as f:
                    f.write(key)
            if os.path.exists(doomed) and open(doomed).read() == key:
                with open(os.path.join(shared, "died.txt"), "a") as f:
                    f.write(f"{os.getpid()}\n")
                raise RuntimeError("SCC did not converge in 100 iterations")
    elif header == b"GETFORCE":
        answered += 1
        if hang and answered == 6:
            time.sleep(3600)
        if garbage and answered == 6:
            s.sendall(bytes(range(200, 212)))
            time.sleep(3600)
        if mode == "warn" and answered == 6:
            print(" *** WARNING in qs_scf.F:601 :: SCF run NOT converged ***", flush=True)
        s.sendall(b"FORCEREADY".ljust(12) + struct.pack("<di", -1.0, n)
                  + bytes(8 * 3 * n) + bytes(72) + struct.pack("<i", 0))
        have = False
    elif header == b"EXIT":
        break
"#;

/// A 12-step CH4 search over `clients` launched [`TEST_CLIENT`]s in
/// `mode` (`target`: their address argument), with `potential` added to
/// the `[potential]` table, in a fresh scratch directory: the summary, the
/// lines of `steps.jsonl` and the directory.
fn launched_client_search(
    python: &Path,
    label: &str,
    clients: usize,
    (address, target): (&str, &str),
    mode: &str,
    potential: &str,
) -> (serde_json::Value, Vec<String>, PathBuf) {
    let dir = scratch(label);
    let address = address.replace("{name}", &unique(label));
    std::fs::copy(data("methane.extxyz"), dir.join("ch4.extxyz")).unwrap_or_else(|e| panic!("{e}"));
    std::fs::write(dir.join("client.py"), TEST_CLIENT).unwrap_or_else(|e| panic!("{e}"));
    let command = format!(
        "exec {} {} {target} {mode}",
        python.display(),
        dir.join("client.py").display()
    );
    let config = format!(
        "structure = \"ch4.extxyz\"\nseed = 3\n[potential]\nkind = \"ipi\"\naddress = \"{address}\"\nclients = {clients}\ncommand = \"{command}\"\n{potential}[search]\nsteps = 12\n[moves]\ncoords = \"cartesian\"\nstep_width = 0.2\n"
    );
    std::fs::write(dir.join("run.toml"), config).unwrap_or_else(|e| panic!("{e}"));
    let output = spawn_curvhop(
        &["search", "run.toml", "--out", "out", "--quiet", "--json"],
        &dir,
    )
    .wait_with_output()
    .unwrap_or_else(|e| panic!("{e}"));
    let summary = json(&output);
    assert_eq!(summary["steps"], 12, "{label}: {summary}");
    let steps = std::fs::read_to_string(dir.join("out/steps.jsonl"))
        .unwrap_or_default()
        .lines()
        .map(String::from)
        .collect();
    (summary, steps, dir)
}

/// A launched client that hangs is killed after `timeout` and launched
/// again; the evaluation's step fails with the reason and the search goes
/// on with the new client (over a Unix socket and over TCP, where the
/// client's process is found from the connection in `/proc`).
#[test]
fn a_hung_launched_client_is_killed_and_launched_again() {
    let Some(python) = python() else { return };
    for (label, address, target) in [
        ("hang-unix", "unix:{name}", "{address}"),
        ("hang-tcp", "tcp:0", "{address}:{port}"),
    ] {
        let (summary, steps, _) = launched_client_search(
            &python,
            label,
            1,
            (address, target),
            "hang",
            "timeout = 2.0\n",
        );
        let failed: Vec<&String> = steps.iter().filter(|l| l.contains("killed")).collect();
        let engine = &summary["engine"];
        assert_eq!(engine["launched"], 2, "{label}: {engine}");
        assert_eq!(engine["hung_killed"], 1, "{label}: {engine}");
        assert_eq!(engine["timeouts"], 1, "{label}: {engine}");
        assert_eq!(summary["failed_steps"], 1, "{label}: {summary}");
        assert_eq!(failed.len(), 1, "{label}: {failed:?}");
        assert!(
            failed[0].contains("within the timeout of 2 s"),
            "{}",
            failed[0]
        );
    }
}

/// With `error_pattern`, an evaluation after which a launched client's log
/// shows the pattern (here CP2K's silent SCF failure) fails, and only that
/// step; the search goes on with the same client. Without the pattern the
/// same client's answers all count.
#[test]
fn an_error_pattern_in_a_launched_client_s_log_fails_that_evaluation() {
    let Some(python) = python() else { return };
    let warning = "SCF run NOT converged";
    let search = |label: &str, potential: &str| {
        let (summary, steps, _) = launched_client_search(
            &python,
            label,
            1,
            ("unix:{name}", "{address}"),
            "warn",
            potential,
        );
        let failed: Vec<String> = steps.into_iter().filter(|l| l.contains(warning)).collect();
        (summary, failed)
    };
    let (summary, failed) = search("pattern", &format!("error_pattern = \"{warning}\"\n"));
    let engine = &summary["engine"];
    assert_eq!(engine["flagged"], 1, "{engine}");
    assert_eq!(engine["launched"], 1, "{engine}");
    assert_eq!(summary["failed_steps"], 1, "{summary}");
    assert_eq!(failed.len(), 1, "{failed:?}");
    assert!(failed[0].contains("client.log"), "{}", failed[0]);
    let (summary, failed) = search("no-pattern", "");
    assert_eq!(summary["failed_steps"], 0, "{summary}");
    assert_eq!(summary["engine"]["flagged"], 0, "{}", summary["engine"]);
    assert!(failed.is_empty(), "{failed:?}");
}

/// A geometry that a launched client dies on (a Python exception, as an
/// SCC that does not converge raises) is retried once, on the other client
/// when there are two and on the relaunched one when there is one; when
/// that one dies too, the step fails with the exception's text and the
/// search goes on with the relaunched clients.
#[test]
fn a_geometry_launched_clients_die_on_is_tried_twice_and_fails_with_their_exception() {
    let Some(python) = python() else { return };
    for clients in [1, 2] {
        let label = format!("die-{clients}");
        let started = Instant::now();
        let (summary, steps, dir) = launched_client_search(
            &python,
            &label,
            clients,
            ("unix:{name}", "{address}"),
            "die",
            "timeout = 5.0\n",
        );
        let died: Vec<String> = std::fs::read_to_string(dir.join("died.txt"))
            .unwrap_or_default()
            .lines()
            .map(String::from)
            .collect();
        assert_eq!(
            died.len(),
            2,
            "{label}: attempts at the doomed geometry {died:?}"
        );
        assert_ne!(died[0], died[1], "{label}: two processes");
        let failed: Vec<&String> = steps
            .iter()
            .filter(|l| l.contains("\"error\":\""))
            .collect();
        assert_eq!(summary["failed_steps"], 1, "{label}: {summary}");
        assert_eq!(failed.len(), 1, "{label}: {failed:?}");
        let exception = "RuntimeError: SCC did not converge in 100 iterations";
        assert!(failed[0].contains(exception), "{label}: {}", failed[0]);
        // Which of two clients gets the doomed geometry first varies.
        let deaths: &[&str] = if clients == 1 {
            &["launched client 1 died on this geometry twice"]
        } else {
            &[
                "launched client 1 and launched client 2 both died on this geometry",
                "launched client 2 and launched client 1 both died on this geometry",
            ]
        };
        assert!(
            deaths.iter().any(|d| failed[0].contains(d)),
            "{label}: {}",
            failed[0]
        );
        let engine = &summary["engine"];
        assert_eq!(engine["died_twice"], 1, "{label}: {engine}");
        assert_eq!(engine["requeues"], 1, "{label}: {engine}");
        // The dead clients were launched again and the later steps
        // computed; with two clients the other one may carry the search to
        // its end before the second dead one is started again.
        let launched = engine["launched"].as_u64().unwrap_or(0);
        let expected = clients as u64;
        assert!(
            (expected + 1..=expected + 2).contains(&launched),
            "{label}: {engine}"
        );
        // A guard against a hang, not a speed target.
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "{label}: {:?}",
            started.elapsed()
        );
    }
}

/// A launched client that answers with garbage and lives on is ended
/// after the grace and launched again, and the evaluation's retry on the
/// new one succeeds: no step fails.
#[test]
fn a_launched_client_sending_garbage_is_ended_and_its_evaluation_retried() {
    let Some(python) = python() else { return };
    let (summary, _, _) = launched_client_search(
        &python,
        "garbage",
        1,
        ("unix:{name}", "{address}"),
        "garbage",
        "timeout = 20.0\n",
    );
    let engine = &summary["engine"];
    assert_eq!(summary["failed_steps"], 0, "{summary}");
    assert_eq!(engine["broken_killed"], 1, "{engine}");
    assert_eq!(engine["launched"], 2, "{engine}");
    assert_eq!(engine["requeues"], 1, "{engine}");
    assert_eq!(engine["died_twice"], 0, "{engine}");
}
