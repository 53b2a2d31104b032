//! Integration tests of the iceoryx2 message layer: cross-process weights → chunk round trip with a
//! late-joining actor, detection and cleanup of a SIGKILLed actor, malformed and stale chunks,
//! and owner-only permissions of the shared-memory segments.
//!
//! Child processes re-run this test binary with `GO1TRPO_TEST_CHILD=<mode>:<run>` and the name of
//! the `child_entry` test; every wait has a timeout so a failure never hangs the suite.

use common::msg::{
    ChunkError, ChunkExpect, ChunkLayout, WEIGHTS_FLAG_STOP, WeightsHeader, WeightsLayout,
};
use common::transport::{ActorPorts, Capacity, LearnerPorts, cleanup_dead_nodes};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const OBS: usize = 4;
const ACT: usize = 2;
const NP: usize = 10;
const CHILD_ENV: &str = "GO1TRPO_TEST_CHILD";
const WAIT: Duration = Duration::from_secs(15);

fn run_name(tag: &str) -> String {
    format!("test-{}-{tag}", std::process::id())
}

fn weights_layout() -> WeightsLayout {
    WeightsLayout {
        n_policy_params: NP,
        obs_dim: OBS,
    }
}

fn cap() -> Capacity {
    Capacity::for_children(2).unwrap()
}

fn max_chunk() -> ChunkLayout {
    ChunkLayout {
        steps: 64,
        obs_dim: OBS,
        act_dim: ACT,
    }
}

fn params(version: u64) -> Vec<f64> {
    (0..NP).map(|i| version as f64 * 100.0 + i as f64).collect()
}

/// The config digest the test actors stamp and the test learner expects.
const DIGEST: [u8; 20] = [3; 20];

fn expect(version: u64) -> ChunkExpect {
    ChunkExpect {
        policy_version: version,
        obs_dim: OBS,
        act_dim: ACT,
        max_steps: 64,
        config_digest: DIGEST,
    }
}

fn spawn_child(mode: &str, run: &str) -> std::process::Child {
    Command::new(std::env::current_exe().unwrap())
        .args(["child_entry", "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, format!("{mode}:{run}"))
        .stdout(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Child side: a real actor process. Does nothing in a normal test run.
#[test]
fn child_entry() {
    let Ok(spec) = std::env::var(CHILD_ENV) else {
        return;
    };
    let (mode, run) = spec.split_once(':').unwrap();
    let mut ports = ActorPorts::open(run, 7, max_chunk(), DIGEST).unwrap();
    match mode {
        "actor" => child_actor(&mut ports),
        "hang" => {
            ports.heartbeat(0, 0).unwrap();
            println!("READY");
            // The parent kills us with SIGKILL; the timeout only bounds a broken parent.
            let _ = ports.wait_weights(Some(u64::MAX - 1), Duration::from_secs(30));
        }
        other => panic!("unknown child mode {other}"),
    }
}

/// Receives weights published before it existed, answers with a chunk computed from them, then
/// waits for the next version (event wake-up) and answers again.
fn child_actor(ports: &mut ActorPorts) {
    let w = ports.wait_weights(None, WAIT).unwrap().expect("no weights");
    let version = w.version();
    assert_eq!(version, 3, "late joiner must get the latest weights");
    assert!(w.is_consistent());
    assert_eq!(w.params(), params(3).as_slice());
    assert_eq!(w.obs_mean(), &[0.5; OBS]);
    assert_eq!(w.obs_m2(), &[2.0; OBS]);
    assert_eq!(w.header().act_dim as usize, ACT);
    let p0 = w.params()[1];
    let mut chunk = ports.loan_chunk(5).unwrap();
    {
        let mut b = chunk.blocks_mut();
        for t in 0..5 {
            for (j, o) in b.obs_row(t).iter_mut().enumerate() {
                *o = p0 + (t * 10 + j) as f64;
            }
            b.next_obs_row(t).fill(-(t as f64));
            b.action_row(t).fill(0.25 * t as f64);
            b.logp[t] = -(t as f64) - 0.5;
            b.rewards[t] = t as f64;
        }
        b.terminated[2] = 1.0;
        b.end_episode(2, 6.5, 0.75, 3);
        b.truncated[4] = 1.0;
        b.end_episode(4, 2.0, 0.5, 2);
    }
    let h = chunk.header_mut();
    h.policy_version = version;
    h.episodes_finished = 2;
    h.falls = 1;
    h.truncations = 1;
    ports.send_chunk(chunk).unwrap();

    let w = ports
        .wait_weights(Some(version), WAIT)
        .unwrap()
        .expect("no newer weights");
    assert_eq!(w.version(), 4);
    assert_eq!(w.header().flags & WEIGHTS_FLAG_STOP, WEIGHTS_FLAG_STOP);
    let mut chunk = ports.loan_chunk(1).unwrap();
    chunk.header_mut().policy_version = 4;
    chunk.blocks_mut().rewards[0] = 42.0;
    ports.send_chunk(chunk).unwrap();
}

fn wait_valid_chunk(learner: &LearnerPorts, version: u64) -> common::transport::ReceivedChunk {
    let deadline = Instant::now() + WAIT;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(!left.is_zero(), "no chunk of version {version} in time");
        if let Some(c) = learner.wait_chunk(left).unwrap() {
            return c;
        }
    }
}

#[test]
fn late_actor_process_gets_latest_weights_and_chunks_come_back() {
    let run = run_name("xproc");
    let learner = LearnerPorts::open(&run, weights_layout(), max_chunk(), cap()).unwrap();
    let (mean, std) = (vec![0.5; OBS], vec![2.0; OBS]);
    // Two versions before the actor exists: it must see only the latest.
    learner.publish_weights(2, &params(2), &mean, &std).unwrap();
    learner.publish_weights(3, &params(3), &mean, &std).unwrap();
    let mut child = spawn_child("actor", &run);

    let c = wait_valid_chunk(&learner, 3);
    let v = c.validate(&expect(3)).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(c.header().actor_id, 7);
    assert_eq!(c.header().actor_pid, child.id());
    assert_eq!(c.header().seq, 0);
    let eps: Vec<_> = v.episodes().map(|e| (e.ret, e.length, e.fell)).collect();
    assert_eq!(eps, [(6.5, 3, true), (2.0, 2, false)]);
    assert_eq!(v.obs_row(3), &[331.0, 332.0, 333.0, 334.0]);
    assert_eq!(v.next_obs_row(4), &[-4.0; OBS]);
    assert_eq!(v.action_row(2), &[0.5, 0.5]);
    assert_eq!(v.logp, &[-0.5, -1.5, -2.5, -3.5, -4.5]);
    assert_eq!(v.rewards, &[0.0, 1.0, 2.0, 3.0, 4.0]);
    assert_eq!(v.terminated, &[0.0, 0.0, 1.0, 0.0, 0.0]);
    assert_eq!(v.truncated, &[0.0, 0.0, 0.0, 0.0, 1.0]);
    drop(c);

    let header = WeightsHeader {
        version: 4,
        flags: WEIGHTS_FLAG_STOP,
        ..Default::default()
    };
    learner
        .publish_weights_with(header, &params(4), &mean, &std)
        .unwrap();
    let c = wait_valid_chunk(&learner, 4);
    let v = c.validate(&expect(4)).unwrap();
    assert_eq!(v.rewards, &[42.0]);
    assert_eq!(c.header().seq, 1);
    assert!(child.wait().unwrap().success(), "child actor failed");
}

#[test]
fn killed_actor_is_seen_dead_and_its_resources_are_cleaned() {
    let run = run_name("kill");
    let learner = LearnerPorts::open(&run, weights_layout(), max_chunk(), cap()).unwrap();
    // a second run whose dead actor must survive the first run's cleanup
    let other_run = run_name("kill-other");
    let other = LearnerPorts::open(&other_run, weights_layout(), max_chunk(), cap()).unwrap();
    let wait_ready = |child: &mut std::process::Child| {
        let mut out = BufReader::new(child.stdout.take().unwrap());
        let mut line = String::new();
        while !line.contains("READY") {
            line.clear();
            assert!(out.read_line(&mut line).unwrap() > 0, "child ended early");
        }
    };
    let mut child = spawn_child("hang", &run);
    wait_ready(&mut child);
    let mut other_child = spawn_child("hang", &other_run);
    wait_ready(&mut other_child);
    other_child.kill().unwrap();
    other_child.wait().unwrap();
    let alive = learner.actor_nodes().unwrap();
    assert_eq!(alive.len(), 1);
    assert!(alive[0].alive && alive[0].actor_id == 7 && alive[0].pid == child.id());
    let mut beats = Vec::new();
    learner.drain_heartbeats(|h| beats.push(*h)).unwrap();
    assert_eq!(beats.len(), 1);
    assert_eq!((beats[0].actor_id, beats[0].pid), (7, child.id()));

    child.kill().unwrap(); // SIGKILL: no destructor runs
    child.wait().unwrap();
    let dead = learner.actor_nodes().unwrap();
    assert_eq!(dead.len(), 1);
    assert!(!dead[0].alive, "a SIGKILLed actor must be reported dead");

    let (cleaned, failed) = cleanup_dead_nodes(&run).unwrap();
    assert_eq!((cleaned, failed), (1, 0));
    assert!(learner.actor_nodes().unwrap().is_empty());
    // The run still works after the cleanup: a new actor joins and sends.
    let mut actor = ActorPorts::open(&run, 8, max_chunk(), DIGEST).unwrap();
    let mut c = actor.loan_chunk(1).unwrap();
    c.header_mut().policy_version = 1;
    actor.send_chunk(c).unwrap();
    let c = wait_valid_chunk(&learner, 1);
    assert_eq!(c.header().actor_id, 8);
    // the other run's dead actor was touched neither by the cleanup nor by the creation of a new
    // node (iceoryx2's machine-wide sweep is off); its own run's cleanup removes it
    let o = other.actor_nodes().unwrap();
    assert!(o.len() == 1 && !o[0].alive, "{o:?}");
    assert_eq!(cleanup_dead_nodes(&other_run).unwrap(), (1, 0));
    assert!(other.actor_nodes().unwrap().is_empty());
}

#[test]
fn malformed_and_stale_chunks_are_refused_with_reasons() {
    let run = run_name("bad");
    let learner = LearnerPorts::open(&run, weights_layout(), max_chunk(), cap()).unwrap();
    let mut actor = ActorPorts::open(&run, 1, max_chunk(), DIGEST).unwrap();

    let mut c = actor.loan_chunk(3).unwrap();
    c.header_mut().policy_version = 5;
    c.blocks_mut().rewards[1] = f64::NAN;
    actor.send_chunk(c).unwrap();
    let mut c = actor.loan_chunk(3).unwrap();
    c.header_mut().policy_version = 4;
    actor.send_chunk(c).unwrap();
    let mut c = actor.loan_chunk(3).unwrap();
    c.header_mut().policy_version = 5;
    c.header_mut().steps = 4; // header claims more than the payload holds
    actor.send_chunk(c).unwrap();

    let e1 = wait_valid_chunk(&learner, 5).validate(&expect(5)).err();
    assert!(
        matches!(e1, Some(ChunkError::NonFinite { index: 1, .. })),
        "{e1:?}"
    );
    let e2 = wait_valid_chunk(&learner, 5)
        .validate(&expect(5))
        .unwrap_err();
    assert!(e2.is_stale(), "{e2}");
    let e3 = wait_valid_chunk(&learner, 5)
        .validate(&expect(5))
        .unwrap_err();
    assert!(matches!(e3, ChunkError::LengthMismatch { .. }), "{e3}");
    // Nothing else arrives: the wait times out instead of hanging.
    assert!(
        learner
            .wait_chunk(Duration::from_millis(50))
            .unwrap()
            .is_none()
    );
}

#[test]
fn weights_published_before_join_reach_an_in_process_actor() {
    let run = run_name("late");
    let learner = LearnerPorts::open(&run, weights_layout(), max_chunk(), cap()).unwrap();
    let (mean, std) = (vec![0.0; OBS], vec![1.0; OBS]);
    for v in 1..=3 {
        learner.publish_weights(v, &params(v), &mean, &std).unwrap();
    }
    let mut actor = ActorPorts::open(&run, 2, max_chunk(), DIGEST).unwrap();
    learner.poll().unwrap();
    let w = actor
        .wait_weights(None, Duration::from_secs(5))
        .unwrap()
        .unwrap();
    assert_eq!(w.version(), 3);
    assert_eq!(w.params(), params(3).as_slice());
    // No newer weights: a timed wait returns None.
    assert!(
        actor
            .wait_weights(Some(3), Duration::from_millis(50))
            .unwrap()
            .is_none()
    );
    // Wrong sizes are refused before anything is published.
    assert!(
        learner
            .publish_weights(4, &params(4)[..3], &mean, &std)
            .is_err()
    );
}

/// `heartbeat_if_due` sends when no beat went out yet or `every` has passed since the last
/// one, whichever of it and `heartbeat` sent that, and says whether it sent.
#[test]
fn a_heartbeat_is_due_once_the_interval_has_passed_since_the_last_beat() {
    let run = run_name("due");
    let learner = LearnerPorts::open(&run, weights_layout(), max_chunk(), cap()).unwrap();
    let long = Duration::from_secs(3600);
    let mut actor = ActorPorts::open(&run, 4, max_chunk(), DIGEST).unwrap();
    assert!(
        actor.heartbeat_if_due(1, 10, long).unwrap(),
        "none sent yet"
    );
    assert!(!actor.heartbeat_if_due(1, 11, long).unwrap());
    std::thread::sleep(Duration::from_millis(30));
    assert!(
        actor
            .heartbeat_if_due(2, 20, Duration::from_millis(20))
            .unwrap()
    );
    assert!(!actor.heartbeat_if_due(2, 21, long).unwrap());
    // a beat sent by `heartbeat` counts as the last one too
    let mut other = ActorPorts::open(&run, 5, max_chunk(), DIGEST).unwrap();
    other.heartbeat(3, 30).unwrap();
    assert!(!other.heartbeat_if_due(3, 31, long).unwrap());
    let mut beats = Vec::new();
    learner
        .drain_heartbeats(|h| beats.push((h.actor_id, h.seq, h.policy_version, h.env_steps)))
        .unwrap();
    beats.sort();
    assert_eq!(beats, [(4, 0, 1, 10), (4, 1, 2, 20), (5, 0, 3, 30)]);
}

/// iceoryx2 files under /dev/shm: name → (mode, size).
fn shm_files(run: &str) -> std::collections::HashMap<String, (u32, u64)> {
    use std::os::unix::fs::PermissionsExt;
    let prefix = common::transport::shm_prefix(run).unwrap();
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| {
            let e = e.ok()?;
            let name = e.file_name().to_string_lossy().into_owned();
            let meta = e.metadata().ok()?;
            name.starts_with(&prefix)
                .then_some((name, (meta.permissions().mode(), meta.len())))
        })
        .collect()
}

/// Every segment our services create (data, management, dynamic config, connections, events) is
/// owner-only, and carries the run's prefix. That includes iceoryx2's node-id counter
/// (`*.global_mgmt`), which iceoryx2 0.10 always creates world read/write
/// (`enable_global_access(true)`, not configurable) and every node creation closes.
#[test]
fn shared_memory_segments_are_owner_only() {
    let run = run_name("perm");
    let learner = LearnerPorts::open(&run, weights_layout(), max_chunk(), cap()).unwrap();
    let mut actor = ActorPorts::open(&run, 3, max_chunk(), DIGEST).unwrap();
    learner
        .publish_weights(1, &params(1), &[0.0; OBS], &[1.0; OBS])
        .unwrap();
    let c = actor.loan_chunk(2).unwrap();
    actor.send_chunk(c).unwrap();
    let after = shm_files(&run);
    let mut checked = 0;
    let mut counter = false;
    for (name, (mode, size)) in &after {
        if name.ends_with(".global_mgmt") {
            assert!(*size <= 64, "/dev/shm/{name} holds {size} bytes");
            counter = true;
        }
        assert_eq!(
            mode & 0o077,
            0,
            "/dev/shm/{name} has mode {:o}: group/other access",
            mode & 0o777
        );
        checked += 1;
    }
    assert!(counter, "no node counter of the run");
    assert!(
        checked >= 4,
        "expected new iceoryx2 segments, saw {checked}"
    );
}
