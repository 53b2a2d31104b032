//! The learner process: the TRPO learner and its update (GAE, value fit, TRPO step), the
//! training loop (collect, update, log, save), actor supervision, checkpoints, metrics,
//! export and benchmarks. It simulates nothing and links no MuJoCo: the actors do that.
pub mod adam;
pub mod algorithm;
pub mod bench;
pub mod bench_ingest;
pub mod bench_rollout;
pub mod bench_train;
pub mod cg;
pub mod checkpoint_check;
pub mod collect;
pub mod crew;
pub mod deadline;
pub mod episode_window;
pub mod export;
pub mod fvp;
pub mod gae;
pub mod iteration_log;
pub mod metrics;
pub mod onnx_proto;
pub mod rollout_buffer;
pub mod run_lock;
pub mod runner;
pub mod shards;
pub mod supervisor;
pub mod surrogate;
pub mod tensorboard;
pub mod train_state;
pub mod trpo;
pub mod value_fit;
