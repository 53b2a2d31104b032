//! TensorBoard event files: `DIR/tb/events.out.tfevents.<unix seconds>.go1trpo`, one
//! scalar per metrics.csv column under `train/<column>`, step = environment steps.
//!
//! The file is a sequence of records (TFRecord framing, little endian):
//!
//! | bytes | field |
//! | --- | --- |
//! | 8 | length n of the data (u64) |
//! | 4 | masked CRC-32C of the 8 length bytes (u32) |
//! | n | data: one `tensorflow.Event` protobuf |
//! | 4 | masked CRC-32C of the data (u32) |
//!
//! with mask(c) = ((c >> 15) | (c << 17)) + 0xa282ead8. The first record is an Event
//! with `file_version = "brain.Event:2"`. Only the few protobuf fields used here are
//! declared (prost derive, field numbers of tensorflow/core/util/event.proto and
//! summary.proto).
//!
//! A resumed run appends to the newest event file of the directory after dropping the
//! records past the checkpoint's step (as metrics.csv drops the rows past it), so the
//! step axis continues without duplicates. [`read_events`] checks every CRC and names
//! the file and byte offset of the first damaged record.

use prost::Message;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// `tensorflow.Event` (the fields written here).
#[derive(Clone, PartialEq, prost::Message)]
pub struct Event {
    /// Seconds since the Unix epoch.
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    #[prost(int64, tag = "2")]
    pub step: i64,
    #[prost(oneof = "What", tags = "3, 5")]
    pub what: Option<What>,
}

/// The `what` oneof of `tensorflow.Event`.
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum What {
    #[prost(string, tag = "3")]
    FileVersion(String),
    #[prost(message, tag = "5")]
    Summary(Summary),
}

/// `tensorflow.Summary`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Summary {
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

/// `tensorflow.Summary.Value` with a `simple_value` scalar.
#[derive(Clone, PartialEq, prost::Message)]
pub struct SummaryValue {
    #[prost(string, tag = "1")]
    pub tag: String,
    #[prost(float, optional, tag = "2")]
    pub simple_value: Option<f32>,
}

/// The first record's file version.
pub const FILE_VERSION: &str = "brain.Event:2";
/// Prefix of every tag.
pub const TAG_PREFIX: &str = "train/";
const MASK_DELTA: u32 = 0xa282_ead8;

/// Masked CRC-32C as TFRecord stores it.
pub fn masked_crc(data: &[u8]) -> u32 {
    let c = crc32c::crc32c(data);
    c.rotate_right(15).wrapping_add(MASK_DELTA)
}

/// Frame one serialized Event as a record.
pub fn encode_record(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc(data).to_le_bytes());
    out
}

/// Why an event file was refused.
#[derive(Debug, thiserror::Error)]
pub enum TbError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "event file {path}: record {record} at byte {offset}: truncated ({have} of {need} bytes)"
    )]
    Truncated {
        path: PathBuf,
        record: usize,
        offset: usize,
        have: usize,
        need: usize,
    },
    #[error(
        "event file {path}: record {record} at byte {offset}: {what} CRC mismatch (stored {stored:#010x}, computed {computed:#010x})"
    )]
    Crc {
        path: PathBuf,
        record: usize,
        offset: usize,
        what: &'static str,
        stored: u32,
        computed: u32,
    },
    #[error("event file {path}: record {record} at byte {offset}: not an Event protobuf: {reason}")]
    Decode {
        path: PathBuf,
        record: usize,
        offset: usize,
        reason: String,
    },
    #[error("event file {path}: first record is not file_version {FILE_VERSION:?}")]
    NoFileVersion { path: PathBuf },
    /// An event file to continue that is damaged before its last record.
    #[error("{source}; move the file away to start a new one")]
    Damaged { source: Box<TbError> },
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

/// Parse records; returns the events with the byte offset where each record ends, and
/// the first problem met (parsing stops there).
fn parse(path: &Path, bytes: &[u8]) -> (Vec<(Event, usize)>, Option<TbError>) {
    let mut out = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let record = out.len();
        let trunc = |need: usize| TbError::Truncated {
            path: path.to_path_buf(),
            record,
            offset: at,
            have: bytes.len() - at,
            need,
        };
        if bytes.len() - at < 12 {
            return (out, Some(trunc(12)));
        }
        let len_bytes = &bytes[at..at + 8];
        let stored = u32_at(bytes, at + 8);
        let computed = masked_crc(len_bytes);
        if stored != computed {
            let e = TbError::Crc {
                path: path.to_path_buf(),
                record,
                offset: at,
                what: "length",
                stored,
                computed,
            };
            return (out, Some(e));
        }
        let n = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes")) as usize;
        let need = 12usize.saturating_add(n).saturating_add(4);
        if bytes.len() - at < need {
            return (out, Some(trunc(need)));
        }
        let data = &bytes[at + 12..at + 12 + n];
        let stored = u32_at(bytes, at + 12 + n);
        let computed = masked_crc(data);
        if stored != computed {
            let e = TbError::Crc {
                path: path.to_path_buf(),
                record,
                offset: at,
                what: "data",
                stored,
                computed,
            };
            return (out, Some(e));
        }
        match Event::decode(data) {
            Ok(ev) => out.push((ev, at + need)),
            Err(e) => {
                let e = TbError::Decode {
                    path: path.to_path_buf(),
                    record,
                    offset: at,
                    reason: e.to_string(),
                };
                return (out, Some(e));
            }
        }
        at += need;
    }
    (out, None)
}

fn is_file_version(ev: &Event) -> bool {
    matches!(&ev.what, Some(What::FileVersion(v)) if v == FILE_VERSION)
}

/// Read every record of an event file, checking both CRCs of each and that the first
/// record is the file version.
pub fn read_events(path: &Path) -> Result<Vec<Event>, TbError> {
    let bytes = std::fs::read(path).map_err(|source| TbError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let (events, problem) = parse(path, &bytes);
    if let Some(e) = problem {
        return Err(e);
    }
    if !events.first().is_some_and(|(ev, _)| is_file_version(ev)) {
        return Err(TbError::NoFileVersion {
            path: path.to_path_buf(),
        });
    }
    Ok(events.into_iter().map(|(ev, _)| ev).collect())
}

/// The scalars of one event as (tag without prefix, value).
pub fn scalars(ev: &Event) -> Vec<(&str, f32)> {
    match &ev.what {
        Some(What::Summary(s)) => s
            .value
            .iter()
            .filter_map(|v| Some((v.tag.strip_prefix(TAG_PREFIX)?, v.simple_value?)))
            .collect(),
        _ => Vec::new(),
    }
}

/// The event files of a directory, oldest name first.
pub fn event_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("events.out.tfevents."))
        })
        .collect();
    v.sort();
    v
}

fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// Appends one Event of scalars per training iteration.
pub struct TbWriter {
    path: PathBuf,
    file: File,
}

impl TbWriter {
    /// Open `dir` (created if missing). A fresh run starts a new event file; a resumed
    /// run (`resume_at` = the checkpoint's env steps) continues the newest one, keeping
    /// its records up to that step. A torn last record (the learner was killed while
    /// writing it) is dropped with a log line; any other damage is refused.
    pub fn open(dir: &Path, resume_at: Option<u64>) -> Result<Self, TbError> {
        std::fs::create_dir_all(dir).map_err(|source| TbError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        if let Some(step) = resume_at
            && let Some(path) = event_files(dir).pop()
        {
            return Self::continue_file(path, step);
        }
        let secs = now() as u64;
        let mut path = dir.join(format!("events.out.tfevents.{secs}.go1trpo"));
        let mut k = 1;
        while path.exists() {
            path = dir.join(format!("events.out.tfevents.{secs}.go1trpo.{k}"));
            k += 1;
        }
        let file = File::create(&path).map_err(|source| TbError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut w = Self { path, file };
        w.write_event(&Event {
            wall_time: now(),
            step: 0,
            what: Some(What::FileVersion(FILE_VERSION.into())),
        })?;
        Ok(w)
    }

    fn continue_file(path: PathBuf, step: u64) -> Result<Self, TbError> {
        let bytes = std::fs::read(&path).map_err(|source| TbError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let (events, problem) = parse(&path, &bytes);
        match problem {
            None => {}
            Some(e @ TbError::Truncated { .. }) => {
                tracing::warn!("dropping a torn last record: {e}");
            }
            Some(e) => {
                return Err(TbError::Damaged {
                    source: Box::new(e),
                });
            }
        }
        if !events.first().is_some_and(|(ev, _)| is_file_version(ev)) {
            return Err(TbError::NoFileVersion { path });
        }
        // keep the file version and the events up to the checkpoint's step
        let keep = events
            .iter()
            .take_while(|(ev, _)| ev.step <= step as i64)
            .last()
            .map(|&(_, end)| end)
            .unwrap_or(0);
        let file = OpenOptions::new()
            .write(true)
            .open(&path)
            .map_err(|source| TbError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        file.set_len(keep as u64).map_err(|source| TbError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        drop(file);
        let file = OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(|source| TbError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(Self { path, file })
    }

    /// The event file written to.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn write_event(&mut self, ev: &Event) -> Result<(), TbError> {
        self.file
            .write_all(&encode_record(&ev.encode_to_vec()))
            .and_then(|_| self.file.flush())
            .map_err(|source| TbError::Io {
                path: self.path.to_path_buf(),
                source,
            })
    }

    /// One event at `step` with a scalar `train/<name>` per (name, cell) pair; empty
    /// cells (no value yet) are left out. Cells are the metrics.csv text, so the event
    /// file holds exactly what the CSV holds (rounded to f32).
    pub fn append_cells(
        &mut self,
        step: u64,
        names: &[&str],
        cells: &[String],
    ) -> Result<(), TbError> {
        let value = names
            .iter()
            .zip(cells)
            .filter_map(|(n, c)| {
                let v: f64 = c.parse().ok()?;
                Some(SummaryValue {
                    tag: format!("{TAG_PREFIX}{n}"),
                    simple_value: Some(v as f32),
                })
            })
            .collect();
        self.write_event(&Event {
            wall_time: now(),
            step: step as i64,
            what: Some(What::Summary(Summary { value })),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("go1trpo-tb-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn crc32c_and_mask_match_known_values() {
        // CRC-32C check value of "123456789" (RFC 3720 / the Castagnoli polynomial)
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        // ((c >> 15) | (c << 17)) + 0xa282ead8, worked out by hand
        assert_eq!(masked_crc(b"123456789"), 0xc78a_b0e5);
    }

    #[test]
    fn write_read_resume_and_detect_damage() {
        let dir = temp("rw");
        let names = ["iteration", "env_steps", "mean_return"];
        let mut w = TbWriter::open(&dir, None).unwrap();
        for it in 1..=4u64 {
            let ret = if it == 1 {
                String::new()
            } else {
                format!("{}", it as f64 * 1.5)
            };
            w.append_cells(
                it * 100,
                &names,
                &[it.to_string(), (it * 100).to_string(), ret],
            )
            .unwrap();
        }
        let path = w.path().to_path_buf();
        drop(w);
        let ev = read_events(&path).unwrap();
        assert_eq!(ev.len(), 5);
        assert_eq!(ev[0].what, Some(What::FileVersion(FILE_VERSION.into())));
        assert_eq!(
            scalars(&ev[1]),
            vec![("iteration", 1.0), ("env_steps", 100.0)]
        );
        assert_eq!(scalars(&ev[3])[2], ("mean_return", 4.5));

        // resume from step 200: events at 300 and 400 are dropped, the file continues
        let mut w = TbWriter::open(&dir, Some(200)).unwrap();
        assert_eq!(w.path(), path);
        w.append_cells(300, &names, &["3".into(), "300".into(), "9".into()])
            .unwrap();
        drop(w);
        let steps: Vec<i64> = read_events(&path).unwrap().iter().map(|e| e.step).collect();
        assert_eq!(steps, [0, 100, 200, 300]);
        assert_eq!(event_files(&dir).len(), 1);

        // one flipped byte anywhere is reported with the file's name
        let good = std::fs::read(&path).unwrap();
        for at in [3, 10, 20, good.len() - 1, good.len() / 2] {
            let mut bad = good.clone();
            bad[at] ^= 0x10;
            std::fs::write(&path, &bad).unwrap();
            let e = read_events(&path).unwrap_err().to_string();
            assert!(e.contains(&path.display().to_string()), "{e}");
            assert!(
                e.contains("CRC mismatch") || e.contains("truncated"),
                "byte {at}: {e}"
            );
        }
        // a torn tail is dropped on resume, other damage is refused
        std::fs::write(&path, &good[..good.len() - 5]).unwrap();
        assert!(
            read_events(&path)
                .unwrap_err()
                .to_string()
                .contains("truncated")
        );
        drop(TbWriter::open(&dir, Some(1000)).unwrap());
        assert_eq!(read_events(&path).unwrap().len(), 3);
        let mut bad = std::fs::read(&path).unwrap();
        bad[30] ^= 1;
        std::fs::write(&path, &bad).unwrap();
        let e = TbWriter::open(&dir, Some(1000)).err().unwrap().to_string();
        assert!(e.contains("CRC mismatch"), "{e}");
        std::fs::remove_dir_all(dir).ok();
    }
}
