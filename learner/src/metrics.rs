//! `metrics.csv`: one row per training iteration, appended and flushed as it happens so
//! an interrupted run keeps every finished iteration.

use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

/// Column names, in order.
pub const COLUMNS: [&str; 26] = [
    "iteration",
    "env_steps",
    "wall_time_s",
    "steps_per_sec",
    "episodes",
    "mean_return",
    "mean_forward_velocity",
    "fall_rate",
    "kl",
    "surrogate_improvement",
    "line_search_steps",
    "step_accepted",
    "value_loss",
    "entropy",
    "explained_variance",
    "batch_steps",
    "chunks",
    "stale_chunks_dropped",
    "malformed_chunks_dropped",
    "actor_restarts",
    "actors_lost",
    "logp_gap",
    "collect_s",
    "update_s",
    "actors_killed",
    "shares_reassigned",
];

/// One row; `None` cells (no episode finished yet) are written empty.
#[derive(Debug, Clone, Default)]
pub struct Row {
    pub iteration: u64,
    pub env_steps: u64,
    pub wall_time_s: f64,
    pub steps_per_sec: f64,
    pub episodes: u64,
    pub mean_return: Option<f64>,
    pub mean_forward_velocity: Option<f64>,
    pub fall_rate: Option<f64>,
    pub kl: f64,
    pub surrogate_improvement: f64,
    pub line_search_steps: usize,
    pub step_accepted: bool,
    pub value_loss: f64,
    pub entropy: f64,
    pub explained_variance: f64,
    pub batch_steps: usize,
    pub chunks: usize,
    pub stale_chunks_dropped: u64,
    pub malformed_chunks_dropped: u64,
    pub actor_restarts: u64,
    pub actors_lost: u64,
    pub logp_gap: f64,
    /// Seconds spent gathering the batch and in the update.
    pub collect_s: f64,
    pub update_s: f64,
    /// Lost children killed and replaced (part of `actors_lost`).
    pub actors_killed: u64,
    /// Shares of lost actors asked again from the others.
    pub shares_reassigned: u64,
}

fn opt(x: Option<f64>) -> String {
    x.map(|v| format!("{v}")).unwrap_or_default()
}

impl Row {
    fn cells(&self) -> Vec<String> {
        vec![
            self.iteration.to_string(),
            self.env_steps.to_string(),
            format!("{:.3}", self.wall_time_s),
            format!("{:.1}", self.steps_per_sec),
            self.episodes.to_string(),
            opt(self.mean_return),
            opt(self.mean_forward_velocity),
            opt(self.fall_rate),
            format!("{}", self.kl),
            format!("{}", self.surrogate_improvement),
            self.line_search_steps.to_string(),
            (self.step_accepted as u8).to_string(),
            format!("{}", self.value_loss),
            format!("{}", self.entropy),
            format!("{}", self.explained_variance),
            self.batch_steps.to_string(),
            self.chunks.to_string(),
            self.stale_chunks_dropped.to_string(),
            self.malformed_chunks_dropped.to_string(),
            self.actor_restarts.to_string(),
            self.actors_lost.to_string(),
            format!("{}", self.logp_gap),
            format!("{:.4}", self.collect_s),
            format!("{:.4}", self.update_s),
            self.actors_killed.to_string(),
            self.shares_reassigned.to_string(),
        ]
    }
}

/// Appends rows to `DIR/metrics.csv`.
pub struct MetricsWriter {
    path: PathBuf,
    file: File,
    /// TensorBoard events of the same rows (step = env_steps), when attached.
    tb: Option<crate::tensorboard::TbWriter>,
}

impl MetricsWriter {
    /// Open for appending. A fresh run truncates the file; a resumed run drops rows
    /// past `keep_up_to` (iterations written after the checkpoint it resumes from) so
    /// that every iteration appears once.
    pub fn open(path: &Path, resume_from: Option<u64>) -> Result<Self, String> {
        let err = |e: std::io::Error| format!("{}: {e}", path.display());
        let mut keep = Vec::new();
        if let Some(last) = resume_from
            && path.exists()
        {
            let f = File::open(path).map_err(err)?;
            for (i, line) in BufReader::new(f).lines().enumerate() {
                let line = line.map_err(err)?;
                if i == 0 {
                    continue;
                }
                let it: Option<u64> = line.split(',').next().and_then(|c| c.parse().ok());
                if it.is_some_and(|it| it <= last) {
                    keep.push(line);
                }
            }
        }
        let mut file = OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(true)
            .open(path)
            .map_err(err)?;
        writeln!(file, "{}", COLUMNS.join(",")).map_err(err)?;
        for l in keep {
            writeln!(file, "{l}").map_err(err)?;
        }
        file.flush().map_err(err)?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
            tb: None,
        })
    }

    /// Also write every appended row to TensorBoard event files in `dir` (see
    /// [`crate::tensorboard`]); `resume_at` is the env-step count of the checkpoint a
    /// resumed run continues from.
    pub fn attach_tensorboard(&mut self, dir: &Path, resume_at: Option<u64>) -> Result<(), String> {
        self.tb = Some(crate::tensorboard::TbWriter::open(dir, resume_at)?);
        Ok(())
    }

    pub fn append(&mut self, row: &Row) -> Result<(), String> {
        let cells = row.cells();
        writeln!(self.file, "{}", cells.join(","))
            .and_then(|_| self.file.flush())
            .map_err(|e| format!("{}: {e}", self.path.display()))?;
        if let Some(tb) = &mut self.tb {
            tb.append_cells(row.env_steps, &COLUMNS, &cells)?;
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
        let mut w = MetricsWriter::open(&p, None).unwrap();
        for it in 1..=5 {
            w.append(&Row {
                iteration: it,
                ..Default::default()
            })
            .unwrap();
        }
        drop(w);
        let mut w = MetricsWriter::open(&p, Some(3)).unwrap();
        w.append(&Row {
            iteration: 4,
            mean_return: Some(1.5),
            ..Default::default()
        })
        .unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let lines: Vec<_> = text.lines().collect();
        assert_eq!(lines[0].split(',').count(), COLUMNS.len());
        let its: Vec<_> = lines[1..]
            .iter()
            .map(|l| l.split(',').next().unwrap())
            .collect();
        assert_eq!(its, ["1", "2", "3", "4"]);
        assert!(lines[4].split(',').nth(5) == Some("1.5"));
        assert_eq!(lines[1].split(',').count(), COLUMNS.len());
        std::fs::remove_dir_all(dir).ok();
    }
}
