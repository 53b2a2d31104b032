//! What the kernel says about an actor process's scheduling, for the judge
//! ([`crate::supervise::judge`]): how long its main thread (the one that collects and sends
//! heartbeats) has waited in a run queue for a CPU, the CPU time it was given, whether it is
//! runnable or stopped, and when it started. The kernel adds a wait to the total only when
//! it ends (the thread gets a CPU), so a wait still going on shows as a thread runnable at
//! two readings that was given little CPU time between them. An actor that is runnable but waiting for a CPU (a loaded
//! machine, a niced actor beside busy jobs) is starved, not hung: the judge does not charge
//! it that wait. [`ProcSched`] reads `/proc/<pid>/stat` and `/proc/<pid>/schedstat` (any
//! process of the same user, children and actors started by hand alike); where those cannot
//! be read, there is no reading and the judge charges the actor all its wall time.

use std::io::Read;
use std::time::Duration;

/// One reading of a process, cumulative since it started.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct SchedReading {
    /// When the process started (clock ticks after boot): a pid taken over by another
    /// process reads differently.
    pub start_ticks: u64,
    /// Stopped or traced (state T or t), or dead (Z, X): it cannot progress by itself.
    pub halted: bool,
    /// Running or waiting for a CPU (state R).
    pub runnable: bool,
    /// CPU time its main thread was given.
    pub cpu: Duration,
    /// Time its main thread spent runnable, waiting in a run queue for a CPU.
    pub run_wait: Duration,
}

/// Where the judge gets its readings: [`ProcSched`] in a run, a fake in the tests.
pub(crate) trait SchedSource {
    /// The reading of process `pid` now, or `None` when it cannot be read.
    fn read(&mut self, pid: u32) -> Option<SchedReading>;
}

/// No readings at all: every actor is charged its wall time.
#[cfg(test)]
#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct NoSched;

#[cfg(test)]
impl SchedSource for NoSched {
    fn read(&mut self, _pid: u32) -> Option<SchedReading> {
        None
    }
}

/// Readings from `/proc`.
#[derive(Debug, Default)]
pub(crate) struct ProcSched {
    text: String,
}

impl ProcSched {
    fn read_file(&mut self, path: &str) -> Option<&str> {
        self.text.clear();
        std::fs::File::open(path)
            .ok()?
            .read_to_string(&mut self.text)
            .ok()?;
        Some(&self.text)
    }
}

impl SchedSource for ProcSched {
    fn read(&mut self, pid: u32) -> Option<SchedReading> {
        let (start_ticks, state) = parse_stat(self.read_file(&format!("/proc/{pid}/stat"))?)?;
        let (cpu, run_wait) = parse_schedstat(self.read_file(&format!("/proc/{pid}/schedstat"))?)?;
        Some(SchedReading {
            start_ticks,
            halted: matches!(state, 'T' | 't' | 'Z' | 'X' | 'x'),
            runnable: state == 'R',
            cpu,
            run_wait,
        })
    }
}

/// (start time in ticks, state letter) from the text of `/proc/<pid>/stat`: `pid (comm)
/// state ppid …`, the start time the 22nd field. The command name may hold spaces and
/// parentheses, so the fields are counted from its last `)`.
fn parse_stat(text: &str) -> Option<(u64, char)> {
    let rest = &text[text.rfind(')')? + 1..];
    let mut fields = rest.split_ascii_whitespace();
    let state = fields.next()?.chars().next()?;
    // fields 4..=21 come between the state (3) and the start time (22)
    let start_ticks = fields.nth(18)?.parse().ok()?;
    Some((start_ticks, state))
}

/// (CPU time, run-queue wait) from the text of `/proc/<pid>/schedstat`: `cpu_ns wait_ns
/// timeslices`.
fn parse_schedstat(text: &str) -> Option<(Duration, Duration)> {
    let mut f = text.split_ascii_whitespace();
    let cpu = f.next()?.parse().ok()?;
    let wait = f.next()?.parse().ok()?;
    Some((Duration::from_nanos(cpu), Duration::from_nanos(wait)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stat_and_schedstat_texts_parse() {
        let stat = "4242 (act or) (x)) S 1 4242 4242 0 -1 4194560 1 0 0 0 5 3 0 0 39 19 1 0 123456 1000 10 18446744073709551615";
        assert_eq!(parse_stat(stat), Some((123456, 'S')));
        let stopped = stat.replace(") S 1", ") T 1");
        assert_eq!(parse_stat(&stopped), Some((123456, 'T')));
        assert_eq!(parse_stat("4242 (actor) S 1 2"), None);
        assert_eq!(
            parse_schedstat("1500000000 250000000 77\n"),
            Some((Duration::from_millis(1500), Duration::from_millis(250)))
        );
        assert_eq!(parse_schedstat("12"), None);
    }

    #[test]
    fn this_process_reads_and_a_missing_one_does_not() {
        let mut s = ProcSched::default();
        let me = s.read(std::process::id()).expect("/proc/self readable");
        assert!(!me.halted && me.cpu > Duration::ZERO);
        let again = s.read(std::process::id()).unwrap();
        assert_eq!(again.start_ticks, me.start_ticks);
        assert!(again.cpu >= me.cpu && again.run_wait >= me.run_wait);
        // pid_max is at most 2^22: this pid never exists
        assert_eq!(s.read(u32::MAX - 1), None);
        assert_eq!(NoSched.read(std::process::id()), None);
    }

    #[test]
    fn a_stopped_process_reads_halted() {
        use nix::sys::signal::{Signal, kill};
        use nix::unistd::Pid;
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let pid = child.id();
        kill(Pid::from_raw(pid as i32), Signal::SIGSTOP).unwrap();
        let mut s = ProcSched::default();
        let mut halted = false;
        for _ in 0..100 {
            halted = s.read(pid).is_some_and(|r| r.halted);
            if halted {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = child.kill();
        let _ = child.wait();
        assert!(halted, "a SIGSTOPped process reads as halted");
    }
}
