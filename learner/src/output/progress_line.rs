//! The progress line of an iteration on stdout, and when it is due: at most every
//! `--progress-every` seconds, and always for the first and the last iteration.

use common::metrics::Row;
use std::time::Instant;

fn fmt_opt(x: Option<f64>, prec: usize) -> String {
    x.map(|v| format!("{v:.prec$}"))
        .unwrap_or_else(|| "-".into())
}

/// The progress line of a row, out of `total` iterations, with `actors` live actors.
pub(crate) fn progress_line(row: &Row, total: u64, actors: usize) -> String {
    format!(
        "iter {:>5}/{total}  steps {:>9}  {:>6.0} steps/s  return {:>7}  vel {:>6}  falls {:>5}  kl {:.4}  actors {actors}",
        row.iteration,
        row.env_steps,
        row.steps_per_sec,
        fmt_opt(row.mean_return, 1),
        fmt_opt(row.mean_forward_velocity, 3),
        fmt_opt(row.fall_rate, 2),
        row.kl,
    )
}

/// When the progress line is due: the first iteration, then every `every` seconds, and
/// the last iteration of the run.
#[derive(Debug)]
pub(crate) struct ProgressPrinter {
    every_s: f64,
    total: u64,
    last: Option<Instant>,
}

impl ProgressPrinter {
    pub(crate) fn new(every_s: f64, total: u64) -> Self {
        Self {
            every_s,
            total,
            last: None,
        }
    }

    /// Whether to print after `iteration`; if so, the clock restarts.
    pub(crate) fn due(&mut self, iteration: u64) -> bool {
        let due = self
            .last
            .is_none_or(|t| t.elapsed().as_secs_f64() >= self.every_s)
            || iteration == self.total;
        if due {
            self.last = Some(Instant::now());
        }
        due
    }

    /// Print the progress line of `row` if it is due.
    pub(crate) fn maybe_print(&mut self, row: &Row, actors: usize) {
        if self.due(row.iteration) {
            println!("{}", progress_line(row, self.total, actors));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_is_printed_first_then_by_the_clock_and_at_the_end() {
        let mut p = ProgressPrinter::new(3600.0, 10);
        assert!(p.due(1));
        assert!(!p.due(2));
        assert!(!p.due(9));
        assert!(p.due(10));
        let mut every = ProgressPrinter::new(0.0, 10);
        assert!((1..=10).all(|i| every.due(i)));
    }
}
