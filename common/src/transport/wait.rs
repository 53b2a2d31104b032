//! Event-driven waiting: the event ids of the run's two event services and one blocking
//! wait on a listener that drains every pending notification, so that no wait loop spins.

use super::{Ipc, IpcError, ipc_err};
use core::time::Duration;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::EventId;

/// Event id: an actor published a chunk.
pub const EVENT_CHUNK: EventId = EventId::new(1);
/// Event id: an actor opened its ports and wants the latest weights.
pub const EVENT_JOIN: EventId = EventId::new(2);
/// Event id: the learner published weights.
pub const EVENT_WEIGHTS: EventId = EventId::new(1);

/// Outcome of one blocking wait on a listener.
pub(super) enum Woke {
    /// Notifications arrived (all drained); `joined` tells whether one was [`EVENT_JOIN`].
    Events { joined: bool },
    /// The timeout passed.
    Timeout,
    /// A signal interrupted the wait.
    Signal,
}

/// Blocks on `listener` until a notification or `timeout`, then drains every pending
/// notification, so a caller's wait loop never spins.
pub(super) fn wait_once(listener: &Listener<Ipc>, timeout: Duration) -> Result<Woke, IpcError> {
    let mut joined = false;
    match listener.timed_wait(|e| joined |= e.id == EVENT_JOIN, timeout) {
        Ok(0) => Ok(Woke::Timeout),
        Ok(_) => Ok(Woke::Events { joined }),
        Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(Woke::Signal),
        Err(e) => Err(ipc_err("wait for event")(e)),
    }
}
