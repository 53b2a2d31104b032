//! Measures the iceoryx2 message layer across two processes with the paper's sizes
//! (policy 36 → 128 → 128 → 12 plus 12 log σ, normalization of 36, chunks of 400 steps):
//!
//! * weights publish → actor wake-up (`sent_at_ns` of the weights header to the return of
//!   `wait_weights` in the actor process),
//! * a 400-step chunk written in place into the loaned sample (actor side: loan + fill + send),
//! * chunk send → learner receipt (`sent_at_ns` of the chunk header to the return of
//!   `wait_chunk` in the learner process).
//!
//! Run: `cargo run -p common --example ipc_latency [-- ITERATIONS]`. The example re-runs itself as
//! the actor process.

use common::msg::{
    ChunkExpect, ChunkLayout, WEIGHTS_FLAG_STOP, WeightsHeader, WeightsLayout, mlp_param_count,
};
use common::transport::{ActorPorts, Capacity, LearnerPorts};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

const OBS: usize = 36;
const ACT: usize = 12;
const STEPS: usize = 400;
const TIMEOUT: Duration = Duration::from_secs(10);

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

fn chunk_layout() -> ChunkLayout {
    ChunkLayout {
        steps: STEPS,
        obs_dim: OBS,
        act_dim: ACT,
    }
}

fn summary(name: &str, mut us: Vec<f64>) {
    us.sort_by(f64::total_cmp);
    let q = |p: f64| us[((us.len() - 1) as f64 * p).round() as usize];
    println!(
        "{name}: n={} median={:.1} us p90={:.1} us p99={:.1} us max={:.1} us",
        us.len(),
        q(0.5),
        q(0.9),
        q(0.99),
        q(1.0)
    );
}

fn actor(run: &str) {
    let mut ports = ActorPorts::open(run, 0, chunk_layout(), [0; 20]).unwrap();
    let mut wake = Vec::new();
    let mut write = Vec::new();
    let mut last = None;
    loop {
        let w = ports
            .wait_weights(last, TIMEOUT)
            .unwrap()
            .expect("weights timeout");
        let woke = now_ns();
        wake.push((woke.saturating_sub(w.header().sent_at_ns)) as f64 / 1e3);
        let (version, stop, p) = (
            w.version(),
            w.header().flags & WEIGHTS_FLAG_STOP != 0,
            w.params()[0],
        );
        last = Some(version);
        if stop {
            break;
        }
        let t0 = Instant::now();
        let mut chunk = ports.loan_chunk(STEPS).unwrap();
        {
            let mut b = chunk.blocks_mut();
            for t in 0..STEPS {
                let x = p + t as f64;
                b.obs_row(t).fill(x);
                b.next_obs_row(t).fill(x + 1.0);
                b.action_row(t).fill(0.1);
                b.logp[t] = -1.0;
                b.rewards[t] = 1.0;
            }
        }
        chunk.header_mut().policy_version = version;
        ports.send_chunk(chunk).unwrap();
        write.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    wake.pop(); // the stop message is not followed by work
    summary("actor: weights publish -> actor wake-up", wake);
    summary("actor: loan + write 400 steps in place + send", write);
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--actor") {
        actor(&args[2]);
        return;
    }
    let iterations: u64 = args.get(1).map_or(300, |s| s.parse().unwrap());
    let run = format!("latency-{}", std::process::id());
    let n_params = mlp_param_count(&[OBS, 128, 128, ACT]) + ACT;
    let wl = WeightsLayout {
        n_policy_params: n_params,
        obs_dim: OBS,
    };
    let learner =
        LearnerPorts::open(&run, wl, chunk_layout(), Capacity::for_children(1).unwrap()).unwrap();
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--actor", &run])
        .spawn()
        .unwrap();
    let params = vec![0.5; n_params];
    let (mean, std) = (vec![0.0; OBS], vec![1.0; OBS]);
    let expect = |v| ChunkExpect {
        policy_version: v,
        obs_dim: OBS,
        act_dim: ACT,
        max_steps: STEPS,
        config_digest: [0; 20],
    };
    let mut receipt = Vec::new();
    let mut round = Vec::new();
    for v in 1..=iterations {
        let t0 = Instant::now();
        learner.publish_weights(v, &params, &mean, &std).unwrap();
        let chunk = learner
            .wait_chunk(TIMEOUT)
            .unwrap()
            .unwrap_or_else(|| panic!("no chunk for version {v}"));
        let got = now_ns();
        receipt.push(got.saturating_sub(chunk.header().sent_at_ns) as f64 / 1e3);
        round.push(t0.elapsed().as_secs_f64() * 1e6);
        let view = chunk.validate(&expect(v)).unwrap();
        assert_eq!(view.obs_row(STEPS - 1)[0], 0.5 + (STEPS - 1) as f64);
    }
    let stop = WeightsHeader {
        version: iterations + 1,
        flags: WEIGHTS_FLAG_STOP,
        ..Default::default()
    };
    learner
        .publish_weights_with(stop, &params, &mean, &std)
        .unwrap();
    assert!(child.wait().unwrap().success());
    println!(
        "sizes: weights {} f64 ({} KiB), chunk {} f64 ({} KiB)",
        wl.len(),
        wl.len() * 8 / 1024,
        chunk_layout().len(),
        chunk_layout().len() * 8 / 1024
    );
    summary("learner: chunk send -> learner receipt", receipt);
    summary(
        "learner: publish -> chunk received (round trip incl. validation)",
        round,
    );
}
