//! Thin typed wrappers over iceoryx2 0.10 for the learner and the actors.
//!
//! Services of one run (all names start with `go1trpo/<run>/`, so two runs never meet):
//!
//! | service | pattern | direction | content |
//! | --- | --- | --- | --- |
//! | `weights` | pub-sub `[f64]` + [`WeightsHeader`] | learner → actors | history 1: a late subscriber gets the latest |
//! | `chunks` | pub-sub `[f64]` + [`ChunkHeader`] | actors → learner | one trajectory chunk per sample |
//! | `heartbeats` | pub-sub [`Heartbeat`] | actors → learner | liveness of actors the learner did not start |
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
//! Shared memory is created by iceoryx2 with owner-only permissions (`0600` under `/dev/shm`;
//! the crate's `dev_permissions` feature, which would open them to everyone, is not enabled).
//! The exception is iceoryx2's machine-wide node-id counter `/dev/shm/iox2_*_node.*.global_mgmt`,
//! which iceoryx2 0.10 always creates world read/write; it holds a counter, never payload.

use crate::msg::{
    Block, ChunkError, ChunkExpect, ChunkHeader, ChunkLayout, ChunkView, ChunkViewMut, Heartbeat,
    WeightsHeader, WeightsLayout, validate_chunk,
};
use core::time::Duration;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// The iceoryx2 service flavour used everywhere: inter-process, single-threaded ports.
pub type Ipc = ipc::Service;

/// Most actors a learner may start for one run (`learner train --actors`); a run's services are
/// sized at run time for the actors it asks for (see [`Capacity`]).
pub const MAX_ACTORS_LIMIT: usize = 256;
/// Room for actors started by hand (`actor run`) next to a learner's children.
pub const BY_HAND_SPARE: usize = 16;
/// Event id: an actor published a chunk.
pub const EVENT_CHUNK: EventId = EventId::new(1);
/// Event id: an actor opened its ports and wants the latest weights.
pub const EVENT_JOIN: EventId = EventId::new(2);
/// Event id: the learner published weights.
pub const EVENT_WEIGHTS: EventId = EventId::new(1);

/// Chunks queued per actor at the learner. iceoryx2 gives every publisher-subscriber
/// connection its own queue, so this bounds one actor's backlog, whatever the number of actors:
/// an actor sends one chunk per weights version it is asked for, a few per batch at most.
const CHUNK_BUFFER: usize = 8;
const CHUNK_BORROWED: usize = MAX_HELD_CHUNKS;
/// How many [`ReceivedChunk`]s the learner may hold at once.
pub const MAX_HELD_CHUNKS: usize = 4;
const CHUNK_SUBSCRIBERS: usize = 2;
/// Heartbeats queued per actor at the learner (per connection, as chunks): an actor beats at
/// most twice a second while idle and once per chunk, so 16 cover a learner that does not read
/// them for several seconds (an update, a checkpoint). Older ones are overwritten, which the
/// learner sees as a gap in the sequence numbers and counts.
const HEARTBEAT_BUFFER: usize = 16;

/// The size of a run's services, fixed by the learner that creates them. Actors open the
/// existing services as they are ([`ActorPorts::open`] makes no capacity demands), so an actor
/// started by hand gets the capacity of the run it joins.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Capacity {
    /// Actor processes that may be connected at once: the learner's children and the actors
    /// started by hand.
    pub actors: usize,
}

impl Capacity {
    /// Room for `children` actors started by the learner plus [`BY_HAND_SPARE`] started by hand.
    /// Refuses more than [`MAX_ACTORS_LIMIT`] children.
    pub fn for_children(children: usize) -> Result<Self, String> {
        if children > MAX_ACTORS_LIMIT {
            return Err(format!(
                "--actors {children} is more than the limit of {MAX_ACTORS_LIMIT} actors per run (MAX_ACTORS_LIMIT)"
            ));
        }
        Ok(Self {
            actors: children + BY_HAND_SPARE,
        })
    }

    /// Nodes and ports of each kind a service admits: every actor, once more for replacements
    /// started while the node of the actor they replace is not yet cleaned up (a hung child is
    /// killed after its replacement started), the learner, and spares (a foreign test process).
    pub fn ports(&self) -> usize {
        2 * self.actors + 8
    }
}

/// A failure of the message layer, with the operation that failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("iceoryx2: {op}: {detail}")]
pub struct IpcError {
    /// What was being done.
    pub op: String,
    /// The iceoryx2 error.
    pub detail: String,
}

impl IpcError {
    /// True when a service of the run does not exist (yet): no learner has created it.
    pub fn is_missing_service(&self) -> bool {
        self.op.starts_with("open ") && self.detail == "DoesNotExist"
    }
}

/// Which messages a [`Loss`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LossKind {
    Chunk,
    Heartbeat,
}

/// Messages of one actor process that never reached the learner, seen as a gap in the
/// per-process sequence numbers (a queue that overflowed: iceoryx2 then overwrites the oldest).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Loss {
    pub kind: LossKind,
    pub pid: u32,
    pub actor_id: u32,
    /// First missing sequence number.
    pub first_seq: u64,
    /// How many are missing.
    pub count: u64,
}

/// The last sequence number seen from each process, for one kind of message. Gaps after the
/// first message seen from a process are losses; what a process sent before the learner first
/// heard from it (e.g. to an earlier learner of the run) is not counted.
#[derive(Debug, Default)]
pub struct SeqGaps {
    last: std::collections::HashMap<u32, u64>,
}

impl SeqGaps {
    /// Message `seq` from `pid`: returns `(first missing, count)` when messages were lost
    /// since the previous one.
    pub fn observe(&mut self, pid: u32, seq: u64) -> Option<(u64, u64)> {
        match self.last.insert(pid, seq) {
            Some(prev) if seq > prev + 1 => Some((prev + 1, seq - prev - 1)),
            // the first message of a process, the next one, or a new process that reused the
            // pid and started again from 0
            _ => None,
        }
    }

    /// Forget a process (it exited).
    pub fn forget(&mut self, pid: u32) {
        self.last.remove(&pid);
    }
}

fn ipc_err<E: core::fmt::Debug>(op: impl Into<String>) -> impl FnOnce(E) -> IpcError {
    let op = op.into();
    move |e| IpcError {
        op,
        detail: format!("{e:?}"),
    }
}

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
            return Err(IpcError {
                op: "run name".into(),
                detail: format!(
                    "{run:?} must be 1-64 characters of letters, digits, '-', '_' or '.'"
                ),
            });
        }
        Ok(Self {
            prefix: format!("go1trpo/{run}/"),
        })
    }

    /// Full name of a service or node of this run.
    pub fn name(&self, what: &str) -> String {
        format!("{}{what}", self.prefix)
    }

    fn service(&self, what: &str) -> Result<ServiceName, IpcError> {
        ServiceName::new(&self.name(what)).map_err(ipc_err(format!("service name {what}")))
    }

    fn node(&self, what: &str) -> Result<Node<Ipc>, IpcError> {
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
fn quiet_logs() {
    set_log_level_from_env_or(LogLevel::Error);
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

struct Services {
    weights: PubSubFactory<Ipc, [f64], WeightsHeader>,
    chunks: PubSubFactory<Ipc, [f64], ChunkHeader>,
    heartbeats: PubSubFactory<Ipc, Heartbeat, ()>,
    to_learner: EventFactory<Ipc>,
    to_actors: EventFactory<Ipc>,
}

impl Services {
    /// The learner's side: opens or creates every service of the run sized for `cap`. An
    /// existing service (held open by a process of an earlier learner of this run) is used if it
    /// admits at least as many ports, and refused otherwise.
    fn create(node: &Node<Ipc>, names: &RunNames, cap: Capacity) -> Result<Self, IpcError> {
        let n = cap.ports();
        let too_small = |what: &'static str| {
            move |e: &dyn core::fmt::Debug| IpcError {
                op: format!("open {what}"),
                detail: format!(
                    "{e:?}: the run's services exist already with a smaller capacity than {} actors (held open by a process of an earlier learner of this run, e.g. an actor started by hand: stop it, or ask for fewer --actors)",
                    cap.actors
                ),
            }
        };
        let weights = node
            .service_builder(&names.service("weights")?)
            .publish_subscribe::<[f64]>()
            .user_header::<WeightsHeader>()
            .history_size(1)
            .subscriber_max_buffer_size(1)
            .subscriber_max_borrowed_samples(2)
            .enable_safe_overflow(true)
            .max_publishers(2)
            .max_subscribers(n)
            .max_nodes(n)
            .open_or_create()
            .map_err(|e| too_small("weights service")(&e))?;
        let chunks = node
            .service_builder(&names.service("chunks")?)
            .publish_subscribe::<[f64]>()
            .user_header::<ChunkHeader>()
            .history_size(0)
            .subscriber_max_buffer_size(CHUNK_BUFFER)
            .subscriber_max_borrowed_samples(CHUNK_BORROWED)
            .enable_safe_overflow(true)
            .max_publishers(n)
            .max_subscribers(CHUNK_SUBSCRIBERS)
            .max_nodes(n)
            .open_or_create()
            .map_err(|e| too_small("chunks service")(&e))?;
        let heartbeats = node
            .service_builder(&names.service("heartbeats")?)
            .publish_subscribe::<Heartbeat>()
            .history_size(0)
            .subscriber_max_buffer_size(HEARTBEAT_BUFFER)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(true)
            .max_publishers(n)
            .max_subscribers(CHUNK_SUBSCRIBERS)
            .max_nodes(n)
            .open_or_create()
            .map_err(|e| too_small("heartbeats service")(&e))?;
        let to_learner = node
            .service_builder(&names.service("to_learner")?)
            .event()
            .max_notifiers(n)
            .max_listeners(CHUNK_SUBSCRIBERS)
            .max_nodes(n)
            .open_or_create()
            .map_err(|e| too_small("to_learner event")(&e))?;
        let to_actors = node
            .service_builder(&names.service("to_actors")?)
            .event()
            .max_notifiers(2)
            .max_listeners(n)
            .max_nodes(n)
            .open_or_create()
            .map_err(|e| too_small("to_actors event")(&e))?;
        Ok(Self {
            weights,
            chunks,
            heartbeats,
            to_learner,
            to_actors,
        })
    }

    /// An actor's side: opens the services the learner created, as they are: only the types
    /// are checked, no capacity is asked for, so the learner's sizes hold for every actor.
    /// Fails with [`IpcError::is_missing_service`] while the learner has not created them.
    fn open_existing(node: &Node<Ipc>, names: &RunNames) -> Result<Self, IpcError> {
        let weights = node
            .service_builder(&names.service("weights")?)
            .publish_subscribe::<[f64]>()
            .user_header::<WeightsHeader>()
            .open()
            .map_err(ipc_err("open weights service"))?;
        let chunks = node
            .service_builder(&names.service("chunks")?)
            .publish_subscribe::<[f64]>()
            .user_header::<ChunkHeader>()
            .open()
            .map_err(ipc_err("open chunks service"))?;
        let heartbeats = node
            .service_builder(&names.service("heartbeats")?)
            .publish_subscribe::<Heartbeat>()
            .open()
            .map_err(ipc_err("open heartbeats service"))?;
        let to_learner = node
            .service_builder(&names.service("to_learner")?)
            .event()
            .open()
            .map_err(ipc_err("open to_learner event"))?;
        let to_actors = node
            .service_builder(&names.service("to_actors")?)
            .event()
            .open()
            .map_err(ipc_err("open to_actors event"))?;
        Ok(Self {
            weights,
            chunks,
            heartbeats,
            to_learner,
            to_actors,
        })
    }

    /// The capacity the services were created with (as actors see it).
    fn capacity(&self) -> Capacity {
        let ports = self.chunks.static_config().max_publishers();
        Capacity {
            actors: ports.saturating_sub(8) / 2,
        }
    }
}

/// Outcome of one blocking wait on a listener.
enum Woke {
    /// Notifications arrived (all drained); `joined` tells whether one was [`EVENT_JOIN`].
    Events { joined: bool },
    /// The timeout passed.
    Timeout,
    /// A signal interrupted the wait.
    Signal,
}

/// Blocks on `listener` until a notification or `timeout`, then drains every pending
/// notification, so a caller's wait loop never spins.
fn wait_once(listener: &Listener<Ipc>, timeout: Duration) -> Result<Woke, IpcError> {
    let mut joined = false;
    match listener.timed_wait(|e| joined |= e.id == EVENT_JOIN, timeout) {
        Ok(0) => Ok(Woke::Timeout),
        Ok(_) => Ok(Woke::Events { joined }),
        Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(Woke::Signal),
        Err(e) => Err(ipc_err("wait for event")(e)),
    }
}

/// iceoryx2's global config with its machine-wide dead-node sweeps turned off: by default every
/// node creation and destruction removes the stale resources of *every* dead node on the machine,
/// other programs' and other runs' included. What stays on is the sweep of dead nodes inside a
/// service when it is opened, which only touches this run's services; the rest is done by
/// [`cleanup_dead_nodes`], limited to the run.
fn node_config() -> &'static Config {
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

fn run_nodes(names: &RunNames) -> Result<Vec<(String, u32, bool)>, IpcError> {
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

/// A received chunk, still in shared memory.
pub struct ReceivedChunk {
    sample: Sample<Ipc, [f64], ChunkHeader>,
}

impl ReceivedChunk {
    /// The header as sent.
    pub fn header(&self) -> &ChunkHeader {
        self.sample.user_header()
    }

    /// The raw body.
    pub fn body(&self) -> &[f64] {
        self.sample.payload()
    }

    /// Validates the chunk (see [`validate_chunk`]) and returns views over its blocks.
    pub fn validate(&self, expect: &ChunkExpect) -> Result<ChunkView<'_>, ChunkError> {
        validate_chunk(self.sample.user_header(), self.sample.payload(), expect)
    }
}

/// The learner's end: publishes weights, receives chunks and heartbeats.
pub struct LearnerPorts {
    names: RunNames,
    weights_layout: WeightsLayout,
    act_dim: usize,
    weights_pub: Publisher<Ipc, [f64], WeightsHeader>,
    chunk_sub: Subscriber<Ipc, [f64], ChunkHeader>,
    heartbeat_sub: Subscriber<Ipc, Heartbeat, ()>,
    listener: Listener<Ipc>,
    notifier: Notifier<Ipc>,
    capacity: Capacity,
    chunk_seqs: core::cell::RefCell<SeqGaps>,
    heartbeat_seqs: core::cell::RefCell<SeqGaps>,
    losses: core::cell::RefCell<Vec<Loss>>,
    _services: Services,
    node: Node<Ipc>,
}

impl LearnerPorts {
    /// Opens the learner's ports of run `run`, creating the run's services sized for `cap`.
    /// `weights` sizes the weights samples (initial max slice length; the allocation may grow),
    /// `max_chunk` gives the chunk dims it will accept.
    pub fn open(
        run: &str,
        weights: WeightsLayout,
        max_chunk: ChunkLayout,
        cap: Capacity,
    ) -> Result<Self, IpcError> {
        let names = RunNames::new(run)?;
        let node = names.node("learner")?;
        let services = Services::create(&node, &names, cap)?;
        // room for a share table listing every actor, so that the segment never grows
        let weights_pub = services
            .weights
            .publisher_builder()
            .initial_max_slice_len(weights.len() + 2 * cap.ports())
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(1)
            .create()
            .map_err(ipc_err("create weights publisher"))?;
        let chunk_sub = services
            .chunks
            .subscriber_builder()
            .buffer_size(CHUNK_BUFFER)
            .create()
            .map_err(ipc_err("create chunk subscriber"))?;
        let heartbeat_sub = services
            .heartbeats
            .subscriber_builder()
            .create()
            .map_err(ipc_err("create heartbeat subscriber"))?;
        let listener = services
            .to_learner
            .listener_builder()
            .create()
            .map_err(ipc_err("create to_learner listener"))?;
        let notifier = services
            .to_actors
            .notifier_builder()
            .default_event_id(EVENT_WEIGHTS)
            .create()
            .map_err(ipc_err("create to_actors notifier"))?;
        Ok(Self {
            names,
            weights_layout: weights,
            act_dim: max_chunk.act_dim,
            weights_pub,
            chunk_sub,
            heartbeat_sub,
            listener,
            notifier,
            capacity: services.capacity(),
            chunk_seqs: Default::default(),
            heartbeat_seqs: Default::default(),
            losses: Default::default(),
            _services: services,
            node,
        })
    }

    /// The capacity of the run's services.
    pub fn capacity(&self) -> Capacity {
        self.capacity
    }

    fn note_seq(&self, kind: LossKind, pid: u32, actor_id: u32, seq: u64) {
        let seqs = match kind {
            LossKind::Chunk => &self.chunk_seqs,
            LossKind::Heartbeat => &self.heartbeat_seqs,
        };
        if let Some((first_seq, count)) = seqs.borrow_mut().observe(pid, seq) {
            self.losses.borrow_mut().push(Loss {
                kind,
                pid,
                actor_id,
                first_seq,
                count,
            });
        }
    }

    /// Chunks and heartbeats found missing (gaps in an actor's sequence numbers) since the last
    /// call.
    pub fn take_losses(&self) -> Vec<Loss> {
        std::mem::take(&mut *self.losses.borrow_mut())
    }

    /// Process `pid` exited: forget its sequence numbers.
    pub fn forget_process(&self, pid: u32) {
        self.chunk_seqs.borrow_mut().forget(pid);
        self.heartbeat_seqs.borrow_mut().forget(pid);
    }

    /// The run's names.
    pub fn names(&self) -> &RunNames {
        &self.names
    }

    /// The iceoryx2 node of the learner.
    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    /// Publishes weights version `version` (`steps_per_actor` 0, no flags) and wakes the actors.
    pub fn publish_weights(
        &self,
        version: u64,
        params: &[f64],
        mean: &[f64],
        m2: &[f64],
    ) -> Result<(), IpcError> {
        let header = WeightsHeader {
            version,
            ..Default::default()
        };
        self.publish_weights_with(header, params, mean, m2)
    }

    /// Publishes weights with a full header: `version`, `steps_per_actor`, `flags` and
    /// `obs_count` are taken from `header`; sizes and the timestamp are filled in here.
    pub fn publish_weights_with(
        &self,
        header: WeightsHeader,
        params: &[f64],
        mean: &[f64],
        m2: &[f64],
    ) -> Result<(), IpcError> {
        self.publish_weights_shared(header, params, mean, m2, &[])
    }

    /// As [`LearnerPorts::publish_weights_with`], with a share table: `(pid, steps)` for
    /// each actor process asked for steps (an actor not listed collects nothing for this
    /// version); an empty table leaves every actor to `header.steps_per_actor`.
    pub fn publish_weights_shared(
        &self,
        header: WeightsHeader,
        params: &[f64],
        mean: &[f64],
        m2: &[f64],
        shares: &[(u32, usize)],
    ) -> Result<(), IpcError> {
        let l = self.weights_layout;
        if params.len() != l.n_policy_params || mean.len() != l.obs_dim || m2.len() != l.obs_dim {
            return Err(IpcError {
                op: "publish weights".into(),
                detail: format!(
                    "sizes params {} mean {} m2 {} differ from the layout {l:?}",
                    params.len(),
                    mean.len(),
                    m2.len()
                ),
            });
        }
        let sample = self
            .weights_pub
            .loan_slice_uninit(l.len() + 2 * shares.len())
            .map_err(ipc_err("loan weights sample"))?;
        let mut sample = sample.write_from_fn(|i| {
            if i < l.n_policy_params {
                params[i]
            } else if i < l.n_policy_params + l.obs_dim {
                mean[i - l.n_policy_params]
            } else if i < l.len() {
                m2[i - l.n_policy_params - l.obs_dim]
            } else {
                let (pid, steps) = shares[(i - l.len()) / 2];
                if (i - l.len()).is_multiple_of(2) {
                    pid as f64
                } else {
                    steps as f64
                }
            }
        });
        *sample.user_header_mut() = WeightsHeader {
            n_policy_params: l.n_policy_params as u32,
            obs_dim: l.obs_dim as u32,
            act_dim: self.act_dim as u32,
            sent_at_ns: now_ns(),
            n_shares: shares.len() as u32,
            learner_pid: std::process::id(),
            ..header
        };
        sample.send().map_err(ipc_err("send weights"))?;
        self.notifier.notify().map_err(ipc_err("notify weights"))?;
        Ok(())
    }

    /// Delivers the latest weights to actors that joined since the last call and wakes them.
    fn serve_joiners(&self, joined: bool) -> Result<(), IpcError> {
        if joined {
            self.weights_pub
                .update_connections()
                .map_err(ipc_err("update weights connections"))?;
            self.notifier.notify().map_err(ipc_err("notify weights"))?;
        }
        Ok(())
    }

    /// Waits up to `timeout` for the next chunk (of any version; validate it). Returns `None` on
    /// timeout or when a signal interrupted the wait. Serves actors that join meanwhile.
    /// At most [`MAX_HELD_CHUNKS`] received chunks may be alive at once: copy each into the batch
    /// and drop it.
    pub fn wait_chunk(&self, timeout: Duration) -> Result<Option<ReceivedChunk>, IpcError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(sample) = self.chunk_sub.receive().map_err(ipc_err("receive chunk"))? {
                let h = sample.user_header();
                self.note_seq(LossKind::Chunk, h.actor_pid, h.actor_id, h.seq);
                return Ok(Some(ReceivedChunk { sample }));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            match wait_once(&self.listener, left)? {
                Woke::Events { joined } => self.serve_joiners(joined)?,
                Woke::Timeout => {}
                Woke::Signal => return Ok(None),
            }
        }
    }

    /// Non-blocking: drains pending notifications and serves actors that joined. Call it between
    /// long computations so that a late actor gets the latest weights without waiting.
    pub fn poll(&self) -> Result<(), IpcError> {
        let mut joined = false;
        self.listener
            .try_wait(|e| joined |= e.id == EVENT_JOIN)
            .map_err(ipc_err("try_wait"))?;
        self.serve_joiners(joined)?;
        // A subscriber that joined without an event still gets the history here.
        self.weights_pub
            .update_connections()
            .map_err(ipc_err("update weights connections"))
    }

    /// Calls `f` for every heartbeat received since the last call.
    pub fn drain_heartbeats(&self, mut f: impl FnMut(&Heartbeat)) -> Result<(), IpcError> {
        while let Some(s) = self
            .heartbeat_sub
            .receive()
            .map_err(ipc_err("receive heartbeat"))?
        {
            let hb = s.payload();
            self.note_seq(LossKind::Heartbeat, hb.pid, hb.actor_id, hb.seq);
            f(hb);
        }
        Ok(())
    }

    /// The actor nodes of this run and whether their processes are alive.
    pub fn actor_nodes(&self) -> Result<Vec<ActorNode>, IpcError> {
        Ok(run_nodes(&self.names)?
            .into_iter()
            .filter_map(|(name, pid, alive)| {
                Some(ActorNode {
                    actor_id: self.names.actor_id_of(&name)?,
                    pid,
                    alive,
                })
            })
            .collect())
    }
}

/// The latest weights an actor holds, still in shared memory.
pub struct ReceivedWeights {
    sample: Sample<Ipc, [f64], WeightsHeader>,
}

impl ReceivedWeights {
    /// The header as sent.
    pub fn header(&self) -> &WeightsHeader {
        self.sample.user_header()
    }

    /// Policy version.
    pub fn version(&self) -> u64 {
        self.header().version
    }

    fn part(&self, r: core::ops::Range<usize>) -> &[f64] {
        self.sample.payload().get(r).unwrap_or(&[])
    }

    /// Flat policy parameters (empty if the sample is shorter than its header claims).
    pub fn params(&self) -> &[f64] {
        self.part(WeightsLayout::of(self.header()).params())
    }

    /// Observation-normalization mean.
    pub fn obs_mean(&self) -> &[f64] {
        self.part(WeightsLayout::of(self.header()).mean())
    }

    /// Observation-normalization sums of squared deviations (M2).
    pub fn obs_m2(&self) -> &[f64] {
        self.part(WeightsLayout::of(self.header()).m2())
    }

    /// True when the body length matches the header.
    pub fn is_consistent(&self) -> bool {
        self.sample.payload().len()
            == WeightsLayout::of(self.header()).len() + 2 * self.header().n_shares as usize
    }

    /// The steps process `pid` is asked for: its entry of the share table, 0 when the table
    /// does not list it, `steps_per_actor` when there is no table.
    pub fn share_of(&self, pid: u32) -> usize {
        let h = self.header();
        if h.n_shares == 0 {
            return h.steps_per_actor as usize;
        }
        let start = WeightsLayout::of(h).len();
        let table = self.part(start..start + 2 * h.n_shares as usize);
        table
            .chunks_exact(2)
            .find(|e| e[0] == pid as f64)
            .map_or(0, |e| e[1] as usize)
    }
}

/// A chunk being written in place into a loaned shared-memory sample.
pub struct ChunkLoan {
    sample: SampleMut<Ipc, [f64], ChunkHeader>,
    layout: ChunkLayout,
}

impl ChunkLoan {
    /// Layout of the body.
    pub fn layout(&self) -> ChunkLayout {
        self.layout
    }

    /// The header; `actor_id`, `actor_pid`, `steps` and the dims are pre-filled.
    pub fn header_mut(&mut self) -> &mut ChunkHeader {
        self.sample.user_header_mut()
    }

    /// Typed views over the body for writing.
    pub fn blocks_mut(&mut self) -> ChunkViewMut<'_> {
        let layout = self.layout;
        layout.view_mut(self.sample.payload_mut())
    }

    /// The raw body (for tests that forge malformed chunks).
    pub fn body_mut(&mut self) -> &mut [f64] {
        self.sample.payload_mut()
    }
}

/// One actor's end: receives weights, sends chunks and heartbeats.
pub struct ActorPorts {
    names: RunNames,
    actor_id: u32,
    dims: ChunkLayout,
    weights_sub: Subscriber<Ipc, [f64], WeightsHeader>,
    latest: Option<ReceivedWeights>,
    chunk_pub: Publisher<Ipc, [f64], ChunkHeader>,
    heartbeat_pub: Publisher<Ipc, Heartbeat, ()>,
    listener: Listener<Ipc>,
    notifier: Notifier<Ipc>,
    chunk_seq: u64,
    heartbeat_seq: u64,
    _services: Services,
    _node: Node<Ipc>,
}

impl ActorPorts {
    /// Opens actor `actor_id`'s ports of run `run` and announces the actor to the learner.
    /// The run's services must exist (a learner created them; see
    /// [`IpcError::is_missing_service`]) and are taken with the capacity the learner gave them.
    /// `max_chunk` gives the dims and the expected largest chunk (initial max slice length; a
    /// larger loan grows the allocation).
    pub fn open(run: &str, actor_id: u32, max_chunk: ChunkLayout) -> Result<Self, IpcError> {
        let names = RunNames::new(run)?;
        let node = names.node(&format!("actor/{actor_id}"))?;
        let services = Services::open_existing(&node, &names)?;
        let weights_sub = services
            .weights
            .subscriber_builder()
            .buffer_size(1)
            .history_request(1)
            .create()
            .map_err(ipc_err("create weights subscriber"))?;
        let chunk_pub = services
            .chunks
            .publisher_builder()
            .initial_max_slice_len(max_chunk.len().max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(1)
            .create()
            .map_err(ipc_err("create chunk publisher"))?;
        let heartbeat_pub = services
            .heartbeats
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(ipc_err("create heartbeat publisher"))?;
        let listener = services
            .to_actors
            .listener_builder()
            .create()
            .map_err(ipc_err("create to_actors listener"))?;
        let notifier = services
            .to_learner
            .notifier_builder()
            .default_event_id(EVENT_CHUNK)
            .create()
            .map_err(ipc_err("create to_learner notifier"))?;
        notifier
            .notify_with_custom_event_id(EVENT_JOIN)
            .map_err(ipc_err("announce join"))?;
        Ok(Self {
            names,
            actor_id,
            dims: max_chunk,
            weights_sub,
            latest: None,
            chunk_pub,
            heartbeat_pub,
            listener,
            notifier,
            chunk_seq: 0,
            heartbeat_seq: 0,
            _services: services,
            _node: node,
        })
    }

    /// The capacity of the run's services, as the learner created them.
    pub fn capacity(&self) -> Capacity {
        self._services.capacity()
    }

    /// This actor's id.
    pub fn actor_id(&self) -> u32 {
        self.actor_id
    }

    /// Takes every weights sample that arrived and keeps the newest; returns whether a new one
    /// was taken.
    fn take_new_weights(&mut self) -> Result<bool, IpcError> {
        let mut got = false;
        while let Some(sample) = self
            .weights_sub
            .receive()
            .map_err(ipc_err("receive weights"))?
        {
            // Dropping the old sample first keeps at most two borrowed.
            self.latest = Some(ReceivedWeights { sample });
            got = true;
        }
        Ok(got)
    }

    /// The newest weights received so far (non-blocking).
    pub fn latest_weights(&mut self) -> Result<Option<&ReceivedWeights>, IpcError> {
        self.take_new_weights()?;
        Ok(self.latest.as_ref())
    }

    /// Waits up to `timeout` for weights with a version greater than `newer_than` (any weights
    /// when `None`). Returns `None` on timeout or when a signal interrupted the wait.
    pub fn wait_weights(
        &mut self,
        newer_than: Option<u64>,
        timeout: Duration,
    ) -> Result<Option<&ReceivedWeights>, IpcError> {
        let deadline = Instant::now() + timeout;
        loop {
            self.take_new_weights()?;
            let fresh = self
                .latest
                .as_ref()
                .is_some_and(|w| newer_than.is_none_or(|v| w.version() > v));
            if fresh {
                return Ok(self.latest.as_ref());
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            if let Woke::Signal = wait_once(&self.listener, left)? {
                return Ok(None);
            }
        }
    }

    /// Loans a chunk of `steps` steps in shared memory (zero-filled) with the header pre-filled,
    /// as one segment (the last step's `segment_end` set, `segments` 1; a sender of several
    /// environments marks its own).
    pub fn loan_chunk(&self, steps: usize) -> Result<ChunkLoan, IpcError> {
        let layout = ChunkLayout { steps, ..self.dims };
        let sample = self
            .chunk_pub
            .loan_slice_uninit(layout.len())
            .map_err(ipc_err("loan chunk"))?;
        let last_end = layout.range(Block::SegmentEnd).end.checked_sub(1);
        let mut sample = sample.write_from_fn(|i| if Some(i) == last_end { 1.0 } else { 0.0 });
        *sample.user_header_mut() = ChunkHeader {
            actor_id: self.actor_id,
            actor_pid: std::process::id(),
            steps: steps as u32,
            obs_dim: layout.obs_dim as u32,
            act_dim: layout.act_dim as u32,
            segments: u32::from(steps > 0),
            ..Default::default()
        };
        Ok(ChunkLoan { sample, layout })
    }

    /// Loans a chunk of `steps` steps whose body is a copy of `body` (its length must be the
    /// body length of `steps` steps), with the header pre-filled as [`ActorPorts::loan_chunk`]
    /// does (`segments` counted from the body's segment ends): for senders of ready-made
    /// chunks.
    pub fn loan_chunk_from(&self, steps: usize, body: &[f64]) -> Result<ChunkLoan, IpcError> {
        let layout = ChunkLayout { steps, ..self.dims };
        if body.len() != layout.len() {
            return Err(IpcError {
                op: "loan chunk".into(),
                detail: format!(
                    "a body of {} values for {steps} steps, which take {}",
                    body.len(),
                    layout.len()
                ),
            });
        }
        let sample = self
            .chunk_pub
            .loan_slice_uninit(layout.len())
            .map_err(ipc_err("loan chunk"))?;
        let segments = body[layout.range(Block::SegmentEnd)]
            .iter()
            .filter(|&&x| x == 1.0)
            .count() as u32;
        let mut sample = sample.write_from_slice(body);
        *sample.user_header_mut() = ChunkHeader {
            actor_id: self.actor_id,
            actor_pid: std::process::id(),
            steps: steps as u32,
            obs_dim: layout.obs_dim as u32,
            act_dim: layout.act_dim as u32,
            segments,
            ..Default::default()
        };
        Ok(ChunkLoan { sample, layout })
    }

    /// Sends a chunk (stamping its sequence number and send time) and wakes the learner.
    pub fn send_chunk(&mut self, mut chunk: ChunkLoan) -> Result<(), IpcError> {
        let h = chunk.header_mut();
        h.seq = self.chunk_seq;
        h.sent_at_ns = now_ns();
        chunk.sample.send().map_err(ipc_err("send chunk"))?;
        self.chunk_seq += 1;
        self.notifier.notify().map_err(ipc_err("notify chunk"))?;
        Ok(())
    }

    /// Publishes a heartbeat (cheap; call it every few hundred milliseconds).
    pub fn heartbeat(&mut self, policy_version: u64, env_steps: u64) -> Result<(), IpcError> {
        self.heartbeat_pub
            .send_copy(Heartbeat {
                seq: self.heartbeat_seq,
                policy_version,
                env_steps,
                actor_id: self.actor_id,
                pid: std::process::id(),
            })
            .map_err(ipc_err("send heartbeat"))?;
        self.heartbeat_seq += 1;
        Ok(())
    }

    /// True while a live learner node of this run exists.
    pub fn learner_alive(&self) -> Result<bool, IpcError> {
        let learner = self.names.name("learner");
        Ok(run_nodes(&self.names)?
            .iter()
            .any(|(name, _, alive)| *alive && *name == learner))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_in_sequence_numbers_are_losses_counted_after_the_first_message() {
        let mut g = SeqGaps::default();
        // whatever came before the first message seen is not counted
        assert_eq!(g.observe(7, 5), None);
        assert_eq!(g.observe(7, 6), None);
        assert_eq!(g.observe(7, 9), Some((7, 2)));
        assert_eq!(g.observe(8, 0), None);
        assert_eq!(g.observe(8, 1), None);
        // a new process that got the pid again starts from 0
        g.forget(7);
        assert_eq!(g.observe(7, 0), None);
        assert_eq!(g.observe(7, 0), None);
        assert_eq!(g.observe(7, 1), None);
        assert_eq!(g.observe(7, 3), Some((2, 1)));
    }

    #[test]
    fn capacity_follows_the_actor_count_and_refuses_more_than_the_limit() {
        let c = Capacity::for_children(256).unwrap();
        assert_eq!(c.actors, 256 + BY_HAND_SPARE);
        assert_eq!(c.ports(), 2 * (256 + BY_HAND_SPARE) + 8);
        assert_eq!(Capacity::for_children(0).unwrap().actors, BY_HAND_SPARE);
        let e = Capacity::for_children(MAX_ACTORS_LIMIT + 1).unwrap_err();
        assert!(e.contains("257") && e.contains("limit of 256"), "{e}");
    }

    #[test]
    fn a_missing_service_is_told_apart() {
        use iceoryx2::service::builder::event::EventOpenError;
        use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError as E;
        assert!(ipc_err("open chunks service")(E::DoesNotExist).is_missing_service());
        assert!(ipc_err("open to_actors event")(EventOpenError::DoesNotExist).is_missing_service());
        assert!(!ipc_err("open chunks service")(E::IncompatibleTypes).is_missing_service());
        assert!(!ipc_err("create node")(E::DoesNotExist).is_missing_service());
    }
}
