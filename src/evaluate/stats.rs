//! Summaries over runs for the report (docs/METHOD.md §7: every figure is a mean with
//! its standard error over 50 runs). The standard error is the sample
//! standard deviation (divisor `n - 1`) over `sqrt(n)`.
//!
//! One run has no spread to estimate; `mean_sem` then reports a standard
//! error of 0 rather than `None`, so a single-run smoke study still has a
//! mean to print. A reader comparing with `k` standard errors (see
//! `claims`) therefore gets a plain comparison of means from one run, which
//! is the honest reading of one sample. The report does that only in a study
//! of one run: where one cell has a single defined run among several, it
//! prints "(1 run)" for the missing standard error, writes none to its
//! tables, and leaves the claims that compare the cell unchecked. Values are expected finite; a NaN
//! would propagate (`metrics` never produces one: undefined is `None`).

use serde::{Deserialize, Serialize};

/// A mean with its standard error.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    pub mean: f64,
    pub sem: f64,
}

impl Estimate {
    pub fn new(mean: f64, sem: f64) -> Self {
        Estimate { mean, sem }
    }

    /// `mean_sem` of the values, as an `Estimate`.
    pub fn of(xs: &[f64]) -> Option<Self> {
        mean_sem(xs).map(|(mean, sem)| Estimate { mean, sem })
    }

    /// `mean_sem_opt` of the values, as an `Estimate`.
    pub fn of_opt(xs: &[Option<f64>]) -> Option<Self> {
        mean_sem_opt(xs).map(|(mean, sem)| Estimate { mean, sem })
    }
}

/// Mean and standard error of the mean; `None` for no values, standard
/// error 0 for one value.
pub fn mean_sem(xs: &[f64]) -> Option<(f64, f64)> {
    let n = xs.len();
    if n == 0 {
        return None;
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return Some((mean, 0.0));
    }
    // Two passes: the squared deviations from the computed mean are more
    // accurate than the textbook sum-of-squares shortcut.
    let ss: f64 = xs.iter().map(|x| (x - mean) * (x - mean)).sum();
    let sd = (ss / (n - 1) as f64).sqrt();
    Some((mean, sd / (n as f64).sqrt()))
}

/// `mean_sem` over the defined values only: a run whose metric is undefined
/// (e.g. precision with no predicted blind spots) is left out rather than
/// counted as 0. `None` when no value is defined.
pub fn mean_sem_opt(xs: &[Option<f64>]) -> Option<(f64, f64)> {
    let defined: Vec<f64> = xs.iter().flatten().copied().collect();
    mean_sem(&defined)
}

/// Per-run differences `a[i] - b[i]`, over the runs where both are defined.
/// Runs of one study share seeds, so two methods scored on the same run are
/// paired; `mean_sem` of these differences is then a tighter basis for
/// "a beats b" than the two separate standard errors.
pub fn paired_differences(a: &[Option<f64>], b: &[Option<f64>]) -> Vec<f64> {
    assert_eq!(a.len(), b.len(), "paired_differences: runs differ in number");
    a.iter().zip(b).filter_map(|(x, y)| Some((*x)? - (*y)?)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_sem_by_hand() {
        // [1, 2, 3, 4]: mean 2.5; deviations^2 2.25 + 0.25 + 0.25 + 2.25 = 5;
        // sd = sqrt(5 / 3); sem = sqrt(5 / 3) / 2 = 0.645497...
        let (m, s) = mean_sem(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert_eq!(m, 2.5);
        assert!((s - (5.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-15, "{s}");
        assert!((s - 0.645_497_224_367_903).abs() < 1e-12);
        // [2, 4]: mean 3, sd sqrt(2), sem sqrt(2)/sqrt(2) = 1.
        assert_eq!(mean_sem(&[2.0, 4.0]), Some((3.0, 1.0)));
        // Constant values: sem 0.
        assert_eq!(mean_sem(&[7.0; 5]), Some((7.0, 0.0)));
        assert_eq!(mean_sem(&[5.0]), Some((5.0, 0.0)));
        assert_eq!(mean_sem(&[]), None);
    }

    #[test]
    fn optional_values_are_skipped_not_zeroed() {
        let xs = [Some(2.0), None, Some(4.0), None];
        assert_eq!(mean_sem_opt(&xs), Some((3.0, 1.0)));
        assert_eq!(mean_sem_opt(&[None, None]), None);
        assert_eq!(Estimate::of_opt(&xs), Some(Estimate::new(3.0, 1.0)));
    }

    #[test]
    fn paired_differences_skip_undefined_runs() {
        let a = [Some(0.9), Some(0.8), None, Some(0.5)];
        let b = [Some(0.7), None, Some(0.1), Some(0.5)];
        let d = paired_differences(&a, &b);
        assert_eq!(d.len(), 2);
        assert!((d[0] - 0.2).abs() < 1e-15 && d[1] == 0.0);
    }
}
