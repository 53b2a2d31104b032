//! Starts and supervises the actor processes of a run: a child that exits for any
//! reason (kill -9, panic, diverging simulation) is noticed at the next poll and
//! replaced by a fresh actor with the same id and a new seed. Children are started a few at
//! a time ([`Supervisor::new`]'s `max_starting`: a child counts as starting until its first
//! heartbeat), so that hundreds of actors on few cores do not all load the simulator at once.
//! A start that fails (the binary cannot be run, or the child exits before its first
//! heartbeat) is retried after a back-off ([`StartBackoff`]); [`MAX_START_FAILURES`]
//! consecutive failures end the run with the cause instead of a restart loop. A child the learner judged
//! hung ([`Supervisor::kill_hung`]) is replaced at once and killed: SIGTERM, then SIGKILL
//! after [`KILL_GRACE`] (a stopped process only dies of the latter). Children get SIGTERM
//! when the learner dies (`PR_SET_PDEATHSIG`), so a killed learner leaves no orphans that
//! would join the next learner of the run.

use nix::sys::prctl::set_pdeathsig;
use nix::sys::signal::{Signal, kill};
use nix::unistd::{Pid, getppid};
use std::fs::OpenOptions;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Something that happened to the actors.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum ActorEvent {
    Started {
        id: u32,
        pid: u32,
        seed: u64,
    },
    Died {
        id: u32,
        pid: u32,
        status: String,
    },
    /// A hung child was sent SIGTERM (SIGKILL follows after [`KILL_GRACE`]).
    Killing {
        id: u32,
        pid: u32,
    },
    /// A child that was being killed has exited.
    Reaped {
        id: u32,
        pid: u32,
        status: String,
    },
    /// A start failed; the next is tried after `retry_in`.
    StartFailed {
        id: u32,
        cause: String,
        failures: u32,
        retry_in: Duration,
    },
}

/// Consecutive failed starts after which the run ends.
pub(crate) const MAX_START_FAILURES: u32 = 5;

/// The back-off between failed actor starts: `first` after the first failure, doubling
/// up to `cap`; `max_failures` consecutive failures are an error naming the last cause.
/// A child that reports (its first heartbeat) ends the run of failures.
#[derive(Debug, Clone)]
pub(crate) struct StartBackoff {
    first: Duration,
    cap: Duration,
    max_failures: u32,
    failures: u32,
    not_before: Option<Instant>,
}

impl Default for StartBackoff {
    /// 0.1 s, doubling, capped at 2 s, [`MAX_START_FAILURES`] failures.
    fn default() -> Self {
        Self::new(
            Duration::from_millis(100),
            Duration::from_secs(2),
            MAX_START_FAILURES,
        )
    }
}

impl StartBackoff {
    pub(crate) fn new(first: Duration, cap: Duration, max_failures: u32) -> Self {
        Self {
            first,
            cap,
            max_failures,
            failures: 0,
            not_before: None,
        }
    }

    /// The wait after the `n`-th consecutive failure (n ≥ 1).
    pub(crate) fn delay(&self, n: u32) -> Duration {
        let doublings = n.saturating_sub(1).min(31);
        self.first.saturating_mul(1 << doublings).min(self.cap)
    }

    /// Consecutive failures so far.
    pub(crate) fn failures(&self) -> u32 {
        self.failures
    }

    /// True when a start may be tried at `now`.
    pub(crate) fn ready(&self, now: Instant) -> bool {
        self.not_before.is_none_or(|t| now >= t)
    }

    /// A start failed at `now` because of `cause`: the wait before the next try, or, at the
    /// `max_failures`-th consecutive failure, the error that ends the run.
    pub(crate) fn failed(&mut self, now: Instant, cause: &str) -> Result<Duration, SuperviseError> {
        self.failures += 1;
        if self.failures >= self.max_failures {
            return Err(SuperviseError::GaveUp {
                failures: self.failures,
                cause: cause.to_string(),
            });
        }
        let d = self.delay(self.failures);
        self.not_before = Some(now + d);
        Ok(d)
    }

    /// A started actor reported: failures are no longer consecutive.
    pub(crate) fn succeeded(&mut self) {
        self.failures = 0;
        self.not_before = None;
    }
}

/// Time between SIGTERM and SIGKILL for a hung child.
pub(crate) const KILL_GRACE: Duration = Duration::from_secs(1);

/// A hung child on its way out.
struct Dying {
    id: u32,
    child: Child,
    since: Instant,
    sigkilled: bool,
}

struct Slot {
    id: u32,
    child: Option<Child>,
    seed: u64,
    /// The child has sent its first heartbeat.
    up: bool,
}

/// The actor children of one learner.
pub(crate) struct Supervisor {
    actor_bin: PathBuf,
    run: String,
    config_path: PathBuf,
    log_dir: PathBuf,
    slots: Vec<Slot>,
    dying: Vec<Dying>,
    next_seed: u64,
    backoff: StartBackoff,
    max_starting: usize,
    subcommand: &'static str,
}

/// The `actor` binary: `GO1TRPO_ACTOR_BIN`, or next to the running executable.
pub(crate) fn actor_binary() -> Result<PathBuf, SuperviseError> {
    if let Ok(p) = std::env::var("GO1TRPO_ACTOR_BIN") {
        return Ok(PathBuf::from(p));
    }
    let exe = std::env::current_exe().map_err(SuperviseError::NoExe)?;
    let bin = exe.with_file_name("actor");
    if bin.exists() {
        Ok(bin)
    } else {
        Err(SuperviseError::NoActorBinary { path: bin })
    }
}

/// Why actors cannot be supervised (the run ends).
#[derive(Debug, thiserror::Error)]
pub(crate) enum SuperviseError {
    #[error("cannot start actors: {failures} consecutive starts failed; the last: {cause}")]
    GaveUp { failures: u32, cause: String },
    #[error("cannot locate the learner executable: {0}")]
    NoExe(std::io::Error),
    #[error(
        "actor binary not found at {} (build the workspace, or set GO1TRPO_ACTOR_BIN)",
        path.display()
    )]
    NoActorBinary { path: PathBuf },
    #[error("cannot query actor {id}: {source}")]
    Query { id: u32, source: std::io::Error },
}

/// Why one actor could not be started (the supervisor retries with a back-off).
#[derive(Debug, thiserror::Error)]
#[error("{what} {}: {source}", path.display())]
pub(crate) struct SpawnError {
    /// What failed, e.g. `cannot start`; empty for a file that could not be opened.
    what: &'static str,
    path: PathBuf,
    source: std::io::Error,
}

impl Supervisor {
    /// `seed_base` seeds the first actors; every start takes the next seed, so a
    /// replacement never repeats the trajectory of the actor it replaces. At most
    /// `max_starting` children start at once (default: 2 per core, at least 4).
    pub(crate) fn new(
        actor_bin: PathBuf,
        run: &str,
        config_path: &Path,
        log_dir: &Path,
        actors: usize,
        seed_base: u64,
    ) -> Self {
        Self {
            actor_bin,
            run: run.to_string(),
            config_path: config_path.to_path_buf(),
            log_dir: log_dir.to_path_buf(),
            slots: (0..actors as u32)
                .map(|id| Slot {
                    id,
                    child: None,
                    seed: 0,
                    up: false,
                })
                .collect(),
            dying: Vec::new(),
            next_seed: seed_base,
            backoff: StartBackoff::default(),
            max_starting: std::thread::available_parallelism()
                .map_or(4, |n| 2 * n.get())
                .max(4),
            subcommand: "run",
        }
    }

    /// The `actor` subcommand the children run (default `run`; `synth` for the synthetic
    /// sender of `learner bench-ingest`).
    pub(crate) fn subcommand(mut self, sub: &'static str) -> Self {
        self.subcommand = sub;
        self
    }

    /// The child `pid` sent a heartbeat: it is up (ends a run of failed starts).
    pub(crate) fn mark_up(&mut self, pid: u32) {
        if let Some(s) = self
            .slots
            .iter_mut()
            .find(|s| !s.up && s.child.as_ref().is_some_and(|c| c.id() == pid))
        {
            s.up = true;
            self.backoff.succeeded();
        }
    }

    fn starting(&self) -> usize {
        self.slots
            .iter()
            .filter(|s| s.child.is_some() && !s.up)
            .count()
    }

    /// The seed counter, stored in checkpoints so a resumed run uses new seeds.
    pub(crate) fn next_seed(&self) -> u64 {
        self.next_seed
    }

    fn spawn(&mut self, idx: usize) -> Result<ActorEvent, SpawnError> {
        let seed = self.next_seed;
        self.next_seed += 1;
        let id = self.slots[idx].id;
        std::fs::create_dir_all(&self.log_dir).map_err(|source| SpawnError {
            what: "log directory",
            path: self.log_dir.clone(),
            source,
        })?;
        let log_path = self.log_dir.join(format!("actor-{id}.log"));
        let log = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log_path)
            .map_err(|source| SpawnError {
                what: "log file",
                path: log_path.clone(),
                source,
            })?;
        let parent = Pid::this();
        let mut cmd = Command::new(&self.actor_bin);
        // SAFETY: the closure runs in the forked child before exec and only makes
        // async-signal-safe calls (prctl, getppid).
        unsafe {
            cmd.pre_exec(move || {
                set_pdeathsig(Signal::SIGTERM)?;
                // the learner may have died before the prctl took effect
                if getppid() != parent {
                    return Err(std::io::Error::other("the learner exited"));
                }
                Ok(())
            });
        }
        let child = cmd
            .arg(self.subcommand)
            .args(["--run", &self.run])
            .args(["--id", &id.to_string()])
            .args(["--seed", &seed.to_string()])
            .arg("--config")
            .arg(&self.config_path)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .map_err(|source| SpawnError {
                what: "cannot start",
                path: self.actor_bin.clone(),
                source,
            })?;
        let pid = child.id();
        self.slots[idx].child = Some(child);
        self.slots[idx].seed = seed;
        self.slots[idx].up = false;
        Ok(ActorEvent::Started { id, pid, seed })
    }

    /// Start slots that have no running child, as many as `max_starting` and
    /// the back-off allow. A failed start is an [`ActorEvent::StartFailed`]; the
    /// [`MAX_START_FAILURES`]-th in a row is the error.
    pub(crate) fn start_missing(&mut self) -> Result<Vec<ActorEvent>, SuperviseError> {
        let mut ev = Vec::new();
        let now = Instant::now();
        let mut room = self.max_starting.saturating_sub(self.starting());
        for i in 0..self.slots.len() {
            if room == 0 || !self.backoff.ready(now) {
                break;
            }
            if self.slots[i].child.is_some() {
                continue;
            }
            match self.spawn(i) {
                Ok(e) => {
                    ev.push(e);
                    room -= 1;
                }
                Err(cause) => ev.push(self.start_failed(i, now, cause.to_string())?),
            }
        }
        Ok(ev)
    }

    fn start_failed(
        &mut self,
        i: usize,
        now: Instant,
        cause: String,
    ) -> Result<ActorEvent, SuperviseError> {
        let retry_in = self.backoff.failed(now, &cause)?;
        Ok(ActorEvent::StartFailed {
            id: self.slots[i].id,
            cause,
            failures: self.backoff.failures(),
            retry_in,
        })
    }

    /// The last line of actor `id`'s log file (its stderr), if any.
    fn last_log_line(&self, id: u32) -> Option<String> {
        let path = self.log_dir.join(format!("actor-{id}.log"));
        let text = std::fs::read_to_string(&path).ok()?;
        let line = text.lines().rev().find(|l| !l.trim().is_empty())?;
        Some(format!("{}: {line}", path.display()))
    }

    /// Replace the hung child `pid` at once and start killing it: SIGTERM now, SIGKILL
    /// from [`Supervisor::poll`] once [`KILL_GRACE`] has passed. Returns the events
    /// (killing, started), none when `pid` is not a running child.
    pub(crate) fn kill_hung(&mut self, pid: u32) -> Result<Vec<ActorEvent>, SuperviseError> {
        let Some(i) = self
            .slots
            .iter()
            .position(|s| s.child.as_ref().is_some_and(|c| c.id() == pid))
        else {
            return Ok(Vec::new());
        };
        let child = self.slots[i].child.take().expect("running child");
        // our own unreaped child: the pid cannot have been reused
        let _ = kill(Pid::from_raw(pid as i32), Signal::SIGTERM);
        let id = self.slots[i].id;
        self.dying.push(Dying {
            id,
            child,
            since: Instant::now(),
            sigkilled: false,
        });
        let mut ev = vec![ActorEvent::Killing { id, pid }];
        ev.extend(self.start_missing()?);
        Ok(ev)
    }

    /// Reap children that exited and start their replacements (and children not yet
    /// started); SIGKILL hung children whose grace has passed. Never blocks.
    pub(crate) fn poll(&mut self) -> Result<Vec<ActorEvent>, SuperviseError> {
        let mut ev = Vec::new();
        let mut k = 0;
        while k < self.dying.len() {
            let d = &mut self.dying[k];
            match d.child.try_wait() {
                Ok(Some(status)) => {
                    ev.push(ActorEvent::Reaped {
                        id: d.id,
                        pid: d.child.id(),
                        status: status.to_string(),
                    });
                    self.dying.swap_remove(k);
                    continue;
                }
                Ok(None) if !d.sigkilled && d.since.elapsed() >= KILL_GRACE => {
                    let _ = d.child.kill();
                    d.sigkilled = true;
                }
                Ok(None) => {}
                Err(source) => return Err(SuperviseError::Query { id: d.id, source }),
            }
            k += 1;
        }
        for i in 0..self.slots.len() {
            let Some(child) = self.slots[i].child.as_mut() else {
                continue;
            };
            match child.try_wait() {
                Ok(None) => {}
                Ok(Some(status)) => {
                    let pid = child.id();
                    let id = self.slots[i].id;
                    self.slots[i].child = None;
                    ev.push(ActorEvent::Died {
                        id,
                        pid,
                        status: status.to_string(),
                    });
                    // killed from outside (an operator, a test) is no failure to start
                    let killed = matches!(status.signal(), Some(9 | 15));
                    if !self.slots[i].up && !killed {
                        let log = self
                            .last_log_line(id)
                            .map_or_else(String::new, |l| format!("; {l}"));
                        let cause = format!(
                            "{} (actor {id}, pid {pid}) exited before its first heartbeat ({status}){log}",
                            self.actor_bin.display()
                        );
                        ev.push(self.start_failed(i, Instant::now(), cause)?);
                    }
                }
                Err(source) => {
                    return Err(SuperviseError::Query {
                        id: self.slots[i].id,
                        source,
                    });
                }
            }
        }
        ev.extend(self.start_missing()?);
        Ok(ev)
    }

    /// Ask every child to stop (SIGTERM), wait up to `grace`, then SIGKILL the rest.
    /// Hung children still being killed are SIGKILLed and reaped at once; returns their
    /// [`ActorEvent::Reaped`] events.
    pub(crate) fn stop_all(&mut self, grace: Duration) -> Vec<ActorEvent> {
        let mut ev = Vec::new();
        for mut d in self.dying.drain(..) {
            let _ = d.child.kill();
            if let Ok(status) = d.child.wait() {
                ev.push(ActorEvent::Reaped {
                    id: d.id,
                    pid: d.child.id(),
                    status: status.to_string(),
                });
            }
        }
        for s in &self.slots {
            if let Some(c) = &s.child {
                // our own unreaped child: the pid cannot have been reused
                let _ = kill(Pid::from_raw(c.id() as i32), Signal::SIGTERM);
            }
        }
        let deadline = Instant::now() + grace;
        for s in &mut self.slots {
            if let Some(mut c) = s.child.take() {
                loop {
                    match c.try_wait() {
                        Ok(Some(_)) => break,
                        Ok(None) if Instant::now() < deadline => {
                            std::thread::sleep(Duration::from_millis(20))
                        }
                        _ => {
                            let _ = c.kill();
                            let _ = c.wait();
                            break;
                        }
                    }
                }
            }
        }
        ev
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        let _ = self.stop_all(Duration::from_secs(2));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    impl Supervisor {
        /// Children that may be starting (not yet reported) at once.
        fn max_starting(mut self, n: usize) -> Self {
            self.max_starting = n.max(1);
            self
        }
    }

    #[test]
    fn the_back_off_doubles_is_capped_and_gives_up_after_the_fifth_failure() {
        let mut b = StartBackoff::default();
        let ms = |n| Duration::from_millis(n);
        assert_eq!(
            (1..=7).map(|n| b.delay(n)).collect::<Vec<_>>(),
            [
                ms(100),
                ms(200),
                ms(400),
                ms(800),
                ms(1600),
                ms(2000),
                ms(2000)
            ]
        );
        let t0 = Instant::now();
        assert!(b.ready(t0));
        assert_eq!(b.failed(t0, "x").ok(), Some(ms(100)));
        assert!(!b.ready(t0 + ms(99)) && b.ready(t0 + ms(100)));
        assert_eq!(b.failed(t0, "x").ok(), Some(ms(200)));
        assert!(!b.ready(t0 + ms(199)));
        // a child that reports ends the run of failures
        b.succeeded();
        assert!(b.ready(t0) && b.failures() == 0);
        for k in 1..MAX_START_FAILURES {
            assert!(b.failed(t0, "x").is_ok(), "failure {k}");
        }
        let e = b
            .failed(t0, "/x/actor: No such file or directory (os error 2)")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("5 consecutive starts failed") && e.contains("/x/actor: No such file"),
            "{e}"
        );
    }

    fn sup(bin: &str, n: usize, dir: &Path) -> Supervisor {
        Supervisor::new(bin.into(), "unit", dir, dir, n, 0).max_starting(2)
    }

    #[test]
    fn a_binary_that_cannot_start_is_retried_with_back_off_then_an_error() {
        let dir = std::env::temp_dir().join(format!("go1trpo-sup-{}", std::process::id()));
        let mut s = sup("/nonexistent/actor", 3, &dir);
        let t0 = Instant::now();
        let mut failures = Vec::new();
        let err = loop {
            match s.poll() {
                Ok(ev) => failures.extend(ev.into_iter().filter_map(|e| match e {
                    ActorEvent::StartFailed { retry_in, .. } => Some(retry_in),
                    _ => None,
                })),
                Err(e) => break e.to_string(),
            }
            assert!(t0.elapsed() < Duration::from_secs(10));
            std::thread::sleep(Duration::from_millis(20));
        };
        // one try per back-off, not one per slot and poll
        let ms = |n| Duration::from_millis(n);
        assert_eq!(failures, [ms(100), ms(200), ms(400), ms(800)]);
        assert!(t0.elapsed() >= ms(1500), "{:?}", t0.elapsed());
        assert!(
            err.contains("/nonexistent/actor") && err.contains("No such file or directory"),
            "{err}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn children_start_a_few_at_a_time_and_an_early_exit_counts_as_a_failed_start() {
        let dir = std::env::temp_dir().join(format!("go1trpo-sup2-{}", std::process::id()));
        let mut s = sup("/bin/false", 5, &dir);
        let ev = s.start_missing().unwrap();
        let started = ev
            .iter()
            .filter(|e| matches!(e, ActorEvent::Started { .. }))
            .count();
        assert_eq!(started, 2, "two at a time: {ev:?}");
        // /bin/false exits at once, before any heartbeat: failed starts, then the error
        let t0 = Instant::now();
        let err = loop {
            match s.poll() {
                Ok(_) => {}
                Err(e) => break e.to_string(),
            }
            assert!(t0.elapsed() < Duration::from_secs(10));
            std::thread::sleep(Duration::from_millis(20));
        };
        assert!(
            err.contains("/bin/false") && err.contains("exited before its first heartbeat"),
            "{err}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
