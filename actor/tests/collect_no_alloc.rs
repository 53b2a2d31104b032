//! `Rollout::collect`, the path of every training step, allocates nothing per step: under
//! a global allocator that counts, a chunk of many steps costs exactly the allocations of
//! a chunk of few (the per-chunk copies of the shipped normalizer statistics), with one
//! environment and with three in lockstep, and with episodes ending inside the chunks.

use actor::rollout::collect::Rollout;
use common::config::{Config, workspace_root};
use common::gaussian::GaussianPolicy;
use common::msg::ChunkLayout;
use common::normalizer::RunningNorm;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn collect_allocates_nothing_per_step() {
    let mut cfg = Config::load(&workspace_root().join("configs/residual_trpo.toml")).unwrap();
    cfg.sim.episode_steps = 40; // episodes end and the environments reset inside the chunks
    let (obs_dim, act_dim) = (cfg.obs_dim(), cfg.act_dim());
    let policy = GaussianPolicy::from_config(obs_dim, act_dim, &cfg.policy);
    let params = policy.init_with(
        &mut ChaCha8Rng::seed_from_u64(3),
        cfg.policy.init_log_std,
        cfg.policy.init,
    );
    let mut norm = RunningNorm::from_config(obs_dim, &cfg.obs_norm);
    norm.update(
        &(0..3 * obs_dim)
            .map(|i| (i % 13) as f64 * 0.1)
            .collect::<Vec<_>>(),
    );
    for envs in [1, 3] {
        let mut rollout = Rollout::new(&cfg, 11, envs).unwrap();
        // the allocations of collecting one chunk of `steps` steps
        let mut collect = |steps: usize| {
            let layout = ChunkLayout {
                steps,
                obs_dim,
                act_dim,
            };
            let mut body = vec![0.0; layout.len()];
            let mut chunk = layout.view_mut(&mut body);
            let before = ALLOCS.with(|c| c.get());
            rollout
                .collect(&cfg, &params, &norm, &mut chunk, &mut |_| {
                    Ok::<_, std::convert::Infallible>(())
                })
                .unwrap();
            ALLOCS.with(|c| c.get()) - before
        };
        collect(300); // first use
        let short = collect(30);
        let long = collect(600);
        assert_eq!(
            long, short,
            "{envs} env(s): a 600-step chunk allocates {long} times, a 30-step one {short}"
        );
    }
    // the counter works
    let before = ALLOCS.with(|c| c.get());
    let v: Vec<u8> = std::hint::black_box(Vec::with_capacity(10));
    assert!(ALLOCS.with(|c| c.get()) > before && v.capacity() >= 10);
}
