//! `go1-bridge serve`: the learner host's end of the link. It listens for actor hosts
//! (user/password checked by Zenoh), answers their queries for the run's config and the
//! latest weights, carries the learner's weights to them, and publishes their chunks and
//! heartbeats into this host's services. What a host sends is decoded with length checks,
//! its pids are moved into that host's range ([`crate::pids`]), and the learner validates
//! every chunk exactly as a local actor's (layout, finite values, config digest, version).

use crate::link::{self, End, KEY_CONFIG, KEY_HOSTS, KEY_WEIGHTS};
use crate::{pids, wire};
use anyhow::Context;
use common::msg::{ChunkLayout, WEIGHTS_FLAG_STOP};
use common::transport::{RelayIn, RelayOut};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::Wait;

#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// The learner's run directory (`learner train --run-dir`).
    #[arg(long)]
    run_dir: PathBuf,
    /// Zenoh endpoint to listen on, e.g. tcp/10.0.0.1:7447.
    #[arg(long)]
    listen: String,
    /// The run's credentials (`go1-bridge credentials`): the peers admitted.
    #[arg(long)]
    credentials: PathBuf,
}

/// How long the relay waits for the learner's services, between tries.
const RETRY: Duration = Duration::from_millis(200);

pub fn run(args: &ServeArgs, stop: Arc<AtomicBool>) -> anyhow::Result<()> {
    // refuse a world-readable file before listening
    crate::auth::Credentials::load(&args.credentials)?;
    let run = learner::train::run_name(&args.run_dir);
    let session = link::open(link::config(&End::Listen {
        endpoint: &args.listen,
        dictionary: &args.credentials,
    })?)?;
    tracing::info!(
        "listening on {} for the actor hosts of run {run}",
        args.listen
    );
    let cfg_path = common::config::run_config_path(&run);
    let _config = session
        .declare_queryable(KEY_CONFIG)
        .callback(move |q| match std::fs::read(&cfg_path) {
            Ok(bytes) => {
                if let Err(e) = q.reply(KEY_CONFIG, bytes).wait() {
                    tracing::warn!("answering a config query: {e}");
                }
            }
            Err(e) => {
                tracing::info!("{}: {e} (no learner yet?)", cfg_path.display());
                let _ = q
                    .reply_err("no config yet: the learner has not started")
                    .wait();
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("declare config queryable: {e}"))?;
    let latest: Arc<Mutex<Option<Vec<u8>>>> = Arc::default();
    let cached = latest.clone();
    let _weights_q = session
        .declare_queryable(KEY_WEIGHTS)
        .callback(move |q| {
            let bytes = cached.lock().ok().and_then(|g| g.clone());
            if let Some(bytes) = bytes
                && let Err(e) = q.reply(KEY_WEIGHTS, bytes).wait()
            {
                tracing::warn!("answering a weights query: {e}");
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("declare weights queryable: {e}"))?;
    let inbound = {
        let (session, run, stop) = (session.clone(), run.clone(), stop.clone());
        std::thread::spawn(move || inbound(&session, &run, &stop))
    };
    let out = outbound(&session, &run, &stop, &latest);
    stop.store(true, Ordering::Relaxed);
    let inb = inbound
        .join()
        .map_err(|_| anyhow::anyhow!("the inbound thread panicked"))?;
    out.and(inb)
}

/// Opens a relay end once the learner created the run's services; `None` on a signal.
fn wait_open<T>(
    stop: &AtomicBool,
    mut open: impl FnMut() -> Result<T, common::transport::IpcError>,
) -> anyhow::Result<Option<T>> {
    let mut told = false;
    loop {
        match open() {
            Ok(p) => return Ok(Some(p)),
            // not there yet, or being created by the learner right now
            Err(e) if e.is_missing_service() || e.detail.contains("InCreation") => {
                if !told {
                    tracing::info!("waiting for the learner's services");
                    told = true;
                }
            }
            Err(e) => {
                tracing::warn!("{e}");
                return Err(e.into());
            }
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        std::thread::sleep(RETRY);
    }
}

/// The learner's weights to the hosts, until the learner publishes its stop flag or a
/// signal arrives.
fn outbound(
    session: &zenoh::Session,
    run: &str,
    stop: &AtomicBool,
    latest: &Mutex<Option<Vec<u8>>>,
) -> anyhow::Result<()> {
    let publisher = session
        .declare_publisher(KEY_WEIGHTS)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(|e| anyhow::anyhow!("declare weights publisher: {e}"))?;
    let Some(mut ports) = wait_open(stop, || RelayOut::open(run, "serve"))? else {
        return Ok(());
    };
    tracing::info!("carrying the learner's weights to the hosts");
    while !stop.load(Ordering::Relaxed) {
        let Some(w) = ports.wait_weights(Duration::from_millis(500))? else {
            continue;
        };
        let bytes = wire::encode_weights(w.header(), w.body());
        let stopping = w.header().flags & WEIGHTS_FLAG_STOP != 0;
        if let Ok(mut g) = latest.lock() {
            *g = Some(bytes.clone());
        }
        publisher
            .put(bytes)
            .wait()
            .map_err(|e| anyhow::anyhow!("publish weights: {e}"))?;
        if stopping {
            tracing::info!("the learner stopped; so does the link");
            // the hosts' queries for the stop flag are answered a little longer
            std::thread::sleep(Duration::from_secs(2));
            break;
        }
    }
    Ok(())
}

/// The hosts' chunks and heartbeats into this host's services.
fn inbound(session: &zenoh::Session, run: &str, stop: &AtomicBool) -> anyhow::Result<()> {
    let sub = session
        .declare_subscriber(KEY_HOSTS)
        .wait()
        .map_err(|e| anyhow::anyhow!("declare host subscriber: {e}"))?;
    let cfg = common::config::Config::load(&common::config::run_config_path(run));
    let max_chunk = cfg.map_or(
        ChunkLayout {
            steps: 1,
            obs_dim: 1,
            act_dim: 1,
        },
        |c| ChunkLayout {
            steps: c.trpo.batch_steps,
            obs_dim: c.obs_dim(),
            act_dim: c.act_dim(),
        },
    );
    let Some(ports) = wait_open(stop, || RelayIn::open(run, "serve", max_chunk))? else {
        return Ok(());
    };
    tracing::info!("carrying the hosts' chunks and heartbeats to the learner");
    let mut refused = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let Some(sample) = sub
            .recv_timeout(Duration::from_millis(500))
            .map_err(|e| anyhow::anyhow!("receive from the link: {e}"))?
        else {
            continue;
        };
        let key = sample.key_expr().as_str().to_string();
        let bytes = sample.payload().to_bytes();
        if let Err(e) = forward(&ports, &key, &bytes) {
            refused += 1;
            tracing::warn!("refused a message on {key} ({refused} so far): {e:#}");
        }
    }
    Ok(())
}

/// Decodes one message of a host and publishes it with its pid in the host's range.
fn forward(ports: &RelayIn, key: &str, bytes: &[u8]) -> anyhow::Result<()> {
    let (host, what) = link::parse_host_key(key).context("not a host key")?;
    let map = |pid| pids::remote_pid(host, pid).context("host id or pid out of range");
    match what {
        "chunk" => {
            let (mut h, body) = wire::decode_chunk(bytes)?;
            h.actor_pid = map(h.actor_pid)?;
            ports.forward_chunk(&h, &body)?;
        }
        "beat" => {
            let mut hb = wire::decode_heartbeat(bytes)?;
            hb.pid = map(hb.pid)?;
            ports.forward_heartbeat(&hb)?;
        }
        other => anyhow::bail!("unknown kind {other:?}"),
    }
    Ok(())
}
