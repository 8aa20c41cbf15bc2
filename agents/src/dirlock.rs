//! One writer per output directory: a run directory (`ocirl train`) or a study's folder
//! (`ocirl reproduce`) is locked while a process writes it, so that a second process started on
//! it (a `--resume` while the first still runs) refuses, naming the first, instead of
//! interleaving checkpoints with it.
//!
//! The lock is an advisory exclusive lock (`flock`) on the file `.lock` inside the directory,
//! holding the owner's process id for the message. The operating system drops it when the
//! owner exits, however it exits (a SIGKILL included), so a killed run never leaves a stale
//! lock and resumes at once. The file itself stays (removing it would let two processes lock
//! two different files of one name).

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// The lock file's name inside a locked directory.
pub const LOCK_FILE: &str = ".lock";

/// Why a directory could not be locked.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another process holds the lock.
    #[error(
        "{} is being written by another process ({holder}); wait for it to finish or stop it \
         (a killed run leaves no lock: resume it once it is gone)",
        dir.display()
    )]
    Held {
        /// The directory.
        dir: PathBuf,
        /// The holder as recorded in the lock file (`pid N`, or `an unknown process`).
        holder: String,
    },
    /// The lock file cannot be created, read or locked.
    #[error("locking {}: {error}", path.display())]
    Io {
        /// The lock file.
        path: PathBuf,
        /// What failed.
        error: std::io::Error,
    },
}

/// A held lock; dropping it releases it.
#[derive(Debug)]
pub struct DirLock {
    _file: File,
}

impl DirLock {
    /// Locks `dir` (which must exist) for this process, or fails with [`LockError::Held`]
    /// naming the process that holds it. Does not wait.
    pub fn acquire(dir: &Path) -> Result<Self, LockError> {
        let path = dir.join(LOCK_FILE);
        let io = |error| LockError::Io {
            path: path.clone(),
            error,
        };
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                let holder = match text.trim() {
                    "" => "an unknown process".to_string(),
                    t => t.to_string(),
                };
                return Err(LockError::Held {
                    dir: dir.to_path_buf(),
                    holder,
                });
            }
            Err(TryLockError::Error(e)) => return Err(io(e)),
        }
        file.set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| writeln!(file, "pid {}", std::process::id()))
            .and_then(|()| file.flush())
            .map_err(io)?;
        Ok(DirLock { _file: file })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_is_refused_until_the_first_is_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let first = DirLock::acquire(dir.path()).unwrap();
        let e = DirLock::acquire(dir.path()).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, LockError::Held { .. }), "{msg}");
        assert!(
            msg.contains(&format!("pid {}", std::process::id())),
            "{msg}"
        );
        drop(first);
        let _again = DirLock::acquire(dir.path()).unwrap();
    }

    #[test]
    fn a_missing_directory_is_an_io_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let e = DirLock::acquire(&dir.path().join("absent")).unwrap_err();
        assert!(matches!(e, LockError::Io { .. }), "{e}");
        assert!(e.to_string().contains(LOCK_FILE), "{e}");
    }
}
