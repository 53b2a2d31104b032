//! The nodes of a run as iceoryx2's node monitoring sees them: which are alive, and the
//! cleanup of the stale resources of dead ones, limited to the run.

use super::names::quiet_logs;
use super::{Ipc, IpcError, RunNames, ipc_err};
use core::time::Duration;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

/// Where POSIX shared memory lives on Linux: the files of `shm_open`.
const SHM_DIR: &str = "/dev/shm";

/// iceoryx2's config for the run of key `key` ([`run_key`](super::names::run_key)): its
/// root is the run's own directory inside the user's private directory (0700, created
/// here if missing), its files in /dev/shm carry the run's prefix, and its machine-wide
/// dead-node sweeps are off (by default every node creation and destruction removes the
/// stale resources of *every* dead node under the root). What stays on is the sweep of dead
/// nodes inside a service when it is opened, which only touches this run's services; the
/// rest is done by [`cleanup_dead_nodes`] and [`cleanup_dead_runs`].
pub(super) fn run_config(key: &str) -> Result<Config, IpcError> {
    let root = key_root(key)?;
    let mut c = Config::global_config().clone();
    c.global.node.cleanup_dead_nodes_on_creation = false;
    c.global.node.cleanup_dead_nodes_on_destruction = false;
    let root = format!("{}/", root.display());
    let path = Path::new(root.as_bytes()).map_err(ipc_err(format!("iceoryx2 root {root}")))?;
    c.global.set_root_path(&path);
    let prefix = format!("g1t{key}_");
    c.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(ipc_err(format!("iceoryx2 prefix {prefix}")))?;
    Ok(c)
}

/// The run's iceoryx2 root `$TMPDIR/go1trpo-<uid>/iox/<key>`, each directory on the way
/// private (0700, ours, no symbolic link).
fn key_root(key: &str) -> Result<std::path::PathBuf, IpcError> {
    let private = |e: crate::private::PrivateError| IpcError::new("iceoryx2 root", e.to_string());
    let iox = crate::private::user_dir().map_err(private)?.join("iox");
    crate::private::private_dir(&iox).map_err(private)?;
    let root = iox.join(key);
    crate::private::private_dir(&root).map_err(private)?;
    Ok(root)
}

/// iceoryx2 0.10 creates its node counter (`/dev/shm/<prefix>…global_mgmt`) readable and
/// writable by everyone, whatever the umask; truncated by another user, it hangs every new
/// node of the run. This makes the run's counter the owner's alone (0600), and refuses one
/// that another user created (planted under the run's prefix before the run started).
pub(super) fn secure_global_mgmt(key: &str) -> Result<(), IpcError> {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let prefix = format!("g1t{key}_");
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return Ok(());
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if !(name.starts_with(&prefix) && name.ends_with("global_mgmt")) {
            continue;
        }
        let path = e.path();
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue; // removed meanwhile
        };
        let me = crate::private::euid();
        if meta.uid() != me || !meta.is_file() {
            return Err(IpcError::new(
                "iceoryx2 node counter",
                format!(
                    "{} belongs to uid {} (this user is uid {me}) or is no file: refusing to use it; another local user may have planted it",
                    path.display(),
                    meta.uid()
                ),
            ));
        }
        if meta.mode() & 0o077 != 0 {
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).map_err(
                |err| {
                    IpcError::new(
                        "iceoryx2 node counter",
                        format!("{}: {err}", path.display()),
                    )
                },
            )?;
        }
    }
    Ok(())
}

/// Removes every file of run `run` that iceoryx2 keeps outside a process: its files in
/// /dev/shm (by the run's prefix) and its root directory. For a learner that exits at once
/// (a second SIGINT) and cannot drop its ports; its actors, if any still run, lose the run
/// and exit. Returns how many files in /dev/shm it removed.
pub fn remove_run_files(run: &str) -> Result<u64, IpcError> {
    Ok(remove_key_files(&super::names::run_key(run)?))
}

/// Removes the files of run `run` that outlive its nodes (iceoryx2's node counter in
/// /dev/shm and the run's iceoryx2 root) once no node of the run is left: its dead nodes
/// are cleaned first, and a live one (a hand-started actor still running) keeps them.
/// What a learner does when its run ends. Returns whether it removed them.
pub fn remove_run_files_if_idle(run: &str) -> Result<bool, IpcError> {
    let key = super::names::run_key(run)?;
    let config = run_config(&key)?;
    clean_dead(&config, "go1trpo/")?;
    if count_nodes(&config)? > 0 {
        return Ok(false);
    }
    remove_key_files(&key);
    Ok(true)
}

/// Every node under `config`, alive, dead or in between.
fn count_nodes(config: &Config) -> Result<u64, IpcError> {
    let mut n = 0;
    Node::<Ipc>::list(config, |_| {
        n += 1;
        CallbackProgression::Continue
    })
    .map_err(ipc_err("list nodes"))?;
    Ok(n)
}

fn remove_key_files(key: &str) -> u64 {
    let prefix = format!("g1t{key}_");
    let mut removed = 0;
    if let Ok(entries) = std::fs::read_dir(SHM_DIR) {
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix)
                && std::fs::remove_file(e.path()).is_ok()
            {
                removed += 1;
            }
        }
    }
    let _ = std::fs::remove_dir_all(crate::private::user_dir_path().join("iox").join(key));
    removed
}

/// Removes the stale resources (shared memory, ports, node entries) of the dead iceoryx2 nodes of
/// run `run` only (nodes named `go1trpo/<run>/…`), e.g. of a learner or actor of this run killed
/// with SIGKILL. Nodes of other runs and other programs are left alone. The learner calls it
/// whenever one of its actors died. Returns how many dead nodes were cleaned and how many
/// could not be.
pub fn cleanup_dead_nodes(run: &str) -> Result<(u64, u64), IpcError> {
    quiet_logs();
    let names = RunNames::new(run)?;
    clean_dead(&run_config(&names.key)?, &names.prefix)
}

/// Removes the stale resources of the dead nodes of every run of this user (every run root
/// under `$TMPDIR/go1trpo-<uid>/iox/`): what a run killed with SIGKILL left in /dev/shm,
/// whichever run it was. A run left with no node at all, because its dead nodes were just
/// cleaned or because its root is older than [`IDLE_ROOT_AGE`] (a run whose processes
/// ended without removing it: a test's ports, a hand-started actor that outlived its
/// learner), then loses its node counter and root too. Live nodes, and so running runs,
/// are left alone. Every learner calls it at start. Returns how many dead nodes were
/// cleaned and how many could not be.
pub fn cleanup_dead_runs() -> Result<(u64, u64), IpcError> {
    quiet_logs();
    let iox = crate::private::user_dir_path().join("iox");
    let Ok(entries) = std::fs::read_dir(&iox) else {
        return Ok((0, 0)); // no run yet
    };
    let (mut cleaned, mut failed) = (0, 0);
    for e in entries.flatten() {
        let key = e.file_name().to_string_lossy().into_owned();
        if key.len() != 8 || !key.bytes().all(|b| b.is_ascii_hexdigit()) {
            continue;
        }
        let old = e
            .metadata()
            .and_then(|m| m.modified())
            .is_ok_and(|t| t.elapsed().is_ok_and(|age| age >= IDLE_ROOT_AGE));
        let config = run_config(&key)?;
        let (c, f) = clean_dead(&config, "go1trpo/")?;
        if (c > 0 || old) && count_nodes(&config)? == 0 {
            remove_key_files(&key);
        }
        cleaned += c;
        failed += f;
    }
    Ok((cleaned, failed))
}

/// A run root this old with no node in it belongs to no starting process (a process
/// creates its first node right after the root), so [`cleanup_dead_runs`] removes it.
pub const IDLE_ROOT_AGE: Duration = Duration::from_secs(60);

/// Cleans the dead nodes under `config` whose names start with `prefix`.
fn clean_dead(config: &Config, prefix: &str) -> Result<(u64, u64), IpcError> {
    let mut cleaned = 0;
    let mut failed = 0;
    Node::<Ipc>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let ours = view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str().starts_with(prefix));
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
    Node::<Ipc>::list(&run_config(&names.key)?, |state| {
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
