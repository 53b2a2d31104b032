//! The moving window of finished training episodes behind the progress line and the
//! `mean_return`, `mean_forward_velocity` and `fall_rate` columns of metrics.csv: the last
//! [`EPISODE_WINDOW`] episodes, each as its actor reported it (return, mean forward
//! velocity, fell), in the order the learner received them.

use common::msg::EpisodeRecord;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Episodes in the window.
pub(crate) const EPISODE_WINDOW: usize = 20;

/// Window statistics: mean return, mean forward velocity, share of falls.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowStats {
    pub mean_return: f64,
    pub mean_forward_velocity: f64,
    pub fall_rate: f64,
}

/// The last [`EPISODE_WINDOW`] episodes as (return, mean forward velocity, fell).
/// Serialized as the bare sequence (it is part of the checkpointed progress).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct EpisodeWindow {
    episodes: VecDeque<(f64, f64, bool)>,
}

impl EpisodeWindow {
    /// Add a finished episode, dropping the oldest beyond the window.
    pub fn push(&mut self, e: &EpisodeRecord) {
        self.episodes.push_back((e.ret, e.forward_velocity, e.fell));
        while self.episodes.len() > EPISODE_WINDOW {
            self.episodes.pop_front();
        }
    }

    pub fn len(&self) -> usize {
        self.episodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }

    /// Means over the window; `None` before the first episode.
    pub fn stats(&self) -> Option<WindowStats> {
        let n = self.episodes.len();
        if n == 0 {
            return None;
        }
        let mean =
            |f: fn(&(f64, f64, bool)) -> f64| self.episodes.iter().map(f).sum::<f64>() / n as f64;
        Some(WindowStats {
            mean_return: mean(|e| e.0),
            mean_forward_velocity: mean(|e| e.1),
            fall_rate: mean(|e| if e.2 { 1.0 } else { 0.0 }),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep(ret: f64, v: f64, fell: bool) -> EpisodeRecord {
        EpisodeRecord {
            ret,
            forward_velocity: v,
            length: 10,
            fell,
        }
    }

    #[test]
    fn window_keeps_the_last_episodes_with_their_own_falls() {
        let mut w = EpisodeWindow::default();
        assert!(w.stats().is_none());
        // one batch with 30 episodes, more than the window: episode k returns k, and every
        // third one (k = 0, 3, …, 27) falls. The window holds k = 10..29: falls at
        // 12, 15, 18, 21, 24, 27 (6 of 20), mean return 19.5, mean velocity 1.95.
        for k in 0..30 {
            w.push(&ep(k as f64, 0.1 * k as f64, k % 3 == 0));
        }
        assert_eq!(w.len(), EPISODE_WINDOW);
        let s = w.stats().unwrap();
        assert_eq!(s.fall_rate, 6.0 / 20.0);
        assert!((s.mean_return - 19.5).abs() < 1e-12);
        assert!((s.mean_forward_velocity - 1.95).abs() < 1e-12);
        // falls at the end of a batch are not hidden behind earlier survivors
        for _ in 0..5 {
            w.push(&ep(1.0, 0.0, true));
        }
        // window k = 15..29 (falls 15, 18, 21, 24, 27) and the 5 new falls
        assert_eq!(w.stats().unwrap().fall_rate, (5.0 + 5.0) / 20.0);
    }

    #[test]
    fn serializes_as_the_bare_sequence() {
        let mut w = EpisodeWindow::default();
        w.push(&ep(2.0, 0.5, true));
        let c = bincode::config::standard();
        let a = bincode::serde::encode_to_vec(&w, c).unwrap();
        let b = bincode::serde::encode_to_vec(VecDeque::from([(2.0, 0.5, true)]), c).unwrap();
        assert_eq!(a, b);
    }
}
