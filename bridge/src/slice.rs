//! A short scheduler slice for the bridge's own threads. The bridge does little work, but
//! every weights message waits on it: the learner's publication wakes its weights thread,
//! and on the actor host Zenoh's receiving task. On a machine whose cores are busy with
//! actors and the learner's value fit, a woken thread with the default slice waits a few
//! milliseconds for a core. Linux's EEVDF scheduler (6.12 and later) lets any process ask
//! for a shorter slice (`sched_setattr`, `sched_runtime`, no privilege needed): a waking
//! thread with a shorter slice has an earlier deadline and preempts the running batch work
//! at once. Threads inherit the request, so it is made before Zenoh starts its runtime; the
//! host's actor processes are started with the default slice again ([`reset_in_child`]).
//! On older kernels the request is refused or ignored, and nothing else changes.

use std::io;

/// `struct sched_attr` of sched_setattr(2), first version (48 bytes).
#[repr(C)]
struct SchedAttr {
    size: u32,
    sched_policy: u32,
    sched_flags: u64,
    sched_nice: i32,
    sched_priority: u32,
    sched_runtime: u64,
    sched_deadline: u64,
    sched_period: u64,
}

/// The slice the bridge asks for.
pub const BRIDGE_SLICE_NS: u64 = 100_000;

/// Sets this thread's policy to SCHED_OTHER at nice `nice` with a slice of `runtime_ns`
/// (0: the default slice). Async-signal-safe (one system call).
fn set_slice(nice: i32, runtime_ns: u64) -> io::Result<()> {
    let attr = SchedAttr {
        size: std::mem::size_of::<SchedAttr>() as u32,
        sched_policy: libc::SCHED_OTHER as u32,
        sched_flags: 0,
        sched_nice: nice,
        sched_priority: 0,
        sched_runtime: runtime_ns,
        sched_deadline: 0,
        sched_period: 0,
    };
    // SAFETY: `attr` is a valid, initialized sched_attr of the size it names, and lives
    // for the call; pid 0 is the calling thread.
    let r = unsafe { libc::syscall(libc::SYS_sched_setattr, 0, &attr as *const SchedAttr, 0u32) };
    if r == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// This thread's nice value (SCHED_OTHER keeps it).
fn current_nice() -> i32 {
    // SAFETY: getpriority has no memory arguments.
    unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) }
}

/// Asks for [`BRIDGE_SLICE_NS`] for this thread and every thread it starts later.
pub fn request_short() {
    match set_slice(current_nice(), BRIDGE_SLICE_NS) {
        Ok(()) => tracing::debug!("scheduler slice {} µs", BRIDGE_SLICE_NS / 1000),
        Err(e) => tracing::debug!("no shorter scheduler slice ({e}); the default is kept"),
    }
}

/// For `Command::pre_exec`: the child (an actor) gets the default slice back.
pub fn reset_in_child() -> io::Result<()> {
    // errors are ignored: a kernel without custom slices never gave the short one
    let _ = set_slice(current_nice(), 0);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_request_is_taken_or_refused_cleanly_and_the_default_comes_back() {
        std::thread::spawn(|| {
            let nice = current_nice();
            // a kernel without custom slices may refuse; either way nothing else changes
            let _ = set_slice(nice, BRIDGE_SLICE_NS);
            assert_eq!(current_nice(), nice);
            set_slice(nice, 0).expect("the default slice is always accepted");
            assert_eq!(current_nice(), nice);
        })
        .join()
        .unwrap();
    }
}
