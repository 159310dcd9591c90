//! The i-PI server against mock clients written here from the protocol:
//! every header, NEEDINIT never / once / every step, extras, units and the
//! cell layout, malformed clients (requeued, never trusted), a geometry
//! two clients die on (tried twice, then failed), timeouts, no
//! client, EXIT and the socket file at the end, TCP.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use atoms::{Cell, Structure};
use curvhop_potentials::ipi::{BOHR, HARTREE, IpiOptions, IpiServer};
use curvhop_potentials::{Potential, PotentialError};

/// A socket name unique to this test process and call.
fn unique(label: &str) -> String {
    static N: AtomicUsize = AtomicUsize::new(0);
    format!(
        "curvhop-test-{}-{label}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

fn options(name: &str, timeout: f64) -> IpiOptions {
    IpiOptions {
        timeout,
        ..IpiOptions::new(format!("unix:{name}"))
    }
}

fn socket_path(name: &str) -> PathBuf {
    PathBuf::from(format!("/tmp/ipi_{name}"))
}

fn water() -> Structure {
    Structure::new(
        vec![8, 1, 1],
        vec![[0.0, 0.0, 0.1], [0.0, 0.76, -0.47], [0.0, -0.76, -0.47]],
    )
}

/// When a mock client asks for INIT.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Init {
    /// Never (CP2K).
    Never,
    /// Once, after connecting (i-PI's driver).
    Once,
    /// Before every step (QE 6.7).
    Always,
}

/// How a mock client misbehaves, if it does.
#[derive(Clone, Debug, PartialEq)]
enum Fault {
    None,
    /// Forces for one atom too many.
    WrongCount,
    /// A negative extra length.
    NegativeExtra,
    /// An extra length of 2³¹ − 1.
    HugeExtra,
    /// Random bytes instead of a header in answer to STATUS.
    Garbage,
    /// A valid header that is not the expected one (HAVEDATA before positions).
    WrongHeader,
    /// Closes the connection in the middle of FORCEREADY.
    CloseMidway,
    /// Reads the positions and never answers.
    Hang,
}

/// What a mock client saw.
#[derive(Debug, Default)]
struct Seen {
    cells: Vec<[f64; 9]>,
    inverses: Vec<[f64; 9]>,
    positions: Vec<Vec<f64>>,
    inits: Vec<(i32, Vec<u8>)>,
    exit: bool,
}

/// The mock's energy: harmonic, E = ½ k Σ x² in atomic units.
const K: f64 = 0.3;

fn read_header(stream: &mut impl Read) -> Option<String> {
    let mut h = [0u8; 12];
    stream.read_exact(&mut h).ok()?;
    Some(String::from_utf8_lossy(&h).trim_end().to_string())
}

fn header(name: &str) -> Vec<u8> {
    format!("{name:<12}").into_bytes()
}

fn f64s(stream: &mut impl Read, n: usize) -> Option<Vec<f64>> {
    let mut bytes = vec![0u8; 8 * n];
    stream.read_exact(&mut bytes).ok()?;
    Some(
        bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap_or_default()))
            .collect(),
    )
}

fn i32_(stream: &mut impl Read) -> Option<i32> {
    let mut bytes = [0u8; 4];
    stream.read_exact(&mut bytes).ok()?;
    Some(i32::from_le_bytes(bytes))
}

/// Serve as an i-PI client until EXIT, EOF or the fault.
fn serve(mut stream: impl Read + Write, init: Init, fault: Fault, extras: Vec<u8>) -> Seen {
    let mut seen = Seen::default();
    let mut state = if init == Init::Never {
        "READY"
    } else {
        "NEEDINIT"
    };
    let mut positions: Vec<f64> = Vec::new();
    loop {
        let Some(message) = read_header(&mut stream) else {
            return seen;
        };
        match message.as_str() {
            "STATUS" => {
                if fault == Fault::Garbage {
                    let _ = stream.write_all(&[0xff, 0x00, 0x13, 0x37, 1, 2, 3, 4, 5, 6, 7, 8]);
                    return seen;
                }
                if fault == Fault::WrongHeader && state == "READY" {
                    let _ = stream.write_all(&header("HAVEDATA"));
                    return seen;
                }
                if stream.write_all(&header(state)).is_err() {
                    return seen;
                }
            }
            "INIT" => {
                let (Some(bead), Some(length)) = (i32_(&mut stream), i32_(&mut stream)) else {
                    return seen;
                };
                let mut bytes = vec![0u8; length.max(0) as usize];
                if stream.read_exact(&mut bytes).is_err() {
                    return seen;
                }
                seen.inits.push((bead, bytes));
                state = "READY";
            }
            "POSDATA" => {
                let (Some(cell), Some(inverse), Some(n)) = (
                    f64s(&mut stream, 9),
                    f64s(&mut stream, 9),
                    i32_(&mut stream),
                ) else {
                    return seen;
                };
                let Some(x) = f64s(&mut stream, 3 * n as usize) else {
                    return seen;
                };
                seen.cells.push(cell.try_into().unwrap_or_default());
                seen.inverses.push(inverse.try_into().unwrap_or_default());
                seen.positions.push(x.clone());
                positions = x;
                if fault == Fault::Hang {
                    std::thread::sleep(Duration::from_secs(5));
                    return seen;
                }
                state = "HAVEDATA";
            }
            "GETFORCE" => {
                let n = positions.len() / 3;
                let energy: f64 = 0.5 * K * positions.iter().map(|x| x * x).sum::<f64>();
                let mut out = header("FORCEREADY");
                out.extend_from_slice(&energy.to_le_bytes());
                let count = if fault == Fault::WrongCount { n + 1 } else { n };
                out.extend_from_slice(&(count as i32).to_le_bytes());
                for x in &positions {
                    out.extend_from_slice(&(-K * x).to_le_bytes());
                }
                if fault == Fault::WrongCount {
                    out.extend_from_slice(&[0u8; 24]);
                }
                if fault == Fault::CloseMidway {
                    let _ = stream.write_all(&out[..out.len() / 2]);
                    return seen;
                }
                out.extend_from_slice(&[0u8; 72]);
                let length: i32 = match fault {
                    Fault::NegativeExtra => -5,
                    Fault::HugeExtra => i32::MAX,
                    _ => extras.len() as i32,
                };
                out.extend_from_slice(&length.to_le_bytes());
                out.extend_from_slice(&extras);
                if stream.write_all(&out).is_err() {
                    return seen;
                }
                state = if init == Init::Always {
                    "NEEDINIT"
                } else {
                    "READY"
                };
            }
            "EXIT" => {
                seen.exit = true;
                return seen;
            }
            _ => return seen,
        }
    }
}

/// A mock client on the Unix socket `name`, connecting once the server listens.
fn client(name: &str, init: Init, fault: Fault, extras: Vec<u8>) -> JoinHandle<Seen> {
    let path = socket_path(name);
    std::thread::spawn(move || {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            match UnixStream::connect(&path) {
                Ok(stream) => return serve(stream, init, fault, extras),
                Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(5)),
                Err(error) => panic!("cannot connect to {}: {error}", path.display()),
            }
        }
    })
}

/// Expected energy (eV) and forces (eV/Å) of the mock for `structure`.
fn expected(structure: &Structure) -> (f64, Vec<[f64; 3]>) {
    let energy = 0.5
        * K
        * structure
            .positions
            .iter()
            .flatten()
            .map(|x| (x / BOHR).powi(2))
            .sum::<f64>()
        * HARTREE;
    let forces = structure
        .positions
        .iter()
        .map(|p| p.map(|x| -K * x / BOHR * HARTREE / BOHR))
        .collect();
    (energy, forces)
}

fn evaluate(
    server: &IpiServer,
    structure: &Structure,
) -> Result<(f64, Vec<[f64; 3]>), PotentialError> {
    let mut forces = vec![[0.0; 3]; structure.len()];
    let energy = server.energy_forces(structure, &mut forces)?;
    Ok((energy, forces))
}

fn assert_mock_result(result: (f64, Vec<[f64; 3]>), structure: &Structure) {
    let (energy, forces) = result;
    let (e, f) = expected(structure);
    assert!(
        (energy - e).abs() <= 1e-12 * e.abs().max(1.0),
        "{energy} vs {e}"
    );
    for (a, b) in forces.iter().zip(&f) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() <= 1e-12 * b[k].abs().max(1.0));
        }
    }
}

#[test]
fn units_cell_layout_and_needinit_once() {
    let name = unique("units");
    let mut slab = water();
    slab.cell = Some(Cell::new([
        [5.0, 0.0, 0.0],
        [2.5, 4.33, 0.0],
        [0.3, 0.2, 12.0],
    ]));
    slab.pbc = [true, true, false];
    let server = IpiServer::new(
        &IpiOptions {
            init: "hello engine".into(),
            ..options(&name, 10.0)
        },
        &slab,
    )
    .expect("server");
    let mock = client(&name, Init::Once, Fault::None, vec![0]);
    for step in 0..3 {
        let mut s = slab.clone();
        s.positions[1][0] += 0.01 * step as f64;
        assert_mock_result(evaluate(&server, &s).expect("evaluation"), &s);
    }
    drop(server);
    let seen = mock.join().expect("mock");
    assert!(seen.exit, "the client was sent EXIT");
    assert_eq!(seen.inits, vec![(0, b"hello engine".to_vec())]);
    assert_eq!(seen.cells.len(), 3);
    // Lattice vectors as columns, row-major, in Bohr: ASE's cell.T / Bohr.
    let v = slab.cell.as_ref().map(|c| *c.vectors()).unwrap_or_default();
    let cell = seen.cells[0];
    for i in 0..3 {
        for j in 0..3 {
            assert!((cell[3 * i + j] - v[j][i] / BOHR).abs() < 1e-12);
        }
    }
    // The inverse of that matrix, row-major.
    let inverse = seen.inverses[0];
    for i in 0..3 {
        for j in 0..3 {
            let product: f64 = (0..3).map(|k| cell[3 * i + k] * inverse[3 * k + j]).sum();
            let identity = if i == j { 1.0 } else { 0.0 };
            assert!(
                (product - identity).abs() < 1e-12,
                "h·h⁻¹ [{i}][{j}] = {product}"
            );
        }
    }
    assert!((seen.positions[0][4] - 0.76 / BOHR).abs() < 1e-12);
    assert!(
        !socket_path(&name).exists(),
        "the socket file is removed at the end"
    );
}

#[test]
fn needinit_never_and_every_step_and_extras() {
    for (init, extras) in [
        (Init::Never, Vec::new()),
        (Init::Always, b"{\"dipole\": [0, 0, 1]}".to_vec()),
    ] {
        let name = unique("init");
        let structure = water();
        let server = IpiServer::new(&options(&name, 10.0), &structure).expect("server");
        let mock = client(&name, init, Fault::None, extras);
        for _ in 0..4 {
            assert_mock_result(
                evaluate(&server, &structure).expect("evaluation"),
                &structure,
            );
        }
        let statistics = server.statistics();
        assert_eq!(statistics.evaluations, 4);
        assert_eq!(statistics.clients[0].evaluations, 4);
        drop(server);
        let seen = mock.join().expect("mock");
        assert!(seen.exit);
        let expected_inits = if init == Init::Always { 4 } else { 0 };
        assert_eq!(seen.inits.len(), expected_inits, "{init:?}");
        // Without a cell: the cube of the module docs, the same every time.
        let edge = 1.52 + 2.0 * curvhop_potentials::ipi::VACUUM;
        assert!((seen.cells[0][0] - edge / BOHR).abs() < 1e-12);
        assert!(seen.cells.iter().all(|c| c == &seen.cells[0]));
    }
}

#[test]
fn socket_is_owner_only_and_stale_sockets_are_replaced() {
    let name = unique("mode");
    let path = socket_path(&name);
    // A stale socket: bound, then its listener gone.
    drop(std::os::unix::net::UnixListener::bind(&path).expect("stale socket"));
    assert!(path.exists());
    let server =
        IpiServer::new(&options(&name, 10.0), &water()).expect("server over a stale socket");
    let mode = std::fs::metadata(&path)
        .expect("socket")
        .permissions()
        .mode();
    assert_eq!(mode & 0o777, 0o600, "mode {mode:o}");
    // It was bound owner-only in a private directory and renamed into
    // place: the directory is gone, and the socket listens under its name.
    // (Other tests of this process bind servers at the same time: look
    // until there is a moment without any staging directory.)
    let staging = format!(".curvhop-{}-", std::process::id());
    let staged = || -> Vec<PathBuf> {
        std::fs::read_dir(path.parent().expect("parent"))
            .expect("socket directory")
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&staging))
            .map(|e| e.path())
            .collect()
    };
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(2);
    while !staged().is_empty() && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert!(
        staged().is_empty(),
        "staging directories left: {:?}",
        staged()
    );
    std::os::unix::net::UnixStream::connect(&path).expect("the renamed socket listens");
    // A second server on a live socket is refused, the first keeps it.
    let error = IpiServer::new(&options(&name, 10.0), &water()).expect_err("in use");
    assert!(error.to_string().contains("in use"), "{error}");
    drop(server);
    assert!(!path.exists());
    // A file that is not a socket is never removed.
    let name = unique("file");
    let path = socket_path(&name);
    std::fs::write(&path, "keep me").expect("file");
    let error = IpiServer::new(&options(&name, 10.0), &water()).expect_err("not a socket");
    assert!(error.to_string().contains("not a socket"), "{error}");
    assert_eq!(
        std::fs::read_to_string(&path).ok().as_deref(),
        Some("keep me")
    );
    let _ = std::fs::remove_file(&path);
}

#[test]
fn malformed_clients_are_dropped_and_their_evaluation_requeued() {
    for fault in [
        Fault::WrongCount,
        Fault::NegativeExtra,
        Fault::HugeExtra,
        Fault::Garbage,
        Fault::WrongHeader,
        Fault::CloseMidway,
    ] {
        let name = unique("bad");
        let structure = water();
        let server = IpiServer::new(&options(&name, 10.0), &structure).expect("server");
        let bad = client(&name, Init::Never, fault.clone(), Vec::new());
        assert!(server.wait_for_clients(1, Duration::from_secs(10)));
        let good = client(&name, Init::Never, Fault::None, vec![0]);
        assert!(server.wait_for_clients(2, Duration::from_secs(10)));
        // Whichever client takes it first, the answer is the good one's.
        for _ in 0..3 {
            assert_mock_result(
                evaluate(&server, &structure).expect("evaluation"),
                &structure,
            );
        }
        let statistics = server.statistics();
        assert_eq!(statistics.requeues, 1, "{fault:?}: {statistics:?}");
        assert_eq!(statistics.clients_connected, 1, "{fault:?}");
        let dropped = statistics
            .clients
            .iter()
            .find(|c| !c.connected)
            .and_then(|c| c.dropped.clone())
            .unwrap_or_default();
        assert!(!dropped.is_empty(), "{fault:?}");
        drop(server);
        bad.join().expect("bad mock");
        assert!(good.join().expect("good mock").exit);
    }
}

/// A server for [`water`] and mock clients with `faults`, connected one
/// after another in that order (the server hands work to the longest idle
/// first).
fn server_with_clients(label: &str, faults: &[Fault]) -> (IpiServer, Vec<JoinHandle<Seen>>) {
    let name = unique(label);
    let server = IpiServer::new(&options(&name, 10.0), &water()).expect("server");
    let mocks = faults
        .iter()
        .enumerate()
        .map(|(k, fault)| {
            let extras = if *fault == Fault::None {
                vec![0]
            } else {
                Vec::new()
            };
            let mock = client(&name, Init::Never, fault.clone(), extras);
            assert!(server.wait_for_clients(k + 1, Duration::from_secs(10)));
            mock
        })
        .collect();
    (server, mocks)
}

#[test]
fn an_evaluation_two_clients_die_on_fails_and_is_not_handed_out_again() {
    let structure = water();
    let (server, mocks) = server_with_clients(
        "twice",
        &[Fault::CloseMidway, Fault::CloseMidway, Fault::None],
    );
    match evaluate(&server, &structure) {
        Err(PotentialError::Engine { message, .. }) => {
            assert!(
                message.contains("client 1 and client 2 both died on this geometry"),
                "{message}"
            );
            assert!(
                message.contains("connection closed at FORCEREADY"),
                "{message}"
            );
        }
        other => panic!("expected the evaluation to fail, got {other:?}"),
    }
    let statistics = server.statistics();
    assert_eq!(statistics.requeues, 1, "{statistics:?}");
    assert_eq!(statistics.died_twice, 1, "{statistics:?}");
    assert_eq!(statistics.clients_connected, 1, "{statistics:?}");
    // The healthy third client never saw that geometry, and serves the next.
    assert_mock_result(evaluate(&server, &structure).expect("next"), &structure);
    assert_eq!(server.statistics().clients[2].evaluations, 1);
    drop(server);
    let seen: Vec<Seen> = mocks.into_iter().map(|m| m.join().expect("mock")).collect();
    assert_eq!(seen[2].positions.len(), 1);
    assert!(seen[2].exit);
}

#[test]
fn clients_broken_before_the_positions_reach_them_are_not_attempts() {
    let structure = water();
    // Garbage or a wrong header in answer to STATUS: the geometry was never
    // sent to those two.
    let (server, mocks) = server_with_clients(
        "stale",
        &[
            Fault::Garbage,
            Fault::CloseMidway,
            Fault::WrongHeader,
            Fault::None,
        ],
    );
    assert_mock_result(
        evaluate(&server, &structure).expect("fourth client"),
        &structure,
    );
    let statistics = server.statistics();
    assert_eq!(statistics.requeues, 3, "{statistics:?}");
    assert_eq!(statistics.died_twice, 0, "{statistics:?}");
    drop(server);
    for mock in mocks {
        mock.join().expect("mock");
    }
}

#[test]
fn a_hung_client_times_out_and_the_evaluation_fails_with_the_reason() {
    let name = unique("hang");
    let structure = water();
    let server = IpiServer::new(&options(&name, 0.5), &structure).expect("server");
    let _mock = client(&name, Init::Never, Fault::Hang, Vec::new());
    assert!(server.wait_for_clients(1, Duration::from_secs(10)));
    let started = Instant::now();
    match evaluate(&server, &structure) {
        Err(PotentialError::Engine { message, .. }) => {
            assert!(message.contains("timeout of 0.5 s"), "{message}");
        }
        other => panic!("expected a timeout, got {other:?}"),
    }
    assert!(started.elapsed() < Duration::from_secs(4));
    assert_eq!(server.statistics().timeouts, 1);
    assert_eq!(server.statistics().clients_connected, 0);
}

#[test]
fn no_client_at_all_is_no_client_with_what_to_start() {
    let name = unique("none");
    let server = IpiServer::new(&options(&name, 0.3), &water()).expect("server");
    match evaluate(&server, &water()) {
        Err(error @ PotentialError::NoClient { .. }) => {
            assert!(error.stops_run());
            let text = error.to_string();
            assert!(text.contains(&format!("unixsocket=\"{name}\"")), "{text}");
        }
        other => panic!("expected NoClient, got {other:?}"),
    }
}

#[test]
fn a_client_that_dies_is_replaced_by_one_that_connects_later() {
    let name = unique("later");
    let structure = water();
    let server = IpiServer::new(&options(&name, 10.0), &structure).expect("server");
    let bad = client(&name, Init::Never, Fault::CloseMidway, Vec::new());
    assert!(server.wait_for_clients(1, Duration::from_secs(10)));
    let late = {
        let name = name.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(300));
            client(&name, Init::Once, Fault::None, vec![0])
                .join()
                .expect("late mock")
        })
    };
    assert_mock_result(evaluate(&server, &structure).expect("requeued"), &structure);
    let statistics = server.statistics();
    assert_eq!((statistics.requeues, statistics.connections), (1, 2));
    drop(server);
    bad.join().expect("bad");
    assert!(late.join().expect("late").exit);
}

#[test]
fn tcp_and_concurrent_walkers_use_every_client() {
    let structure = water();
    let server = IpiServer::new(&IpiOptions::new("tcp:0"), &structure).expect("server");
    let port = server.local_addr().map(|a| a.port()).unwrap_or_default();
    assert_ne!(port, 0);
    let mocks: Vec<_> = (0..2)
        .map(|_| {
            std::thread::spawn(move || {
                let stream = TcpStream::connect(("127.0.0.1", port)).expect("connect");
                serve(stream, Init::Once, Fault::None, vec![0])
            })
        })
        .collect();
    assert!(server.wait_for_clients(2, Duration::from_secs(10)));
    std::thread::scope(|scope| {
        for w in 0..2 {
            let server = &server;
            let structure = &structure;
            scope.spawn(move || {
                for step in 0..20 {
                    let mut s = structure.clone();
                    s.positions[0][2] += 0.001 * (step + 100 * w) as f64;
                    assert_mock_result(evaluate(server, &s).expect("evaluation"), &s);
                }
            });
        }
    });
    let statistics = server.statistics();
    assert_eq!(statistics.evaluations, 40);
    assert_eq!(
        statistics
            .clients
            .iter()
            .map(|c| c.evaluations)
            .sum::<u64>(),
        40
    );
    drop(server);
    for mock in mocks {
        assert!(mock.join().expect("mock").exit);
    }
}

#[test]
fn spec_and_config_parse() {
    use curvhop_potentials::PotentialConfig;
    match PotentialConfig::from_spec("ipi:unix:abc") {
        Ok(PotentialConfig::Ipi(options)) => assert_eq!(options.address, "unix:abc"),
        other => panic!("{other:?}"),
    }
    assert!(PotentialConfig::from_spec("ipi").is_err());
    assert!(PotentialConfig::from_spec("ipi:udp:1").is_err());
    assert!(PotentialConfig::from_spec("ipi:tcp:70000").is_err());
    assert!(PotentialConfig::from_spec("ipi:unix:a/b").is_err());
    let config: PotentialConfig = toml::from_str(
        "kind = \"ipi\"\naddress = \"tcp:localhost:31415\"\nclients = 2\ntimeout = 30.0\ninit = \"x\"\n",
    )
    .expect("config");
    match config {
        PotentialConfig::Ipi(options) => {
            assert_eq!((options.clients, options.timeout), (2, 30.0));
        }
        other => panic!("{other:?}"),
    }
    let error =
        toml::from_str::<PotentialConfig>("kind = \"ipi\"\naddress = \"unix:x\"\nclient = 2\n")
            .expect_err("misspelt key");
    assert!(error.to_string().contains("client"), "{error}");
}

#[test]
fn an_error_pattern_needs_launched_clients_and_some_text() {
    let name = unique("pattern");
    let error = IpiServer::new(
        &IpiOptions {
            error_pattern: Some("SCF run NOT converged".into()),
            ..options(&name, 10.0)
        },
        &water(),
    )
    .expect_err("no command");
    assert!(error.to_string().contains("error_pattern"), "{error}");
    assert!(error.to_string().contains("command"), "{error}");
    let error = IpiServer::new(
        &IpiOptions {
            error_pattern: Some(String::new()),
            command: Some("true".into()),
            ..options(&name, 10.0)
        },
        &water(),
    )
    .expect_err("empty pattern");
    assert!(error.to_string().contains("is empty"), "{error}");
    assert!(!socket_path(&name).exists());
}
