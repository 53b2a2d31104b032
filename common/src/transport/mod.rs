//! Thin typed wrappers over iceoryx2 0.10 for the learner and the actors.
//!
//! Services of one run (all names start with `go1trpo/<run>/`, so two runs never meet):
//!
//! | service | pattern | direction | content |
//! | --- | --- | --- | --- |
//! | `weights` | pub-sub `[f64]` + [`WeightsHeader`](crate::msg::WeightsHeader) | learner → actors | history 1: a late subscriber gets the latest |
//! | `chunks` | pub-sub `[f64]` + [`ChunkHeader`](crate::msg::ChunkHeader) | actors → learner | one trajectory chunk per sample |
//! | `heartbeats` | pub-sub [`Heartbeat`](crate::msg::Heartbeat) | actors → learner | liveness of actors the learner did not start |
//! | `to_learner` | event | actors → learner | [`EVENT_CHUNK`], [`EVENT_JOIN`] |
//! | `to_actors` | event | learner → actors | [`EVENT_WEIGHTS`] |
//!
//! Waiting is event driven: `Listener::timed_wait` blocks on the event until a notification or
//! the timeout and drains every pending notification on wakeup, so no wait ever spins. A sample
//! is always published before its notification, and the receiver looks for samples before it
//! blocks, so no wakeup is lost.
//!
//! iceoryx2 hands a publisher's history to a new subscriber only when the publisher updates its
//! connections. An actor therefore announces itself with [`EVENT_JOIN`] when it opens its ports;
//! the learner, woken by it inside [`LearnerPorts::wait_chunk`] (or in [`LearnerPorts::poll`]),
//! updates the weights publisher's connections, which delivers the latest weights, and notifies
//! the actors.
//!
//! Nodes are named `go1trpo/<run>/learner` and `go1trpo/<run>/actor/<id>`; iceoryx2's node
//! monitoring tells a dead process (kill -9) from a live one at once, which
//! [`LearnerPorts::actor_nodes`] and [`ActorPorts::learner_alive`] expose. Nodes are created with
//! iceoryx2 signal handling disabled, so SIGINT/SIGTERM stay with the program's own handlers.
//!
//! Each run has its own iceoryx2 config (`nodes::run_config`): its root (node files, service
//! files, event sockets) is `$TMPDIR/go1trpo-<uid>/iox/<key>/` inside the user's private
//! directory ([`crate::private`]), and its files in `/dev/shm` are named `g1t<key>_…`
//! ([`shm_prefix`]). Shared memory is created by iceoryx2 with owner-only permissions
//! (`0600`; the crate's `dev_permissions` feature, which would open them to everyone, is not
//! enabled). The exception is iceoryx2's node-id counter `/dev/shm/g1t<key>_…global_mgmt`,
//! which iceoryx2 0.10 always creates world read/write: each node creation is followed by
//! a chmod to `0600`, and a counter that another user created is refused.
//!
//! Modules: `names` (service and node names), `capacity` (a run's size and queue depths),
//! `services` (the five services), `wait` (event ids, blocking waits), `nodes` (node
//! liveness, cleanup of dead nodes), `losses` (lost messages), `learner_ports` and
//! `actor_ports` (the two ends), `relay_ports` (a bridge's ends for actors on other hosts), `error` (failures). Every public item is re-exported here.

mod actor_ports;
mod capacity;
mod error;
mod learner_ports;
mod losses;
mod names;
mod nodes;
mod relay_ports;
mod services;
mod wait;

pub use actor_ports::{ActorPorts, ChunkLoan, ReceivedWeights};
pub use capacity::{BY_HAND_SPARE, Capacity, MAX_ACTORS_LIMIT, MAX_HELD_CHUNKS, TooManyActors};
pub use error::IpcError;
use error::ipc_err;
pub use learner_ports::{LearnerPorts, ReceivedChunk};
pub use losses::{Loss, LossKind, SeqGaps};
pub use names::{RunNames, iceoryx2_root, run_key, shm_prefix};
pub use nodes::{
    ActorNode, cleanup_dead_nodes, cleanup_dead_runs, remove_run_files, remove_run_files_if_idle,
};
pub use relay_ports::{RelayIn, RelayOut, Waker};
pub use wait::{EVENT_CHUNK, EVENT_JOIN, EVENT_WEIGHTS};

use iceoryx2::prelude::ipc;
use std::time::{SystemTime, UNIX_EPOCH};

/// The iceoryx2 service flavour used everywhere: inter-process, single-threaded ports.
pub type Ipc = ipc::Service;

/// Wall-clock nanoseconds since the Unix epoch, for the diagnostics stamps of messages.
fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}
