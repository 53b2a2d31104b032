//! The run's link credentials: one user and a random password, written as `user:password`
//! on one line (Zenoh's user/password dictionary format), owner-only. The learner's bridge
//! admits exactly the entries of its file; an actor host presents the one of its copy.
//! Creating them again replaces the password: hosts still holding the old file are refused.

use rand::TryRngCore;
use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

/// Failures reading or writing credentials.
#[derive(Debug, thiserror::Error)]
pub enum AuthError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}: not one line `user:password` with both parts non-empty")]
    Format(PathBuf),
    #[error("{0}: readable by group or others (chmod 600 it)")]
    Open(PathBuf),
    #[error("no randomness from the operating system: {0}")]
    Random(String),
}

/// One user and password.
#[derive(Clone, PartialEq, Eq)]
pub struct Credentials {
    pub user: String,
    pub password: String,
}

impl std::fmt::Debug for Credentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Credentials {{ user: {:?}, password: *** }}", self.user)
    }
}

impl Credentials {
    /// Fresh credentials for `user`: 32 random bytes from the OS, in hex.
    pub fn generate(user: &str) -> Result<Self, AuthError> {
        let mut bytes = [0u8; 32];
        rand::rngs::OsRng
            .try_fill_bytes(&mut bytes)
            .map_err(|e| AuthError::Random(e.to_string()))?;
        Ok(Self {
            user: user.to_string(),
            password: bytes.iter().map(|b| format!("{b:02x}")).collect(),
        })
    }

    /// Writes them to `path` (mode 0600, replacing any earlier file).
    pub fn save(&self, path: &Path) -> Result<(), AuthError> {
        let io = |source| AuthError::Io {
            path: path.to_path_buf(),
            source,
        };
        let tmp = path.with_extension("tmp");
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o600)
            .open(&tmp)
            .map_err(io)?;
        writeln!(f, "{}:{}", self.user, self.password).map_err(io)?;
        f.sync_all().map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Reads credentials written by [`Credentials::save`]; a file others can read is refused.
    pub fn load(path: &Path) -> Result<Self, AuthError> {
        use std::os::unix::fs::PermissionsExt;
        let io = |source| AuthError::Io {
            path: path.to_path_buf(),
            source,
        };
        let meta = std::fs::metadata(path).map_err(io)?;
        if meta.permissions().mode() & 0o077 != 0 {
            return Err(AuthError::Open(path.to_path_buf()));
        }
        let text = std::fs::read_to_string(path).map_err(io)?;
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let (Some(line), None) = (lines.next(), lines.next()) else {
            return Err(AuthError::Format(path.to_path_buf()));
        };
        match line.trim().split_once(':') {
            Some((u, p)) if !u.is_empty() && !p.is_empty() && !p.contains(':') => Ok(Self {
                user: u.to_string(),
                password: p.to_string(),
            }),
            _ => Err(AuthError::Format(path.to_path_buf())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn credentials_round_trip_and_differ_each_time() {
        let dir = std::env::temp_dir().join(format!("bridge-auth-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("link.cred");
        let a = Credentials::generate("go1").unwrap();
        a.save(&p).unwrap();
        assert_eq!(Credentials::load(&p).unwrap(), a);
        let b = Credentials::generate("go1").unwrap();
        assert_ne!(a.password, b.password);
        assert_eq!(a.password.len(), 64);
        assert!(!format!("{a:?}").contains(&a.password));
        std::fs::write(&p, "nopassword\n").unwrap();
        assert!(matches!(Credentials::load(&p), Err(AuthError::Format(_))));
        use std::os::unix::fs::PermissionsExt;
        a.save(&p).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
        assert!(matches!(Credentials::load(&p), Err(AuthError::Open(_))));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
