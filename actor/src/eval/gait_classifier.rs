//! The gait classifier (ours; issue 23): which preset of the gait library (`common::gait`) an
//! episode's foot contacts match, generalizing the diagonal pairing of `gait_metrics`.
//!
//! From the contacts sampled at the control rate:
//!
//! 1. touchdowns: the steps at which a foot is in contact after at least [`MIN_SWING_STEPS`]
//!    steps in the air (shorter gaps are contact chatter, not a step);
//! 2. the stride period T: the median of the intervals between consecutive touchdowns of the
//!    same foot, over all four feet;
//! 3. per leg pair (i, j), both ways: for each touchdown t_i of leg i, the latest touchdown
//!    t_j ≤ t_i of leg j, if it lies within [`MAX_LAG_PERIODS`] T, gives the relative phase
//!    Δ = ((t_i − t_j) / T) mod 1, and each touchdown of j against the latest of i gives −Δ;
//!    a touchdown with no such partner is unmatched. The pair's phase difference is the
//!    circular mean of its Δ (in cycles), and R ∈ [0, 1] the length of their mean unit vector
//!    (1: locked, 0: no relation);
//! 4. the agreement with a preset whose pair phases are p_ij (`common::gait::pair_phase`):
//!    the mean over pairs, and within a pair over its touchdowns, of (1 + cos 2π(Δ − p_ij)) / 2,
//!    an unmatched touchdown counting 1/2: 1 for a perfect match, 1/2 for unrelated legs, 0
//!    for the opposite phase. A foot held on the ground (or in the air) after a few steps thus
//!    pulls its pairs towards 1/2 by the steps the other feet take without it, so a gait
//!    cannot match a preset by leaving a foot out; a pair with no touchdown at all counts
//!    1/2. The best match is the preset of the largest agreement.
//!
//! Episodes are pooled by summing the unit vectors ([`PairSums::add`]).

use common::gait::{Gait, LEG_PAIRS, pair_phase};
use serde::Serialize;
use std::f64::consts::TAU;

/// Steps in the air before a contact counts as a touchdown.
pub const MIN_SWING_STEPS: usize = 2;

/// The longest lag, in stride periods, from a touchdown of leg j to one of leg i that still
/// gives their relative phase: a foot that stepping legs have left behind (held down after
/// a few early steps) would otherwise lend every later touchdown of the others a locked,
/// meaningless phase against its last one.
pub const MAX_LAG_PERIODS: f64 = 1.5;

/// Sums of the relative-phase unit vectors of the six leg pairs (order `LEG_PAIRS`), and the
/// stride periods they were measured with.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PairSums {
    cos: [f64; 6],
    sin: [f64; 6],
    n: [usize; 6],
    /// Touchdowns of either foot of the pair with no recent touchdown of the other.
    unmatched: [usize; 6],
    period_sum: f64,
    episodes_with_period: usize,
}

/// What the classifier says about one or more episodes.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct GaitClassification {
    /// Mean stride period (s) of the episodes; `NaN` without two touchdowns of one foot.
    pub stride_period_s: f64,
    /// Relative touchdown phase of each pair (i, j), in cycles in [0, 1): keys like "FR-FL"
    /// (leg i after leg j); `NaN` without touchdowns.
    pub pair_phase: Vec<(String, f64)>,
    /// Locking R of each pair, same order.
    pub pair_locking: Vec<f64>,
    /// Agreement with each preset.
    pub agreement: Vec<(String, f64)>,
    /// The preset of the largest agreement (`None` without touchdowns).
    pub best_gait: Option<String>,
    pub best_agreement: f64,
}

/// Steps at which each foot touches down.
pub(crate) fn touchdowns(contacts: &[[bool; 4]]) -> [Vec<usize>; 4] {
    let mut out: [Vec<usize>; 4] = Default::default();
    for (leg, steps) in out.iter_mut().enumerate() {
        let mut air = 0usize;
        for (k, c) in contacts.iter().enumerate() {
            if c[leg] {
                if air >= MIN_SWING_STEPS {
                    steps.push(k);
                }
                air = 0;
            } else {
                air += 1;
            }
        }
    }
    out
}

/// Median interval (steps) between consecutive touchdowns of the same foot; `None` without one.
pub(crate) fn stride_steps(td: &[Vec<usize>; 4]) -> Option<f64> {
    let mut gaps: Vec<usize> = td
        .iter()
        .flat_map(|t| t.windows(2).map(|w| w[1] - w[0]))
        .collect();
    if gaps.is_empty() {
        return None;
    }
    gaps.sort_unstable();
    let m = gaps.len();
    Some(if m % 2 == 1 {
        gaps[m / 2] as f64
    } else {
        0.5 * (gaps[m / 2 - 1] + gaps[m / 2]) as f64
    })
}

impl PairSums {
    /// The sums of one episode's contacts (sampled every `dt` s).
    pub fn of_episode(contacts: &[[bool; 4]], dt: f64) -> Self {
        let td = touchdowns(contacts);
        let mut s = Self::default();
        let Some(period) = stride_steps(&td) else {
            return s;
        };
        s.period_sum = period * dt;
        s.episodes_with_period = 1;
        for (p, &(i, j)) in LEG_PAIRS.iter().enumerate() {
            // both ways: each touchdown of i against the latest of j (Δ), and each of j
            // against the latest of i (−Δ), so that a pair rests on the steps of both feet
            for (a, b, sign) in [(i, j, 1.0), (j, i, -1.0)] {
                for &ta in &td[a] {
                    let k = td[b].partition_point(|&tb| tb <= ta);
                    if k == 0 && !td[b].is_empty() {
                        // before b's first step of the episode
                        continue;
                    }
                    // b never steps, or stopped: no phase, as unrelated legs
                    if k == 0 || (ta - td[b][k - 1]) as f64 > MAX_LAG_PERIODS * period {
                        s.unmatched[p] += 1;
                        continue;
                    }
                    let d = ((ta - td[b][k - 1]) as f64 / period).rem_euclid(1.0);
                    s.cos[p] += (TAU * d).cos();
                    s.sin[p] += sign * (TAU * d).sin();
                    s.n[p] += 1;
                }
            }
        }
        s
    }

    /// Pool another episode in.
    pub fn add(&mut self, o: &Self) {
        for p in 0..6 {
            self.cos[p] += o.cos[p];
            self.sin[p] += o.sin[p];
            self.n[p] += o.n[p];
            self.unmatched[p] += o.unmatched[p];
        }
        self.period_sum += o.period_sum;
        self.episodes_with_period += o.episodes_with_period;
    }

    /// Circular mean phase (cycles in [0, 1)) and locking R of pair `p`.
    fn pair(&self, p: usize) -> (f64, f64) {
        if self.n[p] == 0 {
            return (f64::NAN, f64::NAN);
        }
        let (c, s) = (
            self.cos[p] / self.n[p] as f64,
            self.sin[p] / self.n[p] as f64,
        );
        ((s.atan2(c) / TAU).rem_euclid(1.0), c.hypot(s))
    }

    /// Agreement with phase offsets `o` (step 4 of the module's description); `NaN` when no
    /// pair has a measured Δ.
    pub fn agreement(&self, o: &[f64; 4]) -> f64 {
        if self.n.iter().all(|&n| n == 0) {
            return f64::NAN;
        }
        let mut sum = 0.0;
        for (p, &(i, j)) in LEG_PAIRS.iter().enumerate() {
            let (n, u) = (self.n[p] as f64, self.unmatched[p] as f64);
            if n + u == 0.0 {
                // no relation measured: as unrelated legs
                sum += 0.5;
                continue;
            }
            let target = TAU * pair_phase(o, i, j);
            // the sum of cos(2π Δ − target) over the measured Δ, 0 (1/2 each) for the rest
            let sum_cos = self.cos[p] * target.cos() + self.sin[p] * target.sin();
            sum += 0.5 * (1.0 + sum_cos / (n + u));
        }
        sum / LEG_PAIRS.len() as f64
    }

    pub fn classify(&self) -> GaitClassification {
        const NAMES: [&str; 4] = ["FR", "FL", "RR", "RL"];
        let pairs: Vec<(f64, f64)> = (0..6).map(|p| self.pair(p)).collect();
        let agreement: Vec<(String, f64)> = Gait::ALL
            .iter()
            .map(|g| (g.name().to_string(), self.agreement(&g.phase_offsets())))
            .collect();
        let best = agreement
            .iter()
            .filter(|(_, a)| a.is_finite())
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .cloned();
        GaitClassification {
            stride_period_s: if self.episodes_with_period == 0 {
                f64::NAN
            } else {
                self.period_sum / self.episodes_with_period as f64
            },
            pair_phase: LEG_PAIRS
                .iter()
                .zip(&pairs)
                .map(|(&(i, j), &(d, _))| (format!("{}-{}", NAMES[i], NAMES[j]), d))
                .collect(),
            pair_locking: pairs.iter().map(|&(_, r)| r).collect(),
            best_gait: best.as_ref().map(|(n, _)| n.clone()),
            best_agreement: best.map_or(f64::NAN, |(_, a)| a),
            agreement,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Contacts of a gait with leg phase offsets `o`: leg i is in stance while its phase
    /// φ + o_i (mod 2π) lies in [0, 2π·duty), at `steps_per_cycle` samples per cycle.
    fn synthetic(o: &[f64; 4], duty: f64, steps_per_cycle: usize, cycles: usize) -> Vec<[bool; 4]> {
        // in whole samples, so that no stance edge depends on rounding
        let n = steps_per_cycle;
        let off: [usize; 4] = std::array::from_fn(|i| (o[i] / TAU * n as f64).round() as usize);
        let stance = (duty * n as f64).round() as usize;
        (0..n * cycles)
            .map(|k| std::array::from_fn(|i| (k + off[i]) % n < stance))
            .collect()
    }

    #[test]
    fn each_synthetic_gait_is_classified_as_itself() {
        for g in Gait::ALL {
            // the walk's duty factor is above 1/2 (three feet down), the others' about 1/2
            let duty = if g == Gait::Walk { 0.75 } else { 0.5 };
            let c = synthetic(&g.phase_offsets(), duty, 20, 30);
            let s = PairSums::of_episode(&c, 0.05);
            let r = s.classify();
            assert_eq!(r.best_gait.as_deref(), Some(g.name()), "{g:?}: {r:?}");
            assert!((r.best_agreement - 1.0).abs() < 1e-9, "{g:?}: {r:?}");
            assert!((r.stride_period_s - 1.0).abs() < 1e-12, "{g:?}");
            for (p, &(i, j)) in LEG_PAIRS.iter().enumerate() {
                let want = pair_phase(&g.phase_offsets(), i, j);
                let got = r.pair_phase[p].1;
                let err = (got - want)
                    .rem_euclid(1.0)
                    .min((want - got).rem_euclid(1.0));
                assert!(err < 1e-9, "{g:?} pair {p}: {got} vs {want}");
                assert!((r.pair_locking[p] - 1.0).abs() < 1e-9);
            }
            // every other preset agrees less
            for (name, a) in &r.agreement {
                if name != g.name() {
                    assert!(*a < 0.9, "{g:?} vs {name}: {a}");
                }
            }
        }
    }

    #[test]
    fn agreement_is_its_closed_form() {
        // trot contacts against the pace preset: pairs FR-FL, FL-RR... pace and trot agree on
        // FR-FL and RR-RL (0.5) and are opposite on the other four: (2·1 + 4·0) / 6 = 1/3
        let trot = synthetic(&Gait::Trot.phase_offsets(), 0.5, 20, 20);
        let s = PairSums::of_episode(&trot, 0.05);
        assert!((s.agreement(&Gait::Pace.phase_offsets()) - 1.0 / 3.0).abs() < 1e-9);
        // a quarter-cycle error on every pair: (1 + cos(π/2)) / 2 = 1/2 on the pairs that move
        let shifted = synthetic(&[0.0, std::f64::consts::FRAC_PI_2, 0.0, 0.0], 0.5, 20, 20);
        let s = PairSums::of_episode(&shifted, 0.05);
        // FL is a quarter off in 3 pairs and the others exact: (3·1/2 + 3·1) / 6 = 3/4
        assert!((s.agreement(&Gait::Pronk.phase_offsets()) - 0.75).abs() < 1e-9);
    }

    #[test]
    fn a_foot_that_never_steps_counts_as_unrelated_in_its_pairs() {
        // a pronk with FL held on the ground: the 3 pairs of the other feet match exactly, the
        // 3 pairs with FL count 1/2
        let mut c = synthetic(&Gait::Pronk.phase_offsets(), 0.5, 20, 20);
        for row in &mut c {
            row[1] = true;
        }
        let r = PairSums::of_episode(&c, 0.05).classify();
        let pronk = r.agreement.iter().find(|(n, _)| n == "pronk").unwrap().1;
        assert!((pronk - 0.75).abs() < 1e-9, "{r:?}");
        assert!(r.pair_phase[0].1.is_nan(), "FR-FL has no Δ");
    }

    #[test]
    fn a_foot_held_down_after_a_few_steps_lends_no_phase_to_later_touchdowns() {
        // the pronk of before, FL stepping for the first 2 of 20 cycles: the stale last
        // touchdown of FL is not a reference for the later touchdowns of the other feet
        let mut c = synthetic(&Gait::Pronk.phase_offsets(), 0.5, 20, 20);
        for row in &mut c[40..] {
            row[1] = true;
        }
        let r = PairSums::of_episode(&c, 0.05).classify();
        let pronk = r.agreement.iter().find(|(n, _)| n == "pronk").unwrap().1;
        // FL's pairs rest on the first 2 cycles; the other foot's 18 later steps are unmatched
        let s = PairSums::of_episode(&c, 0.05);
        for (p, &(i, j)) in LEG_PAIRS.iter().enumerate() {
            if i == 1 || j == 1 {
                assert!(s.n[p] <= 6 && s.unmatched[p] >= 15, "pair {p}: {s:?}");
            } else {
                assert_eq!(s.unmatched[p], 0, "pair {p}");
            }
        }
        // 3 exact pairs, 3 near 1/2: (3 + 3 · (1 + 5/21) / 2) / 6 = 0.81
        assert!(pronk < 0.82, "{r:?}");
        // when FL never steps at all, its pairs are exactly 1/2: (3 + 3/2) / 6
        let mut held = c.clone();
        for row in &mut held {
            row[1] = true;
        }
        let r = PairSums::of_episode(&held, 0.05).classify();
        let pronk = r.agreement.iter().find(|(n, _)| n == "pronk").unwrap().1;
        assert!((pronk - 0.75).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn chatter_is_not_a_touchdown_and_no_contacts_is_undefined() {
        let mut c = synthetic(&Gait::Trot.phase_offsets(), 0.5, 20, 10);
        // a one-step lift inside a stance
        c[5][0] = false;
        assert_eq!(
            touchdowns(&c)[0].len(),
            touchdowns(&synthetic(&Gait::Trot.phase_offsets(), 0.5, 20, 10))[0].len()
        );
        let none = vec![[false; 4]; 100];
        let r = PairSums::of_episode(&none, 0.05).classify();
        assert_eq!(r.best_gait, None);
        assert!(r.best_agreement.is_nan() && r.stride_period_s.is_nan());
        // pooling adds episodes
        let mut a = PairSums::of_episode(&c, 0.05);
        let b = a;
        a.add(&b);
        assert_eq!(a.n[0], 2 * b.n[0]);
        assert_eq!(a.classify().best_gait.as_deref(), Some("trot"));
    }
}
