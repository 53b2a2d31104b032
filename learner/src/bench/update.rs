//! `learner bench`: wall-clock cost of one full update (GAE + value fit + TRPO step) and of
//! one Fisher-vector product on a synthetic batch with the configured (paper) networks.

use crate::algo::Learner;
use crate::algo::synthetic::synthetic_batch;
use crate::algo::trpo::fvp::Fisher;
use crate::algo::trpo::step::trpo_step_in;
use crate::algo::value_fit::fit_value;
use common::config::Config;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Samples in the synthetic batch.
    #[arg(long, default_value_t = 800)]
    pub batch: usize,
    /// Timed repetitions (the median is reported).
    #[arg(long, default_value_t = 7)]
    pub repeats: usize,
    /// Config file for network sizes and hyperparameters (default: the paper's values).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Threads of the TRPO step (default: as `learner train`, the cores but one).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Float type of the value fit, f64 or f32 (default: the config's
    /// learner.value_fit_precision).
    #[arg(long, value_parser = ["f64", "f32"])]
    pub value_precision: Option<String>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

thread_local! {
    /// CPU seconds of the last [`time`] call.
    static LAST_CPU: std::cell::Cell<f64> = const { std::cell::Cell::new(f64::NAN) };
}

/// Wall seconds of `f` (its CPU seconds, all threads, in [`LAST_CPU`]).
fn time<T>(f: impl FnOnce() -> T) -> (f64, T) {
    let (t, c) = (Instant::now(), super::train::cpu_seconds());
    let r = f();
    LAST_CPU.with(|l| l.set(super::train::cpu_seconds() - c));
    (t.elapsed().as_secs_f64(), r)
}

fn last_cpu() -> f64 {
    LAST_CPU.with(|l| l.get())
}

pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    if args.batch == 0 || args.repeats == 0 {
        return Err(anyhow::anyhow!("--batch and --repeats must be at least 1"));
    }
    let threads = args
        .threads
        .unwrap_or_else(crate::algo::learner::default_trpo_threads);
    if threads == 0 {
        return Err(anyhow::anyhow!("--threads must be at least 1"));
    }
    let batch = synthetic_batch(&cfg, args.batch, 1);
    let mut fresh = Learner::new(&cfg);
    fresh.trpo_pool = crate::algo::trpo::shards::Pool::new(threads)?;
    let pool = fresh.trpo_pool.clone();
    match args.value_precision.as_deref() {
        Some("f32") => fresh.value_precision = crate::algo::value_fit::Precision::F32,
        Some(_) => fresh.value_precision = crate::algo::value_fit::Precision::F64,
        None => {}
    }
    let sched = crate::algo::value_fit::Schedule::from_config(
        &cfg.value,
        fresh.value_precision,
        pool.clone(),
    );
    let n_params = fresh.policy.num_params();

    // Full update, each repetition from the same fresh state (identical work).
    let mut t_update = Vec::new();
    let mut c_update = Vec::new();
    let mut last = None;
    for _ in 0..args.repeats {
        let mut l = fresh.clone();
        let (dt, st) = time(|| l.update(&batch));
        t_update.push(dt);
        c_update.push(last_cpu());
        last = Some(st);
    }
    let st = last.expect("repeats >= 1");

    // GAE's pieces before the fit and the TRPO step (Algorithm 1, line 5, and π_old's
    // log-probabilities), as `Learner::update` runs them: on the pool, in its precisions.
    let (mut c_values, mut c_gae, mut c_logp) = (Vec::new(), Vec::new(), Vec::new());
    {
        let mut l = fresh.clone();
        let n = batch.len();
        let (mut values, mut next_values, mut logp) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for _ in 0..args.repeats {
            time(|| {
                let (vp, prec) = (&l.state.value_params, l.gae_precision);
                l.passes
                    .values(&pool, &l.value, vp, batch.obs.as_ref(), prec, &mut values);
                let x = batch.next_obs.as_ref();
                l.passes
                    .values(&pool, &l.value, vp, x, prec, &mut next_values);
            });
            c_values.push(last_cpu());
            time(|| {
                let tr = batch.transitions(&values, &next_values);
                let mut g = crate::algo::gae::gae(&tr, cfg.trpo.gamma, cfg.trpo.lambda);
                crate::algo::gae::normalize_advantages(&mut g.advantages);
                g
            });
            c_gae.push(last_cpu());
            time(|| {
                let (o, a) = (batch.obs.as_ref(), batch.actions.as_ref());
                let p = &l.state.policy_params;
                l.passes.log_probs(&pool, &l.policy, p, o, a, &mut logp);
            });
            c_logp.push(last_cpu());
        }
    }

    // Pieces, for the breakdown.
    let mut t_value = Vec::new();
    let mut t_trpo = Vec::new();
    let (mut c_value, mut c_trpo) = (Vec::new(), Vec::new());
    let targets: Vec<f64> = batch.rewards.iter().map(|r| 50.0 * r).collect();
    let adv: Vec<f64> = batch.rewards.iter().map(|r| r - 1.5).collect();
    let mut tape = common::mlp::Tape::default();
    let (net, ls) = fresh.policy.split(&fresh.state.policy_params);
    let mean = fresh
        .policy
        .mlp()
        .forward(net, batch.obs.as_ref(), &mut tape);
    let mut old_logp = vec![0.0; batch.len()];
    crate::algo::trpo::surrogate::log_probs(mean, ls, batch.actions.as_ref(), &mut old_logp);
    for _ in 0..args.repeats {
        let mut l = fresh.clone();
        let s = &mut l.state;
        let (dt, _) = time(|| {
            fit_value(
                &l.value,
                &mut s.value_params,
                &mut s.value_adam,
                batch.obs.as_ref(),
                &targets,
                sched.clone(),
                &mut s.rng,
            )
        });
        t_value.push(dt);
        c_value.push(last_cpu());
        let pb = crate::algo::trpo::surrogate::PolicyBatch {
            obs: batch.obs.as_ref(),
            actions: batch.actions.as_ref(),
            old_logp: &old_logp,
            advantages: &adv,
        };
        let (dt, _) = time(|| trpo_step_in(&pool, &l.policy, &mut s.policy_params, &pb, &cfg.trpo));
        t_trpo.push(dt);
        c_trpo.push(last_cpu());
    }

    // The TRPO step's parts, as `trpo_step_in` runs them for the last update: the gradient
    // pass, the Fisher's set-up with CG's products (iterations + 1, in the configured
    // precision and subsample), and the line search's candidates (one forward pass each).
    let (mut c_grad, mut c_cg, mut c_search) = (Vec::new(), Vec::new(), Vec::new());
    let pb = crate::algo::trpo::surrogate::PolicyBatch {
        obs: batch.obs.as_ref(),
        actions: batch.actions.as_ref(),
        old_logp: &old_logp,
        advantages: &adv,
    };
    let old = fresh.state.policy_params.clone();
    let (_, old_ls) = fresh.policy.split(&old);
    let mut g = vec![0.0; n_params];
    let mut fx = vec![0.0; n_params];
    let cand: Vec<f64> = old.iter().map(|p| p * (1.0 + 1e-3)).collect();
    for _ in 0..args.repeats {
        let mut shards = crate::algo::trpo::shards::Shards::new(&pool, &fresh.policy, &pb);
        time(|| shards.surrogate_and_grad_in(&old, &mut g, cfg.trpo.gradient_precision));
        c_grad.push(last_cpu());
        let stride = cfg.trpo.fisher_stride(args.batch);
        time(|| {
            let mut f = shards.fisher(&old, stride, cfg.trpo.fisher_precision);
            for _ in 0..=st.trpo.cg_iterations {
                f.apply(&g, &mut fx);
            }
        });
        c_cg.push(last_cpu());
        time(|| {
            for _ in 0..st.trpo.line_search_steps {
                shards.candidate(&cand, old_ls);
            }
        });
        c_search.push(last_cpu());
    }
    // The value fit's Adam steps alone (its step count, in its precision).
    let mut c_adam = Vec::new();
    for _ in 0..args.repeats {
        let vp = &fresh.state.value_params;
        let grad = vec![1e-3; vp.len()];
        if fresh.value_precision == crate::algo::value_fit::Precision::F32 {
            let mut a = fresh.state.value_adam.to_f32();
            let mut p: Vec<f32> = vp.iter().map(|&x| x as f32).collect();
            let g32: Vec<f32> = grad.iter().map(|&x| x as f32).collect();
            time(|| (0..st.value.minibatch_steps).for_each(|_| a.step(&mut p, &g32)));
        } else {
            let mut a = fresh.state.value_adam.clone();
            let mut p = vp.clone();
            time(|| (0..st.value.minibatch_steps).for_each(|_| a.step(&mut p, &grad)));
        }
        c_adam.push(last_cpu());
    }

    // One FVP as CG runs it (on every `fisher_subsample`-th state) and on the whole batch;
    // the forward pass at θ_old is shared by all FVPs of a step, so not timed.
    let params = &fresh.state.policy_params;
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let v: Vec<f64> = (0..n_params).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut out = vec![0.0; n_params];
    let mut time_fvp = |k: usize| {
        let obs = batch.obs.as_ref();
        let mut fisher = Fisher::subsampled(&fresh.policy, params, obs, cfg.trpo.cg_damping, k);
        let mut t = Vec::new();
        for _ in 0..args.repeats.max(10) {
            let (dt, _) = time(|| fisher.apply(&v, &mut out));
            t.push(dt);
        }
        median(t)
    };
    let sf = time_fvp(cfg.trpo.fisher_stride(args.batch));
    let sf_full = time_fvp(1);

    let su = median(t_update);
    let (sv, st_trpo) = (median(t_value), median(t_trpo));
    println!(
        "policy {:?} -> {} params (+{} value params), batch {}, TRPO step on {threads} thread(s)",
        fresh.policy.mlp().sizes(),
        n_params,
        fresh.value.num_params(),
        args.batch
    );
    println!(
        "median over {}: update {:.4} s (value fit {:.4} s, TRPO step {:.4} s), \
         FVP {:.5} s (fisher_subsample {}; whole batch {:.5} s)",
        args.repeats,
        su,
        sv,
        st_trpo,
        sf,
        cfg.trpo.fisher_stride(args.batch),
        sf_full
    );
    println!(
        "last update: accepted {}, kl {:.5}, line-search steps {}, cg iterations {}",
        st.trpo.accepted, st.trpo.kl, st.trpo.line_search_steps, st.trpo.cg_iterations
    );
    println!(
        "{}",
        serde_json::json!({
            "batch": args.batch,
            "params": n_params,
            "threads": threads,
            "seconds_per_update": su,
            "seconds_per_value_fit": sv,
            "seconds_per_trpo_step": st_trpo,
            "seconds_per_fvp": sf,
            "cpu_us_per_sample_update": median(c_update) / args.batch as f64 * 1e6,
            "cpu_us_per_sample_value_fit": median(c_value) / args.batch as f64 * 1e6,
            "cpu_us_per_sample_trpo_step": median(c_trpo) / args.batch as f64 * 1e6,
            "cpu_us_per_sample_gae_values": median(c_values) / args.batch as f64 * 1e6,
            "cpu_us_per_sample_gae": median(c_gae) / args.batch as f64 * 1e6,
            "cpu_us_per_sample_old_logp": median(c_logp) / args.batch as f64 * 1e6,
            "cpu_us_per_sample_trpo_grad": median(c_grad) / args.batch as f64 * 1e6,
            "cpu_us_per_sample_trpo_cg": median(c_cg) / args.batch as f64 * 1e6,
            "cpu_us_per_sample_trpo_line_search": median(c_search) / args.batch as f64 * 1e6,
            "cpu_us_per_sample_value_adam": median(c_adam) / args.batch as f64 * 1e6,
            "value_fit_steps": st.value.minibatch_steps,
        })
    );
    Ok(())
}
