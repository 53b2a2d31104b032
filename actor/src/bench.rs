//! `actor bench`: environment steps/s against bare mj_step/s of the same model on the
//! same trajectory, measured in one run.
//!
//! The env runs the prior for `seconds`; every mj_step call inside it is timed, so
//! `physics_steps_per_sec` is bare MuJoCo speed on exactly the states the env visits,
//! and `overhead` is the share of time spent outside mj_step (prior, PD law, reward,
//! observation, contact checks).

use crate::env::Go1Env;
use common::config::{ActionMode, Config};
use serde::Serialize;
use std::time::{Duration, Instant};

#[derive(Debug, Serialize)]
pub struct BenchResult {
    pub physics_steps_per_sec: f64,
    pub env_steps_per_sec: f64,
    /// 1 − frame_skip · env_steps_per_sec / physics_steps_per_sec.
    pub overhead: f64,
    pub frame_skip: usize,
    pub env_steps: usize,
    pub seconds: f64,
}

pub fn bench(cfg: &Config, seconds: f64) -> Result<BenchResult, String> {
    let mut cfg = cfg.clone();
    cfg.policy.mode = ActionMode::PriorOnly;
    let mut env = Go1Env::new(&cfg, 0)?;
    env.enable_physics_timer();
    let delta = vec![0.0; cfg.act_dim()];
    let mut env_steps = 0usize;
    let mut physics_steps = 0usize;
    let t0 = Instant::now();
    let budget = Duration::from_secs_f64(seconds.max(0.2));
    while t0.elapsed() < budget {
        for _ in 0..20 {
            let before = env.physics_steps();
            if env.step(&delta).done() {
                env.reset();
            }
            physics_steps += env.physics_steps() - before;
            env_steps += 1;
        }
    }
    let total = t0.elapsed().as_secs_f64();
    let physics_steps_per_sec = physics_steps as f64 / env.physics_time().as_secs_f64();
    let env_steps_per_sec = env_steps as f64 / total;
    Ok(BenchResult {
        physics_steps_per_sec,
        env_steps_per_sec,
        overhead: 1.0 - cfg.sim.frame_skip as f64 * env_steps_per_sec / physics_steps_per_sec,
        frame_skip: cfg.sim.frame_skip,
        env_steps,
        seconds: total,
    })
}
