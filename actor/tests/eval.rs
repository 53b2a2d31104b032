//! `actor eval` on the real MuJoCo model: determinism for a seed, the prior-only row against
//! the episode runner of `actor::eval::episodes`, the policy path, pushes and survival, the plots.

use actor::eval::episodes::{self, ZeroController};
use actor::eval::pushes::PushDirection;
use actor::eval::{EvalOptions, EvalReport, evaluate, evaluate_both, load_policy, resolve};
use common::config::{ActionMode, Config, workspace_root};
use common::gaussian::GaussianPolicy;
use common::normalizer::RunningNorm;
use common::policy_snapshot::PolicySnapshot;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

fn config_path() -> PathBuf {
    workspace_root().join("configs/residual_trpo.toml")
}

/// A short-episode config (10 s) so that the tests stay fast.
fn short_cfg() -> Config {
    let mut c = Config::load(&config_path()).unwrap();
    c.sim.episode_steps = 200;
    c
}

fn opts(episodes: usize, seed: u64, threads: usize) -> EvalOptions {
    EvalOptions {
        episodes,
        seed,
        stochastic: false,
        push_newtons: None,
        push_direction: PushDirection::Random,
        threads,
        plots: None,
    }
}

/// The report without its timing field, for comparisons.
fn json(r: &EvalReport) -> serde_json::Value {
    let mut v = serde_json::to_value(r).unwrap();
    v.as_object_mut().unwrap().remove("env_steps_per_sec");
    v
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("go1trpo-eval-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Save a policy snapshot (as a training checkpoint starts) with randomly initialised
/// weights and a normalizer fed with a few observations.
fn write_checkpoint(dir: &Path, cfg: &Config, scale: f64) -> PathBuf {
    let policy = GaussianPolicy::from_config(cfg.obs_dim(), cfg.act_dim(), &cfg.policy);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut params = policy.init(&mut rng, cfg.policy.init_log_std);
    let n_net = policy.num_params() - cfg.act_dim();
    for p in &mut params[..n_net] {
        *p *= scale;
    }
    let mut norm = RunningNorm::from_config(cfg.obs_dim(), &cfg.obs_norm);
    let mut env = actor::env::Go1Env::new(cfg, 0).unwrap();
    let mut rows = Vec::new();
    for _ in 0..20 {
        env.step(&[0.0; 12]);
        rows.extend_from_slice(env.obs());
    }
    norm.update(&rows);
    let snap = PolicySnapshot {
        config: cfg.clone(),
        iteration: 7,
        env_steps: 5600,
        policy_params: params,
        obs_norm: norm,
    };
    let path = dir.join("checkpoint.ckpt");
    common::checkpoint::save_atomic(&path, &snap).unwrap();
    path
}

#[test]
fn checkpoint_eval_is_deterministic_for_a_seed_and_independent_of_threads() {
    let dir = temp_dir("det");
    let ck = write_checkpoint(&dir, &short_cfg(), 1.0);
    let (cfg, policy) = resolve(Some(&ck), None, false).unwrap();
    let policy = policy.unwrap();
    assert_eq!(policy.iteration, 7);
    let a = evaluate(&cfg, Some(&policy), &opts(4, 11, 2)).unwrap();
    let b = evaluate(&cfg, Some(&policy), &opts(4, 11, 1)).unwrap();
    assert_eq!(json(&a), json(&b));
    assert_eq!(a.controller, "trained");
    assert_eq!(a.checkpoint_env_steps, Some(5600));
    // another seed gives other episodes
    let c = evaluate(&cfg, Some(&policy), &opts(4, 12, 2)).unwrap();
    assert_ne!(a.table.mean_return, c.table.mean_return);
    // sampled actions: deterministic too, and different from the mean action
    let mut o = opts(4, 11, 2);
    o.stochastic = true;
    let s1 = evaluate(&cfg, Some(&policy), &o).unwrap();
    o.threads = 1;
    let s2 = evaluate(&cfg, Some(&policy), &o).unwrap();
    assert_eq!(json(&s1), json(&s2));
    assert_ne!(s1.table.mean_return, a.table.mean_return);
    // --both: exactly the two evaluations, in their sections
    let both = evaluate_both(&cfg, &policy, &opts(4, 11, 2)).unwrap();
    assert_eq!(json(&both.mean_action), json(&a));
    assert_eq!(json(&both.stochastic), json(&s1));
    assert!(!both.mean_action.stochastic && both.stochastic.stochastic);
}

#[test]
fn policy_actions_reach_the_environment() {
    let dir = temp_dir("policy");
    let cfg = short_cfg();
    // a network whose weights are all 0 outputs Δa = 0: the prior in residual mode
    let ck = write_checkpoint(&dir, &cfg, 0.0);
    let (cfg, zero) = load_policy(&ck).unwrap();
    let r = evaluate(&cfg, Some(&zero), &opts(2, 5, 2)).unwrap();
    let zero_delta = episodes::run_episodes(&cfg, 2, 5, 2, |_| ZeroController).unwrap();
    let z: Vec<_> = zero_delta.into_iter().map(|(s, _)| s).collect();
    assert_eq!(r.table.mean_return, episodes::table_stats(&z).mean_return);
    // a random network moves the robot differently
    let ck = write_checkpoint(&dir, &cfg, 1.0);
    let (cfg, random) = load_policy(&ck).unwrap();
    let r2 = evaluate(&cfg, Some(&random), &opts(2, 5, 2)).unwrap();
    assert_ne!(r2.table.mean_return, r.table.mean_return);
}

#[test]
fn prior_only_matches_the_episode_runner_and_trots_at_the_prior_frequency() {
    let (cfg, policy) = resolve(None, Some(&config_path()), true).unwrap();
    assert!(policy.is_none());
    assert_eq!(cfg.policy.mode, ActionMode::PriorOnly);
    let mut cfg = cfg;
    cfg.sim.episode_steps = 400; // 20 s: 20 strides at 1 Hz
    let r = evaluate(&cfg, None, &opts(2, 0, 2)).unwrap();
    assert_eq!(r.controller, "prior_only");
    // the same numbers as `actor prior` (episodes::run_episodes with Δa = 0)
    let eps = episodes::run_episodes(&cfg, 2, 0, 2, |_| ZeroController).unwrap();
    let s: Vec<_> = eps.into_iter().map(|(s, _)| s).collect();
    let t = episodes::table_stats(&s);
    assert_eq!(r.table.mean_return, t.mean_return);
    assert_eq!(r.table.mean_forward_velocity, t.mean_forward_velocity);
    assert_eq!(r.table.fall_rate, t.fall_rate);
    // the prior is a 1 Hz trot (eqs. 7-13 with f = 1 Hz): its measured gait shows it
    assert!(
        (r.gait.gait_frequency_hz - cfg.prior.frequency).abs() < 0.05,
        "{}",
        r.gait.gait_frequency_hz
    );
    assert!(r.gait.diagonal_pairing > 0.8, "{}", r.gait.diagonal_pairing);
    assert!(r.gait.duty_factor > 0.0 && r.gait.duty_factor < 1.0);
    assert_eq!(r.push_survival_rate, None);
}

#[test]
fn pushes_are_applied_and_survival_is_counted() {
    let (mut cfg, _) = resolve(None, Some(&config_path()), true).unwrap();
    cfg.sim.episode_steps = 300; // 15 s: 3 to 7 pushes
    let mut o = opts(3, 0, 2);
    let calm = evaluate(&cfg, None, &o).unwrap();
    assert_eq!(calm.table.fall_rate, 0.0, "the prior stands without pushes");
    o.push_newtons = Some(0.0);
    let zero = evaluate(&cfg, None, &o).unwrap();
    assert_eq!(zero.push_survival_rate, Some(1.0));
    assert_eq!(zero.table.mean_return, calm.table.mean_return);
    o.push_newtons = Some(120.0);
    let hard = evaluate(&cfg, None, &o).unwrap();
    let survival = hard.push_survival_rate.unwrap();
    assert_eq!(survival, 1.0 - hard.table.fall_rate);
    assert!(
        survival < 1.0,
        "120 N pushes on a 12 kg trunk knock the prior over"
    );
    let pushes = hard.mean_pushes_per_episode.unwrap();
    assert!(pushes >= 1.0, "{pushes}");
    // deterministic with pushes too
    o.threads = 1;
    assert_eq!(json(&hard), json(&evaluate(&cfg, None, &o).unwrap()));
    // every fall is attributed, and the pushes spread over the four directions
    let a = hard.push_attribution.as_ref().unwrap();
    assert_eq!(a.falls, (hard.table.fall_rate * 3.0).round() as usize);
    assert_eq!(a.fall_records.len(), a.falls);
    let total: usize = a.per_direction.iter().map(|d| d.pushes).sum();
    assert_eq!(total as f64, (pushes * 3.0).round());
    assert_eq!(hard.push_direction, Some(PushDirection::Random));
    assert_eq!(calm.push_attribution, None);
    assert!(
        calm.operating_point.residual_saturation.is_none(),
        "no policy"
    );
    assert!(calm.operating_point.trunk_height_mean_m > 0.2);
}

#[test]
fn a_forced_push_direction_pushes_only_that_way() {
    let (mut cfg, _) = resolve(None, Some(&config_path()), true).unwrap();
    cfg.sim.episode_steps = 200;
    let mut o = opts(2, 0, 2);
    o.push_newtons = Some(10.0);
    let random = evaluate(&cfg, None, &o).unwrap();
    o.push_direction = PushDirection::Left;
    let left = evaluate(&cfg, None, &o).unwrap();
    assert_eq!(left.push_direction, Some(PushDirection::Left));
    assert_eq!(
        left.mean_pushes_per_episode, random.mean_pushes_per_episode,
        "the same push times"
    );
    for d in &left.push_attribution.as_ref().unwrap().per_direction {
        let expect = if d.direction == PushDirection::Left {
            (left.mean_pushes_per_episode.unwrap() * 2.0) as usize
        } else {
            0
        };
        assert_eq!(d.pushes, expect, "{:?}", d.direction);
    }
}

#[test]
fn plots_are_written() {
    let dir = temp_dir("plots");
    let (mut cfg, _) = resolve(None, Some(&config_path()), true).unwrap();
    cfg.sim.episode_steps = 120;
    let mut o = opts(1, 0, 1);
    o.plots = Some(dir.join("p"));
    evaluate(&cfg, None, &o).unwrap();
    for f in ["gait_diagram.png", "joint_trajectories.png"] {
        let bytes = std::fs::read(dir.join("p").join(f)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{f}");
    }
}

#[test]
fn refuses_ambiguous_or_missing_inputs() {
    let c = config_path();
    assert!(resolve(None, None, false).is_err());
    assert!(resolve(None, Some(&c), false).is_err());
    let e = resolve(Some(Path::new("/nonexistent/ck.ckpt")), None, false)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("/nonexistent/ck.ckpt"), "{e}");
    let cfg = short_cfg();
    assert!(evaluate(&cfg, None, &opts(0, 0, 1)).is_err());
    let mut o = opts(1, 0, 1);
    o.push_newtons = Some(f64::NAN);
    assert!(evaluate(&cfg, None, &o).is_err());
}

/// The gait classifier on the prior run open-loop in MuJoCo (Δa = 0, 20 s): the trot prior
/// classifies as a trot. (The other presets fall over within a few steps open-loop, so their
/// contacts say little; they are learned with a residual, configs/gaits/.)
#[test]
fn the_open_loop_prior_classifies_as_its_gait() {
    use common::gait::Gait;
    let (cfg, _) = resolve(None, Some(&config_path()), true).unwrap();
    for g in [Gait::Trot] {
        let mut c = cfg.clone();
        c.sim.episode_steps = 400;
        c.prior.gait = g;
        let r = evaluate(&c, None, &opts(2, 0, 2)).unwrap();
        let k = &r.gait_classification;
        assert_eq!(k.best_gait.as_deref(), Some(g.name()), "{g:?}: {k:?}");
        if g == Gait::Trot {
            // measured 0.896 (seeds 0, 1): the open-loop FL foot lands about 0.15 cycle early;
            // every other preset stays below 0.6
            assert!(k.best_agreement >= 0.85, "{k:?}");
            for (name, a) in &k.agreement {
                assert!(name == "trot" || *a < 0.7, "{name}: {a}");
            }
            assert!((k.stride_period_s - 1.0).abs() < 0.1, "{k:?}");
        }
    }
}
