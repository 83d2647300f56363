//! Scoring and calibration: the visit-weighted F1 used to rank
//! hyper-parameter configurations, and the threshold rule that makes the
//! predicted blind-spot rate on held-out rows match the training prior.
//!
//! Convention used throughout: a row is predicted "blind spot" when
//! `P >= t` (docs/METHOD.md §6); `t = +inf` predicts nothing.

/// F1 of `pred` against `truth` with per-row weights: TP, FP and FN are sums
/// of weights, F1 = 2 TP / (2 TP + FP + FN). `None` when that denominator is
/// zero (no weighted positives, predicted or true), where F1 is undefined.
pub fn weighted_f1(pred: &[bool], truth: &[bool], weight: &[f64]) -> Option<f64> {
    assert_eq!(pred.len(), truth.len());
    assert_eq!(pred.len(), weight.len());
    let (mut tp, mut fp, mut fal_neg) = (0.0, 0.0, 0.0);
    for ((&p, &t), &w) in pred.iter().zip(truth).zip(weight) {
        match (p, t) {
            (true, true) => tp += w,
            (true, false) => fp += w,
            (false, true) => fal_neg += w,
            (false, false) => {}
        }
    }
    let denominator = 2.0 * tp + fp + fal_neg;
    (denominator > 0.0).then(|| 2.0 * tp / denominator)
}

/// Which threshold a model is calibrated to. Every rule returns one of the
/// held-out probabilities, the lowest one flagged (a row is a blind spot when
/// `P >= t`), or `+inf` when it flags nothing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CalibrationRule {
    /// docs/METHOD.md §6, the authors' rule: walk the distinct held-out probabilities
    /// from the highest down and keep the lowest at which the flagged share
    /// does not exceed the prior; when already the highest one exceeds it,
    /// the highest one (the top tie group is flagged rather than nothing).
    #[default]
    Authors,
    /// The literal "never exceed": the largest achievable flagged count not
    /// above `prior * n`, which can be 0 (nothing flagged) when a confident
    /// forest ties more held-out rows at its top probability than the prior
    /// allows.
    NotExceeding,
    /// The achievable flagged count nearest to `prior * n` (ties to the
    /// smaller).
    Nearest,
}

impl CalibrationRule {
    pub fn name(self) -> &'static str {
        match self {
            CalibrationRule::Authors => "authors",
            CalibrationRule::NotExceeding => "not_exceeding",
            CalibrationRule::Nearest => "nearest",
        }
    }
}

/// The threshold of the held-out probabilities `p_holdout` for a training
/// prior `prior` (blind-spot share of the rows fitted on) under `rule`.
///
/// Sort the probabilities in decreasing order, `p(1) >= ... >= p(n)`.
/// Flagging `P >= t` can only flag counts `k` that do not split a tie group
/// (`k = n`, or `p(k) > p(k + 1)`); `t = p(k)`, and `k = 0` gives `+inf`.
/// An empty hold-out gives 0.5.
pub fn calibrate_with(p_holdout: &[f64], prior: f64, rule: CalibrationRule) -> f64 {
    let n = p_holdout.len();
    if n == 0 {
        return 0.5;
    }
    let mut p: Vec<f64> = p_holdout.to_vec();
    p.sort_by(|a, b| b.total_cmp(a));
    let prior = prior.clamp(0.0, 1.0);
    // Tolerance so that e.g. prior = 0.3 with n = 10 allows k = 3 despite
    // 0.3 * 10 = 2.9999999999999996.
    let k_max = ((prior * n as f64) + 1e-9).floor() as usize;
    let achievable = |k: usize| k == 0 || k == n || p[k - 1] > p[k];
    let k = match rule {
        CalibrationRule::Authors => {
            // The first tie group always; then further groups while the
            // flagged count stays within the prior.
            let first = (1..=n).find(|&k| achievable(k)).unwrap_or(n);
            (first..=n)
                .rev()
                .find(|&k| achievable(k) && k <= k_max)
                .unwrap_or(first)
        }
        CalibrationRule::NotExceeding => (0..=k_max.min(n)).rev().find(|&k| achievable(k)).unwrap_or(0),
        CalibrationRule::Nearest => {
            let target = prior * n as f64;
            // Strictly closer only, scanning upwards: ties go to the smaller k.
            let mut best = 0;
            for k in 1..=n {
                if achievable(k) && (k as f64 - target).abs() < (best as f64 - target).abs() - 1e-9 {
                    best = k;
                }
            }
            best
        }
    };
    if k == 0 { f64::INFINITY } else { p[k - 1] }
}

/// Fraction of `p` at or above `t`.
pub fn predicted_rate(p: &[f64], t: f64) -> f64 {
    if p.is_empty() {
        return 0.0;
    }
    p.iter().filter(|&&v| v >= t).count() as f64 / p.len() as f64
}
