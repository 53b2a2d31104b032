//! Storage of one iteration's on-policy batch: chunks of the current version are copied
//! out of shared memory as they arrive (so their samples go back to the actors at once),
//! put in a fixed order once the batch is complete ([`RolloutBuffer::arrange`]: by actor
//! id, each actor's chunks in the order it sent them), whatever order they arrived in, and
//! turned into a normalized [`Batch`] for the update.

use crate::algo::batch::Batch;
use common::config::NormUpdate;
use common::msg::{ChunkView, EpisodeRecord};
use common::normalizer::RunningNorm;
use faer::Mat;

#[derive(Debug)]
pub(crate) struct RolloutBuffer {
    obs_dim: usize,
    act_dim: usize,
    obs: Vec<f64>,
    next_obs: Vec<f64>,
    actions: Vec<f64>,
    logp: Vec<f64>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    chunk_end: Vec<bool>,
    pub chunks: usize,
    /// The episodes that finished in the stored chunks, in the order of the chunks.
    pub episodes: Vec<EpisodeRecord>,
    /// Each stored chunk, in the order it was pushed: its actor and where its steps and
    /// episodes are.
    spans: Vec<Span>,
}

/// Where one chunk's rows are in a [`RolloutBuffer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Span {
    actor: u32,
    first_step: usize,
    steps: usize,
    first_episode: usize,
    episodes: usize,
}

/// `v` (rows of `width` values) with its rows in the order of `spans`, given as
/// `(first row, rows)`.
fn reordered<T: Copy>(v: &[T], width: usize, spans: &[(usize, usize)]) -> Vec<T> {
    let mut out = Vec::with_capacity(v.len());
    for &(first, n) in spans {
        out.extend_from_slice(&v[first * width..(first + n) * width]);
    }
    out
}

impl RolloutBuffer {
    pub(crate) fn new(obs_dim: usize, act_dim: usize) -> Self {
        Self {
            obs_dim,
            act_dim,
            obs: Vec::new(),
            next_obs: Vec::new(),
            actions: Vec::new(),
            logp: Vec::new(),
            rewards: Vec::new(),
            terminated: Vec::new(),
            truncated: Vec::new(),
            chunk_end: Vec::new(),
            chunks: 0,
            episodes: Vec::new(),
            spans: Vec::new(),
        }
    }

    /// Steps stored.
    pub(crate) fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Forget everything (keeps the allocations).
    pub(crate) fn clear(&mut self) {
        self.obs.clear();
        self.next_obs.clear();
        self.actions.clear();
        self.logp.clear();
        self.rewards.clear();
        self.terminated.clear();
        self.truncated.clear();
        self.chunk_end.clear();
        self.chunks = 0;
        self.episodes.clear();
        self.spans.clear();
    }

    /// Append a validated chunk (of actor 0: see [`RolloutBuffer::push_from`]).
    pub(crate) fn push(&mut self, c: &ChunkView<'_>) {
        self.push_from(0, c);
    }

    /// Append a validated chunk of actor `actor`. The last step of each of its segments
    /// (one environment's steps; the chunk's last step among them) is a chunk end: GAE
    /// bootstraps there and the per-step normalizer replay restarts, as for separate chunks.
    pub(crate) fn push_from(&mut self, actor: u32, c: &ChunkView<'_>) {
        self.spans.push(Span {
            actor,
            first_step: self.len(),
            steps: c.rewards.len(),
            first_episode: self.episodes.len(),
            episodes: 0,
        });
        self.obs.extend_from_slice(c.obs);
        self.next_obs.extend_from_slice(c.next_obs);
        self.actions.extend_from_slice(c.actions);
        self.logp.extend_from_slice(c.logp);
        self.rewards.extend_from_slice(c.rewards);
        self.terminated
            .extend(c.terminated.iter().map(|&x| x == 1.0));
        self.truncated.extend(c.truncated.iter().map(|&x| x == 1.0));
        self.chunk_end
            .extend(c.segment_end.iter().map(|&x| x == 1.0));
        self.chunks += 1;
        self.episodes.extend(c.episodes());
        let last = self.spans.last_mut().expect("just pushed");
        last.episodes = self.episodes.len() - last.first_episode;
    }

    /// Puts the chunks in a fixed order, whatever order they arrived in: by actor id, each
    /// actor's chunks in the order they were pushed (the order it sent them in), each
    /// chunk's segments as they are. The batch, the normalizer statistics taken from it
    /// and the episodes of the training curve then depend on what the actors sent, not on
    /// when it arrived. Chunks already in that order (one actor) are left as they are.
    pub(crate) fn arrange(&mut self) {
        if self.spans.is_sorted_by_key(|s| s.actor) {
            return;
        }
        // a stable sort: each actor's chunks keep their order
        self.spans.sort_by_key(|s| s.actor);
        let steps: Vec<(usize, usize)> =
            self.spans.iter().map(|s| (s.first_step, s.steps)).collect();
        let eps: Vec<(usize, usize)> = self
            .spans
            .iter()
            .map(|s| (s.first_episode, s.episodes))
            .collect();
        let (d, a) = (self.obs_dim, self.act_dim);
        self.obs = reordered(&self.obs, d, &steps);
        self.next_obs = reordered(&self.next_obs, d, &steps);
        self.actions = reordered(&self.actions, a, &steps);
        self.logp = reordered(&self.logp, 1, &steps);
        self.rewards = reordered(&self.rewards, 1, &steps);
        self.terminated = reordered(&self.terminated, 1, &steps);
        self.truncated = reordered(&self.truncated, 1, &steps);
        self.chunk_end = reordered(&self.chunk_end, 1, &steps);
        self.episodes = reordered(&self.episodes, 1, &eps);
        let (mut step, mut ep) = (0, 0);
        for s in &mut self.spans {
            (s.first_step, s.first_episode) = (step, ep);
            step += s.steps;
            ep += s.episodes;
        }
    }

    /// Raw observations, row-major (for the normalizer update).
    pub(crate) fn raw_obs(&self) -> &[f64] {
        &self.obs
    }

    /// The update's batch, observations normalized as the actors normalized them: with
    /// `norm` (the statistics shipped with the weights that collected it), and with
    /// [`NormUpdate::PerStep`] each chunk replayed from those statistics, taking in every
    /// observation before normalizing it (as the actor did). s'_t is normalized with the
    /// statistics that have taken it in as well (those s_{t+1} gets when no reset follows).
    pub(crate) fn to_batch(&self, norm: &RunningNorm, update: NormUpdate) -> Batch {
        let (n, d, a) = (self.len(), self.obs_dim, self.act_dim);
        let mut obs = Mat::<f64>::zeros(n, d);
        let mut next_obs = Mat::<f64>::zeros(n, d);
        let mut row = vec![0.0; d];
        let mut local = norm.clone();
        let mut ahead = norm.clone();
        for i in 0..n {
            if i == 0 || self.chunk_end[i - 1] {
                local.clone_from(norm);
            }
            local.observe_and_normalize(update, &self.obs[i * d..(i + 1) * d], &mut row);
            for j in 0..d {
                obs[(i, j)] = row[j];
            }
            ahead.clone_from(&local);
            ahead.observe_and_normalize(update, &self.next_obs[i * d..(i + 1) * d], &mut row);
            for j in 0..d {
                next_obs[(i, j)] = row[j];
            }
        }
        Batch {
            obs,
            next_obs,
            actions: Mat::from_fn(n, a, |i, j| self.actions[i * a + j]),
            behaviour_logp: self.logp.clone(),
            rewards: self.rewards.clone(),
            terminated: self.terminated.clone(),
            truncated: self.truncated.clone(),
            chunk_end: self.chunk_end.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::msg::ChunkLayout;

    /// A chunk of `t` steps whose observations are `base + step` in every feature.
    fn chunk_body(layout: &ChunkLayout, base: f64) -> Vec<f64> {
        let mut body = vec![0.0; layout.len()];
        let mut v = layout.view_mut(&mut body);
        for s in 0..layout.steps {
            v.obs_row(s).fill(base + s as f64);
            v.next_obs_row(s).fill(base + s as f64 + 1.0);
        }
        common::msg::mark_segments(v.segment_end, &[layout.steps]);
        body
    }

    /// A chunk of one environment's `steps` steps, made up from `seed`: episodes end by a
    /// fall or the time limit at some steps, and their statistics sit there.
    fn env_chunk(layout: &ChunkLayout, seed: u64) -> Vec<f64> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut body = vec![0.0; layout.len()];
        for x in body.iter_mut() {
            *x = rng.random_range(-1.0..1.0);
        }
        let mut v = layout.view_mut(&mut body);
        for t in 0..layout.steps {
            let (fall, limit) = (t % 7 == 3, t % 11 == 8);
            v.terminated[t] = f64::from(u8::from(fall));
            v.truncated[t] = f64::from(u8::from(limit && !fall));
            if fall || limit {
                v.end_episode(t, 1.5 * t as f64, 0.5, t as u64 + 1);
            } else {
                v.end_episode(t, 0.0, 0.0, 0);
            }
        }
        common::msg::mark_segments(v.segment_end, &[layout.steps]);
        body
    }

    /// The GAE and normalized observations of `buf`'s batch, with a made-up value function.
    fn gae_of(buf: &RolloutBuffer, norm: &RunningNorm) -> (Vec<f64>, Mat<f64>) {
        let batch = buf.to_batch(norm, NormUpdate::PerStep);
        let n = batch.rewards.len();
        let value = |m: &Mat<f64>, i: usize| (0..m.ncols()).map(|j| m[(i, j)]).sum::<f64>() * 0.1;
        let values: Vec<f64> = (0..n).map(|i| value(&batch.obs, i)).collect();
        let next_values: Vec<f64> = (0..n).map(|i| value(&batch.next_obs, i)).collect();
        let g = crate::algo::gae::gae(&batch.transitions(&values, &next_values), 0.99, 0.95);
        (g.advantages, batch.obs)
    }

    #[test]
    fn segments_of_one_chunk_give_the_gae_of_separate_chunks() {
        // three environments of one actor (5, 4 and 4 steps: a share of 13 split over 3)
        // in one chunk of three segments, against the same steps as three chunks
        let (d, a) = (3, 2);
        let lens = [5, 4, 4];
        let parts: Vec<(ChunkLayout, Vec<f64>)> = lens
            .iter()
            .enumerate()
            .map(|(k, &steps)| {
                let l = ChunkLayout {
                    steps,
                    obs_dim: d,
                    act_dim: a,
                };
                (l, env_chunk(&l, 40 + k as u64))
            })
            .collect();
        let whole = ChunkLayout {
            steps: lens.iter().sum(),
            obs_dim: d,
            act_dim: a,
        };
        let mut body = vec![0.0; whole.len()];
        {
            let w = whole.view_mut(&mut body);
            let mut at = 0;
            for (l, b) in &parts {
                let p = l.view(b);
                let rows = at..at + l.steps;
                w.obs[rows.start * d..rows.end * d].copy_from_slice(p.obs);
                w.next_obs[rows.start * d..rows.end * d].copy_from_slice(p.next_obs);
                w.actions[rows.start * a..rows.end * a].copy_from_slice(p.actions);
                for (dst, src) in [
                    (&mut *w.logp, p.logp),
                    (&mut *w.rewards, p.rewards),
                    (&mut *w.terminated, p.terminated),
                    (&mut *w.truncated, p.truncated),
                    (&mut *w.episode_return, p.episode_return),
                    (&mut *w.episode_velocity, p.episode_velocity),
                    (&mut *w.episode_length, p.episode_length),
                ] {
                    dst[rows.clone()].copy_from_slice(src);
                }
                at = rows.end;
            }
            common::msg::mark_segments(w.segment_end, &lens);
        }
        let header = common::msg::ChunkHeader {
            policy_version: 1,
            steps: whole.steps as u32,
            obs_dim: d as u32,
            act_dim: a as u32,
            segments: 3,
            episodes_finished: (0..whole.steps)
                .filter(|&t| whole.view(&body).episode_length[t] > 0.0)
                .count() as u32,
            falls: (0..whole.steps)
                .filter(|&t| whole.view(&body).terminated[t] == 1.0)
                .count() as u32,
            truncations: (0..whole.steps)
                .filter(|&t| whole.view(&body).truncated[t] == 1.0)
                .count() as u32,
            ..Default::default()
        };
        let expect = common::msg::ChunkExpect {
            policy_version: 1,
            obs_dim: d,
            act_dim: a,
            max_steps: 100,
            config_digest: [0; 20],
        };
        let view = common::msg::validate_chunk(&header, &body, &expect).unwrap();
        assert_eq!(view.segments().collect::<Vec<_>>(), [0..5, 5..9, 9..13]);
        let mut one = RolloutBuffer::new(d, a);
        one.push(&view);
        let mut three = RolloutBuffer::new(d, a);
        for (l, b) in &parts {
            three.push(&l.view(b));
        }
        assert_eq!(one.chunk_end, three.chunk_end);
        assert_eq!(one.episodes, three.episodes);
        let mut shipped = RunningNorm::new(d, 5.0);
        shipped.update(&[0.5, -0.2, 0.1, -0.5, 0.4, 0.3]);
        let (adv1, obs1) = gae_of(&one, &shipped);
        let (adv3, obs3) = gae_of(&three, &shipped);
        assert_eq!(adv1, adv3);
        assert_eq!(obs1, obs3);
        // and not what one unsegmented run of 13 steps would give
        let mut joined = RolloutBuffer::new(d, a);
        joined.push(&view);
        joined.chunk_end = (0..13).map(|t| t == 12).collect();
        assert_ne!(gae_of(&joined, &shipped).0, adv1);
    }

    #[test]
    fn the_batch_is_in_actor_order_whatever_the_arrival_order() {
        let (d, a) = (3, 2);
        let layout = |steps| ChunkLayout {
            steps,
            obs_dim: d,
            act_dim: a,
        };
        // actor 0 sent two chunks (a top-up), actor 1 and actor 2 one each
        let chunks = [
            (0u32, layout(9), env_chunk(&layout(9), 1)),
            (1, layout(12), env_chunk(&layout(12), 2)),
            (0, layout(5), env_chunk(&layout(5), 3)),
            (2, layout(8), env_chunk(&layout(8), 4)),
        ];
        let fill = |order: &[usize]| {
            let mut b = RolloutBuffer::new(d, a);
            for &k in order {
                let (actor, l, body) = &chunks[k];
                b.push_from(*actor, &l.view(body));
            }
            b.arrange();
            b
        };
        let want = fill(&[0, 2, 1, 3]);
        let mut shipped = RunningNorm::new(d, 5.0);
        shipped.update(&[0.5, -0.2, 0.1, -0.5, 0.4, 0.3]);
        // every arrival order that keeps each actor's own order gives the same batch
        for order in [[1, 0, 3, 2], [3, 1, 0, 2], [0, 1, 2, 3], [3, 0, 2, 1]] {
            let got = fill(&order);
            assert_eq!(got.raw_obs(), want.raw_obs(), "{order:?}");
            assert_eq!(got.episodes, want.episodes, "{order:?}");
            assert_eq!(got.chunk_end, want.chunk_end, "{order:?}");
            assert_eq!(got.spans, want.spans, "{order:?}");
            let (ga, go) = gae_of(&got, &shipped);
            let (wa, wo) = gae_of(&want, &shipped);
            assert_eq!((ga, go), (wa, wo), "{order:?}");
        }
        // the fixed order is actor 0's chunks as it sent them, then actor 1's, then 2's
        let obs_of = |k: usize| chunks[k].1.view(&chunks[k].2).obs.to_vec();
        let expect: Vec<f64> = [0, 2, 1, 3].iter().flat_map(|&k| obs_of(k)).collect();
        assert_eq!(want.raw_obs(), expect.as_slice());
        // one actor's chunks are already in order: arranged, nothing moves
        let mut one = RolloutBuffer::new(d, a);
        for (_, l, body) in &chunks {
            one.push(&l.view(body));
        }
        let before = one.raw_obs().to_vec();
        one.arrange();
        assert_eq!(one.raw_obs(), before.as_slice());
    }

    #[test]
    fn per_step_replay_restarts_each_chunk_from_the_shipped_statistics() {
        let layout = ChunkLayout {
            steps: 3,
            obs_dim: 2,
            act_dim: 1,
        };
        let (a, b) = (chunk_body(&layout, 0.0), chunk_body(&layout, 10.0));
        let mut buf = RolloutBuffer::new(2, 1);
        buf.push(&layout.view(&a));
        buf.push(&layout.view(&b));
        let mut shipped = RunningNorm::new(2, 5.0);
        shipped.update(&[1.0, 1.0, 3.0, 3.0]); // mean 2, var 1
        // what an actor computes, chunk by chunk, from the shipped statistics
        let mut expect = Vec::new();
        for body in [&a, &b] {
            let view = layout.view(body);
            let mut local = shipped.clone();
            for s in 0..3 {
                let mut z = [0.0; 2];
                local.observe_and_normalize(NormUpdate::PerStep, view.obs_row(s), &mut z);
                expect.push(z[0]);
            }
        }
        let batch = buf.to_batch(&shipped, NormUpdate::PerStep);
        let got: Vec<f64> = (0..6).map(|i| batch.obs[(i, 0)]).collect();
        assert_eq!(got, expect);
        // step 0 of chunk b: mean (2·2 + 10)/3, M2 2 + (8² · 2/3) → z = (10 − μ)/σ
        let (m, var) = (14.0 / 3.0, (2.0 + 64.0 * 2.0 / 3.0) / 3.0);
        assert!((got[3] - ((10.0 - m) / (var + 1e-8f64).sqrt()).min(5.0)).abs() < 1e-12);
        // s'_t is normalized with the statistics s_{t+1} gets: equal rows when no reset
        for i in [0, 1, 3, 4] {
            assert_eq!(batch.next_obs[(i, 1)], batch.obs[(i + 1, 1)], "row {i}");
        }
        // per batch: every row with the shipped statistics
        let frozen = buf.to_batch(&shipped, NormUpdate::PerBatch);
        let mut z = [0.0; 2];
        shipped.normalize_into(&[11.0, 11.0], &mut z);
        assert_eq!(frozen.obs[(4, 0)], z[0]);
        assert_eq!(frozen.next_obs[(3, 0)], z[0]);
    }
}
