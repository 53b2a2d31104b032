//! System tests: the real `learner` and `actor` binaries, several processes, signals,
//! crashes, resumes, corrupt inputs and a foreign process sending malformed chunks.
#![forbid(unsafe_code)]

use common::msg::ChunkLayout;
use common::transport::ActorPorts;
use std::time::Duration;
use system_tests::*;

mod tb_check;

const T: Duration = Duration::from_secs(120);

#[test]
fn short_run_writes_metrics_and_a_checkpoint() {
    let (_dir, cfg, run) = fresh_run("short", 400);
    let mut p = train(&cfg, &run, 2, 3);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    let s = p.summary();
    assert_eq!(s["iterations"], 3);
    assert_eq!(s["env_steps"].as_u64().unwrap(), 3 * 400);
    let rows = metrics_rows(&run);
    assert_eq!(rows.len(), 3);
    assert!(run.join("checkpoint.ckpt").exists());
    // every actor of the run has exited
    for pid in p.actor_pids() {
        assert!(!alive(pid), "actor {pid} still running");
    }
    // the chunks used were collected with the learner's current parameters
    assert_on_policy(&run);
}

#[test]
fn per_step_normalizer_statistics_are_replayed_exactly_by_the_learner() {
    // obs_norm.update = "per_step": each actor's copy of the statistics takes in every
    // observation; the learner's replay must give the very log-probabilities the actors got
    let (_dir, cfg, run) = fresh_run("per-step", 400);
    // (the shipped configs use it)
    let text = std::fs::read_to_string(&cfg).unwrap();
    assert!(text.contains("update = \"per_step\""), "{text}");
    let mut p = train(&cfg, &run, 2, 3);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    assert_eq!(metrics_rows(&run).len(), 3);
    assert_logp_gap_below(&run, 1e-12);
}

#[test]
fn two_envs_per_actor_give_segmented_chunks_the_learner_takes_on_policy() {
    // actor.envs = 2: each actor steps two environments and sends one chunk of two
    // segments per version; the batch is complete, nothing is dropped, and the learner's
    // replay of each segment gives the actors' log-probabilities
    let (_dir, cfg, run) = fresh_run("envs2", 400);
    edit_config(&cfg, |doc| {
        doc["actor"] = toml_edit::table();
        doc["actor"]["envs"] = toml_edit::value(2);
    });
    let mut p = train(&cfg, &run, 2, 4);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    let s = p.summary();
    assert_eq!(s["iterations"], 4);
    assert_eq!(s["env_steps"].as_u64().unwrap(), 4 * 400);
    assert_eq!(s["malformed_chunks_dropped"], 0, "{s}");
    let published = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(published.contains("envs = 2"), "{published}");
    assert_eq!(metrics_rows(&run).len(), 4);
    assert_logp_gap_below(&run, 1e-12);
}

/// The cells of every metrics.csv row of `run` but its times, by column name.
fn rows_without_times(run: &std::path::Path) -> Vec<Vec<(String, String)>> {
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let names: Vec<String> = text
        .lines()
        .next()
        .unwrap()
        .split(',')
        .map(String::from)
        .collect();
    let times = ["wall_time_s", "steps_per_sec", "collect_s", "update_s"];
    metrics_rows(run)
        .into_iter()
        .map(|r| {
            names
                .iter()
                .cloned()
                .zip(r)
                .filter(|(n, _)| !times.contains(&n.as_str()))
                .collect()
        })
        .collect()
}

#[test]
fn two_runs_of_one_seed_with_two_actors_are_identical() {
    // the two actors' chunks arrive in any order; the batch is put in actor order
    let (dir, cfg, _) = fresh_run("same-seed", 400);
    let runs: Vec<_> = ["a", "b"].iter().map(|k| dir.join(k)).collect();
    for run in &runs {
        let mut p = Proc::learner(&[
            "train",
            "--config",
            cfg.to_str().unwrap(),
            "--actors",
            "2",
            "--iterations",
            "15",
            "--seed",
            "5",
            "--threads",
            "1",
            "--run-dir",
            run.to_str().unwrap(),
        ]);
        assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
        assert!(!p.stderr_text().contains("no longer reproducible"));
    }
    let (a, b) = (rows_without_times(&runs[0]), rows_without_times(&runs[1]));
    assert_eq!(a.len(), 15);
    for col in ["mean_return", "kl", "entropy", "value_loss"] {
        let of = |rows: &[Vec<(String, String)>]| -> Vec<String> {
            rows.iter()
                .map(|r| r.iter().find(|(n, _)| n == col).unwrap().1.clone())
                .collect()
        };
        assert_eq!(of(&a), of(&b), "{col}");
    }
    // and every other column but the times, the reproducible flag 1 throughout
    assert_eq!(a, b);
    assert!(
        a.iter()
            .all(|r| r.contains(&("reproducible".into(), "1".into()))),
        "{a:?}"
    );
}

#[test]
fn kill_9_of_an_actor_never_stops_the_run() {
    let (_dir, cfg, run) = fresh_run("kill-actor", 400);
    let iterations = 25;
    let mut p = train(&cfg, &run, 2, iterations);
    p.until(T, || metrics_rows(&run).len() >= 3);
    let victim = p.actor_pids()[0];
    signal(victim, Signal::SIGKILL);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    let s = p.summary();
    assert_eq!(s["iterations"], iterations);
    assert!(s["actor_restarts"].as_u64().unwrap() >= 1, "{s}");
    let err = p.stderr_text();
    assert!(err.contains(&format!("(pid {victim}) died")), "{err}");
    // a replaced actor ends the run's reproducibility: said once, and in metrics.csv
    assert_eq!(err.matches("no longer reproducible").count(), 1, "{err}");
    let repro = column(&run, "reproducible");
    assert_eq!(metrics_rows(&run)[0][repro], "1");
    assert_eq!(metrics_rows(&run).last().unwrap()[repro], "0");
    // a replacement appeared: three actors were started in all
    assert!(p.actor_pids().len() >= 3, "{:?}", p.actor_pids());
    assert_eq!(metrics_rows(&run).len(), iterations);
    // the dead child's share was asked of the others at once, not after the 10-s stall
    // top-up, and its last heartbeat did not register it as an actor started by hand
    let collect = column(&run, "collect_s");
    let slowest = metrics_rows(&run)
        .iter()
        .map(|r| r[collect].parse::<f64>().unwrap())
        .fold(0.0, f64::max);
    assert!(slowest < 8.0, "a collection took {slowest} s:\n{err}");
    assert!(!err.contains("started by hand) joined"), "{err}");
    assert!(!err.contains("were asked again"), "{err}");
    // no iteration used a chunk of another policy version
    assert_on_policy(&run);
}

#[test]
fn sigterm_checkpoints_and_resume_continues_the_count() {
    let (_dir, cfg, run) = fresh_run("sigterm", 400);
    let mut p = train(&cfg, &run, 2, 1000);
    p.until(T, || metrics_rows(&run).len() >= 3);
    signal(p.child.id(), Signal::SIGTERM);
    assert_eq!(
        p.wait(Duration::from_secs(20)),
        0,
        "stderr:\n{}",
        p.stderr_text()
    );
    let s = p.summary();
    assert_eq!(s["interrupted"], true);
    let done = s["iterations"].as_u64().unwrap();
    assert!(done >= 3);
    for pid in p.actor_pids() {
        assert!(!alive(pid), "actor {pid} left running");
    }
    // the checkpoint holds the count; resume continues from it
    let target = done + 2;
    let mut r = resume(&run, 2, target);
    assert_eq!(r.wait(T), 0, "stderr:\n{}", r.stderr_text());
    let s2 = r.summary();
    assert_eq!(s2["iterations"].as_u64().unwrap(), target);
    assert_eq!(s2["env_steps"].as_u64().unwrap(), target * 400);
    assert_each_iteration_once(&run, target);
    // TensorBoard: the resumed run appended to the same event file
    let tb = tb_check::assert_tensorboard_matches_metrics(&run);
    tb_check::assert_flipped_byte_is_detected(&tb);
}

#[test]
fn sighup_checkpoints_like_sigterm_and_the_run_resumes() {
    let (_dir, cfg, run) = fresh_run("sighup", 200);
    let mut p = train(&cfg, &run, 1, 1000);
    p.until(T, || metrics_rows(&run).len() >= 2);
    signal(p.child.id(), Signal::SIGHUP);
    assert_eq!(
        p.wait(Duration::from_secs(20)),
        0,
        "stderr:\n{}",
        p.stderr_text()
    );
    let s = p.summary();
    assert_eq!(s["interrupted"], true);
    let done = s["iterations"].as_u64().unwrap();
    assert!(run.join("checkpoint.ckpt").exists());
    for pid in p.actor_pids() {
        assert!(!alive(pid), "actor {pid} left running");
    }
    let mut r = resume(&run, 1, done + 1);
    assert_eq!(r.wait(T), 0, "stderr:\n{}", r.stderr_text());
    assert_eq!(r.summary()["iterations"].as_u64().unwrap(), done + 1);
    assert_each_iteration_once(&run, done + 1);
}

#[test]
fn kill_9_of_the_learner_then_resume_starts_cleanly() {
    let (_dir, cfg, run) = fresh_run("kill-learner", 400);
    let mut p = train(&cfg, &run, 2, 1000);
    // checkpoints are written every 2 iterations in the small config
    p.until(T, || metrics_rows(&run).len() >= 5);
    let orphans = p.actor_pids();
    signal(p.child.id(), Signal::SIGKILL);
    p.wait(Duration::from_secs(10));
    let mut r = resume(&run, 2, 8);
    assert_eq!(r.wait(T), 0, "stderr:\n{}", r.stderr_text());
    let s = r.summary();
    assert_eq!(s["iterations"], 8);
    // rows and events past the checkpoint were dropped on resume, in both files alike
    tb_check::assert_tensorboard_matches_metrics(&run);
    // the orphaned actors of the killed learner notice that it is gone and exit
    assert!(
        wait_for(Duration::from_secs(30), || orphans
            .iter()
            .all(|&p| !alive(p))),
        "orphaned actors still running: {orphans:?}"
    );
}

#[test]
fn corrupt_checkpoint_and_bad_config_are_refused() {
    let dir = temp_dir("refuse");
    // a config with a bad value
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[trpo]\nmax_kl = -1.0\n").unwrap();
    let mut p = Proc::learner(&[
        "train",
        "--config",
        bad.to_str().unwrap(),
        "--run-dir",
        dir.join("r0").to_str().unwrap(),
    ]);
    assert_ne!(p.wait(T), 0);
    let e = p.stderr_text();
    assert!(e.contains("bad.toml") && e.contains("trpo.max_kl"), "{e}");
    assert!(!dir.join("r0/checkpoint.ckpt").exists());
    // a corrupt checkpoint
    let run = dir.join("r1");
    std::fs::create_dir_all(&run).unwrap();
    let ck = run.join("checkpoint.ckpt");
    std::fs::write(&ck, b"GO1TRPO\0 this is not a checkpoint").unwrap();
    let mut p = Proc::learner(&["train", "--resume", "--run-dir", run.to_str().unwrap()]);
    assert_ne!(p.wait(T), 0);
    let e = p.stderr_text();
    assert!(e.contains("checkpoint.ckpt"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    // the refused file is left as it was
    assert_eq!(
        std::fs::read(&ck).unwrap(),
        b"GO1TRPO\0 this is not a checkpoint"
    );
    // the actor refuses the same file
    let mut a = Proc::actor(&[
        "eval",
        "--checkpoint",
        ck.to_str().unwrap(),
        "--episodes",
        "1",
    ]);
    assert_ne!(a.wait(T), 0);
    assert!(
        a.stderr_text().contains("checkpoint.ckpt"),
        "{}",
        a.stderr_text()
    );
}

#[test]
fn malformed_chunks_from_a_foreign_process_are_dropped_and_counted() {
    let (_dir, cfg_path, run) = fresh_run("malformed", 400);
    let mut p = train(&cfg_path, &run, 1, 1000);
    p.until(T, || !metrics_rows(&run).is_empty());
    // this test process joins the run as a foreign actor and sends bad chunks
    let name = learner::train::run_name(&run);
    let layout = ChunkLayout {
        steps: 400,
        obs_dim: 34,
        act_dim: 12,
    };
    // (with the run's config digest: chunks of another config are another test's)
    let digest = common::config::Config::load(&cfg_path)
        .unwrap()
        .chunk_digest();
    let mut ports = ActorPorts::open(&name, 77, layout, digest).unwrap();
    let w = ports
        .wait_weights(None, Duration::from_secs(10))
        .unwrap()
        .expect("weights");
    let version = w.version();
    // NaN in the rewards, with the newest version so that only the NaN is wrong
    let newest = ports.latest_weights().unwrap().unwrap().version();
    let mut c = ports.loan_chunk(10).unwrap();
    c.header_mut().policy_version = newest;
    c.blocks_mut().rewards[3] = f64::NAN;
    ports.send_chunk(c).unwrap();
    // wrong sizes: header claims another obs_dim
    let mut c = ports.loan_chunk(10).unwrap();
    c.header_mut().policy_version = version;
    c.header_mut().obs_dim = 35;
    ports.send_chunk(c).unwrap();
    // a far-future version
    let mut c = ports.loan_chunk(10).unwrap();
    c.header_mut().policy_version = version + 1_000_000;
    ports.send_chunk(c).unwrap();
    // an old version
    let mut c = ports.loan_chunk(10).unwrap();
    c.header_mut().policy_version = 0;
    ports.send_chunk(c).unwrap();
    // two segments in the body, one in the header
    let mut c = ports.loan_chunk(10).unwrap();
    c.header_mut().policy_version = newest;
    c.blocks_mut().segment_end[4] = 1.0;
    ports.send_chunk(c).unwrap();
    // (the samples live in this publisher's memory: keep it until they are read)
    // the learner counts them in its metrics and keeps training
    let (mal, stale) = (
        column(&run, "malformed_chunks_dropped"),
        column(&run, "stale_chunks_dropped"),
    );
    // (the NaN chunk counts as stale instead if the learner moved on in between)
    let counted = |r: &Vec<String>| {
        let (m, s) = (
            r[mal].parse::<u64>().unwrap(),
            r[stale].parse::<u64>().unwrap(),
        );
        m >= 2 && s >= 1 && m + s >= 5
    };
    p.until(T, || metrics_rows(&run).last().is_some_and(counted));
    let before = metrics_rows(&run).len();
    p.until(T, || metrics_rows(&run).len() >= before + 3);
    drop(ports);
    signal(p.child.id(), Signal::SIGTERM);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    let s = p.summary();
    let (m, st) = (
        s["malformed_chunks_dropped"].as_u64().unwrap(),
        s["stale_chunks_dropped"].as_u64().unwrap(),
    );
    assert!(m >= 2 && st >= 1 && m + st >= 5, "{s}");
    assert_on_policy(&run);
}

#[test]
fn shared_memory_segments_are_owner_only() {
    let (_dir, cfg, run) = fresh_run("perm", 400);
    let mut p = train(&cfg, &run, 1, 200);
    p.until(T, || !metrics_rows(&run).is_empty());
    use std::os::unix::fs::PermissionsExt;
    let name = learner::train::run_name(&run);
    let mut checked = 0;
    let mut counter = false;
    for (path, mode) in shm_files_of(&name) {
        // iceoryx2 0.10's node counter too (created 0666 by the library, then closed by
        // the learner: another user could truncate it and hang every new node)
        assert_eq!(mode & 0o077, 0, "{} has mode {mode:o}", path.display());
        counter |= path.to_string_lossy().ends_with(".global_mgmt");
        checked += 1;
    }
    assert!(
        checked > 1 && counter,
        "no iceoryx2 segments of the run found"
    );
    // the run's iceoryx2 root (node files, event sockets) is in a private directory
    let root = common::transport::iceoryx2_root(&name).unwrap();
    for d in [root.parent().unwrap().parent().unwrap(), root.as_path()] {
        let mode = std::fs::symlink_metadata(d).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700, "{} has mode {mode:o}", d.display());
    }
    signal(p.child.id(), Signal::SIGTERM);
    assert_eq!(p.wait(Duration::from_secs(20)), 0);
}

#[test]
fn a_second_signal_exits_at_once() {
    let (_dir, cfg, run) = fresh_run("second-signal", 400);
    let mut p = train(&cfg, &run, 1, 1000);
    p.until(T, || !metrics_rows(&run).is_empty());
    signal(p.child.id(), Signal::SIGINT);
    // (two signals sent back to back could merge into one pending signal)
    std::thread::sleep(Duration::from_millis(10));
    signal(p.child.id(), Signal::SIGINT);
    let code = p.wait(Duration::from_secs(10));
    assert_eq!(code, 130, "stderr:\n{}", p.stderr_text());
    // its actors notice that the learner is gone and exit by themselves
    let pids = p.actor_pids();
    assert!(
        wait_for(Duration::from_secs(30), || pids.iter().all(|&x| !alive(x))),
        "actors still running: {pids:?}"
    );
}

#[test]
fn an_actor_started_by_hand_joins_and_its_loss_is_covered() {
    let (_dir, cfg, run) = fresh_run("by-hand", 400);
    let mut p = train(&cfg, &run, 1, 1000);
    p.until(T, || metrics_rows(&run).len() >= 2);
    let name = learner::train::run_name(&run);
    // no --config: the actor reads the config the learner published for the run
    let mut a = Proc::actor(&["run", "--run", &name, "--id", "9", "--seed", "99"]);
    let chunks = column(&run, "chunks");
    // the batch is now split over two actors
    p.until(T, || {
        metrics_rows(&run).last().is_some_and(|r| r[chunks] == "2")
    });
    signal(a.child.id(), Signal::SIGKILL);
    a.wait(Duration::from_secs(10));
    // the learner notices the silence (missed heartbeats or, on a loaded machine, its
    // share's deadline, whichever comes first), asks the others for the missing share,
    // and keeps training
    let lost = column(&run, "actors_lost");
    p.until(T, || {
        metrics_rows(&run).last().is_some_and(|r| r[lost] == "1")
    });
    let n = metrics_rows(&run).len();
    p.until(T, || metrics_rows(&run).len() >= n + 3);
    let text = p.stderr_text();
    assert!(
        text.contains("started by hand) missed its heartbeats")
            || text.contains("started by hand) missed its deadline"),
        "stderr:\n{text}"
    );
    signal(p.child.id(), Signal::SIGTERM);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    assert_on_policy(&run);
}

#[test]
fn an_actor_started_by_hand_is_taken_in_by_the_resumed_learner() {
    let (_dir, cfg, run) = fresh_run("by-hand-resume", 400);
    let mut p = train(&cfg, &run, 1, 1000);
    p.until(T, || metrics_rows(&run).len() >= 2);
    let name = learner::train::run_name(&run);
    let mut a = Proc::actor(&["run", "--run", &name, "--id", "9", "--seed", "99"]);
    let err = p.stderr.clone();
    let joined = move || {
        err.lock()
            .unwrap()
            .iter()
            .any(|l| l.contains("started by hand) joined"))
    };
    p.until(T, joined);
    // a checkpoint is written every 2 iterations in the small config
    let n = metrics_rows(&run).len();
    p.until(T, || metrics_rows(&run).len() >= n + 2);
    signal(p.child.id(), Signal::SIGKILL);
    p.wait(Duration::from_secs(10));
    // the resumed learner publishes new weights every few hundred milliseconds on its own
    // actor and never asks the one it does not know yet for steps: the waiting actor must
    // still send it heartbeats
    let mut r = resume(&run, 1, 100_000);
    let err = r.stderr.clone();
    r.until(T, || {
        err.lock()
            .unwrap()
            .iter()
            .any(|l| l.contains("started by hand) joined"))
    });
    let n = metrics_rows(&run).len();
    r.until(T, || metrics_rows(&run).len() >= n + 3);
    signal(r.child.id(), Signal::SIGTERM);
    assert_eq!(r.wait(T), 0, "stderr:\n{}", r.stderr_text());
    // the actor ends with the resumed learner's stop flag
    assert_eq!(a.wait(T), 0, "{}", a.stderr_text());
    assert_on_policy(&run);
}

#[test]
fn the_learner_links_no_mujoco() {
    let out = std::process::Command::new("ldd")
        .arg(bin("learner"))
        .output()
        .expect("ldd");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("libc"), "{text}");
    assert!(!text.to_lowercase().contains("mujoco"), "{text}");
    // while the actor does
    let out = std::process::Command::new("ldd")
        .arg(bin("actor"))
        .output()
        .expect("ldd");
    assert!(String::from_utf8_lossy(&out.stdout).contains("libmujoco"));
}

#[test]
fn bench_train_reports_training_speed_against_the_physics_limit() {
    let (_dir, cfg, _run) = fresh_run("bench-train", 400);
    let mut p = Proc::learner(&[
        "bench-train",
        "--config",
        cfg.to_str().unwrap(),
        "--seconds",
        "3",
        "--warmup",
        "2",
        "--single-seconds",
        "1",
        "--threads",
        "2",
        "--rounds",
        "2",
    ]);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    let s = p.summary();
    let f = |k: &str| s[k].as_f64().unwrap_or_else(|| panic!("no {k} in {s}"));
    assert!(s["iterations"].as_u64().unwrap() >= 1, "{s}");
    // two rounds, the reported one is the lower middle (here: the slower) of them, and
    // the second round's physics limit starts from the first one's closing measurement
    let rounds = s["rounds"].as_array().expect("rounds");
    assert_eq!(rounds.len(), 2, "{s}");
    let r = |i: usize, k: &str| rounds[i][k].as_f64().unwrap();
    assert_eq!(f("ratio"), f("ratio_min"), "{s}");
    assert!(f("ratio_min") <= f("ratio_max"), "{s}");
    assert!(
        f("ratio") == r(0, "ratio") || f("ratio") == r(1, "ratio"),
        "{s}"
    );
    assert_eq!(
        r(0, "single_env_steps_per_sec_after"),
        r(1, "single_env_steps_per_sec_before"),
        "{s}"
    );
    assert!(f("train_env_steps_per_sec") > 0.0, "{s}");
    let cores = f("cores");
    let limit = f("physics_limit_env_steps_per_sec");
    assert!((limit - cores * f("single_env_steps_per_sec")).abs() < 1e-6 * limit);
    assert!((f("ratio") - f("train_env_steps_per_sec") / limit).abs() < 1e-9);
    // the scratch run directory is gone
    let tmp = std::env::temp_dir();
    let left = std::fs::read_dir(&tmp)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with(&format!("go1trpo-bench-train-{}", p.child.id()))
        })
        .count();
    assert_eq!(left, 0);
}

#[test]
fn training_pushes_and_randomization_reach_metrics_and_the_checkpoint() {
    // the robust config: the curriculum's push size and the pushes of each batch are two
    // extra metrics.csv columns; the checkpoint keeps the [perturb] section
    let (_dir, cfg, run) = fresh_run("perturb", 400);
    let robust = common::config::workspace_root().join("configs/residual_trpo_robust.toml");
    std::fs::copy(&robust, &cfg).unwrap();
    edit_config(&cfg, |doc| {
        doc["trpo"]["batch_steps"] = toml_edit::value(400);
        doc["run"]["checkpoint_every"] = toml_edit::value(2);
    });
    let mut p = train(&cfg, &run, 2, 4);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    let (max_col, pushes_col) = (column(&run, "push_max_newtons"), column(&run, "pushes"));
    let rows = metrics_rows(&run);
    assert_eq!(rows.len(), 4);
    let want = common::config::Config::load(&cfg).unwrap().perturb;
    let curriculum = want.pushes.clone().unwrap();
    let mut pushes = 0;
    for (i, r) in rows.iter().enumerate() {
        let max: f64 = r[max_col].parse().unwrap();
        assert_eq!(max, curriculum.max_newtons(i as u64), "iteration {}", i + 1);
        pushes += r[pushes_col].parse::<u64>().unwrap();
    }
    // 4 x 400 steps of 0.05 s = 80 s of simulation, a push every 2-4 s
    assert!((15..=45).contains(&pushes), "{pushes} pushes");
    let (kept, _) = common::policy_snapshot::load_policy(&run.join("checkpoint.ckpt")).unwrap();
    assert_eq!(kept.perturb, want);
    assert!(!kept.perturb.is_off());
    // a paper config has neither column
    let (_dir2, cfg2, run2) = fresh_run("perturb-off", 400);
    let mut p = train(&cfg2, &run2, 1, 1);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    let header = std::fs::read_to_string(run2.join("metrics.csv")).unwrap();
    let header = header.lines().next().unwrap();
    assert!(
        header.ends_with(",diverged_episodes,foreign_config_chunks") && !header.contains("push"),
        "{header}"
    );
}

#[test]
fn robustness_command_prints_a_row_per_perturbation_and_writes_json() {
    let dir = temp_dir("robustness");
    let json = dir.join("r.json");
    let ck = common::config::workspace_root().join("results/checkpoints/residual_trpo.ckpt");
    let mut a = Proc::actor(&[
        "robustness",
        "--checkpoint",
        ck.to_str().unwrap(),
        "--episodes",
        "2",
        "--episode-steps",
        "100",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(a.wait(T), 0, "stderr:\n{}", a.stderr_text());
    let table: Vec<String> = a
        .stdout_lines()
        .into_iter()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| perturbation"))
        .collect();
    assert_eq!(table.len(), 29, "{table:?}");
    assert!(
        a.stderr_text().contains("[29/29] terrain 4 cm"),
        "{}",
        a.stderr_text()
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = r["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 29);
    let row = |name: &str| {
        rows.iter()
            .find(|x| x["name"] == name)
            .unwrap_or_else(|| panic!("no row {name}"))
    };
    for x in rows {
        let s = x["survival"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&s), "{x}");
        assert_eq!(x["episodes"], 2);
        if x["group"] == "push" {
            // a push every 2-4 s: one or two in 5 s
            assert!(x["mean_pushes_per_episode"].as_f64().unwrap() >= 1.0, "{x}");
        }
    }
    // the nominal rows are the same episodes
    let nominal = row("friction 0.9")["mean_return"].as_f64().unwrap();
    assert_eq!(
        row("payload +0 kg")["mean_return"].as_f64().unwrap(),
        nominal
    );
    assert_eq!(
        row("latency 0 ms")["mean_return"].as_f64().unwrap(),
        nominal
    );
    // and each perturbation changes them
    for name in [
        "friction 0.4",
        "payload +4 kg",
        "latency 40 ms",
        "push 60 N right",
        "terrain 4 cm",
    ] {
        assert_ne!(
            row(name)["mean_return"].as_f64().unwrap(),
            nominal,
            "{name}"
        );
    }
    // --only picks groups
    let mut a = Proc::actor(&[
        "robustness",
        "--checkpoint",
        ck.to_str().unwrap(),
        "--episodes",
        "1",
        "--episode-steps",
        "20",
        "--only",
        "payload,latency",
    ]);
    assert_eq!(a.wait(T), 0, "stderr:\n{}", a.stderr_text());
    let n = a
        .stdout_lines()
        .iter()
        .filter(|l| l.starts_with("| payload") || l.starts_with("| latency"))
        .count();
    assert_eq!(n, 6);
    assert!(!a.stdout_lines().iter().any(|l| l.starts_with("| push")));
}
