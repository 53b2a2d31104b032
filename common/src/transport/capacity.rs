//! The size of a run's services: how many actors it admits ([`Capacity`], fixed by the
//! learner that creates the services) and the queue depths of each connection.

/// Most actors a learner may start for one run (`learner train --actors`); a run's services are
/// sized at run time for the actors it asks for (see [`Capacity`]).
pub const MAX_ACTORS_LIMIT: usize = 256;
/// Room for actors started by hand (`actor run`) next to a learner's children.
pub const BY_HAND_SPARE: usize = 16;

/// Chunks queued per actor at the learner. iceoryx2 gives every publisher-subscriber
/// connection its own queue, so this bounds one actor's backlog, whatever the number of actors:
/// an actor sends one chunk per weights version it is asked for, a few per batch at most.
pub(super) const CHUNK_BUFFER: usize = 8;
pub(super) const CHUNK_BORROWED: usize = MAX_HELD_CHUNKS;
/// How many [`ReceivedChunk`](super::ReceivedChunk)s the learner may hold at once.
pub const MAX_HELD_CHUNKS: usize = 4;
pub(super) const CHUNK_SUBSCRIBERS: usize = 2;
/// Heartbeats queued per actor at the learner (per connection, as chunks): an actor beats at
/// most twice a second while idle and once per chunk, so 16 cover a learner that does not read
/// them for several seconds (an update, a checkpoint). Older ones are overwritten, which the
/// learner sees as a gap in the sequence numbers and counts.
pub(super) const HEARTBEAT_BUFFER: usize = 16;

/// The size of a run's services, fixed by the learner that creates them. Actors open the
/// existing services as they are ([`ActorPorts::open`](super::ActorPorts::open) makes no capacity demands), so an actor
/// started by hand gets the capacity of the run it joins.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Capacity {
    /// Actor processes that may be connected at once: the learner's children and the actors
    /// started by hand.
    pub actors: usize,
}

/// More actors asked for than a run admits.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "--actors {children} is more than the limit of {MAX_ACTORS_LIMIT} actors per run (MAX_ACTORS_LIMIT)"
)]
pub struct TooManyActors {
    pub children: usize,
}

impl Capacity {
    /// Room for `children` actors started by the learner plus [`BY_HAND_SPARE`] started by hand.
    /// Refuses more than [`MAX_ACTORS_LIMIT`] children.
    pub fn for_children(children: usize) -> Result<Self, TooManyActors> {
        if children > MAX_ACTORS_LIMIT {
            return Err(TooManyActors { children });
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capacity_follows_the_actor_count_and_refuses_more_than_the_limit() {
        let c = Capacity::for_children(256).unwrap();
        assert_eq!(c.actors, 256 + BY_HAND_SPARE);
        assert_eq!(c.ports(), 2 * (256 + BY_HAND_SPARE) + 8);
        assert_eq!(Capacity::for_children(0).unwrap().actors, BY_HAND_SPARE);
        let e = Capacity::for_children(MAX_ACTORS_LIMIT + 1)
            .unwrap_err()
            .to_string();
        assert!(e.contains("257") && e.contains("limit of 256"), "{e}");
    }
}
