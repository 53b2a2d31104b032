//! The actor processes of a run: the [`supervisor`] starts children and replaces those
//! that die, the [`judge`] decides from heartbeats, deadlines and the actors' scheduling
//! ([`sched`]: time spent waiting for a CPU is not charged) which actors are lost and who
//! collects which share of a batch, and the [`crew`] puts them together for the collect
//! step of training.

pub(crate) mod crew;
pub(crate) mod judge;
pub(crate) mod sched;
pub(crate) mod supervisor;
