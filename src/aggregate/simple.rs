//! The two baseline aggregators of docs/METHOD.md §5 — majority vote (MV) and all
//! labels (AL) — and the estimation-quality summary used to compare any
//! aggregator with the ground truth of the seen states.
//!
//! Both aggregators pool labels over observers and honour a reviewed 1 as
//! decisive. They estimate nothing (no prior, no confusion matrix); that is
//! Dawid-Skene's job in `ds.rs`. No IO here.

use super::counts::Counts;

fn is_reviewed_positive(reviewed_positive: &[bool], item: usize) -> bool {
    reviewed_positive.get(item).copied().unwrap_or(false)
}

fn check_len(counts: &Counts, reviewed_positive: &[bool]) {
    assert!(
        reviewed_positive.is_empty() || reviewed_positive.len() == counts.n_items(),
        "reviewed_positive has {} entries for {} items",
        reviewed_positive.len(),
        counts.n_items()
    );
}

/// Majority vote per item, as `(label, confidence)`; confidence is always 1.
///
/// A reviewed 1 makes the item label 1 (needs K >= 2). Otherwise the most
/// frequent label pooled over observers wins; ties go to the lowest label
/// (for K = 2: to 0, "safe"). An item without labels gets label 0.
/// `reviewed_positive` may be empty, meaning "none".
pub fn majority_vote(counts: &Counts, reviewed_positive: &[bool]) -> Vec<(u16, f64)> {
    check_len(counts, reviewed_positive);
    let mut pooled = vec![0u32; counts.k()];
    (0..counts.n_items())
        .map(|i| {
            if is_reviewed_positive(reviewed_positive, i) {
                return (1, 1.0);
            }
            counts.pooled_into(i, &mut pooled);
            let mut best = 0;
            for (l, &c) in pooled.iter().enumerate() {
                // Strictly greater, so the lowest label keeps a tie.
                if c > pooled[best] {
                    best = l;
                }
            }
            (best as u16, 1.0)
        })
        .collect()
}

/// All labels as training rows `(item, label, weight)`, weight 1.
///
/// Every label (pooled over observers) becomes one row, except that an item
/// with a reviewed 1 becomes the single row `(item, 1, 1.0)`. Rows are
/// ordered by item, then label; equal rows repeat once per label received.
/// Items without labels produce no row.
pub fn all_labels(counts: &Counts, reviewed_positive: &[bool]) -> Vec<(u32, u16, f64)> {
    check_len(counts, reviewed_positive);
    let mut rows = Vec::with_capacity(counts.n_labels() as usize);
    let mut pooled = vec![0u32; counts.k()];
    for i in 0..counts.n_items() {
        if is_reviewed_positive(reviewed_positive, i) {
            rows.push((i as u32, 1, 1.0));
            continue;
        }
        counts.pooled_into(i, &mut pooled);
        for (l, &c) in pooled.iter().enumerate() {
            for _ in 0..c {
                rows.push((i as u32, l as u16, 1.0));
            }
        }
    }
    rows
}

/// How well estimated labels match the ground truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quality {
    /// Fraction of items whose estimated label (nonzero = blind spot)
    /// equals the truth.
    pub accuracy: f64,
    /// Mean of `(p_blind - truth)^2`.
    pub mse: f64,
    /// Fraction of true blind spots labelled blind; `None` when there is no
    /// true blind spot (the ratio would be 0/0).
    pub recall: Option<f64>,
}

/// Estimation quality of per-item `p_blind` and `est_label` against `truth`.
///
/// With no items at all the result is vacuous: accuracy 1, mse 0, recall
/// `None` (nothing was estimated wrongly).
///
/// # Panics
/// If the three slices differ in length.
pub fn quality(p_blind: &[f64], est_label: &[u16], truth: &[bool]) -> Quality {
    assert_eq!(p_blind.len(), truth.len(), "p_blind and truth lengths differ");
    assert_eq!(est_label.len(), truth.len(), "est_label and truth lengths differ");
    let n = truth.len();
    if n == 0 {
        return Quality {
            accuracy: 1.0,
            mse: 0.0,
            recall: None,
        };
    }
    let mut correct = 0usize;
    let mut sq = 0.0;
    let mut positives = 0usize;
    let mut hits = 0usize;
    for ((&p, &e), &t) in p_blind.iter().zip(est_label).zip(truth) {
        let est = e != 0;
        correct += usize::from(est == t);
        let d = p - f64::from(u8::from(t));
        sq += d * d;
        if t {
            positives += 1;
            hits += usize::from(est);
        }
    }
    Quality {
        accuracy: correct as f64 / n as f64,
        mse: sq / n as f64,
        recall: (positives > 0).then(|| hits as f64 / positives as f64),
    }
}
