//! System tests of starvation: an actor niced to 19 beside a busy loop per core is slow,
//! not hung, and the supervisor must tell the two apart. These tests measure how much CPU the
//! niced actor gets, so they are a test binary of their own (cargo runs test binaries one
//! after another: no sibling test loads the two cores beside them) and they take a lock so
//! that they run one at a time inside it as well.
#![forbid(unsafe_code)]

use std::sync::Mutex;
use std::time::{Duration, Instant};
use system_tests::*;

const T: Duration = Duration::from_secs(120);

/// Held by each test for its whole length: one starvation test at a time.
static ALONE: Mutex<()> = Mutex::new(());

fn alone() -> std::sync::MutexGuard<'static, ()> {
    ALONE.lock().unwrap_or_else(|e| e.into_inner())
}

/// Busy loops at the test's own priority, one per core, stopped when dropped.
struct BusyLoops(Vec<std::process::Child>);

impl BusyLoops {
    fn start() -> Self {
        let n = std::thread::available_parallelism().map_or(2, |n| n.get());
        Self(
            (0..n)
                .map(|_| {
                    std::process::Command::new("sh")
                        .args(["-c", "while :; do :; done"])
                        .spawn()
                        .expect("sh")
                })
                .collect(),
        )
    }
}

impl Drop for BusyLoops {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

#[test]
fn a_starved_actor_is_not_killed_and_a_stopped_one_still_is() {
    let _alone = alone();
    let (_dir, cfg, run) = fresh_run("starved", 400);
    let mut p = train(&cfg, &run, 2, 100_000);
    p.until(T, || metrics_rows(&run).len() >= 3);
    let pids = p.actor_pids();
    let (starved, stopped) = (pids[0], pids[1]);
    // both actors at nice 19 beside a busy loop per core: they wait for a CPU
    let st = std::process::Command::new("renice")
        .args(["-n", "19", "-p", &starved.to_string(), &stopped.to_string()])
        .stdout(std::process::Stdio::null())
        .status()
        .expect("renice");
    assert!(st.success());
    let busy = BusyLoops::start();
    signal(stopped, Signal::SIGSTOP);
    let err = stderr_of(&p);
    let lost = |pid: u32| format!("(pid {pid}, child) missed its");
    // the stopped one waits for no CPU: lost after the 2 s time-out (and the time the
    // stop took to land on a starved process)
    let t0 = Instant::now();
    p.until(Duration::from_secs(15), || err().contains(&lost(stopped)));
    eprintln!("stopped actor lost after {:?}", t0.elapsed());
    // the starved one goes on, slowly, and is never judged lost
    std::thread::sleep(Duration::from_secs(15));
    drop(busy);
    let text = err();
    assert!(!text.contains(&lost(starved)), "{text}");
    assert!(alive(starved), "the starved actor was killed:\n{text}");
    signal(p.child.id(), Signal::SIGTERM);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    let s = p.summary();
    assert_eq!(
        (s["actors_lost"].as_u64(), s["actors_killed"].as_u64()),
        (Some(1), Some(1)),
        "{s}"
    );
    assert_on_policy(&run);
}

/// A share that takes longer than the top-up's 10 s (an actor starved beside busy loops)
/// is not a stalled batch while the actor's heartbeats count its steps: nothing is asked
/// again and the run stays reproducible.
#[test]
fn a_slow_share_that_is_still_being_stepped_is_not_topped_up() {
    let _alone = alone();
    let (_dir, cfg, run) = fresh_run("slow-share", 1500);
    let mut p = train(&cfg, &run, 1, 100_000);
    p.until(T, || metrics_rows(&run).len() >= 2);
    let pid = p.actor_pids()[0];
    let st = std::process::Command::new("renice")
        .args(["-n", "19", "-p", &pid.to_string()])
        .stdout(std::process::Stdio::null())
        .status()
        .expect("renice");
    assert!(st.success());
    let rows = metrics_rows(&run).len();
    let busy = BusyLoops::start();
    let t0 = Instant::now();
    // long enough that a whole collection falls inside it, whatever phase the run was in
    std::thread::sleep(Duration::from_secs(22));
    let starved_rows = metrics_rows(&run).len() - rows;
    drop(busy);
    p.until(T, || metrics_rows(&run).len() >= rows + starved_rows + 2);
    let collect = column(&run, "collect_s");
    let slowest = metrics_rows(&run)
        .iter()
        .map(|r| r[collect].parse::<f64>().unwrap())
        .fold(0.0, f64::max);
    eprintln!(
        "{starved_rows} rows in {:?} starved; slowest collection {slowest} s",
        t0.elapsed()
    );
    let text = stderr_of(&p)();
    assert!(!text.contains("stopped growing"), "{text}");
    assert!(!text.contains("missed its"), "{text}");
    signal(p.child.id(), Signal::SIGTERM);
    assert_eq!(p.wait(T), 0, "stderr:\n{}", p.stderr_text());
    let reproducible = column(&run, "reproducible");
    assert!(metrics_rows(&run).iter().all(|r| r[reproducible] == "1"));
    // the test means something only if one share did take longer than the top-up's wait
    assert!(
        slowest > 10.0,
        "no collection took over 10 s ({slowest} s): not starved enough"
    );
}
