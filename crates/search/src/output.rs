//! The search directory: `steps.jsonl`, `minima.jsonl`, `minima.extxyz`,
//! `summary.json` and `checkpoint.json`, written by an [`Observer`].
//!
//! Every file but the two logs is replaced atomically (temporary file,
//! fsync, rename), so a kill at any instant leaves the previous complete
//! version. Durability is by group commit ([`GroupCommit`]): the steps log
//! is buffered and, every so many steps or seconds, appended and synced
//! together with the minima found since the last commit (appended to
//! `minima.jsonl`) and a new checkpoint (the logs first, the checkpoint
//! last), which holds only the minima's visit counts, so a commit's
//! checkpoint does not grow with the minima's structures. A kill loses at
//! most the steps since the last commit; a resumed run first cuts both logs
//! back to the lines the checkpoint covers and recomputes the lost steps
//! identically from the seed, so it never duplicates a step or a minimum.
//!
//! Timing fields, which differ between two runs of the same search:
//! `seconds` in `steps.jsonl`, `wall_seconds` in `summary.json` and
//! `elapsed_seconds` in `checkpoint.json`. Everything else is reproducible.

use std::fs::{File, OpenOptions};
use std::io::{self, BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use atoms::InfoValue;
use atoms::io::{replace_file, to_extxyz_string, write_atomic, write_file_atomic};

use crate::basin::{Checkpoint, Search, StepRecord};
use crate::lock::{DirectoryLock, remove_stale_temporaries};
use crate::observe::{Observer, ObserverError};
use minima::store::Minimum;

/// The file names inside a search directory.
pub const STEPS_FILE: &str = "steps.jsonl";
/// Unique minima, lowest first.
pub const MINIMA_FILE: &str = "minima.extxyz";
/// Totals.
pub const SUMMARY_FILE: &str = "summary.json";
/// The state to resume from.
pub const CHECKPOINT_FILE: &str = "checkpoint.json";
/// Every unique minimum as a JSON line, in the order found (the checkpoint's store).
pub const MINIMA_LOG_FILE: &str = "minima.jsonl";

/// Where a checkpoint of format 2 keeps its minima: the first `count` lines
/// of `minima.jsonl` (minimum `k` on line `k + 1`, written with 1 visit),
/// with each one's visits here.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct MinimaLog {
    /// Lines of `minima.jsonl` the checkpoint covers.
    pub count: usize,
    /// Visits of minimum 0, 1, … (`count` values).
    pub visits: Vec<u64>,
}

/// Why a search directory cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// A file could not be read or written.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        error: io::Error,
    },
    /// A new search would overwrite an old one.
    #[error(
        "{0} already holds a search (checkpoint.json); continue it with --resume or choose another --out"
    )]
    Occupied(PathBuf),
    /// The checkpoint cannot be read.
    #[error("{path}: not a curvhop checkpoint: {message}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A line of the steps log is not a step record.
    #[error("{path}:{line}: not a step record: {message}")]
    StepRecord {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A line of the minima log is missing or not the minimum the checkpoint needs.
    #[error("{path}:{line}: {message}")]
    MinimaLog {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The steps log is shorter than the checkpoint says.
    #[error("{path} has {found} lines but the checkpoint covers {expected} steps")]
    ShortLog {
        /// The file.
        path: PathBuf,
        /// Lines needed.
        expected: u64,
        /// Lines present.
        found: u64,
    },
    /// Another run holds the directory's lock ([`crate::lock`]).
    #[error(
        "{directory} is in use by another run{}; wait for it to end, or choose another --out",
        holder.map_or_else(String::new, |pid| format!(" (pid {pid})"))
    )]
    Locked {
        /// The search directory.
        directory: PathBuf,
        /// The holder's process id, as its lock file says.
        holder: Option<u32>,
    },
    /// The output path exists but is not a directory.
    #[error("{0}: not a directory; --out must name a directory (existing or new)")]
    NotADirectory(PathBuf),
    /// A write failed because the file system is full.
    #[error(
        "{path}: no space left on device; {}",
        if *resumable {
            "the last checkpoint is intact: free space, then continue with --resume"
        } else {
            "no checkpoint was written yet, so there is nothing to resume: free space, then run the search again"
        }
    )]
    DiskFull {
        /// The file (or directory) that could not be written.
        path: PathBuf,
        /// Whether the search directory holds a checkpoint to continue from
        /// (not so when the disk filled before a new search's first commit).
        resumable: bool,
    },
}

/// The error for an I/O failure on `path`; a full file system is [`OutputError::DiskFull`].
pub(crate) fn io_error(path: &Path) -> impl Fn(io::Error) -> OutputError + '_ {
    move |error| match error.kind() {
        io::ErrorKind::StorageFull | io::ErrorKind::QuotaExceeded => OutputError::DiskFull {
            path: path.to_path_buf(),
            // Checkpoints are replaced atomically, so one that exists in
            // the search directory (the one holding `path`) is whole.
            resumable: path
                .parent()
                .is_some_and(|directory| directory.join(CHECKPOINT_FILE).is_file()),
        },
        _ => OutputError::Io {
            path: path.to_path_buf(),
            error,
        },
    }
}

/// Read `DIR/checkpoint.json`, with its minima from `DIR/minima.jsonl` when
/// it keeps them there (format 2): the result holds them in `minima`, with
/// their visits, and `minima_log` is `None`, as [`Search::checkpoint`] gives.
pub fn read_checkpoint(directory: &Path) -> Result<Checkpoint, OutputError> {
    let path = directory.join(CHECKPOINT_FILE);
    let text = std::fs::read_to_string(&path).map_err(io_error(&path))?;
    let mut checkpoint: Checkpoint =
        serde_json::from_str(&text).map_err(|e| OutputError::Checkpoint {
            path: path.clone(),
            message: e.to_string(),
        })?;
    if let Some(log) = checkpoint.minima_log.take() {
        if !checkpoint.minima.is_empty() || log.visits.len() != log.count {
            return Err(OutputError::Checkpoint {
                path,
                message: format!(
                    "`minima_log` covers {} minima with {} visit counts, and `minima` holds {}",
                    log.count,
                    log.visits.len(),
                    checkpoint.minima.len()
                ),
            });
        }
        checkpoint.minima = read_minima_log(directory, &log)?;
    }
    Ok(checkpoint)
}

/// Why `--resume` found nothing to continue in a search directory (then the
/// search starts from the beginning): `summary.json`'s `resume_skipped`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NothingToResume {
    /// The directory does not exist.
    MissingDirectory,
    /// The directory is empty but for a lock file or a write's temporary files.
    EmptyDirectory,
    /// The directory holds files but no `checkpoint.json`, e.g. the outputs
    /// of a run killed before its first commit.
    NoCheckpoint,
}

/// A search directory without a checkpoint, as [`find_checkpoint`] found it;
/// its `Display` is the one line that tells the user so.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NoCheckpoint {
    /// The directory, as given.
    pub directory: PathBuf,
    /// Why there is nothing to resume.
    pub reason: NothingToResume,
    /// The search's output files it holds (of a run that ended before its
    /// first checkpoint), which a new search replaces.
    pub outputs: Vec<&'static str>,
}

impl std::fmt::Display for NoCheckpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let directory = self.directory.display();
        match self.reason {
            NothingToResume::MissingDirectory => write!(f, "{directory} does not exist")?,
            NothingToResume::EmptyDirectory => write!(f, "{directory} is empty")?,
            NothingToResume::NoCheckpoint if self.outputs.is_empty() => {
                write!(f, "{directory} has no {CHECKPOINT_FILE}")?
            }
            NothingToResume::NoCheckpoint => write!(
                f,
                "{directory} has no {CHECKPOINT_FILE}, only {} of a run that ended before its first checkpoint (replaced by this run)",
                self.outputs.join(", ")
            )?,
        }
        write!(
            f,
            ": nothing to resume, starting the search from the beginning"
        )
    }
}

/// What `--resume` finds in a search directory.
#[derive(Clone, Debug, PartialEq)]
pub enum Resumable {
    /// The checkpoint to continue from, as [`read_checkpoint`] reads it.
    Checkpoint(Box<Checkpoint>),
    /// No checkpoint: the search is to start from the beginning.
    Nothing(NoCheckpoint),
}

/// The checkpoint of `DIR` ([`read_checkpoint`]), or why there is none: the
/// directory does not exist, is empty, or holds no `checkpoint.json`. Looked
/// at without the directory's lock: [`RunDirectory::open`] takes it and
/// refuses a new search where a checkpoint has appeared meanwhile.
pub fn find_checkpoint(directory: &Path) -> Result<Resumable, OutputError> {
    let nothing = |reason, outputs| {
        Ok(Resumable::Nothing(NoCheckpoint {
            directory: directory.to_path_buf(),
            reason,
            outputs,
        }))
    };
    match std::fs::metadata(directory) {
        Err(error) if error.kind() == io::ErrorKind::NotFound => {
            return nothing(NothingToResume::MissingDirectory, Vec::new());
        }
        Err(error) => return Err(io_error(directory)(error)),
        Ok(metadata) if !metadata.is_dir() => {
            return Err(OutputError::NotADirectory(directory.to_path_buf()));
        }
        Ok(_) => {}
    }
    let path = directory.join(CHECKPOINT_FILE);
    match std::fs::symlink_metadata(&path) {
        Ok(_) => return read_checkpoint(directory).map(|c| Resumable::Checkpoint(Box::new(c))),
        Err(error) if error.kind() == io::ErrorKind::NotFound => {}
        Err(error) => return Err(io_error(&path)(error)),
    }
    let mut names = Vec::new();
    for entry in std::fs::read_dir(directory).map_err(io_error(directory))? {
        let name = entry.map_err(io_error(directory))?.file_name();
        let name = name.to_string_lossy();
        if name != crate::lock::LOCK_FILE && !crate::lock::is_temporary(&name) {
            names.push(name.into_owned());
        }
    }
    if names.is_empty() {
        return nothing(NothingToResume::EmptyDirectory, Vec::new());
    }
    let outputs = [STEPS_FILE, MINIMA_LOG_FILE, MINIMA_FILE, SUMMARY_FILE]
        .into_iter()
        .filter(|file| names.iter().any(|name| name == file))
        .collect();
    nothing(NothingToResume::NoCheckpoint, outputs)
}

/// The minima of `log`: the first `log.count` lines of `DIR/minima.jsonl`
/// with `log`'s visit counts (lines beyond belong to an interrupted commit).
fn read_minima_log(directory: &Path, log: &MinimaLog) -> Result<Vec<Minimum>, OutputError> {
    let path = directory.join(MINIMA_LOG_FILE);
    let file = File::open(&path).map_err(io_error(&path))?;
    let mut lines = BufReader::new(file).lines();
    let mut minima = Vec::with_capacity(log.count.min(1 << 20));
    for (k, &visits) in log.visits.iter().enumerate() {
        let failure = |message: String| OutputError::MinimaLog {
            path: path.clone(),
            line: k + 1,
            message,
        };
        let line = lines
            .next()
            .ok_or_else(|| {
                failure(format!(
                    "missing: the checkpoint covers {} minima, the file ends after {k}",
                    log.count
                ))
            })?
            .map_err(|e| failure(e.to_string()))?;
        let minimum: Minimum = serde_json::from_str(&line)
            .map_err(|e| failure(format!("not a stored minimum: {e}")))?;
        if minimum.id != k {
            return Err(failure(format!(
                "minimum {} where minimum {k} belongs",
                minimum.id
            )));
        }
        minima.push(Minimum { visits, ..minimum });
    }
    Ok(minima)
}

/// The step records of `DIR/steps.jsonl` that `checkpoint` covers: the
/// start's line and `checkpoint.steps_done` more; lines beyond belong to an
/// interrupted run and are left out, as `--resume` cuts them.
pub fn read_steps(
    directory: &Path,
    checkpoint: &Checkpoint,
) -> Result<Vec<StepRecord>, OutputError> {
    let path = directory.join(STEPS_FILE);
    let text = std::fs::read_to_string(&path).map_err(io_error(&path))?;
    text.lines()
        .take(checkpoint.steps_done as usize + 1)
        .enumerate()
        .map(|(number, line)| {
            serde_json::from_str(line).map_err(|e| OutputError::StepRecord {
                path: path.clone(),
                line: number + 1,
                message: e.to_string(),
            })
        })
        .collect()
}

/// When the buffered steps are made durable together with a checkpoint:
/// after `steps` steps or `seconds` seconds since the last commit, whichever
/// comes first (checked after every round), and at the end of the run. The
/// start's relaxation counts as a step and its own round: one that took
/// `seconds` is committed before the first step, so a resume never relaxes
/// it again (`tests/start_commit.rs`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroupCommit {
    /// Longest time between two commits in seconds (what a crash can cost at most, recomputed).
    pub seconds: f64,
    /// Most steps between two commits.
    pub steps: u64,
}

/// Buffered step lines beyond this many bytes are written to the log (not
/// synced) before the next commit, so a long interval does not hold them all
/// in memory; a resume cuts unsynced lines back like any others.
const LOG_BUFFER_BYTES: usize = 1 << 20;

/// A commit skips the rewrite of `minima.extxyz` (all minima, lowest first)
/// when less than this many times the last rewrite's duration has passed
/// since it: the file's writing then takes at most 1/20 of the run however
/// many minima there are. With the default 10 s between commits that starts
/// once a rewrite takes half a second (about 5000 minima of LJ38, 14 MB, on
/// the disk of `BENCHMARKS.md`); below, every commit rewrites it. The
/// checkpoint and `minima.jsonl`, what a resume reads, are in every commit;
/// the run's end always rewrites the file.
const MINIMA_FILE_SPACING: f64 = 20.0;

/// Writes the search directory as the search goes.
pub struct RunDirectory {
    directory: PathBuf,
    steps_path: PathBuf,
    resume: bool,
    commit: GroupCommit,
    steps: Option<File>,
    minima_log_path: PathBuf,
    minima_log: Option<File>,
    /// Minima in `minima.jsonl` (the first ones of the store, by id).
    logged: usize,
    /// Step lines not yet written to the log.
    pending: Vec<u8>,
    /// Steps logged since the last commit.
    uncommitted: u64,
    last_commit: Instant,
    frames: FrameCache,
    /// When `minima.extxyz` was last rewritten and how long that took (s).
    minima_file_written: Option<(Instant, f64)>,
    /// Held as long as the directory is written.
    _lock: DirectoryLock,
}

impl RunDirectory {
    /// A new search directory (must not hold a checkpoint), or an existing
    /// one to continue when `resume` is set. Steps and checkpoint are
    /// committed as `commit` says and at the end. The directory is locked
    /// ([`DirectoryLock`]) until the value is dropped, and temporary files
    /// a killed run left are removed.
    pub fn open(directory: &Path, resume: bool, commit: GroupCommit) -> Result<Self, OutputError> {
        if directory.exists() && !directory.is_dir() {
            return Err(OutputError::NotADirectory(directory.to_path_buf()));
        }
        std::fs::create_dir_all(directory).map_err(io_error(directory))?;
        // Every later path is absolute: the process's working directory is
        // not ours to rely on while the search runs (libxtb's setup changes
        // it, on a walker's thread, while the outputs are written).
        let directory = &std::path::absolute(directory).map_err(io_error(directory))?;
        // Locked before anything is looked at: a run writing here now would
        // otherwise be seen half-way.
        let lock = DirectoryLock::acquire(directory)?;
        if !resume && directory.join(CHECKPOINT_FILE).exists() {
            return Err(OutputError::Occupied(directory.to_path_buf()));
        }
        remove_stale_temporaries(directory)?;
        Ok(Self {
            directory: directory.to_path_buf(),
            steps_path: directory.join(STEPS_FILE),
            resume,
            commit,
            steps: None,
            minima_log_path: directory.join(MINIMA_LOG_FILE),
            minima_log: None,
            logged: 0,
            pending: Vec::with_capacity(64 * 1024),
            uncommitted: 0,
            last_commit: Instant::now(),
            frames: FrameCache::default(),
            minima_file_written: None,
            _lock: lock,
        })
    }

    /// The directory, as an absolute path.
    pub fn directory(&self) -> &Path {
        &self.directory
    }

    /// Cut the steps log back to its first `lines` lines and open it for
    /// appending; the minima log likewise to the first `minima` (or as many
    /// complete lines as it has: the rest are appended at the next commit).
    fn open_logs(&mut self, lines: u64, minima: usize) -> Result<(), OutputError> {
        if !self.resume {
            let file = File::create(&self.steps_path).map_err(io_error(&self.steps_path))?;
            self.steps = Some(file);
            let path = &self.minima_log_path;
            self.minima_log = Some(File::create(path).map_err(io_error(path))?);
            self.logged = 0;
            return Ok(());
        }
        let (file, kept) = cut_back(&self.steps_path, lines)?;
        if kept < lines {
            return Err(OutputError::ShortLog {
                path: self.steps_path.clone(),
                expected: lines,
                found: kept,
            });
        }
        self.steps = Some(file);
        let path = &self.minima_log_path;
        if !path.exists() {
            // A checkpoint of format 1 holds its minima itself.
            File::create(path).map_err(io_error(path))?;
        }
        let (file, kept) = cut_back(path, minima as u64)?;
        self.minima_log = Some(file);
        self.logged = kept as usize;
        Ok(())
    }

    /// Append the minima stored since the last commit to `minima.jsonl`
    /// and sync it; their visits go into the checkpoint.
    fn append_minima(&mut self, search: &Search<'_>) -> Result<MinimaLog, OutputError> {
        let path = &self.minima_log_path;
        let minima = search.store().map_or(&[][..], |s| s.minima());
        let Some(file) = self.minima_log.as_mut() else {
            return Err(OutputError::Io {
                path: path.clone(),
                error: io::Error::other("minima log not open"),
            });
        };
        if self.logged < minima.len() {
            let mut lines = Vec::new();
            for m in &minima[self.logged..] {
                // Written with its first visit, so the line never depends on when the commit came.
                let first = Minimum {
                    visits: 1,
                    ..m.clone()
                };
                serde_json::to_writer(&mut lines, &first).map_err(|e| OutputError::Io {
                    path: path.clone(),
                    error: io::Error::other(e),
                })?;
                lines.push(b'\n');
            }
            file.write_all(&lines).map_err(io_error(path))?;
            file.sync_data().map_err(io_error(path))?;
            self.logged = minima.len();
        }
        Ok(MinimaLog {
            count: self.logged,
            visits: minima.iter().map(|m| m.visits).collect(),
        })
    }

    /// Append the buffered step lines to the log (without syncing).
    fn write_pending(&mut self) -> Result<(), OutputError> {
        let path = &self.steps_path;
        let Some(file) = self.steps.as_mut() else {
            return Err(OutputError::Io {
                path: path.clone(),
                error: io::Error::other("steps log not open"),
            });
        };
        file.write_all(&self.pending).map_err(io_error(path))?;
        self.pending.clear();
        Ok(())
    }

    /// A group commit: the buffered steps appended and synced, the new
    /// minima likewise, then `minima.extxyz`, summary and checkpoint (in
    /// that order: the checkpoint last).
    pub fn write_all(&mut self, search: &Search<'_>) -> Result<(), OutputError> {
        self.commit(search, true)
    }

    /// [`RunDirectory::write_all`], but `minima.extxyz` (which a resume
    /// does not read) only when `always` or when the time since its last
    /// rewrite is at least [`MINIMA_FILE_SPACING`] times that rewrite's.
    fn commit(&mut self, search: &Search<'_>, always: bool) -> Result<(), OutputError> {
        self.write_pending()?;
        if let Some(file) = self.steps.as_ref() {
            file.sync_data().map_err(io_error(&self.steps_path))?;
        }
        let log = self.append_minima(search)?;
        let due = self
            .minima_file_written
            .is_none_or(|(at, took)| at.elapsed().as_secs_f64() >= MINIMA_FILE_SPACING * took);
        if always || due {
            let began = Instant::now();
            self.frames
                .write(&self.directory.join(MINIMA_FILE), search)?;
            self.minima_file_written = Some((began, began.elapsed().as_secs_f64()));
        }
        let summary = serde_json::to_string_pretty(&search.summary()).unwrap_or_default() + "\n";
        let path = self.directory.join(SUMMARY_FILE);
        // The checkpoint's directory sync below makes this rename (and the
        // minima file's) durable too: one directory sync per commit.
        replace_file(&path, summary.as_bytes()).map_err(io_error(&path))?;
        let checkpoint =
            serde_json::to_string(&search.checkpoint_logged(log)).unwrap_or_default() + "\n";
        let path = self.directory.join(CHECKPOINT_FILE);
        write_atomic(&path, checkpoint.as_bytes()).map_err(io_error(&path))?;
        self.last_commit = Instant::now();
        self.uncommitted = 0;
        Ok(())
    }
}

/// Cut `path` back to its first `lines` complete lines (fewer if it has
/// fewer) and open it for appending: the file and the lines kept.
fn cut_back(path: &Path, lines: u64) -> Result<(File, u64), OutputError> {
    let file = File::open(path).map_err(io_error(path))?;
    let mut reader = BufReader::new(file);
    let mut kept: u64 = 0;
    let mut length: u64 = 0;
    let mut line = Vec::new();
    while kept < lines {
        line.clear();
        let read = reader
            .read_until(b'\n', &mut line)
            .map_err(io_error(path))?;
        if read == 0 || line.last() != Some(&b'\n') {
            break;
        }
        kept += 1;
        length += read as u64;
    }
    let file = OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(io_error(path))?;
    file.set_len(length).map_err(io_error(path))?;
    file.sync_all().map_err(io_error(path))?;
    let file = OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(io_error(path))?;
    Ok((file, kept))
}

/// A stored minimum as the frame `minima.extxyz` shows: its structure with
/// energy, id, first step, walker, visits, intact flag and fragments in the
/// comment line.
fn minimum_frame(m: &Minimum) -> atoms::Structure {
    let mut s = m.structure.clone();
    s.arrays.clear();
    s.info.clear();
    s.info.insert("energy".into(), InfoValue::Real(m.energy));
    s.info.insert("minimum".into(), InfoValue::Int(m.id as i64));
    s.info
        .insert("first_step".into(), InfoValue::Int(m.first_step as i64));
    s.info
        .insert("walker".into(), InfoValue::Int(m.first_walker as i64));
    s.info
        .insert("visits".into(), InfoValue::Int(m.visits as i64));
    s.info
        .insert("intact".into(), InfoValue::Bool(m.classification.intact));
    if !m.classification.fragments.is_empty() {
        s.info.insert(
            "fragments".into(),
            InfoValue::Str(m.classification.fragments_text()),
        );
    }
    s
}

/// The unique minima, lowest first, as extended XYZ with energy, id, first
/// step, visits, intact flag and fragments in each comment line.
pub fn write_minima(path: &Path, search: &Search<'_>) -> Result<(), OutputError> {
    let Some(store) = search.store() else {
        return Ok(());
    };
    let frames: Vec<atoms::Structure> = store
        .lowest_first()
        .into_iter()
        .map(minimum_frame)
        .collect();
    write_file_atomic(path, &frames).map_err(io_error(path))
}

/// What a cached frame of `minima.extxyz` was formatted from: a stored
/// minimum changes only by its visit count, but energy and intact flag are
/// compared too, so a store that rewrote a minimum would not be shown stale.
#[derive(Clone, Copy, PartialEq)]
struct FrameKey {
    visits: u64,
    energy_bits: u64,
    intact: bool,
}

impl FrameKey {
    fn of(m: &Minimum) -> Self {
        Self {
            visits: m.visits,
            energy_bits: m.energy.to_bits(),
            intact: m.classification.intact,
        }
    }
}

/// Each minimum's extended-XYZ text by id, kept between commits: formatting
/// the numbers is most of a commit's cost, and between two commits only new
/// and revisited minima change, so a commit formats only those (the file is
/// the same bytes as [`write_minima`] writes).
#[derive(Default)]
struct FrameCache {
    frames: Vec<Option<(FrameKey, String)>>,
}

impl FrameCache {
    fn write(&mut self, path: &Path, search: &Search<'_>) -> Result<(), OutputError> {
        let Some(store) = search.store() else {
            return Ok(());
        };
        let minima = store.minima();
        self.frames.resize(minima.len(), None);
        for (m, slot) in minima.iter().zip(self.frames.iter_mut()) {
            let key = FrameKey::of(m);
            if slot.as_ref().is_none_or(|(k, _)| *k != key) {
                let text = to_extxyz_string(std::slice::from_ref(&minimum_frame(m)))
                    .map_err(io_error(path))?;
                *slot = Some((key, text));
            }
        }
        let mut text = String::new();
        for m in store.lowest_first() {
            if let Some(Some((_, frame))) = self.frames.get(m.id) {
                text.push_str(frame);
            }
        }
        // Made durable by the commit's checkpoint write (one directory sync).
        replace_file(path, text.as_bytes()).map_err(io_error(path))
    }
}

fn boxed(error: OutputError) -> ObserverError {
    Box::new(error)
}

impl Observer for RunDirectory {
    fn started(&mut self, search: &Search<'_>) -> Result<(), ObserverError> {
        // On resume the log keeps the start's line plus one per completed step.
        let lines = if self.resume {
            search.steps_done() + 1
        } else {
            0
        };
        let minima = search.store().map_or(0, |s| s.minima().len());
        self.open_logs(lines, minima).map_err(boxed)
    }

    fn step(&mut self, record: &StepRecord, _search: &Search<'_>) -> Result<(), ObserverError> {
        serde_json::to_writer(&mut self.pending, record)?;
        self.pending.push(b'\n');
        self.uncommitted += 1;
        if self.pending.len() >= LOG_BUFFER_BYTES {
            self.write_pending().map_err(boxed)?;
        }
        Ok(())
    }

    fn round(&mut self, search: &Search<'_>) -> Result<(), ObserverError> {
        // The start counts like a step: its relaxation is committed at once
        // only when it took `seconds` (the directory was opened before it),
        // so a run shorter than that commits once, at its end.
        if self.uncommitted >= self.commit.steps
            || self.last_commit.elapsed().as_secs_f64() >= self.commit.seconds
        {
            self.commit(search, false).map_err(boxed)?;
        }
        Ok(())
    }

    fn finished(&mut self, search: &Search<'_>) -> Result<(), ObserverError> {
        self.write_all(search).map_err(boxed)
    }
}
