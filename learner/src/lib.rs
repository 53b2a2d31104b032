//! TRPO, GAE, value fit, supervision and checkpoints.
pub mod trpo;
pub mod adam;
pub mod cg;
pub mod gae;
pub mod surrogate;
pub mod fvp;
pub mod plot;
pub mod value_fit;
pub mod update;
pub mod bench;
