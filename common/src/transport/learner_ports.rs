//! The learner's end of a run: publishes weights, receives chunks and heartbeats, serves
//! actors that join and counts lost messages.

use super::capacity::CHUNK_BUFFER;
use super::losses::{Loss, LossKind, SeqGaps};
use super::nodes::run_nodes;
use super::services::Services;
use super::wait::{EVENT_JOIN, EVENT_WEIGHTS, Woke, wait_once};
use super::{ActorNode, Capacity, Ipc, IpcError, RunNames, ipc_err, now_ns};
use crate::msg::{
    ChunkError, ChunkExpect, ChunkHeader, ChunkLayout, ChunkView, Heartbeat, WeightsHeader,
    WeightsLayout, validate_chunk,
};
use core::time::Duration;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use std::time::Instant;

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
            return Err(IpcError::new(
                "publish weights",
                format!(
                    "sizes params {} mean {} m2 {} differ from the layout {l:?}",
                    params.len(),
                    mean.len(),
                    m2.len()
                ),
            ));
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
    /// At most [`MAX_HELD_CHUNKS`](super::MAX_HELD_CHUNKS) received chunks may be alive at
    /// once: copy each into the batch and drop it.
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

    /// Blocks up to `timeout` for one wakeup (a chunk, an actor joining, a
    /// [`Waker`](super::Waker)), serving joiners, without taking anything: for a relay
    /// that waits on more than chunks. Returns false when a signal interrupted the wait.
    pub fn wait_event(&self, timeout: Duration) -> Result<bool, IpcError> {
        match wait_once(&self.listener, timeout)? {
            Woke::Events { joined } => self.serve_joiners(joined)?,
            Woke::Timeout => {}
            Woke::Signal => return Ok(false),
        }
        Ok(true)
    }

    /// Non-blocking: the next chunk received, if any (see [`LearnerPorts::wait_chunk`]).
    pub fn try_chunk(&self) -> Result<Option<ReceivedChunk>, IpcError> {
        let Some(sample) = self.chunk_sub.receive().map_err(ipc_err("receive chunk"))? else {
            return Ok(None);
        };
        let h = sample.user_header();
        self.note_seq(LossKind::Chunk, h.actor_pid, h.actor_id, h.seq);
        Ok(Some(ReceivedChunk { sample }))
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
