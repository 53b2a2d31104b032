//! `metrics.csv`'s row: the one definition its writer (the learner, a row per iteration)
//! and its readers (a resumed run, the learning curves of [`crate::curves`]) share, through
//! the `csv` crate. The columns are the fields in order. Cells are written as they always
//! were: times rounded (wall time to ms, collect and update times to 0.1 ms, steps/s to
//! 0.1), every other float in Rust's shortest round-trip form, the step flag as 0/1, and an
//! empty cell for a window statistic before the first finished episode. Read by header
//! name: columns may come in any order and a missing one takes its default, so files
//! written before a column existed still read.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// One row: one training iteration.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Row {
    pub iteration: u64,
    pub env_steps: u64,
    #[serde(serialize_with = "ms")]
    pub wall_time_s: f64,
    #[serde(serialize_with = "tenths")]
    pub steps_per_sec: f64,
    pub episodes: u64,
    /// Window statistics over the last finished episodes (none before the first).
    #[serde(serialize_with = "shortest_or_empty")]
    pub mean_return: Option<f64>,
    #[serde(serialize_with = "shortest_or_empty")]
    pub mean_forward_velocity: Option<f64>,
    #[serde(serialize_with = "shortest_or_empty")]
    pub fall_rate: Option<f64>,
    #[serde(serialize_with = "shortest")]
    pub kl: f64,
    #[serde(serialize_with = "shortest")]
    pub surrogate_improvement: f64,
    pub line_search_steps: usize,
    #[serde(serialize_with = "flag", deserialize_with = "read_flag")]
    pub step_accepted: bool,
    #[serde(serialize_with = "shortest")]
    pub value_loss: f64,
    #[serde(serialize_with = "shortest")]
    pub entropy: f64,
    #[serde(serialize_with = "shortest")]
    pub explained_variance: f64,
    pub batch_steps: usize,
    pub chunks: usize,
    pub stale_chunks_dropped: u64,
    pub malformed_chunks_dropped: u64,
    pub actor_restarts: u64,
    pub actors_lost: u64,
    #[serde(serialize_with = "shortest")]
    pub logp_gap: f64,
    /// Seconds spent gathering the batch and in the update.
    #[serde(serialize_with = "tenth_ms")]
    pub collect_s: f64,
    #[serde(serialize_with = "tenth_ms")]
    pub update_s: f64,
    /// Lost children killed and replaced (part of `actors_lost`).
    pub actors_killed: u64,
    /// Shares of lost actors asked again from the others.
    pub shares_reassigned: u64,
    /// Chunks that never reached the learner in this iteration (gaps in an actor's chunk
    /// sequence numbers: a queue overflowed). 0 in a healthy run.
    pub chunks_lost: u64,
    /// Heartbeats that never reached the learner in this iteration (same test).
    pub heartbeats_lost: u64,
    /// 1 while the run (since its start, or the checkpoint it resumed from) had no actor
    /// lost, replaced or started by hand and no share asked again: the same seed, actor
    /// count and thread count give the same row (its times aside). 0 from the iteration
    /// where that stopped holding on; 0 in files written before the column existed.
    #[serde(serialize_with = "flag", deserialize_with = "read_flag")]
    pub reproducible: bool,
    /// Episodes of this iteration's batch that ended because the simulation diverged
    /// (non-finite or exploding state; counted among the falls). 0 in a healthy run.
    pub diverged_episodes: u64,
    /// Chunks refused because they were produced under another config than the run's
    /// (their config digest differs; also counted in `malformed_chunks_dropped`), since this
    /// learner process started. 0 in a healthy run.
    pub foreign_config_chunks: u64,
    /// With `[perturb.pushes]` only (the column is absent otherwise): the push curriculum's
    /// largest push of this iteration's batch, N.
    #[serde(
        serialize_with = "shortest_or_empty",
        skip_serializing_if = "Option::is_none"
    )]
    pub push_max_newtons: Option<f64>,
    /// With `[perturb.pushes]` only: training pushes started in this iteration's batch.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pushes: Option<u64>,
}

fn shortest<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(v)
}

fn shortest_or_empty<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
    match v {
        Some(v) => s.collect_str(v),
        None => s.serialize_str(""),
    }
}

fn ms<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&format!("{v:.3}"))
}

fn tenths<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&format!("{v:.1}"))
}

fn tenth_ms<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&format!("{v:.4}"))
}

fn flag<S: Serializer>(v: &bool, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_u8(*v as u8)
}

fn read_flag<'de, D: Deserializer<'de>>(d: D) -> Result<bool, D::Error> {
    let text = String::deserialize(d)?;
    match text.as_str() {
        "1" | "true" => Ok(true),
        "0" | "false" => Ok(false),
        other => Err(serde::de::Error::custom(format!(
            "`{other}` is not a flag (0 or 1)"
        ))),
    }
}

impl Row {
    /// The column names, in order (without the `[perturb.pushes]` columns).
    pub fn columns() -> Vec<String> {
        Self::columns_of(&Row::default())
    }

    /// The column names of a run with (`true`) or without `[perturb.pushes]`.
    pub fn columns_for(pushes: bool) -> Vec<String> {
        Self::columns_of(&Row {
            push_max_newtons: pushes.then_some(0.0),
            pushes: pushes.then_some(0),
            ..Row::default()
        })
    }

    /// The column names `row` is written with.
    fn columns_of(row: &Row) -> Vec<String> {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(row).expect("a row serializes");
        let bytes = w.into_inner().expect("in memory");
        let mut r = csv::Reader::from_reader(bytes.as_slice());
        r.headers()
            .expect("in memory")
            .iter()
            .map(str::to_string)
            .collect()
    }

    /// The cells as metrics.csv holds them, in column order.
    pub fn cells(&self) -> Vec<String> {
        let mut w = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(Vec::new());
        w.serialize(self).expect("a row serializes");
        let bytes = w.into_inner().expect("in memory");
        let mut r = csv::ReaderBuilder::new()
            .has_headers(false)
            .from_reader(bytes.as_slice());
        let record = r.records().next().expect("one record").expect("in memory");
        record.iter().map(str::to_string).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The columns and cells of the hand-written writer this definition replaced.
    #[test]
    fn columns_and_cells_are_those_of_existing_files() {
        assert_eq!(
            Row::columns().join(","),
            "iteration,env_steps,wall_time_s,steps_per_sec,episodes,mean_return,\
             mean_forward_velocity,fall_rate,kl,surrogate_improvement,line_search_steps,\
             step_accepted,value_loss,entropy,explained_variance,batch_steps,chunks,\
             stale_chunks_dropped,malformed_chunks_dropped,actor_restarts,actors_lost,\
             logp_gap,collect_s,update_s,actors_killed,shares_reassigned,chunks_lost,\
             heartbeats_lost,reproducible,diverged_episodes,foreign_config_chunks"
        );
        let row = Row {
            iteration: 3,
            env_steps: 2400,
            wall_time_s: 11.23456,
            steps_per_sec: 224.04,
            episodes: 2,
            mean_return: Some(121.36640791927339),
            mean_forward_velocity: None,
            fall_rate: Some(1.0),
            kl: 0.0035764644089754986,
            surrogate_improvement: 1e-15,
            line_search_steps: 1,
            step_accepted: true,
            value_loss: 10.0,
            entropy: -2.5,
            explained_variance: f64::NAN,
            batch_steps: 800,
            chunks: 1,
            stale_chunks_dropped: 0,
            malformed_chunks_dropped: 0,
            actor_restarts: 0,
            actors_lost: 0,
            logp_gap: 1.709743457922741e-14,
            collect_s: 1.23456,
            update_s: 0.02,
            actors_killed: 0,
            shares_reassigned: 4,
            chunks_lost: 5,
            heartbeats_lost: 6,
            reproducible: true,
            diverged_episodes: 2,
            foreign_config_chunks: 7,
            ..Row::default()
        };
        assert_eq!(
            row.cells().join(","),
            "3,2400,11.235,224.0,2,121.36640791927339,,1,0.0035764644089754986,\
             0.000000000000001,1,1,10,-2.5,NaN,800,1,0,0,0,0,\
             0.00000000000001709743457922741,1.2346,0.0200,0,4,5,6,1,2,7"
        );
    }

    /// `[perturb.pushes]` adds two columns at the end; without it the file is as before.
    #[test]
    fn push_columns_only_with_training_pushes_and_they_read_back() {
        assert_eq!(Row::columns_for(false), Row::columns());
        let with = Row::columns_for(true);
        assert_eq!(with.len(), Row::columns().len() + 2);
        assert_eq!(with[with.len() - 2..], ["push_max_newtons", "pushes"]);
        let row = Row {
            iteration: 7,
            push_max_newtons: Some(22.5),
            pushes: Some(31),
            ..Row::default()
        };
        let cells = row.cells();
        assert_eq!(cells.len(), with.len());
        assert_eq!(cells[cells.len() - 2..], ["22.5", "31"]);
        let text = format!("{}\n{}\n", with.join(","), cells.join(","));
        let back: Row = csv::Reader::from_reader(text.as_bytes())
            .deserialize()
            .next()
            .unwrap()
            .unwrap();
        assert_eq!((back.push_max_newtons, back.pushes), (Some(22.5), Some(31)));
        assert_eq!(Row::default().cells().len(), Row::columns().len());
    }

    #[test]
    fn rows_read_back_by_header_name_with_missing_columns_defaulted() {
        let row = Row {
            iteration: 7,
            mean_return: Some(-3.25),
            kl: 0.01,
            step_accepted: true,
            ..Default::default()
        };
        let text = format!("{}\n{}\n", Row::columns().join(","), row.cells().join(","));
        let mut r = csv::Reader::from_reader(text.as_bytes());
        let back: Row = r.deserialize().next().unwrap().unwrap();
        assert_eq!(back, row);
        // an older file: fewer columns, another order
        let old = "kl,iteration,mean_return,step_accepted\n0.5,2,,0\n";
        let mut r = csv::Reader::from_reader(old.as_bytes());
        let back: Row = r.deserialize().next().unwrap().unwrap();
        assert_eq!(
            back,
            Row {
                iteration: 2,
                kl: 0.5,
                ..Default::default()
            }
        );
    }
}
