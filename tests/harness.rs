//! Helpers for the system tests: locate the built binaries, run them with captured
//! output, write and edit small configs (with `toml_edit`), start and resume trainings,
//! read metrics.csv, wait for conditions with deadlines.
#![forbid(unsafe_code)]

pub use nix::sys::signal::Signal;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// target/<profile>/ of the running test executable (which lives in .../deps/).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().to_path_buf()
}

/// Path of a workspace binary; panics with advice when it was not built.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.exists(),
        "{} is missing: build the binaries first (scripts/test.sh does `cargo build --release --bins`)",
        p.display()
    );
    p
}

/// A fresh temporary directory for one test.
pub fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("go1trpo-st-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Edit the TOML file at `path` in place with `toml_edit` (comments and layout kept).
pub fn edit_config(path: &Path, edit: impl FnOnce(&mut toml_edit::DocumentMut)) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut doc: toml_edit::DocumentMut = text
        .parse()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    edit(&mut doc);
    std::fs::write(path, doc.to_string()).unwrap();
}

/// The residual config with a smaller batch and a checkpoint every 2 iterations, for fast
/// system tests.
pub fn small_config(dir: &Path, batch_steps: usize) -> PathBuf {
    let base = common::config::workspace_root().join("configs/residual_trpo.toml");
    let p = dir.join("small.toml");
    std::fs::copy(base, &p).unwrap();
    edit_config(&p, |doc| {
        doc["trpo"]["batch_steps"] = toml_edit::value(batch_steps as i64);
        doc["run"]["checkpoint_every"] = toml_edit::value(2);
    });
    p
}

/// A temporary directory, the small test config in it (`batch`-step batches) and a run
/// directory path.
pub fn fresh_run(tag: &str, batch: usize) -> (PathBuf, PathBuf, PathBuf) {
    let dir = temp_dir(tag);
    let cfg = small_config(&dir, batch);
    let run = dir.join("run");
    (dir, cfg, run)
}

/// `learner train` of a fresh run with `actors` actors and `iterations` iterations.
pub fn train(cfg: &Path, run: &Path, actors: usize, iterations: usize) -> Proc {
    Proc::learner(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--actors",
        &actors.to_string(),
        "--iterations",
        &iterations.to_string(),
        "--run-dir",
        run.to_str().unwrap(),
    ])
}

/// `learner train --resume` of the run in `run` up to `iterations` iterations.
pub fn resume(run: &Path, actors: usize, iterations: u64) -> Proc {
    Proc::learner(&[
        "train",
        "--resume",
        "--actors",
        &actors.to_string(),
        "--iterations",
        &iterations.to_string(),
        "--run-dir",
        run.to_str().unwrap(),
    ])
}

/// A running process whose stdout and stderr lines are collected.
pub struct Proc {
    pub child: Child,
    pub stdout: Arc<Mutex<Vec<String>>>,
    pub stderr: Arc<Mutex<Vec<String>>>,
}

fn collect(r: impl std::io::Read + Send + 'static, into: Arc<Mutex<Vec<String>>>) {
    std::thread::spawn(move || {
        for line in BufReader::new(r).lines().map_while(Result::ok) {
            into.lock().unwrap().push(line);
        }
    });
}

impl Proc {
    pub fn spawn(program: &Path, args: &[&str]) -> Proc {
        Proc::spawn_env(program, args, &[])
    }

    /// `program` with `args` and the environment variables `env` set.
    pub fn spawn_env(program: &Path, args: &[&str], env: &[(&str, &Path)]) -> Proc {
        let mut cmd = Command::new(program);
        cmd.args(args)
            .envs(env.iter().map(|(k, v)| (k, v)))
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let mut child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", program.display()));
        let stdout = Arc::new(Mutex::new(Vec::new()));
        let stderr = Arc::new(Mutex::new(Vec::new()));
        collect(child.stdout.take().unwrap(), stdout.clone());
        collect(child.stderr.take().unwrap(), stderr.clone());
        Proc {
            child,
            stdout,
            stderr,
        }
    }

    pub fn learner(args: &[&str]) -> Proc {
        Proc::spawn(&bin("learner"), args)
    }

    pub fn actor(args: &[&str]) -> Proc {
        Proc::spawn(&bin("actor"), args)
    }

    /// Wait for exit with a deadline (kills the process and panics on timeout).
    pub fn wait(&mut self, timeout: Duration) -> i32 {
        let end = Instant::now() + timeout;
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                // let the reader threads drain the pipes
                std::thread::sleep(Duration::from_millis(100));
                return s.code().unwrap_or(-1);
            }
            if Instant::now() > end {
                let _ = self.child.kill();
                panic!(
                    "process did not exit within {timeout:?}; stderr:\n{}",
                    self.stderr_text()
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Poll `cond` until it holds; panics at once if the process exits first, or at
    /// `timeout`.
    pub fn until(&mut self, timeout: Duration, mut cond: impl FnMut() -> bool) {
        let end = Instant::now() + timeout;
        while !cond() {
            if let Some(s) = self.child.try_wait().unwrap() {
                std::thread::sleep(Duration::from_millis(100));
                if cond() {
                    return;
                }
                panic!(
                    "process exited ({s}) before the condition held; stderr:\n{}",
                    self.stderr_text()
                );
            }
            if Instant::now() > end {
                panic!(
                    "condition not reached within {timeout:?}; stderr:\n{}",
                    self.stderr_text()
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    pub fn stderr_text(&self) -> String {
        self.stderr.lock().unwrap().join("\n")
    }

    pub fn stdout_lines(&self) -> Vec<String> {
        self.stdout.lock().unwrap().clone()
    }

    /// The JSON object on the last stdout line.
    pub fn summary(&self) -> serde_json::Value {
        let lines = self.stdout_lines();
        let last = lines
            .last()
            .unwrap_or_else(|| panic!("no output; stderr:\n{}", self.stderr_text()));
        serde_json::from_str(last).unwrap_or_else(|e| panic!("last line is not JSON ({e}): {last}"))
    }

    /// Pids of the actors this learner reported starting (`started actor K (pid P, ...)`).
    pub fn actor_pids(&self) -> Vec<u32> {
        self.stderr
            .lock()
            .unwrap()
            .iter()
            .filter_map(|l| {
                let rest = l.split("(pid ").nth(1)?;
                if !l.contains("started actor") {
                    return None;
                }
                rest.split([',', ')']).next()?.trim().parse().ok()
            })
            .collect()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The files in /dev/shm of the run named `run` (by its iceoryx2 prefix), with their modes.
pub fn shm_files_of(run: &str) -> Vec<(PathBuf, u32)> {
    use std::os::unix::fs::PermissionsExt;
    let prefix = common::transport::shm_prefix(run).unwrap();
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .filter_map(|e| {
            let mode = std::fs::symlink_metadata(e.path())
                .ok()?
                .permissions()
                .mode()
                & 0o777;
            Some((e.path(), mode))
        })
        .collect()
}

/// Poll `cond` every 50 ms until it holds or `timeout` passes.
pub fn wait_for(timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    cond()
}

/// Rows of a metrics.csv (header excluded), split into cells.
pub fn metrics_rows(run_dir: &Path) -> Vec<Vec<String>> {
    let Ok(text) = std::fs::read_to_string(run_dir.join("metrics.csv")) else {
        return Vec::new();
    };
    text.lines()
        .skip(1)
        .filter(|l| !l.is_empty())
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

/// Column index of a metrics.csv column.
pub fn column(run_dir: &Path, name: &str) -> usize {
    let text = std::fs::read_to_string(run_dir.join("metrics.csv")).unwrap();
    text.lines()
        .next()
        .unwrap()
        .split(',')
        .position(|c| c == name)
        .unwrap()
}

/// Every metrics.csv row of the run has a `logp_gap` (the learner's recomputed
/// log-probabilities against the actors') below `bound`.
pub fn assert_logp_gap_below(run_dir: &Path, bound: f64) {
    let gap = column(run_dir, "logp_gap");
    for r in metrics_rows(run_dir) {
        let g: f64 = r[gap].parse().unwrap();
        assert!(g < bound, "iteration {}: log-prob gap {g}", r[0]);
    }
}

/// Every iteration of the run used chunks of its current parameters only.
pub fn assert_on_policy(run_dir: &Path) {
    assert_logp_gap_below(run_dir, 1e-6);
}

/// metrics.csv holds iterations 1…n, each once, in order.
pub fn assert_each_iteration_once(run_dir: &Path, n: u64) {
    let its: Vec<u64> = metrics_rows(run_dir)
        .iter()
        .map(|r| r[0].parse().unwrap())
        .collect();
    assert_eq!(its, (1..=n).collect::<Vec<_>>());
}

/// True while a process with this pid exists and is not a zombie.
pub fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => !s.split(") ").nth(1).is_some_and(|r| r.starts_with('Z')),
        Err(_) => false,
    }
}

/// Send `sig` to `pid` (a process the test started or was told about); a process that is
/// gone already is no error.
pub fn signal(pid: u32, sig: Signal) {
    let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), sig);
}

/// A live view of a process's stderr, usable inside `Proc::until`.
pub fn stderr_of(p: &Proc) -> impl Fn() -> String + use<> {
    let lines = p.stderr.clone();
    move || lines.lock().unwrap().join("\n")
}
