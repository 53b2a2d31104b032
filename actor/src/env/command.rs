//! The command an environment follows under `[command]` (ours; issue 23): drawn at every
//! reset and redrawn after exponential waiting times (`common::command`), or held fixed by
//! evaluation; and the prior's phase shift, the integral of its command-dependent frequency.

use common::command::{Command, CommandConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Salt of the command generator, against the plain seed of the reset noise and the
/// `[perturb]` salt: the draws of one never move the other's.
const COMMAND_SALT: u64 = 0x9e37_79b9_7f4a_7c15;

pub(super) struct CommandState {
    cfg: CommandConfig,
    rng: ChaCha8Rng,
    pub(super) command: Command,
    /// Held by evaluation instead of drawing.
    pub(super) fixed: Option<Command>,
    /// Control step of the episode at which the next redraw happens.
    next_resample: Option<usize>,
    /// Σ 2π k_f |v_x| dt so far (eq. C1 of docs/commands.md).
    pub(super) phase_shift: f64,
    /// The command curriculum's progress the draws are made under (`[command]`'s ramp).
    pub(super) ramp: f64,
}

impl CommandState {
    pub(super) fn new(cfg: CommandConfig, seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed ^ COMMAND_SALT),
            command: Command::default(),
            fixed: None,
            next_resample: None,
            phase_shift: 0.0,
            ramp: cfg.ramp_progress(0),
            cfg,
        }
    }

    /// At a reset: a new command (or the fixed one) and the time of its redraw.
    pub(super) fn reset(&mut self, dt: f64) {
        self.phase_shift = 0.0;
        self.command = match self.fixed {
            Some(c) => c,
            None => self.cfg.sample_at(self.ramp, &mut self.rng),
        };
        self.next_resample = self.cfg.next_resample_in(&mut self.rng, dt);
    }

    /// The curriculum's progress for the next draws; a no-op without a ramp.
    pub(super) fn set_ramp(&mut self, progress: f64) {
        if self.cfg.ramp_iterations > 0 {
            self.ramp = progress.clamp(0.0, 1.0);
        }
    }

    /// After control step `step` (1-based count) of the episode: redraw if due.
    pub(super) fn after_step(&mut self, step: usize, dt: f64) {
        if self.fixed.is_some() {
            return;
        }
        if self.next_resample == Some(step) {
            self.command = self.cfg.sample_at(self.ramp, &mut self.rng);
            self.next_resample = self
                .cfg
                .next_resample_in(&mut self.rng, dt)
                .map(|n| step + n);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn redraws_happen_at_the_drawn_steps_and_a_fixed_command_holds() {
        let cfg = CommandConfig {
            resample_mean_s: 1.0,
            ..CommandConfig::default()
        };
        let mut cs = CommandState::new(cfg, 7);
        cs.reset(0.05);
        let first = cs.command;
        let due = cs.next_resample.unwrap();
        for step in 1..due {
            cs.after_step(step, 0.05);
            assert_eq!(cs.command, first);
        }
        cs.after_step(due, 0.05);
        assert_ne!(cs.command, first);
        assert!(cs.next_resample.unwrap() > due);
        // the same seed draws the same commands
        let mut again = CommandState::new(CommandConfig::default(), 7);
        again.reset(0.05);
        assert_eq!(again.command, first);
        // held fixed
        let c = Command::new(0.5, 0.0, 0.2);
        cs.set_ramp(0.0); // no ramp in the config: ignored
        assert_eq!(cs.ramp, 1.0);
        cs.fixed = Some(c);
        cs.reset(0.05);
        for step in 1..400 {
            cs.after_step(step, 0.05);
            assert_eq!(cs.command, c);
        }
    }

    #[test]
    fn a_ramp_draws_from_the_ranges_the_learner_sends() {
        let cfg = CommandConfig {
            ramp_iterations: 50,
            start_vx: Some([0.5, 0.5]),
            resample_mean_s: 0.2,
            ..CommandConfig::default()
        };
        let mut cs = CommandState::new(cfg, 3);
        assert_eq!(cs.ramp, 0.0);
        for step in 0..200 {
            if step == 0 {
                cs.reset(0.05);
            } else {
                cs.after_step(step, 0.05);
            }
            assert_eq!(cs.command, Command::new(0.5, 0.0, 0.0));
        }
        cs.set_ramp(1.0);
        cs.reset(0.05);
        let mut seen_wide = false;
        for step in 1..400 {
            cs.after_step(step, 0.05);
            seen_wide |= cs.command.vx < 0.0 && cs.command.wz.abs() > 0.5;
        }
        assert!(seen_wide, "the full ranges are drawn after the ramp");
    }
}
