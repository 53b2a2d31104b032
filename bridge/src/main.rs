//! `go1-bridge`: carries one run's services between hosts over Zenoh. On the learner's
//! host `serve` listens for actor hosts; on another host `host` runs actors locally on
//! iceoryx2 and carries their chunks, heartbeats and weights over the link;
//! `credentials` creates the run's user/password file. Inside a host everything stays
//! zero-copy shared memory; only the link copies.
//!
//! Modules: `auth` (credentials), `link` (Zenoh config and keys), `wire` (message bytes),
//! `pids` (remote pid ranges), `serve` and `host` (the two ends), `local_actors` (the
//! host's actor processes), `stats` (the host's link counters), `slice` (a short scheduler
//! slice for the bridge's threads).

mod auth;
mod host;
mod link;
mod local_actors;
mod pids;
mod serve;
mod slice;
mod stats;
mod wire;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

#[derive(Parser)]
#[command(
    name = "go1-bridge",
    version,
    about = "Actors on other hosts over Zenoh"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// On the learner's host: listen for actor hosts of the run in --run-dir.
    Serve(serve::ServeArgs),
    /// On another host: run --actors actors for the learner behind --connect.
    Host(host::HostArgs),
    /// Create (or replace: older copies are then refused) the run's credentials file.
    Credentials {
        /// Where to write them (mode 0600); copy the file to each actor host.
        #[arg(long)]
        out: PathBuf,
        /// The user name.
        #[arg(long, default_value = "go1trpo")]
        user: String,
    },
}

fn stop_flag() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [
        signal_hook::consts::SIGINT,
        signal_hook::consts::SIGTERM,
        signal_hook::consts::SIGHUP,
    ] {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    Ok(stop)
}

fn main() -> ExitCode {
    let cmd = Cli::parse().cmd;
    let name = match &cmd {
        Cmd::Serve(_) => "bridge serve",
        Cmd::Host(_) => "bridge host",
        Cmd::Credentials { .. } => "bridge",
    };
    common::log::init_with(name, link::LOG_FILTER);
    common::private::owner_only_umask();
    if !matches!(cmd, Cmd::Credentials { .. }) {
        // before Zenoh starts its threads, which inherit it
        slice::request_short();
    }
    let result = match cmd {
        Cmd::Serve(args) => stop_flag().and_then(|s| serve::run(&args, s)),
        Cmd::Host(args) => stop_flag().and_then(|s| host::run(&args, s)),
        Cmd::Credentials { out, user } => auth::Credentials::generate(&user)
            .and_then(|c| c.save(&out))
            .map_err(Into::into)
            .map(|()| eprintln!("wrote {}", out.display())),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("go1-bridge: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
