//! What one user's runs keep from other local users: a private per-user directory under
//! the temporary directory (`$TMPDIR/go1trpo-<uid>`, mode 0700, owned by the user, never a
//! symbolic link) for the files the learner shares with its actors and for iceoryx2's
//! root; files there created anew without following symbolic links; a process umask that
//! makes every file 0600 and every directory 0700; and the tightening of a run directory
//! left by an older build.

use std::fs::{DirBuilder, OpenOptions};
use std::io::Write;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// Why a private file or directory could not be had.
#[derive(Debug, thiserror::Error)]
pub enum PrivateError {
    /// A system call failed.
    #[error("{}: {what}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// The error.
        source: std::io::Error,
    },
    /// Something that is not ours, or not a directory, sits where a private directory
    /// must be: it is not used (another user may have planted it).
    #[error(
        "{}: {problem}; refusing to use it (another local user may have planted it: remove it, or set TMPDIR to a directory of your own)",
        path.display()
    )]
    Planted {
        /// The path.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
}

fn io<'a>(path: &'a Path, what: &'static str) -> impl FnOnce(std::io::Error) -> PrivateError + 'a {
    move |source| PrivateError::Io {
        path: path.to_path_buf(),
        what,
        source,
    }
}

/// The effective user id of this process.
pub fn euid() -> u32 {
    nix::unistd::geteuid().as_raw()
}

/// Makes every file this process creates from now on owner-only (umask 077: files 0600,
/// directories 0700), whatever the umask it was started with. Children inherit it.
pub fn owner_only_umask() {
    nix::sys::stat::umask(nix::sys::stat::Mode::from_bits_truncate(0o077));
}

/// This user's private directory, `$TMPDIR/go1trpo-<uid>` (not created here; see
/// [`user_dir`]).
pub fn user_dir_path() -> PathBuf {
    std::env::temp_dir().join(format!("go1trpo-{}", euid()))
}

/// This user's private directory ([`user_dir_path`]), created mode 0700 if missing and
/// checked ([`private_dir`]).
pub fn user_dir() -> Result<PathBuf, PrivateError> {
    let d = user_dir_path();
    private_dir(&d)?;
    Ok(d)
}

/// This user's secret: 16 random bytes in `$TMPDIR/go1trpo-<uid>/secret` (0600), made by
/// the first process that needs it (written to a temporary file and linked into place, so
/// no process ever reads half of it). Names derived from it (the runs' iceoryx2 file
/// prefixes) cannot be guessed by other users before the files exist. Read once per
/// process: threads that ask at the same time share one answer.
pub fn user_secret() -> Result<Vec<u8>, PrivateError> {
    static SECRET: std::sync::Mutex<Option<Vec<u8>>> = std::sync::Mutex::new(None);
    let mut cached = SECRET.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(s) = cached.as_ref() {
        return Ok(s.clone());
    }
    let s = load_or_make_secret(&user_dir()?)?;
    *cached = Some(s.clone());
    Ok(s)
}

fn load_or_make_secret(dir: &Path) -> Result<Vec<u8>, PrivateError> {
    let path = dir.join("secret");
    let read = |p: &Path| std::fs::read(p).map_err(io(p, "cannot read the user's secret"));
    if let Ok(meta) = std::fs::symlink_metadata(&path) {
        if !meta.is_file() || meta.uid() != euid() || meta.mode() & 0o077 != 0 {
            return Err(PrivateError::Planted {
                path,
                problem: "is not a private regular file of this user".into(),
            });
        }
        return read(&path);
    }
    let mut bytes = [0u8; 16];
    let mut rng = std::fs::File::open("/dev/urandom")
        .map_err(io(Path::new("/dev/urandom"), "cannot open"))?;
    std::io::Read::read_exact(&mut rng, &mut bytes)
        .map_err(io(Path::new("/dev/urandom"), "cannot read"))?;
    // unique per process and per call: racing threads or processes never share a tmp file
    static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = dir.join(format!("secret.tmp.{}.{call}", std::process::id()));
    write_new(&tmp, &bytes)?;
    let linked = std::fs::hard_link(&tmp, &path);
    let _ = std::fs::remove_file(&tmp);
    match linked {
        Ok(()) => Ok(bytes.to_vec()),
        // another process made it first: take theirs
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => read(&path),
        Err(e) => Err(io(&path, "cannot store the user's secret")(e)),
    }
}

/// `path` is a directory of ours that only we can enter: created mode 0700 if missing
/// (its parent must exist); an existing one must be a real directory (not a symbolic
/// link) owned by this user, and is tightened to 0700 when it is more open.
pub fn private_dir(path: &Path) -> Result<(), PrivateError> {
    match DirBuilder::new().mode(0o700).create(path) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(io(path, "cannot create the directory")(e)),
    }
    let meta = std::fs::symlink_metadata(path).map_err(io(path, "cannot inspect"))?;
    let planted = |problem: String| PrivateError::Planted {
        path: path.to_path_buf(),
        problem,
    };
    if meta.file_type().is_symlink() {
        return Err(planted("is a symbolic link, not a directory".into()));
    }
    if !meta.is_dir() {
        return Err(planted("is not a directory".into()));
    }
    if meta.uid() != euid() {
        return Err(planted(format!(
            "belongs to uid {}, not to this user (uid {})",
            meta.uid(),
            euid()
        )));
    }
    if meta.mode() & 0o077 != 0 {
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o700))
            .map_err(io(path, "cannot make the directory private"))?;
    }
    Ok(())
}

/// Writes `bytes` to `path` as a new file of mode 0600, never following a symbolic link:
/// whatever sits at `path` is removed first (a link itself, not what it points to), and the
/// file is created with `O_CREAT | O_EXCL | O_NOFOLLOW`, so a file or link planted between
/// the two is refused, not written through.
pub fn write_new(path: &Path, bytes: &[u8]) -> Result<(), PrivateError> {
    match std::fs::remove_file(path) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(io(path, "cannot remove the old file")(e)),
    }
    let mut f = OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)
        .map_err(io(path, "cannot create the file"))?;
    f.write_all(bytes).map_err(io(path, "cannot write"))
}

/// Makes the tree under `dir` owner-only without following symbolic links: `dir` and
/// every directory below it 0700, every other entry (files, links aside) with no group or
/// other bits. Returns how many entries it changed (0 for a tree this build wrote).
pub fn tighten_tree(dir: &Path) -> Result<u64, PrivateError> {
    let mut changed = 0;
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        let meta = std::fs::symlink_metadata(&d).map_err(io(&d, "cannot inspect"))?;
        if meta.mode() & 0o077 != 0 {
            std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o700))
                .map_err(io(&d, "cannot make the directory private"))?;
            changed += 1;
        }
        for entry in std::fs::read_dir(&d).map_err(io(&d, "cannot list"))? {
            let entry = entry.map_err(io(&d, "cannot list"))?;
            let path = entry.path();
            let meta = std::fs::symlink_metadata(&path).map_err(io(&path, "cannot inspect"))?;
            if meta.file_type().is_symlink() {
                continue;
            }
            if meta.is_dir() {
                todo.push(path);
            } else if meta.mode() & 0o077 != 0 {
                let mode = meta.mode() & 0o700;
                std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode))
                    .map_err(io(&path, "cannot make the file private"))?;
                changed += 1;
            }
        }
    }
    Ok(changed)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("go1trpo-private-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn mode(p: &Path) -> u32 {
        std::fs::symlink_metadata(p).unwrap().mode() & 0o777
    }

    #[test]
    fn a_private_dir_is_made_0700_and_a_planted_link_or_file_is_refused() {
        let d = scratch("dir");
        let mine = d.join("mine");
        private_dir(&mine).unwrap();
        assert_eq!(mode(&mine), 0o700);
        // an open one of ours is tightened
        std::fs::set_permissions(&mine, std::fs::Permissions::from_mode(0o777)).unwrap();
        private_dir(&mine).unwrap();
        assert_eq!(mode(&mine), 0o700);
        // a link to a directory is not taken for one
        let link = d.join("link");
        std::os::unix::fs::symlink(&mine, &link).unwrap();
        let e = private_dir(&link).unwrap_err().to_string();
        assert!(e.contains("symbolic link") && e.contains("refusing"), "{e}");
        std::fs::write(d.join("file"), "x").unwrap();
        let e = private_dir(&d.join("file")).unwrap_err().to_string();
        assert!(e.contains("not a directory"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn threads_racing_for_a_new_secret_all_get_the_same_one() {
        for round in 0..20 {
            let d = scratch(&format!("secret{round}"));
            let got: Vec<_> = std::thread::scope(|s| {
                let h: Vec<_> = (0..8)
                    .map(|_| s.spawn(|| load_or_make_secret(&d)))
                    .collect();
                h.into_iter().map(|h| h.join().unwrap()).collect()
            });
            let first = got[0].as_ref().unwrap().clone();
            assert_eq!(first.len(), 16);
            for g in &got {
                assert_eq!(g.as_ref().unwrap(), &first);
            }
            assert_eq!(mode(&d.join("secret")), 0o600);
            // no temporary file is left behind
            assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1);
            std::fs::remove_dir_all(&d).unwrap();
        }
    }

    #[test]
    fn write_new_replaces_a_planted_link_without_writing_through_it() {
        let d = scratch("write");
        let victim = d.join("victim");
        std::fs::write(&victim, "precious").unwrap();
        let path = d.join("config.toml");
        std::os::unix::fs::symlink(&victim, &path).unwrap();
        write_new(&path, b"ours").unwrap();
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "ours");
        assert!(
            !std::fs::symlink_metadata(&path)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(mode(&path), 0o600);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn tighten_tree_closes_every_file_and_directory_but_follows_no_link() {
        let d = scratch("tree");
        let sub = d.join("tb");
        std::fs::create_dir(&sub).unwrap();
        std::fs::write(d.join("metrics.csv"), "").unwrap();
        std::fs::write(sub.join("events"), "").unwrap();
        let outside = scratch("tree-outside");
        let target = outside.join("theirs");
        std::fs::write(&target, "").unwrap();
        std::fs::set_permissions(&target, std::fs::Permissions::from_mode(0o644)).unwrap();
        std::os::unix::fs::symlink(&target, d.join("link")).unwrap();
        for p in [&d, &sub] {
            std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o755)).unwrap();
        }
        for p in [d.join("metrics.csv"), sub.join("events")] {
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
        }
        assert_eq!(tighten_tree(&d).unwrap(), 4);
        assert_eq!(mode(&d), 0o700);
        assert_eq!(mode(&sub), 0o700);
        assert_eq!(mode(&d.join("metrics.csv")), 0o600);
        assert_eq!(mode(&sub.join("events")), 0o600);
        assert_eq!(mode(&target), 0o644, "followed a link");
        assert_eq!(tighten_tree(&d).unwrap(), 0);
        std::fs::remove_dir_all(&d).unwrap();
        std::fs::remove_dir_all(&outside).unwrap();
    }
}
