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
    ChunkError, ChunkExpect, ChunkHeader, ChunkLayout, ChunkView, ChunkViewMut, Heartbeat,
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

/// Most actors one run supports at once (sizes the services).
pub const MAX_ACTORS: usize = 32;
/// Event id: an actor published a chunk.
pub const EVENT_CHUNK: EventId = EventId::new(1);
/// Event id: an actor opened its ports and wants the latest weights.
pub const EVENT_JOIN: EventId = EventId::new(2);
/// Event id: the learner published weights.
pub const EVENT_WEIGHTS: EventId = EventId::new(1);

const CHUNK_BUFFER: usize = 8;
const CHUNK_BORROWED: usize = MAX_HELD_CHUNKS;
/// How many [`ReceivedChunk`]s the learner may hold at once.
pub const MAX_HELD_CHUNKS: usize = 4;
const CHUNK_SUBSCRIBERS: usize = 2;

/// A failure of the message layer, with the operation that failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("iceoryx2: {op}: {detail}")]
pub struct IpcError {
    /// What was being done.
    pub op: String,
    /// The iceoryx2 error.
    pub detail: String,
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
    /// Opens or creates every service of the run with the same quality of service on both sides.
    fn open(node: &Node<Ipc>, names: &RunNames) -> Result<Self, IpcError> {
        let nodes = MAX_ACTORS + 8;
        let weights = node
            .service_builder(&names.service("weights")?)
            .publish_subscribe::<[f64]>()
            .user_header::<WeightsHeader>()
            .history_size(1)
            .subscriber_max_buffer_size(1)
            .subscriber_max_borrowed_samples(2)
            .enable_safe_overflow(true)
            .max_publishers(2)
            .max_subscribers(MAX_ACTORS + 2)
            .max_nodes(nodes)
            .open_or_create()
            .map_err(ipc_err("open weights service"))?;
        let chunks = node
            .service_builder(&names.service("chunks")?)
            .publish_subscribe::<[f64]>()
            .user_header::<ChunkHeader>()
            .history_size(0)
            .subscriber_max_buffer_size(CHUNK_BUFFER)
            .subscriber_max_borrowed_samples(CHUNK_BORROWED)
            .enable_safe_overflow(true)
            .max_publishers(MAX_ACTORS + 4)
            .max_subscribers(CHUNK_SUBSCRIBERS)
            .max_nodes(nodes)
            .open_or_create()
            .map_err(ipc_err("open chunks service"))?;
        let heartbeats = node
            .service_builder(&names.service("heartbeats")?)
            .publish_subscribe::<Heartbeat>()
            .history_size(0)
            .subscriber_max_buffer_size(4)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(true)
            .max_publishers(MAX_ACTORS + 4)
            .max_subscribers(CHUNK_SUBSCRIBERS)
            .max_nodes(nodes)
            .open_or_create()
            .map_err(ipc_err("open heartbeats service"))?;
        let to_learner = node
            .service_builder(&names.service("to_learner")?)
            .event()
            .max_notifiers(MAX_ACTORS + 4)
            .max_listeners(CHUNK_SUBSCRIBERS)
            .max_nodes(nodes)
            .open_or_create()
            .map_err(ipc_err("open to_learner event"))?;
        let to_actors = node
            .service_builder(&names.service("to_actors")?)
            .event()
            .max_notifiers(2)
            .max_listeners(MAX_ACTORS + 2)
            .max_nodes(nodes)
            .open_or_create()
            .map_err(ipc_err("open to_actors event"))?;
        Ok(Self {
            weights,
            chunks,
            heartbeats,
            to_learner,
            to_actors,
        })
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
    _services: Services,
    node: Node<Ipc>,
}

impl LearnerPorts {
    /// Opens the learner's ports of run `run`. `weights` sizes the weights samples (initial max
    /// slice length; the allocation may grow), `max_chunk` gives the chunk dims it will accept.
    pub fn open(
        run: &str,
        weights: WeightsLayout,
        max_chunk: ChunkLayout,
    ) -> Result<Self, IpcError> {
        let names = RunNames::new(run)?;
        let node = names.node("learner")?;
        let services = Services::open(&node, &names)?;
        let weights_pub = services
            .weights
            .publisher_builder()
            .initial_max_slice_len(weights.len().max(1))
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
            _services: services,
            node,
        })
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
            .loan_slice_uninit(l.len())
            .map_err(ipc_err("loan weights sample"))?;
        let mut sample = sample.write_from_fn(|i| {
            if i < l.n_policy_params {
                params[i]
            } else if i < l.n_policy_params + l.obs_dim {
                mean[i - l.n_policy_params]
            } else {
                m2[i - l.n_policy_params - l.obs_dim]
            }
        });
        *sample.user_header_mut() = WeightsHeader {
            n_policy_params: l.n_policy_params as u32,
            obs_dim: l.obs_dim as u32,
            act_dim: self.act_dim as u32,
            sent_at_ns: now_ns(),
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
            f(s.payload());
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
        self.sample.payload().len() == WeightsLayout::of(self.header()).len()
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
    /// `max_chunk` gives the dims and the expected largest chunk (initial max slice length; a
    /// larger loan grows the allocation).
    pub fn open(run: &str, actor_id: u32, max_chunk: ChunkLayout) -> Result<Self, IpcError> {
        let names = RunNames::new(run)?;
        let node = names.node(&format!("actor/{actor_id}"))?;
        let services = Services::open(&node, &names)?;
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

    /// Loans a chunk of `steps` steps in shared memory (zero-filled) with the header pre-filled.
    pub fn loan_chunk(&self, steps: usize) -> Result<ChunkLoan, IpcError> {
        let layout = ChunkLayout { steps, ..self.dims };
        let sample = self
            .chunk_pub
            .loan_slice_uninit(layout.len())
            .map_err(ipc_err("loan chunk"))?;
        let mut sample = sample.write_from_fn(|_| 0.0);
        *sample.user_header_mut() = ChunkHeader {
            actor_id: self.actor_id,
            actor_pid: std::process::id(),
            steps: steps as u32,
            obs_dim: layout.obs_dim as u32,
            act_dim: layout.act_dim as u32,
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
