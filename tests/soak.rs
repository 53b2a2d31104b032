//! The soak driver behind `scripts/soak.sh [--minutes M]` (not part of the test suite).
//!
//! 1. A reference run: `learner train` of the config and seed without faults, stopped
//!    cleanly (SIGINT) after 45 % of the budget; it completed K iterations.
//! 2. The soak run: the same config and seed trained to K iterations while this driver
//!    kill -9s random child actors, stops actors (children and one started by hand) for
//!    0.3–5 s and resumes them, sends malformed chunks, twice kills the learner with -9 and
//!    resumes it, once sends it SIGHUP (a final checkpoint, exit 0) and resumes it, and
//!    twice starves the actors for 30 s (reniced to 19 beside 3 busy loops at the driver's
//!    own nice; no other fault meanwhile), counting the actors killed in those windows.
//! 3. One JSON line on stdout: iterations completed against K, iterations repeated or
//!    missing in metrics.csv, chunks dropped by cause, the learner's resident memory at
//!    start and end, the final 20-episode return against the reference's, the faults
//!    injected. Everything else goes to stderr.
//!
//! SIGINT/SIGTERM stop the faults, stop the learner cleanly and print the line with
//! `"interrupted": true`.
#![forbid(unsafe_code)]

use common::msg::ChunkLayout;
use common::transport::ActorPorts;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, LazyLock};
use std::time::{Duration, Instant};
use system_tests::{Proc, Signal, alive, metrics_rows, signal};

/// Set by SIGINT/SIGTERM: the soak stops early and still reports.
static STOP: LazyLock<Arc<AtomicBool>> = LazyLock::new(|| Arc::new(AtomicBool::new(false)));

struct Args {
    minutes: f64,
    config: PathBuf,
    actors: usize,
    seed: u64,
    out: PathBuf,
}

fn parse_args() -> Result<Args, String> {
    let root = common::config::workspace_root();
    let mut a = Args {
        minutes: 30.0,
        config: root.join("configs/residual_trpo.toml"),
        actors: 2,
        seed: 7,
        out: root.join("runs/soak"),
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut val = || it.next().ok_or(format!("{k} needs a value"));
        match k.as_str() {
            "--minutes" => {
                a.minutes = val()?.parse().map_err(|e| format!("--minutes: {e}"))?;
                if !(a.minutes.is_finite() && a.minutes >= 1.0) {
                    return Err(format!("--minutes must be at least 1, got {}", a.minutes));
                }
            }
            "--config" => a.config = PathBuf::from(val()?),
            "--actors" => {
                a.actors = val()?.parse().map_err(|e| format!("--actors: {e}"))?;
                if a.actors == 0 {
                    return Err("--actors must be at least 1".into());
                }
            }
            "--seed" => a.seed = val()?.parse().map_err(|e| format!("--seed: {e}"))?,
            "--out" => a.out = PathBuf::from(val()?),
            "-h" | "--help" => {
                eprintln!(
                    "soak [--minutes M (30)] [--config FILE] [--actors N (2)] [--seed S (7)] [--out DIR (runs/soak)]"
                );
                std::process::exit(0);
            }
            other => return Err(format!("unknown argument {other}")),
        }
    }
    Ok(a)
}

/// xorshift64*: the fault schedule only needs to be varied and reproducible.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    fn pick<T: Copy>(&mut self, xs: &[T]) -> Option<T> {
        (!xs.is_empty()).then(|| xs[(self.next() % xs.len() as u64) as usize])
    }
}

fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("own path");
    exe.with_file_name(name)
}

/// True when `pid` is (still) an actor process of run `run`: a pid is checked before
/// every signal, so a number reused by another process is never hit.
fn is_our_actor(pid: u32, run: &str) -> bool {
    let Ok(cmd) = std::fs::read(format!("/proc/{pid}/cmdline")) else {
        return false;
    };
    let args: Vec<&[u8]> = cmd.split(|&b| b == 0).collect();
    let exe_ok = args
        .first()
        .is_some_and(|a| a.ends_with(b"/actor") || *a == b"actor");
    exe_ok && args.contains(&run.as_bytes()) && alive(pid)
}

/// (VmRSS, RssAnon, RssShmem) of a process in kB.
fn rss_kb(pid: u32) -> Option<(u64, u64, u64)> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| -> Option<u64> {
        s.lines()
            .find(|l| l.starts_with(name))?
            .split_whitespace()
            .nth(1)?
            .parse()
            .ok()
    };
    Some((field("VmRSS:")?, field("RssAnon:")?, field("RssShmem:")?))
}

/// The nice value of this process (field 19 of /proc/self/stat).
fn own_nice() -> i64 {
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            let rest = s.rsplit_once(')')?.1.to_string();
            rest.split_whitespace().nth(16)?.parse().ok()
        })
        .unwrap_or(0)
}

/// Sets the nice value of `pids` with renice(1).
fn renice(pids: &[u32], nice: i64) {
    if pids.is_empty() {
        return;
    }
    let mut cmd = std::process::Command::new("renice");
    cmd.args(["-n", &nice.to_string(), "-p"]);
    cmd.args(pids.iter().map(|p| p.to_string()));
    let _ = cmd
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status();
}

/// A starvation window: the actors reniced to 19 beside busy loops, until `until`.
struct Starve {
    until: Instant,
    loops: Vec<std::process::Child>,
    pids: Vec<u32>,
    killed_before: u64,
    iteration_before: u64,
}

/// The last metrics.csv row's value of column `name` (0 before any row).
fn last_cell(dir: &Path, name: &str) -> u64 {
    let rows = metrics_rows(dir);
    let Some(r) = rows.last() else { return 0 };
    r[system_tests::column(dir, name)].parse().unwrap_or(0)
}

/// A memory sample of a learner process.
struct Rss {
    pid: u32,
    age_s: f64,
    total: u64,
    anon: u64,
    shmem: u64,
}

fn learner(args: &Args, run_dir: &Path, iterations: u64, resume: bool) -> Proc {
    let it = iterations.to_string();
    let actors = args.actors.to_string();
    let seed = args.seed.to_string();
    let dir = run_dir.to_str().expect("utf-8 path");
    let cfg = args.config.to_str().expect("utf-8 path");
    let mut a = vec![
        "train",
        "--actors",
        &actors,
        "--iterations",
        &it,
        "--run-dir",
        dir,
    ];
    if resume {
        a.push("--resume");
    } else {
        a.extend(["--config", cfg, "--seed", &seed]);
    }
    Proc::spawn(&bin("learner"), &a)
}

/// Waits for the learner to exit; its JSON summary, or None.
fn finish(p: &mut Proc, timeout: Duration) -> Option<Value> {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if p.child.try_wait().ok().flatten().is_some() {
            std::thread::sleep(Duration::from_millis(200));
            let lines = p.stdout_lines();
            return lines.last().and_then(|l| serde_json::from_str(l).ok());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    None
}

/// Keeps a learner's stderr as `DIR/learner-N.log`.
/// The checkpoint a resumed learner started from, read from its "iterations N..K" start line
/// (the checkpoint is N − 1), waiting up to 60 s for that line; 0 if it never came.
fn resumed_checkpoint(l: &Proc) -> u64 {
    let from = Instant::now();
    while from.elapsed() < Duration::from_secs(60) {
        let first = l.stderr_text().lines().find_map(|x| {
            let rest = x.split("; iterations ").nth(1)?;
            rest.split("..").next()?.parse::<u64>().ok()
        });
        if let Some(n) = first {
            return n - 1;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    0
}

fn save_log(dir: &Path, n: usize, p: &Proc) {
    let _ = std::fs::write(dir.join(format!("learner-{n}.log")), p.stderr_text() + "\n");
}

fn rows_done(dir: &Path) -> u64 {
    metrics_rows(dir)
        .last()
        .and_then(|r| r[0].parse().ok())
        .unwrap_or(0)
}

fn main() {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("soak: {e}");
            std::process::exit(2);
        }
    };
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(sig, Arc::clone(&STOP)) {
            eprintln!("soak: cannot handle signal {sig}: {e}");
            std::process::exit(2);
        }
    }
    if let Err(e) = common::config::Config::load(&args.config) {
        eprintln!("soak: {e}");
        std::process::exit(2);
    }
    let _ = std::fs::remove_dir_all(&args.out);
    std::fs::create_dir_all(&args.out).expect("output directory");
    // absolute, as the learner sees it: the run name (and so every actor the faults aim at)
    // derives from the run directory's full path
    let args = Args {
        out: std::fs::canonicalize(&args.out).expect("output directory"),
        ..args
    };
    let started = Instant::now();
    let budget = Duration::from_secs_f64(args.minutes * 60.0);

    // ---- 1. reference ----
    let ref_dir = args.out.join("reference");
    // the faulty run takes somewhat longer than the reference; both together about M
    let ref_time = budget.mul_f64(0.45);
    eprintln!("soak: reference run for {:.0} s", ref_time.as_secs_f64());
    let mut r = learner(&args, &ref_dir, 1_000_000, false);
    let t0 = Instant::now();
    while t0.elapsed() < ref_time && !STOP.load(Ordering::Relaxed) {
        if r.child.try_wait().ok().flatten().is_some() {
            eprintln!("soak: the reference run ended early:\n{}", r.stderr_text());
            std::process::exit(1);
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    signal(r.child.id(), Signal::SIGINT);
    let Some(reference) = finish(&mut r, Duration::from_secs(60)) else {
        eprintln!(
            "soak: no summary from the reference run:\n{}",
            r.stderr_text()
        );
        std::process::exit(1);
    };
    let reference_s = t0.elapsed().as_secs_f64();
    let k = reference["iterations"].as_u64().unwrap_or(0);
    if k < 10 {
        eprintln!("soak: the reference run completed only {k} iterations");
        std::process::exit(1);
    }
    eprintln!("soak: reference completed {k} iterations; soak run to {k} with faults");

    // ---- 2. soak run with faults ----
    let dir = args.out.join("soak");
    let mut rng = Rng(args.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
    let mut faults: BTreeMap<&str, u64> = BTreeMap::new();
    let mut l = learner(&args, &dir, k, false);
    let mut learner_pids = vec![l.child.id()];
    let mut rss: Vec<Rss> = Vec::new();
    let mut learner_started = Instant::now();
    // (off the checkpoint period, so that work past the checkpoint is lost and redone)
    let learner_kill_at = [k / 3 + 4, 2 * k / 3 + 7];
    let mut learner_kills = 0usize;
    // SIGHUP (a closed terminal) once, midway
    let sighup_at = k / 2 + 2;
    let mut sighup: Option<Value> = None;
    // two starvation windows
    let starve_at = [k / 4 + 1, 3 * k / 5 + 1];
    let mut starves = 0usize;
    let mut starving: Option<Starve> = None;
    let mut starve_report: Vec<Value> = Vec::new();
    let base_nice = own_nice();
    let mut redone = 0u64;
    let mut hand: Option<Proc> = None;
    let mut hand_starts = 0u64;
    let mut stopped: Vec<(u32, Instant)> = Vec::new();
    let mut bad_ports: Option<ActorPorts> = None;
    let mut next_fault = Instant::now() + Duration::from_secs(5);
    let mut next_rss = Instant::now();
    let run = learner::train::run_name(&dir);
    let cfg = common::config::Config::load(&args.config).expect("config");
    let soak_start = Instant::now();
    let hard_limit = Duration::from_secs_f64(reference_s * 4.0 + 600.0);
    let summary: Option<Value>;
    let mut interrupted = false;
    loop {
        std::thread::sleep(Duration::from_millis(100));
        let now = Instant::now();
        if STOP.load(Ordering::Relaxed) || soak_start.elapsed() > hard_limit {
            interrupted = true;
            for (pid, _) in stopped.drain(..) {
                signal(pid, Signal::SIGCONT);
            }
            signal(l.child.id(), Signal::SIGINT);
            summary = finish(&mut l, Duration::from_secs(60));
            break;
        }
        if l.child.try_wait().ok().flatten().is_some() {
            summary = finish(&mut l, Duration::from_secs(5));
            break;
        }
        let done = rows_done(&dir);
        // a starvation window: started, and ended when its time is up
        if let Some(w) = &mut starving {
            if now >= w.until {
                for mut c in w.loops.drain(..) {
                    let _ = c.kill();
                    let _ = c.wait();
                }
                let alive_pids: Vec<u32> = w
                    .pids
                    .iter()
                    .copied()
                    .filter(|&p| is_our_actor(p, &run))
                    .collect();
                renice(&alive_pids, base_nice);
                let killed = last_cell(&dir, "actors_killed").saturating_sub(w.killed_before);
                let iterations = done.saturating_sub(w.iteration_before);
                eprintln!(
                    "soak: starvation window over: {iterations} iterations, {killed} actors killed"
                );
                starve_report.push(json!({
                    "seconds": 30,
                    "actors_niced": w.pids.len(),
                    "iterations": iterations,
                    "actors_killed": killed,
                }));
                starving = None;
                next_fault = now + Duration::from_secs(3);
            }
        } else if starves < starve_at.len() && done >= starve_at[starves] {
            let mut pids: Vec<u32> = l
                .actor_pids()
                .into_iter()
                .filter(|&p| is_our_actor(p, &run) && !stopped.iter().any(|s| s.0 == p))
                .collect();
            if let Some(h) = &hand
                && is_our_actor(h.child.id(), &run)
                && !stopped.iter().any(|s| s.0 == h.child.id())
            {
                pids.push(h.child.id());
            }
            renice(&pids, 19);
            let loops = (0..3)
                .filter_map(|_| {
                    std::process::Command::new("sh")
                        .args(["-c", "while :; do :; done"])
                        .stdin(std::process::Stdio::null())
                        .spawn()
                        .ok()
                })
                .collect();
            eprintln!(
                "soak: starvation window: {} actors at nice 19 beside 3 busy loops for 30 s",
                pids.len()
            );
            *faults.entry("starvation_window").or_default() += 1;
            starves += 1;
            starving = Some(Starve {
                until: now + Duration::from_secs(30),
                loops,
                pids,
                killed_before: last_cell(&dir, "actors_killed"),
                iteration_before: done,
            });
        }
        // resident memory of the learner
        if now >= next_rss {
            next_rss = now + Duration::from_secs(5);
            if let Some((total, anon, shmem)) = rss_kb(l.child.id()) {
                rss.push(Rss {
                    pid: l.child.id(),
                    age_s: learner_started.elapsed().as_secs_f64(),
                    total,
                    anon,
                    shmem,
                });
            }
        }
        // resume the stopped processes whose time is up
        stopped.retain(|&(pid, until)| {
            if now >= until {
                signal(pid, Signal::SIGCONT);
                false
            } else {
                true
            }
        });
        // an actor started by hand joins once training runs, and again whenever it left
        if starving.is_none()
            && done >= 2
            && hand
                .as_mut()
                .is_none_or(|h| h.child.try_wait().ok().flatten().is_some())
        {
            hand_starts += 1;
            let seed = (900_000 + hand_starts).to_string();
            hand = Some(Proc::spawn(
                &bin("actor"),
                &["run", "--run", &run, "--id", "50", "--seed", &seed],
            ));
        }
        // the learner is killed -9 twice and resumed at once
        // SIGHUP once: the learner writes its checkpoint, exits 0 and is resumed
        if starving.is_none() && sighup.is_none() && done >= sighup_at {
            let before = rows_done(&dir);
            signal(l.child.id(), Signal::SIGHUP);
            let s = finish(&mut l, Duration::from_secs(60));
            let rc = l.child.wait().ok().and_then(|st| st.code());
            save_log(&dir, learner_pids.len(), &l);
            *faults.entry("learner_sighup").or_default() += 1;
            l = learner(&args, &dir, k, true);
            learner_started = Instant::now();
            learner_pids.push(l.child.id());
            let resumed_from = resumed_checkpoint(&l);
            redone += before.saturating_sub(resumed_from);
            eprintln!(
                "soak: SIGHUP at iteration {before}: rc {rc:?}; resumed from checkpoint {resumed_from}"
            );
            sighup = Some(json!({
                "at_iteration": before,
                "rc": rc,
                "interrupted": s.as_ref().map(|s| s["interrupted"].clone()),
                "resumed_from": resumed_from,
            }));
            next_fault = Instant::now() + Duration::from_secs(3);
            continue;
        }
        if starving.is_none()
            && learner_kills < learner_kill_at.len()
            && done >= learner_kill_at[learner_kills]
        {
            let before = rows_done(&dir);
            signal(l.child.id(), Signal::SIGKILL);
            let _ = finish(&mut l, Duration::from_secs(10));
            save_log(&dir, learner_pids.len(), &l);
            learner_kills += 1;
            *faults.entry("learner_kill_9").or_default() += 1;
            l = learner(&args, &dir, k, true);
            learner_started = Instant::now();
            learner_pids.push(l.child.id());
            let resumed_from = resumed_checkpoint(&l);
            redone += before.saturating_sub(resumed_from);
            eprintln!(
                "soak: killed the learner at iteration {before}; resumed from checkpoint {resumed_from}"
            );
            next_fault = Instant::now() + Duration::from_secs(3);
            continue;
        }
        if now < next_fault || done < 2 || starving.is_some() {
            continue;
        }
        next_fault = now + Duration::from_secs_f64(rng.range(2.0, 6.0));
        let children: Vec<u32> = l
            .actor_pids()
            .into_iter()
            .filter(|&p| is_our_actor(p, &run) && !stopped.iter().any(|s| s.0 == p))
            .collect();
        let x = rng.unit();
        if x < 0.4 {
            if let Some(v) = rng.pick(&children) {
                signal(v, Signal::SIGKILL);
                *faults.entry("actor_kill_9").or_default() += 1;
            }
        } else if x < 0.8 {
            // a child or the hand-started actor, stopped for 0.3-5 s
            let mut candidates = children.clone();
            if let Some(h) = &hand {
                let hp = h.child.id();
                if is_our_actor(hp, &run) && !stopped.iter().any(|s| s.0 == hp) {
                    candidates.push(hp);
                }
            }
            if let Some(v) = rng.pick(&candidates) {
                let secs = rng.range(0.3, 5.0);
                signal(v, Signal::SIGSTOP);
                stopped.push((v, now + Duration::from_secs_f64(secs)));
                let key = if hand.as_ref().is_some_and(|h| h.child.id() == v) {
                    "stop_cont_by_hand"
                } else {
                    "stop_cont_child"
                };
                *faults.entry(key).or_default() += 1;
            }
        } else {
            // a malformed chunk: the newest version, a NaN reward
            if bad_ports.is_none() {
                let layout = ChunkLayout {
                    steps: cfg.trpo.batch_steps,
                    obs_dim: cfg.obs_dim(),
                    act_dim: cfg.act_dim(),
                };
                bad_ports = ActorPorts::open(&run, 99, layout, cfg.chunk_digest()).ok();
            }
            if let Some(p) = bad_ports.as_mut() {
                let version = p
                    .latest_weights()
                    .ok()
                    .flatten()
                    .map(|w| w.version())
                    .unwrap_or(0);
                if let Ok(mut c) = p.loan_chunk(10) {
                    c.header_mut().policy_version = version;
                    c.blocks_mut().rewards[3] = f64::NAN;
                    if p.send_chunk(c).is_ok() {
                        *faults.entry("malformed_chunk").or_default() += 1;
                    }
                }
            }
        }
    }
    if let Some(w) = &mut starving {
        for mut c in w.loops.drain(..) {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
    save_log(&dir, learner_pids.len(), &l);
    save_log(&ref_dir, 1, &r);
    for (pid, _) in stopped.drain(..) {
        signal(pid, Signal::SIGCONT);
    }
    if let Some(h) = hand.as_mut() {
        let _ = finish(h, Duration::from_secs(20));
    }
    drop(bad_ports);
    let soak_s = soak_start.elapsed().as_secs_f64();

    // ---- 3. report ----
    let rows = metrics_rows(&dir);
    let its: Vec<u64> = rows.iter().filter_map(|r| r[0].parse().ok()).collect();
    let mut count: BTreeMap<u64, u64> = BTreeMap::new();
    for &i in &its {
        *count.entry(i).or_default() += 1;
    }
    let repeated: u64 = count.values().map(|&c| c.saturating_sub(1)).sum();
    let missing = (1..=k).filter(|i| !count.contains_key(i)).count() as u64;
    let gap_col = system_tests::column(&dir, "logp_gap");
    let max_gap = rows
        .iter()
        .filter_map(|r| r[gap_col].parse::<f64>().ok())
        .fold(0.0, f64::max);
    let s = summary.unwrap_or(Value::Null);
    let first_pid = learner_pids[0];
    let last_pid = *learner_pids.last().expect("a learner");
    // start: the first learner once warm (30 s old); end: the last sample of the last
    // learner; also the last learner alone, from 30 s old to its end
    let warm = |pid: u32| {
        rss.iter()
            .find(|r| r.pid == pid && r.age_s >= 30.0)
            .or_else(|| rss.iter().find(|r| r.pid == pid))
    };
    let rss_start = warm(first_pid);
    let rss_end = rss.iter().rev().find(|r| r.pid == last_pid);
    let last_start = warm(last_pid);
    let growth = |a: Option<&Rss>, b: Option<&Rss>, f: fn(&Rss) -> u64| match (a, b) {
        (Some(a), Some(b)) if f(a) > 0 => Some(f(b) as f64 / f(a) as f64 - 1.0),
        _ => None,
    };
    let total = |r: &Rss| r.total;
    let anon = |r: &Rss| r.anon;
    let line = json!({
        "minutes": args.minutes,
        "wall_s": started.elapsed().as_secs_f64(),
        "reference_s": reference_s,
        "soak_s": soak_s,
        "iterations_completed": count.len(),
        "iterations_expected": k,
        "iterations_repeated": repeated,
        "iterations_missing": missing,
        "iterations_redone_after_learner_kills": redone,
        "chunks_dropped": {
            "stale": s["stale_chunks_dropped"],
            "malformed": s["malformed_chunks_dropped"],
        },
        "actor_restarts": s["actor_restarts"],
        "actors_lost": s["actors_lost"],
        "actors_killed": s["actors_killed"],
        "shares_reassigned": s["shares_reassigned"],
        "faults": faults,
        "sighup": sighup,
        "starvation_windows": starve_report,
        "max_logp_gap": max_gap,
        "learner_rss_kb": {
            "start": rss_start.map(total),
            "end": rss_end.map(total),
            "growth": growth(rss_start, rss_end, total),
            "anon_start": rss_start.map(anon),
            "anon_end": rss_end.map(anon),
            "anon_growth": growth(rss_start, rss_end, anon),
            "shmem_start": rss_start.map(|r| r.shmem),
            "shmem_end": rss_end.map(|r| r.shmem),
            "last_learner_growth": growth(last_start, rss_end, total),
        },
        "final_return": s["mean_return"],
        "reference_return": reference["mean_return"],
        "interrupted": interrupted,
    });
    println!("{line}");
    if interrupted {
        std::process::exit(1);
    }
}
