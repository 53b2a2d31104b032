//! The pids of remote actors as the learner sees them. The learner knows each actor by its
//! process id (share table, heartbeats, chunks), and pids of two hosts may be equal. The
//! learner's bridge therefore gives each remote host a range no local process can have:
//! Linux pids stay below 2^22 (`pid_max`'s limit), so host `h` (1..=511) owns
//! `2^31 + h·2^22 + pid`. The learner side maps what a host sends (a host cannot speak
//! for another host's range), the host maps its share table back.

/// Linux pids are below this (the kernel's `PID_MAX_LIMIT`).
pub const PID_LIMIT: u32 = 1 << 22;
/// The largest host id.
pub const MAX_HOST: u16 = 511;
const BASE: u32 = 1 << 31;

/// The learner-side pid of process `pid` of host `host`, or `None` when either is out of
/// range.
pub fn remote_pid(host: u16, pid: u32) -> Option<u32> {
    ((1..=MAX_HOST).contains(&host) && pid < PID_LIMIT)
        .then(|| BASE + u32::from(host) * PID_LIMIT + pid)
}

/// The local pid behind learner-side pid `pid` when it belongs to host `host`.
pub fn local_pid(host: u16, pid: u32) -> Option<u32> {
    let base = remote_pid(host, 0)?;
    (pid >= base && pid - base < PID_LIMIT).then(|| pid - base)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_never_meet_local_pids_or_each_other() {
        assert_eq!(remote_pid(0, 5), None);
        assert_eq!(remote_pid(512, 5), None);
        assert_eq!(remote_pid(1, PID_LIMIT), None);
        let a = remote_pid(1, PID_LIMIT - 1).unwrap();
        let b = remote_pid(2, 0).unwrap();
        assert!(a < b && remote_pid(1, 0).unwrap() >= 1 << 31);
        assert_eq!(remote_pid(MAX_HOST, PID_LIMIT - 1), Some(u32::MAX));
        assert_eq!(local_pid(1, a), Some(PID_LIMIT - 1));
        assert_eq!(local_pid(2, a), None);
        assert_eq!(local_pid(1, 1234), None);
    }
}
