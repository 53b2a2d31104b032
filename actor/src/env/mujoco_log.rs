//! MuJoCo's warnings ("Nan, Inf or huge value in QACC…") through `tracing`, rate-limited:
//! MuJoCo prints one for every diverged step, which a simulation that blows up at every
//! step turns into an actor log growing without bound. The first three are logged, then
//! one in [`LOG_EVERY`], with the count so far; [`logged`] is the rule, also for the
//! environment's own diverged-episode message.

use std::ffi::{CStr, c_char};
use std::sync::Once;
use std::sync::atomic::{AtomicU64, Ordering};

/// After the first three, one repeated warning in this many is logged.
pub(crate) const LOG_EVERY: u64 = 1000;

static WARNINGS: AtomicU64 = AtomicU64::new(0);
static INSTALL: Once = Once::new();

/// Installs the handler (once per process; before the first model is loaded).
pub(crate) fn install() {
    INSTALL.call_once(|| {
        // SAFETY: MuJoCo reads this global pointer when it warns; it is set once, before
        // any model exists, and the handler below is a valid `extern "C"` function for the
        // life of the process.
        unsafe { mujoco_rs::mujoco_c::mju_user_warning = Some(on_warning) };
    });
}

/// Whether the `n`-th occurrence (from 1) of a repeated warning is logged.
pub(crate) fn logged(n: u64) -> bool {
    n <= 3 || n.is_multiple_of(LOG_EVERY)
}

unsafe extern "C" fn on_warning(msg: *const c_char) {
    let n = WARNINGS.fetch_add(1, Ordering::Relaxed) + 1;
    if !logged(n) || msg.is_null() {
        return;
    }
    // SAFETY: MuJoCo passes a NUL-terminated message that lives for the call.
    let text = unsafe { CStr::from_ptr(msg) }.to_string_lossy();
    tracing::warn!(
        "MuJoCo: {} ({n} MuJoCo warnings so far; said for the first 3, then every {LOG_EVERY}th)",
        text.trim()
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_three_then_one_in_a_thousand() {
        let logged: Vec<u64> = (1..=2000).filter(|&n| logged(n)).collect();
        assert_eq!(logged, vec![1, 2, 3, 1000, 2000]);
    }
}
