//! `learner train`: the [`Trainer`] and its loop (collect → update → log → save), the
//! process plumbing of a run ([`session`]: run-directory lock, config for the actors,
//! shared-memory ports, metrics files, supervised actors), the collect step ([`collect`]),
//! the log step ([`log`]), and what a run carries across iterations and resumes: its
//! counters ([`progress`], with the window of recent episodes, [`episode_window`]) and
//! its checkpoint, validated on load ([`checkpoint`]), and how a run starts ([`start`]).

pub(crate) mod args;
pub(crate) mod checkpoint;
pub(crate) mod collect;
pub(crate) mod episode_window;
pub(crate) mod log;
pub(crate) mod progress;
pub(crate) mod run_lock;
pub(crate) mod session;
pub(crate) mod start;
pub(crate) mod trainer;

pub use checkpoint::TrainCheckpoint;
pub use episode_window::EpisodeWindow;
pub use progress::Progress;
pub use session::{remove_shared_files, run_name};
pub use trainer::{Summary, TrainArgs, Trainer, train};
