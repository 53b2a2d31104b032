//! The data of the learning curves (paper Fig. 2), apart from their drawing
//! ([`crate::plot::learning_curves`], feature `plot`): each run directory's `metrics.csv`
//! read as (env_steps, mean_return) points, the mean and min–max over the seeds of a
//! configuration, and run directories grouped into labelled configurations.
//!
//! `metrics.csv` is read as [`Row`]s by header name: only `env_steps` and `mean_return` are
//! used, other columns may come in any order or be missing, and an empty or `NaN` return (an
//! iteration in which no episode finished) is skipped.

use std::path::{Path, PathBuf};

use crate::metrics::Row;

/// The file each run directory holds.
pub const METRICS_FILE: &str = "metrics.csv";
/// Why the learning-curve data could not be read.
#[derive(Debug, thiserror::Error)]
pub enum CurveError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The header lacks a column that the curves need.
    #[error("{path}: no column `{column}` in the header")]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column.
        column: &'static str,
    },
    /// A row could not be parsed.
    #[error("{path}, line {line}: {reason}")]
    BadRow {
        /// The file.
        path: PathBuf,
        /// One-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// Nothing to draw.
    #[error("no learning curve to draw: {0}")]
    Empty(String),
}

/// One run's curve: (env_steps, mean_return) pairs with a finite return, sorted by env_steps
/// (of rows with equal env_steps, as after a resumed run, the last one is kept). Rows are
/// [`Row`]s read by header name, so only `env_steps` and `mean_return` must be there.
pub fn read_metrics_csv(path: &Path) -> Result<Vec<(f64, f64)>, CurveError> {
    let io = |source: std::io::Error| CurveError::Io {
        path: path.to_path_buf(),
        source,
    };
    let text = std::fs::read_to_string(path).map_err(io)?;
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(true)
        .from_reader(text.as_bytes());
    let headers = reader.headers().cloned().unwrap_or_default();
    for column in ["env_steps", "mean_return"] {
        if !headers.iter().any(|h| h == column) {
            return Err(CurveError::MissingColumn {
                path: path.to_path_buf(),
                column,
            });
        }
    }
    let records: Vec<csv::StringRecord> = reader
        .records()
        .filter(|r| !matches!(r, Ok(r) if r.len() == 1 && r[0].is_empty()))
        .collect::<Result<_, _>>()
        .map_err(|e| CurveError::BadRow {
            path: path.to_path_buf(),
            line: e.position().map_or(0, |p| p.line() as usize),
            reason: e.to_string(),
        })?;
    let mut points = Vec::new();
    for (k, record) in records.iter().enumerate() {
        let line = record.position().map_or(0, |p| p.line() as usize);
        let bad = |reason: String| CurveError::BadRow {
            path: path.to_path_buf(),
            line,
            reason,
        };
        if record.len() != headers.len() {
            // A run stopped while writing leaves a short last line: skip it.
            if k + 1 == records.len() && record.len() < headers.len() {
                break;
            }
            return Err(bad(format!(
                "{} fields where the header has {}",
                record.len(),
                headers.len()
            )));
        }
        let row: Row = record
            .deserialize(Some(&headers))
            .map_err(|e| bad(e.to_string()))?;
        if let Some(ret) = row.mean_return.filter(|r| r.is_finite()) {
            points.push((row.env_steps as f64, ret));
        }
    }
    // Stable sort, then keep the last of equal env_steps.
    points.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut unique: Vec<(f64, f64)> = Vec::with_capacity(points.len());
    for p in points {
        match unique.last_mut() {
            Some(last) if last.0 == p.0 => *last = p,
            _ => unique.push(p),
        }
    }
    Ok(unique)
}

/// The seeds of one configuration on a common env_steps grid.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedBand {
    /// The union of the seeds' env_steps, ascending.
    pub env_steps: Vec<f64>,
    /// Mean return over the seeds whose curve spans that step (linear interpolation between a
    /// seed's own points; a seed contributes nowhere outside its first and last point).
    pub mean: Vec<f64>,
    /// Smallest return over those seeds.
    pub min: Vec<f64>,
    /// Largest return over those seeds.
    pub max: Vec<f64>,
    /// How many seeds span that step.
    pub seeds: Vec<usize>,
}

/// Linear interpolation of a sorted curve at `x`; `None` outside its span.
fn interpolate(curve: &[(f64, f64)], x: f64) -> Option<f64> {
    let (first, last) = (curve.first()?, curve.last()?);
    if x < first.0 || x > last.0 {
        return None;
    }
    let i = curve.partition_point(|p| p.0 < x);
    let hi = curve[i];
    if hi.0 == x || i == 0 {
        return Some(hi.1);
    }
    let lo = curve[i - 1];
    Some(lo.1 + (hi.1 - lo.1) * (x - lo.0) / (hi.0 - lo.0))
}

/// Mean and min–max of several seeds' curves (each as from [`read_metrics_csv`]).
pub fn seed_band(curves: &[Vec<(f64, f64)>]) -> SeedBand {
    let mut grid: Vec<f64> = curves.iter().flatten().map(|p| p.0).collect();
    grid.sort_by(f64::total_cmp);
    grid.dedup();
    let mut band = SeedBand {
        env_steps: Vec::new(),
        mean: Vec::new(),
        min: Vec::new(),
        max: Vec::new(),
        seeds: Vec::new(),
    };
    for x in grid {
        let values: Vec<f64> = curves.iter().filter_map(|c| interpolate(c, x)).collect();
        if values.is_empty() {
            continue;
        }
        band.env_steps.push(x);
        band.mean.push(crate::stats::mean(&values));
        band.min
            .push(values.iter().copied().fold(f64::INFINITY, f64::min));
        band.max
            .push(values.iter().copied().fold(f64::NEG_INFINITY, f64::max));
        band.seeds.push(values.len());
    }
    band
}

/// Groups run directories into labelled configurations: a directory named like a seed
/// (`seed3`, `s3`, `3`) takes its parent's name, and a trailing `_seed3`, `-seed3`, `_s3` or
/// `-s3` is cut; directories with the same label form one group, in order of first appearance.
pub fn label_runs(dirs: &[PathBuf]) -> Vec<(String, Vec<PathBuf>)> {
    fn is_seed(s: &str) -> bool {
        let digits = s
            .strip_prefix("seed")
            .or_else(|| s.strip_prefix('s'))
            .unwrap_or(s);
        !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit())
    }
    let mut groups: Vec<(String, Vec<PathBuf>)> = Vec::new();
    for dir in dirs {
        let name = |p: &Path| {
            p.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| p.display().to_string())
        };
        let own = name(dir);
        let label = if is_seed(&own) {
            dir.parent().map(name).unwrap_or(own)
        } else {
            match own.rfind(['_', '-']) {
                Some(cut) if cut > 0 && is_seed(&own[cut + 1..]) => own[..cut].to_string(),
                _ => own,
            }
        };
        match groups.iter_mut().find(|(l, _)| *l == label) {
            Some((_, members)) => members.push(dir.clone()),
            None => groups.push((label, vec![dir.clone()])),
        }
    }
    groups
}

/// Run directories with a metrics.csv, for the tests of this module and of the plots.
#[cfg(test)]
pub(crate) mod test_files {
    use super::METRICS_FILE;
    use std::path::{Path, PathBuf};

    /// A fresh directory `name` under this process's scratch directory.
    pub(crate) fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir()
            .join(format!("common-curves-{}", std::process::id()))
            .join(name);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// `csv` as `dir`/metrics.csv; returns `dir`.
    pub(crate) fn write(dir: &Path, csv: &str) -> PathBuf {
        std::fs::create_dir_all(dir).unwrap();
        std::fs::write(dir.join(METRICS_FILE), csv).unwrap();
        dir.to_path_buf()
    }
}

#[cfg(test)]
mod tests {
    use super::test_files::{scratch, write};
    use super::*;

    #[test]
    fn csv_is_read_by_header_name_skipping_missing_returns() {
        let dir = scratch("parse");
        write(
            &dir,
            "iteration,mean_return,kl,env_steps,std_return\n\
             0,,0.01,1000,\n\
             1,NaN,0.01,2000,nan\n\
             2, 12.5 ,0.01,3000,1\n\
             \n\
             3,20,0.01,4000,1\n\
             3,21,0.01,4000,1\n\
             4,30,0.0",
        );
        // Rows 0 and 1 have no return; the duplicate step keeps its last row; the cut last line
        // of an interrupted run is skipped.
        let curve = read_metrics_csv(&dir.join(METRICS_FILE)).unwrap();
        assert_eq!(curve, vec![(3000.0, 12.5), (4000.0, 21.0)]);
    }

    #[test]
    fn bad_files_are_clear_errors() {
        let dir = scratch("bad");
        let path = write(&dir, "iteration,env_steps\n0,100\n").join(METRICS_FILE);
        let err = read_metrics_csv(&path).unwrap_err();
        assert!(err.to_string().contains("mean_return"), "{err}");
        let path = write(&dir, "env_steps,mean_return\n100,abc\n200,1\n").join(METRICS_FILE);
        let err = read_metrics_csv(&path).unwrap_err();
        assert!(matches!(err, CurveError::BadRow { line: 2, .. }), "{err}");
        let path = write(&dir, "env_steps,mean_return\n100,1,7\n200,1\n").join(METRICS_FILE);
        assert!(matches!(
            read_metrics_csv(&path),
            Err(CurveError::BadRow { line: 2, .. })
        ));
        let err = read_metrics_csv(&dir.join("absent.csv")).unwrap_err();
        assert!(matches!(err, CurveError::Io { .. }));
    }

    #[test]
    fn band_is_mean_min_max_over_interpolated_seeds() {
        let a = vec![(0.0, 0.0), (100.0, 10.0), (200.0, 20.0)];
        let b = vec![(0.0, 4.0), (200.0, 8.0)];
        let c = vec![(50.0, 1.0), (300.0, 1.0)];
        let band = seed_band(&[a, b, c]);
        assert_eq!(band.env_steps, vec![0.0, 50.0, 100.0, 200.0, 300.0]);
        assert_eq!(band.seeds, vec![2, 3, 3, 3, 1]);
        // At 100: a = 10, b interpolates to 6, c = 1.
        assert!((band.mean[2] - 17.0 / 3.0).abs() < 1e-12);
        assert_eq!((band.min[2], band.max[2]), (1.0, 10.0));
        // At 50: a = 5, b = 5, c = 1.
        assert!((band.mean[1] - 11.0 / 3.0).abs() < 1e-12);
        // At 0 only a and b have started; at 300 only c remains.
        assert_eq!((band.mean[0], band.min[0], band.max[0]), (2.0, 0.0, 4.0));
        assert_eq!((band.mean[4], band.min[4], band.max[4]), (1.0, 1.0, 1.0));
    }

    #[test]
    fn run_directories_are_grouped_by_label() {
        let dirs: Vec<PathBuf> = [
            "runs/vanilla_trpo_seed0",
            "runs/residual_trpo/seed0",
            "runs/vanilla_trpo_seed1",
            "runs/residual_trpo/seed1",
            "runs/alpha_0.05-s2",
            "runs/plain",
        ]
        .iter()
        .map(PathBuf::from)
        .collect();
        let groups = label_runs(&dirs);
        let labels: Vec<(&str, usize)> =
            groups.iter().map(|(l, d)| (l.as_str(), d.len())).collect();
        assert_eq!(
            labels,
            vec![
                ("vanilla_trpo", 2),
                ("residual_trpo", 2),
                ("alpha_0.05", 1),
                ("plain", 1)
            ]
        );
    }
}
