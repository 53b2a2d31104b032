//! On-disk checkpoint encoding: the only module that knows it.
//!
//! File layout (little endian):
//!
//! | bytes | field |
//! | --- | --- |
//! | 8 | magic `GO1TRPO\0` |
//! | 4 | format version (u32) |
//! | 8 | payload length in bytes (u64) |
//! | 4 | CRC-32 (IEEE) of the payload (u32) |
//! | n | payload: bincode 2 (serde API, `config::standard()`) of the value |
//!
//! Since format 5 the experiment config inside a checkpoint's policy snapshot is the TOML
//! text of a config file (`policy_snapshot`), so a new config key changes neither the format
//! nor the reader; older formats are converted by `policy_snapshot`'s `legacy` module.
//!
//! Writes are atomic: a temporary file in the same directory is written and fsynced, renamed over
//! the target, then the directory is fsynced. Loading refuses, with an error naming the file, any
//! file that is truncated, has trailing bytes, a wrong magic, another format version, a checksum
//! mismatch or a payload that does not decode.

use serde::Serialize;
use serde::de::DeserializeOwned;
use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Magic bytes at the start of every checkpoint.
pub const MAGIC: [u8; 8] = *b"GO1TRPO\0";
/// Current format version; bump it whenever the checkpointed types change shape (a new
/// config key does not: the config is TOML text).
/// Version 2 added supervision counters to the training progress and, in the embedded
/// config, the KL convention, the line-search shrink and the network initialization;
/// version 3 the normalizer's update timing (`obs_norm.update`); version 4 the config's
/// `actor` section (`actor.envs`) and `learner` section (`learner.value_fit_precision`);
/// version 5 stores the config as TOML text instead of bincode of its structs.
pub const FORMAT_VERSION: u32 = 5;
/// Older versions whose leading policy snapshot has the shape of the current one, so
/// that [`load_prefix`] (`actor eval`) still reads them. None: versions 2 to 4 stored the
/// config as bincode (`policy_snapshot::PolicySnapshot::load` converts them itself).
pub const PREFIX_COMPATIBLE_VERSIONS: [u32; 0] = [];
/// Size of the fixed header in bytes.
pub const HEADER_LEN: usize = 8 + 4 + 8 + 4;

/// Why a checkpoint could not be written or was refused.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read or written.
    #[error("checkpoint {path}: {op} failed: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done.
        op: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is shorter than its header says.
    #[error("checkpoint {path}: truncated: {got} bytes, header and payload need {needed}")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Bytes present.
        got: u64,
        /// Bytes needed.
        needed: u64,
    },
    /// The file is longer than its header says.
    #[error("checkpoint {path}: {extra} trailing bytes after the payload")]
    TrailingBytes {
        /// The file.
        path: PathBuf,
        /// Extra bytes.
        extra: u64,
    },
    /// Not a checkpoint file.
    #[error("checkpoint {path}: wrong magic bytes (not a go1-trpo checkpoint)")]
    BadMagic {
        /// The file.
        path: PathBuf,
    },
    /// Written by another format version.
    #[error("checkpoint {path}: format version {found}, this build reads version {expected}")]
    WrongVersion {
        /// The file.
        path: PathBuf,
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        expected: u32,
    },
    /// The payload does not match its checksum.
    #[error(
        "checkpoint {path}: checksum mismatch (stored {stored:#010x}, computed {computed:#010x}): file is corrupt"
    )]
    Checksum {
        /// The file.
        path: PathBuf,
        /// CRC in the header.
        stored: u32,
        /// CRC of the payload read.
        computed: u32,
    },
    /// The payload passed the checksum but does not decode as the requested type.
    #[error("checkpoint {path}: payload does not decode: {reason}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// Decoder message.
        reason: String,
    },
    /// The value could not be encoded.
    #[error("checkpoint {path}: encoding failed: {reason}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// Encoder message.
        reason: String,
    },
}

/// Writes `value` to `path` atomically with the current [`FORMAT_VERSION`].
pub fn save_atomic<T: Serialize>(path: &Path, value: &T) -> Result<(), CheckpointError> {
    save_atomic_with_version(path, value, FORMAT_VERSION)
}

/// Reads a checkpoint of the current [`FORMAT_VERSION`].
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<T, CheckpointError> {
    load_with_version(path, FORMAT_VERSION)
}

/// [`save_atomic`] with an explicit format version.
pub fn save_atomic_with_version<T: Serialize>(
    path: &Path,
    value: &T,
    version: u32,
) -> Result<(), CheckpointError> {
    let payload =
        bincode::serde::encode_to_vec(value, bincode::config::standard()).map_err(|e| {
            CheckpointError::Encode {
                path: path.to_owned(),
                reason: match e {
                    bincode::error::EncodeError::OtherString(m) => m,
                    e => e.to_string(),
                },
            }
        })?;
    let mut bytes = Vec::with_capacity(HEADER_LEN + payload.len());
    bytes.extend_from_slice(&MAGIC);
    bytes.extend_from_slice(&version.to_le_bytes());
    bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    bytes.extend_from_slice(&payload);

    let io = |op: &'static str, p: &Path| {
        let p = p.to_owned();
        move |source| CheckpointError::Io {
            path: p,
            op,
            source,
        }
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| CheckpointError::Io {
            path: path.to_owned(),
            op: "naming",
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "no file name"),
        })?
        .to_string_lossy()
        .into_owned();
    let tmp = dir.join(format!(".{name}.tmp.{}", std::process::id()));
    let result = (|| {
        let mut f = File::create(&tmp).map_err(io("create temporary file", &tmp))?;
        f.write_all(&bytes).map_err(io("write", &tmp))?;
        f.sync_all().map_err(io("fsync", &tmp))?;
        drop(f);
        fs::rename(&tmp, path).map_err(io("rename temporary file over", path))?;
        File::open(&dir)
            .and_then(|d| d.sync_all())
            .map_err(io("fsync directory", &dir))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// [`load`] expecting an explicit format version.
pub fn load_with_version<T: DeserializeOwned>(
    path: &Path,
    version: u32,
) -> Result<T, CheckpointError> {
    load_impl(path, &[version], false)
}

/// Reads the leading fields of a checkpoint's payload as `T` (header, checksum and
/// version are checked as in [`load`]; bytes after `T` are allowed). The payload is
/// encoded field after field, so a struct whose fields are a prefix of the stored
/// one decodes: `actor eval` reads the policy snapshot at the front of a training
/// checkpoint this way. Files of the [`PREFIX_COMPATIBLE_VERSIONS`] are read too.
pub fn load_prefix<T: DeserializeOwned>(path: &Path) -> Result<T, CheckpointError> {
    let mut versions = vec![FORMAT_VERSION];
    versions.extend(PREFIX_COMPATIBLE_VERSIONS);
    load_impl(path, &versions, true)
}

/// The value at the front of a checkpoint of format `version` exactly (trailing bytes
/// allowed), for readers of an older format's types.
pub fn load_prefix_of_version<T: DeserializeOwned>(
    path: &Path,
    version: u32,
) -> Result<T, CheckpointError> {
    load_impl(path, &[version], true)
}

fn load_impl<T: DeserializeOwned>(
    path: &Path,
    versions: &[u32],
    allow_trailing: bool,
) -> Result<T, CheckpointError> {
    let bytes = fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_owned(),
        op: "read",
        source,
    })?;
    let p = || path.to_owned();
    if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
        // A short file that starts like a checkpoint is truncated, anything else is foreign.
        if bytes.len() < MAGIC.len() && MAGIC.starts_with(&bytes) && !bytes.is_empty() {
            return Err(CheckpointError::Truncated {
                path: p(),
                got: bytes.len() as u64,
                needed: HEADER_LEN as u64,
            });
        }
        if bytes.is_empty() {
            return Err(CheckpointError::Truncated {
                path: p(),
                got: 0,
                needed: HEADER_LEN as u64,
            });
        }
        return Err(CheckpointError::BadMagic { path: p() });
    }
    if bytes.len() < HEADER_LEN {
        return Err(CheckpointError::Truncated {
            path: p(),
            got: bytes.len() as u64,
            needed: HEADER_LEN as u64,
        });
    }
    let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes"));
    let found = u32_at(8);
    if !versions.contains(&found) {
        return Err(CheckpointError::WrongVersion {
            path: p(),
            found,
            expected: versions[0],
        });
    }
    let len = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes"));
    let stored = u32_at(20);
    let needed = (HEADER_LEN as u64).saturating_add(len);
    let got = bytes.len() as u64;
    if got < needed {
        return Err(CheckpointError::Truncated {
            path: p(),
            got,
            needed,
        });
    }
    if got > needed {
        return Err(CheckpointError::TrailingBytes {
            path: p(),
            extra: got - needed,
        });
    }
    let payload = &bytes[HEADER_LEN..];
    let computed = crc32fast::hash(payload);
    if computed != stored {
        return Err(CheckpointError::Checksum {
            path: p(),
            stored,
            computed,
        });
    }
    let (value, used) =
        bincode::serde::decode_from_slice::<T, _>(payload, bincode::config::standard()).map_err(
            |e| CheckpointError::Decode {
                path: p(),
                reason: match e {
                    // a message of the value's own reader (e.g. of the embedded config)
                    bincode::error::DecodeError::OtherString(m) => m,
                    e => e.to_string(),
                },
            },
        )?;
    if used != payload.len() && !allow_trailing {
        return Err(CheckpointError::Decode {
            path: p(),
            reason: format!(
                "{} of {} payload bytes left over",
                payload.len() - used,
                payload.len()
            ),
        });
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct State {
        iteration: u64,
        params: Vec<f64>,
        name: String,
        rng: Option<[u64; 4]>,
    }

    fn state() -> State {
        State {
            iteration: 42,
            params: vec![1.5, -2.25, f64::MIN_POSITIVE, 1e300],
            name: "run-a".into(),
            rng: Some([1, 2, 3, u64::MAX]),
        }
    }

    fn tmpdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("go1trpo-ckpt-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    fn saved(tag: &str) -> (PathBuf, Vec<u8>) {
        let d = tmpdir(tag);
        let path = d.join("ckpt.bin");
        save_atomic(&path, &state()).unwrap();
        let bytes = fs::read(&path).unwrap();
        (path, bytes)
    }

    fn msg(e: CheckpointError) -> String {
        e.to_string()
    }

    #[test]
    fn round_trip_preserves_value_and_leaves_no_temporary() {
        let (path, bytes) = saved("rt");
        assert_eq!(&bytes[..8], b"GO1TRPO\0");
        assert_eq!(load::<State>(&path).unwrap(), state());
        // Overwrite keeps atomic semantics and the new value wins.
        let mut s = state();
        s.iteration = 43;
        save_atomic(&path, &s).unwrap();
        assert_eq!(load::<State>(&path).unwrap().iteration, 43);
        let names: Vec<_> = fs::read_dir(path.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("ckpt.bin")]);
    }

    #[test]
    fn truncated_file_is_refused() {
        let (path, bytes) = saved("trunc");
        for cut in [0, 5, HEADER_LEN - 1, HEADER_LEN, bytes.len() - 1] {
            fs::write(&path, &bytes[..cut]).unwrap();
            let e = load::<State>(&path).unwrap_err();
            assert!(matches!(e, CheckpointError::Truncated { .. }), "{cut}: {e}");
            let m = msg(e);
            assert!(m.contains("ckpt.bin") && m.contains("truncated"), "{m}");
        }
    }

    #[test]
    fn corrupt_payload_is_refused_by_checksum() {
        let (path, mut bytes) = saved("crc");
        let last = bytes.len() - 1;
        bytes[last] ^= 0x40;
        fs::write(&path, &bytes).unwrap();
        let e = load::<State>(&path).unwrap_err();
        assert!(matches!(e, CheckpointError::Checksum { .. }), "{e}");
        let m = msg(e);
        assert!(m.contains("ckpt.bin") && m.contains("checksum"), "{m}");
    }

    #[test]
    fn wrong_magic_is_refused() {
        let (path, mut bytes) = saved("magic");
        bytes[0] = b'X';
        fs::write(&path, &bytes).unwrap();
        let m = msg(load::<State>(&path).unwrap_err());
        assert!(m.contains("ckpt.bin") && m.contains("magic"), "{m}");
        fs::write(&path, b"{\"json\": true}").unwrap();
        assert!(matches!(
            load::<State>(&path),
            Err(CheckpointError::BadMagic { .. })
        ));
    }

    #[test]
    fn wrong_version_is_refused() {
        let d = tmpdir("ver");
        let path = d.join("ckpt.bin");
        save_atomic_with_version(&path, &state(), FORMAT_VERSION + 1).unwrap();
        let e = load::<State>(&path).unwrap_err();
        assert!(
            matches!(e, CheckpointError::WrongVersion { found, expected, .. }
                if found == FORMAT_VERSION + 1 && expected == FORMAT_VERSION),
            "{e}"
        );
        assert!(msg(e).contains("ckpt.bin"));
    }

    #[test]
    fn trailing_bytes_missing_file_and_wrong_type_are_refused() {
        let (path, mut bytes) = saved("misc");
        bytes.push(0);
        fs::write(&path, &bytes).unwrap();
        assert!(matches!(
            load::<State>(&path),
            Err(CheckpointError::TrailingBytes { extra: 1, .. })
        ));
        bytes.pop();
        fs::write(&path, &bytes).unwrap();
        // Valid checksum but the payload is not a Vec<String>.
        let e = load::<Vec<String>>(&path).unwrap_err();
        assert!(matches!(e, CheckpointError::Decode { .. }), "{e}");
        let missing = path.with_file_name("absent.bin");
        let m = msg(load::<State>(&missing).unwrap_err());
        assert!(m.contains("absent.bin") && m.contains("read"), "{m}");
    }
}
