//! `go1-bridge host` (`actor host`): an actor host. It connects to the learner's bridge,
//! takes the run's config from it, starts `--actors` local actors on this host's own
//! iceoryx2 services (for which it stands in as the learner), carries their chunks and
//! heartbeats to the learner and the learner's weights to them, with the share table cut
//! down to this host's entries (their pids moved back from the host's range, see
//! [`crate::pids`]). The link may break and come back (Zenoh reconnects; the latest weights
//! are asked for again); the host ends when the learner publishes its stop flag, or on
//! SIGINT/SIGTERM.

use crate::auth::Credentials;
use crate::link::{self, End, KEY_CONFIG, KEY_WEIGHTS};
use crate::local_actors::LocalActors;
use crate::stats::LinkStats;
use crate::{pids, wire};
use anyhow::Context;
use common::msg::{ChunkLayout, WEIGHTS_FLAG_STOP, WeightsHeader, WeightsLayout};
use common::transport::{Capacity, LearnerPorts, Waker};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(Debug, clap::Args)]
pub struct HostArgs {
    /// The learner's bridge, e.g. tcp/10.0.0.1:7447.
    #[arg(long)]
    connect: String,
    /// Actors to run on this host.
    #[arg(long)]
    actors: usize,
    /// The run's credentials (a copy of the learner's `go1-bridge credentials` file).
    #[arg(long)]
    credentials: Option<PathBuf>,
    /// This host's id, 1-511, unique among the run's hosts.
    #[arg(long, default_value_t = 1)]
    host_id: u16,
    /// Environments per actor (overrides the config's `actor.envs`).
    #[arg(long)]
    envs: Option<usize>,
}

/// How long the host waits for weights before it asks for the latest again.
const ASK_AFTER: Duration = Duration::from_secs(2);

/// One decoded weights message, with its latency over the link.
struct Incoming {
    header: WeightsHeader,
    body: Vec<f64>,
}

pub fn run(args: &HostArgs, stop: Arc<AtomicBool>) -> anyhow::Result<()> {
    anyhow::ensure!(
        (1..=pids::MAX_HOST).contains(&args.host_id),
        "--host-id must be 1-{}",
        pids::MAX_HOST
    );
    anyhow::ensure!(args.actors >= 1, "--actors must be at least 1");
    let creds = args
        .credentials
        .as_deref()
        .map(Credentials::load)
        .transpose()?;
    if creds.is_none() {
        tracing::warn!("no --credentials: a learner's bridge refuses this host");
    }
    let session = link::open(link::config(&End::Connect {
        endpoint: &args.connect,
        credentials: creds.as_ref(),
    })?)?;
    let run = format!("go1host{}", args.host_id);
    let stats = Arc::new(LinkStats::default());
    // weights as they arrive, from Zenoh's thread
    let (raw_tx, raw_rx) = mpsc::channel::<Vec<u8>>();
    let _sub = session
        .declare_subscriber(KEY_WEIGHTS)
        .callback(move |s| {
            let _ = raw_tx.send(s.payload().to_bytes().into_owned());
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("declare weights subscriber: {e}"))?;
    tracing::info!(
        "host {} connecting to {} with {} actor(s)",
        args.host_id,
        args.connect,
        args.actors
    );
    let Some(cfg_text) = fetch_config(&session, &stop)? else {
        return Ok(());
    };
    let cfg_path = common::config::run_config_path(&run);
    common::private::private_dir(&common::private::user_dir()?.join("runs"))?;
    if let Some(dir) = cfg_path.parent() {
        common::private::private_dir(dir).context("the host's run directory")?;
    }
    common::private::write_new(&cfg_path, &cfg_text)?;
    // the learner's config is untrusted input too: it must load and validate here
    let cfg = common::config::Config::load(&cfg_path)?;
    tracing::info!("took the run's config from the learner's bridge");
    let first = loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(());
        }
        match raw_rx.recv_timeout(ASK_AFTER) {
            Ok(b) => match wire::decode_weights(&b) {
                Ok((header, body)) => {
                    stats.weights_in(b.len(), header.sent_at_ns);
                    break Incoming { header, body };
                }
                Err(e) => tracing::warn!("refused weights from the link: {e}"),
            },
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if let Some(w) = ask_weights(&session) {
                    break w;
                }
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => anyhow::bail!("the link closed"),
        }
    };
    let h = first.header;
    let ports = LearnerPorts::open(
        &run,
        WeightsLayout {
            n_policy_params: h.n_policy_params as usize,
            obs_dim: h.obs_dim as usize,
        },
        ChunkLayout {
            steps: cfg.trpo.batch_steps,
            obs_dim: cfg.obs_dim(),
            act_dim: cfg.act_dim(),
        },
        Capacity::for_children(args.actors)?,
    )?;
    let (w_tx, w_rx) = mpsc::channel::<Incoming>();
    w_tx.send(first).ok();
    let down = {
        let (session, run, stop, stats) =
            (session.clone(), run.clone(), stop.clone(), stats.clone());
        std::thread::spawn(move || downlink(&session, &run, &stop, &stats, raw_rx, w_tx))
    };
    let mut actors = LocalActors::new(&run, args.host_id, args.envs);
    let result = serve_actors(args, &session, &ports, &stop, &stats, &w_rx, &mut actors);
    stop.store(true, Ordering::Relaxed);
    actors.stop_all(Duration::from_secs(5));
    let _ = down.join();
    println!("{}", stats.summary_json(args.host_id));
    result
}

/// Asks the learner's bridge for the run's config until it answers; `None` on a signal.
fn fetch_config(session: &zenoh::Session, stop: &AtomicBool) -> anyhow::Result<Option<Vec<u8>>> {
    let mut told = false;
    while !stop.load(Ordering::Relaxed) {
        let replies = session
            .get(KEY_CONFIG)
            .timeout(Duration::from_secs(1))
            .wait()
            .map_err(|e| anyhow::anyhow!("query the config: {e}"))?;
        while let Ok(reply) = replies.recv() {
            match reply.result() {
                Ok(sample) => return Ok(Some(sample.payload().to_bytes().into_owned())),
                Err(e) if !told => {
                    let why = String::from_utf8_lossy(&e.payload().to_bytes()).into_owned();
                    tracing::info!("the learner's bridge answered: {why}");
                    told = true;
                }
                Err(_) => {}
            }
        }
        if !told {
            tracing::info!("waiting for the learner's bridge to answer");
            told = true;
        }
        // a query that found no one returns at once: do not ask in a tight loop
        std::thread::sleep(Duration::from_millis(500));
    }
    Ok(None)
}

/// The latest weights, asked of the learner's bridge (after a silence, or a reconnection).
fn ask_weights(session: &zenoh::Session) -> Option<Incoming> {
    let replies = session
        .get(KEY_WEIGHTS)
        .timeout(Duration::from_secs(1))
        .wait()
        .ok()?;
    while let Ok(reply) = replies.recv() {
        if let Ok(sample) = reply.result() {
            match wire::decode_weights(&sample.payload().to_bytes()) {
                Ok((header, body)) => return Some(Incoming { header, body }),
                Err(e) => tracing::warn!("refused weights from the link: {e}"),
            }
        }
    }
    None
}

/// Zenoh's weights to the main loop, waking it through the local `to_learner` event; after
/// [`ASK_AFTER`] without weights it asks for the latest.
fn downlink(
    session: &zenoh::Session,
    run: &str,
    stop: &AtomicBool,
    stats: &LinkStats,
    raw: mpsc::Receiver<Vec<u8>>,
    out: mpsc::Sender<Incoming>,
) {
    let waker = match Waker::open(run, "host") {
        Ok(w) => w,
        Err(e) => {
            tracing::error!("{e}");
            stop.store(true, Ordering::Relaxed);
            return;
        }
    };
    let mut last = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        let got = match raw.recv_timeout(Duration::from_millis(500)) {
            Ok(b) => match wire::decode_weights(&b) {
                Ok((header, body)) => {
                    stats.weights_in(b.len(), header.sent_at_ns);
                    Some(Incoming { header, body })
                }
                Err(e) => {
                    tracing::warn!("refused weights from the link: {e}");
                    None
                }
            },
            Err(mpsc::RecvTimeoutError::Timeout) if last.elapsed() >= ASK_AFTER => {
                last = Instant::now();
                ask_weights(session)
            }
            Err(mpsc::RecvTimeoutError::Timeout) => None,
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        };
        if let Some(w) = got {
            last = Instant::now();
            if out.send(w).is_err() {
                break;
            }
            if let Err(e) = waker.wake() {
                tracing::warn!("waking the host's loop: {e}");
            }
        }
    }
}

/// The host's loop: local chunks and heartbeats up the link, weights down to the actors,
/// the actors kept running.
fn serve_actors(
    args: &HostArgs,
    session: &zenoh::Session,
    ports: &LearnerPorts,
    stop: &AtomicBool,
    stats: &LinkStats,
    weights: &mpsc::Receiver<Incoming>,
    actors: &mut LocalActors,
) -> anyhow::Result<()> {
    use zenoh::qos::CongestionControl::Block;
    let chunk_pub = session
        .declare_publisher(link::host_key(args.host_id, "chunk"))
        .congestion_control(Block)
        .wait()
        .map_err(|e| anyhow::anyhow!("declare chunk publisher: {e}"))?;
    let beat_pub = session
        .declare_publisher(link::host_key(args.host_id, "beat"))
        .congestion_control(Block)
        .wait()
        .map_err(|e| anyhow::anyhow!("declare heartbeat publisher: {e}"))?;
    let mut seen: Option<(u64, u64)> = None;
    let mut stopping = false;
    actors.start_missing(args.actors)?;
    loop {
        while let Some(chunk) = ports.try_chunk()? {
            let bytes = wire::encode_chunk(chunk.header(), chunk.body());
            stats.chunk_out(bytes.len(), chunk.header().steps);
            drop(chunk);
            chunk_pub
                .put(bytes)
                .wait()
                .map_err(|e| anyhow::anyhow!("send a chunk: {e}"))?;
        }
        let mut beats = Vec::new();
        ports.drain_heartbeats(|hb| beats.push(wire::encode_heartbeat(hb)))?;
        for b in beats {
            stats.beat_out(b.len());
            beat_pub
                .put(b)
                .wait()
                .map_err(|e| anyhow::anyhow!("send a heartbeat: {e}"))?;
        }
        while let Ok(w) = weights.try_recv() {
            let key = (w.header.version, w.header.sent_at_ns);
            if seen == Some(key) {
                continue;
            }
            seen = Some(key);
            stopping |= w.header.flags & WEIGHTS_FLAG_STOP != 0;
            if let Err(e) = publish_local(ports, args.host_id, &w) {
                tracing::warn!("weights version {} not passed on: {e:#}", w.header.version);
            }
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(());
        }
        if stopping {
            if actors.all_exited() {
                tracing::info!("the learner stopped and every local actor exited");
                return Ok(());
            }
        } else {
            actors.restart_dead(args.actors)?;
        }
        if !ports.wait_event(Duration::from_millis(200))? {
            return Ok(());
        }
    }
}

/// Publishes weights from the link to the local actors, with the share table cut down to
/// this host's entries (local pids).
fn publish_local(ports: &LearnerPorts, host: u16, w: &Incoming) -> anyhow::Result<()> {
    let h = w.header;
    let np = h.n_policy_params as usize;
    let od = h.obs_dim as usize;
    let (params, rest) = w.body.split_at(np);
    let (mean, rest) = rest.split_at(od);
    let (m2, table) = rest.split_at(od);
    let shares: Vec<(u32, usize)> = table
        .chunks_exact(2)
        .filter_map(|e| {
            let (pid, steps) = (e[0], e[1]);
            let ok = pid.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&pid);
            let steps_ok = steps.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&steps);
            if !(ok && steps_ok) {
                return None;
            }
            Some((pids::local_pid(host, pid as u32)?, steps as usize))
        })
        .collect();
    let mut header = h;
    if h.n_shares > 0 && shares.is_empty() {
        // the learner asked nothing of this host: no table would mean "everyone collects"
        header.steps_per_actor = 0;
    }
    ports.publish_weights_shared(header, params, mean, m2, &shares)?;
    Ok(())
}
