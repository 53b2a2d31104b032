//! Typed payloads exchanged between the learner and the actors over iceoryx2.
//!
//! Every message is an iceoryx2 publish-subscribe sample whose payload is a flat `[f64]` slice and
//! whose user header is one of the `#[repr(C)]` structs below. The slice layout of each message is
//! described by a layout type ([`WeightsLayout`], [`ChunkLayout`]) that hands out typed views over
//! the raw slice, so the actor writes a chunk straight into a loaned sample and the learner reads
//! its blocks in place: no intermediate buffer and no serialization on the data path.
//!
//! Modules: `weights` (the weights sample), `chunk` (the chunk header, its body layout and the
//! views over it), `validate` (the checks a received chunk passes), `heartbeat` (the liveness
//! beacon). Every public item is re-exported here.

mod chunk;
mod heartbeat;
mod validate;
mod weights;

pub use chunk::{
    Block, ChunkHeader, ChunkLayout, ChunkView, ChunkViewMut, EpisodeRecord, mark_segments,
};
pub use heartbeat::Heartbeat;
pub use validate::{ChunkError, ChunkExpect, validate_chunk};
pub use weights::{WEIGHTS_FLAG_STOP, WeightsHeader, WeightsLayout, mlp_param_count};
