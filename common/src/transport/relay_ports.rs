//! A relay's ends of a run: a process that carries the messages of actors on another host
//! (`go1-bridge serve`) into this host's services, and this host's weights out. It is no
//! actor: its nodes are named `go1trpo/<run>/bridge/…`, so the learner never counts them.
//!
//! [`RelayIn`] publishes chunks and heartbeats exactly as the remote actors sent them
//! (their sequence numbers and pids kept, so that the learner's loss counting and its
//! judgement of each actor work unchanged); [`RelayOut`] receives the weights. They are two
//! types because each is used by its own thread (iceoryx2's `ipc` ports are single-threaded).

use super::actor_ports::ReceivedWeights;
use super::nodes::run_nodes;
use super::services::Services;
use super::wait::{EVENT_CHUNK, EVENT_JOIN, Woke, wait_once};
use super::{Ipc, IpcError, RunNames, ipc_err};
use crate::msg::{ChunkHeader, ChunkLayout, Heartbeat, WeightsHeader};
use core::time::Duration;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::time::Instant;

/// True while a live learner node of the run named by `names` exists.
fn learner_alive(names: &RunNames) -> Result<bool, IpcError> {
    let learner = names.name("learner");
    Ok(run_nodes(names)?
        .iter()
        .any(|(name, _, alive)| *alive && *name == learner))
}

/// The relay's inbound end: publishes remote actors' chunks and heartbeats.
pub struct RelayIn {
    names: RunNames,
    chunk_pub: Publisher<Ipc, [f64], ChunkHeader>,
    heartbeat_pub: Publisher<Ipc, Heartbeat, ()>,
    notifier: Notifier<Ipc>,
    _services: Services,
    _node: Node<Ipc>,
}

impl RelayIn {
    /// Opens the inbound end of relay `what` (a node `bridge/<what>/in`) of run `run`, whose
    /// services a learner created; `max_chunk` is the expected largest chunk.
    pub fn open(run: &str, what: &str, max_chunk: ChunkLayout) -> Result<Self, IpcError> {
        let names = RunNames::new(run)?;
        let node = names.node(&format!("bridge/{what}/in"))?;
        let services = Services::open_existing(&node, &names)?;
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
        let notifier = services
            .to_learner
            .notifier_builder()
            .default_event_id(EVENT_CHUNK)
            .create()
            .map_err(ipc_err("create to_learner notifier"))?;
        Ok(Self {
            names,
            chunk_pub,
            heartbeat_pub,
            notifier,
            _services: services,
            _node: node,
        })
    }

    /// Publishes a chunk with `header` as given (nothing restamped) and `body`, and wakes
    /// the learner. The learner validates it like every other chunk.
    pub fn forward_chunk(&self, header: &ChunkHeader, body: &[f64]) -> Result<(), IpcError> {
        let sample = self
            .chunk_pub
            .loan_slice_uninit(body.len())
            .map_err(ipc_err("loan chunk"))?;
        let mut sample = sample.write_from_slice(body);
        *sample.user_header_mut() = *header;
        sample.send().map_err(ipc_err("send chunk"))?;
        self.notifier.notify().map_err(ipc_err("notify chunk"))?;
        Ok(())
    }

    /// Publishes a heartbeat as given.
    pub fn forward_heartbeat(&self, hb: &Heartbeat) -> Result<(), IpcError> {
        self.heartbeat_pub
            .send_copy(*hb)
            .map_err(ipc_err("send heartbeat"))?;
        Ok(())
    }

    /// True while a live learner node of this run exists.
    pub fn learner_alive(&self) -> Result<bool, IpcError> {
        learner_alive(&self.names)
    }
}

/// The relay's outbound end: receives the weights the learner publishes.
pub struct RelayOut {
    names: RunNames,
    weights_sub: Subscriber<Ipc, [f64], WeightsHeader>,
    latest: Option<ReceivedWeights>,
    listener: Listener<Ipc>,
    _notifier: Notifier<Ipc>,
    _services: Services,
    _node: Node<Ipc>,
}

impl RelayOut {
    /// Opens the outbound end of relay `what` (a node `bridge/<what>/out`) of run `run` and
    /// asks the learner for its latest weights.
    pub fn open(run: &str, what: &str) -> Result<Self, IpcError> {
        let names = RunNames::new(run)?;
        let node = names.node(&format!("bridge/{what}/out"))?;
        let services = Services::open_existing(&node, &names)?;
        let weights_sub = services
            .weights
            .subscriber_builder()
            .buffer_size(1)
            .history_request(1)
            .create()
            .map_err(ipc_err("create weights subscriber"))?;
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
            weights_sub,
            latest: None,
            listener,
            _notifier: notifier,
            _services: services,
            _node: node,
        })
    }

    /// Waits up to `timeout` for weights other than version `seen` (any weights when
    /// `None`): a restarted learner may publish a version already seen, so the relay
    /// forwards every new sample, not only newer versions. `None` on timeout or signal.
    pub fn wait_weights(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<&ReceivedWeights>, IpcError> {
        let deadline = Instant::now() + timeout;
        loop {
            let mut got = false;
            while let Some(sample) = self
                .weights_sub
                .receive()
                .map_err(ipc_err("receive weights"))?
            {
                self.latest = Some(ReceivedWeights::new(sample));
                got = true;
            }
            if got {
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

    /// True while a live learner node of this run exists.
    pub fn learner_alive(&self) -> Result<bool, IpcError> {
        learner_alive(&self.names)
    }
}

/// Wakes a process blocked on the run's `to_learner` event (for the relay on an actor host,
/// whose loop waits there for its actors' chunks and must also wake for weights that came
/// over the link). Owned by the thread that wakes.
pub struct Waker {
    notifier: Notifier<Ipc>,
    _services: Services,
    _node: Node<Ipc>,
}

impl Waker {
    /// Opens waker `what` (a node `bridge/<what>/waker`) of run `run`.
    pub fn open(run: &str, what: &str) -> Result<Self, IpcError> {
        let names = RunNames::new(run)?;
        let node = names.node(&format!("bridge/{what}/waker"))?;
        let services = Services::open_existing(&node, &names)?;
        let notifier = services
            .to_learner
            .notifier_builder()
            .default_event_id(EVENT_CHUNK)
            .create()
            .map_err(ipc_err("create to_learner notifier"))?;
        Ok(Self {
            notifier,
            _services: services,
            _node: node,
        })
    }

    /// Wakes the waiting process.
    pub fn wake(&self) -> Result<(), IpcError> {
        self.notifier.notify().map_err(ipc_err("notify"))?;
        Ok(())
    }
}
