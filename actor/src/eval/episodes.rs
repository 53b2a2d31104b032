//! Whole-episode rollouts for evaluation and the prior baseline, spread over threads
//! (each thread owns its own MuJoCo environment).

use crate::env::Go1Env;
use common::config::Config;
use serde::Serialize;

/// Summary of one finished episode.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct EpisodeSummary {
    pub episode_return: f64,
    /// Mean of the per-step forward velocities (m/s).
    pub mean_forward_velocity: f64,
    pub fell: bool,
    pub diverged: bool,
    pub steps: usize,
}

/// The policy side of an episode, with hooks around each step (pushes, recording).
pub trait Controller {
    /// Called before every step with the environment and the current observation
    /// (optional; e.g. to apply external pushes).
    fn before_step(&mut self, _env: &mut Go1Env, _obs: &[f64]) {}
    /// Write the policy output Δa for observation `obs` into `delta`.
    fn act(&mut self, obs: &[f64], delta: &mut [f64]);
    /// Called after every step (optional).
    fn observe(&mut self, _env: &Go1Env) {}
}

/// Δa = 0: the prior alone in residual mode, or the home pose in vanilla mode.
pub struct ZeroController;

impl Controller for ZeroController {
    fn act(&mut self, _obs: &[f64], delta: &mut [f64]) {
        delta.fill(0.0);
    }
}

/// The default number of episode threads: the number of cores.
pub(crate) fn cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// Run one episode from a reset to its end.
pub(crate) fn run_episode(env: &mut Go1Env, ctrl: &mut dyn Controller) -> EpisodeSummary {
    let mut delta = vec![0.0; env.config().act_dim()];
    let mut obs = env.reset().to_vec();
    let mut s = EpisodeSummary::default();
    let mut vel_sum = 0.0;
    loop {
        ctrl.before_step(env, &obs);
        ctrl.act(&obs, &mut delta);
        let out = env.step(&delta);
        ctrl.observe(env);
        s.episode_return += out.reward;
        vel_sum += out.forward_velocity;
        s.steps += 1;
        obs.copy_from_slice(env.obs());
        if out.done() {
            s.fell = out.terminated;
            s.diverged = out.diverged;
            break;
        }
    }
    s.mean_forward_velocity = vel_sum / s.steps as f64;
    s
}

/// Run `episodes` episodes over `threads` threads. Episode k uses seed `seed + k`, so
/// the result does not depend on the number of threads. `make` builds the controller
/// for an episode index.
pub fn run_episodes<C, F>(
    cfg: &Config,
    episodes: usize,
    seed: u64,
    threads: usize,
    make: F,
) -> anyhow::Result<Vec<(EpisodeSummary, C)>>
where
    C: Controller + Send,
    F: Fn(usize) -> C + Sync,
{
    spread(episodes, threads, |k| {
        let mut env = Go1Env::new(cfg, seed.wrapping_add(k as u64))?;
        let mut ctrl = make(k);
        let s = run_episode(&mut env, &mut ctrl);
        Ok((s, ctrl))
    })
}

/// Run `episode_fn(k)` for k in 0..episodes over `threads` threads (thread t takes
/// k = t, t + threads, ...); the results come back in order of k.
pub(crate) fn spread<T: Send>(
    episodes: usize,
    threads: usize,
    episode_fn: impl Fn(usize) -> anyhow::Result<T> + Sync,
) -> anyhow::Result<Vec<T>> {
    type ThreadResult<T> = anyhow::Result<Vec<(usize, T)>>;
    let threads = threads.clamp(1, episodes.max(1));
    let per_thread: Vec<ThreadResult<T>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let f = &episode_fn;
                scope.spawn(move || {
                    (t..episodes)
                        .step_by(threads)
                        .map(|k| f(k).map(|r| (k, r)))
                        .collect()
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("an episode thread panicked")))
            })
            .collect()
    });
    let mut all = Vec::with_capacity(episodes);
    for r in per_thread {
        all.extend(r?);
    }
    all.sort_by_key(|(k, _)| *k);
    Ok(all.into_iter().map(|(_, r)| r).collect())
}

/// Table I statistics over episodes.
#[derive(Debug, Clone, Serialize)]
pub struct TableStats {
    pub episodes: usize,
    pub mean_return: f64,
    pub std_return: f64,
    pub mean_forward_velocity: f64,
    pub std_forward_velocity: f64,
    pub fall_rate: f64,
}

/// Mean and population standard deviation of the values (NaN for none).
pub(crate) fn mean_std(xs: impl Iterator<Item = f64>) -> (f64, f64) {
    let xs: Vec<f64> = xs.collect();
    common::stats::mean_std(&xs)
}

pub fn table_stats(eps: &[EpisodeSummary]) -> TableStats {
    let (mean_return, std_return) = mean_std(eps.iter().map(|e| e.episode_return));
    let (mean_forward_velocity, std_forward_velocity) =
        mean_std(eps.iter().map(|e| e.mean_forward_velocity));
    TableStats {
        episodes: eps.len(),
        mean_return,
        std_return,
        mean_forward_velocity,
        std_forward_velocity,
        fall_rate: eps.iter().filter(|e| e.fell).count() as f64 / eps.len().max(1) as f64,
    }
}
