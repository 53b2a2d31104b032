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
//! Writes are atomic: a temporary file in the same directory (`.NAME.tmp.PID`) is written and
//! fsynced, renamed over the target, then the directory is fsynced; a writer killed meanwhile
//! leaves its temporary behind, which [`remove_stale_temporaries`] removes. Loading refuses,
//! with an error naming the file, anything that is not a regular file (a device or a FIFO, which
//! would never end or never start), and any file that is truncated, has trailing bytes, a wrong
//! magic, another format version, a checksum mismatch or a payload that does not decode. The
//! header is read first and its payload length checked against the file's size, so no more is
//! ever allocated than the file holds.

use serde::Serialize;
use serde::de::DeserializeOwned;
use std::fs::{self, File};
use std::io::{Read, Write};
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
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
    /// Not a regular file (a directory, a device such as /dev/zero, a FIFO, a socket).
    #[error("checkpoint {path}: not a regular file ({kind})")]
    NotAFile {
        /// The file.
        path: PathBuf,
        /// What it is.
        kind: &'static str,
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

/// Between the target's name and the writer's pid in a temporary file's name
/// (`.NAME.tmp.PID`).
const TMP_INFIX: &str = ".tmp.";

/// The error of the file operation `op` on `p`, for `map_err`.
fn io_err(op: &'static str, p: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError {
    let path = p.to_owned();
    move |source| CheckpointError::Io { path, op, source }
}

/// Removes the temporary files that [`save_atomic`] writers left in `dir` when they died
/// mid-write (kill -9, power loss): `.NAME.tmp.PID` whose process PID is gone. Files of a
/// live pid (this process's included) are kept. Returns the files removed.
pub fn remove_stale_temporaries(dir: &Path) -> Result<Vec<PathBuf>, CheckpointError> {
    let mut removed = Vec::new();
    for entry in fs::read_dir(dir).map_err(io_err("list directory", dir))? {
        let entry = entry.map_err(io_err("list directory", dir))?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        let Some(pid) = name
            .strip_prefix('.')
            .and_then(|n| n.rsplit_once(TMP_INFIX))
            .filter(|(target, _)| !target.is_empty())
            .and_then(|(_, pid)| pid.parse::<u32>().ok())
        else {
            continue;
        };
        if pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        let path = entry.path();
        if !entry.file_type().is_ok_and(|t| t.is_file()) {
            continue;
        }
        match fs::remove_file(&path) {
            Ok(()) => removed.push(path),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(io_err("remove stale temporary file", &path)(e)),
        }
    }
    Ok(removed)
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
    let tmp = dir.join(format!(".{name}{TMP_INFIX}{}", std::process::id()));
    let result = (|| {
        let mut f = File::create(&tmp).map_err(io_err("create temporary file", &tmp))?;
        f.write_all(&bytes).map_err(io_err("write", &tmp))?;
        f.sync_all().map_err(io_err("fsync", &tmp))?;
        drop(f);
        fs::rename(&tmp, path).map_err(io_err("rename temporary file over", path))?;
        File::open(&dir)
            .and_then(|d| d.sync_all())
            .map_err(io_err("fsync directory", &dir))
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

/// What a file that is not a regular one is, for [`CheckpointError::NotAFile`].
fn kind_of(t: fs::FileType) -> &'static str {
    if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a file"
    }
}

/// The open regular file at `path` and its size. Opened without blocking (a FIFO would
/// wait for a writer) and refused unless regular (a device never ends).
fn open_regular(path: &Path) -> Result<(File, u64), CheckpointError> {
    let file = fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(io_err("read", path))?;
    let meta = file.metadata().map_err(io_err("read", path))?;
    if !meta.is_file() {
        return Err(CheckpointError::NotAFile {
            path: path.to_owned(),
            kind: kind_of(meta.file_type()),
        });
    }
    Ok((file, meta.len()))
}

fn load_impl<T: DeserializeOwned>(
    path: &Path,
    versions: &[u32],
    allow_trailing: bool,
) -> Result<T, CheckpointError> {
    let (mut file, size) = open_regular(path)?;
    let read_err = |source| CheckpointError::Io {
        path: path.to_owned(),
        op: "read",
        source,
    };
    let mut bytes = vec![0u8; size.min(HEADER_LEN as u64) as usize];
    file.read_exact(&mut bytes).map_err(read_err)?;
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
    // the header's length against the file's size, before the payload is allocated
    let got = size;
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
    // `len` is at most the file's size now; a failed allocation is an error, not an abort
    let mut payload = Vec::new();
    payload
        .try_reserve_exact(len as usize)
        .map_err(|e| CheckpointError::Decode {
            path: p(),
            reason: format!("cannot allocate the {len}-byte payload: {e}"),
        })?;
    (&mut file)
        .take(len)
        .read_to_end(&mut payload)
        .map_err(read_err)?;
    if payload.len() as u64 != len {
        // it shrank since its size was taken
        return Err(CheckpointError::Truncated {
            path: p(),
            got: HEADER_LEN as u64 + payload.len() as u64,
            needed,
        });
    }
    let payload = &payload[..];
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

    #[test]
    fn devices_fifos_and_directories_are_refused_at_once() {
        let d = tmpdir("notfile");
        let fifo = d.join("fifo.ckpt");
        let ok = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(ok.success());
        for (path, kind) in [
            (Path::new("/dev/zero"), "character device"),
            (fifo.as_path(), "FIFO"),
            (d.as_path(), "directory"),
        ] {
            let e = load::<State>(path).unwrap_err();
            assert!(matches!(e, CheckpointError::NotAFile { .. }), "{e}");
            let m = msg(e);
            assert!(
                m.contains(&path.display().to_string()) && m.contains(kind),
                "{m}"
            );
            let e = load_prefix::<State>(path).unwrap_err();
            assert!(matches!(e, CheckpointError::NotAFile { .. }), "{e}");
        }
        let _ = fs::remove_dir_all(&d);
    }

    /// The peak resident memory of this process, from /proc/self/status.
    fn peak_rss_bytes() -> u64 {
        let s = fs::read_to_string("/proc/self/status").unwrap();
        let kb: u64 = s
            .lines()
            .find_map(|l| l.strip_prefix("VmHWM:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            .unwrap();
        kb * 1024
    }

    #[test]
    fn a_header_longer_than_the_file_is_refused_before_the_payload_is_read() {
        let (path, bytes) = saved("huge");
        // a header that claims more than any file could hold
        let mut b = bytes.clone();
        b[12..20].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
        fs::write(&path, &b).unwrap();
        let e = load::<State>(&path).unwrap_err();
        assert!(matches!(e, CheckpointError::Truncated { .. }), "{e}");
        // a sparse file of 1 GiB whose header claims a byte more: refused from its header
        // and size, without reading (and holding) the gigabyte
        const SIZE: u64 = 1 << 30;
        let mut b = bytes[..HEADER_LEN].to_vec();
        b[12..20].copy_from_slice(&(SIZE - HEADER_LEN as u64 + 1).to_le_bytes());
        fs::write(&path, &b).unwrap();
        File::options()
            .write(true)
            .open(&path)
            .unwrap()
            .set_len(SIZE)
            .unwrap();
        let e = load::<State>(&path).unwrap_err();
        assert!(
            matches!(e, CheckpointError::Truncated { got: SIZE, .. }),
            "{e}"
        );
        let peak = peak_rss_bytes();
        assert!(peak < SIZE / 2, "peak resident memory {peak} bytes");
        let _ = fs::remove_dir_all(path.parent().unwrap());
    }

    #[test]
    fn stale_temporaries_of_dead_writers_are_removed_and_live_ones_kept() {
        let d = tmpdir("stale");
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let stale = d.join(format!(".checkpoint.ckpt.tmp.{dead}"));
        let own = d.join(format!(".checkpoint.ckpt.tmp.{}", std::process::id()));
        let other = d.join(".checkpoint.ckpt.tmp.notapid");
        let target = d.join("checkpoint.ckpt");
        for f in [&stale, &own, &other, &target] {
            fs::write(f, b"x").unwrap();
        }
        assert_eq!(remove_stale_temporaries(&d).unwrap(), vec![stale.clone()]);
        assert!(!stale.exists());
        assert!(own.exists() && other.exists() && target.exists());
        // what save_atomic names its temporary is what is found
        let (path, _) = saved("stale-name");
        let name = path.file_name().unwrap().to_str().unwrap();
        let tmp = path.with_file_name(format!(".{name}{TMP_INFIX}{dead}"));
        fs::write(&tmp, b"x").unwrap();
        assert_eq!(
            remove_stale_temporaries(path.parent().unwrap()).unwrap(),
            vec![tmp]
        );
        let _ = fs::remove_dir_all(&d);
        let _ = fs::remove_dir_all(path.parent().unwrap());
    }
}
