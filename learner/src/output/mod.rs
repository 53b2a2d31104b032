//! What a run and a trained policy leave on screen and on disk: the progress line
//! ([`progress_line`]), metrics.csv ([`metrics`]), TensorBoard event files
//! ([`tensorboard`]) and the exported policy ([`export`], written as ONNX through
//! [`onnx_proto`]). Nothing here knows the training loop: it formats and writes what it
//! is given.

pub mod export;
pub(crate) mod metrics;
pub(crate) mod onnx_proto;
pub(crate) mod progress_line;
pub mod tensorboard;
