//! One run per search directory: an advisory lock on `DIR/.lock`.
//!
//! Two runs writing one directory would interleave their steps logs and
//! replace each other's checkpoints. [`DirectoryLock::acquire`] takes an
//! exclusive `flock`-style lock ([`std::fs::File::try_lock`]) on a file in
//! the directory and holds it as long as the value lives. The kernel drops
//! the lock when the process ends, however it ends (kill -9 included), so a
//! stale lock file never blocks a resume: the file's presence means
//! nothing, only the lock does. The file holds the holder's process id, for
//! the message a second run gets.
//!
//! Holding the lock also makes the directory's leftovers ours:
//! [`remove_stale_temporaries`] deletes the temporary files of atomic
//! writes that a killed run left behind.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use crate::output::{CHECKPOINT_FILE, MINIMA_FILE, OutputError, SUMMARY_FILE, io_error};

/// The lock file inside a search directory.
pub const LOCK_FILE: &str = ".lock";

/// An exclusive hold on a search directory, released when dropped (or when
/// the process ends).
#[derive(Debug)]
pub struct DirectoryLock {
    path: PathBuf,
    /// Kept open: closing the file releases the lock.
    _file: File,
}

impl DirectoryLock {
    /// Lock `directory` (which must exist) for this process; fails with
    /// [`OutputError::Locked`] when another run holds it.
    pub fn acquire(directory: &Path) -> Result<Self, OutputError> {
        let path = directory.join(LOCK_FILE);
        // Not truncated on open: the file may be another run's, which holds
        // its process id there.
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io_error(&path))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                return Err(OutputError::Locked {
                    directory: directory.to_path_buf(),
                    holder: holder.trim().parse().ok(),
                });
            }
            Err(TryLockError::Error(error)) => return Err(io_error(&path)(error)),
        }
        file.set_len(0)
            .and_then(|()| file.seek(SeekFrom::Start(0)))
            .and_then(|_| writeln!(file, "{}", std::process::id()))
            .map_err(io_error(&path))?;
        Ok(Self { path, _file: file })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Remove the temporary files that atomic writes of the search's files
/// (`.NAME.PID.N.tmp`, see [`atoms::io::write_atomic`]) left in `directory`
/// when a run was killed mid-write; returns how many were removed. Call it
/// only while holding the directory's [`DirectoryLock`], so that no live
/// run's temporary file is taken.
pub fn remove_stale_temporaries(directory: &Path) -> Result<usize, OutputError> {
    let entries = std::fs::read_dir(directory).map_err(io_error(directory))?;
    let mut removed = 0;
    for entry in entries {
        let entry = entry.map_err(io_error(directory))?;
        if is_temporary(&entry.file_name().to_string_lossy()) {
            let path = entry.path();
            std::fs::remove_file(&path).map_err(io_error(&path))?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// Whether `name` is the temporary file of an atomic write of one of the
/// search's files (`.NAME.PID.N.tmp`), as [`remove_stale_temporaries`] removes.
pub(crate) fn is_temporary(name: &str) -> bool {
    name.ends_with(".tmp")
        && [MINIMA_FILE, SUMMARY_FILE, CHECKPOINT_FILE]
            .iter()
            .any(|file| {
                name.strip_prefix('.')
                    .is_some_and(|rest| rest.starts_with(&format!("{file}.")))
            })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("curvhop-lock-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        dir
    }

    #[test]
    fn a_second_lock_is_refused_until_the_first_is_dropped() {
        let dir = scratch("twice");
        let first = DirectoryLock::acquire(&dir).expect("first lock");
        let second = DirectoryLock::acquire(&dir).expect_err("held");
        let text = second.to_string();
        assert!(
            text.contains(&dir.display().to_string())
                && text.contains("another run")
                && text.contains(&format!("pid {}", std::process::id())),
            "{text}"
        );
        drop(first);
        // The file is still there; only the lock counted.
        assert!(dir.join(LOCK_FILE).exists());
        DirectoryLock::acquire(&dir).expect("free again");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn only_the_search_files_temporaries_are_removed() {
        let dir = scratch("temporaries");
        for name in [
            ".minima.extxyz.123.4.tmp",
            ".checkpoint.json.9.0.tmp",
            ".summary.json.9.1.tmp",
            ".other.9.1.tmp",
            "checkpoint.json",
        ] {
            std::fs::write(dir.join(name), "x").expect("write");
        }
        assert_eq!(remove_stale_temporaries(&dir).ok(), Some(3));
        assert!(dir.join(".other.9.1.tmp").exists() && dir.join("checkpoint.json").exists());
        assert!(!dir.join(".minima.extxyz.123.4.tmp").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
