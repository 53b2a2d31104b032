//! System test of many actors: 64 children and one actor started by hand on a run of
//! 800-step batches. In its own test binary, so that its 65 processes do not starve the
//! timing-sensitive tests of `system.rs` and `faults.rs` running beside it.
#![forbid(unsafe_code)]

use std::time::Duration;
use system_tests::*;

const T: Duration = Duration::from_secs(180);

/// Every row of metrics.csv: no chunk or heartbeat lost, and on-policy to rounding.
fn assert_nothing_lost_and_exactly_on_policy(run: &std::path::Path) {
    let (gap, chunks, beats) = (
        column(run, "logp_gap"),
        column(run, "chunks_lost"),
        column(run, "heartbeats_lost"),
    );
    for r in metrics_rows(run) {
        let g: f64 = r[gap].parse().unwrap();
        assert!(g <= 1e-12, "iteration {}: log-prob gap {g}", r[0]);
        assert_eq!((r[chunks].as_str(), r[beats].as_str()), ("0", "0"), "{r:?}");
    }
}

#[test]
fn sixty_four_actors_and_one_started_by_hand_train_without_losses() {
    let (_dir, cfg, run) = fresh_run("sixty-four", 800);
    let t0 = std::time::Instant::now();
    let mut p = Proc::learner(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--actors",
        "64",
        "--run-dir",
        run.to_str().unwrap(),
    ]);
    // children start a few at a time: all 64 up, training meanwhile
    let lines = p.stderr.clone();
    let started = move || {
        lines
            .lock()
            .unwrap()
            .iter()
            .filter(|l| l.contains("started actor"))
            .count()
    };
    p.until(T, || started() >= 64 && !metrics_rows(&run).is_empty());
    let name = learner::train::run_name(&run);
    let mut a = Proc::actor(&["run", "--run", &name, "--id", "1000", "--seed", "99"]);
    let pid = a.child.id();
    let lines = p.stderr.clone();
    let err = move || lines.lock().unwrap().join("\n");
    let joined = format!("actor 1000 (pid {pid}, started by hand) joined");
    p.until(T, || err().contains(&joined));
    // 25 shares of 32 steps per batch go round 65 actors: the hand-started one has its
    // turn within three batches; it stays counted on all along
    let n = metrics_rows(&run).len();
    p.until(T, || metrics_rows(&run).len() >= n + 4);
    assert!(alive(pid), "the hand-started actor exited");
    signal(p.child.id(), Signal::SIGTERM);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    eprintln!("64 actors: {:?} in all", t0.elapsed());
    let s = p.summary();
    let e = p.stderr_text();
    assert!(
        !e.contains(&format!("(pid {pid}, started by hand) missed")),
        "{e}"
    );
    assert_eq!(s["actors_lost"], 0, "{s}");
    assert_eq!(s["actor_restarts"], 0, "{s}");
    let done = s["iterations"].as_u64().unwrap();
    assert!(done >= 5, "{s}");
    assert_eq!(metrics_rows(&run).len() as u64, done);
    assert_eq!(p.actor_pids().len(), 64);
    assert_nothing_lost_and_exactly_on_policy(&run);
    // it learns from the learner's stop flag that the run is over
    a.wait(Duration::from_secs(30));
    assert!(
        a.stderr_text().contains("LearnerStopped"),
        "{}",
        a.stderr_text()
    );
}
