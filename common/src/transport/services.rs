//! The five services of a run: created and sized by the learner, opened as they are by the
//! actors.

use super::capacity::{CHUNK_BORROWED, CHUNK_BUFFER, CHUNK_SUBSCRIBERS, HEARTBEAT_BUFFER};
use super::error::open_err;
use super::{Capacity, Ipc, IpcError, RunNames};
use crate::msg::{ChunkHeader, Heartbeat, WeightsHeader};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

pub(super) struct Services {
    pub(super) weights: PubSubFactory<Ipc, [f64], WeightsHeader>,
    pub(super) chunks: PubSubFactory<Ipc, [f64], ChunkHeader>,
    pub(super) heartbeats: PubSubFactory<Ipc, Heartbeat, ()>,
    pub(super) to_learner: EventFactory<Ipc>,
    pub(super) to_actors: EventFactory<Ipc>,
}

impl Services {
    /// The learner's side: opens or creates every service of the run sized for `cap`. An
    /// existing service (held open by a process of an earlier learner of this run) is used if it
    /// admits at least as many ports, and refused otherwise.
    pub(super) fn create(
        node: &Node<Ipc>,
        names: &RunNames,
        cap: Capacity,
    ) -> Result<Self, IpcError> {
        let n = cap.ports();
        let too_small = |what: &'static str| {
            move |e: &dyn core::fmt::Debug| {
                IpcError::new(
                    format!("open {what}"),
                    format!(
                        "{e:?}: the run's services exist already with a smaller capacity than {} actors (held open by a process of an earlier learner of this run, e.g. an actor started by hand: stop it, or ask for fewer --actors)",
                        cap.actors
                    ),
                )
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
    pub(super) fn open_existing(node: &Node<Ipc>, names: &RunNames) -> Result<Self, IpcError> {
        let weights = node
            .service_builder(&names.service("weights")?)
            .publish_subscribe::<[f64]>()
            .user_header::<WeightsHeader>()
            .open()
            .map_err(open_err("open weights service"))?;
        let chunks = node
            .service_builder(&names.service("chunks")?)
            .publish_subscribe::<[f64]>()
            .user_header::<ChunkHeader>()
            .open()
            .map_err(open_err("open chunks service"))?;
        let heartbeats = node
            .service_builder(&names.service("heartbeats")?)
            .publish_subscribe::<Heartbeat>()
            .open()
            .map_err(open_err("open heartbeats service"))?;
        let to_learner = node
            .service_builder(&names.service("to_learner")?)
            .event()
            .open()
            .map_err(open_err("open to_learner event"))?;
        let to_actors = node
            .service_builder(&names.service("to_actors")?)
            .event()
            .open()
            .map_err(open_err("open to_actors event"))?;
        Ok(Self {
            weights,
            chunks,
            heartbeats,
            to_learner,
            to_actors,
        })
    }

    /// The capacity the services were created with (as actors see it).
    pub(super) fn capacity(&self) -> Capacity {
        let ports = self.chunks.static_config().max_publishers();
        Capacity {
            actors: ports.saturating_sub(8) / 2,
        }
    }
}
