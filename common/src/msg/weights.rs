//! The weights sample the learner publishes: its header, the layout of its body (policy
//! parameters, normalizer statistics, share table) and the parameter count of a network.

use core::ops::Range;
use iceoryx2::prelude::ZeroCopySend;

/// Header flag: the learner is shutting down; actors should exit cleanly.
pub const WEIGHTS_FLAG_STOP: u32 = 1;

/// User header of a weights sample. Body: `params[n_policy_params]`, `mean[obs_dim]`,
/// `m2[obs_dim]` (see [`WeightsLayout`]): with `obs_count`, the learner's normalizer
/// statistics exactly (`normalizer::RunningNorm::with_stats`); then the share table,
/// `n_shares` pairs `(pid, steps)`: the steps each listed actor process is asked for.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("go1trpo::WeightsHeader.v6")]
#[repr(C)]
pub struct WeightsHeader {
    /// Policy version; chunks collected with these weights carry it back.
    pub version: u64,
    /// Wall-clock (`CLOCK_REALTIME`) nanoseconds at publication; diagnostics only.
    pub sent_at_ns: u64,
    /// Observations behind the normalizer statistics in the body (0: none yet).
    pub obs_count: u64,
    /// Number of flat policy parameters at the start of the body.
    pub n_policy_params: u32,
    /// Observation dimension (length of `mean` and of `m2`).
    pub obs_dim: u32,
    /// Action dimension of the policy.
    pub act_dim: u32,
    /// Steps each actor should collect for this version when there is no share table
    /// (`n_shares` 0); with a table, an actor it does not list collects nothing.
    pub steps_per_actor: u32,
    /// Bit set of `WEIGHTS_FLAG_*`.
    pub flags: u32,
    /// Entries of the share table after `m2`.
    pub n_shares: u32,
    /// Process id of the learner (0: unknown), so that an actor can tell that it is alive.
    pub learner_pid: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The push curriculum's largest training push (N) for this version (0 without
    /// `[perturb.pushes]`).
    pub push_max_newtons: f64,
    /// The terrain curriculum's upper bound of the roughness range (m) for this version
    /// (`[perturb.terrain]`'s `max_m`; 0 without terrain; actors ignore it without a ramp).
    pub terrain_max_m: f64,
    /// The command curriculum's progress in [0, 1] for this version
    /// (`[command]`'s `ramp_progress`; actors ignore it without a ramp).
    pub command_ramp: f64,
}

/// Layout of a weights body: `params | mean | m2`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WeightsLayout {
    /// Number of flat policy parameters.
    pub n_policy_params: usize,
    /// Observation dimension.
    pub obs_dim: usize,
}

impl WeightsLayout {
    /// Total number of f64 in the body.
    pub fn len(&self) -> usize {
        self.n_policy_params + 2 * self.obs_dim
    }

    /// True when the body would be empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Range of the policy parameters.
    pub fn params(&self) -> Range<usize> {
        0..self.n_policy_params
    }

    /// Range of the observation-normalization mean.
    pub fn mean(&self) -> Range<usize> {
        self.n_policy_params..self.n_policy_params + self.obs_dim
    }

    /// Range of the observation-normalization sums of squared deviations (M2).
    pub fn m2(&self) -> Range<usize> {
        self.n_policy_params + self.obs_dim..self.len()
    }

    /// Layout announced by a header.
    pub fn of(header: &WeightsHeader) -> Self {
        Self {
            n_policy_params: header.n_policy_params as usize,
            obs_dim: header.obs_dim as usize,
        }
    }
}

/// Number of parameters of a fully connected network with the given layer sizes
/// (weights and biases), e.g. `[36, 128, 128, 12]`.
pub fn mlp_param_count(sizes: &[usize]) -> usize {
    sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_layout_matches_paper_network() {
        // 34 + 2 inputs -> 128 -> 128 -> 12, plus 12 log-sigmas, plus mean and std of 36.
        let n = mlp_param_count(&[36, 128, 128, 12]) + 12;
        assert_eq!(n, 36 * 128 + 128 + 128 * 128 + 128 + 128 * 12 + 12 + 12);
        let w = WeightsLayout {
            n_policy_params: n,
            obs_dim: 36,
        };
        assert_eq!(w.len(), n + 72);
        assert_eq!(w.mean(), n..n + 36);
        assert_eq!(w.m2(), n + 36..n + 72);
    }
}
