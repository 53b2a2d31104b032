//! The actor processes of a run: the [`supervisor`] starts children and replaces those
//! that die, the [`judge`] decides from heartbeats and deadlines which actors are lost and
//! who collects which share of a batch, and the [`crew`] puts both together for the
//! collect step of training.

pub(crate) mod crew;
pub(crate) mod judge;
pub(crate) mod supervisor;
