//! A model computed in a child process (a *worker*), so that a crash of
//! foreign code kills the worker, not the caller.
//!
//! libxtb 6.5.1 can corrupt its heap and die (SIGSEGV, or glibc's "double
//! free or corruption" abort) on some GFN-FF topologies — see
//! `BENCHMARKS.md`, section xtb, for the call sequence. In-process, that
//! ends the whole search. [`WorkerPotential`] runs the model in a worker
//! process of a program that calls [`serve_stdio`] (the `curvhop` program's
//! hidden `curvhop worker` subcommand) and talks to it over its stdin and
//! stdout. A worker that dies makes that call return
//! [`PotentialError::WorkerDied`], naming the model and the signal; the
//! next call starts a new worker.
//!
//! **Protocol** (all integers and reals little-endian; `u32` lengths):
//!
//! - hello, parent → worker: `b"CHW1"`, `u32` length, the model's
//!   [`PotentialConfig`] and the reference [`Structure`] as one JSON object;
//!   worker → parent: `0` and the model's name (`u32` length, UTF-8), or `1`
//!   and a JSON [`PotentialError`] when the model cannot be built;
//! - begin a relaxation, parent → worker: `b'B'`, a structure; no reply;
//! - evaluate, parent → worker: `b'E'`, a structure; worker → parent: `0`,
//!   the energy (`f64`, eV) and 3N forces (`f64`, eV/Å, x y z per atom), or
//!   `1` and a JSON [`PotentialError`];
//! - a structure: `u32` N, N atomic numbers (`u8`), the fixed mask (N
//!   bytes 0/1), pbc (3 bytes), `1` and 9 `f64` cell vectors (Å, rows) or
//!   `0`, 3N `f64` positions (Å).
//!
//! Tags, info and per-atom arrays are not sent: models resolve selections
//! on the reference structure when they are built, never per call.
//!
//! **Relaxations.** [`Potential::begin_relaxation`] is recorded per thread
//! (as [`crate::xtb::Xtb`] does) and sent to the worker before the next
//! evaluation of a relaxation the worker has not yet been told about, so a
//! restarted worker always computes an evaluation within its own
//! relaxation: with xtb, results do not depend on whether a worker was
//! restarted in between.
//!
//! **Scratch.** Each worker runs in a private directory of its own
//! (`$TMPDIR/curvhop-worker-PID-N`), where libxtb's setup files land and
//! where its stderr is kept (`stderr.txt`, whose last lines a death
//! reports); it is also the worker's `TMPDIR`, so an [`crate::xtb::Xtb`]
//! in the worker makes its scratch directory there. The directory is
//! removed when the worker ends.
//!
//! **One worker per thread.** Each thread that calls a [`WorkerPotential`]
//! gets a worker of its own, started at its first call and ended with the
//! thread (or when the model is dropped, for the thread that drops it).
//! Walkers relaxing on their own threads therefore compute in parallel —
//! in-process, libxtb serializes them — and each relaxation runs from
//! start to end on one worker, so the numbers never depend on how the
//! threads' calls interleave. The price is a worker start (loading libxtb)
//! per thread: the search starts its walkers' threads anew in each round.
//!
//! **Test hooks.** `CURVHOP_WORKER_SEGV_AT=N` makes a worker raise a real
//! SIGSEGV at its N-th evaluation; `N:PATH` does so only while `PATH` does
//! not exist, creating it first, so that exactly one worker dies.
//! `CURVHOP_WORKER_HANG_AT` (same values) makes it hang there instead,
//! never answering, as an engine stuck in a loop (for `timeout`).

// Raising a real signal and keeping fd 1 for the protocol need libc.
#![allow(unsafe_code)]

use std::cell::RefCell;
use std::collections::HashMap;
use std::ffi::OsString;
use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use atoms::{Cell, Structure};
use serde::{Deserialize, Serialize};

use crate::relaxation::RelaxationTracker;
use crate::{Potential, PotentialConfig, PotentialError, check_buffer};

/// The first bytes of the hello, naming the protocol and its version.
pub const MAGIC: &[u8; 4] = b"CHW1";

/// The environment variable of the test hook (see the module docs).
pub const SEGV_VARIABLE: &str = "CURVHOP_WORKER_SEGV_AT";

/// The environment variable of the hang test hook (see the module docs).
pub const HANG_VARIABLE: &str = "CURVHOP_WORKER_HANG_AT";

/// The worker's stderr file in its scratch directory.
const STDERR_FILE: &str = "stderr.txt";

/// A request: begin a relaxation.
const BEGIN: u8 = b'B';
/// A request: evaluate energy and forces.
const EVALUATE: u8 = b'E';
/// A reply: success.
const OK: u8 = 0;
/// A reply: a [`PotentialError`] follows.
const FAILED: u8 = 1;

/// How to start a worker: a program and its arguments.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WorkerCommand {
    /// The program, e.g. `std::env::current_exe()` for `curvhop`.
    pub program: PathBuf,
    /// Its arguments, e.g. `["worker"]`.
    pub args: Vec<OsString>,
}

impl WorkerCommand {
    /// `program worker`: the curvhop program's worker subcommand.
    pub fn curvhop(program: impl Into<PathBuf>) -> Self {
        Self {
            program: program.into(),
            args: vec!["worker".into()],
        }
    }
}

/// The hello's JSON body.
#[derive(Serialize, Deserialize)]
struct Hello {
    config: PotentialConfig,
    reference: Structure,
}

/// A running worker and its pipes.
struct Worker {
    child: Child,
    input: BufWriter<ChildStdin>,
    output: BufReader<ChildStdout>,
    scratch: PathBuf,
    /// The relaxation the worker was last told about.
    relaxation: Option<u64>,
}

impl Worker {
    /// End the worker (if it still runs) and give how it ended.
    fn reap(&mut self) -> io::Result<ExitStatus> {
        // A worker whose pipe closed is exiting: give it a moment, so that
        // its own status (a signal, an exit code) is what is reported.
        for _ in 0..400 {
            if let Some(status) = self.child.try_wait()? {
                return Ok(status);
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        // Killing a process that already exited does not change its status.
        let _ = self.child.kill();
        self.child.wait()
    }

    /// End a worker that is not needed any more, at once.
    fn end(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.end();
        let _ = std::fs::remove_dir_all(&self.scratch);
    }
}

/// Ids of [`WorkerPotential`]s, unique in the process.
static NEXT_MODEL: AtomicU64 = AtomicU64::new(1);

thread_local! {
    /// This thread's workers, by model id: each thread computes on a worker
    /// of its own, which ends with the thread (see the module docs).
    static WORKERS: RefCell<HashMap<u64, Worker>> = RefCell::new(HashMap::new());
}

/// A model computed in worker processes, one per calling thread (see the module docs).
pub struct WorkerPotential {
    id: u64,
    name: String,
    command: WorkerCommand,
    hello: Vec<u8>,
    atoms: usize,
    relaxations: RelaxationTracker,
    started: AtomicUsize,
    timeout: Option<Duration>,
}

impl std::fmt::Debug for WorkerPotential {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorkerPotential")
            .field("name", &self.name)
            .field("command", &self.command)
            .finish_non_exhaustive()
    }
}

impl WorkerPotential {
    /// Start a worker with `command` computing `config` built for `reference`;
    /// the model's build errors (e.g. libxtb missing) come back as they are.
    pub fn new(
        command: WorkerCommand,
        config: &PotentialConfig,
        reference: &Structure,
    ) -> Result<Self, PotentialError> {
        let hello = serde_json::to_vec(&Hello {
            config: config.clone(),
            reference: reference.clone(),
        })
        .map_err(|error| PotentialError::Engine {
            model: config.kind().into(),
            message: format!("cannot encode the worker's model: {error}"),
        })?;
        let mut model = Self {
            id: NEXT_MODEL.fetch_add(1, Ordering::Relaxed),
            name: config.kind().to_string(),
            command,
            hello,
            atoms: reference.len(),
            relaxations: RelaxationTracker::new(),
            started: AtomicUsize::new(0),
            timeout: None,
        };
        // The first worker, started here so that build errors show at once,
        // serves the constructing thread.
        let (worker, name) = model.start()?;
        model.name = name;
        WORKERS.with(|workers| workers.borrow_mut().insert(model.id, worker));
        Ok(model)
    }

    /// Give up on an evaluation whose reply has not come after `timeout`
    /// (`None`: wait as long as it takes, the default): the worker is killed
    /// and the call fails with [`PotentialError::WorkerDied`], as if it had
    /// crashed, so that a hanging engine costs one step, not the search.
    pub fn with_timeout(mut self, timeout: Option<Duration>) -> Self {
        self.timeout = timeout;
        self
    }

    /// How many workers have been started (one per calling thread, plus restarts after deaths).
    pub fn workers_started(&self) -> usize {
        self.started.load(Ordering::Relaxed)
    }

    /// The process id of the calling thread's worker, if it has one running.
    pub fn worker_pid(&self) -> Option<u32> {
        WORKERS.with(|workers| workers.borrow().get(&self.id).map(|w| w.child.id()))
    }

    fn engine_error(&self, message: String) -> PotentialError {
        PotentialError::Engine {
            model: self.name.clone(),
            message,
        }
    }

    /// Spawn a worker in a new scratch directory and say hello; the worker and the model's name.
    fn start(&self) -> Result<(Worker, String), PotentialError> {
        self.started.fetch_add(1, Ordering::Relaxed);
        // Unique in the process: several models (composite parts) may run workers.
        let scratch = crate::new_scratch_directory("worker")
            .map_err(|message| self.engine_error(format!("the worker's scratch: {message}")))?;
        let stderr = File::create(scratch.join(STDERR_FILE)).map_err(|error| {
            self.engine_error(format!(
                "cannot make {}: {error}",
                scratch.join(STDERR_FILE).display()
            ))
        })?;
        let spawned = Command::new(&self.command.program)
            .args(&self.command.args)
            .current_dir(&scratch)
            // The worker's own temporary files (xtb's scratch) go with its directory.
            .env("TMPDIR", &scratch)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn();
        let mut child = match spawned {
            Ok(child) => child,
            Err(error) => {
                let _ = std::fs::remove_dir_all(&scratch);
                return Err(self.engine_error(format!(
                    "cannot start the worker {}: {error}",
                    self.command.program.display()
                )));
            }
        };
        let (Some(input), Some(output)) = (child.stdin.take(), child.stdout.take()) else {
            return Err(self.engine_error("the worker has no pipes".into()));
        };
        let mut worker = Worker {
            child,
            input: BufWriter::new(input),
            output: BufReader::new(output),
            scratch,
            relaxation: None,
        };
        let exchanged = (|| -> io::Result<Result<String, PotentialError>> {
            worker.input.write_all(MAGIC)?;
            write_bytes(&mut worker.input, &self.hello)?;
            worker.input.flush()?;
            match read_u8(&mut worker.output)? {
                OK => Ok(Ok(String::from_utf8_lossy(&read_bytes(
                    &mut worker.output,
                )?)
                .into())),
                FAILED => Ok(Err(read_error(&mut worker.output)?)),
                other => Err(io::Error::other(format!("reply {other} to hello"))),
            }
        })();
        match exchanged {
            Ok(Ok(name)) => Ok((worker, name)),
            Ok(Err(error)) => Err(error),
            Err(error) => Err(self.death(&mut worker, &error)),
        }
    }

    /// The error for a worker that broke off the exchange with `error`.
    fn death(&self, worker: &mut Worker, error: &io::Error) -> PotentialError {
        let pid = worker.child.id();
        let pipe = matches!(
            error.kind(),
            io::ErrorKind::UnexpectedEof | io::ErrorKind::BrokenPipe
        );
        let status = if error.kind() == io::ErrorKind::TimedOut {
            worker.end();
            format!("killed by curvhop: {error}")
        } else if pipe {
            match worker.reap() {
                Ok(status) => describe(status),
                Err(wait) => format!("lost ({error}; waiting for it: {wait})"),
            }
        } else {
            // A worker that sent garbage was alive: say so, and that it was ended.
            worker.end();
            format!("ended by curvhop after an unreadable reply ({error})")
        };
        let last = last_words(&worker.scratch.join(STDERR_FILE));
        PotentialError::WorkerDied {
            model: self.name.clone(),
            pid,
            status: if last.is_empty() {
                status
            } else {
                format!("{status}; its stderr ended: {last}")
            },
        }
    }
}

/// An exit status in words: `killed by signal 11 (SIGSEGV)`, `exited with status 3`.
pub fn describe(status: ExitStatus) -> String {
    if let Some(signal) = status.signal() {
        let name = match signal {
            libc::SIGSEGV => " (SIGSEGV)",
            libc::SIGABRT => " (SIGABRT)",
            libc::SIGBUS => " (SIGBUS)",
            libc::SIGFPE => " (SIGFPE)",
            libc::SIGILL => " (SIGILL)",
            libc::SIGKILL => " (SIGKILL)",
            libc::SIGTERM => " (SIGTERM)",
            libc::SIGINT => " (SIGINT)",
            _ => "",
        };
        let core = if status.core_dumped() {
            ", core dumped"
        } else {
            ""
        };
        format!("killed by signal {signal}{name}{core}")
    } else {
        match status.code() {
            Some(code) => format!("exited with status {code}"),
            None => format!("ended ({status})"),
        }
    }
}

/// The last lines of a worker's stderr, one line of at most ~300 characters.
fn last_words(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect();
    let tail = lines[lines.len().saturating_sub(3)..].join(" | ");
    let chars: Vec<char> = tail.chars().collect();
    if chars.len() > 300 {
        chars[chars.len() - 300..].iter().collect()
    } else {
        tail
    }
}

impl Potential for WorkerPotential {
    fn name(&self) -> &str {
        &self.name
    }

    fn begin_relaxation(&self, start: &Structure) {
        self.relaxations.begin(start);
    }

    fn energy_forces(
        &self,
        structure: &Structure,
        forces: &mut [[f64; 3]],
    ) -> Result<f64, PotentialError> {
        check_buffer(structure, forces)?;
        if structure.len() != self.atoms {
            return Err(PotentialError::Unsupported {
                model: self.name.clone(),
                reason: format!(
                    "the worker's model was built for {} atoms and is given {}",
                    self.atoms,
                    structure.len()
                ),
            });
        }
        let relaxation = self.relaxations.current();
        // Out of the map for the call, so that no borrow spans it; put back
        // after a complete exchange only (a panic mid-call drops it).
        let mut worker = match WORKERS.with(|workers| workers.borrow_mut().remove(&self.id)) {
            Some(worker) => worker,
            // This thread's first call, or its worker died: start one, here.
            None => self.start()?.0,
        };
        let exchanged = (|worker: &mut Worker| -> io::Result<Result<f64, PotentialError>> {
            if let Some(r) = &relaxation
                && worker.relaxation != Some(r.token)
            {
                worker.input.write_all(&[BEGIN])?;
                write_structure(&mut worker.input, &r.start)?;
                worker.relaxation = Some(r.token);
            }
            worker.input.write_all(&[EVALUATE])?;
            write_structure(&mut worker.input, structure)?;
            worker.input.flush()?;
            if let Some(timeout) = self.timeout {
                wait_for_reply(&worker.output, timeout)?;
            }
            match read_u8(&mut worker.output)? {
                OK => {
                    let energy = read_f64(&mut worker.output)?;
                    for force in forces.iter_mut() {
                        for x in force.iter_mut() {
                            *x = read_f64(&mut worker.output)?;
                        }
                    }
                    Ok(Ok(energy))
                }
                FAILED => Ok(Err(read_error(&mut worker.output)?)),
                other => Err(io::Error::other(format!("reply {other} to an evaluation"))),
            }
        })(&mut worker);
        match exchanged {
            Ok(result) => {
                WORKERS.with(|workers| workers.borrow_mut().insert(self.id, worker));
                result
            }
            Err(error) => Err(self.death(&mut worker, &error)),
        }
    }
}

impl Drop for WorkerPotential {
    fn drop(&mut self) {
        // This thread's worker ends now; other threads' end with them.
        let _ = WORKERS.try_with(|workers| workers.borrow_mut().remove(&self.id));
    }
}

/// Wait until the worker's reply begins (or its pipe closes), at most
/// `timeout`; an error of kind `TimedOut` when it does not. The reply is
/// written in one go once the evaluation is done, so only its start can
/// take long.
fn wait_for_reply(output: &BufReader<ChildStdout>, timeout: Duration) -> io::Result<()> {
    use std::os::fd::AsRawFd;
    if !output.buffer().is_empty() {
        return Ok(());
    }
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let mut descriptor = libc::pollfd {
            fd: output.get_ref().as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // Rounded up, so that a wait never ends early.
        let milliseconds = i32::try_from(left.as_nanos().div_ceil(1_000_000)).unwrap_or(i32::MAX);
        // SAFETY: one valid pollfd for the duration of the call.
        let ready = unsafe { libc::poll(&mut descriptor, 1, milliseconds) };
        match ready {
            0 if Instant::now() >= deadline => {
                return Err(io::Error::new(
                    io::ErrorKind::TimedOut,
                    format!(
                        "no reply to an evaluation within the timeout of {} s",
                        timeout.as_secs_f64()
                    ),
                ));
            }
            0 => {}
            n if n > 0 => return Ok(()),
            _ => {
                let error = io::Error::last_os_error();
                if error.kind() != io::ErrorKind::Interrupted {
                    return Err(error);
                }
            }
        }
    }
}

fn write_u32(out: &mut impl Write, value: usize) -> io::Result<()> {
    let value = u32::try_from(value).map_err(|_| io::Error::other("message too long"))?;
    out.write_all(&value.to_le_bytes())
}

fn write_bytes(out: &mut impl Write, bytes: &[u8]) -> io::Result<()> {
    write_u32(out, bytes.len())?;
    out.write_all(bytes)
}

fn write_f64(out: &mut impl Write, value: f64) -> io::Result<()> {
    out.write_all(&value.to_le_bytes())
}

fn read_u8(input: &mut impl Read) -> io::Result<u8> {
    let mut byte = [0u8; 1];
    input.read_exact(&mut byte)?;
    Ok(byte[0])
}

fn read_u32(input: &mut impl Read) -> io::Result<usize> {
    let mut bytes = [0u8; 4];
    input.read_exact(&mut bytes)?;
    Ok(u32::from_le_bytes(bytes) as usize)
}

fn read_f64(input: &mut impl Read) -> io::Result<f64> {
    let mut bytes = [0u8; 8];
    input.read_exact(&mut bytes)?;
    Ok(f64::from_le_bytes(bytes))
}

/// At most this many bytes in one length-prefixed message (a JSON error or hello).
const MAX_MESSAGE: usize = 1 << 30;

fn read_bytes(input: &mut impl Read) -> io::Result<Vec<u8>> {
    let length = read_u32(input)?;
    if length > MAX_MESSAGE {
        return Err(io::Error::other(format!("a message of {length} bytes")));
    }
    let mut bytes = vec![0u8; length];
    input.read_exact(&mut bytes)?;
    Ok(bytes)
}

fn read_error(input: &mut impl Read) -> io::Result<PotentialError> {
    let bytes = read_bytes(input)?;
    serde_json::from_slice(&bytes)
        .map_err(|error| io::Error::other(format!("error reply: {error}")))
}

fn write_error(out: &mut impl Write, error: &PotentialError) -> io::Result<()> {
    let json = serde_json::to_vec(error).map_err(io::Error::other)?;
    out.write_all(&[FAILED])?;
    write_bytes(out, &json)
}

fn write_structure(out: &mut impl Write, structure: &Structure) -> io::Result<()> {
    write_u32(out, structure.len())?;
    out.write_all(&structure.numbers)?;
    let fixed: Vec<u8> = (0..structure.len())
        .map(|i| u8::from(structure.fixed.get(i).copied().unwrap_or(false)))
        .collect();
    out.write_all(&fixed)?;
    out.write_all(&structure.pbc.map(u8::from))?;
    match &structure.cell {
        Some(cell) => {
            out.write_all(&[1])?;
            for x in cell.vectors().iter().flatten() {
                write_f64(out, *x)?;
            }
        }
        None => out.write_all(&[0])?,
    }
    for x in structure.positions.iter().flatten() {
        write_f64(out, *x)?;
    }
    Ok(())
}

/// At most this many atoms in one structure message.
const MAX_ATOMS: usize = 10_000_000;

fn read_structure(input: &mut impl Read) -> io::Result<Structure> {
    let n = read_u32(input)?;
    if n > MAX_ATOMS {
        return Err(io::Error::other(format!("a structure of {n} atoms")));
    }
    let mut numbers = vec![0u8; n];
    input.read_exact(&mut numbers)?;
    let mut fixed = vec![0u8; n];
    input.read_exact(&mut fixed)?;
    let mut pbc = [0u8; 3];
    input.read_exact(&mut pbc)?;
    let cell = match read_u8(input)? {
        0 => None,
        1 => {
            let mut vectors = [[0.0; 3]; 3];
            for row in &mut vectors {
                for x in row.iter_mut() {
                    *x = read_f64(input)?;
                }
            }
            Some(Cell::new(vectors))
        }
        other => return Err(io::Error::other(format!("cell flag {other}"))),
    };
    let mut positions = vec![[0.0; 3]; n];
    for p in &mut positions {
        for x in p.iter_mut() {
            *x = read_f64(input)?;
        }
    }
    let mut structure = Structure::new(numbers, positions);
    structure.fixed = fixed.iter().map(|&b| b != 0).collect();
    structure.pbc = pbc.map(|b| b != 0);
    structure.cell = cell;
    Ok(structure)
}

/// Why a worker stopped serving.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// The pipes failed (other than the parent closing stdin, which ends a worker normally).
    #[error("worker pipes: {0}")]
    Io(String),
    /// The parent sent something that is not this protocol.
    #[error("worker protocol: {0}")]
    Protocol(String),
}

/// A test hook's setting (`variable` is [`SEGV_VARIABLE`] or
/// [`HANG_VARIABLE`]): the evaluation to act at and the optional marker file.
fn hook_setting(variable: &str) -> Result<Option<(usize, Option<PathBuf>)>, WorkerError> {
    let Some(value) = std::env::var_os(variable) else {
        return Ok(None);
    };
    let value = value.to_string_lossy().into_owned();
    let (count, marker) = match value.split_once(':') {
        Some((count, marker)) => (count, Some(PathBuf::from(marker))),
        None => (value.as_str(), None),
    };
    let count = count.trim().parse().map_err(|_| {
        WorkerError::Protocol(format!(
            "{variable}={value}: expected N or N:PATH with N a positive integer"
        ))
    })?;
    Ok(Some((count, marker)))
}

/// Serve one model over `input` and `output` until `input` ends (the worker's loop).
pub fn serve(input: impl Read, output: impl Write) -> Result<(), WorkerError> {
    let mut input = BufReader::new(input);
    let mut output = BufWriter::new(output);
    let io = |error: io::Error| WorkerError::Io(error.to_string());
    let hook = hook_setting(SEGV_VARIABLE)?;
    let hang = hook_setting(HANG_VARIABLE)?;
    let mut magic = [0u8; 4];
    input.read_exact(&mut magic).map_err(io)?;
    if &magic != MAGIC {
        return Err(WorkerError::Protocol(format!(
            "expected the hello {MAGIC:?}, got {magic:?}"
        )));
    }
    let hello: Hello = serde_json::from_slice(&read_bytes(&mut input).map_err(io)?)
        .map_err(|error| WorkerError::Protocol(format!("hello: {error}")))?;
    let model = match hello.config.build(&hello.reference) {
        Ok(model) => {
            output.write_all(&[OK]).map_err(io)?;
            write_bytes(&mut output, model.name().as_bytes()).map_err(io)?;
            output.flush().map_err(io)?;
            model
        }
        Err(error) => {
            write_error(&mut output, &error).map_err(io)?;
            output.flush().map_err(io)?;
            return Ok(());
        }
    };
    let mut evaluations = 0usize;
    let mut forces = Vec::new();
    loop {
        let mut tag = [0u8; 1];
        match input.read(&mut tag) {
            Ok(0) => return Ok(()),
            Ok(_) => {}
            Err(error) if error.kind() == io::ErrorKind::Interrupted => continue,
            Err(error) => return Err(io(error)),
        }
        match tag[0] {
            BEGIN => {
                let start = read_structure(&mut input).map_err(io)?;
                model.begin_relaxation(&start);
            }
            EVALUATE => {
                let structure = read_structure(&mut input).map_err(io)?;
                evaluations += 1;
                if let Some((at, marker)) = &hook
                    && evaluations == *at
                {
                    crash_unless_marked(marker.as_deref());
                }
                if let Some((at, marker)) = &hang
                    && evaluations == *at
                    && first_time(marker.as_deref())
                {
                    eprintln!("{HANG_VARIABLE}: hanging");
                    loop {
                        std::thread::sleep(std::time::Duration::from_secs(3600));
                    }
                }
                forces.clear();
                forces.resize(structure.len(), [0.0; 3]);
                match model.energy_forces(&structure, &mut forces) {
                    Ok(energy) => {
                        output.write_all(&[OK]).map_err(io)?;
                        write_f64(&mut output, energy).map_err(io)?;
                        for x in forces.iter().flatten() {
                            write_f64(&mut output, *x).map_err(io)?;
                        }
                    }
                    Err(error) => write_error(&mut output, &error).map_err(io)?,
                }
                output.flush().map_err(io)?;
            }
            other => {
                return Err(WorkerError::Protocol(format!("unknown request {other}")));
            }
        }
    }
}

/// Whether a test hook acts: always without a marker; with one, only while
/// it does not exist (then it is created, so the hook acts once).
fn first_time(marker: Option<&Path>) -> bool {
    match marker {
        None => true,
        Some(marker) if marker.exists() => false,
        Some(marker) => {
            let _ = std::fs::write(marker, b"worker hook acted here\n");
            true
        }
    }
}

/// The test hook: raise SIGSEGV, unless `marker` exists (then create it first).
fn crash_unless_marked(marker: Option<&Path>) {
    if !first_time(marker) {
        return;
    }
    eprintln!("{SEGV_VARIABLE}: raising SIGSEGV");
    // Rust's runtime handles SIGSEGV (to report stack overflows) and returns
    // from a signal it did not cause, so restore the default action first.
    // SAFETY: signal and raise have no preconditions; SIGSEGV's default
    // action ends the process.
    unsafe {
        libc::signal(libc::SIGSEGV, libc::SIG_DFL);
        libc::raise(libc::SIGSEGV);
    }
}

/// [`serve`] on the process's stdin and stdout, with fd 1 first moved out
/// of the way (to stderr) so that stray prints of foreign code (Fortran
/// writes to unit 6) cannot corrupt the protocol.
pub fn serve_stdio() -> Result<(), WorkerError> {
    use std::os::fd::FromRawFd;
    // SAFETY: dup and dup2 on the standard descriptors, checked for failure;
    // the duplicate is owned by the File from here on, and nothing else uses fd 1.
    let protocol = unsafe {
        let duplicate = libc::dup(1);
        if duplicate < 0 || libc::dup2(2, 1) < 0 {
            return Err(WorkerError::Io(format!(
                "cannot set up the protocol descriptor: {}",
                io::Error::last_os_error()
            )));
        }
        File::from_raw_fd(duplicate)
    };
    serve(io::stdin().lock(), protocol)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn structures_round_trip_through_the_protocol() {
        let mut s = Structure::new(vec![8, 1], vec![[0.0, 0.5, -1.0], [0.96, 0.0, 1e-300]]);
        s.fixed = vec![true, false];
        s.pbc = [true, false, true];
        s.cell = Some(Cell::new([
            [5.0, 0.0, 0.0],
            [0.1, 6.0, 0.0],
            [0.0, 0.0, 7.0],
        ]));
        let mut bytes = Vec::new();
        write_structure(&mut bytes, &s).expect("in memory");
        let back = read_structure(&mut bytes.as_slice()).expect("decodes");
        assert_eq!(back.numbers, s.numbers);
        assert_eq!(back.positions, s.positions);
        assert_eq!(back.fixed, s.fixed);
        assert_eq!(back.pbc, s.pbc);
        assert_eq!(back.cell, s.cell);
        // A truncated message is an error, not a short structure.
        assert!(read_structure(&mut &bytes[..bytes.len() - 1]).is_err());
    }

    #[test]
    fn errors_round_trip_as_json() {
        let error = PotentialError::NonFinite {
            model: "xtb:gfnff".into(),
        };
        let mut bytes = Vec::new();
        write_error(&mut bytes, &error).expect("in memory");
        assert_eq!(bytes[0], FAILED);
        assert_eq!(read_error(&mut &bytes[1..]).ok(), Some(error));
    }

    #[test]
    fn serve_answers_an_evaluation_and_ends_with_its_input() {
        let reference = Structure::new(vec![18, 18], vec![[0.0; 3], [0.0, 0.0, 1.2]]);
        let hello = serde_json::to_vec(&Hello {
            config: PotentialConfig::from_spec("lj").expect("lj"),
            reference: reference.clone(),
        })
        .expect("json");
        let mut request = MAGIC.to_vec();
        write_bytes(&mut request, &hello).expect("in memory");
        request.push(BEGIN);
        write_structure(&mut request, &reference).expect("in memory");
        request.push(EVALUATE);
        write_structure(&mut request, &reference).expect("in memory");
        let mut reply = Vec::new();
        serve(request.as_slice(), &mut reply).expect("serves");
        let mut r = reply.as_slice();
        assert_eq!(read_u8(&mut r).ok(), Some(OK));
        assert_eq!(read_bytes(&mut r).ok().as_deref(), Some(&b"lj"[..]));
        assert_eq!(read_u8(&mut r).ok(), Some(OK));
        let energy = read_f64(&mut r).expect("energy");
        let mut expected = vec![[0.0; 3]; 2];
        let lj = crate::LennardJones::default();
        let direct = lj
            .energy_forces(&reference, &mut expected)
            .expect("lj energy");
        assert_eq!(energy, direct);
        for x in expected.iter().flatten() {
            assert_eq!(read_f64(&mut r).ok(), Some(*x));
        }
        assert!(r.is_empty(), "nothing after the reply");
    }

    #[test]
    fn a_worker_that_hangs_is_killed_at_the_timeout_and_its_call_fails() {
        // A "worker" that answers the hello (model name "lj") and then never
        // replies to an evaluation.
        let command = WorkerCommand {
            program: "sh".into(),
            args: vec![
                "-c".into(),
                r"printf '\000\002\000\000\000lj'; exec sleep 60".into(),
            ],
        };
        let reference = Structure::new(vec![18, 18], vec![[0.0; 3], [0.0, 0.0, 1.2]]);
        let config = PotentialConfig::from_spec("lj").expect("lj");
        let model = WorkerPotential::new(command, &config, &reference)
            .expect("the hello is answered")
            .with_timeout(Some(Duration::from_millis(300)));
        let pid = model.worker_pid().expect("a worker runs");
        let started = Instant::now();
        let mut forces = vec![[0.0; 3]; 2];
        let error = model
            .energy_forces(&reference, &mut forces)
            .expect_err("no reply comes");
        let waited = started.elapsed();
        assert!(error.is_worker_death(), "{error}");
        let text = error.to_string();
        assert!(
            text.contains("timeout of 0.3 s") && text.contains("killed by curvhop"),
            "{text}"
        );
        assert!(waited >= Duration::from_millis(300), "{waited:?}");
        assert!(model.worker_pid().is_none(), "the hung worker is gone");
        // SAFETY: kill with signal 0 only asks whether the process exists.
        let alive = unsafe { libc::kill(libc::pid_t::try_from(pid).unwrap_or(0), 0) } == 0;
        assert!(!alive, "worker {pid} was killed and reaped");
    }

    #[test]
    fn exit_statuses_are_described_with_the_signal() {
        assert_eq!(
            describe(ExitStatus::from_raw(libc::SIGSEGV)),
            "killed by signal 11 (SIGSEGV)"
        );
        assert_eq!(
            describe(ExitStatus::from_raw(3 << 8)),
            "exited with status 3"
        );
    }
}
