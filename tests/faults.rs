//! System tests of faults that are not crashes: a hung (SIGSTOPped) child actor, a
//! hand-started actor that is stopped and wakes up late, a second learner on a live run
//! directory, kill -9 of the learner and the lock, crafted checkpoints that pass
//! their checksum but carry a bad config or wrong lengths, and what a hostile local user
//! would try (a swapped config, planted links and directories, open permissions) and the
//! shared memory left by a double SIGINT or a killed run. Starved actors (niced beside busy
//! loops) are in `starvation.rs`, a binary of their own.
#![forbid(unsafe_code)]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use system_tests::*;

const T: Duration = Duration::from_secs(120);

/// A cell of the last metrics.csv row, as a number.
fn last(run: &Path, col: &str) -> u64 {
    let c = column(run, col);
    metrics_rows(run)
        .last()
        .map(|r| r[c].parse().unwrap())
        .unwrap_or(0)
}

fn lock_pid(run: &Path) -> Option<u32> {
    std::fs::read_to_string(run.join("learner.lock"))
        .ok()?
        .trim()
        .parse()
        .ok()
}

#[test]
fn a_stopped_child_actor_is_killed_and_replaced_and_the_run_finishes() {
    let (_dir, cfg, run) = fresh_run("stop-child", 400);
    let iterations = 20;
    let mut p = train(&cfg, &run, 2, iterations);
    p.until(T, || metrics_rows(&run).len() >= 3);
    let victim = p.actor_pids()[0];
    signal(victim, Signal::SIGSTOP);
    let stopped_at = Instant::now();
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    let took = stopped_at.elapsed();
    // before, the run waited for the stopped actor for good; now the loss is seen after
    // the 2 s time-out and the rest of the run takes a few seconds
    assert!(took < Duration::from_secs(60), "{took:?}");
    let s = p.summary();
    assert_eq!(s["iterations"], iterations);
    assert_eq!(metrics_rows(&run).len(), iterations);
    for k in [
        "actors_lost",
        "actors_killed",
        "actor_restarts",
        "shares_reassigned",
    ] {
        assert!(s[k].as_u64().unwrap() >= 1, "{k}: {s}");
        assert!(last(&run, k) >= 1, "metrics.csv {k}");
    }
    let err = p.stderr_text();
    assert!(
        err.contains(&format!("(pid {victim}, child) missed its")),
        "{err}"
    );
    assert!(err.contains(&format!("(pid {victim}) is gone")), "{err}");
    // a lost actor ends the run's reproducibility
    assert!(err.contains("no longer reproducible"), "{err}");
    assert_eq!(
        metrics_rows(&run).last().unwrap()[column(&run, "reproducible")],
        "0"
    );
    // the stopped process is gone, and every other actor of the run exited too
    assert!(!alive(victim), "the stopped actor {victim} is still there");
    for pid in p.actor_pids() {
        assert!(!alive(pid), "actor {pid} still running");
    }
    assert!(p.actor_pids().len() >= 3, "a replacement was started");
    assert_on_policy(&run);
}

#[test]
fn a_stopped_actor_started_by_hand_wakes_up_to_find_its_late_chunk_dropped() {
    // big shares, so that the actor is most likely collecting when it is stopped
    let (_dir, cfg, run) = fresh_run("stop-by-hand", 4000);
    let mut p = train(&cfg, &run, 1, 1000);
    p.until(T, || !metrics_rows(&run).is_empty());
    let name = learner::train::run_name(&run);
    let mut a = Proc::actor(&["run", "--run", &name, "--id", "9", "--seed", "99"]);
    let pid = a.child.id();
    let chunks = column(&run, "chunks");
    p.until(T, || {
        metrics_rows(&run).last().is_some_and(|r| r[chunks] == "2")
    });
    let late = format!("from lost actor 9 (pid {pid})");
    let lost = format!("(pid {pid}, started by hand) missed its");
    let err = stderr_of(&p);
    let mut dropped = false;
    // stopped while idle it has no chunk in hand: then try again
    for attempt in 1..=6 {
        let losses = err().matches(&lost).count();
        signal(pid, Signal::SIGSTOP);
        p.until(T, || err().matches(&lost).count() > losses);
        // its share went to the child; the run goes on without it
        let n = metrics_rows(&run).len();
        p.until(T, || metrics_rows(&run).len() > n);
        signal(pid, Signal::SIGCONT);
        if wait_for(Duration::from_secs(5), || err().contains(&late)) {
            eprintln!("late chunk dropped at attempt {attempt}");
            dropped = true;
            break;
        }
    }
    assert!(dropped, "no late chunk seen:\n{}", p.stderr_text());
    // it comes back and collects again with fresh weights
    let back = format!("(pid {pid}, started by hand) is back");
    p.until(T, || err().contains(&back));
    // the iteration that dropped it ends (the row before may show 2 chunks already: the
    // child's and the lost share asked of it), then one with both actors
    p.until(T, || last(&run, "stale_chunks_dropped") >= 1);
    let k = metrics_rows(&run).len();
    p.until(T, || {
        let rows = metrics_rows(&run);
        rows.len() > k && rows.last().is_some_and(|r| r[chunks] == "2")
    });
    let stale = last(&run, "stale_chunks_dropped");
    signal(p.child.id(), Signal::SIGTERM);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    assert!(stale >= 1, "stale_chunks_dropped {stale}");
    let s = p.summary();
    assert!(s["stale_chunks_dropped"].as_u64().unwrap() >= 1, "{s}");
    assert!(s["actors_lost"].as_u64().unwrap() >= 1, "{s}");
    assert_eq!(
        s["actors_killed"], 0,
        "a hand-started actor is not killed: {s}"
    );
    a.wait(Duration::from_secs(30));
    assert_on_policy(&run);
}

#[test]
fn a_second_learner_on_a_live_run_directory_is_refused() {
    let (_dir, cfg, run) = fresh_run("second-learner", 400);
    let mut p = train(&cfg, &run, 1, 1000);
    // checkpoints every 2 iterations: a resume would find one
    p.until(T, || metrics_rows(&run).len() >= 3);
    let holder = p.child.id();
    assert_eq!(lock_pid(&run), Some(holder));
    let t0 = Instant::now();
    let mut second = resume(&run, 1, 2000);
    assert_ne!(second.wait(Duration::from_secs(30)), 0);
    let took = t0.elapsed();
    let e = second.stderr_text();
    assert!(
        e.contains(&run.display().to_string()) && e.contains(&format!("pid {holder}")),
        "{e}"
    );
    assert!(e.contains("in use by another learner"), "{e}");
    assert!(took < Duration::from_secs(10), "refused after {took:?}");
    // it never started actors or wrote anything: the first learner goes on alone
    assert!(second.actor_pids().is_empty());
    let n = metrics_rows(&run).len();
    p.until(T, || metrics_rows(&run).len() >= n + 2);
    signal(p.child.id(), Signal::SIGTERM);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    let done = p.summary()["iterations"].as_u64().unwrap();
    assert_each_iteration_once(&run, done);
}

#[test]
fn kill_9_of_the_learner_then_a_resume_takes_the_lock() {
    let (_dir, cfg, run) = fresh_run("lock-kill9", 400);
    let mut p = train(&cfg, &run, 2, 1000);
    p.until(T, || metrics_rows(&run).len() >= 3);
    let old = p.child.id();
    assert_eq!(lock_pid(&run), Some(old));
    let orphans = p.actor_pids();
    signal(old, Signal::SIGKILL);
    p.wait(Duration::from_secs(10));
    // the lock file still names the dead holder, but the kernel released the lock
    assert_eq!(lock_pid(&run), Some(old));
    let mut r = resume(&run, 2, 8);
    let new = r.child.id();
    r.until(T, || lock_pid(&run) == Some(new));
    assert_eq!(r.wait(T), 0, "stderr:\n{}", r.stderr_text());
    assert_eq!(r.summary()["iterations"], 8);
    assert_each_iteration_once(&run, 8);
    // the killed learner's children got SIGTERM when it died
    assert!(
        wait_for(Duration::from_secs(15), || orphans
            .iter()
            .all(|&x| !alive(x))),
        "orphans still running: {orphans:?}"
    );
    assert_on_policy(&run);
}

/// A training checkpoint written with the real format (magic, version, length, CRC),
/// after `edit` changed its content.
fn crafted(path: &Path, edit: impl FnOnce(&mut learner::train::TrainCheckpoint)) {
    use common::config::Config;
    use common::policy_snapshot::PolicySnapshot;
    let cfg =
        Config::load(&common::config::workspace_root().join("configs/residual_trpo.toml")).unwrap();
    let l = learner::algo::Learner::new(&cfg);
    let mut ck = learner::train::TrainCheckpoint {
        policy: PolicySnapshot {
            config: cfg,
            iteration: 0,
            env_steps: 0,
            policy_params: l.state.policy_params.clone(),
            obs_norm: l.state.obs_norm.clone(),
        },
        learner: l.state,
        progress: Default::default(),
    };
    edit(&mut ck);
    common::checkpoint::save_atomic(path, &ck).unwrap();
}

#[test]
fn crafted_checkpoints_with_a_bad_config_or_wrong_lengths_are_refused() {
    let dir = temp_dir("crafted");
    type Edit = Box<dyn FnOnce(&mut learner::train::TrainCheckpoint)>;
    let cases: Vec<(&str, Edit, &str)> = vec![
        (
            "every0",
            Box::new(|c| c.policy.config.run.checkpoint_every = 0),
            "run.checkpoint_every",
        ),
        (
            "hidden0",
            Box::new(|c| c.policy.config.policy.hidden = vec![128, 0]),
            "policy.hidden",
        ),
        (
            "adam",
            Box::new(|c| {
                let mut other = c.policy.config.clone();
                other.value.hidden = vec![64, 64];
                c.learner.value_adam = learner::algo::Learner::new(&other).state.value_adam;
            }),
            "Adam moments",
        ),
        (
            "norm",
            Box::new(|c| {
                let mut other = c.policy.config.clone();
                other.policy.phase_in_state = true;
                let n = learner::algo::Learner::new(&other).state.obs_norm;
                c.policy.obs_norm = n.clone();
                c.learner.obs_norm = n;
            }),
            "observation normalizer",
        ),
        (
            "params",
            Box::new(|c| {
                c.policy.policy_params.truncate(100);
                c.learner.policy_params.truncate(100);
            }),
            "policy parameters",
        ),
    ];
    for (tag, edit, key) in cases {
        let run = dir.join(tag);
        std::fs::create_dir_all(&run).unwrap();
        let ck = run.join("checkpoint.ckpt");
        crafted(&ck, edit);
        let before = std::fs::read(&ck).unwrap();
        let mut p = Proc::learner(&["train", "--resume", "--run-dir", run.to_str().unwrap()]);
        assert_ne!(p.wait(T), 0, "{tag}");
        let e = p.stderr_text();
        assert!(
            e.contains("checkpoint.ckpt") && e.contains(key),
            "{tag}: {e}"
        );
        assert!(!e.contains("panicked"), "{tag}: {e}");
        assert!(p.actor_pids().is_empty(), "{tag}: actors started");
        assert_eq!(std::fs::read(&ck).unwrap(), before, "{tag}: file changed");
        // `actor eval` reads the policy part and refuses the same problems there
        if !matches!(tag, "adam") {
            let mut a = Proc::actor(&[
                "eval",
                "--checkpoint",
                ck.to_str().unwrap(),
                "--episodes",
                "1",
            ]);
            assert_ne!(a.wait(T), 0, "{tag}");
            let e = a.stderr_text();
            assert!(
                e.contains("checkpoint.ckpt") && e.contains(key),
                "{tag}: {e}"
            );
            assert!(!e.contains("panicked"), "{tag}: {e}");
        }
    }
}

#[test]
fn an_actor_binary_that_cannot_start_ends_the_run_with_the_cause() {
    // one that does not exist, and one that exits at once (before its first heartbeat)
    for (k, (bin, cause)) in [
        ("/nonexistent/actor", "No such file or directory"),
        (
            "/bin/false",
            "exited before its first heartbeat (exit status: 1)",
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let (_dir, cfg, run) = fresh_run(&format!("bad-actor-bin-{k}"), 400);
        let t0 = Instant::now();
        let mut p = Proc::learner(&[
            "train",
            "--config",
            cfg.to_str().unwrap(),
            "--actors",
            "2",
            "--iterations",
            "5",
            "--run-dir",
            run.to_str().unwrap(),
            "--actor-bin",
            bin,
        ]);
        let code = p.wait(Duration::from_secs(60));
        let took = t0.elapsed();
        let e = p.stderr_text();
        assert_ne!(code, 0, "{e}");
        let last = e.lines().last().unwrap_or_default();
        assert!(
            last.contains("cannot start actors: 5 consecutive starts failed")
                && last.contains(bin)
                && last.contains(cause),
            "{e}"
        );
        // retried after 0.1, 0.2, 0.4 and 0.8 s, not in a loop
        assert_eq!(e.matches("; next start in").count(), 4, "{e}");
        assert!(took >= Duration::from_millis(1500), "{took:?}");
        assert!(took < Duration::from_secs(30), "{took:?}");
        assert!(metrics_rows(&run).is_empty());
        assert!(!e.contains("panicked"), "{e}");
    }
}

/// A simulation that blows up (gravity 1e9: every episode diverges at once) is counted in
/// metrics.csv, warned about, and stops the run with a clear message after a few batches,
/// while the actors' logs stay small.
#[test]
fn a_diverging_simulation_is_counted_and_stops_the_run() {
    let (_dir, cfg, run) = fresh_run("diverge", 200);
    edit_config(&cfg, |doc| doc["sim"]["gravity"] = toml_edit::value(1e9));
    let mut p = train(&cfg, &run, 2, 50);
    assert_eq!(p.wait(T), 1, "stderr:\n{}", p.stderr_text());
    let err = p.stderr_text();
    assert!(
        err.contains("every episode of the last 3 batches ended in a diverged simulation"),
        "{err}"
    );
    assert!(err.contains("ended in a diverged simulation"), "{err}");
    let rows = metrics_rows(&run);
    assert_eq!(rows.len(), 3, "{rows:?}");
    let col = column(&run, "diverged_episodes");
    assert!(
        rows.iter().all(|r| r[col].parse::<u64>().unwrap() > 0),
        "{rows:?}"
    );
    // 600 diverged episodes or more, but a few lines of log per actor
    for log in std::fs::read_dir(run.join("logs")).unwrap() {
        let text = std::fs::read_to_string(log.unwrap().path()).unwrap();
        let lines = text.matches("simulation diverged").count();
        assert!((1..=4).contains(&lines), "{lines} lines:\n{text}");
        // MuJoCo's own warnings too
        assert!(text.lines().count() <= 12, "{text}");
    }
}

/// `learner train` of `cfg` in `run` with one actor and these extra arguments.
fn train_with(cfg: &Path, run: &Path, extra: &[&str]) -> Proc {
    let mut a = vec![
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--actors",
        "1",
        "--run-dir",
        run.to_str().unwrap(),
    ];
    a.extend(extra);
    Proc::learner(&a)
}

/// Refused quickly with rc ≠ 0, no panic and no actor started; the stderr.
fn refused_at_once(p: &mut Proc) -> String {
    let t0 = Instant::now();
    let code = p.wait(Duration::from_secs(15));
    let e = p.stderr_text();
    assert_ne!(code, 0, "{e}");
    assert!(t0.elapsed() < Duration::from_secs(10), "{:?}", t0.elapsed());
    assert!(
        !e.contains("panicked") && !e.contains("started actor"),
        "{e}"
    );
    e
}

#[test]
fn zero_iterations_are_refused_before_anything_starts() {
    let (_dir, cfg, run) = fresh_run("zero-iterations", 400);
    let e = refused_at_once(&mut train_with(&cfg, &run, &["--iterations", "0"]));
    assert!(
        e.contains("--iterations") && e.contains("at least 1"),
        "{e}"
    );
    assert!(!run.exists(), "nothing is written");
}

#[test]
fn a_run_dir_that_is_a_file_is_named_as_such() {
    let (_dir, cfg, run) = fresh_run("run-dir-file", 400);
    std::fs::write(&run, b"not a directory").unwrap();
    let e = refused_at_once(&mut train_with(&cfg, &run, &["--iterations", "1"]));
    assert!(
        e.contains(&format!(
            "--run-dir {} is a file, not a directory",
            run.display()
        )),
        "{e}"
    );
    assert!(!e.contains("os error"), "{e}");
    assert_eq!(std::fs::read(&run).unwrap(), b"not a directory");
}

#[test]
fn a_missing_model_file_is_refused_before_any_actor_starts() {
    let (_dir, cfg, run) = fresh_run("missing-model", 400);
    edit_config(&cfg, |doc| {
        doc["sim"]["model"] = toml_edit::value("assets/go1/no_such_scene.xml");
    });
    let e = refused_at_once(&mut train_with(&cfg, &run, &["--iterations", "1"]));
    assert!(
        e.contains("sim.model") && e.contains("no_such_scene.xml") && e.contains("small.toml"),
        "{e}"
    );
}

#[test]
fn a_fifo_or_a_device_as_checkpoint_is_refused_at_once() {
    let dir = temp_dir("not-a-file");
    let fifo = dir.join("fifo.ckpt");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success());
    let out = dir.join("export");
    // the FIFO first: without the check it waits for a writer forever; /dev/zero would
    // grow the reader's memory without bound
    for (file, kind) in [
        (fifo.to_str().unwrap(), "FIFO"),
        ("/dev/zero", "character device"),
    ] {
        for mut p in [
            Proc::actor(&["eval", "--checkpoint", file, "--episodes", "1"]),
            Proc::learner(&[
                "export",
                "--checkpoint",
                file,
                "--out",
                out.to_str().unwrap(),
            ]),
        ] {
            let e = refused_at_once(&mut p);
            assert!(
                e.contains(file) && e.contains("not a regular file") && e.contains(kind),
                "{e}"
            );
        }
    }
    assert!(!out.join("policy.onnx").exists());
}

#[test]
fn a_temporary_file_of_a_checkpoint_write_killed_midway_is_removed_on_start() {
    let (_dir, cfg, run) = fresh_run("stale-tmp", 200);
    std::fs::create_dir_all(&run).unwrap();
    // the pid of a process that has exited, as a learner killed mid-write leaves it
    let mut gone = std::process::Command::new("true").spawn().unwrap();
    let pid = gone.id();
    gone.wait().unwrap();
    let stale = run.join(format!(".checkpoint.ckpt.tmp.{pid}"));
    std::fs::write(&stale, vec![0u8; 4096]).unwrap();
    let mut p = train_with(&cfg, &run, &["--iterations", "1"]);
    assert_eq!(p.wait(T), 0, "{}", p.stderr_text());
    assert!(!stale.exists(), "{}", p.stderr_text());
    assert!(
        p.stderr_text().contains("never finished"),
        "{}",
        p.stderr_text()
    );
    let left: Vec<_> = std::fs::read_dir(&run)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp."))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

// ---- a hostile local user (issue 22): poisoned configs, planted files, open permissions ----

#[test]
fn a_hand_started_actor_of_a_swapped_config_is_refused_and_counted() {
    let (dir, cfg, run) = fresh_run("swapped-config", 400);
    let mut p = train(&cfg, &run, 1, 1000);
    p.until(T, || !metrics_rows(&run).is_empty());
    // the same config but a reward that would poison the run (mean_return 210 -> 186874
    // when such chunks were accepted)
    let swapped = dir.join("swapped.toml");
    std::fs::copy(&cfg, &swapped).unwrap();
    edit_config(&swapped, |doc| {
        doc["reward"]["alive_bonus"] = toml_edit::value(500.0);
    });
    let name = learner::train::run_name(&run);
    let mut a = Proc::actor(&[
        "run",
        "--run",
        &name,
        "--id",
        "9",
        "--seed",
        "99",
        "--config",
        swapped.to_str().unwrap(),
    ]);
    p.until(T, || last(&run, "foreign_config_chunks") >= 1);
    let n = metrics_rows(&run).len();
    p.until(T, || metrics_rows(&run).len() >= n + 3);
    signal(a.child.id(), Signal::SIGTERM);
    a.wait(Duration::from_secs(30));
    signal(p.child.id(), Signal::SIGTERM);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    let e = p.stderr_text();
    assert!(
        e.contains("refused a chunk from actor 9") && e.contains("another config"),
        "{e}"
    );
    // warned of for the first 3 only, and dropped for good: its share was asked of the
    // child at once, not after the 10 s stall top-up
    assert!(
        e.matches("refused a chunk from actor 9").count() <= 3,
        "{e}"
    );
    assert!(
        e.contains("runs another config: no longer counted on"),
        "{e}"
    );
    assert!(!e.contains("stopped growing"), "{e}");
    let collect = column(&run, "collect_s");
    for r in &metrics_rows(&run)[n - 1..] {
        let s: f64 = r[collect].parse().unwrap();
        assert!(s < 8.0, "a collection took {s} s");
    }
    let s = p.summary();
    let foreign = s["foreign_config_chunks"].as_u64().unwrap();
    assert!(foreign >= 1, "{s}");
    assert!(
        s["malformed_chunks_dropped"].as_u64().unwrap() >= foreign,
        "{s}"
    );
    // none of its steps reached the batches: no return near 500 per step
    let ret = column(&run, "mean_return");
    for r in metrics_rows(&run) {
        let v: f64 = r[ret].parse().unwrap_or(0.0);
        assert!(v < 5000.0, "a poisoned mean_return {v}");
    }
    assert_on_policy(&run);
}

/// Mode bits of `p`, links not followed.
fn mode_of(p: &Path) -> u32 {
    use std::os::unix::fs::PermissionsExt;
    std::fs::symlink_metadata(p).unwrap().permissions().mode() & 0o777
}

#[test]
fn every_file_and_directory_of_a_run_is_its_owners_alone() {
    let (_dir, cfg, run) = fresh_run("private-run", 400);
    // a run directory made by hand with the usual umask, and a file of an older build
    std::fs::create_dir(&run).unwrap();
    std::fs::write(run.join("notes.txt"), "mine").unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&run, std::fs::Permissions::from_mode(0o755)).unwrap();
    std::fs::set_permissions(
        run.join("notes.txt"),
        std::fs::Permissions::from_mode(0o644),
    )
    .unwrap();
    let mut p = train(&cfg, &run, 1, 3);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    let mut files = 0;
    let mut todo = vec![run.clone()];
    while let Some(d) = todo.pop() {
        assert_eq!(mode_of(&d), 0o700, "{}", d.display());
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let path = e.path();
            if path.is_dir() {
                todo.push(path);
            } else {
                let m = mode_of(&path);
                assert_eq!(m & 0o077, 0, "{} has mode {m:o}", path.display());
                files += 1;
            }
        }
    }
    // checkpoint, config, lock, metrics, notes, TensorBoard events and an actor log
    assert!(files >= 7, "{files} files");
    for f in [
        "checkpoint.ckpt",
        "metrics.csv",
        "learner.lock",
        "config.toml",
    ] {
        assert_eq!(mode_of(&run.join(f)), 0o600, "{f}");
    }
}

#[test]
fn a_link_planted_at_the_published_config_is_not_followed() {
    let (dir, cfg, run) = fresh_run("planted-link", 400);
    std::fs::create_dir(&run).unwrap();
    let name = learner::train::run_name(&run);
    // a file the learner must never write (root-only in the probe)
    let victim = dir.join("victim");
    std::fs::write(&victim, "precious").unwrap();
    let shared = common::config::run_config_path(&name);
    let parent = shared.parent().unwrap();
    {
        use std::os::unix::fs::DirBuilderExt;
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(parent)
            .unwrap();
    }
    std::os::unix::fs::symlink(&victim, &shared).unwrap();
    let mut p = train(&cfg, &run, 1, 1000);
    p.until(T, || !metrics_rows(&run).is_empty());
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
    // the learner's own file, private, in its place
    let meta = std::fs::symlink_metadata(&shared).unwrap();
    assert!(meta.is_file(), "{} is no regular file", shared.display());
    assert_eq!(mode_of(&shared), 0o600);
    assert!(
        std::fs::read_to_string(&shared)
            .unwrap()
            .contains("alive_bonus")
    );
    signal(p.child.id(), Signal::SIGTERM);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
    assert!(!shared.exists(), "the published config outlived its run");
}

#[test]
fn a_private_directory_planted_by_another_user_is_refused() {
    let (dir, cfg, run) = fresh_run("planted-dir", 400);
    // what another user could make on a fresh /tmp: this user's directory, theirs and open
    let tmp = dir.join("tmp");
    std::fs::create_dir(&tmp).unwrap();
    let uid = common::private::euid();
    let planted = tmp.join(format!("go1trpo-{uid}"));
    std::fs::create_dir(&planted).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&planted, std::fs::Permissions::from_mode(0o777)).unwrap();
    if std::os::unix::fs::chown(&planted, Some(65534), None).is_err() {
        eprintln!("skipped: only root can give a directory to another user");
        return;
    }
    let cfg_s = cfg.to_str().unwrap();
    let run_s = run.to_str().unwrap();
    let args = [
        "train",
        "--config",
        cfg_s,
        "--actors",
        "1",
        "--iterations",
        "2",
        "--run-dir",
        run_s,
    ];
    let mut p = Proc::spawn_env(&bin("learner"), &args, &[("TMPDIR", &tmp)]);
    assert_eq!(p.wait(T), 1, "stderr:\n{}", p.stderr_text());
    let e = p.stderr_text();
    assert!(
        e.contains(&planted.display().to_string()) && e.contains("belongs to uid 65534"),
        "{e}"
    );
    assert!(p.actor_pids().is_empty(), "{e}");
    // nothing was written through it
    assert_eq!(std::fs::read_dir(&planted).unwrap().count(), 0);
}

#[test]
fn a_double_sigint_exits_at_once_and_takes_the_runs_shared_memory_along() {
    let (_dir, cfg, run) = fresh_run("double-sigint", 400);
    let mut p = train(&cfg, &run, 2, 1000);
    p.until(T, || !metrics_rows(&run).is_empty());
    let name = learner::train::run_name(&run);
    let before = shm_files_of(&name).len();
    assert!(before > 1, "no shared memory of the run found");
    let pid = p.child.id();
    signal(pid, Signal::SIGINT);
    std::thread::sleep(Duration::from_millis(50));
    signal(pid, Signal::SIGINT);
    assert_eq!(p.wait(T), 130, "stderr:\n{}", p.stderr_text());
    assert!(p.stderr_text().contains("second signal"));
    // at once: the learner's files, the actors' too, the run's iceoryx2 root and the
    // published config
    assert_eq!(shm_files_of(&name), vec![], "left behind (of {before})");
    let root = common::transport::iceoryx2_root(&name).unwrap();
    assert_eq!(files_under(&root), Vec::<PathBuf>::new());
    assert!(!common::config::run_config_path(&name).exists());
    // its actors find the learner gone and exit, leaving nothing either
    let pids = p.actor_pids();
    assert!(
        wait_for(Duration::from_secs(30), || pids.iter().all(|&a| !alive(a))),
        "actors still running: {pids:?}"
    );
    assert_eq!(shm_files_of(&name), vec![]);
    assert_eq!(files_under(&root), Vec::<PathBuf>::new());
}

/// Every entry under `dir` that is not a directory (nothing when `dir` is missing): an
/// exiting actor may leave iceoryx2's empty directories, which the next learner start
/// removes once they are a minute old.
fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                todo.push(e.path());
            } else {
                out.push(e.path());
            }
        }
    }
    out
}

#[test]
fn a_learner_start_removes_what_a_killed_run_left_in_shared_memory() {
    let (_dir, cfg, run) = fresh_run("killed-run", 400);
    let mut p = train(&cfg, &run, 2, 1000);
    p.until(T, || !metrics_rows(&run).is_empty());
    let name = learner::train::run_name(&run);
    assert!(shm_files_of(&name).len() > 1, "no shared memory of the run");
    // the whole run dies at once: the learner and its actors
    let pids = p.actor_pids();
    signal(p.child.id(), Signal::SIGKILL);
    for &a in &pids {
        signal(a, Signal::SIGKILL);
    }
    p.wait(T);
    assert!(wait_for(Duration::from_secs(10), || pids
        .iter()
        .all(|&a| !alive(a))));
    // a new learner, of another run directory
    let other = run.with_file_name("other");
    let mut q = train(&cfg, &other, 1, 1);
    assert_eq!(q.wait(T), 0, "stderr:\n{}", q.stderr_text());
    assert_eq!(
        shm_files_of(&name),
        vec![],
        "the killed run's files are left"
    );
    assert!(!common::transport::iceoryx2_root(&name).unwrap().exists());
}
