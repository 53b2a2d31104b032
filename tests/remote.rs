//! System tests of actors on another host over the Zenoh bridge (`go1-bridge`), on this one
//! machine: a learner host and an actor host as network namespaces joined by a veth pair,
//! each with its own /dev/shm and TMPDIR (see `netns`). Skipped, with the reason printed,
//! only where namespaces cannot be made (not root).
#![forbid(unsafe_code)]

mod netns;

use netns::{Hosts, skip};
use std::path::{Path, PathBuf};
use std::time::Duration;
use system_tests::*;

const T: Duration = Duration::from_secs(120);

/// One test at a time: each runs a learner and its actors on a 2-core machine.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}
const PORT: u16 = 7447;

fn last(run: &Path, col: &str) -> u64 {
    let c = column(run, col);
    metrics_rows(run)
        .last()
        .map(|r| r[c].parse().unwrap())
        .unwrap_or(0)
}

/// `go1-bridge credentials --out path`.
fn credentials(path: &Path) {
    let mut p = Proc::spawn(
        &bin("go1-bridge"),
        &["credentials", "--out", path.to_str().unwrap()],
    );
    assert_eq!(p.wait(T), 0, "{}", p.stderr_text());
}

/// A copy of the credentials for the actor host (kept 0600).
fn copy_for_host(from: &Path, dir: &Path) -> PathBuf {
    let to = dir.join("host-link.cred");
    std::fs::copy(from, &to).unwrap();
    to
}

fn serve(hosts: &Hosts, run: &Path, cred: &Path) -> Proc {
    let listen = format!("tcp/{}:{PORT}", hosts.learner.addr);
    hosts.learner.spawn(
        &bin("go1-bridge"),
        &[
            "serve",
            "--run-dir",
            run.to_str().unwrap(),
            "--listen",
            &listen,
            "--credentials",
            cred.to_str().unwrap(),
        ],
        &[],
    )
}

fn actor_host(hosts: &Hosts, actors: usize, cred: Option<&Path>) -> Proc {
    let connect = format!("tcp/{}:{PORT}", hosts.learner.addr);
    let n = actors.to_string();
    let mut args = vec![
        "host",
        "--connect",
        &connect,
        "--actors",
        &n,
        "--host-id",
        "3",
    ];
    let c;
    if let Some(cred) = cred {
        c = cred.to_str().unwrap().to_string();
        args.extend(["--credentials", &c]);
    }
    hosts.remote.spawn(&bin("go1-bridge"), &args, &[])
}

#[test]
fn a_run_with_a_remote_host_killed_midway_finishes_with_its_shares_reassigned() {
    let _one = one_at_a_time();
    let (dir, cfg, run) = fresh_run("remote-kill", 800);
    let hosts = match Hosts::new("k", &dir) {
        Ok(h) => h,
        Err(why) => return skip("remote kill", &why),
    };
    let cred = dir.join("link.cred");
    credentials(&cred);
    let iterations = 20;
    let args = [
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--actors",
        "2",
        "--iterations",
        &iterations.to_string(),
        "--run-dir",
        run.to_str().unwrap(),
    ];
    let mut learner = hosts.learner.spawn(&bin("learner"), &args, &[]);
    let _serve = serve(&hosts, &run, &cred);
    let host_cred = copy_for_host(&cred, &dir);
    let host = actor_host(&hosts, 2, Some(&host_cred));
    let err = stderr_of(&learner);
    // both remote actors join the run as actors started by hand (pids in host 3's range)
    learner.until(T, || err().matches("started by hand) joined").count() >= 2);
    let chunks = column(&run, "chunks");
    // an iteration with all four actors' chunks: the remote ones took shares
    learner.until(T, || {
        metrics_rows(&run)
            .iter()
            .any(|r| r[chunks].parse::<u64>().unwrap() >= 4)
    });
    let before = metrics_rows(&run).len();
    assert!(before < iterations, "the run ended before the kill");
    let killed = hosts.remote.kill_all();
    assert!(killed >= 3, "bridge and two actors: {killed} processes");
    assert_eq!(learner.wait(T), 0, "stderr:\n{}", learner.stderr_text());
    drop(host);
    let s = learner.summary();
    assert_eq!(s["iterations"], iterations);
    assert_each_iteration_once(&run, iterations as u64);
    assert!(s["actors_lost"].as_u64().unwrap() >= 2, "{s}");
    assert!(s["shares_reassigned"].as_u64().unwrap() >= 1, "{s}");
    assert!(last(&run, "actors_lost") >= 2);
    let e = err();
    assert!(
        e.contains("started by hand) missed its") || e.contains("started by hand) sent no"),
        "{e}"
    );
    assert_on_policy(&run);
}

#[test]
fn an_unauthenticated_host_and_one_with_stale_credentials_are_refused_and_logged() {
    let _one = one_at_a_time();
    let (dir, _cfg, run) = fresh_run("remote-auth", 400);
    let hosts = match Hosts::new("a", &dir) {
        Ok(h) => h,
        Err(why) => return skip("remote auth", &why),
    };
    let cred = dir.join("link.cred");
    credentials(&cred);
    let stale = copy_for_host(&cred, &dir);
    let stale = {
        let p = dir.join("stale.cred");
        std::fs::rename(&stale, &p).unwrap();
        p
    };
    // new credentials: the old copy is stale now
    credentials(&cred);
    assert_ne!(
        std::fs::read(&cred).unwrap(),
        std::fs::read(&stale).unwrap()
    );
    let mut sv = serve(&hosts, &run, &cred);
    let log = stderr_of(&sv);
    sv.until(T, || log().contains("listening on"));
    // no credentials at all
    let mut anon = actor_host(&hosts, 1, None);
    sv.until(T, || {
        log().contains("Expected extension") || log().contains("Invalid user")
    });
    signal(anon.child.id(), Signal::SIGTERM);
    anon.wait(T);
    assert!(
        !anon.stderr_text().contains("the learner's bridge answered"),
        "{}",
        anon.stderr_text()
    );
    // the old password
    let mut old = actor_host(&hosts, 1, Some(&stale));
    sv.until(T, || log().contains("Invalid password"));
    signal(old.child.id(), Signal::SIGTERM);
    old.wait(T);
    assert!(
        !old.stderr_text().contains("the learner's bridge answered"),
        "{}",
        old.stderr_text()
    );
    // the current credentials are let in: the bridge answers (no learner yet, so no config)
    let good = copy_for_host(&cred, &dir);
    let mut ok = actor_host(&hosts, 1, Some(&good));
    let ok_log = stderr_of(&ok);
    ok.until(T, || ok_log().contains("the learner's bridge answered"));
    signal(ok.child.id(), Signal::SIGTERM);
    assert_eq!(ok.wait(T), 0, "{}", ok.stderr_text());
    signal(sv.child.id(), Signal::SIGTERM);
    assert_eq!(sv.wait(T), 0, "{}", sv.stderr_text());
}

#[test]
fn a_partitioned_host_rejoins() {
    partition_then_resume(false);
}

// Issue 24: the waiting host's actor, never asked for steps by a resumed learner that did not
// know it, sent no heartbeat while that learner's weights came more often than every 0.5 s,
// so it was never taken in (when the learner was killed just after the actor was back).
#[test]
fn a_partitioned_host_rejoins_and_finds_a_resumed_learner_again() {
    partition_then_resume(true);
}

fn partition_then_resume(resume: bool) {
    let _one = one_at_a_time();
    let (dir, cfg, run) = fresh_run("remote-resume", 800);
    let hosts = match Hosts::new("r", &dir) {
        Ok(h) => h,
        Err(why) => return skip("remote resume", &why),
    };
    let cred = dir.join("link.cred");
    credentials(&cred);
    let train_args = |iterations: &str, resume: bool| {
        let mut a = vec!["train".to_string()];
        if resume {
            a.push("--resume".into());
        } else {
            a.extend(["--config".into(), cfg.to_str().unwrap().into()]);
        }
        a.extend(
            [
                "--actors",
                "1",
                "--iterations",
                iterations,
                "--run-dir",
                run.to_str().unwrap(),
            ]
            .map(String::from),
        );
        a
    };
    let first = train_args("1000", false);
    let first: Vec<&str> = first.iter().map(String::as_str).collect();
    let mut learner = hosts.learner.spawn(&bin("learner"), &first, &[]);
    let _serve = serve(&hosts, &run, &cred);
    let mut host = actor_host(&hosts, 1, Some(&copy_for_host(&cred, &dir)));
    let err = stderr_of(&learner);
    learner.until(T, || err().contains("started by hand) joined"));
    // a partition: the remote actor falls silent, is lost, and is back when the link is
    hosts.remote.link(false).unwrap();
    learner.until(T, || err().contains("started by hand) missed its"));
    hosts.remote.link(true).unwrap();
    learner.until(T, || err().contains("started by hand) is back"));
    if !resume {
        let back_at = metrics_rows(&run).len();
        learner.until(T, || metrics_rows(&run).len() >= back_at + 3);
        signal(learner.child.id(), Signal::SIGINT);
        assert_eq!(learner.wait(T), 0, "stderr:\n{}", learner.stderr_text());
        assert_eq!(host.wait(T), 0, "{}", host.stderr_text());
        assert_on_policy(&run);
        return;
    }
    // the learner dies; a resumed one is found by the waiting host
    learner.until(T, || metrics_rows(&run).len() >= 4);
    signal(learner.child.id(), Signal::SIGKILL);
    learner.wait(T);
    // the resumed run is long enough not to end (on its local actor alone, which takes about
    // a second on an idle machine) before the host has found it; it is stopped by SIGINT
    // once the remote actor has been in a few of its iterations
    let again = train_args("100000", true);
    let again: Vec<&str> = again.iter().map(String::as_str).collect();
    let mut resumed = hosts.learner.spawn(&bin("learner"), &again, &[]);
    let err2 = stderr_of(&resumed);
    resumed.until(T, || err2().contains("started by hand) joined"));
    let joined_at = metrics_rows(&run).len();
    resumed.until(T, || metrics_rows(&run).len() >= joined_at + 3);
    signal(resumed.child.id(), Signal::SIGINT);
    assert_eq!(resumed.wait(T), 0, "stderr:\n{}", resumed.stderr_text());
    // the host ends with the learner's stop flag, its link counters on its last line
    assert_eq!(host.wait(T), 0, "{}", host.stderr_text());
    let s = host.summary();
    assert!(s["chunks"].as_u64().unwrap() >= 2, "{s}");
    assert_on_policy(&run);
}
