//! The names of one run's services and nodes (`go1trpo/<run>/…`) and the creation of a
//! node under such a name.

use super::nodes::{run_config, secure_global_mgmt};
use super::{Ipc, IpcError, ipc_err};
use iceoryx2::prelude::*;

/// The names of one run's services and nodes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunNames {
    /// Common prefix `go1trpo/<run>/`.
    pub prefix: String,
    /// The run's key in iceoryx2's files ([`run_key`]).
    pub(super) key: String,
}

/// The key of run `run` in the names of iceoryx2's files: 8 hex digits of SHA-1 of the
/// user's secret ([`crate::private::user_secret`]), the user id and the run name. Short,
/// because iceoryx2's socket paths must fit in 108 bytes; secret, so that no other user can
/// plant files under a run's names before it starts.
pub fn run_key(run: &str) -> Result<String, IpcError> {
    let secret = crate::private::user_secret()
        .map_err(|e| IpcError::new("the user's secret", e.to_string()))?;
    let mut h = sha1_smol::Sha1::new();
    h.update(&secret);
    h.update(format!("go1trpo iceoryx2 {}/{run}", crate::private::euid()).as_bytes());
    Ok(h.digest().bytes()[..4]
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

/// The prefix of every file iceoryx2 creates for run `run` in /dev/shm (and in its root):
/// `g1t<key>_`, so that a run's shared memory is told from every other's.
pub fn shm_prefix(run: &str) -> Result<String, IpcError> {
    Ok(format!("g1t{}_", run_key(run)?))
}

/// iceoryx2's root directory for run `run` (node and service files, event sockets):
/// `$TMPDIR/go1trpo-<uid>/iox/<key>/`, inside the user's private directory.
pub fn iceoryx2_root(run: &str) -> Result<std::path::PathBuf, IpcError> {
    Ok(crate::private::user_dir_path()
        .join("iox")
        .join(run_key(run)?))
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
            key: run_key(run)?,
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
        let config = run_config(&self.key)?;
        // a node counter planted before the first node is refused before it is used
        secure_global_mgmt(&self.key)?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(ipc_err("create node"))?;
        // iceoryx2 creates its node counter open to everyone: close it
        secure_global_mgmt(&self.key)?;
        Ok(node)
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
