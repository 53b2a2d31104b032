//! The actor's per-step calls (`normalize`, `GaussianPolicy::act`, `mean_into`) do not
//! allocate: counted with a global allocator wrapper on the paper network.

use common::gaussian::GaussianPolicy;
use common::normalizer::{RunningNorm, normalize};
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
fn control_step_allocates_nothing() {
    let policy = GaussianPolicy::new(34, &[128, 128], 12);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let params = policy.init(&mut rng, 0.2f64.ln());
    let mut norm = RunningNorm::new(34, 5.0);
    norm.update(&(0..34 * 10).map(|i| i as f64 * 0.01).collect::<Vec<_>>());
    let (settings, mean, std) = (norm.settings(), norm.shipped_mean(), norm.shipped_std());
    let mut ws = policy.workspace();
    let raw = [0.3; 34];
    let mut obs = [0.0; 34];
    let mut action = [0.0; 12];
    let before = ALLOCS.with(|c| c.get());
    let mut lp_sum = 0.0;
    for step in 0..1000 {
        normalize(&settings, &raw, &mean, &std, &mut obs);
        lp_sum += policy.act(&params, &obs, &mut ws, &mut rng, step % 2 == 0, &mut action);
        policy.mean_into(&params, &obs, &mut ws, &mut action);
    }
    let after = ALLOCS.with(|c| c.get());
    assert!(lp_sum.is_finite());
    assert_eq!(
        after - before,
        0,
        "{} allocations in 1000 control steps",
        after - before
    );
    // the counter works
    let v: Vec<u8> = std::hint::black_box(Vec::with_capacity(10));
    assert!(ALLOCS.with(|c| c.get()) > after && v.capacity() >= 10);
}
