//! TRPO, GAE, value fit, supervision and checkpoints.
