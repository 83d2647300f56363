//! One (budget, run) cell: its observations turned into training rows by
//! Dawid-Skene, majority vote or all-labels, and how well they match the
//! ground truth of the states seen (docs/METHOD.md §5).

use super::{Counts, DsOptions, DsResult, Obs, all_labels, dawid_skene, majority_vote, quality};

/// The DS variant (`[aggregate] ds_variant` in pipeline.toml).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DsVariant {
    /// The 1979 model: the confusion matrix is free.
    Classic,
    /// For feedback without action-mismatch noise: a safe state is always
    /// labelled 0, and a state with a reviewed 1 is a blind spot
    /// ([`DsOptions::constrained`]).
    Constrained,
}

impl DsVariant {
    pub fn name(self) -> &'static str {
        match self {
            DsVariant::Classic => "classic",
            DsVariant::Constrained => "constrained",
        }
    }
}

/// How a cell is aggregated.
#[derive(Clone, Copy, Debug)]
pub enum Aggregation {
    Ds(DsOptions),
    Mv,
    Al,
}

/// The observations of one cell: row indices into per-observation columns.
pub struct CellObservations<'a> {
    pub rows: &'a [u32],
    pub sim_state: &'a [i32],
    pub label: &'a [i32],
    pub reviewed: &'a [bool],
    /// Who gave each label (`0..n_observers`); `None`: one observer.
    pub observer: Option<&'a [i32]>,
    pub n_observers: usize,
}

/// One training row: a state, its label and weight, and (al) how many
/// identical copies it stands for.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingRow {
    pub state: u32,
    pub label: bool,
    pub p_blind: f64,
    pub weight: f64,
    pub copies: u32,
    pub n_labels: u32,
    pub reviewed_positive: bool,
}

/// How well a cell's training rows match the truth, and the true noise of
/// its observations.
#[derive(Clone, Debug, PartialEq)]
pub struct CellQuality {
    pub n_states: usize,
    pub accuracy: f64,
    pub mse: f64,
    pub recall: Option<f64>,
    /// Blind-spot share of the states seen.
    pub true_prior: f64,
    /// Share of observations of safe states labelled 1, and of blind spots
    /// labelled 0 (`None` without such observations).
    pub true_pi_01: Option<f64>,
    pub true_pi_10: Option<f64>,
}

/// One cell's result: training rows (by state), DS estimates, and quality
/// when the truth is known.
pub struct CellResult {
    pub rows: Vec<TrainingRow>,
    pub ds: Option<DsResult>,
    pub quality: Option<CellQuality>,
}

/// Aggregates one cell's observations of states `0..n_states` (every
/// observed state must be one); `truth[s]`, when known, is whether state `s`
/// is a blind spot.
pub fn aggregate_cell(
    obs: &CellObservations<'_>,
    n_states: usize,
    truth: Option<&[bool]>,
    how: Aggregation,
) -> CellResult {
    let CellObservations {
        rows,
        sim_state: sim,
        label,
        reviewed,
        observer,
        n_observers,
    } = *obs;
    // Items are the cell's distinct simulator states, in state order.
    let mut seen = vec![false; n_states];
    for &i in rows {
        seen[sim[i as usize] as usize] = true;
    }
    let states: Vec<u32> = (0..n_states as u32).filter(|&s| seen[s as usize]).collect();
    let mut items = vec![0u32; n_states];
    for (item, &s) in states.iter().enumerate() {
        items[s as usize] = item as u32;
    }
    let item_of = |s: u32| items[s as usize];
    let observations = rows.iter().map(|&i| {
        let i = i as usize;
        Obs {
            item: item_of(sim[i] as u32),
            observer: observer.map_or(0, |o| o[i] as u16),
            label: label[i] as u16,
            reviewed: reviewed[i],
        }
    });
    let (counts, reviewed_positive) =
        Counts::from_observations(states.len(), 2, n_observers.max(1), observations);
    let n_labels = |item: usize| counts.pooled(item).iter().sum::<u32>();

    let (out_rows, ds): (Vec<TrainingRow>, _) = match how {
        Aggregation::Ds(opts) => {
            let r = dawid_skene(&counts, &reviewed_positive, &opts);
            let p = r.p_blind();
            let rows = r
                .hard_labels()
                .into_iter()
                .enumerate()
                .map(|(item, (l, conf))| TrainingRow {
                    state: states[item],
                    label: l == 1,
                    p_blind: p[item],
                    weight: conf,
                    copies: 1,
                    n_labels: n_labels(item),
                    reviewed_positive: reviewed_positive[item],
                })
                .collect();
            (rows, Some(r))
        }
        Aggregation::Mv => {
            let rows = majority_vote(&counts, &reviewed_positive)
                .into_iter()
                .enumerate()
                .map(|(item, (l, conf))| TrainingRow {
                    state: states[item],
                    label: l == 1,
                    p_blind: f64::from(l),
                    weight: conf,
                    copies: 1,
                    n_labels: n_labels(item),
                    reviewed_positive: reviewed_positive[item],
                })
                .collect();
            (rows, None)
        }
        Aggregation::Al => {
            // Identical rows (same state, same label) are stored once with
            // their number of copies: the same training set, a fraction of
            // the size.
            let mut rows: Vec<TrainingRow> = Vec::new();
            for (item, l, w) in all_labels(&counts, &reviewed_positive) {
                let state = states[item as usize];
                match rows.last_mut() {
                    Some(r) if r.state == state && r.label == (l == 1) && r.weight == w => r.copies += 1,
                    _ => rows.push(TrainingRow {
                        state,
                        label: l == 1,
                        p_blind: f64::from(l),
                        weight: w,
                        copies: 1,
                        n_labels: n_labels(item as usize),
                        reviewed_positive: reviewed_positive[item as usize],
                    }),
                }
            }
            (rows, None)
        }
    };

    let quality = truth.map(|truth| cell_quality(obs, &states, &out_rows, truth));
    CellResult {
        quality,
        rows: out_rows,
        ds,
    }
}

/// How well a cell's training rows match the truth: over the training rows,
/// each copy counted (one row per state except for al), and the true noise
/// rates of the cell's observations.
fn cell_quality(
    obs: &CellObservations<'_>,
    states: &[u32],
    out_rows: &[TrainingRow],
    truth: &[bool],
) -> CellQuality {
    let copies = || {
        out_rows
            .iter()
            .flat_map(|r| std::iter::repeat_n(r, r.copies as usize))
    };
    let q = quality(
        &copies().map(|r| r.p_blind).collect::<Vec<_>>(),
        &copies().map(|r| r.label as u16).collect::<Vec<_>>(),
        &copies().map(|r| truth[r.state as usize]).collect::<Vec<_>>(),
    );
    let (mut n0, mut n01, mut n1, mut n10) = (0u64, 0u64, 0u64, 0u64);
    for &i in obs.rows {
        let (t, l) = (
            truth[obs.sim_state[i as usize] as usize],
            obs.label[i as usize] == 1,
        );
        if t {
            n1 += 1;
            n10 += !l as u64;
        } else {
            n0 += 1;
            n01 += l as u64;
        }
    }
    let ratio = |a: u64, b: u64| (b > 0).then(|| a as f64 / b as f64);
    let blind = states.iter().filter(|&&s| truth[s as usize]).count();
    CellQuality {
        n_states: states.len(),
        accuracy: q.accuracy,
        mse: q.mse,
        recall: q.recall,
        true_prior: blind as f64 / states.len().max(1) as f64,
        true_pi_01: ratio(n01, n0),
        true_pi_10: ratio(n10, n1),
    }
}
