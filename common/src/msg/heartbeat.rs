//! The liveness beacon an actor publishes.

use iceoryx2::prelude::ZeroCopySend;

/// Liveness beacon an actor publishes periodically (see `transport`).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("go1trpo::Heartbeat")]
#[repr(C)]
pub struct Heartbeat {
    /// Monotonic per-actor counter.
    pub seq: u64,
    /// Policy version the actor currently collects with (0 before the first weights).
    pub policy_version: u64,
    /// Total environment steps taken by this actor since it started.
    pub env_steps: u64,
    /// Id of the actor.
    pub actor_id: u32,
    /// Process id of the actor.
    pub pid: u32,
}
