//! One actor's end of a run: receives weights, loans, fills and sends chunks, publishes
//! heartbeats and tells whether the learner is alive.

use super::nodes::run_nodes;
use super::services::Services;
use super::wait::{EVENT_CHUNK, EVENT_JOIN, Woke, wait_once};
use super::{Capacity, Ipc, IpcError, RunNames, ipc_err, now_ns};
use crate::msg::{
    Block, ChunkHeader, ChunkLayout, ChunkViewMut, Heartbeat, WeightsHeader, WeightsLayout,
};
use core::time::Duration;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use std::time::Instant;

/// The latest weights an actor holds, still in shared memory.
pub struct ReceivedWeights {
    sample: Sample<Ipc, [f64], WeightsHeader>,
}

impl ReceivedWeights {
    pub(super) fn new(sample: Sample<Ipc, [f64], WeightsHeader>) -> Self {
        Self { sample }
    }

    /// The whole body as sent (parameters, statistics, share table), for relays.
    pub fn body(&self) -> &[f64] {
        self.sample.payload()
    }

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
    /// Stamped on every chunk: the digest of the config this actor runs.
    config_digest: [u8; 20],
    dims: ChunkLayout,
    weights_sub: Subscriber<Ipc, [f64], WeightsHeader>,
    latest: Option<ReceivedWeights>,
    chunk_pub: Publisher<Ipc, [f64], ChunkHeader>,
    heartbeat_pub: Publisher<Ipc, Heartbeat, ()>,
    listener: Listener<Ipc>,
    notifier: Notifier<Ipc>,
    chunk_seq: u64,
    heartbeat_seq: u64,
    /// When the last heartbeat went out (`None` before the first), for
    /// [`ActorPorts::heartbeat_if_due`].
    last_beat: Option<Instant>,
    _services: Services,
    _node: Node<Ipc>,
}

impl ActorPorts {
    /// Opens actor `actor_id`'s ports of run `run` and announces the actor to the learner.
    /// The run's services must exist (a learner created them; see
    /// [`IpcError::is_missing_service`]) and are taken with the capacity the learner gave them.
    /// `max_chunk` gives the dims and the expected largest chunk (initial max slice length; a
    /// larger loan grows the allocation). `config_digest`, the
    /// [`Config::chunk_digest`](crate::config::Config::chunk_digest) of the config the actor
    /// really runs, is stamped on every chunk it sends.
    pub fn open(
        run: &str,
        actor_id: u32,
        max_chunk: ChunkLayout,
        config_digest: [u8; 20],
    ) -> Result<Self, IpcError> {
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
            config_digest,
            dims: max_chunk,
            weights_sub,
            latest: None,
            chunk_pub,
            heartbeat_pub,
            listener,
            notifier,
            chunk_seq: 0,
            heartbeat_seq: 0,
            last_beat: None,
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
            config_digest: self.config_digest,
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
            return Err(IpcError::new(
                "loan chunk",
                format!(
                    "a body of {} values for {steps} steps, which take {}",
                    body.len(),
                    layout.len()
                ),
            ));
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
            config_digest: self.config_digest,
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

    /// Publishes a heartbeat now (cheap) and records when, for
    /// [`ActorPorts::heartbeat_if_due`].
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
        self.last_beat = Some(Instant::now());
        Ok(())
    }

    /// Publishes a heartbeat if `every` has passed since the last one (sent by this or by
    /// [`ActorPorts::heartbeat`]) or none was sent yet; returns whether it sent one.
    ///
    /// Call it whatever woke the actor (weights, a timed-out wait, a step of a long chunk):
    /// the time since the last beat decides, not the reason for waking. A learner hears of an
    /// actor it did not start only from its heartbeats, and a learner resumed after this actor
    /// joined the one before never asks it for steps (so no chunk, and no beat after a chunk)
    /// while it publishes weights every few hundred milliseconds for its own actors (so the
    /// actor's wait for weights never times out): beating only on a timeout or after a chunk
    /// would leave such an actor unheard.
    pub fn heartbeat_if_due(
        &mut self,
        policy_version: u64,
        env_steps: u64,
        every: Duration,
    ) -> Result<bool, IpcError> {
        if self.last_beat.is_some_and(|t| t.elapsed() < every) {
            return Ok(false);
        }
        self.heartbeat(policy_version, env_steps)?;
        Ok(true)
    }

    /// True while a live learner node of this run exists.
    pub fn learner_alive(&self) -> Result<bool, IpcError> {
        let learner = self.names.name("learner");
        Ok(run_nodes(&self.names)?
            .iter()
            .any(|(name, _, alive)| *alive && *name == learner))
    }
}
