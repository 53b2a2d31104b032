//! `metrics.csv`: one row per training iteration ([`Row`], defined in `common::metrics`
//! for writer and readers alike), appended and flushed as it happens so an interrupted run
//! keeps every finished iteration.

use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};

pub(crate) use common::metrics::Row;

/// Appends rows to `DIR/metrics.csv`.
pub(crate) struct MetricsWriter {
    path: PathBuf,
    csv: csv::Writer<File>,
    /// The column names, for the TensorBoard tags.
    columns: Vec<String>,
    /// TensorBoard events of the same rows (step = env_steps), when attached.
    tb: Option<crate::output::tensorboard::TbWriter>,
}

/// Why metrics.csv or the event file could not be written.
#[derive(Debug, thiserror::Error)]
pub(crate) enum MetricsError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {source}", path.display())]
    Csv { path: PathBuf, source: csv::Error },
    #[error(transparent)]
    Tb(#[from] crate::output::tensorboard::TbError),
}

impl MetricsWriter {
    /// Open for appending. A fresh run truncates the file; a resumed run drops rows
    /// past `resume_from` (iterations written after the checkpoint it resumes from) so
    /// that every iteration appears once. A row that does not read (the cut last line of
    /// a killed run) is dropped too.
    /// `pushes`: the run has `[perturb.pushes]`, whose two columns follow the others.
    pub(crate) fn open(
        path: &Path,
        resume_from: Option<u64>,
        pushes: bool,
    ) -> Result<Self, MetricsError> {
        let err = |source| MetricsError::Io {
            path: path.to_path_buf(),
            source,
        };
        let csv_err = |source| MetricsError::Csv {
            path: path.to_path_buf(),
            source,
        };
        let mut keep = Vec::new();
        if let Some(last) = resume_from
            && path.exists()
        {
            let mut reader = csv::Reader::from_path(path).map_err(csv_err)?;
            for row in reader.deserialize::<Row>() {
                match row {
                    Ok(row) if row.iteration <= last => keep.push(row),
                    _ => {}
                }
            }
        }
        let file = OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(true)
            .open(path)
            .map_err(err)?;
        let mut csv = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(file);
        let columns = Row::columns_for(pushes);
        csv.write_record(&columns).map_err(csv_err)?;
        for row in &keep {
            csv.serialize(row).map_err(csv_err)?;
        }
        csv.flush().map_err(err)?;
        Ok(Self {
            path: path.to_path_buf(),
            csv,
            columns,
            tb: None,
        })
    }

    /// Also write every appended row to TensorBoard event files in `dir` (see
    /// [`crate::output::tensorboard`]); `resume_at` is the env-step count of the checkpoint a
    /// resumed run continues from.
    pub(crate) fn attach_tensorboard(
        &mut self,
        dir: &Path,
        resume_at: Option<u64>,
    ) -> Result<(), MetricsError> {
        self.tb = Some(crate::output::tensorboard::TbWriter::open(dir, resume_at)?);
        Ok(())
    }

    pub(crate) fn append(&mut self, row: &Row) -> Result<(), MetricsError> {
        let path = || self.path.clone();
        self.csv
            .serialize(row)
            .map_err(|source| MetricsError::Csv {
                path: path(),
                source,
            })?;
        self.csv.flush().map_err(|source| MetricsError::Io {
            path: path(),
            source,
        })?;
        if let Some(tb) = &mut self.tb {
            let names: Vec<&str> = self.columns.iter().map(String::as_str).collect();
            tb.append_cells(row.env_steps, &names, &row.cells())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resume_keeps_rows_up_to_the_checkpoint() {
        let dir = std::env::temp_dir().join(format!("go1trpo-metrics-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("metrics.csv");
        let mut w = MetricsWriter::open(&p, None, false).unwrap();
        for it in 1..=5 {
            w.append(&Row {
                iteration: it,
                ..Default::default()
            })
            .unwrap();
        }
        drop(w);
        let mut w = MetricsWriter::open(&p, Some(3), false).unwrap();
        w.append(&Row {
            iteration: 4,
            mean_return: Some(1.5),
            ..Default::default()
        })
        .unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let lines: Vec<_> = text.lines().collect();
        assert_eq!(lines[0].split(',').count(), Row::columns().len());
        let its: Vec<_> = lines[1..]
            .iter()
            .map(|l| l.split(',').next().unwrap())
            .collect();
        assert_eq!(its, ["1", "2", "3", "4"]);
        assert!(lines[4].split(',').nth(5) == Some("1.5"));
        assert_eq!(lines[1].split(',').count(), Row::columns().len());
        std::fs::remove_dir_all(dir).ok();
    }
}
