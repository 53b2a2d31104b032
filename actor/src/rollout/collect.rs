//! The environments of one actor process and how they collect a chunk (`actor.envs`, E):
//! E Go1 instances stepped in lockstep, one policy forward pass per step over all their
//! observations, and one chunk per policy version in which each environment's steps form
//! one contiguous segment (see `common::msg`). Each environment keeps its own episode
//! across chunks, its own seed and its own action noise; each segment is normalized from
//! the shipped statistics as a chunk of its own is, so the learner treats a segment end as
//! a chunk end (GAE, eq. 6, bootstraps there) and replays every segment on its own.
//!
//! The forward pass over the E states ([`GaussianPolicy::mean_rows`]) reads each weight
//! column once for all of them and gives each state's mean bit for bit as the single-state
//! pass does, so with E = 1 the chunk is what the single-environment actor always wrote
//! (same seed, noise stream and arithmetic), and environment k of E behaves exactly as
//! an actor of its own seed given the same steps would.

use crate::env::{EnvError, Go1Env};
use common::config::Config;
use common::gaussian::{GaussianPolicy, sample_around_mean};
use common::mlp::Workspace;
use common::msg::{ChunkViewMut, mark_segments};
use common::normalizer::RunningNorm;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Mixes the actor seed with the action-noise stream (the single-environment actor's).
const NOISE_SALT: u64 = 0x9e37_79b9_7f4a_7c15;

/// The environment seed of environment `k` of an actor of seed `actor_seed`: the actor seed
/// itself for environment 0, a SplitMix64 hash of (seed, k) for the others, so that they
/// do not coincide with the plain seeds the learner hands to the next actors.
pub(crate) fn env_seed(actor_seed: u64, k: usize) -> u64 {
    if k == 0 {
        return actor_seed;
    }
    let mut z = actor_seed ^ (k as u64).wrapping_mul(0xd1b5_4a32_d192_ed03);
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// An episode in progress (it may span several chunks).
#[derive(Debug, Default, Clone, Copy)]
struct Episode {
    ret: f64,
    vel_sum: f64,
    steps: usize,
}

/// One environment with its action noise and its episode in progress.
struct Slot {
    env: Go1Env,
    rng: ChaCha8Rng,
    episode: Episode,
}

/// What the header of a collected chunk needs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ChunkCounts {
    pub falls: u32,
    pub truncations: u32,
    pub segments: u32,
    /// Falls that were a diverged simulation.
    pub diverged: u32,
    /// Training pushes that started.
    pub pushes: u32,
}

/// The E environments of an actor and the buffers of their batched forward pass.
pub struct Rollout {
    policy: GaussianPolicy,
    slots: Vec<Slot>,
    ws: Workspace,
    /// Normalized observations of the stepping environments, row-major.
    batch: Vec<f64>,
    /// Their means, row-major.
    means: Vec<f64>,
    /// Per environment: its steps of the chunk being collected, and its first row.
    lens: Vec<usize>,
    starts: Vec<usize>,
    /// The nonzero `lens`, in order: the segment lengths.
    segments: Vec<usize>,
    /// The environments that still step at the current lockstep step.
    active: Vec<usize>,
    /// Environment that gets the first of the extra steps of the next share not divisible
    /// by E (turns go round, so no environment falls behind).
    next_extra: usize,
}

impl Rollout {
    /// `envs` environments of an actor of seed `seed` (environment k: `env_seed`).
    pub fn new(cfg: &Config, seed: u64, envs: usize) -> Result<Self, EnvError> {
        assert!(envs >= 1, "an actor steps at least one environment");
        let policy = GaussianPolicy::from_config(cfg.obs_dim(), cfg.act_dim(), &cfg.policy);
        let slots = (0..envs)
            .map(|k| {
                let s = env_seed(seed, k);
                Ok(Slot {
                    env: Go1Env::new(cfg, s)?,
                    rng: ChaCha8Rng::seed_from_u64(s ^ NOISE_SALT),
                    episode: Episode::default(),
                })
            })
            .collect::<Result<Vec<_>, EnvError>>()?;
        Ok(Self {
            ws: policy.workspace(),
            batch: vec![0.0; envs * cfg.obs_dim()],
            means: vec![0.0; envs * cfg.act_dim()],
            lens: vec![0; envs],
            starts: vec![0; envs],
            segments: Vec::with_capacity(envs),
            active: Vec::with_capacity(envs),
            policy,
            slots,
            next_extra: 0,
        })
    }

    /// The push curriculum's largest training push for the next chunks (`[perturb.pushes]`).
    pub fn set_push_max_newtons(&mut self, newtons: f64) {
        for s in &mut self.slots {
            s.env.set_push_max_newtons(newtons);
        }
    }

    /// The terrain curriculum's upper roughness bound (m) for the next resets
    /// (`[perturb.terrain]` with `ramp_iterations`; a no-op otherwise).
    pub fn set_terrain_max_m(&mut self, max_m: f64) {
        for s in &mut self.slots {
            s.env.set_terrain_max_m(max_m);
        }
    }

    /// The command curriculum's progress for the next draws (`[command]` with
    /// `ramp_iterations`; a no-op otherwise).
    pub fn set_command_ramp(&mut self, progress: f64) {
        for s in &mut self.slots {
            s.env.set_command_ramp(progress);
        }
    }

    /// E.
    pub(crate) fn envs(&self) -> usize {
        self.slots.len()
    }

    /// The policy architecture the chunks are sampled from.
    pub(crate) fn policy(&self) -> &GaussianPolicy {
        &self.policy
    }

    /// The steps each environment takes of a share of `steps` into `lens`, and the
    /// first row of each into `starts`: ⌊steps / E⌋ each, and one more for `steps mod E`
    /// of them, in turns.
    fn split(&mut self, steps: usize) {
        let e = self.envs();
        let (base, extra) = (steps / e, steps % e);
        let mut at = 0;
        for k in 0..e {
            let n = base + usize::from((k + e - self.next_extra) % e < extra);
            self.lens[k] = n;
            self.starts[k] = at;
            at += n;
        }
        self.next_extra = (self.next_extra + extra) % e;
    }

    /// Collects `b.layout.steps` steps with `params` into `b` (zero-filled, or holding an
    /// earlier chunk: every block is written), each environment's steps normalized from
    /// `norm` (the shipped statistics) on. `beat(steps_done)` is called every 128 lockstep
    /// steps, for the heartbeat of long chunks. Nothing is allocated per step (the buffers
    /// are the rollout's; `tests/collect_no_alloc.rs` counts).
    /// Fails only with the error of `beat`.
    pub fn collect<E>(
        &mut self,
        cfg: &Config,
        params: &[f64],
        norm: &RunningNorm,
        b: &mut ChunkViewMut<'_>,
        beat: &mut dyn FnMut(usize) -> Result<(), E>,
    ) -> Result<ChunkCounts, E> {
        let steps = b.layout.steps;
        let act_dim = b.layout.act_dim;
        let e = self.envs();
        self.split(steps);
        let (lens, starts) = (&self.lens, &self.starts);
        self.segments.clear();
        self.segments
            .extend(lens.iter().copied().filter(|&n| n > 0));
        let mut counts = ChunkCounts {
            segments: mark_segments(b.segment_end, &self.segments),
            ..Default::default()
        };
        // each segment starts from the shipped statistics (the learner replays it so); E
        // clones per chunk, nothing per step
        let mut norms: Vec<RunningNorm> = vec![norm.clone(); e];
        let update = cfg.obs_norm.update;
        let (_, log_std) = self.policy.split(params);
        let obs_dim = b.layout.obs_dim;
        let longest = lens.iter().copied().max().unwrap_or(0);
        let mut done = 0usize;
        let active = &mut self.active;
        for t in 0..longest {
            if t % 128 == 127 {
                beat(done)?;
            }
            active.clear();
            active.extend((0..e).filter(|&k| lens[k] > t));
            let n = active.len();
            for (i, &k) in active.iter().enumerate() {
                let row = starts[k] + t;
                let obs = self.slots[k].env.obs();
                let z = &mut self.batch[i * obs_dim..(i + 1) * obs_dim];
                norms[k].observe_and_normalize(update, obs, z);
                b.obs_row(row).copy_from_slice(obs);
            }
            // one pass over the n states
            let means = &mut self.means[..n * act_dim];
            self.policy
                .mean_rows(params, &self.batch[..n * obs_dim], n, &mut self.ws, means);
            for (i, &k) in active.iter().enumerate() {
                let row = starts[k] + t;
                let a = b.action_row(row);
                a.copy_from_slice(&means[i * act_dim..(i + 1) * act_dim]);
                b.logp[row] = sample_around_mean(log_std, &mut self.slots[k].rng, true, a);
            }
            for &k in active.iter() {
                let row = starts[k] + t;
                let slot = &mut self.slots[k];
                let out = slot
                    .env
                    .step(&b.actions[row * act_dim..(row + 1) * act_dim]);
                b.next_obs_row(row).copy_from_slice(slot.env.obs());
                b.rewards[row] = out.reward;
                b.terminated[row] = if out.terminated { 1.0 } else { 0.0 };
                b.truncated[row] = if out.truncated { 1.0 } else { 0.0 };
                let ep = &mut slot.episode;
                ep.ret += out.reward;
                ep.vel_sum += out.forward_velocity;
                ep.steps += 1;
                if out.done() {
                    let velocity = ep.vel_sum / ep.steps as f64;
                    b.end_episode(row, ep.ret, velocity, ep.steps as u64);
                    if out.terminated {
                        counts.falls += 1;
                        counts.diverged += out.diverged as u32;
                    } else {
                        counts.truncations += 1;
                    }
                    *ep = Episode::default();
                    slot.env.reset();
                } else {
                    b.end_episode(row, 0.0, 0.0, 0);
                }
            }
            done += active.len();
        }
        for s in &mut self.slots {
            counts.pushes += s.env.take_pushes_started() as u32;
        }
        Ok(counts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::gaussian::log_prob;
    use common::msg::{ChunkExpect, ChunkHeader, ChunkLayout, validate_chunk};

    /// The shipped residual config with 30-step episodes (so episodes end inside chunks).
    fn cfg() -> Config {
        let mut c =
            Config::load(&common::config::workspace_root().join("configs/residual_trpo.toml"))
                .unwrap();
        c.sim.episode_steps = 30;
        c
    }

    fn params(cfg: &Config) -> Vec<f64> {
        let p = GaussianPolicy::from_config(cfg.obs_dim(), cfg.act_dim(), &cfg.policy);
        p.init_with(
            &mut ChaCha8Rng::seed_from_u64(3),
            cfg.policy.init_log_std,
            cfg.policy.init,
        )
    }

    fn layout(cfg: &Config, steps: usize) -> ChunkLayout {
        ChunkLayout {
            steps,
            obs_dim: cfg.obs_dim(),
            act_dim: cfg.act_dim(),
        }
    }

    /// Some shipped statistics (a few made-up observations taken in).
    fn shipped(cfg: &Config) -> RunningNorm {
        let mut n = RunningNorm::from_config(cfg.obs_dim(), &cfg.obs_norm);
        let rows: Vec<f64> = (0..3 * cfg.obs_dim())
            .map(|i| ((i * 7) % 13) as f64 * 0.1)
            .collect();
        n.update(&rows);
        n
    }

    /// Chunks of `shares` with `envs` environments of an actor of seed 11, and their headers.
    fn collect(cfg: &Config, envs: usize, shares: &[usize]) -> Vec<(ChunkHeader, Vec<f64>)> {
        let (p, norm) = (params(cfg), shipped(cfg));
        let mut r = Rollout::new(cfg, 11, envs).unwrap();
        shares
            .iter()
            .map(|&steps| {
                let l = layout(cfg, steps);
                let mut body = vec![0.0; l.len()];
                let c = r
                    .collect(cfg, &p, &norm, &mut l.view_mut(&mut body), &mut |_| {
                        Ok::<_, std::convert::Infallible>(())
                    })
                    .unwrap();
                let h = ChunkHeader {
                    policy_version: 1,
                    steps: steps as u32,
                    obs_dim: l.obs_dim as u32,
                    act_dim: l.act_dim as u32,
                    episodes_finished: c.falls + c.truncations,
                    falls: c.falls,
                    truncations: c.truncations,
                    segments: c.segments,
                    diverged: c.diverged,
                    ..Default::default()
                };
                (h, body)
            })
            .collect()
    }

    /// The single-environment actor's loop as it was before `actor.envs`, for comparison.
    fn single_env_reference(cfg: &Config, shares: &[usize]) -> Vec<Vec<f64>> {
        let (p, norm) = (params(cfg), shipped(cfg));
        let policy = GaussianPolicy::from_config(cfg.obs_dim(), cfg.act_dim(), &cfg.policy);
        let mut env = Go1Env::new(cfg, 11).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(11 ^ 0x9e37_79b9_7f4a_7c15);
        let mut ws = policy.workspace();
        let mut z = vec![0.0; cfg.obs_dim()];
        let mut ep = Episode::default();
        let a = cfg.act_dim();
        shares
            .iter()
            .map(|&steps| {
                let l = layout(cfg, steps);
                let mut body = vec![0.0; l.len()];
                let mut b = l.view_mut(&mut body);
                let mut norm = norm.clone();
                for t in 0..steps {
                    let obs = env.obs();
                    norm.observe_and_normalize(cfg.obs_norm.update, obs, &mut z);
                    b.obs_row(t).copy_from_slice(obs);
                    b.logp[t] = policy.act(&p, &z, &mut ws, &mut rng, true, b.action_row(t));
                    let out = env.step(&b.actions[t * a..(t + 1) * a]);
                    b.next_obs_row(t).copy_from_slice(env.obs());
                    b.rewards[t] = out.reward;
                    b.terminated[t] = f64::from(u8::from(out.terminated));
                    b.truncated[t] = f64::from(u8::from(out.truncated));
                    ep.ret += out.reward;
                    ep.vel_sum += out.forward_velocity;
                    ep.steps += 1;
                    if out.done() {
                        b.end_episode(t, ep.ret, ep.vel_sum / ep.steps as f64, ep.steps as u64);
                        ep = Episode::default();
                        env.reset();
                    }
                }
                b.segment_end[steps - 1] = 1.0;
                body
            })
            .collect()
    }

    #[test]
    fn a_simulation_that_blows_up_counts_its_episodes_as_diverged_falls() {
        let mut c = cfg();
        c.sim.gravity = 1e9;
        let got = collect(&c, 2, &[40]);
        let h = got[0].0;
        assert!(h.falls > 0 && h.diverged == h.falls, "{h:?}");
        // a healthy one counts none
        let h = collect(&cfg(), 2, &[40])[0].0;
        assert_eq!(h.diverged, 0, "{h:?}");
    }

    #[test]
    fn one_env_writes_the_chunks_of_the_single_env_actor_bit_for_bit() {
        let c = cfg();
        let shares = [40, 25, 33];
        let got = collect(&c, 1, &shares);
        let want = single_env_reference(&c, &shares);
        for (k, ((h, body), want)) in got.iter().zip(&want).enumerate() {
            assert_eq!(h.segments, 1);
            let same = body
                .iter()
                .zip(want)
                .all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(same, "chunk {k} differs");
        }
        // episodes of 30 steps ended in them
        assert!(got.iter().map(|(h, _)| h.truncations).sum::<u32>() >= 2);
    }

    #[test]
    fn three_envs_write_valid_segments_whose_log_probs_the_learner_recomputes() {
        let c = cfg();
        // 100 = 34 + 33 + 33, then 50 = 17 + 17 + 16 with the extra steps moving on, and a
        // share smaller than E: 2 = two segments of one step
        let shares = [100, 50, 2];
        let chunks = collect(&c, 3, &shares);
        let expect = ChunkExpect {
            policy_version: 1,
            obs_dim: c.obs_dim(),
            act_dim: c.act_dim(),
            max_steps: 800,
            config_digest: [0; 20],
        };
        let seg_lens = |v: &common::msg::ChunkView<'_>| -> Vec<usize> {
            v.segments().map(|r| r.len()).collect()
        };
        let views: Vec<_> = chunks
            .iter()
            .map(|(h, b)| validate_chunk(h, b, &expect).unwrap())
            .collect();
        assert_eq!(seg_lens(&views[0]), [34, 33, 33]);
        assert_eq!(seg_lens(&views[1]), [16, 17, 17]);
        assert_eq!(seg_lens(&views[2]), [1, 1]);
        // the behaviour log-probability is that of the stored action under the policy's
        // mean of the normalized observation, each segment replayed from the shipped
        // statistics (what the learner recomputes)
        let policy = GaussianPolicy::from_config(c.obs_dim(), c.act_dim(), &c.policy);
        let p = params(&c);
        let (_, log_std) = policy.split(&p);
        let mut ws = policy.workspace();
        let (mut z, mut mean) = (vec![0.0; c.obs_dim()], vec![0.0; c.act_dim()]);
        let mut gap: f64 = 0.0;
        for v in &views {
            for seg in v.segments() {
                let mut norm = shipped(&c);
                for t in seg {
                    norm.observe_and_normalize(c.obs_norm.update, v.obs_row(t), &mut z);
                    policy.mean_into(&p, &z, &mut ws, &mut mean);
                    gap = gap.max((log_prob(v.action_row(t), &mean, log_std) - v.logp[t]).abs());
                }
            }
        }
        assert!(gap < 1e-12, "log-prob gap {gap}");
        // each environment's episode continues across chunks: the first observation of its
        // segment is the state its previous segment ended in (no episode ended there)
        let segs: Vec<Vec<_>> = views.iter().map(|v| v.segments().collect()).collect();
        for (k, (a, b)) in segs[0].iter().zip(&segs[1]).enumerate() {
            let last = a.end - 1;
            if views[0].terminated[last] == 0.0 && views[0].truncated[last] == 0.0 {
                assert_eq!(
                    views[0].next_obs_row(last),
                    views[1].obs_row(b.start),
                    "env {k}"
                );
            }
        }
        // the three environments differ (their own seeds and noise)
        assert_ne!(views[0].obs_row(0), views[0].obs_row(34));
        assert_ne!(views[0].action_row(0), views[0].action_row(34));
        // environment 0 is the single-environment actor of the same seed given the same
        // steps, bit for bit (same seed, noise and arithmetic)
        let single = single_env_reference(&c, &[34]);
        let s = layout(&c, 34).view(&single[0]);
        let w = &views[0];
        let (d, a) = (c.obs_dim(), c.act_dim());
        assert_eq!(s.obs, &w.obs[..34 * d]);
        assert_eq!(s.next_obs, &w.next_obs[..34 * d]);
        assert_eq!(s.actions, &w.actions[..34 * a]);
        assert_eq!(s.logp, &w.logp[..34]);
        assert_eq!(s.rewards, &w.rewards[..34]);
        assert_eq!(s.episode_length, &w.episode_length[..34]);
    }

    #[test]
    fn env_seeds_are_the_actor_seed_then_distinct_hashes() {
        assert_eq!(env_seed(5, 0), 5);
        let s: Vec<u64> = (0..8).map(|k| env_seed(5, k)).collect();
        for i in 0..8 {
            for j in 0..i {
                assert_ne!(s[i], s[j]);
            }
        }
        assert!((1..8).all(|k| env_seed(5, k) > 1_000_000));
        assert_ne!(env_seed(5, 1), env_seed(6, 1));
    }
}
