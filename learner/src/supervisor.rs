//! Starts and supervises the actor processes of a run: a child that exits for any
//! reason (kill -9, panic, diverging simulation) is noticed at the next poll and
//! replaced by a fresh actor with the same id and a new seed. A child the learner judged
//! hung ([`Supervisor::kill_hung`]) is replaced at once and killed: SIGTERM, then SIGKILL
//! after [`KILL_GRACE`] (a stopped process only dies of the latter). Children get SIGTERM
//! when the learner dies (`PR_SET_PDEATHSIG`), so a killed learner leaves no orphans that
//! would join the next learner of the run.

use nix::sys::prctl::set_pdeathsig;
use nix::sys::signal::{Signal, kill};
use nix::unistd::{Pid, getppid};
use std::fs::OpenOptions;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Something that happened to the actors.
#[derive(Debug, Clone, PartialEq)]
pub enum ActorEvent {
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
}

/// Time between SIGTERM and SIGKILL for a hung child.
pub const KILL_GRACE: Duration = Duration::from_secs(1);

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
}

/// The actor children of one learner.
pub struct Supervisor {
    actor_bin: PathBuf,
    run: String,
    config_path: PathBuf,
    log_dir: PathBuf,
    slots: Vec<Slot>,
    dying: Vec<Dying>,
    next_seed: u64,
    restarts: u64,
}

/// The `actor` binary: `GO1TRPO_ACTOR_BIN`, or next to the running executable.
pub fn actor_binary() -> Result<PathBuf, String> {
    if let Ok(p) = std::env::var("GO1TRPO_ACTOR_BIN") {
        return Ok(PathBuf::from(p));
    }
    let exe = std::env::current_exe()
        .map_err(|e| format!("cannot locate the learner executable: {e}"))?;
    let bin = exe.with_file_name("actor");
    if bin.exists() {
        Ok(bin)
    } else {
        Err(format!(
            "actor binary not found at {} (build the workspace, or set GO1TRPO_ACTOR_BIN)",
            bin.display()
        ))
    }
}

impl Supervisor {
    /// `seed_base` seeds the first actors; every start takes the next seed, so a
    /// replacement never repeats the trajectory of the actor it replaces.
    pub fn new(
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
                })
                .collect(),
            dying: Vec::new(),
            next_seed: seed_base,
            restarts: 0,
        }
    }

    /// Replacement starts so far (not counting the first start of each slot).
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// The seed counter, stored in checkpoints so a resumed run uses new seeds.
    pub fn next_seed(&self) -> u64 {
        self.next_seed
    }

    /// Number of running children.
    pub fn live(&self) -> usize {
        self.slots.iter().filter(|s| s.child.is_some()).count()
    }

    /// Process ids of the running children.
    pub fn pids(&self) -> Vec<u32> {
        self.slots
            .iter()
            .filter_map(|s| s.child.as_ref().map(|c| c.id()))
            .collect()
    }

    fn spawn(&mut self, idx: usize) -> Result<ActorEvent, String> {
        let seed = self.next_seed;
        self.next_seed += 1;
        let id = self.slots[idx].id;
        std::fs::create_dir_all(&self.log_dir)
            .map_err(|e| format!("{}: {e}", self.log_dir.display()))?;
        let log_path = self.log_dir.join(format!("actor-{id}.log"));
        let log = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log_path)
            .map_err(|e| format!("{}: {e}", log_path.display()))?;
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
            .arg("run")
            .args(["--run", &self.run])
            .args(["--id", &id.to_string()])
            .args(["--seed", &seed.to_string()])
            .arg("--config")
            .arg(&self.config_path)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .map_err(|e| format!("cannot start {}: {e}", self.actor_bin.display()))?;
        let pid = child.id();
        self.slots[idx].child = Some(child);
        self.slots[idx].seed = seed;
        Ok(ActorEvent::Started { id, pid, seed })
    }

    /// Start every slot that has no running child.
    pub fn start_missing(&mut self) -> Result<Vec<ActorEvent>, String> {
        let mut ev = Vec::new();
        for i in 0..self.slots.len() {
            if self.slots[i].child.is_none() {
                ev.push(self.spawn(i)?);
            }
        }
        Ok(ev)
    }

    /// Replace the hung child `pid` at once and start killing it: SIGTERM now, SIGKILL
    /// from [`Supervisor::poll`] once [`KILL_GRACE`] has passed. Returns the events
    /// (killing, started), none when `pid` is not a running child.
    pub fn kill_hung(&mut self, pid: u32) -> Result<Vec<ActorEvent>, String> {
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
        self.restarts += 1;
        Ok(vec![ActorEvent::Killing { id, pid }, self.spawn(i)?])
    }

    /// Children being killed that have not exited yet.
    pub fn dying(&self) -> usize {
        self.dying.len()
    }

    /// Reap children that exited and start their replacements; SIGKILL hung children
    /// whose grace has passed. Never blocks.
    pub fn poll(&mut self) -> Result<Vec<ActorEvent>, String> {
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
                Err(e) => return Err(format!("cannot query actor {}: {e}", d.id)),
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
                    self.slots[i].child = None;
                    ev.push(ActorEvent::Died {
                        id: self.slots[i].id,
                        pid,
                        status: status.to_string(),
                    });
                    self.restarts += 1;
                    ev.push(self.spawn(i)?);
                }
                Err(e) => return Err(format!("cannot query actor {}: {e}", self.slots[i].id)),
            }
        }
        Ok(ev)
    }

    /// Ask every child to stop (SIGTERM), wait up to `grace`, then SIGKILL the rest.
    /// Hung children still being killed are SIGKILLed and reaped at once; returns their
    /// [`ActorEvent::Reaped`] events.
    pub fn stop_all(&mut self, grace: Duration) -> Vec<ActorEvent> {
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
