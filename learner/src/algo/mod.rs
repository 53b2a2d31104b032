//! The learning algorithm, with no process, file or clock of its own: the [`Learner`]
//! (networks, hyperparameters, state) and one update from a batch (Algorithm 1, lines
//! 5–9), the storage a batch is collected into ([`rollout_buffer`]) and the [`Batch`] it
//! becomes, GAE, the value fit with its Adam, and the TRPO step ([`trpo`]).

pub(crate) mod adam;
pub(crate) mod batch;
pub(crate) mod gae;
pub(crate) mod learner;
pub(crate) mod passes;
pub(crate) mod rollout_buffer;
pub(crate) mod synthetic;
#[cfg(test)]
pub(crate) mod test_support;
pub(crate) mod trpo;
pub(crate) mod value_fit;

pub use adam::Adam;
pub use batch::Batch;
pub use learner::{Learner, LearnerState};
