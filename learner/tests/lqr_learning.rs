//! Learning test: TRPO with the project's GAE, value fit, FVP, CG and line search solves a
//! discounted scalar linear-quadratic regulator whose optimum is known from the Riccati
//! equation.
//!
//! x' = a x + b u, r = −(q x² + ρ u²), γ. Optimal value V*(x) = −P x² with the discounted
//! Riccati fixed point P = q + γa²P − (γabP)² / (ρ + γb²P), gain K = γabP / (ρ + γb²P).
//! Additive Gaussian exploration noise does not change the optimal gain (certainty
//! equivalence), so the deterministic mean policy should approach u = −K x.

use common::config::Config;
use common::gaussian::GaussianPolicy;
use faer::Mat;
use learner::algo::{Batch, Learner};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const A: f64 = 1.0;
const B: f64 = 1.0;
const Q: f64 = 1.0;
const RHO: f64 = 1.0;
const GAMMA: f64 = 0.95;
const EPISODE: usize = 60;

fn riccati() -> (f64, f64) {
    let mut p = Q;
    for _ in 0..10_000 {
        p = Q + GAMMA * A * A * p - (GAMMA * A * B * p).powi(2) / (RHO + GAMMA * B * B * p);
    }
    (p, GAMMA * A * B * p / (RHO + GAMMA * B * B * p))
}

/// Discounted return of the deterministic mean policy from x0 over a long horizon.
fn mean_policy_return(policy: &GaussianPolicy, params: &[f64], x0: f64) -> f64 {
    let mut ws = policy.workspace();
    let (mut x, mut ret, mut disc) = (x0, 0.0, 1.0);
    let mut u = [0.0];
    for _ in 0..400 {
        policy.mean_into(params, &[x], &mut ws, &mut u);
        ret += disc * -(Q * x * x + RHO * u[0] * u[0]);
        x = A * x + B * u[0];
        disc *= GAMMA;
    }
    ret
}

/// A rollout worker that keeps its episode running across batches, like the actors.
struct Env {
    x: f64,
    t: usize,
    rng: ChaCha8Rng,
}

impl Env {
    fn reset(&mut self) {
        self.x = self.rng.random_range(-1.0..1.0);
        self.t = 0;
    }

    fn collect(&mut self, learner: &Learner, n: usize) -> Batch {
        let pol = &learner.policy;
        let params = &learner.state.policy_params;
        let mut ws = pol.workspace();
        let mut b = Batch {
            obs: Mat::zeros(n, 1),
            next_obs: Mat::zeros(n, 1),
            actions: Mat::zeros(n, 1),
            behaviour_logp: vec![0.0; n],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            chunk_end: vec![false; n],
        };
        let mut u = [0.0];
        for i in 0..n {
            b.obs[(i, 0)] = self.x;
            b.behaviour_logp[i] = pol.act(params, &[self.x], &mut ws, &mut self.rng, true, &mut u);
            b.actions[(i, 0)] = u[0];
            b.rewards[i] = -(Q * self.x * self.x + RHO * u[0] * u[0]);
            self.x = A * self.x + B * u[0];
            self.t += 1;
            b.next_obs[(i, 0)] = self.x;
            if self.t == EPISODE {
                b.truncated[i] = true;
                self.reset();
            }
        }
        b.chunk_end[n - 1] = true;
        b
    }
}

#[test]
fn riccati_solution_is_the_best_linear_gain() {
    // J(k) per unit x0² for u = −k x: −(q + ρk²) / (1 − γ (a − bk)²); its maximum is −P at K.
    let (p, k_opt) = riccati();
    let j = |k: f64| -(Q + RHO * k * k) / (1.0 - GAMMA * (A - B * k).powi(2));
    assert!((j(k_opt) + p).abs() < 1e-10, "{} vs {}", j(k_opt), -p);
    for dk in [-0.1, -0.01, 0.01, 0.1] {
        assert!(j(k_opt + dk) < j(k_opt));
    }
}

#[test]
fn trpo_reaches_the_lqr_optimum() {
    for seed in 0..4 {
        learn(seed, &lqr_config(seed));
    }
}

/// The update settings of `configs/residual_trpo.toml` that are ours (Fisher subsample,
/// line-search shrink, KL averaging, the critic's epochs and minibatch, initialization) on
/// the same LQR problem: the shipped learner solves it too.
#[test]
fn trpo_with_the_shipped_update_settings_reaches_the_lqr_optimum() {
    let shipped =
        Config::load(&common::config::workspace_root().join("configs/residual_trpo.toml")).unwrap();
    for seed in 0..4 {
        let mut cfg = lqr_config(seed);
        cfg.trpo.fisher_subsample = shipped.trpo.fisher_subsample;
        cfg.trpo.line_search_shrink = shipped.trpo.line_search_shrink;
        cfg.trpo.kl_mean_over_action_dims = shipped.trpo.kl_mean_over_action_dims;
        cfg.value.epochs = shipped.value.epochs;
        cfg.value.minibatch = shipped.value.minibatch;
        cfg.policy.init = shipped.policy.init;
        cfg.value.init = shipped.value.init;
        learn(seed, &cfg);
    }
}

/// The learner settings of `configs/residual_trpo_scale.toml` (a fixed number of value-fit
/// steps on a minibatch that grows with the batch, the fit in f32, the Fisher capped and in
/// f32) on the same LQR problem: the fast learner solves it too.
#[test]
fn trpo_with_the_scale_learner_settings_reaches_the_lqr_optimum() {
    let scale =
        Config::load(&common::config::workspace_root().join("configs/residual_trpo_scale.toml"))
            .unwrap();
    assert_eq!(
        scale.learner.value_fit_precision,
        common::config::Precision::F32
    );
    for seed in 0..4 {
        let mut cfg = lqr_config(seed);
        cfg.trpo.fisher_subsample = scale.trpo.fisher_subsample;
        cfg.trpo.fisher_max_states = Some(250); // every 4th of the 1000-step batch
        cfg.trpo.fisher_precision = scale.trpo.fisher_precision;
        cfg.trpo.gradient_precision = scale.trpo.gradient_precision;
        cfg.trpo.line_search_shrink = scale.trpo.line_search_shrink;
        cfg.trpo.kl_mean_over_action_dims = scale.trpo.kl_mean_over_action_dims;
        // the scale config's passes over its paper-size batch (250 steps x 32 rows of 800:
        // 10 epochs) over this 1000-step batch
        let steps = scale
            .value
            .steps
            .expect("the scale config fixes its value steps");
        cfg.value.steps = Some(steps * 1000 / 800);
        cfg.value.minibatch = scale.value.minibatch;
        cfg.value.minibatch_fraction = scale.value.minibatch_fraction;
        cfg.learner.value_fit_precision = scale.learner.value_fit_precision;
        cfg.policy.init = scale.policy.init;
        cfg.value.init = scale.value.init;
        learn(seed, &cfg);
    }
}

/// The LQR problem's own settings on top of the code defaults.
fn lqr_config(seed: u64) -> Config {
    let mut cfg = Config::default();
    cfg.trpo.gamma = GAMMA;
    cfg.trpo.max_kl = 0.02;
    cfg.policy.hidden = vec![8];
    cfg.policy.init_log_std = 0.5f64.ln();
    cfg.value.hidden = vec![32, 32];
    cfg.value.learning_rate = 3e-3;
    cfg.value.epochs = 10;
    cfg.obs_norm.enabled = false;
    cfg.run.seed = seed;
    cfg
}

fn learn(seed: u64, cfg: &Config) {
    let (p, k_opt) = riccati();
    let mut learner = Learner::with_dims(cfg, 1, 1);
    let mut env = Env {
        x: 0.0,
        t: 0,
        rng: ChaCha8Rng::seed_from_u64(100 + seed),
    };
    env.reset();
    let starts = [-1.0, -0.5, 0.5, 1.0];
    let optimum: f64 = starts.iter().map(|x| -p * x * x).sum();
    let eval = |l: &Learner| -> f64 {
        starts
            .iter()
            .map(|&x| mean_policy_return(&l.policy, &l.state.policy_params, x))
            .sum()
    };
    let initial = eval(&learner);
    assert!(
        initial < 5.0 * optimum,
        "the initial policy is already good: {initial} vs {optimum}"
    );
    let max_iterations = 150;
    let mut reached = None;
    for it in 0..max_iterations {
        let batch = env.collect(&learner, 1000);
        let st = learner.update(&batch);
        assert!(st.behaviour_logp_gap < 1e-10);
        assert!(st.trpo.kl <= cfg.trpo.max_kl);
        let ret = eval(&learner);
        if ret >= 1.01 * optimum {
            reached = Some(it + 1);
            break;
        }
    }
    let final_ret = eval(&learner);
    let mut ws = learner.policy.workspace();
    let mut u = [0.0];
    learner
        .policy
        .mean_into(&learner.state.policy_params, &[0.5], &mut ws, &mut u);
    let gain = -u[0] / 0.5;
    println!(
        "seed {seed}: optimum {optimum:.4}, initial {initial:.4}, final {final_ret:.4}, gain {gain:.3} vs K {k_opt:.3}, \
         reached within 1% after {reached:?} iterations"
    );
    assert!(
        reached.is_some(),
        "not within 1% of the optimum after {max_iterations} iterations: {final_ret} vs {optimum}"
    );
}
