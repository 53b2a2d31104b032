//! `actor host`: this host's actors for a learner on another host. It becomes
//! `go1-bridge host` (built beside this binary, in the `bridge` crate, so that Zenoh stays
//! out of the actor's build) with the same arguments.

use anyhow::Context;
use std::os::unix::process::CommandExt;

#[derive(Debug, clap::Args)]
pub struct HostArgs {
    /// The arguments of `go1-bridge host`: --connect tcp/HOST:PORT --actors N
    /// --credentials FILE [--host-id K] [--envs E].
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    args: Vec<String>,
}

pub fn run(args: &HostArgs) -> anyhow::Result<()> {
    let bridge = std::env::current_exe()
        .context("this binary's path")?
        .with_file_name("go1-bridge");
    let err = std::process::Command::new(&bridge)
        .arg("host")
        .args(&args.args)
        .exec();
    Err(err).with_context(|| {
        format!(
            "run {} (build it: cargo build --release -p bridge)",
            bridge.display()
        )
    })
}
