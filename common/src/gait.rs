//! The gait library (ours; issue 23): gaits set by the phase offsets of the legs in the prior,
//! the generalization of eqs. 7–10. Leg i moves with phase φ_i(t) = φ(t) + o_i; legs in the
//! project's order FR, FL, RR, RL.
//!
//! | gait  | o_FR | o_FL | o_RR  | o_RL | pairs in phase           |
//! |-------|------|------|-------|------|--------------------------|
//! | trot  | 0    | π    | π     | 0    | diagonals (eqs. 7–10)    |
//! | pace  | 0    | π    | 0     | π    | lateral (same side)      |
//! | bound | 0    | 0    | π     | π    | front pair, rear pair    |
//! | pronk | 0    | 0    | 0     | 0    | all four                 |
//! | walk  | 0    | π    | π/2   | 3π/2 | none: a four-beat walk, footfalls RF, LH, LF, RH a quarter cycle apart (lateral sequence) |

use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};

/// A preset of the gait library.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Gait {
    /// The paper's trot, eqs. 7–10.
    #[default]
    Trot,
    Pace,
    Bound,
    Pronk,
    Walk,
}

impl Gait {
    pub const ALL: [Gait; 5] = [Gait::Trot, Gait::Pace, Gait::Bound, Gait::Pronk, Gait::Walk];

    /// Phase offsets o_i (rad) of legs FR, FL, RR, RL.
    pub fn phase_offsets(self) -> [f64; 4] {
        match self {
            Gait::Trot => [0.0, PI, PI, 0.0],
            Gait::Pace => [0.0, PI, 0.0, PI],
            Gait::Bound => [0.0, 0.0, PI, PI],
            Gait::Pronk => [0.0; 4],
            Gait::Walk => [0.0, PI, FRAC_PI_2, 3.0 * FRAC_PI_2],
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Gait::Trot => "trot",
            Gait::Pace => "pace",
            Gait::Bound => "bound",
            Gait::Pronk => "pronk",
            Gait::Walk => "walk",
        }
    }

    /// Parse a preset's name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|g| g.name() == name)
    }
}

/// The six leg pairs (i, j), i < j, in a fixed order.
pub const LEG_PAIRS: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];

/// Expected relative touchdown phase of leg i after leg j, in cycles in [0, 1), for legs
/// with phase offsets `o`: a leg touches down when its phase φ + o_i reaches a fixed value,
/// so t_i − t_j = (o_j − o_i) / (2π f) and (t_i − t_j) / T = (o_j − o_i) / 2π mod 1.
pub fn pair_phase(o: &[f64; 4], i: usize, j: usize) -> f64 {
    ((o[j] - o[i]) / std::f64::consts::TAU).rem_euclid(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trot_is_eqs_7_to_10_and_presets_are_distinct() {
        assert_eq!(
            Gait::Trot.phase_offsets(),
            crate::prior::LEG_PHASE_OFFSET,
            "trot must be the paper's prior"
        );
        // every two presets differ in the relative phase of at least one leg pair
        for a in Gait::ALL {
            for b in Gait::ALL {
                let (oa, ob) = (a.phase_offsets(), b.phase_offsets());
                let same = LEG_PAIRS
                    .iter()
                    .all(|&(i, j)| (pair_phase(&oa, i, j) - pair_phase(&ob, i, j)).abs() < 1e-9);
                assert_eq!(same, a == b, "{a:?} {b:?}");
            }
            assert_eq!(Gait::from_name(a.name()), Some(a));
        }
    }

    #[test]
    fn pair_phases_of_the_presets() {
        let t = Gait::Trot.phase_offsets();
        assert_eq!(pair_phase(&t, 0, 3), 0.0); // FR-RL diagonal in phase
        assert_eq!(pair_phase(&t, 0, 1), 0.5);
        let w = Gait::Walk.phase_offsets();
        // RL touches down a quarter cycle after FR, FL half, RR three quarters
        assert!((pair_phase(&w, 3, 0) - 0.25).abs() < 1e-12);
        assert!((pair_phase(&w, 1, 0) - 0.5).abs() < 1e-12);
        assert!((pair_phase(&w, 2, 0) - 0.75).abs() < 1e-12);
    }
}
