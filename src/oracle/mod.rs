//! The oracle's acceptable-action function and the ground truth of blind
//! spots (docs/METHOD.md §3), computed from the real world's Q table, the simulator
//! policy and the target-to-source projection. Pure table arithmetic: it
//! neither learns nor runs episodes (see `crate::rl`) and does no IO.
//!
//! Ties: `a*` is the greedy action with ties to the highest index (as
//! everywhere in this crate). The strict oracle accepts `a*` only, so an
//! action whose Q value exactly equals `a*`'s is still unacceptable; this is
//! what the authors' strict mode does (it lists `target_policy[s]` alone),
//! and it is what makes Catcher's strict count 450. The lenient oracle
//! accepts every action with gap `<= delta`, so exact ties (gap 0) are
//! acceptable there.

use crate::rl::argmax_last;

/// The cutoff `delta` of the lenient oracle: all strictly positive gaps
/// `Q(s, a*) - Q(s, a)` over all states and actions, sorted ascending, and
/// the one at index `floor(len * p)` (clamped to the last). `None` (strict)
/// and a table without positive gaps give 0.
pub fn delta_cutoff(q_real: &[f64], n_actions: usize, percentile: Option<f64>) -> f64 {
    let Some(p) = percentile else {
        return 0.0;
    };
    let mut gaps: Vec<f64> = q_real
        .chunks_exact(n_actions)
        .flat_map(|row| {
            let best = row[argmax_last(row)];
            row.iter().map(move |&v| best - v).filter(|&g| g > 0.0)
        })
        .collect();
    if gaps.is_empty() {
        return 0.0;
    }
    gaps.sort_by(f64::total_cmp);
    let idx = ((gaps.len() as f64 * p).floor() as usize).min(gaps.len() - 1);
    gaps[idx]
}

/// `A(s, a)` for every real state and action, row-major by state.
pub fn acceptable(q_real: &[f64], n_actions: usize, delta: f64, strict: bool) -> Vec<bool> {
    q_real
        .chunks_exact(n_actions)
        .flat_map(|row| {
            let star = argmax_last(row);
            let best = row[star];
            row.iter()
                .enumerate()
                .map(move |(a, &v)| if strict { a == star } else { best - v <= delta })
        })
        .collect()
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GroundTruth {
    /// Per real state: `pi_sim(project(s))` is not acceptable in `s`.
    pub real_blind: Vec<bool>,
    /// Per simulator state: some real state mapping onto it is blind.
    pub sim_blind: Vec<bool>,
}

impl GroundTruth {
    pub fn n_sim_blind(&self) -> usize {
        self.sim_blind.iter().filter(|&&b| b).count()
    }
}

/// docs/METHOD.md §3 ground truth. `acceptable` is per (real state, action),
/// `pi_sim` per simulator state, `projection` maps real to simulator ids.
pub fn ground_truth(
    acceptable: &[bool],
    n_actions: usize,
    pi_sim: &[usize],
    projection: &[usize],
    n_sim: usize,
) -> GroundTruth {
    assert_eq!(acceptable.len(), projection.len() * n_actions);
    let mut sim_blind = vec![false; n_sim];
    let real_blind: Vec<bool> = projection
        .iter()
        .enumerate()
        .map(|(t, &s)| {
            let blind = !acceptable[t * n_actions + pi_sim[s]];
            sim_blind[s] |= blind;
            blind
        })
        .collect();
    GroundTruth {
        real_blind,
        sim_blind,
    }
}

#[cfg(test)]
mod tests;
