//! Visit-weighted classifier metrics over a subset of simulator states
//! (docs/METHOD.md §7: seen and unseen states, every score weighted by how often
//! `pi_sim` visits the state in the target world). A state contributes its
//! weight, not 1, to every count, so a blind spot the agent never reaches
//! costs nothing and one it meets on every episode costs a lot.
//!
//! Conventions, chosen so that no metric is ever NaN:
//! - a subset whose total weight is 0 (empty, or only unvisited states)
//!   gives every metric `None`: there is nothing to score;
//! - otherwise a metric is `None` exactly when its denominator is 0:
//!   precision with no (weighted) predicted positives, recall and average
//!   precision with no (weighted) true positives, F1 with neither. This is
//!   the case where sklearn warns (`zero_division`) and substitutes a
//!   number; we report "undefined" instead so that a mean over runs skips
//!   it (`stats::mean_sem_opt`) rather than averaging in an arbitrary 0 or 1;
//! - F1 is computed as `2 TP / (2 TP + FP + FN)`, which equals the harmonic
//!   mean of precision and recall whenever both exist, and is 0 (not `None`)
//!   when only one of them exists: predicting nothing while blind spots
//!   exist, or predicting blind spots where there are none, is a plain miss;
//! - accuracy and MSE only need a positive total weight.

use serde::{Deserialize, Serialize};

/// Visit-weighted scores of one classifier on one subset of states. Fields
/// are `None` when undefined (see the module documentation), never NaN.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub f1: Option<f64>,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    pub accuracy: Option<f64>,
    pub average_precision: Option<f64>,
    /// Weighted mean squared error of `P(blind spot)` against the 0/1 truth.
    pub mse: Option<f64>,
}

/// Score a classifier. Per state: `p` its `P(blind spot)`, `pred` the
/// thresholded decision, `truth` the ground truth, `weight` its visit weight
/// (normalised or raw counts: every metric is a ratio, so the scale cancels),
/// and `subset` whether it counts.
///
/// Panics when the slices differ in length, or when a counted state has a
/// negative or non-finite weight or a non-finite `p`: those are caller bugs,
/// and silently producing a number would hide them.
pub fn metrics(p: &[f64], pred: &[bool], truth: &[bool], weight: &[f64], subset: &[bool]) -> Metrics {
    let n = p.len();
    assert!(
        pred.len() == n && truth.len() == n && weight.len() == n && subset.len() == n,
        "metrics: slices differ in length (p {n}, pred {}, truth {}, weight {}, subset {})",
        pred.len(),
        truth.len(),
        weight.len(),
        subset.len()
    );
    let (mut tp, mut fp, mut fn_, mut tn, mut sq) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for i in (0..n).filter(|&i| subset[i]) {
        let w = weight[i];
        assert!(
            w.is_finite() && w >= 0.0,
            "metrics: state {i} has weight {w}; weights must be finite and >= 0"
        );
        assert!(p[i].is_finite(), "metrics: state {i} has P(blind spot) {}", p[i]);
        match (pred[i], truth[i]) {
            (true, true) => tp += w,
            (true, false) => fp += w,
            (false, true) => fn_ += w,
            (false, false) => tn += w,
        }
        let err = p[i] - if truth[i] { 1.0 } else { 0.0 };
        sq += w * err * err;
    }
    let total = tp + fp + fn_ + tn;
    if total <= 0.0 {
        return Metrics::default();
    }
    Metrics {
        f1: ratio(2.0 * tp, 2.0 * tp + fp + fn_),
        precision: ratio(tp, tp + fp),
        recall: ratio(tp, tp + fn_),
        accuracy: ratio(tp + tn, total),
        average_precision: average_precision(p, truth, weight, subset),
        mse: ratio(sq, total),
    }
}

/// Weighted average precision as sklearn's `average_precision_score` with
/// `sample_weight`: rank the counted states by `p`, descending; at each
/// distinct value of `p` (ties form one threshold, as sklearn does) take the
/// weighted precision `P_n` and recall `R_n` of predicting "blind spot" for
/// every state at or above it, and sum `(R_n - R_{n-1}) P_n` with `R_0 = 0`.
/// `None` when the counted states hold no positive weight (recall is
/// undefined). Thresholds whose states all weigh 0 add nothing, so they are
/// skipped rather than risking a 0/0 precision.
pub fn average_precision(p: &[f64], truth: &[bool], weight: &[f64], subset: &[bool]) -> Option<f64> {
    let mut idx: Vec<usize> = (0..p.len()).filter(|&i| subset[i]).collect();
    let positives: f64 = idx.iter().filter(|&&i| truth[i]).map(|&i| weight[i]).sum();
    if positives <= 0.0 {
        return None;
    }
    idx.sort_by(|&a, &b| p[b].total_cmp(&p[a]));
    let (mut tp, mut fp, mut ap, mut last_recall) = (0.0, 0.0, 0.0, 0.0);
    let mut k = 0;
    while k < idx.len() {
        // Absorb the whole run of equal scores before reading the curve.
        let score = p[idx[k]];
        while k < idx.len() && p[idx[k]] == score {
            let i = idx[k];
            if truth[i] {
                tp += weight[i];
            } else {
                fp += weight[i];
            }
            k += 1;
        }
        let recall = tp / positives;
        if recall > last_recall {
            ap += (recall - last_recall) * tp / (tp + fp);
            last_recall = recall;
        }
    }
    Some(ap)
}

/// `num / den`, or `None` when the denominator is 0 (it is never negative
/// here, being a sum of non-negative weights).
fn ratio(num: f64, den: f64) -> Option<f64> {
    (den > 0.0).then(|| num / den)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Option<f64>, b: f64) -> bool {
        a.is_some_and(|a| (a - b).abs() < 1e-12)
    }

    #[test]
    fn weighted_confusion_metrics_by_hand() {
        // state:  0    1    2    3    4    5(not counted)
        // p:     0.9  0.8  0.3  0.6  0.1  0.9
        // pred:   T    T    F    T    F    T
        // truth:  T    F    T    T    F    F
        // w:      2    1    3    1    3    100
        // TP = w0 + w3 = 3; FP = w1 = 1; FN = w2 = 3; TN = w4 = 3; total 10.
        let p = [0.9, 0.8, 0.3, 0.6, 0.1, 0.9];
        let pred = [true, true, false, true, false, true];
        let truth = [true, false, true, true, false, false];
        let w = [2.0, 1.0, 3.0, 1.0, 3.0, 100.0];
        let sub = [true, true, true, true, true, false];
        let m = metrics(&p, &pred, &truth, &w, &sub);
        // precision = 3 / (3 + 1) = 0.75; recall = 3 / (3 + 3) = 0.5
        assert!(close(m.precision, 0.75), "{m:?}");
        assert!(close(m.recall, 0.5), "{m:?}");
        // F1 = 2*3 / (6 + 1 + 3) = 0.6 = 2 * 0.75 * 0.5 / 1.25
        assert!(close(m.f1, 0.6), "{m:?}");
        // accuracy = (3 + 3) / 10 = 0.6
        assert!(close(m.accuracy, 0.6), "{m:?}");
        // MSE = [2*0.01 + 1*0.64 + 3*0.49 + 1*0.16 + 3*0.01] / 10
        //     = (0.02 + 0.64 + 1.47 + 0.16 + 0.03) / 10 = 2.32 / 10
        assert!(close(m.mse, 0.232), "{m:?}");
        // AP, ranking 0(0.9,T,2) 1(0.8,F,1) 3(0.6,T,1) 2(0.3,T,3) 4(0.1,F,3);
        // positives weigh 6:
        //   >=0.9: tp 2 fp 0 -> R 2/6, P 1
        //   >=0.8: tp 2 fp 1 -> R unchanged, no term
        //   >=0.6: tp 3 fp 1 -> R 3/6, P 3/4
        //   >=0.3: tp 6 fp 1 -> R 1,   P 6/7
        // AP = 2/6 * 1 + 1/6 * 3/4 + 3/6 * 6/7 = 1/3 + 1/8 + 3/7
        let ap = 1.0 / 3.0 + 1.0 / 8.0 + 3.0 / 7.0;
        assert!(close(m.average_precision, ap), "{m:?} vs {ap}");
    }

    #[test]
    fn unequal_weights_change_the_scores() {
        // Same decisions, all weights 1: TP 2, FP 1, FN 1, TN 1.
        let p = [0.9, 0.8, 0.3, 0.6, 0.1];
        let pred = [true, true, false, true, false];
        let truth = [true, false, true, true, false];
        let m = metrics(&p, &pred, &truth, &[1.0; 5], &[true; 5]);
        assert!(close(m.precision, 2.0 / 3.0));
        assert!(close(m.recall, 2.0 / 3.0));
        assert!(close(m.f1, 2.0 / 3.0));
        assert!(close(m.accuracy, 0.6));
        // Unequal weights [1, 4, 1, 1, 2]: TP 1 + 1 = 2, FP 4, FN 1, TN 2, so
        // precision 2/6, recall 2/3, F1 = 2PR / (P + R) = (4/9) / 1, accuracy
        // (2 + 2) / 9: the heavy false positive drags the scores down.
        let w = [1.0, 4.0, 1.0, 1.0, 2.0];
        let mw = metrics(&p, &pred, &truth, &w, &[true; 5]);
        assert!(close(mw.precision, 1.0 / 3.0), "{mw:?}");
        assert!(close(mw.recall, 2.0 / 3.0), "{mw:?}");
        assert!(close(mw.f1, 4.0 / 9.0), "{mw:?}");
        assert!(close(mw.accuracy, 4.0 / 9.0), "{mw:?}");
        // Scaling every weight by one factor changes nothing.
        let m10 = metrics(&p, &pred, &truth, &[10.0; 5], &[true; 5]);
        for (a, b) in [
            (m.f1, m10.f1),
            (m.mse, m10.mse),
            (m.average_precision, m10.average_precision),
        ] {
            assert!((a.unwrap() - b.unwrap()).abs() < 1e-12);
        }
    }

    #[test]
    fn sklearn_average_precision_unweighted_example() {
        // sklearn's docstring example:
        // average_precision_score([0, 0, 1, 1], [0.1, 0.4, 0.35, 0.8]) = 0.8333...
        // ranking 0.8(T) 0.4(F) 0.35(T) 0.1(F): R 1/2 P 1; R 1/2; R 1 P 2/3.
        // AP = 1/2 * 1 + 1/2 * 2/3 = 5/6.
        let p = [0.1, 0.4, 0.35, 0.8];
        let t = [false, false, true, true];
        let ap = average_precision(&p, &t, &[1.0; 4], &[true; 4]);
        assert!(close(ap, 5.0 / 6.0), "{ap:?}");
    }

    #[test]
    fn sklearn_average_precision_with_ties_and_weights() {
        // y = [1, 0, 1, 0, 1], s = [0.9, 0.7, 0.7, 0.7, 0.2],
        // w = [1, 2, 3, 1, 2]; positives weigh 1 + 3 + 2 = 6.
        // sklearn's _binary_clf_curve keeps one point per distinct score:
        //   >=0.9: tps 1, fps 0 -> R 1/6, P 1
        //   >=0.7: tps 4, fps 3 -> R 4/6, P 4/7 (the tie is one threshold)
        //   >=0.2: tps 6, fps 3 -> R 1,   P 6/9
        // AP = 1/6 + 3/6 * 4/7 + 2/6 * 2/3 = 1/6 + 2/7 + 2/9 = 0.674603...
        // (sklearn's algorithm, `_binary_clf_curve` + `precision_recall_curve`,
        // replayed in numpy gives 0.6746031746031745.)
        let p = [0.9, 0.7, 0.7, 0.7, 0.2];
        let t = [true, false, true, false, true];
        let w = [1.0, 2.0, 3.0, 1.0, 2.0];
        let ap = average_precision(&p, &t, &w, &[true; 5]).unwrap();
        let expect = 1.0 / 6.0 + 2.0 / 7.0 + 2.0 / 9.0;
        assert!((ap - expect).abs() < 1e-12, "{ap} vs {expect}");
        // Breaking the tie in the positive's favour would give a different,
        // larger number: 1/6 + 3/6 * 4/4 + 2/6 * 6/9 = 0.888...; we must not.
        assert!((ap - (1.0 / 6.0 + 0.5 + 2.0 / 9.0)).abs() > 0.1);
        // Integer weights equal repeating the rows that many times.
        let mut pr = Vec::new();
        let mut tr = Vec::new();
        for i in 0..5 {
            for _ in 0..w[i] as usize {
                pr.push(p[i]);
                tr.push(t[i]);
            }
        }
        let rep = average_precision(&pr, &tr, &vec![1.0; pr.len()], &vec![true; pr.len()]);
        assert!(close(rep, expect));
    }

    #[test]
    fn zero_weight_subset_gives_all_none() {
        let p = [0.9, 0.1, 0.5];
        let pred = [true, false, true];
        let truth = [true, false, false];
        let none = Metrics::default();
        // Counted states all unvisited.
        assert_eq!(
            metrics(&p, &pred, &truth, &[0.0, 0.0, 5.0], &[true, true, false]),
            none
        );
        // Empty subset.
        assert_eq!(metrics(&p, &pred, &truth, &[1.0; 3], &[false; 3]), none);
        assert_eq!(metrics(&[], &[], &[], &[], &[]), none);
    }

    #[test]
    fn undefined_denominators_give_none_not_nan() {
        // No blind spots at all, none predicted: precision, recall, F1 and AP
        // undefined; accuracy 1, MSE (0.2^2 + 0.1^2) / 2 = 0.025.
        let m = metrics(
            &[0.2, 0.1],
            &[false, false],
            &[false, false],
            &[1.0, 1.0],
            &[true, true],
        );
        assert_eq!(
            (m.precision, m.recall, m.f1, m.average_precision),
            (None, None, None, None)
        );
        assert!(close(m.accuracy, 1.0) && close(m.mse, 0.025), "{m:?}");
        // Blind spots exist, none predicted: precision undefined, recall 0, F1 0.
        let m = metrics(
            &[0.2, 0.1],
            &[false, false],
            &[true, false],
            &[1.0, 1.0],
            &[true, true],
        );
        assert_eq!(m.precision, None);
        assert!(close(m.recall, 0.0) && close(m.f1, 0.0), "{m:?}");
        assert!(close(m.average_precision, 1.0), "the blind spot ranks first");
        // Predicted where there are none: precision 0, recall undefined, F1 0.
        let m = metrics(
            &[0.9, 0.1],
            &[true, false],
            &[false, false],
            &[1.0, 1.0],
            &[true, true],
        );
        assert_eq!(m.recall, None);
        assert!(close(m.precision, 0.0) && close(m.f1, 0.0), "{m:?}");
        // A zero-weight leading threshold is skipped, not divided by.
        let ap = average_precision(&[0.9, 0.5], &[false, true], &[0.0, 1.0], &[true, true]);
        assert!(close(ap, 1.0), "{ap:?}");
    }

    #[test]
    #[should_panic(expected = "weights must be finite")]
    fn negative_weight_is_rejected() {
        metrics(&[0.5], &[true], &[true], &[-1.0], &[true]);
    }
}
