//! Generalized advantage estimation, eq. 6, over concatenated actor chunks.
//!
//! δ_t = r_t + γ (1 − term_t) V(s'_t) − V(s_t), with s'_t the state reached by step t
//! before any reset, and Â_t = δ_t + γλ (1 − end_t) Â_{t+1} where
//! end_t = term_t ∨ trunc_t ∨ chunk_end_t ∨ (t is the last index). A fall (termination)
//! does not bootstrap; a truncation or a chunk end bootstraps with V(s'_t) but stops the
//! recursion, since step t + 1 belongs to another episode or another chunk.

/// One batch of transitions in time order (several chunks may be concatenated).
#[derive(Debug, Clone, Copy)]
pub struct Transitions<'a> {
    pub rewards: &'a [f64],
    /// V(s_t).
    pub values: &'a [f64],
    /// V(s'_t), the state after step t before any reset.
    pub next_values: &'a [f64],
    /// The episode ended by a fall at step t: no bootstrap.
    pub terminated: &'a [bool],
    /// The episode hit the step limit at step t: bootstrap, cut the recursion.
    pub truncated: &'a [bool],
    /// Step t is the last of an actor's chunk: bootstrap, cut the recursion.
    pub chunk_end: &'a [bool],
}

/// Advantages Â_t and value targets Â_t + V(s_t).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Gae {
    pub advantages: Vec<f64>,
    pub returns: Vec<f64>,
}

/// Eq. 6 with the end handling described in the module docs.
pub(crate) fn gae(tr: &Transitions<'_>, gamma: f64, lambda: f64) -> Gae {
    let n = tr.rewards.len();
    for len in [
        tr.values.len(),
        tr.next_values.len(),
        tr.terminated.len(),
        tr.truncated.len(),
        tr.chunk_end.len(),
    ] {
        assert_eq!(len, n, "transition arrays differ in length");
    }
    let mut advantages = vec![0.0; n];
    let mut next_adv = 0.0;
    for t in (0..n).rev() {
        let term = tr.terminated[t];
        let end = term || tr.truncated[t] || tr.chunk_end[t] || t + 1 == n;
        let boot = if term { 0.0 } else { gamma * tr.next_values[t] };
        let delta = tr.rewards[t] + boot - tr.values[t];
        let carry = if end { 0.0 } else { gamma * lambda * next_adv };
        advantages[t] = delta + carry;
        next_adv = advantages[t];
    }
    let returns = advantages
        .iter()
        .zip(tr.values)
        .map(|(a, v)| a + v)
        .collect();
    Gae {
        advantages,
        returns,
    }
}

/// Normalize to zero mean and unit (population) standard deviation over the batch.
/// A batch with (near) zero spread is only centred.
pub(crate) fn normalize_advantages(adv: &mut [f64]) {
    if adv.is_empty() {
        return;
    }
    let (mean, std) = common::stats::mean_std(adv);
    let scale = if std > 1e-8 { 1.0 / std } else { 1.0 };
    adv.iter_mut().for_each(|a| *a = (*a - mean) * scale);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_fall_truncation_and_chunk_end() {
        // Steps 0–1: episode that falls at 1. Steps 2–3: truncated at 3. Steps 4–5: chunk
        // ends at 5 (mid-episode). γ = 0.9, λ = 0.5 ⇒ γλ = 0.45.
        let (g, l) = (0.9, 0.5);
        let r = [1.0, 2.0, 0.5, 1.5, -1.0, 3.0];
        let v = [0.4, 0.3, 1.0, 2.0, 0.5, 0.2];
        let nv = [0.3, 9.0, 2.0, 4.0, 0.2, 7.0];
        let term = [false, true, false, false, false, false];
        let trunc = [false, false, false, true, false, false];
        let chunk = [false, false, false, false, false, true];
        let out = gae(
            &Transitions {
                rewards: &r,
                values: &v,
                next_values: &nv,
                terminated: &term,
                truncated: &trunc,
                chunk_end: &chunk,
            },
            g,
            l,
        );
        // by hand:
        let d1 = 2.0 - 0.3; // fall: no bootstrap of V(s') = 9
        let a1 = d1;
        let d0 = 1.0 + 0.9 * 0.3 - 0.4;
        let a0 = d0 + 0.45 * a1;
        let d3 = 1.5 + 0.9 * 4.0 - 2.0; // truncation: bootstrap
        let a3 = d3;
        let d2 = 0.5 + 0.9 * 2.0 - 1.0;
        let a2 = d2 + 0.45 * a3;
        let d5 = 3.0 + 0.9 * 7.0 - 0.2; // chunk end: bootstrap
        let a5 = d5;
        let d4 = -1.0 + 0.9 * 0.2 - 0.5;
        let a4 = d4 + 0.45 * a5;
        let expect = [a0, a1, a2, a3, a4, a5];
        for t in 0..6 {
            assert!(
                (out.advantages[t] - expect[t]).abs() < 1e-12,
                "t={t}: {} vs {}",
                out.advantages[t],
                expect[t]
            );
            assert!((out.returns[t] - (expect[t] + v[t])).abs() < 1e-12);
        }
    }

    #[test]
    fn last_index_ends_without_flag_and_lambda_one_is_discounted_return() {
        // λ = 1, V = 0: Â_t is the discounted reward-to-go plus γ^k V(s') bootstrap at the end.
        let r = [1.0, 1.0, 1.0];
        let z = [0.0; 3];
        let nv = [0.0, 0.0, 10.0];
        let f = [false; 3];
        let out = gae(
            &Transitions {
                rewards: &r,
                values: &z,
                next_values: &nv,
                terminated: &f,
                truncated: &f,
                chunk_end: &f,
            },
            0.5,
            1.0,
        );
        assert!((out.advantages[2] - (1.0 + 5.0)).abs() < 1e-12);
        assert!((out.advantages[1] - (1.0 + 0.5 * 6.0)).abs() < 1e-12);
        assert!((out.advantages[0] - (1.0 + 0.5 * 4.0)).abs() < 1e-12);
    }

    #[test]
    fn normalization() {
        let mut a = vec![1.0, 2.0, 3.0, 6.0];
        normalize_advantages(&mut a);
        let m: f64 = a.iter().sum::<f64>() / 4.0;
        let v: f64 = a.iter().map(|x| (x - m).powi(2)).sum::<f64>() / 4.0;
        assert!(m.abs() < 1e-12 && (v - 1.0).abs() < 1e-12);
        assert!(a[3] > a[2] && a[2] > a[1]);
        let mut c = vec![2.0; 3];
        normalize_advantages(&mut c);
        assert_eq!(c, vec![0.0; 3]);
    }
}
