//! Row roles and oversampling (the `oversample` stage): which cross-validation
//! fold each training row belongs to, which rows are held out for threshold
//! calibration, and how often each row is repeated so that the classes are
//! balanced. Repetition is expressed as integer multiplicities on the unique
//! rows instead of physical copies, because the rows are a few hundred grid
//! states and copying them only makes every tree fit slower.

use rand::Rng;
use rand::seq::SliceRandom;

/// Fraction of rows held out for calibration (docs/METHOD.md §6).
pub const CALIBRATION_FRACTION: f64 = 0.3;
/// Hold-out fraction when there are fewer than [`MIN_POSITIVES_FOR_FULL_CV`]
/// blind spots (docs/METHOD.md §6).
pub const CALIBRATION_FRACTION_FEW: f64 = 0.5;
/// Number of cross-validation folds when there are enough blind spots.
pub const MAX_FOLDS: usize = 3;
/// Below this many blind spots the hold-out becomes 50% and the folds fewer.
pub const MIN_POSITIVES_FOR_FULL_CV: usize = 3;

/// The role of every row in one (run, budget) cell.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Roles {
    /// Per row: its cross-validation fold, `0..n_folds`.
    pub fold: Vec<u8>,
    /// Number of folds. `1` means cross-validation is impossible (fewer than
    /// two blind spots): every row is in fold 0 and the search is skipped.
    pub n_folds: usize,
    /// Per row: `true` when the row is in the calibration hold-out.
    pub calibration: Vec<bool>,
}

/// Who gets oversampled (`[model] oversample` in pipeline.toml: "ours" or
/// "authors").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OversampleMode {
    /// Only the rows that are trained on (`member`) are balanced; every other
    /// row gets multiplicity 0 (it is not trained on) and is scored with its
    /// plain weight. This is what docs/METHOD.md §6 asks for.
    Ours,
    /// Reproduces the authors' code, which oversampled the whole search set
    /// before cross-validation, so the validation fold was oversampled too:
    /// `member` is ignored, all rows with positive weight are balanced
    /// jointly, and a scored row's multiplicity also multiplies its score
    /// weight. Each row's repetitions stay in that row's fold (we do not
    /// reproduce copies of one row leaking into different folds).
    Authors,
}

/// Stratified roles for the rows with labels `y`.
///
/// Calibration hold-out: per class, `round(f * count)` rows chosen at random,
/// `f` = 0.3, or 0.5 with fewer than 3 blind spots; a class never loses its
/// last training row to the hold-out, so a class with one row stays in training.
///
/// Folds: `k = min(3, #blind spots)` over *all* rows (the paper runs the
/// search on the full training data and reserves the 30% only for the final
/// fit). Each class is shuffled and dealt round-robin over the folds, the
/// negatives continuing where the positives stopped, so every fold holds
/// `floor` or `ceil` of its share of each class and the fold sizes differ by
/// at most one. Degenerate case `k < 2` (zero or one blind spot): stratified
/// CV cannot score a fold, so `n_folds = 1`, all rows are in fold 0 and the
/// caller skips the search.
pub fn assign_roles<R: Rng + ?Sized>(y: &[bool], rng: &mut R) -> Roles {
    let n = y.len();
    let mut pos: Vec<usize> = (0..n).filter(|&i| y[i]).collect();
    let mut neg: Vec<usize> = (0..n).filter(|&i| !y[i]).collect();
    let n_pos = pos.len();
    let fraction = if n_pos < MIN_POSITIVES_FOR_FULL_CV {
        CALIBRATION_FRACTION_FEW
    } else {
        CALIBRATION_FRACTION
    };

    let mut calibration = vec![false; n];
    for class in [&mut pos, &mut neg] {
        class.shuffle(rng);
        let wanted = (fraction * class.len() as f64).round() as usize;
        let held = wanted.min(class.len().saturating_sub(1));
        for &i in class.iter().take(held) {
            calibration[i] = true;
        }
    }

    let n_folds = n_pos.clamp(1, MAX_FOLDS);
    let mut fold = vec![0u8; n];
    if n_folds >= 2 {
        // Fresh shuffles, so fold membership is independent of the hold-out.
        let mut next = 0usize;
        for class in [&mut pos, &mut neg] {
            class.shuffle(rng);
            for &i in class.iter() {
                fold[i] = (next % n_folds) as u8;
                next += 1;
            }
        }
    }
    Roles {
        fold,
        n_folds,
        calibration,
    }
}

/// Per-row multiplicities that balance the classes 50/50 among the pooled
/// rows by random oversampling of the minority class with replacement.
///
/// The pool is the rows with `w > 0` and `member` (in [`OversampleMode::Ours`])
/// or all rows with `w > 0` (in [`OversampleMode::Authors`]). Pooled rows get
/// 1 plus the number of times they were drawn; rows outside the pool get 0.
///
/// Balance is by **row count**, not by total weight: the authors oversampled
/// rows (copies), and docs/METHOD.md §6 says "until the classes are 50/50", i.e. counts.
/// The minority class is oversampled whichever it is (normally the blind
/// spots; the authors' oversampler balanced "not majority" classes the same
/// way). A pool with one class only is returned unbalanced.
pub fn oversample_weights<R: Rng + ?Sized>(
    y: &[bool],
    w: &[f64],
    member: &[bool],
    mode: OversampleMode,
    rng: &mut R,
) -> Vec<u32> {
    assert_eq!(y.len(), w.len());
    assert_eq!(y.len(), member.len());
    let in_pool = |i: usize| w[i] > 0.0 && (mode == OversampleMode::Authors || member[i]);
    let mut mult = vec![0u32; y.len()];
    let mut pos = Vec::new();
    let mut neg = Vec::new();
    for i in 0..y.len() {
        if in_pool(i) {
            mult[i] = 1;
            if y[i] { pos.push(i) } else { neg.push(i) }
        }
    }
    let (minority, deficit) = if pos.len() < neg.len() {
        (&pos, neg.len() - pos.len())
    } else {
        (&neg, pos.len() - neg.len())
    };
    if !minority.is_empty() {
        for _ in 0..deficit {
            mult[minority[rng.random_range(0..minority.len())]] += 1;
        }
    }
    mult
}
