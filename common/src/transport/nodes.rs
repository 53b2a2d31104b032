//! The nodes of a run as iceoryx2's node monitoring sees them: which are alive, and the
//! cleanup of the stale resources of dead ones, limited to the run.

use super::names::quiet_logs;
use super::{Ipc, IpcError, RunNames, ipc_err};
use core::time::Duration;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

/// iceoryx2's global config with its machine-wide dead-node sweeps turned off: by default every
/// node creation and destruction removes the stale resources of *every* dead node on the machine,
/// other programs' and other runs' included. What stays on is the sweep of dead nodes inside a
/// service when it is opened, which only touches this run's services; the rest is done by
/// [`cleanup_dead_nodes`], limited to the run.
pub(super) fn node_config() -> &'static Config {
    static CONFIG: std::sync::OnceLock<Config> = std::sync::OnceLock::new();
    CONFIG.get_or_init(|| {
        let mut c = Config::global_config().clone();
        c.global.node.cleanup_dead_nodes_on_creation = false;
        c.global.node.cleanup_dead_nodes_on_destruction = false;
        c
    })
}

/// Removes the stale resources (shared memory, ports, node entries) of the dead iceoryx2 nodes of
/// run `run` only (nodes named `go1trpo/<run>/…`), e.g. of a learner or actor of this run killed
/// with SIGKILL. Nodes of other runs and other programs are left alone. The learner calls it at
/// start and whenever one of its actors died. Returns how many dead nodes were cleaned and how
/// many could not be.
pub fn cleanup_dead_nodes(run: &str) -> Result<(u64, u64), IpcError> {
    quiet_logs();
    let names = RunNames::new(run)?;
    let mut cleaned = 0;
    let mut failed = 0;
    Node::<Ipc>::list(node_config(), |state| {
        if let NodeState::Dead(view) = state {
            let ours = view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str().starts_with(&names.prefix));
            if ours {
                match view.blocking_remove_stale_resources(Duration::from_secs(1)) {
                    Ok(()) => cleaned += 1,
                    Err(_) => failed += 1,
                }
            }
        }
        CallbackProgression::Continue
    })
    .map_err(ipc_err("list nodes"))?;
    Ok((cleaned, failed))
}

/// Liveness of one actor node of the run, as iceoryx2's node monitoring reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActorNode {
    /// Actor id from the node name.
    pub actor_id: u32,
    /// Process id of the node.
    pub pid: u32,
    /// False when the process died without removing its node (crash, kill -9).
    pub alive: bool,
}

pub(super) fn run_nodes(names: &RunNames) -> Result<Vec<(String, u32, bool)>, IpcError> {
    let mut out = Vec::new();
    Node::<Ipc>::list(Config::global_config(), |state| {
        let entry = match &state {
            NodeState::Alive(v) => v.details().as_ref().map(|d| (d, true)),
            NodeState::Dead(v) => v.details().as_ref().map(|d| (d, false)),
            _ => None,
        };
        if let Some((d, alive)) = entry
            && d.name().as_str().starts_with(&names.prefix)
        {
            out.push((
                d.name().as_str().to_owned(),
                d.process_id().value() as u32,
                alive,
            ));
        }
        CallbackProgression::Continue
    })
    .map_err(ipc_err("list nodes"))?;
    Ok(out)
}
