//! The actors an actor host runs: `actor run` children on the host's own services, ids
//! `1000·host + k`, started again with a new seed when one exits before the learner stops.

use anyhow::Context;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub struct LocalActors {
    run: String,
    host: u16,
    envs: Option<usize>,
    actor_bin: PathBuf,
    children: Vec<Option<Child>>,
    started: u64,
}

impl LocalActors {
    pub fn new(run: &str, host: u16, envs: Option<usize>) -> Self {
        let actor_bin = std::env::current_exe()
            .map(|p| p.with_file_name("actor"))
            .unwrap_or_else(|_| PathBuf::from("actor"));
        Self {
            run: run.to_string(),
            host,
            envs,
            actor_bin,
            children: Vec::new(),
            started: 0,
        }
    }

    fn spawn(&mut self, k: usize) -> anyhow::Result<Child> {
        let id = u32::from(self.host) * 1000 + k as u32;
        // distinct from the learner's children (seeds from 0 up) and from other hosts
        let seed = (u64::from(self.host) << 32) + self.started;
        self.started += 1;
        let mut cmd = Command::new(&self.actor_bin);
        cmd.args(["run", "--run", &self.run, "--id", &id.to_string()])
            .args(["--seed", &seed.to_string()])
            .stdin(Stdio::null());
        // SAFETY: the hook makes one system call (async-signal-safe) and touches no memory
        // of the parent.
        unsafe {
            std::os::unix::process::CommandExt::pre_exec(&mut cmd, crate::slice::reset_in_child);
        }
        if let Some(e) = self.envs {
            cmd.args(["--envs", &e.to_string()]);
        }
        let child = cmd
            .spawn()
            .with_context(|| format!("start {}", self.actor_bin.display()))?;
        tracing::info!("started actor {id} (pid {}, seed {seed})", child.id());
        Ok(child)
    }

    /// Starts actors until `n` run.
    pub fn start_missing(&mut self, n: usize) -> anyhow::Result<()> {
        self.children.resize_with(n, || None);
        for k in 0..n {
            if self.children[k].is_none() {
                self.children[k] = Some(self.spawn(k)?);
            }
        }
        Ok(())
    }

    /// Reaps exited actors and starts replacements.
    pub fn restart_dead(&mut self, n: usize) -> anyhow::Result<()> {
        for slot in self.children.iter_mut() {
            if let Some(c) = slot
                && let Ok(Some(status)) = c.try_wait()
            {
                tracing::warn!("actor pid {} exited ({status}); starting another", c.id());
                *slot = None;
            }
        }
        self.start_missing(n)
    }

    /// True when every actor has exited (reaping them).
    pub fn all_exited(&mut self) -> bool {
        self.children.iter_mut().all(|slot| match slot {
            Some(c) => matches!(c.try_wait(), Ok(Some(_))),
            None => true,
        })
    }

    /// SIGTERM to every actor still running, SIGKILL after `grace`.
    pub fn stop_all(&mut self, grace: Duration) {
        for c in self.children.iter_mut().flatten() {
            if let Ok(None) = c.try_wait() {
                let pid = nix::unistd::Pid::from_raw(c.id() as i32);
                let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
            }
        }
        let end = Instant::now() + grace;
        for c in self.children.iter_mut().flatten() {
            while let Ok(None) = c.try_wait() {
                if Instant::now() >= end {
                    let _ = c.kill();
                    break;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = c.wait();
        }
    }
}
