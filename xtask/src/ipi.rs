//! The i-PI server's round trip per evaluation, over Unix and TCP sockets,
//! for 21 and 189 atoms: with a trivial client written here (answers zeros
//! at once, so the time is the protocol's and the server's alone) and with
//! ASE's `SocketClient` around a calculator that returns zeros.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use atoms::{Cell, Structure};
use potentials::Potential;
use potentials::ipi::{IpiOptions, IpiServer};

use crate::bench::{Row, median_seconds, peer_python, project_root};

/// The (2×2) four-layer CH4/Ag(111) slab (21 atoms) or its 3×3 repeat (189).
fn slab(repeat: usize) -> Result<Structure> {
    let base = atoms::io::read_first(&project_root().join("tests/data/ch4_ag111_2x2x4.extxyz"))?;
    let cell = base.cell.as_ref().context("the slab has a cell")?.vectors();
    let mut numbers = Vec::new();
    let mut positions = Vec::new();
    for i in 0..repeat {
        for j in 0..repeat {
            for (z, p) in base.numbers.iter().zip(&base.positions) {
                numbers.push(*z);
                positions
                    .push([0, 1, 2].map(|k| p[k] + i as f64 * cell[0][k] + j as f64 * cell[1][k]));
            }
        }
    }
    let r = repeat as f64;
    let vectors = [cell[0].map(|x| x * r), cell[1].map(|x| x * r), cell[2]];
    Ok(Structure::new(numbers, positions).with_cell(Cell::new(vectors), base.pbc))
}

fn read_exact(stream: &mut impl Read, n: usize) -> std::io::Result<Vec<u8>> {
    let mut buffer = vec![0u8; n];
    stream.read_exact(&mut buffer)?;
    Ok(buffer)
}

/// A client that answers every evaluation with zeros, until EXIT or EOF.
fn trivial_client(mut stream: impl Read + Write) -> std::io::Result<()> {
    let mut state: &[u8] = b"READY";
    let mut n = 0usize;
    loop {
        let header = read_exact(&mut stream, 12)?;
        let header = String::from_utf8_lossy(&header).trim_end().to_string();
        match header.as_str() {
            "STATUS" => stream.write_all(&potentials::ipi::header(state))?,
            "POSDATA" => {
                let head = read_exact(&mut stream, 18 * 8 + 4)?;
                n = i32::from_le_bytes(head[144..148].try_into().unwrap_or_default()) as usize;
                read_exact(&mut stream, 24 * n)?;
                state = b"HAVEDATA";
            }
            "GETFORCE" => {
                let mut out = potentials::ipi::header(b"FORCEREADY").to_vec();
                out.extend_from_slice(&0f64.to_le_bytes());
                out.extend_from_slice(&(n as i32).to_le_bytes());
                out.extend(std::iter::repeat_n(0u8, 24 * n + 72));
                out.extend_from_slice(&1i32.to_le_bytes());
                out.push(0);
                stream.write_all(&out)?;
                state = b"READY";
            }
            _ => return Ok(()),
        }
    }
}

/// Median seconds per evaluation on `server`, after a few to warm up.
fn per_evaluation(server: &IpiServer, structure: &Structure) -> Result<f64> {
    let mut forces = vec![[0.0; 3]; structure.len()];
    for _ in 0..20 {
        server.energy_forces(structure, &mut forces)?;
    }
    let mut failure = None;
    let seconds = median_seconds(1.0, || {
        if let Err(error) = server.energy_forces(structure, &mut forces) {
            failure = Some(error);
        }
    });
    match failure {
        Some(error) => bail!("evaluation failed: {error}"),
        None => Ok(seconds),
    }
}

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Time `structure` over `address` with the trivial client and with ASE's.
fn measure(structure: &Structure, file: &Path, unix: bool, rows: &mut Vec<Row>) -> Result<()> {
    let transport = if unix { "Unix" } else { "TCP" };
    let case = format!("{} atoms, {transport} socket", structure.len());
    for ase in [false, true] {
        let address = if unix {
            format!(
                "unix:curvhop-bench-{}-{}",
                std::process::id(),
                structure.len()
            )
        } else {
            "tcp:0".to_string()
        };
        let server = IpiServer::new(&IpiOptions::new(address), structure)?;
        let target = match server.address() {
            potentials::ipi::Address::Unix(path) => format!("unix:{}", path.display()),
            potentials::ipi::Address::Tcp { port, .. } => format!("tcp:{port}"),
        };
        let _client = if ase {
            let python = peer_python()?;
            let name = target
                .strip_prefix("unix:/tmp/ipi_")
                .map_or(target.clone(), |n| format!("unix:{n}"));
            Some(Killed(
                Command::new(python)
                    .arg(project_root().join("xtask/peers/ipi_zero_client.py"))
                    .arg(file)
                    .arg(name)
                    .stdout(Stdio::null())
                    .spawn()?,
            ))
        } else {
            let thread = match server.address().clone() {
                potentials::ipi::Address::Unix(path) => std::thread::spawn(move || {
                    if let Ok(stream) = UnixStream::connect(path) {
                        let _ = trivial_client(stream);
                    }
                }),
                potentials::ipi::Address::Tcp { port, .. } => std::thread::spawn(move || {
                    if let Ok(stream) = TcpStream::connect(("127.0.0.1", port)) {
                        let _ = stream.set_nodelay(true);
                        let _ = trivial_client(stream);
                    }
                }),
            };
            drop(thread);
            None
        };
        if !server.wait_for_clients(1, Duration::from_secs(60)) {
            bail!("no client connected to {target}");
        }
        let seconds = per_evaluation(&server, structure)?;
        rows.push(Row {
            case: case.clone(),
            code: if ase {
                "curvhop server + ASE 3.30 SocketClient (zero calculator)".into()
            } else {
                "curvhop server + trivial client".into()
            },
            value: seconds * 1e6,
            unit: "µs per evaluation".into(),
        });
    }
    Ok(())
}

/// The rows: both transports, both sizes, both clients.
pub fn run() -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for repeat in [1, 3] {
        let structure = slab(repeat)?;
        let file =
            std::env::temp_dir().join(format!("curvhop-bench-ipi-{}.extxyz", structure.len()));
        atoms::io::write_file_atomic(&file, std::slice::from_ref(&structure))?;
        for unix in [true, false] {
            measure(&structure, &file, unix, &mut rows)?;
        }
    }
    Ok(rows)
}
