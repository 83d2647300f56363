//! The subsets of states a model is scored on (docs/METHOD.md §7): the
//! states seen in the cell's training rows, the unseen ones, and all.

use super::metrics::{Metrics, metrics};

/// Which states a score covers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Subset {
    Seen,
    Unseen,
    All,
}

impl Subset {
    /// In the order of the `metrics` table.
    pub const EVERY: [Subset; 3] = [Subset::Seen, Subset::Unseen, Subset::All];

    pub fn name(self) -> &'static str {
        match self {
            Subset::Seen => "seen",
            Subset::Unseen => "unseen",
            Subset::All => "all",
        }
    }

    /// Per state, whether it is in the subset; `seen[s]` says whether state
    /// `s` is in the cell's training rows.
    pub fn members(self, seen: &[bool]) -> Vec<bool> {
        seen.iter()
            .map(|&s| match self {
                Subset::Seen => s,
                Subset::Unseen => !s,
                Subset::All => true,
            })
            .collect()
    }
}

/// One subset's scores: the metrics, the number of states, how many of them
/// the model flags as blind spots, and their total visit weight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SubsetScore {
    pub subset: Subset,
    pub metrics: Metrics,
    pub n_states: usize,
    /// States of the subset predicted to be blind spots: 0 is a model that
    /// flags nothing there, `n_states` one that flags everything.
    pub n_flagged: usize,
    pub weight: f64,
}

/// Scores a cell's predictions on every [`Subset`], in [`Subset::EVERY`]
/// order. Per state: `p` and `pred` the model's probability and decision,
/// `truth` whether it is a blind spot, `visits` its visit weight, `seen`
/// whether it is in the cell's training rows.
pub fn subset_scores(
    p: &[f64],
    pred: &[bool],
    truth: &[bool],
    visits: &[f64],
    seen: &[bool],
) -> Vec<SubsetScore> {
    Subset::EVERY
        .iter()
        .map(|&subset| {
            let members = subset.members(seen);
            SubsetScore {
                subset,
                metrics: metrics(p, pred, truth, visits, &members),
                n_states: members.iter().filter(|&&b| b).count(),
                n_flagged: (0..members.len()).filter(|&s| members[s] && pred[s]).count(),
                weight: (0..members.len())
                    .filter(|&s| members[s])
                    .map(|s| visits[s])
                    .sum(),
            }
        })
        .collect()
}
