//! The TRPO policy step (Sec. II-C/D) and its pieces: the surrogate and its gradient
//! ([`surrogate`]), the Gaussian mean KL ([`kl`]), the Fisher-vector product ([`fvp`]),
//! conjugate gradient ([`cg`]), the step itself with its line search ([`step`]), and the
//! thread pool that splits the batch's sums over threads ([`shards`]).

pub(crate) mod cg;
pub(crate) mod fvp;
pub(crate) mod kl;
pub(crate) mod shards;
pub(crate) mod step;
pub(crate) mod surrogate;
