//! One learner per run directory: an exclusive `flock(2)` on `DIR/learner.lock`, held
//! for the life of the process. The kernel drops the lock when the process dies, however
//! it dies (kill -9 included), so a stale lock never blocks a resume. The file keeps the
//! holder's pid so that a refused learner can name it. The descriptor is close-on-exec,
//! so the actor children never hold the lock. The file is the owner's alone (mode 0600,
//! an existing one tightened): `flock` needs only a descriptor open for reading, so a
//! readable lock file would let any local user hold it and refuse the owner's resume.

use nix::errno::Errno;
use nix::fcntl::{Flock, FlockArg};
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// Name of the lock file inside the run directory.
pub(crate) const LOCK_FILE: &str = "learner.lock";
/// Permissions of the lock file: read and write for its owner only.
const LOCK_MODE: u32 = 0o600;

/// Why the lock of a run directory was not taken.
#[derive(Debug, thiserror::Error)]
pub(crate) enum LockError {
    #[error(
        "run directory {} is in use by another learner ({holder}; lock {}): stop it first or choose another --run-dir",
        dir.display(),
        lock.display()
    )]
    InUse {
        dir: PathBuf,
        lock: PathBuf,
        /// `pid N`, or `pid unknown` when the file does not hold one.
        holder: String,
    },
    #[error("{}: {what}: {source}", lock.display())]
    Io {
        lock: PathBuf,
        what: &'static str,
        source: std::io::Error,
    },
}

/// The held lock; dropping it (or the process ending) releases it.
#[derive(Debug)]
pub(crate) struct RunLock {
    _file: Flock<File>,
}

impl RunLock {
    /// Takes the lock of run directory `dir` (which must exist) without waiting. Refuses,
    /// naming the directory and the holder's pid, when another process holds it.
    pub(crate) fn acquire(dir: &Path) -> Result<Self, LockError> {
        let path = dir.join(LOCK_FILE);
        let err = |what, source| LockError::Io {
            lock: path.clone(),
            what,
            source,
        };
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(LOCK_MODE)
            .open(&path)
            .map_err(|e| err("cannot open the lock file", e))?;
        // `mode` applies to a new file only: tighten one left by an older build
        file.set_permissions(std::fs::Permissions::from_mode(LOCK_MODE))
            .map_err(|e| err("cannot make the lock file private", e))?;
        let mut file = match Flock::lock(file, FlockArg::LockExclusiveNonblock) {
            Ok(locked) => locked,
            Err((mut file, errno)) => {
                if errno != Errno::EWOULDBLOCK {
                    return Err(err("cannot lock", errno.into()));
                }
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                let holder = match text.trim().parse::<u32>() {
                    Ok(pid) => format!("pid {pid}"),
                    Err(_) => "pid unknown".to_string(),
                };
                return Err(LockError::InUse {
                    dir: dir.to_path_buf(),
                    lock: path.clone(),
                    holder,
                });
            }
        };
        file.set_len(0)
            .and_then(|_| file.seek(SeekFrom::Start(0)))
            .and_then(|_| writeln!(file, "{}", std::process::id()))
            .and_then(|_| file.flush())
            .map_err(|e| err("cannot write the holder's pid", e))?;
        Ok(Self { _file: file })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn second_holder_is_refused_with_dir_and_pid_and_release_frees_it() {
        let dir = std::env::temp_dir().join(format!("go1trpo-lock-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let first = RunLock::acquire(&dir).unwrap();
        let text = std::fs::read_to_string(dir.join(LOCK_FILE)).unwrap();
        assert_eq!(text.trim(), std::process::id().to_string());
        // flock locks belong to the open file, so a second open in the same process
        // conflicts just as another process would
        let e = RunLock::acquire(&dir).unwrap_err().to_string();
        assert!(e.contains(&dir.display().to_string()), "{e}");
        assert!(e.contains(&format!("pid {}", std::process::id())), "{e}");
        drop(first);
        let again = RunLock::acquire(&dir).unwrap();
        drop(again);
        std::fs::remove_dir_all(&dir).ok();
    }

    fn mode(p: &Path) -> u32 {
        std::fs::metadata(p).unwrap().permissions().mode() & 0o777
    }

    #[test]
    fn the_lock_file_is_private_new_or_old() {
        let dir = std::env::temp_dir().join(format!("go1trpo-lock-mode-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let lock = dir.join(LOCK_FILE);
        drop(RunLock::acquire(&dir).unwrap());
        assert_eq!(mode(&lock), 0o600);
        // a world-readable one, as older builds left it, is tightened
        std::fs::set_permissions(&lock, std::fs::Permissions::from_mode(0o644)).unwrap();
        let held = RunLock::acquire(&dir).unwrap();
        assert_eq!(mode(&lock), 0o600);
        drop(held);
        std::fs::remove_dir_all(&dir).ok();
    }
}
