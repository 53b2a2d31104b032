//! Helpers of the tests (compiled only for them): a rollout buffer of made-up steps for the
//! tests of what consumes a batch.

use crate::algo::rollout_buffer::RolloutBuffer;
use common::msg::ChunkView;

/// A buffer of one chunk of `steps` made-up steps (an episode ends every 25 steps), for
/// tests of what consumes a batch.
pub(crate) fn test_buffer(
    obs_dim: usize,
    act_dim: usize,
    steps: usize,
    seed: u64,
) -> RolloutBuffer {
    use common::msg::ChunkLayout;
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut draw = |n: usize| -> Vec<f64> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let (obs, next_obs, actions) = (
        draw(steps * obs_dim),
        draw(steps * obs_dim),
        draw(steps * act_dim),
    );
    let (logp, rewards) = (
        draw(steps).iter().map(|x| x - 3.0).collect::<Vec<_>>(),
        draw(steps),
    );
    let ends: Vec<f64> = (0..steps)
        .map(|t| if t % 25 == 24 { 1.0 } else { 0.0 })
        .collect();
    let zeros = vec![0.0; steps];
    let lengths: Vec<f64> = ends.iter().map(|e| e * 25.0).collect();
    let mut segment_end = vec![0.0; steps];
    if let Some(last) = segment_end.last_mut() {
        *last = 1.0;
    }
    let view = ChunkView {
        layout: ChunkLayout {
            steps,
            obs_dim,
            act_dim,
        },
        obs: &obs,
        next_obs: &next_obs,
        actions: &actions,
        logp: &logp,
        rewards: &rewards,
        terminated: &zeros,
        truncated: &ends,
        episode_return: &ends,
        episode_velocity: &zeros,
        episode_length: &lengths,
        segment_end: &segment_end,
    };
    let mut b = RolloutBuffer::new(obs_dim, act_dim);
    b.push(&view);
    b
}

/// Counts this thread's allocations, so that a test can check that a hot loop allocates
/// nothing per step (installed as the global allocator of the crate's unit tests).
pub(crate) struct CountingAlloc;

thread_local! {
    static ALLOCATIONS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

// SAFETY: forwards every call to the system allocator, only counting.
unsafe impl std::alloc::GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: std::alloc::Layout, size: usize) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { std::alloc::System.realloc(ptr, layout, size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

/// Allocations made by this thread while `f` runs.
pub(crate) fn allocations_in<T>(f: impl FnOnce() -> T) -> (usize, T) {
    let before = ALLOCATIONS.with(|c| c.get());
    let r = f();
    (ALLOCATIONS.with(|c| c.get()) - before, r)
}
