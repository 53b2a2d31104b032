//! The names of one run's services and nodes (`go1trpo/<run>/…`) and the creation of a
//! node under such a name.

use super::nodes::node_config;
use super::{Ipc, IpcError, ipc_err};
use iceoryx2::prelude::*;

/// The names of one run's services and nodes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunNames {
    /// Common prefix `go1trpo/<run>/`.
    pub prefix: String,
}

impl RunNames {
    /// Names for run `run`: letters, digits, `-`, `_` and `.` only.
    pub fn new(run: &str) -> Result<Self, IpcError> {
        let ok = !run.is_empty()
            && run.len() <= 64
            && run
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
        if !ok {
            return Err(IpcError::new(
                "run name",
                format!("{run:?} must be 1-64 characters of letters, digits, '-', '_' or '.'"),
            ));
        }
        Ok(Self {
            prefix: format!("go1trpo/{run}/"),
        })
    }

    /// Full name of a service or node of this run.
    pub fn name(&self, what: &str) -> String {
        format!("{}{what}", self.prefix)
    }

    pub(super) fn service(&self, what: &str) -> Result<ServiceName, IpcError> {
        ServiceName::new(&self.name(what)).map_err(ipc_err(format!("service name {what}")))
    }

    pub(super) fn node(&self, what: &str) -> Result<Node<Ipc>, IpcError> {
        quiet_logs();
        let name = NodeName::new(&self.name(what)).map_err(ipc_err("node name"))?;
        NodeBuilder::new()
            .name(&name)
            .config(node_config())
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(ipc_err("create node"))
    }

    /// Id of an actor node of this run, from its node name.
    pub fn actor_id_of(&self, node_name: &str) -> Option<u32> {
        node_name
            .strip_prefix(&self.prefix)?
            .strip_prefix("actor/")?
            .parse()
            .ok()
    }
}

/// Keeps iceoryx2 quiet (it warns that no config file exists) unless `IOX2_LOG_LEVEL` says
/// otherwise.
pub(super) fn quiet_logs() {
    set_log_level_from_env_or(LogLevel::Error);
}
