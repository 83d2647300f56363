//! Randomised hyper-parameter search: each sampled configuration is scored
//! by stratified k-fold cross-validation with the visit-weighted F1, and the
//! configuration with the best mean score wins.

use rand::Rng;

use super::Rows;
use super::forest::{TreeParams, fit_forest, sample_configs};
use super::metrics::weighted_f1;
use super::rf::{self, Binned, MaxFeatures};
use super::roles::{OversampleMode, Roles, oversample_weights};

/// Probability cut used to score folds: a row is predicted a blind spot when
/// `P >= 0.5` (docs/METHOD.md §6).
pub const SCORE_THRESHOLD: f64 = 0.5;

/// The log of one search.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchResult {
    /// The sampled configurations, in draw order.
    pub configs: Vec<TreeParams>,
    /// `fold_scores[c][f]`: F1 of configuration `c` on fold `f`; `None` when
    /// undefined (the fold has no visit-weighted positives, true or
    /// predicted).
    pub fold_scores: Vec<Vec<Option<f64>>>,
    /// Mean of the defined fold scores per configuration (`None` if none is
    /// defined; such a configuration ranks below every scored one).
    pub mean_scores: Vec<Option<f64>>,
    /// Index of the winner: highest mean score, ties to the first drawn.
    pub best: usize,
}

impl SearchResult {
    pub fn best_params(&self) -> &TreeParams {
        &self.configs[self.best]
    }
}

/// Weights of one cross-validation fold.
#[derive(Clone, Debug, PartialEq)]
pub struct FoldWeights {
    /// Per row: multiplicity for training (0 = not trained on).
    pub train: Vec<u32>,
    /// Per row: factor on the visit weight when scored (0 = not scored).
    /// In [`OversampleMode::Ours`] it is 1 on every scored row.
    pub score: Vec<u32>,
}

/// Training multiplicities and score factors for every fold. Computed once
/// per search so that all configurations see the same oversampling draws
/// (common random numbers make their comparison less noisy).
pub fn fold_weights<R: Rng + ?Sized>(
    rows: &Rows,
    roles: &Roles,
    mode: OversampleMode,
    rng: &mut R,
) -> Vec<FoldWeights> {
    let n = rows.len();
    let usable = |i: usize| rows.w[i] > 0.0;
    // Authors: one oversampling of the whole search set, shared by the folds.
    let joint = match mode {
        OversampleMode::Authors => Some(oversample_weights(
            &rows.y,
            &rows.w,
            &vec![true; n],
            OversampleMode::Authors,
            rng,
        )),
        OversampleMode::Ours => None,
    };
    (0..roles.n_folds)
        .map(|f| {
            let member: Vec<bool> = (0..n).map(|i| usize::from(roles.fold[i]) != f).collect();
            let scored = |i: usize| !member[i] && usable(i);
            match &joint {
                None => FoldWeights {
                    train: oversample_weights(&rows.y, &rows.w, &member, OversampleMode::Ours, rng),
                    score: (0..n).map(|i| u32::from(scored(i))).collect(),
                },
                Some(m) => FoldWeights {
                    train: (0..n).map(|i| if member[i] { m[i] } else { 0 }).collect(),
                    score: (0..n).map(|i| if scored(i) { m[i] } else { 0 }).collect(),
                },
            }
        })
        .collect()
}

/// Draws `n_configs` configurations and scores each by cross-validation over
/// `roles.fold`: fit on the other folds (oversampled per `mode`), predict the
/// held-out fold, visit-weighted F1 at `p > 0.5`, mean over folds.
/// `visit_weight_of_row[i]` is the visit weight of row `i`'s state.
///
/// With `roles.n_folds < 2` nothing can be scored: the result holds only
/// [`TreeParams::DEFAULT`] with no fold scores (and no draws are made).
pub fn search<R: Rng + ?Sized>(
    rows: &Rows,
    roles: &Roles,
    visit_weight_of_row: &[f64],
    n_configs: usize,
    mode: OversampleMode,
    rng: &mut R,
) -> SearchResult {
    assert_eq!(visit_weight_of_row.len(), rows.len());
    if roles.n_folds < 2 {
        return unsearched();
    }
    let folds = fold_weights(rows, roles, mode, rng);
    search_folds(rows, &folds, visit_weight_of_row, n_configs, rng)
}

/// The search over prepared folds (from [`fold_weights`]): draws
/// `n_configs` configurations, scores each by the mean visit-weighted F1
/// over the folds, best = highest mean (ties to the first drawn).
pub fn search_folds<R: Rng + ?Sized>(
    rows: &Rows,
    folds: &[FoldWeights],
    visit_weight_of_row: &[f64],
    n_configs: usize,
    rng: &mut R,
) -> SearchResult {
    let Some((configs, scored)) = begin(rows, folds, visit_weight_of_row, n_configs, rng) else {
        return unsearched();
    };
    let mut fold_scores = Vec::with_capacity(configs.len());
    for params in &configs {
        let mut scores = Vec::with_capacity(folds.len());
        for (fw, (idx, truth, weight)) in folds.iter().zip(&scored) {
            let forest = fit_forest(rows, &fw.train, params, rng);
            let p = idx.iter().map(|&i| forest.predict_proba(rows.row(i)));
            scores.push(fold_f1(p, truth, weight));
        }
        fold_scores.push(scores);
    }
    ranked(configs, fold_scores)
}

/// What both learners' searches start from: the drawn configurations and
/// each fold's scored rows; `None` (and no draws) with fewer than 2 folds.
#[allow(clippy::type_complexity)]
fn begin<R: Rng + ?Sized>(
    rows: &Rows,
    folds: &[FoldWeights],
    visit_weight_of_row: &[f64],
    n_configs: usize,
    rng: &mut R,
) -> Option<(Vec<TreeParams>, Vec<(Vec<usize>, Vec<bool>, Vec<f64>)>)> {
    assert_eq!(visit_weight_of_row.len(), rows.len());
    if folds.len() < 2 {
        return None;
    }
    let configs = sample_configs(n_configs, rng);
    Some((configs, scored_rows(rows, folds, visit_weight_of_row)))
}

/// A fold's F1 from its scored rows' probabilities (blind spot at
/// `P >= 0.5`).
fn fold_f1(p: impl Iterator<Item = f64>, truth: &[bool], weight: &[f64]) -> Option<f64> {
    let pred: Vec<bool> = p.map(|v| v >= SCORE_THRESHOLD).collect();
    weighted_f1(&pred, truth, weight)
}

/// Per fold: the scored rows, their truth and their score weights.
fn scored_rows(
    rows: &Rows,
    folds: &[FoldWeights],
    visit_weight_of_row: &[f64],
) -> Vec<(Vec<usize>, Vec<bool>, Vec<f64>)> {
    folds
        .iter()
        .map(|fw| {
            let idx: Vec<usize> = (0..rows.len()).filter(|&i| fw.score[i] > 0).collect();
            let truth = idx.iter().map(|&i| rows.y[i]).collect();
            let weight = idx
                .iter()
                .map(|&i| visit_weight_of_row[i] * f64::from(fw.score[i]))
                .collect();
            (idx, truth, weight)
        })
        .collect()
}

/// [`search_folds`] with the project's forest ([`super::rf`]): the same
/// configuration draws, then one seed for every fold's bootstraps, shared by
/// all configurations.
pub fn search_folds_rf<R: Rng + ?Sized>(
    rows: &Rows,
    data: &Binned,
    folds: &[FoldWeights],
    visit_weight_of_row: &[f64],
    n_configs: usize,
    max_features: MaxFeatures,
    rng: &mut R,
) -> SearchResult {
    let Some((configs, scored)) = begin(rows, folds, visit_weight_of_row, n_configs, rng) else {
        return unsearched();
    };
    let seed = rng.next_u64();
    let mut fold_scores = vec![Vec::with_capacity(folds.len()); configs.len()];
    for (f, (fw, (idx, truth, weight))) in folds.iter().zip(&scored).enumerate() {
        let p = rf::cv_probabilities(
            data,
            &fw.train,
            idx,
            &configs,
            max_features,
            rf::derive(seed, f as u64),
        );
        for (c, pc) in p.iter().enumerate() {
            fold_scores[c].push(fold_f1(pc.iter().copied(), truth, weight));
        }
    }
    ranked(configs, fold_scores)
}

fn unsearched() -> SearchResult {
    SearchResult {
        configs: vec![TreeParams::DEFAULT],
        fold_scores: vec![Vec::new()],
        mean_scores: vec![None],
        best: 0,
    }
}

/// Mean of the defined fold scores per configuration; best = highest mean,
/// ties to the first drawn, a scored configuration above an unscored one.
fn ranked(configs: Vec<TreeParams>, fold_scores: Vec<Vec<Option<f64>>>) -> SearchResult {
    let mean_scores: Vec<Option<f64>> = fold_scores
        .iter()
        .map(|s| {
            let defined: Vec<f64> = s.iter().flatten().copied().collect();
            (!defined.is_empty()).then(|| defined.iter().sum::<f64>() / defined.len() as f64)
        })
        .collect();
    let mut best = 0;
    for c in 1..configs.len() {
        // Strictly better only, so ties stay with the first drawn; Some > None.
        if mean_scores[c] > mean_scores[best] {
            best = c;
        }
    }
    SearchResult {
        configs,
        fold_scores,
        mean_scores,
        best,
    }
}
