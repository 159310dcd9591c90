//! curvhop as an i-PI socket server: energies and forces from any engine
//! that speaks the i-PI protocol as a client (ASE's `SocketClient` around
//! any ASE calculator, CP2K `RUN_TYPE DRIVER`, LAMMPS `fix ipi`, i-PI's
//! `i-pi-driver-py`, …), on this machine or on others.
//!
//! **Addresses.** `unix:NAME` is the Unix socket `/tmp/ipi_NAME`, where
//! ASE, i-PI, CP2K and LAMMPS look for a socket called NAME; `unix:/PATH`
//! (an absolute path) is used as it is. `tcp:PORT` listens on 127.0.0.1
//! only; `tcp:HOST:PORT` on the interface HOST names (e.g. `0.0.0.0` for
//! clients on other machines). `tcp:0` lets the system choose a free port.
//! On TCP the server asks Linux for immediate ACKs (TCP_QUICKACK) before
//! every read: ASE's client sends a message in several small writes
//! without TCP_NODELAY, and each would otherwise wait ~40 ms for a delayed
//! ACK. A stale socket file left by an earlier run is removed; a file that is
//! not a socket is never touched. The socket file is owner-only (mode
//! 0600) from the start: it is bound in a private directory and renamed
//! into place, so no other user can connect at any moment. It is removed
//! when the server ends.
//!
//! **Protocol** (as i-PI defines it; native little-endian `f64` and `i32`;
//! atomic units, [`BOHR`] Å and [`HARTREE`] eV as ASE has them): messages
//! start with a 12-byte space-padded ASCII header. Per evaluation the
//! server sends `STATUS`; a client answering `NEEDINIT` gets `INIT` (bead
//! index 0, the length and bytes of the `init` string) and `STATUS` again,
//! as often as it asks (CP2K never asks, i-PI's driver once, QE before
//! every step); on `READY` the server sends `POSDATA`: the cell with the
//! lattice vectors as columns (9 `f64`, row-major, Bohr; ASE's
//! `cell.T / Bohr`), the inverse of that matrix, N (`i32`) and the 3N
//! positions (Bohr). Then `STATUS` → `HAVEDATA`, `GETFORCE` →
//! `FORCEREADY`, the energy (Ha), N, 3N forces (−∇E, Ha/Bohr), the virial
//! (9 `f64`, read and not used), and an extra string (`i32` length and
//! bytes: ASE sends one NUL, CP2K none). When the server ends, every
//! connected client is sent `EXIT`.
//!
//! **Structures without a cell** are sent in a cube of edge
//! ([`VACUUM`] × 2 + the largest extent of the reference structure along
//! x, y or z), the same cube in every evaluation; positions are sent as
//! they are. A structure with a cell is sent with its cell.
//!
//! **Clients** connect whenever they like and as many as the user starts
//! (`clients` is how many are expected, and how many `command` launches).
//! Each evaluation is handed to a free connected client; evaluations of
//! different walkers (threads) therefore run on different clients at the
//! same time, while one relaxation, being sequential, has one evaluation
//! in flight. Which client computes what does not enter the results when
//! the clients run the same engine.
//!
//! **Faults.** A client is never trusted: a header outside the protocol,
//! a wrong atom count, a negative or oversized extra length, a closed or
//! reset connection all disconnect that client. When that happens after
//! the positions reached it (the client died on this geometry: an engine
//! that raised, crashed or was killed), the evaluation is retried once,
//! [`MAX_ATTEMPTS`] in all: on another connected client when there is one
//! (one computing something else is waited for), otherwise on the client
//! launched again in the dead one's place. When the retry's client dies
//! too, the evaluation fails ([`PotentialError::Engine`]) naming both
//! deaths and, for launched clients, the last line each wrote to its
//! `client.log` (an engine's exception), and the geometry is not handed
//! out again; a search records that step as failed and goes on. A client
//! found broken before the positions reached it (it died while idle) says
//! nothing about the geometry: the evaluation goes to the next client
//! without counting that as an attempt, up to [`MAX_HANDOUTS`] clients in
//! all. A launched client that broke off gets [`DYING_GRACE`] to end (and
//! to finish writing its log) and is then killed, its process group, so
//! that the launcher starts it again. A client that gives no answer within
//! `timeout` seconds is disconnected and that evaluation fails with the
//! reason ([`PotentialError::Engine`]), without a retry. When no client at
//! all is connected for `timeout` seconds, the evaluation fails with
//! [`PotentialError::NoClient`], which a search takes as the signal to
//! stop with a checkpoint.
//!
//! **Launching clients.** With `command`, the server starts that shell
//! command once per expected client (`sh -c`), each in its own working
//! directory `ipi-clients/NAME/K` of the current directory (NAME: the Unix
//! socket's name, or `tcp-PORT`), with its output in `client.log` there, and starts it again when it exits (unless it exits
//! within [`QUICK_EXIT`] of its start [`QUICK_EXITS`] times in a row: a
//! command that cannot run is not restarted forever). `{address}` in the
//! command becomes the socket path or the TCP host, `{name}` the Unix
//! socket's NAME, `{port}` the TCP port, `{cwd}` the directory curvhop was
//! started in. A launched client that gives no answer within `timeout` is
//! killed (its process group, found from the connection's peer process)
//! and started again like one that exited. With `error_pattern`, the text a
//! launched client writes to its `client.log` during an evaluation is
//! searched for that pattern, and the evaluation fails when it is there
//! (CP2K, e.g., sends the energy of an SCF that did not converge, and says
//! so only in its output). The processes (and their
//! children: each runs in a process group of its own) are ended when the
//! server ends, after `EXIT`.

use std::collections::VecDeque;
use std::fs::OpenOptions;
use std::io::{self, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream, ToSocketAddrs};
use std::os::unix::fs::{FileTypeExt, MetadataExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use atoms::Structure;
use serde::{Deserialize, Serialize};

use crate::{Potential, PotentialError, check_buffer};

/// The Bohr radius in Å (ASE's `units.Bohr`).
pub const BOHR: f64 = 0.5291772105638411;
/// The Hartree energy in eV (ASE's `units.Ha`).
pub const HARTREE: f64 = 27.211386024367243;
/// Vacuum in Å on each side of a structure without a cell, in the box sent to the engine.
pub const VACUUM: f64 = 10.0;
/// Length of a message header in bytes.
pub const HEADER_LENGTH: usize = 12;
/// Longest extra string accepted from a client, in bytes (longer is garbage).
pub const MAX_EXTRA: i32 = 1 << 20;
/// A launched client that exits sooner than this after its start exited "quickly" (see the module docs).
pub const QUICK_EXIT: Duration = Duration::from_secs(2);
/// Quick exits in a row after which a launched client is not started again.
pub const QUICK_EXITS: u32 = 5;

/// Clients an evaluation is handed to once its positions reached the
/// first: a client dying on it gets one retry (see the module docs).
pub const MAX_ATTEMPTS: usize = 2;
/// Clients one evaluation is handed to in all, counting those found broken
/// before its positions reached them.
pub const MAX_HANDOUTS: usize = 8;
/// How long a launched client that broke off gets to end before its process group is killed.
pub const DYING_GRACE: Duration = Duration::from_secs(3);
/// The most of a `client.log`'s end read for its last line, in bytes.
const LOG_TAIL: u64 = 64 * 1024;
/// The longest last log line quoted in an error, in characters.
const QUOTED_LINE: usize = 400;
/// How often the acceptor looks for new connections and the launcher at its processes.
const POLL: Duration = Duration::from_millis(2);
/// How long the launcher sleeps between looks at its processes.
const LAUNCHER_POLL: Duration = Duration::from_millis(100);
/// How long a client gets to read `EXIT` and its process to end before it is killed.
const EXIT_GRACE: Duration = Duration::from_secs(3);

/// The model's name in logs and errors.
const MODEL: &str = "ipi";

/// The `[potential] kind = "ipi"` table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IpiOptions {
    /// Where to listen: `unix:NAME`, `unix:/PATH`, `tcp:PORT` or `tcp:HOST:PORT`.
    pub address: String,
    /// How many clients are expected (and launched with `command`); default 1.
    #[serde(default = "one")]
    pub clients: usize,
    /// Seconds a client has for one evaluation, and that an evaluation waits
    /// when no client is connected at all; default 600.
    #[serde(default = "default_timeout")]
    pub timeout: f64,
    /// A shell command the server launches once per client (see the module docs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
    /// The string sent with `INIT` to clients that ask for it (default empty).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub init: String,
    /// Text that, when a launched client writes it to its `client.log`
    /// during an evaluation, makes that evaluation fail (e.g. CP2K's
    /// `SCF run NOT converged`); needs `command`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_pattern: Option<String>,
}

fn one() -> usize {
    1
}

fn default_timeout() -> f64 {
    600.0
}

impl IpiOptions {
    /// Options for `address` with the defaults.
    pub fn new(address: impl Into<String>) -> Self {
        Self {
            address: address.into(),
            clients: 1,
            timeout: default_timeout(),
            command: None,
            init: String::new(),
            error_pattern: None,
        }
    }
}

/// Where the server listens.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Address {
    /// A Unix socket file.
    Unix(PathBuf),
    /// A TCP host (interface) and port.
    Tcp {
        /// The interface's name or address, e.g. `127.0.0.1`.
        host: String,
        /// The port; 0 for one the system chooses.
        port: u16,
    },
}

impl Address {
    /// Parse `unix:NAME`, `unix:/PATH`, `tcp:PORT` or `tcp:HOST:PORT`.
    pub fn parse(text: &str) -> Result<Self, PotentialError> {
        let invalid = |reason: String| PotentialError::InvalidParameter {
            model: MODEL.into(),
            name: "address".into(),
            reason: format!("`{text}`: {reason}"),
        };
        let (kind, rest) = text.trim().split_once(':').ok_or_else(|| {
            invalid("expected unix:NAME, unix:/PATH, tcp:PORT or tcp:HOST:PORT".into())
        })?;
        match kind {
            "unix" => {
                if rest.is_empty() {
                    return Err(invalid("the socket needs a name".into()));
                }
                let path = if rest.starts_with('/') {
                    PathBuf::from(rest)
                } else if rest.contains('/') {
                    return Err(invalid(
                        "a name has no `/` (an absolute path starts with `/`)".into(),
                    ));
                } else {
                    PathBuf::from(format!("/tmp/ipi_{rest}"))
                };
                // sun_path holds 108 bytes with the terminating NUL.
                if path.as_os_str().len() > 107 {
                    return Err(invalid(format!(
                        "the socket path {} is longer than 107 bytes",
                        path.display()
                    )));
                }
                Ok(Address::Unix(path))
            }
            "tcp" => {
                let (host, port) = match rest.rsplit_once(':') {
                    Some((host, port)) => (host.trim_matches(['[', ']']).to_string(), port),
                    None => ("127.0.0.1".to_string(), rest),
                };
                if host.is_empty() {
                    return Err(invalid("the host is empty".into()));
                }
                let port = port
                    .parse::<u16>()
                    .map_err(|_| invalid(format!("`{port}` is not a port number (0-65535)")))?;
                Ok(Address::Tcp { host, port })
            }
            other => Err(invalid(format!(
                "unknown socket kind `{other}`: unix or tcp"
            ))),
        }
    }
}

impl std::fmt::Display for Address {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Address::Unix(path) => write!(f, "unix:{}", path.display()),
            Address::Tcp { host, port } => write!(f, "tcp:{host}:{port}"),
        }
    }
}

/// A connection to one client.
enum Stream {
    Unix(UnixStream),
    Tcp(TcpStream),
}

impl Stream {
    fn set_timeouts(&self, timeout: Option<Duration>) -> io::Result<()> {
        match self {
            Stream::Unix(s) => {
                s.set_read_timeout(timeout)?;
                s.set_write_timeout(timeout)
            }
            Stream::Tcp(s) => {
                // Clients that do not set TCP_NODELAY (ASE's) send a message
                // in several small writes; each waits for our ACK, which
                // Linux delays by ~40 ms unless asked for at once. Linux
                // drops quick-ACK mode by itself, so it is set before every
                // read. Where the option does not exist, it does not matter.
                #[cfg(target_os = "linux")]
                let _ = rustix::net::sockopt::set_tcp_quickack(s, true);
                s.set_read_timeout(timeout)?;
                s.set_write_timeout(timeout)
            }
        }
    }

    fn shutdown(&self) {
        let _ = match self {
            Stream::Unix(s) => s.shutdown(Shutdown::Both),
            Stream::Tcp(s) => s.shutdown(Shutdown::Both),
        };
    }
}

impl Read for Stream {
    fn read(&mut self, buffer: &mut [u8]) -> io::Result<usize> {
        match self {
            Stream::Unix(s) => s.read(buffer),
            Stream::Tcp(s) => s.read(buffer),
        }
    }
}

impl Write for Stream {
    fn write(&mut self, buffer: &[u8]) -> io::Result<usize> {
        match self {
            Stream::Unix(s) => s.write(buffer),
            Stream::Tcp(s) => s.write(buffer),
        }
    }

    fn flush(&mut self) -> io::Result<()> {
        match self {
            Stream::Unix(s) => s.flush(),
            Stream::Tcp(s) => s.flush(),
        }
    }
}

enum Listener {
    Unix(UnixListener),
    Tcp(TcpListener),
}

/// A connected client waiting for work.
struct Client {
    id: usize,
    stream: Stream,
    /// The launched client this connection comes from, if it comes from
    /// one (see [`launched_client`]).
    launched: Option<Launched>,
}

impl Client {
    fn origin(&self) -> Origin {
        match &self.launched {
            Some(launched) => Origin::Launched(launched.slot),
            None => Origin::Connection(self.id),
        }
    }

    /// The client's name in errors.
    fn who(&self) -> String {
        match &self.launched {
            Some(launched) => format!("launched client {}", launched.slot),
            None => format!("client {}", self.id),
        }
    }
}

/// What a client is, for a retry on another: a launched client started
/// again in its slot is the same one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Origin {
    /// The launched client of slot K (`ipi-clients/NAME/K`).
    Launched(usize),
    /// A client started by someone else, by connection id.
    Connection(usize),
}

/// A connection's launched client process.
#[derive(Clone)]
struct Launched {
    /// Its slot K (`ipi-clients/NAME/K`).
    slot: usize,
    /// Its process group (the shell's pid).
    group: u32,
    /// Its `client.log`, and how much of it has been looked at (bytes).
    log: PathBuf,
    seen: u64,
    /// The log's length when this connection was accepted (bytes).
    since: u64,
}

/// One client as the statistics show it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClientStatistics {
    /// The client's number, in order of connection (from 1).
    pub id: usize,
    /// Where it connected from (`unix` or a TCP address).
    pub peer: String,
    /// Evaluations it answered.
    pub evaluations: u64,
    /// `INIT`s it asked for.
    pub inits: u64,
    /// Still connected.
    pub connected: bool,
    /// Why it was disconnected, if it was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dropped: Option<String>,
}

/// What the server has seen: `summary.json`'s `engine` table for `kind = "ipi"`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IpiStatistics {
    /// The address listened on.
    pub address: String,
    /// Clients expected (`clients`).
    pub clients_expected: usize,
    /// Clients connected now.
    pub clients_connected: usize,
    /// Connections accepted in all.
    pub connections: usize,
    /// Connections beyond the expected clients' first ones.
    pub reconnects: usize,
    /// Evaluations answered.
    pub evaluations: u64,
    /// Evaluations handed to another client after theirs broke off.
    pub requeues: u64,
    /// Evaluations that got no answer within the timeout.
    pub timeouts: u64,
    /// Launched client processes started (the first ones and restarts).
    pub launched: usize,
    /// Launched clients killed because they did not answer within the timeout.
    #[serde(default)]
    pub hung_killed: usize,
    /// Evaluations failed because the client's log showed `error_pattern`.
    #[serde(default)]
    pub flagged: u64,
    /// Evaluations failed because their client and the retry's both died on them.
    #[serde(default)]
    pub died_twice: u64,
    /// Launched clients killed because they broke off and did not end within [`DYING_GRACE`].
    #[serde(default)]
    pub broken_killed: usize,
    /// Every client that connected, by id.
    pub clients: Vec<ClientStatistics>,
}

/// The clients waiting for work and which are connected at all.
struct Pool {
    /// Free clients, longest idle first: work goes round all clients.
    idle: VecDeque<Client>,
    /// Every connected client, idle or busy: its id and origin.
    connected: Vec<(usize, Origin)>,
    /// When the last client went away (or the server started), while none is connected.
    alone_since: Option<Instant>,
}

struct Shared {
    address: Address,
    options: IpiOptions,
    timeout: Duration,
    pool: Mutex<Pool>,
    available: Condvar,
    stop: AtomicBool,
    statistics: Mutex<IpiStatistics>,
    /// The socket file's device and inode, to remove only our own.
    socket_file: Option<(u64, u64)>,
    /// The launched clients now running: process group (the shell's pid),
    /// slot and log file.
    launched_groups: Mutex<Vec<(u32, usize, PathBuf)>>,
}

/// Lock a mutex, taking over its data if a thread panicked with it held
/// (the data are counters and idle connections, valid at every instant).
fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The i-PI server as a [`Potential`] (see the module docs).
pub struct IpiServer {
    shared: Arc<Shared>,
    /// The cell sent for structures without one (rows, Å).
    vacuum_cell: [[f64; 3]; 3],
    local: Option<SocketAddr>,
    acceptor: Option<JoinHandle<()>>,
    launcher: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for IpiServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IpiServer")
            .field("address", &self.shared.address)
            .finish_non_exhaustive()
    }
}

/// A client that broke off an evaluation, as the evaluation's error tells it.
#[derive(Clone)]
struct Death {
    who: String,
    origin: Origin,
    reason: String,
    /// A launched client's `client.log`, and the last line it wrote there
    /// on this connection (curvhop's own notes left out).
    log: Option<(PathBuf, Option<String>)>,
    /// Its process did not end within [`DYING_GRACE`] and was killed.
    killed: bool,
}

impl Death {
    /// "WHO (REASON)", its log's last line and whether it was killed.
    fn described(&self) -> String {
        let mut text = format!("{} ({})", self.who, self.reason);
        if let Some((_, Some(line))) = &self.log {
            text.push_str(&format!(", its client.log ends: \"{line}\""));
        }
        if self.killed {
            text.push_str(", its process did not end and was killed");
        }
        text
    }
}

/// The error of an evaluation whose client and retry both died on it:
/// who, why, and what the launched ones' logs end with.
fn died_twice(deaths: &[Death]) -> String {
    let (Some(first), Some(last)) = (deaths.first(), deaths.last()) else {
        return "no client died".into();
    };
    let same = first.origin == last.origin;
    let mut text = if same {
        format!(
            "{} died on this geometry twice ({}; then {})",
            last.who, first.reason, last.reason
        )
    } else {
        format!(
            "{} and {} both died on this geometry ({}: {}; {}: {})",
            first.who, last.who, first.who, first.reason, last.who, last.reason
        )
    };
    let lines: Vec<(&Death, &PathBuf, &String)> = deaths
        .iter()
        .filter_map(|d| match &d.log {
            Some((path, Some(line))) => Some((d, path, line)),
            _ => None,
        })
        .collect();
    match lines.as_slice() {
        [] => {
            if let Some((path, None)) = &last.log {
                text.push_str(&format!(
                    "; it wrote nothing to {} on this connection",
                    path.display()
                ));
            }
        }
        [.., (_, path, line)] if same => {
            text.push_str(&format!(
                "; its client.log ends: \"{line}\" ({})",
                path.display()
            ));
        }
        [(_, _, a), (_, _, b)] if a == b => {
            text.push_str(&format!("; both client.logs end: \"{a}\""));
        }
        lines => {
            for (death, path, line) in lines {
                text.push_str(&format!(
                    "; {}'s client.log ends: \"{line}\" ({})",
                    death.who,
                    path.display()
                ));
            }
        }
    }
    for death in deaths.iter().filter(|d| d.killed) {
        text.push_str(&format!(
            "; {}'s process did not end within {} s and was killed",
            death.who,
            DYING_GRACE.as_secs()
        ));
    }
    text
}

/// How an exchange with a client failed.
enum Fault {
    /// No answer in time: the client is hung or slow.
    Timeout(String),
    /// The connection broke or the client broke the protocol.
    Broken(String),
}

fn fault(context: &str, error: io::Error) -> Fault {
    match error.kind() {
        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut => {
            Fault::Timeout(format!("no answer to {context}"))
        }
        io::ErrorKind::UnexpectedEof => Fault::Broken(format!("connection closed at {context}")),
        _ => Fault::Broken(format!("{context}: {error}")),
    }
}

impl IpiServer {
    /// Listen at `options.address` for clients computing `reference`
    /// (its atom count, and its extent for the vacuum box), and launch
    /// `options.command` if given.
    pub fn new(options: &IpiOptions, reference: &Structure) -> Result<Self, PotentialError> {
        let invalid = |name: &str, reason: String| PotentialError::InvalidParameter {
            model: MODEL.into(),
            name: name.into(),
            reason,
        };
        if options.clients == 0 {
            return Err(invalid("clients", "must be at least 1".into()));
        }
        if !(options.timeout.is_finite() && options.timeout > 0.0 && options.timeout < 1e9) {
            return Err(invalid(
                "timeout",
                format!("{} s: must be positive and finite", options.timeout),
            ));
        }
        if options.error_pattern.is_some() && options.command.is_none() {
            return Err(invalid(
                "error_pattern",
                "needs `command`: only the logs of clients curvhop launches are read".into(),
            ));
        }
        if options.error_pattern.as_deref() == Some("") {
            return Err(invalid("error_pattern", "is empty".into()));
        }
        if options.init.len() > MAX_EXTRA as usize {
            return Err(invalid("init", "longer than 1 MiB".into()));
        }
        if reference.is_empty() {
            return Err(PotentialError::Unsupported {
                model: MODEL.into(),
                reason: "the structure has no atoms".into(),
            });
        }
        if let Some(cell) = &reference.cell
            && invert(&transpose(cell.vectors())).is_none()
        {
            return Err(PotentialError::Unsupported {
                model: MODEL.into(),
                reason: "the cell is singular: an i-PI engine needs three lattice vectors".into(),
            });
        }
        let vacuum_cell = vacuum_cell(reference);
        let address = Address::parse(&options.address)?;
        let engine = |message: String| PotentialError::Engine {
            model: MODEL.into(),
            message,
        };
        let (listener, local, socket_file, address) = match &address {
            Address::Unix(path) => {
                remove_stale_socket(path).map_err(engine)?;
                let listener = bind_owner_only(path).map_err(engine)?;
                let metadata = std::fs::symlink_metadata(path)
                    .map_err(|error| engine(format!("{}: {error}", path.display())))?;
                (
                    Listener::Unix(listener),
                    None,
                    Some((metadata.dev(), metadata.ino())),
                    address.clone(),
                )
            }
            Address::Tcp { host, port } => {
                let addresses: Vec<SocketAddr> = (host.as_str(), *port)
                    .to_socket_addrs()
                    .map_err(|error| engine(format!("cannot resolve {host}: {error}")))?
                    .collect();
                let listener = TcpListener::bind(&addresses[..])
                    .map_err(|error| engine(format!("cannot listen at {address}: {error}")))?;
                let local = listener
                    .local_addr()
                    .map_err(|error| engine(error.to_string()))?;
                (
                    Listener::Tcp(listener),
                    Some(local),
                    None,
                    Address::Tcp {
                        host: host.clone(),
                        port: local.port(),
                    },
                )
            }
        };
        match &listener {
            Listener::Unix(l) => l.set_nonblocking(true),
            Listener::Tcp(l) => l.set_nonblocking(true),
        }
        .map_err(|error| engine(error.to_string()))?;
        let shared = Arc::new(Shared {
            address: address.clone(),
            options: options.clone(),
            timeout: Duration::from_secs_f64(options.timeout),
            pool: Mutex::new(Pool {
                idle: VecDeque::new(),
                connected: Vec::new(),
                alone_since: Some(Instant::now()),
            }),
            available: Condvar::new(),
            stop: AtomicBool::new(false),
            statistics: Mutex::new(IpiStatistics {
                address: address.to_string(),
                clients_expected: options.clients,
                ..IpiStatistics::default()
            }),
            socket_file,
            launched_groups: Mutex::new(Vec::new()),
        });
        let acceptor = {
            let shared = Arc::clone(&shared);
            std::thread::Builder::new()
                .name("ipi-accept".into())
                .spawn(move || accept_loop(&shared, &listener))
                .map_err(|error| engine(format!("cannot start the acceptor thread: {error}")))?
        };
        let mut server = Self {
            shared,
            vacuum_cell,
            local,
            acceptor: Some(acceptor),
            launcher: None,
        };
        if let Some(command) = &options.command {
            let slots = (0..options.clients)
                .map(|k| Slot::new(k + 1, command, &address))
                .collect::<Result<Vec<_>, _>>()
                .map_err(engine)?;
            let shared = Arc::clone(&server.shared);
            server.launcher = Some(
                std::thread::Builder::new()
                    .name("ipi-launch".into())
                    .spawn(move || launch_loop(&shared, slots))
                    .map_err(|error| engine(format!("cannot start the launcher: {error}")))?,
            );
        }
        Ok(server)
    }

    /// The address listened on (with the port the system chose for `tcp:0`).
    pub fn address(&self) -> &Address {
        &self.shared.address
    }

    /// The TCP address listened on, for TCP servers.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.local
    }

    /// What the server has seen so far.
    pub fn statistics(&self) -> IpiStatistics {
        let mut statistics = lock(&self.shared.statistics).clone();
        statistics.clients_connected = lock(&self.shared.pool).connected.len();
        statistics
    }

    /// Wait up to `timeout` until `count` clients are connected; whether they are.
    pub fn wait_for_clients(&self, count: usize, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        let mut pool = lock(&self.shared.pool);
        while pool.connected.len() < count {
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            pool = self
                .shared
                .available
                .wait_timeout(pool, deadline - now)
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .0;
        }
        true
    }

    /// A free client: waits while all connected clients are busy, and fails
    /// with [`PotentialError::NoClient`] after `timeout` without any client.
    /// With `avoid` (the origin of a client that just died on this
    /// evaluation), a client of another origin is taken, waited for while
    /// one is connected and busy, and one of `avoid`'s only when no other
    /// is connected.
    fn take(&self, avoid: Option<Origin>) -> Result<Client, PotentialError> {
        let shared = &self.shared;
        let mut pool = lock(&shared.pool);
        loop {
            let other = |origin: Origin| Some(origin) != avoid;
            let position = pool
                .idle
                .iter()
                .position(|client| other(client.origin()))
                .or_else(|| {
                    let no_other = !pool.connected.iter().any(|(_, origin)| other(*origin));
                    (no_other && !pool.idle.is_empty()).then_some(0)
                });
            if let Some(client) = position.and_then(|k| pool.idle.remove(k)) {
                return Ok(client);
            }
            let wait = match pool.alone_since {
                Some(since) => {
                    let waited = since.elapsed();
                    if waited >= shared.timeout {
                        return Err(self.no_client(waited));
                    }
                    shared.timeout - waited
                }
                // Clients are connected and busy: they each answer or are
                // dropped within the timeout, so wake now and then to look.
                None => shared.timeout,
            };
            pool = shared
                .available
                .wait_timeout(pool, wait.min(Duration::from_secs(1)))
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .0;
        }
    }

    fn no_client(&self, waited: Duration) -> PotentialError {
        let shared = &self.shared;
        let hint = match (&shared.options.command, &shared.address) {
            (Some(command), _) => format!(
                "the launched command `{command}` does not connect; see ipi-clients/*/*/client.log"
            ),
            (None, Address::Unix(path)) => {
                let name = unix_name(path);
                format!(
                    "an i-PI client on the Unix socket {} (ASE: SocketClient(unixsocket=\"{name}\"); CP2K: HOST {name} with UNIX; LAMMPS: fix ipi {name} 0 unix)",
                    path.display()
                )
            }
            (None, Address::Tcp { host, port }) => format!(
                "an i-PI client on TCP {host}:{port} (ASE: SocketClient(host=\"{host}\", port={port}); CP2K: HOST {host} PORT {port}; LAMMPS: fix ipi {host} {port})"
            ),
        };
        PotentialError::NoClient {
            model: MODEL.into(),
            address: shared.address.to_string(),
            seconds: waited.as_secs_f64(),
            hint,
        }
    }

    /// Put a client back after a complete exchange.
    fn give_back(&self, client: Client) {
        let mut pool = lock(&self.shared.pool);
        pool.idle.push_back(client);
        drop(pool);
        // All: a retry waiting for another client than its dead one's
        // must not take the only wake-up from an evaluation this one suits.
        self.shared.available.notify_all();
    }

    /// Disconnect a client that broke off or broke the protocol.
    fn drop_client(&self, client: Client, reason: &str) {
        client.stream.shutdown();
        disconnected(&self.shared, client.id, reason);
    }

    /// Disconnect a client that broke off an evaluation; a launched one's
    /// process gets [`DYING_GRACE`] to end (the launcher then starts it
    /// again) and is killed after it, and its log's last line is read
    /// once it has ended, so that an exception it prints as it dies is in.
    fn bury(&self, client: Client, reason: String) -> Death {
        let (who, origin, launched) = (client.who(), client.origin(), client.launched.clone());
        self.drop_client(client, &reason);
        let (log, killed) = match launched {
            None => (None, false),
            Some(launched) => {
                let killed = self.end_launched(launched.group);
                let line = last_log_line(&launched.log, launched.since);
                (Some((launched.log, line)), killed)
            }
        };
        Death {
            who,
            origin,
            reason,
            log,
            killed,
        }
    }

    /// Wait up to [`DYING_GRACE`] for the launched process group `group`
    /// (its leader) to end, and kill the group when it has not; whether it
    /// was killed.
    fn end_launched(&self, group: u32) -> bool {
        let deadline = Instant::now() + DYING_GRACE;
        while Instant::now() < deadline {
            if !running(group) {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        // Only a group the launcher still runs: an ended one's number may
        // be another process's by now.
        let ours = lock(&self.shared.launched_groups)
            .iter()
            .any(|(g, _, _)| *g == group);
        if !(ours && running(group)) {
            return false;
        }
        signal_group("-KILL", &format!("-{group}"));
        lock(&self.shared.statistics).broken_killed += 1;
        true
    }

    /// The cell sent to the engine for `structure` (rows, Å).
    fn cell_for(&self, structure: &Structure) -> [[f64; 3]; 3] {
        structure
            .cell
            .as_ref()
            .map_or(self.vacuum_cell, |cell| *cell.vectors())
    }

    /// `POSDATA` for `structure` and the `STATUS` after it, as one message.
    fn posdata(&self, structure: &Structure) -> Result<Vec<u8>, PotentialError> {
        let n = structure.len();
        let h = transpose(&self.cell_for(structure));
        let hb = scale(&h, 1.0 / BOHR);
        let ih = invert(&hb).ok_or_else(|| PotentialError::Unsupported {
            model: MODEL.into(),
            reason: "the structure's cell is singular: an i-PI engine needs three lattice vectors"
                .into(),
        })?;
        let mut message = Vec::with_capacity(HEADER_LENGTH * 2 + 8 * (18 + 3 * n) + 4);
        message.extend_from_slice(&header(b"POSDATA"));
        for row in hb.iter().chain(ih.iter()) {
            for value in row {
                message.extend_from_slice(&value.to_le_bytes());
            }
        }
        message.extend_from_slice(&(n as i32).to_le_bytes());
        for position in &structure.positions {
            for value in position {
                message.extend_from_slice(&(value / BOHR).to_le_bytes());
            }
        }
        message.extend_from_slice(&header(b"STATUS"));
        Ok(message)
    }

    /// One exchange: `posdata` (from [`Self::posdata`]) out, energy (Ha)
    /// and forces (Ha/Bohr) back. `delivered` becomes true once the
    /// positions are written, before the client's answer to them.
    fn exchange(
        &self,
        client: &mut Client,
        posdata: &[u8],
        forces: &mut [[f64; 3]],
        delivered: &mut bool,
    ) -> Result<f64, Fault> {
        let n = forces.len();
        let deadline = Instant::now() + self.shared.timeout;
        let stream = &mut client.stream;
        let arm = |stream: &Stream, what: &str| -> Result<(), Fault> {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(Fault::Timeout(format!("no answer to {what}")));
            }
            stream
                .set_timeouts(Some(left))
                .map_err(|error| Fault::Broken(format!("socket options: {error}")))
        };
        arm(stream, "STATUS")?;
        stream
            .write_all(&header(b"STATUS"))
            .map_err(|e| fault("STATUS", e))?;
        let mut inits = 0u64;
        loop {
            arm(stream, "STATUS")?;
            let answer = read_header(stream, "STATUS")?;
            match answer.as_str() {
                "READY" => break,
                "NEEDINIT" => {
                    // QE asks before every step; a client asking on and on
                    // within one evaluation is broken.
                    inits += 1;
                    if inits > 3 {
                        return Err(Fault::Broken(
                            "asked for INIT again and again within one evaluation".into(),
                        ));
                    }
                    let init = self.shared.options.init.as_bytes();
                    let mut message = header(b"INIT").to_vec();
                    message.extend_from_slice(&0i32.to_le_bytes());
                    message.extend_from_slice(&(init.len() as i32).to_le_bytes());
                    message.extend_from_slice(init);
                    message.extend_from_slice(&header(b"STATUS"));
                    stream.write_all(&message).map_err(|e| fault("INIT", e))?;
                }
                other => {
                    return Err(Fault::Broken(format!(
                        "answered `{other}` to STATUS before the positions (expected READY or NEEDINIT)"
                    )));
                }
            }
        }
        if inits > 0 {
            let mut statistics = lock(&self.shared.statistics);
            if let Some(c) = statistics.clients.get_mut(client.id - 1) {
                c.inits += inits;
            }
        }
        // POSDATA and the next STATUS in one write: one system call, one packet.
        arm(stream, "POSDATA")?;
        // A write cut off midway may have reached the client: it counts.
        *delivered = true;
        stream.write_all(posdata).map_err(|e| fault("POSDATA", e))?;
        arm(stream, "STATUS after POSDATA")?;
        let answer = read_header(stream, "STATUS after POSDATA")?;
        if answer != "HAVEDATA" {
            return Err(Fault::Broken(format!(
                "answered `{answer}` to STATUS after the positions (expected HAVEDATA)"
            )));
        }
        stream
            .write_all(&header(b"GETFORCE"))
            .map_err(|e| fault("GETFORCE", e))?;
        arm(stream, "GETFORCE")?;
        let answer = read_header(stream, "GETFORCE")?;
        if answer != "FORCEREADY" {
            return Err(Fault::Broken(format!(
                "answered `{answer}` to GETFORCE (expected FORCEREADY)"
            )));
        }
        let mut head = [0u8; 12];
        arm(stream, "FORCEREADY")?;
        stream
            .read_exact(&mut head)
            .map_err(|e| fault("FORCEREADY", e))?;
        let energy = f64::from_le_bytes(head[..8].try_into().unwrap_or_default());
        let atoms = i32::from_le_bytes(head[8..].try_into().unwrap_or_default());
        if atoms != n as i32 {
            return Err(Fault::Broken(format!(
                "sent forces for {atoms} atoms; the structure has {n}"
            )));
        }
        let mut body = vec![0u8; 8 * (3 * n + 9) + 4];
        arm(stream, "FORCEREADY")?;
        stream
            .read_exact(&mut body)
            .map_err(|e| fault("FORCEREADY", e))?;
        let extra = i32::from_le_bytes(body[body.len() - 4..].try_into().unwrap_or_default());
        if !(0..=MAX_EXTRA).contains(&extra) {
            return Err(Fault::Broken(format!(
                "sent an extra string of length {extra} (allowed 0 to {MAX_EXTRA})"
            )));
        }
        let mut extras = vec![0u8; extra as usize];
        arm(stream, "FORCEREADY extras")?;
        stream
            .read_exact(&mut extras)
            .map_err(|e| fault("FORCEREADY extras", e))?;
        let unit = HARTREE / BOHR;
        for (force, chunk) in forces.iter_mut().zip(body.chunks_exact(24)) {
            for (k, bytes) in chunk.chunks_exact(8).enumerate() {
                force[k] = unit * f64::from_le_bytes(bytes.try_into().unwrap_or_default());
            }
        }
        Ok(energy * HARTREE)
    }
}

impl Potential for IpiServer {
    fn name(&self) -> &str {
        MODEL
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        check_buffer(structure, forces)?;
        if structure.is_empty() {
            return Err(PotentialError::Unsupported {
                model: MODEL.into(),
                reason: "the structure has no atoms".into(),
            });
        }
        let posdata = self.posdata(structure)?;
        // Clients that died on this evaluation, and all that broke off it.
        let mut deaths: Vec<Death> = Vec::new();
        let mut broken: Vec<Death> = Vec::new();
        for handout in 0..MAX_HANDOUTS {
            let mut client = self.take(broken.last().map(|d| d.origin))?;
            if handout > 0 {
                lock(&self.shared.statistics).requeues += 1;
            }
            let mut delivered = false;
            match self.exchange(&mut client, &posdata, forces, &mut delivered) {
                Ok(energy) => {
                    {
                        let mut statistics = lock(&self.shared.statistics);
                        statistics.evaluations += 1;
                        if let Some(c) = statistics.clients.get_mut(client.id - 1) {
                            c.evaluations += 1;
                        }
                    }
                    let id = client.id;
                    let flagged = match (&self.shared.options.error_pattern, &mut client.launched) {
                        (Some(pattern), Some(launched)) => log_shows(launched, pattern)
                            .then(|| (pattern.clone(), launched.log.clone())),
                        _ => None,
                    };
                    self.give_back(client);
                    if let Some((pattern, log)) = flagged {
                        lock(&self.shared.statistics).flagged += 1;
                        return Err(PotentialError::Engine {
                            model: format!("{MODEL} (client {id})"),
                            message: format!(
                                "its output says `{pattern}` for this evaluation ({})",
                                log.display()
                            ),
                        });
                    }
                    if !energy.is_finite() || forces.iter().flatten().any(|f| !f.is_finite()) {
                        return Err(PotentialError::NonFinite {
                            model: format!("{MODEL} (client {id})"),
                        });
                    }
                    return Ok(energy);
                }
                Err(Fault::Timeout(what)) => {
                    let id = client.id;
                    let group = client.launched.as_ref().map(|l| l.group);
                    let reason = format!(
                        "{what} within the timeout of {} s",
                        self.shared.options.timeout
                    );
                    self.drop_client(client, &reason);
                    lock(&self.shared.statistics).timeouts += 1;
                    // A hung launched client would hold its slot for ever:
                    // end it, and the launcher starts the command again.
                    let ended = match group {
                        Some(group) => {
                            signal_group("-KILL", &format!("-{group}"));
                            lock(&self.shared.statistics).hung_killed += 1;
                            "it was disconnected and its process killed (the launcher starts it again)"
                        }
                        None => "it was disconnected",
                    };
                    let before = match deaths.first() {
                        Some(death) => format!("retried after {}; ", death.described()),
                        None => String::new(),
                    };
                    return Err(PotentialError::Engine {
                        model: MODEL.into(),
                        message: format!("{before}client {id}: {reason}; {ended}"),
                    });
                }
                Err(Fault::Broken(reason)) => {
                    let death = self.bury(client, reason);
                    broken.push(death.clone());
                    if delivered {
                        deaths.push(death);
                        if deaths.len() >= MAX_ATTEMPTS {
                            lock(&self.shared.statistics).died_twice += 1;
                            return Err(PotentialError::Engine {
                                model: MODEL.into(),
                                message: died_twice(&deaths),
                            });
                        }
                    }
                }
            }
        }
        let broken: Vec<String> = broken.iter().map(Death::described).collect();
        Err(PotentialError::Engine {
            model: MODEL.into(),
            message: format!(
                "{MAX_HANDOUTS} clients in a row broke off this evaluation: {}",
                broken.join("; ")
            ),
        })
    }

    fn statistics(&self) -> Option<serde_json::Value> {
        serde_json::to_value(IpiServer::statistics(self)).ok()
    }
}

impl Drop for IpiServer {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        if let Some(acceptor) = self.acceptor.take() {
            let _ = acceptor.join();
        }
        // Every connected client is idle now (no evaluation holds one).
        let idle = std::mem::take(&mut lock(&self.shared.pool).idle);
        for mut client in idle {
            let _ = client.stream.set_timeouts(Some(Duration::from_secs(1)));
            let _ = client.stream.write_all(&header(b"EXIT"));
            client.stream.shutdown();
            disconnected(&self.shared, client.id, "sent EXIT at the end");
        }
        if let Address::Unix(path) = &self.shared.address {
            remove_own_socket(path, self.shared.socket_file);
        }
        if let Some(launcher) = self.launcher.take() {
            let _ = launcher.join();
        }
    }
}

/// Record that client `id` is gone.
fn disconnected(shared: &Shared, id: usize, reason: &str) {
    {
        let mut pool = lock(&shared.pool);
        pool.connected.retain(|(other, _)| *other != id);
        if pool.connected.is_empty() {
            pool.alone_since = Some(Instant::now());
        }
    }
    // A retry waiting for another client may now take the dead one's successor.
    shared.available.notify_all();
    let mut statistics = lock(&shared.statistics);
    if let Some(c) = statistics.clients.get_mut(id - 1) {
        c.connected = false;
        c.dropped = Some(reason.to_string());
    }
}

/// Accept connections until the server stops.
fn accept_loop(shared: &Shared, listener: &Listener) {
    while !shared.stop.load(Ordering::SeqCst) {
        let accepted = match listener {
            Listener::Unix(l) => l
                .accept()
                .map(|(s, _)| (Stream::Unix(s), "unix".to_string())),
            Listener::Tcp(l) => l.accept().map(|(s, peer)| {
                // Our messages go out in one write each; no Nagle delay on
                // them (the client's small writes: see Stream::set_timeouts).
                let _ = s.set_nodelay(true);
                (Stream::Tcp(s), peer.to_string())
            }),
        };
        match accepted {
            Ok((stream, peer)) => {
                let blocking = match &stream {
                    Stream::Unix(s) => s.set_nonblocking(false),
                    Stream::Tcp(s) => s.set_nonblocking(false),
                };
                if blocking.is_err() {
                    continue;
                }
                let launched = launched_client(shared, &stream);
                let id = {
                    let mut statistics = lock(&shared.statistics);
                    statistics.connections += 1;
                    statistics.reconnects = statistics
                        .connections
                        .saturating_sub(statistics.clients_expected);
                    let id = statistics.clients.len() + 1;
                    statistics.clients.push(ClientStatistics {
                        id,
                        peer,
                        connected: true,
                        ..ClientStatistics::default()
                    });
                    id
                };
                let client = Client {
                    id,
                    stream,
                    launched,
                };
                let mut pool = lock(&shared.pool);
                pool.connected.push((id, client.origin()));
                pool.alone_since = None;
                pool.idle.push_back(client);
                drop(pool);
                shared.available.notify_all();
            }
            Err(error) if error.kind() == io::ErrorKind::WouldBlock => std::thread::sleep(POLL),
            // Aborted handshakes, descriptor limits: try again shortly.
            Err(_) => std::thread::sleep(POLL * 10),
        }
    }
}

/// A launched client process and its restarts.
struct Slot {
    /// K, from 1.
    number: usize,
    directory: PathBuf,
    command: String,
    child: Option<Child>,
    started: Instant,
    quick_exits: u32,
}

impl Slot {
    fn new(k: usize, template: &str, address: &Address) -> Result<Self, String> {
        // One tree per socket, so that two runs in one directory keep apart.
        let label = match address {
            Address::Unix(path) => unix_name(path).replace('/', "_"),
            Address::Tcp { port, .. } => format!("tcp-{port}"),
        };
        let directory = PathBuf::from("ipi-clients").join(label).join(k.to_string());
        std::fs::create_dir_all(&directory)
            .map_err(|error| format!("cannot make {}: {error}", directory.display()))?;
        let directory = directory
            .canonicalize()
            .map_err(|error| format!("{}: {error}", directory.display()))?;
        Ok(Self {
            number: k,
            directory,
            command: substitute(template, address),
            child: None,
            started: Instant::now(),
            quick_exits: 0,
        })
    }

    fn start(&mut self) -> Result<(), String> {
        let log = OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.directory.join("client.log"))
            .map_err(|error| format!("client.log: {error}"))?;
        let err = log.try_clone().map_err(|error| error.to_string())?;
        let child = Command::new("sh")
            .arg("-c")
            .arg(&self.command)
            .current_dir(&self.directory)
            .stdin(Stdio::null())
            .stdout(log)
            .stderr(err)
            // Its own process group, so that the end reaches its children too.
            .process_group(0)
            .spawn()
            .map_err(|error| format!("cannot start `{}`: {error}", self.command))?;
        self.child = Some(child);
        self.started = Instant::now();
        Ok(())
    }

    /// The client's log file.
    fn log(&self) -> PathBuf {
        self.directory.join("client.log")
    }

    /// Whether the process has ended (or cannot be waited for).
    fn ended(&mut self) -> bool {
        match &mut self.child {
            None => true,
            Some(child) => matches!(child.try_wait(), Ok(Some(_)) | Err(_)),
        }
    }

    /// Signal the process group (whose id is the shell's pid).
    fn signal(&self, signal: &str) {
        if let Some(child) = &self.child {
            signal_group(signal, &format!("-{}", child.id()));
        }
    }
}

/// End the launched processes: they had `EXIT`; what still runs after
/// [`EXIT_GRACE`] gets SIGTERM, then SIGKILL. Children of an ended shell
/// get SIGTERM too.
fn end_all(slots: &mut [Slot]) {
    let deadline = Instant::now() + EXIT_GRACE;
    while Instant::now() < deadline && !slots.iter_mut().all(Slot::ended) {
        std::thread::sleep(Duration::from_millis(20));
    }
    for slot in slots.iter() {
        slot.signal("-TERM");
    }
    if !slots.iter_mut().all(Slot::ended) {
        std::thread::sleep(Duration::from_millis(300));
        for slot in slots.iter_mut() {
            if !slot.ended() {
                slot.signal("-KILL");
            }
        }
    }
    for slot in slots.iter_mut() {
        if let Some(mut child) = slot.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Send a signal to a process group with kill(1) (no unsafe code for kill(2)).
fn signal_group(signal: &str, group: &str) {
    let _ = Command::new("kill")
        .args([signal, "--", group])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
}

/// Keep the launched clients running until the server stops.
fn launch_loop(shared: &Shared, mut slots: Vec<Slot>) {
    let note = |slot: &Slot, text: &str| {
        if let Ok(mut log) = OpenOptions::new()
            .append(true)
            .open(slot.directory.join("client.log"))
        {
            let _ = writeln!(log, "curvhop: {text}");
        }
    };
    while !shared.stop.load(Ordering::SeqCst) {
        for slot in &mut slots {
            if shared.stop.load(Ordering::SeqCst) {
                break;
            }
            if !slot.ended() || slot.quick_exits >= QUICK_EXITS {
                continue;
            }
            if slot.child.is_some() {
                if slot.started.elapsed() < QUICK_EXIT {
                    slot.quick_exits += 1;
                } else {
                    slot.quick_exits = 0;
                }
                slot.child = None;
                if slot.quick_exits >= QUICK_EXITS {
                    note(
                        slot,
                        &format!(
                            "the command exited {QUICK_EXITS} times in a row within {} s of its start; not started again",
                            QUICK_EXIT.as_secs()
                        ),
                    );
                    continue;
                }
            }
            match slot.start() {
                Ok(()) => {
                    lock(&shared.statistics).launched += 1;
                    // Known before it can connect, so that the acceptor knows it.
                    if let Some(child) = &slot.child {
                        lock(&shared.launched_groups).push((child.id(), slot.number, slot.log()));
                    }
                }
                Err(error) => {
                    note(slot, &error);
                    slot.quick_exits = QUICK_EXITS;
                }
            }
        }
        publish_groups(shared, &slots);
        std::thread::sleep(LAUNCHER_POLL);
    }
    end_all(&mut slots);
}

/// Tell the acceptor which process groups are launched clients.
fn publish_groups(shared: &Shared, slots: &[Slot]) {
    *lock(&shared.launched_groups) = slots
        .iter()
        .filter_map(|slot| {
            slot.child
                .as_ref()
                .map(|c| (c.id(), slot.number, slot.log()))
        })
        .collect();
}

/// The launched client at the other end of `stream`, if it is one: from
/// the peer's pid (SO_PEERCRED on a Unix socket; on TCP the process that
/// holds the other end, found in `/proc`) and its process group.
fn launched_client(shared: &Shared, stream: &Stream) -> Option<Launched> {
    let launched = lock(&shared.launched_groups).clone();
    if launched.is_empty() {
        return None;
    }
    let groups: Vec<u32> = launched.iter().map(|(group, _, _)| *group).collect();
    let pid = match stream {
        Stream::Unix(s) => {
            let pid = rustix::net::sockopt::socket_peercred(s).ok()?.pid;
            u32::try_from(pid.as_raw_nonzero().get()).ok()?
        }
        Stream::Tcp(s) => tcp_peer_pid(s, &groups)?,
    };
    let group = process_group(pid)?;
    let (_, slot, log) = launched.into_iter().find(|(g, _, _)| *g == group)?;
    // What the client wrote before its first evaluation is not an answer's.
    let seen = std::fs::metadata(&log).map_or(0, |m| m.len());
    Some(Launched {
        slot,
        group,
        log,
        seen,
        since: seen,
    })
}

/// Whether `pattern` is in what `launched` wrote to its log since the last
/// look (a pattern cut by the previous look's end is found too).
fn log_shows(launched: &mut Launched, pattern: &str) -> bool {
    use std::io::{Seek, SeekFrom};
    let Ok(mut file) = std::fs::File::open(&launched.log) else {
        return false;
    };
    let start = launched.seen.saturating_sub(pattern.len() as u64);
    let mut text = Vec::new();
    if file.seek(SeekFrom::Start(start)).is_err() || file.read_to_end(&mut text).is_err() {
        return false;
    }
    launched.seen = start + text.len() as u64;
    let needle = pattern.as_bytes();
    !needle.is_empty() && text.windows(needle.len()).any(|w| w == needle)
}

/// Whether process `pid` exists and has not ended (a zombie has), from `/proc/PID/stat`.
fn running(pid: u32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    // "PID (COMM) STATE …"; COMM may hold spaces and parentheses.
    stat.rfind(')')
        .and_then(|k| stat[k + 1..].split_whitespace().next())
        .is_some_and(|state| state != "Z" && state != "X")
}

/// The last non-empty line of `log` written after its first `since`
/// bytes, leaving out curvhop's own notes (`curvhop: …`); at most
/// [`QUOTED_LINE`] characters of it.
fn last_log_line(log: &Path, since: u64) -> Option<String> {
    use std::io::{Seek, SeekFrom};
    let mut file = std::fs::File::open(log).ok()?;
    let length = file.metadata().ok()?.len();
    file.seek(SeekFrom::Start(since.max(length.saturating_sub(LOG_TAIL))))
        .ok()?;
    let mut bytes = Vec::new();
    file.take(LOG_TAIL).read_to_end(&mut bytes).ok()?;
    let text = String::from_utf8_lossy(&bytes);
    let line = text
        .lines()
        .map(str::trim)
        .rev()
        .find(|line| !line.is_empty() && !line.starts_with("curvhop: "))?;
    Some(if line.chars().count() > QUOTED_LINE {
        line.chars().take(QUOTED_LINE).chain(['…']).collect()
    } else {
        line.to_string()
    })
}

/// The process group of process `pid`, from `/proc/PID/stat`.
fn process_group(pid: u32) -> Option<u32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // "PID (COMM) STATE PPID PGRP …"; COMM may hold spaces and parentheses.
    let after = &stat[stat.rfind(')')? + 1..];
    after.split_whitespace().nth(2)?.parse().ok()
}

/// The pid of the process in one of `groups` that holds the client end of
/// the local TCP connection `stream`.
fn tcp_peer_pid(stream: &TcpStream, groups: &[u32]) -> Option<u32> {
    let (ours, theirs) = (stream.local_addr().ok()?, stream.peer_addr().ok()?);
    let inode = tcp_socket_inode(theirs, ours)?;
    let link = PathBuf::from(format!("socket:[{inode}]"));
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|n| n.parse::<u32>().ok())
        else {
            continue;
        };
        if !process_group(pid).is_some_and(|g| groups.contains(&g)) {
            continue;
        }
        let Ok(fds) = std::fs::read_dir(entry.path().join("fd")) else {
            continue;
        };
        if fds
            .flatten()
            .any(|fd| std::fs::read_link(fd.path()).is_ok_and(|target| target == link))
        {
            return Some(pid);
        }
    }
    None
}

/// The inode of the TCP socket whose local end is `local` and remote end
/// `remote`, from `/proc/net/tcp` or `/proc/net/tcp6`.
fn tcp_socket_inode(local: SocketAddr, remote: SocketAddr) -> Option<u64> {
    // The kernel prints addresses as 32-bit words in host byte order.
    let hex = |address: SocketAddr| -> String {
        let words: Vec<u8> = match address.ip() {
            std::net::IpAddr::V4(ip) => ip.octets().to_vec(),
            std::net::IpAddr::V6(ip) => ip.octets().to_vec(),
        };
        let mut text: String = words
            .chunks_exact(4)
            .map(|w| format!("{:08X}", u32::from_ne_bytes([w[0], w[1], w[2], w[3]])))
            .collect();
        text.push_str(&format!(":{:04X}", address.port()));
        text
    };
    let (local, remote) = (hex(local), hex(remote));
    ["/proc/net/tcp", "/proc/net/tcp6"]
        .iter()
        .find_map(|table| {
            std::fs::read_to_string(table)
                .ok()?
                .lines()
                .skip(1)
                .find_map(|line| {
                    let fields: Vec<&str> = line.split_whitespace().collect();
                    (fields.len() > 9 && fields[1] == local && fields[2] == remote)
                        .then(|| fields[9].parse().ok())
                        .flatten()
                })
        })
}

/// `template` with `{address}`, `{name}`, `{port}` and `{cwd}` replaced.
pub fn substitute(template: &str, address: &Address) -> String {
    let cwd = std::env::current_dir()
        .map(|d| d.display().to_string())
        .unwrap_or_else(|_| ".".into());
    let (address, name, port) = match address {
        Address::Unix(path) => (path.display().to_string(), unix_name(path), String::new()),
        Address::Tcp { host, port } => (host.clone(), String::new(), port.to_string()),
    };
    template
        .replace("{address}", &address)
        .replace("{name}", &name)
        .replace("{port}", &port)
        .replace("{cwd}", &cwd)
}

/// NAME of `/tmp/ipi_NAME`, else the socket path itself.
fn unix_name(path: &Path) -> String {
    let text = path.display().to_string();
    match text.strip_prefix("/tmp/ipi_") {
        Some(name) => name.to_string(),
        None => text,
    }
}

/// Remove a socket file left at `path` by an earlier run; refuse other files.
fn remove_stale_socket(path: &Path) -> Result<(), String> {
    match std::fs::symlink_metadata(path) {
        Err(error) if error.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(error) => Err(format!("{}: {error}", path.display())),
        Ok(metadata) if metadata.file_type().is_socket() => {
            // A live server there answers a connection: do not steal its socket.
            if UnixStream::connect(path).is_ok() {
                return Err(format!(
                    "{} is in use by another server (another curvhop or i-PI run?)",
                    path.display()
                ));
            }
            std::fs::remove_file(path)
                .map_err(|error| format!("cannot remove the stale {}: {error}", path.display()))
        }
        Ok(_) => Err(format!(
            "{} exists and is not a socket: not removing it",
            path.display()
        )),
    }
}

/// Listen on a Unix socket at `path` that only its owner can connect to.
///
/// A socket is bound with the permissions the umask leaves (usually 0755
/// or 0775: connectable by anyone), and changing them afterwards leaves a
/// moment in which another user could connect. So the socket is bound in a
/// fresh directory that only the owner can enter, made owner-only there, and
/// then renamed to `path` (a listening socket keeps listening under its new
/// name).
fn bind_owner_only(path: &Path) -> Result<UnixListener, String> {
    use std::os::unix::fs::DirBuilderExt;
    let parent = path.parent().unwrap_or(Path::new("/"));
    let private = (0..100u32)
        .find_map(|k| {
            let directory = parent.join(format!(".curvhop-{}-{k}", std::process::id()));
            std::fs::DirBuilder::new()
                .mode(0o700)
                .create(&directory)
                .ok()
                .map(|()| directory)
        })
        .ok_or_else(|| format!("cannot make a private directory in {}", parent.display()))?;
    let staged = private.join("s");
    let result = (|| {
        let listener = UnixListener::bind(&staged)
            .map_err(|error| format!("cannot listen at {}: {error}", path.display()))?;
        std::fs::set_permissions(&staged, std::fs::Permissions::from_mode(0o600))
            .map_err(|error| format!("cannot make {} owner-only: {error}", path.display()))?;
        std::fs::rename(&staged, path)
            .map_err(|error| format!("cannot listen at {}: {error}", path.display()))?;
        Ok(listener)
    })();
    let _ = std::fs::remove_file(&staged);
    let _ = std::fs::remove_dir(&private);
    result
}

/// Remove the socket file if it is still the one this server made.
fn remove_own_socket(path: &Path, own: Option<(u64, u64)>) {
    if let (Ok(metadata), Some((dev, ino))) = (std::fs::symlink_metadata(path), own)
        && metadata.dev() == dev
        && metadata.ino() == ino
    {
        let _ = std::fs::remove_file(path);
    }
}

/// A header: `name` space-padded to 12 bytes.
pub fn header(name: &[u8]) -> [u8; HEADER_LENGTH] {
    let mut h = [b' '; HEADER_LENGTH];
    h[..name.len().min(HEADER_LENGTH)].copy_from_slice(&name[..name.len().min(HEADER_LENGTH)]);
    h
}

/// Read a header; anything but printable ASCII is garbage.
fn read_header(stream: &mut Stream, context: &str) -> Result<String, Fault> {
    let mut h = [0u8; HEADER_LENGTH];
    stream.read_exact(&mut h).map_err(|e| fault(context, e))?;
    let text: String = h
        .iter()
        .map(|&b| b as char)
        .collect::<String>()
        .trim_end_matches([' ', '\0'])
        .to_string();
    if text.is_empty() || !text.bytes().all(|b| b.is_ascii_graphic()) {
        let shown: Vec<String> = h.iter().map(|b| format!("{b:02x}")).collect();
        return Err(Fault::Broken(format!(
            "sent garbage instead of a header in answer to {context} (bytes {})",
            shown.join(" ")
        )));
    }
    const KNOWN: [&str; 9] = [
        "STATUS",
        "READY",
        "NEEDINIT",
        "HAVEDATA",
        "INIT",
        "POSDATA",
        "GETFORCE",
        "FORCEREADY",
        "EXIT",
    ];
    if !KNOWN.contains(&text.as_str()) {
        return Err(Fault::Broken(format!(
            "sent `{text}`, not an i-PI header, in answer to {context}"
        )));
    }
    Ok(text)
}

fn transpose(m: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut t = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            t[i][j] = m[j][i];
        }
    }
    t
}

fn scale(m: &[[f64; 3]; 3], factor: f64) -> [[f64; 3]; 3] {
    m.map(|row| row.map(|x| x * factor))
}

/// The inverse of a 3×3 matrix, `None` when it is (numerically) singular.
fn invert(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let c = |i: usize, j: usize| {
        let (i1, i2) = ((i + 1) % 3, (i + 2) % 3);
        let (j1, j2) = ((j + 1) % 3, (j + 2) % 3);
        m[i1][j1] * m[i2][j2] - m[i1][j2] * m[i2][j1]
    };
    let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
    let size = m.iter().flatten().fold(0.0f64, |a, x| a.max(x.abs()));
    if !det.is_finite() || det.abs() <= 1e-12 * size.powi(3) || size == 0.0 {
        return None;
    }
    let mut inverse = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            // Adjugate: transposed cofactors.
            inverse[i][j] = c(j, i) / det;
        }
    }
    Some(inverse)
}

/// The cube sent for structures without a cell (rows, Å; see the module docs).
fn vacuum_cell(reference: &Structure) -> [[f64; 3]; 3] {
    let mut extent = 0.0f64;
    for k in 0..3 {
        let (low, high) = reference
            .positions
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
                (l.min(p[k]), h.max(p[k]))
            });
        if high >= low {
            extent = extent.max(high - low);
        }
    }
    let edge = extent + 2.0 * VACUUM;
    [[edge, 0.0, 0.0], [0.0, edge, 0.0], [0.0, 0.0, edge]]
}
