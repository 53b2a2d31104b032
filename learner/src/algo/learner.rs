//! The learning algorithm: the [`Learner`] (policy and value networks, hyperparameters,
//! state) and one full update from a batch (Algorithm 1, lines 5–9): values, GAE (eq. 6),
//! advantage normalization, value fit, TRPO step. All learner state is in the serializable
//! [`LearnerState`] so a checkpoint can store and restore it.
//!
//! The value fit and the TRPO step touch disjoint state, so [`Learner::update`] runs them
//! on two threads; the result is bit for bit the one of running them in sequence (tested).
//! The value function is needed again only for the next batch's GAE, so the training loop
//! lets the fit run on while the actors collect that batch: [`Learner::start_learn`]
//! returns once the TRPO step is done, with the fit still running as a [`ValueFitInFlight`],
//! and [`Learner::finish_value_fit`] installs its result (same numbers as `Learner::learn`,
//! tested).

use crate::algo::adam::Adam;
use crate::algo::batch::Batch;
use crate::algo::gae::{gae, normalize_advantages};
use crate::algo::passes::Passes;
use crate::algo::rollout_buffer::RolloutBuffer;
use crate::algo::trpo::shards::Pool;
use crate::algo::trpo::step::{TrpoStats, trpo_step_in};
use crate::algo::trpo::surrogate::PolicyBatch;
use crate::algo::value_fit::{Precision, Schedule, ValueFitStats, fit_value_from};
use common::config::{Config, NetInit, NormUpdate, TrpoConfig, ValueConfig};
use common::gaussian::GaussianPolicy;
use common::mlp::Mlp;
use common::normalizer::RunningNorm;
use common::stats::mean_var;
use faer::{Mat, MatRef};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::thread::JoinHandle;

/// Everything the learner must checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnerState {
    /// Completed updates.
    pub iteration: u64,
    /// Policy: mean-MLP parameters then log σ (see `common::gaussian`).
    pub policy_params: Vec<f64>,
    pub value_params: Vec<f64>,
    pub value_adam: Adam,
    /// Minibatch shuffles of the value fit.
    pub rng: ChaCha8Rng,
    /// Observation normalizer; updated by the training loop from raw observations, shipped
    /// to the actors with the policy parameters.
    pub obs_norm: RunningNorm,
}

/// Diagnostics of one update.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    pub iteration: u64,
    pub batch: usize,
    pub trpo: TrpoStats,
    pub value: ValueFitStats,
    /// Mean of the un-normalized advantages and of the value targets.
    pub mean_advantage: f64,
    pub mean_return: f64,
    /// 1 − Var(R − V_old)/Var(R) of the value net before the fit.
    pub explained_variance: f64,
    /// max_i |log π_learner − log π_actor|: 0 up to rounding when the actors ran the
    /// current parameters; large values reveal stale weights or a mismatched normalizer.
    pub behaviour_logp_gap: f64,
}

/// Architecture, hyperparameters and state.
#[derive(Debug, Clone)]
pub struct Learner {
    pub policy: GaussianPolicy,
    pub(crate) value: Mlp,
    pub(crate) trpo: TrpoConfig,
    pub(crate) value_cfg: ValueConfig,
    /// When the actors' normalizer statistics changed during collection (`obs_norm.update`).
    pub(crate) norm_update: NormUpdate,
    /// The TRPO step's threads (`shards`; the value fit has one more of its own). Not part
    /// of the state: a run is deterministic for a seed and this thread count.
    pub(crate) trpo_pool: Pool,
    /// The float type of the value fit's minibatch steps.
    pub(crate) value_precision: Precision,
    /// The float type of GAE's value passes.
    pub(crate) gae_precision: Precision,
    /// Scratch of the batch-wide passes before the fit and the TRPO step (on `trpo_pool`).
    pub(crate) passes: Passes,
    pub state: LearnerState,
}

/// A learner state that does not fit the config's networks.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StateMismatch {
    #[error("{what} has {has} parameters, config needs {needs}")]
    Params {
        what: &'static str,
        has: usize,
        needs: usize,
    },
    #[error("normalizer has dimension {has}, config needs {needs}")]
    NormDim { has: usize, needs: usize },
}

/// Default TRPO-step pool for `learner train`: every core but the one the value fit takes
/// (on 2 cores: one thread for each, the split of earlier versions).
pub(crate) fn default_trpo_threads() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .saturating_sub(1)
        .max(1)
}

impl Learner {
    /// Fresh networks from `cfg` (sizes, init log σ, normalizer), seeded by `cfg.run.seed`.
    pub fn new(cfg: &Config) -> Self {
        Self::with_dims(cfg, cfg.obs_dim(), cfg.act_dim())
    }

    /// As [`Learner::new`] with other observation and action sizes (small test problems).
    pub fn with_dims(cfg: &Config, obs_dim: usize, act_dim: usize) -> Self {
        let policy = GaussianPolicy::from_config(obs_dim, act_dim, &cfg.policy);
        let value = Mlp::new(obs_dim, &cfg.value.hidden, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.run.seed);
        let policy_params = policy.init_with(&mut rng, cfg.policy.init_log_std, cfg.policy.init);
        let value_params = match cfg.value.init {
            NetInit::HeUniform => value.init(&mut rng, 1.0),
            NetInit::Orthogonal => value.init_orthogonal(&mut rng, 1.0),
        };
        let state = LearnerState {
            iteration: 0,
            value_adam: Adam::new(value_params.len(), cfg.value.learning_rate),
            policy_params,
            value_params,
            rng,
            obs_norm: RunningNorm::from_config(obs_dim, &cfg.obs_norm),
        };
        Self {
            policy,
            value,
            trpo: cfg.trpo.clone(),
            value_cfg: cfg.value.clone(),
            norm_update: cfg.obs_norm.update,
            trpo_pool: Pool::single(),
            value_precision: cfg.learner.value_fit_precision,
            gae_precision: cfg.learner.gae_precision,
            passes: Passes::default(),
            state,
        }
    }

    /// Resume from a checkpointed state; refuses a state that does not fit `cfg`'s networks.
    pub(crate) fn from_state(cfg: &Config, state: LearnerState) -> Result<Self, StateMismatch> {
        Self::new(cfg).with_state(cfg, state)
    }

    /// A fresh run of `cfg` that starts from another run's networks and normalizer (a warm
    /// start): policy, value net and observation statistics from `from`; the iteration
    /// count, the value fit's Adam moments and the shuffling generator fresh, as
    /// [`Learner::new`] makes them for `cfg`'s seed. Refuses networks that do not fit.
    pub(crate) fn warm_start(cfg: &Config, from: LearnerState) -> Result<Self, StateMismatch> {
        let l = Self::new(cfg);
        let state = LearnerState {
            iteration: 0,
            value_adam: l.state.value_adam.clone(),
            rng: l.state.rng.clone(),
            ..from
        };
        l.with_state(cfg, state)
    }

    /// This learner with `state` in place of its own, if `state` fits `cfg`'s networks.
    fn with_state(mut self, cfg: &Config, state: LearnerState) -> Result<Self, StateMismatch> {
        let sizes = [
            (
                "policy",
                state.policy_params.len(),
                self.policy.num_params(),
            ),
            (
                "value net",
                state.value_params.len(),
                self.value.num_params(),
            ),
        ];
        for (what, has, needs) in sizes {
            if has != needs {
                return Err(StateMismatch::Params { what, has, needs });
            }
        }
        if state.obs_norm.dim() != cfg.obs_dim() {
            return Err(StateMismatch::NormDim {
                has: state.obs_norm.dim(),
                needs: cfg.obs_dim(),
            });
        }
        self.state = state;
        Ok(self)
    }

    /// V_φ on every row of `x`, on the learner's pool in `gae_precision`.
    pub(crate) fn values(&mut self, x: MatRef<'_, f64>) -> Vec<f64> {
        let mut out = vec![0.0; x.nrows()];
        let params = &self.state.value_params;
        let (pool, precision) = (&self.trpo_pool, self.gae_precision);
        self.passes
            .values(pool, &self.value, params, x, precision, &mut out);
        out
    }

    /// The "update" step of the loop, Algorithm 1 lines 5–9 on one collected batch: its
    /// observations normalized as the actors normalized them (from the statistics shipped
    /// with the weights that collected it, per step or not: [`Learner::norm_update`]), one
    /// [`Learner::update`], then its raw observations folded into the normalizer for the
    /// next iteration.
    #[cfg(test)]
    pub(crate) fn learn(&mut self, collected: &RolloutBuffer) -> UpdateStats {
        let (mut stats, fit) = self.start_learn(collected);
        stats.value = self.finish_value_fit(fit);
        stats
    }

    /// `Learner::learn` up to the end of the TRPO step (the new policy and normalizer are
    /// ready to ship); the value fit (line 6) is still running in the returned handle and
    /// `stats.value` is [`ValueFitStats::pending`]. Until [`Learner::finish_value_fit`]
    /// installs the fit, `state.value_params` (and its Adam moments and RNG) are the ones
    /// before it: neither checkpoint nor update before then.
    pub(crate) fn start_learn(
        &mut self,
        collected: &RolloutBuffer,
    ) -> (UpdateStats, ValueFitInFlight) {
        let batch = collected.to_batch(&self.state.obs_norm, self.norm_update);
        let started = self.start_update(&batch);
        self.state.obs_norm.update(collected.raw_obs());
        started
    }

    /// One full update from `batch`. Panics on a batch that fails [`Batch::validate`].
    pub fn update(&mut self, batch: &Batch) -> UpdateStats {
        let (mut stats, fit) = self.start_update(batch);
        stats.value = self.finish_value_fit(fit);
        stats
    }

    /// Wait for a value fit started by [`Learner::start_learn`] and install its result.
    pub(crate) fn finish_value_fit(&mut self, fit: ValueFitInFlight) -> ValueFitStats {
        let done = fit
            .handle
            .join()
            .unwrap_or_else(|e| std::panic::resume_unwind(e));
        self.state.value_params = done.params;
        self.state.value_adam = done.adam;
        self.state.rng = done.rng;
        done.stats
    }

    /// Line 5, then line 6 started on its own thread, then lines 7–9 on this one.
    fn start_update(&mut self, batch: &Batch) -> (UpdateStats, ValueFitInFlight) {
        if let Err(e) = batch.validate(self.policy.obs_dim(), self.policy.act_dim()) {
            panic!("invalid batch: {e}");
        }
        let n = batch.len();
        // Line 5: GAE with the value function before this iteration's fit.
        let values = self.values(batch.obs.as_ref());
        let next_values = self.values(batch.next_obs.as_ref());
        let mut g = gae(
            &batch.transitions(&values, &next_values),
            self.trpo.gamma,
            self.trpo.lambda,
        );
        let mean_advantage = g.advantages.iter().sum::<f64>() / n as f64;
        let mean_return = g.returns.iter().sum::<f64>() / n as f64;
        let explained_variance = explained_variance(&g.returns, &values);
        if self.trpo.normalize_advantages {
            normalize_advantages(&mut g.advantages);
        }
        // Line 6 (value fit on the returns) reads only the batch's observations, the
        // returns and values above, and writes φ with its Adam moments and RNG; lines 7–9
        // (TRPO step) write only θ. So the fit runs on its own thread, on its own copy of
        // what it reads: same results bit for bit as one after the other.
        let st = &mut self.state;
        st.value_adam.lr = self.value_cfg.learning_rate;
        let job = ValueFitJob {
            value: self.value.clone(),
            params: st.value_params.clone(),
            adam: st.value_adam.clone(),
            rng: st.rng.clone(),
            obs: batch.obs.clone(),
            returns: std::mem::take(&mut g.returns),
            values,
            sched: Schedule::from_config(
                &self.value_cfg,
                self.value_precision,
                self.trpo_pool.clone(),
            ),
        };
        let fit = ValueFitInFlight {
            handle: std::thread::spawn(move || job.run()),
        };
        let (trpo, behaviour_logp_gap) = policy_step(
            &self.policy,
            &self.trpo,
            &mut st.policy_params,
            batch,
            &g.advantages,
            &mut self.passes,
            &self.trpo_pool,
        );
        st.iteration += 1;
        let stats = UpdateStats {
            iteration: st.iteration,
            batch: n,
            trpo,
            value: ValueFitStats::pending(),
            mean_advantage,
            mean_return,
            explained_variance,
            behaviour_logp_gap,
        };
        (stats, fit)
    }
}

/// A value fit (Algorithm 1, line 6) running on its own thread; see
/// [`Learner::start_learn`].
#[derive(Debug)]
pub(crate) struct ValueFitInFlight {
    handle: JoinHandle<FittedValue>,
}

/// What the value fit reads, owned by its thread.
struct ValueFitJob {
    value: Mlp,
    params: Vec<f64>,
    adam: Adam,
    rng: ChaCha8Rng,
    obs: Mat<f64>,
    returns: Vec<f64>,
    values: Vec<f64>,
    sched: Schedule,
}

/// What the value fit writes.
struct FittedValue {
    params: Vec<f64>,
    adam: Adam,
    rng: ChaCha8Rng,
    stats: ValueFitStats,
}

impl ValueFitJob {
    fn run(mut self) -> FittedValue {
        let stats = fit_value_from(
            &self.value,
            &mut self.params,
            &mut self.adam,
            self.obs.as_ref(),
            &self.returns,
            &self.values,
            self.sched,
            &mut self.rng,
        );
        FittedValue {
            params: self.params,
            adam: self.adam,
            rng: self.rng,
            stats,
        }
    }
}

/// Lines 7–9: TRPO step with π_old = the current policy `params` (its log-probabilities
/// on the pool's row blocks, in f64); also returns the largest gap between the learner's
/// and the actors' log-probabilities.
fn policy_step(
    policy: &GaussianPolicy,
    cfg: &TrpoConfig,
    params: &mut [f64],
    batch: &Batch,
    advantages: &[f64],
    passes: &mut Passes,
    pool: &Pool,
) -> (TrpoStats, f64) {
    let mut old_logp = vec![0.0; batch.len()];
    let (obs, actions) = (batch.obs.as_ref(), batch.actions.as_ref());
    passes.log_probs(pool, policy, params, obs, actions, &mut old_logp);
    let gap = old_logp
        .iter()
        .zip(&batch.behaviour_logp)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let pb = PolicyBatch {
        obs: batch.obs.as_ref(),
        actions: batch.actions.as_ref(),
        old_logp: &old_logp,
        advantages,
    };
    (trpo_step_in(pool, policy, params, &pb, cfg), gap)
}

/// 1 − Var(y − ŷ) / Var(y) (NaN when y is constant).
pub(crate) fn explained_variance(y: &[f64], pred: &[f64]) -> f64 {
    let residual: Vec<f64> = y.iter().zip(pred).map(|(a, b)| a - b).collect();
    let (_, vy) = mean_var(y);
    let (_, vr) = mean_var(&residual);
    1.0 - vr / vy
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::synthetic::synthetic_batch;
    use crate::algo::trpo::surrogate::log_probs;
    use crate::algo::value_fit::fit_value;
    use common::mlp::Tape;

    fn small_config() -> Config {
        let mut cfg = Config::default();
        cfg.policy.hidden = vec![16, 16];
        cfg.value.hidden = vec![16, 16];
        cfg
    }

    #[test]
    fn learning_normalizes_with_the_shipped_statistics_then_updates_them() {
        let cfg = small_config();
        let mut learner = Learner::with_dims(&cfg, 3, 2);
        let first = crate::algo::test_support::test_buffer(3, 2, 64, 1);
        learner.learn(&first);
        assert_eq!(learner.state.obs_norm.count(), 64);
        let second = crate::algo::test_support::test_buffer(3, 2, 64, 2);
        let mut by_hand = learner.clone();
        let stats = learner.learn(&second);
        let batch = second.to_batch(&by_hand.state.obs_norm, by_hand.norm_update);
        let expected = by_hand.update(&batch);
        by_hand.state.obs_norm.update(second.raw_obs());
        assert_eq!(stats, expected);
        assert_eq!(learner.state, by_hand.state);
        assert_eq!(learner.state.obs_norm.count(), 128);
    }

    #[test]
    fn a_value_fit_left_running_ends_where_learn_does() {
        let cfg = small_config();
        let mut learner = Learner::with_dims(&cfg, 3, 2);
        let mut reference = learner.clone();
        for seed in 1..4 {
            let buffer = crate::algo::test_support::test_buffer(3, 2, 64, seed);
            let expected = reference.learn(&buffer);
            let value_before = learner.state.value_params.clone();
            let (mut stats, fit) = learner.start_learn(&buffer);
            // the new policy and normalizer are out; φ is the old one until the fit lands
            assert_eq!(learner.state.policy_params, reference.state.policy_params);
            assert_eq!(learner.state.obs_norm, reference.state.obs_norm);
            assert_eq!(learner.state.value_params, value_before);
            assert!(stats.value.loss_after.is_nan());
            std::thread::sleep(std::time::Duration::from_millis(5 * seed));
            stats.value = learner.finish_value_fit(fit);
            assert_eq!(stats, expected);
            assert_eq!(learner.state, reference.state);
        }
    }

    #[test]
    fn update_is_deterministic_for_a_seed_and_state_round_trips() {
        let cfg = small_config();
        let batch = synthetic_batch(&cfg, 200, 1);
        let mut a = Learner::new(&cfg);
        let mut b = Learner::new(&cfg);
        let sa = a.update(&batch);
        let sb = b.update(&batch);
        assert_eq!(sa, sb);
        assert_eq!(a.state, b.state);
        assert_eq!(sa.iteration, 1);
        assert!(sa.trpo.accepted);
        assert!(sa.value.loss_after < sa.value.loss_before);
        // checkpoint round trip (bincode, as the checkpoints do) resumes identically
        let c = bincode::config::standard();
        let bytes = bincode::serde::encode_to_vec(&a.state, c).unwrap();
        let (state, _): (LearnerState, usize) =
            bincode::serde::decode_from_slice(&bytes, c).unwrap();
        let mut resumed = Learner::from_state(&cfg, state).unwrap();
        let batch2 = synthetic_batch(&cfg, 200, 2);
        assert_eq!(resumed.update(&batch2), a.update(&batch2));
        assert_eq!(resumed.state, a.state);
        // a different seed gives different networks
        let mut other = cfg.clone();
        other.run.seed = 1;
        assert_ne!(
            Learner::new(&other).state.policy_params,
            b.state.policy_params
        );
    }

    #[test]
    fn threaded_update_equals_value_fit_then_trpo_step_in_sequence() {
        let cfg = small_config();
        let batch = synthetic_batch(&cfg, 150, 4);
        let mut l = Learner::new(&cfg);
        let mut seq = l.clone();
        let stats = l.update(&batch);
        // the same update by hand, one piece after the other on one thread
        let mut tape = Tape::default();
        let serial = |x: MatRef<'_, f64>, tape: &mut Tape| -> Vec<f64> {
            let v = seq.value.forward(&seq.state.value_params, x, tape);
            v.col(0).iter().copied().collect()
        };
        let values = serial(batch.obs.as_ref(), &mut tape);
        let next_values = serial(batch.next_obs.as_ref(), &mut tape);
        let mut g = gae(
            &batch.transitions(&values, &next_values),
            cfg.trpo.gamma,
            cfg.trpo.lambda,
        );
        normalize_advantages(&mut g.advantages);
        let st = &mut seq.state;
        let value = fit_value(
            &seq.value,
            &mut st.value_params,
            &mut st.value_adam,
            batch.obs.as_ref(),
            &g.returns,
            crate::algo::value_fit::Schedule::from_config(
                &cfg.value,
                Precision::F64,
                Pool::single(),
            ),
            &mut st.rng,
        );
        let (trpo, _) = policy_step(
            &seq.policy,
            &cfg.trpo,
            &mut st.policy_params,
            &batch,
            &g.advantages,
            &mut Passes::default(),
            &Pool::single(),
        );
        st.iteration += 1;
        assert_eq!(stats.value, value);
        assert_eq!(stats.trpo, trpo);
        assert_eq!(l.state, seq.state);
    }

    /// GAE's value passes in f32 give the returns and advantages of the f64 ones to f32
    /// rounding (on 1 and 3 threads); the default stays f64.
    #[test]
    fn f32_gae_passes_follow_the_f64_ones() {
        let cfg = small_config();
        assert_eq!(cfg.learner.gae_precision, Precision::F64);
        let batch = synthetic_batch(&cfg, 300, 5);
        let mut exact = Learner::new(&cfg);
        let s64 = exact.update(&batch);
        for threads in [1, 3] {
            let mut l = Learner::new(&cfg);
            l.gae_precision = Precision::F32;
            l.trpo_pool = Pool::new(threads).unwrap();
            let s32 = l.update(&batch);
            let close = |a: f64, b: f64| (a - b).abs() < 1e-5 * (1.0 + b.abs());
            assert!(
                close(s32.mean_return, s64.mean_return),
                "{s32:?} vs {s64:?}"
            );
            assert!(close(s32.mean_advantage, s64.mean_advantage));
            assert!(close(s32.explained_variance, s64.explained_variance));
            assert!(close(s32.trpo.surrogate_before, s64.trpo.surrogate_before));
            assert_ne!(s32.mean_return, s64.mean_return, "f32 changed nothing");
        }
    }

    #[test]
    fn behaviour_logp_gap_and_validation() {
        let cfg = small_config();
        let mut l = Learner::new(&cfg);
        let mut batch = synthetic_batch(&cfg, 64, 3);
        // fill in the log-probs an actor with these parameters would have reported
        let mut tape = Tape::default();
        let (net, ls) = l.policy.split(&l.state.policy_params);
        let mean = l.policy.mlp().forward(net, batch.obs.as_ref(), &mut tape);
        log_probs(mean, ls, batch.actions.as_ref(), &mut batch.behaviour_logp);
        assert!(l.update(&batch).behaviour_logp_gap < 1e-12);
        assert!(
            l.update(&batch).behaviour_logp_gap > 1e-6,
            "stale log-probs go unnoticed"
        );
        batch.rewards.pop();
        assert!(
            batch
                .validate(cfg.obs_dim(), cfg.act_dim())
                .unwrap_err()
                .to_string()
                .contains("rewards")
        );
        let small = Config::default();
        assert!(Learner::from_state(&small, l.state.clone()).is_err());
    }

    #[test]
    fn explained_variance_closed_form() {
        assert_eq!(explained_variance(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]), 1.0);
        assert!((explained_variance(&[1.0, 2.0, 3.0], &[2.0, 2.0, 2.0])).abs() < 1e-15);
    }
}
