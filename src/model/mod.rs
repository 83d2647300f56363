//! Model learning (docs/METHOD.md §6): from the aggregated rows of one (run, budget)
//! cell to a blind-spot model `M = {C, t}`, a bagged forest of linfa
//! decision trees plus a calibrated threshold.
//!
//! Pipeline of [`learn`]: drop rows with zero weight; handle degenerate data
//! (one class only → constant model; exactly one blind spot → default
//! forest on all rows, `t = 0.5`); assign stratified roles (3 folds over all
//! rows, a 30% calibration hold-out); run the randomised search; fit the best
//! configuration on the oversampled non-held-out rows; calibrate `t` on the
//! hold-out. Everything is pure: no IO, and all randomness comes from the
//! caller's RNG, so a seed fixes the model. Fitted trees are converted into
//! node tables ([`Tree`]) and predict without linfa.
//!
//! A state is predicted "blind spot" when `P(blind spot) >= t`.

mod forest;
mod metrics;
pub mod rf;
#[cfg(test)]
mod rf_tests;
mod roles;
mod search;
#[cfg(test)]
mod tests;

pub use forest::{
    Criterion, Forest, Grower, MIN_IMPURITY_DECREASE, Node, Tree, TreeError, TreeParams, fit_forest,
    fit_forest_with, sample_configs, search_space,
};
pub use metrics::{CalibrationRule, calibrate_with, predicted_rate, weighted_f1};
pub use rf::{Binned, ForestError, MaxFeatures, RandomForest, RandomForestParams, RandomForestValidParams};
pub use roles::{
    CALIBRATION_FRACTION, CALIBRATION_FRACTION_FEW, MAX_FOLDS, MIN_POSITIVES_FOR_FULL_CV, OversampleMode,
    Roles, assign_roles, oversample_weights,
};
pub use search::{
    FoldWeights, SCORE_THRESHOLD, SearchResult, fold_weights, search, search_folds, search_folds_rf,
};

use rand::Rng;

/// Training rows of one cell.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Rows {
    /// `len × n_features`, row-major.
    pub x: Vec<f64>,
    pub n_features: usize,
    /// `true` = blind spot.
    pub y: Vec<bool>,
    /// Aggregation confidence in (0, 1]; rows with weight 0 are ignored.
    pub w: Vec<f64>,
    /// Simulator state id of each row (for visit weights).
    pub state: Vec<u32>,
}

impl Rows {
    pub fn len(&self) -> usize {
        self.y.len()
    }

    pub fn is_empty(&self) -> bool {
        self.y.is_empty()
    }

    pub fn row(&self, i: usize) -> &[f64] {
        &self.x[i * self.n_features..(i + 1) * self.n_features]
    }

    /// The rows whose index satisfies `keep`, in order.
    pub fn subset(&self, keep: impl Fn(usize) -> bool) -> Rows {
        let mut out = Rows {
            n_features: self.n_features,
            ..Rows::default()
        };
        for i in (0..self.len()).filter(|&i| keep(i)) {
            out.x.extend_from_slice(self.row(i));
            out.y.push(self.y[i]);
            out.w.push(self.w[i]);
            out.state.push(self.state[i]);
        }
        out
    }

    fn check(&self) {
        let n = self.len();
        assert!(self.n_features > 0, "rows need at least one feature");
        assert_eq!(self.x.len(), n * self.n_features, "x is not n × n_features");
        assert_eq!(self.w.len(), n, "one weight per row");
        assert_eq!(self.state.len(), n, "one state per row");
    }
}

/// What kind of classifier a [`Model`] is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelKind {
    /// Calibrated forest from the full search.
    Forest,
    /// Exactly one blind spot: default forest on all rows, `t = 0.5`.
    SingleBlindSpot,
    /// All rows one class (or no rows: `Constant(false)`); the forest is empty.
    Constant(bool),
}

/// A fitted classifier `C`, not yet calibrated: what the `fit` step
/// produces (and the `models` and `forest` tables hold).
#[derive(Clone, Debug, PartialEq)]
pub struct Fitted {
    pub forest: Forest,
    pub kind: ModelKind,
    /// Configuration of the forest (`None` for a constant model).
    pub params: Option<TreeParams>,
}

fn proba(kind: ModelKind, forest: &Forest, x: &[f64]) -> f64 {
    match kind {
        ModelKind::Constant(b) => f64::from(u8::from(b)),
        _ => forest.predict_proba(x),
    }
}

/// [`proba`] of every row of a row-major matrix.
fn proba_many(kind: ModelKind, forest: &Forest, x: &[f64], n_features: usize) -> Vec<f64> {
    match kind {
        ModelKind::Constant(b) => vec![f64::from(u8::from(b)); x.len() / n_features.max(1)],
        _ => forest.predict_many(x, n_features),
    }
}

impl Fitted {
    /// P(blind spot) of one state (a constant model gives 0 or 1).
    pub fn predict_proba(&self, x: &[f64]) -> f64 {
        proba(self.kind, &self.forest, x)
    }

    /// [`Fitted::predict_proba`] of every row of a row-major matrix (the
    /// same values, faster than one row at a time).
    pub fn predict_many(&self, x: &[f64], n_features: usize) -> Vec<f64> {
        proba_many(self.kind, &self.forest, x, n_features)
    }

    /// The model `M = {C, t}` that flags `P >= threshold`.
    pub fn with_threshold(self, threshold: f64) -> Model {
        Model {
            forest: self.forest,
            threshold,
            kind: self.kind,
            params: self.params,
        }
    }
}

/// A learned blind-spot model `M = {C, t}`: a fitted classifier and its
/// calibrated threshold.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    pub forest: Forest,
    pub threshold: f64,
    pub kind: ModelKind,
    /// Configuration of the forest (`None` for a constant model).
    pub params: Option<TreeParams>,
}

impl Model {
    /// P(blind spot) of one state (a constant model gives 0 or 1).
    pub fn predict_proba(&self, x: &[f64]) -> f64 {
        proba(self.kind, &self.forest, x)
    }

    /// [`Model::predict_proba`] of every row of a row-major matrix (the
    /// same values, faster than one row at a time).
    pub fn predict_many(&self, x: &[f64], n_features: usize) -> Vec<f64> {
        proba_many(self.kind, &self.forest, x, n_features)
    }

    /// Whether the model flags `x` as a blind spot (`P >= threshold`).
    pub fn is_blind_spot(&self, x: &[f64]) -> bool {
        self.predict_proba(x) >= self.threshold
    }
}

/// How the threshold was chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calibration {
    pub threshold: f64,
    /// Blind-spot fraction (row count, before oversampling) of the rows the
    /// final forest was trained on; `NaN` when no calibration took place.
    pub prior: f64,
    /// Fraction of hold-out rows above the threshold (`NaN` without hold-out).
    pub predicted_rate: f64,
    pub n_holdout: usize,
}

impl Calibration {
    fn fixed(threshold: f64) -> Self {
        Calibration {
            threshold,
            prior: f64::NAN,
            predicted_rate: f64::NAN,
            n_holdout: 0,
        }
    }
}

/// Everything [`learn`] produced besides the model.
#[derive(Clone, Debug, PartialEq)]
pub struct LearnLog {
    /// Row roles (over the rows with positive weight, in their order);
    /// `None` for degenerate data.
    pub roles: Option<Roles>,
    /// The search (`None` for degenerate data).
    pub search: Option<SearchResult>,
    pub calibration: Calibration,
}

/// Which tree learner fits the forests.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
pub enum Learner {
    /// The project's forest with scikit-learn's semantics ([`rf`]).
    #[default]
    #[serde(rename = "forest")]
    Forest,
    /// Bagged linfa-trees `DecisionTree`s, every feature at every split
    /// ([`forest`](fit_forest_with)).
    #[serde(rename = "linfa-trees")]
    LinfaTrees,
}

impl Learner {
    pub fn name(self) -> &'static str {
        match self {
            Learner::Forest => "forest",
            Learner::LinfaTrees => "linfa-trees",
        }
    }
}

/// The learner and its one setting outside the search grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct LearnerSettings {
    pub learner: Learner,
    /// Features searched per split ([`Learner::Forest`] only; linfa-trees
    /// always searches all).
    pub max_features: MaxFeatures,
}

/// Settings of [`learn_with`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct LearnSettings {
    /// Configurations drawn by the search (docs/METHOD.md §6: 10).
    pub n_configs: usize,
    pub mode: OversampleMode,
    pub calibration: CalibrationRule,
    pub learner: LearnerSettings,
}

impl Default for LearnSettings {
    fn default() -> Self {
        LearnSettings {
            n_configs: 10,
            mode: OversampleMode::Ours,
            calibration: CalibrationRule::Authors,
            learner: LearnerSettings::default(),
        }
    }
}

/// docs/METHOD.md §6 end to end for one cell with the default settings but
/// `n_configs` and `mode`; see [`learn_with`].
pub fn learn<R: Rng + ?Sized>(
    rows: &Rows,
    visit_weight_of_row: &[f64],
    n_configs: usize,
    mode: OversampleMode,
    rng: &mut R,
) -> Result<(Model, LearnLog), ForestError> {
    let settings = LearnSettings {
        n_configs,
        mode,
        ..LearnSettings::default()
    };
    learn_with(rows, visit_weight_of_row, &settings, rng)
}

/// What kind of cell this is, decided by its labels alone (docs/METHOD.md §6's
/// degenerate cases).
pub fn cell_kind(y: &[bool]) -> ModelKind {
    cell_kind_of_copies(y, &vec![1; y.len()])
}

/// [`cell_kind`] of rows that stand for `copies[i]` identical copies each.
pub fn cell_kind_of_copies(y: &[bool], copies: &[u32]) -> ModelKind {
    let n: u64 = copies.iter().map(|&c| u64::from(c)).sum();
    let n_pos: u64 = y
        .iter()
        .zip(copies)
        .filter(|(b, _)| **b)
        .map(|(_, &c)| u64::from(c))
        .sum();
    if n_pos == 0 || n_pos == n {
        ModelKind::Constant(n_pos > 0)
    } else if n_pos == 1 {
        ModelKind::SingleBlindSpot
    } else {
        ModelKind::Forest
    }
}

/// The `oversample` step of one cell: row roles and the multiplicity of
/// every row in every training set (each CV fold's, and the final fit's).
///
/// A row may stand for several identical copies (al labels of one state):
/// `copies` of them, `holdout` of which are held out for calibration, and
/// its multiplicities are its copies' sums ([`Prepared::pooled`]). What the
/// learner reads (multiplicities of identical rows) is the same either way.
#[derive(Clone, Debug, PartialEq)]
pub struct Prepared {
    pub kind: ModelKind,
    /// Each copy's roles (`None` unless `kind` is `Forest`, and for pooled
    /// rows, whose copies may differ in their roles).
    pub roles: Option<Roles>,
    /// Per CV fold: training multiplicities and score multiplicities.
    pub folds: Vec<FoldWeights>,
    /// Multiplicities of the final fit (0 for held-out rows).
    pub final_mult: Vec<u32>,
    /// Copies each row stands for (1 unless pooled).
    pub copies: Vec<u32>,
    /// Of those, the copies held out for calibration.
    pub holdout: Vec<u32>,
}

impl Prepared {
    /// This cell's rows pooled: consecutive runs of `sizes[k]` rows (copies
    /// of one row) become row `k`, with their multiplicities summed.
    pub fn pooled(&self, sizes: &[u32]) -> Prepared {
        let mut at = 0usize;
        let spans: Vec<(usize, usize)> = sizes
            .iter()
            .map(|&n| {
                let s = (at, at + n as usize);
                at += n as usize;
                s
            })
            .collect();
        assert_eq!(at, self.final_mult.len(), "the sizes cover every row");
        let sum = |v: &[u32]| -> Vec<u32> { spans.iter().map(|&(a, b)| v[a..b].iter().sum()).collect() };
        Prepared {
            kind: self.kind,
            roles: None,
            folds: self
                .folds
                .iter()
                .map(|f| FoldWeights {
                    train: sum(&f.train),
                    score: sum(&f.score),
                })
                .collect(),
            final_mult: sum(&self.final_mult),
            copies: sum(&self.copies),
            holdout: sum(&self.holdout),
        }
    }
}

/// Assigns roles and oversamples (rows must all have positive weight).
pub fn prepare<R: Rng + ?Sized>(rows: &Rows, mode: OversampleMode, rng: &mut R) -> Prepared {
    rows.check();
    assert!(
        rows.w.iter().all(|&w| w > 0.0),
        "rows with zero weight must be dropped first"
    );
    let kind = cell_kind(&rows.y);
    match kind {
        ModelKind::Constant(_) => Prepared {
            kind,
            roles: None,
            folds: Vec::new(),
            final_mult: vec![0; rows.len()],
            copies: vec![1; rows.len()],
            holdout: vec![0; rows.len()],
        },
        ModelKind::SingleBlindSpot => {
            let all = oversample_weights(
                &rows.y,
                &rows.w,
                &vec![true; rows.len()],
                OversampleMode::Ours,
                rng,
            );
            Prepared {
                kind,
                roles: None,
                folds: Vec::new(),
                final_mult: all,
                copies: vec![1; rows.len()],
                holdout: vec![0; rows.len()],
            }
        }
        ModelKind::Forest => {
            let roles = assign_roles(&rows.y, rng);
            let folds = if roles.n_folds >= 2 {
                fold_weights(rows, &roles, mode, rng)
            } else {
                Vec::new()
            };
            let train: Vec<bool> = roles.calibration.iter().map(|&c| !c).collect();
            let final_mult = oversample_weights(&rows.y, &rows.w, &train, OversampleMode::Ours, rng);
            Prepared {
                kind,
                copies: vec![1; rows.len()],
                holdout: roles.calibration.iter().map(|&c| u32::from(c)).collect(),
                roles: Some(roles),
                folds,
                final_mult,
            }
        }
    }
}

/// The `fit` step: the randomised search over the prepared folds, then the
/// best configuration fitted on the final multiplicities (not yet
/// calibrated). Fails only on rows the forest cannot learn from (a feature
/// that is not a finite number).
pub fn fit_prepared<R: Rng + ?Sized>(
    rows: &Rows,
    prep: &Prepared,
    visit_weight_of_row: &[f64],
    n_configs: usize,
    learner: &LearnerSettings,
    rng: &mut R,
) -> Result<(Fitted, Option<SearchResult>), ForestError> {
    if let ModelKind::Constant(_) = prep.kind {
        let fitted = Fitted {
            forest: Forest::default(),
            kind: prep.kind,
            params: None,
        };
        return Ok((fitted, None));
    }
    let searched = prep.kind == ModelKind::Forest;
    let (forest, search, params) = match learner.learner {
        Learner::Forest => {
            let data = Binned::from_rows(rows)?;
            let search = searched.then(|| {
                search::search_folds_rf(
                    rows,
                    &data,
                    &prep.folds,
                    visit_weight_of_row,
                    n_configs,
                    learner.max_features,
                    rng,
                )
            });
            let params = search.as_ref().map_or(TreeParams::DEFAULT, |r| *r.best_params());
            let seed = rng.next_u64();
            let forest = rf::fit(&data, &prep.final_mult, &params, learner.max_features, true, seed);
            (forest, search, params)
        }
        Learner::LinfaTrees => {
            if let Some((i, f)) = rows.x.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(ForestError::NotFinite {
                    row: i / rows.n_features,
                    feature: i % rows.n_features,
                    value: *f,
                });
            }
            let search = searched
                .then(|| search::search_folds(rows, &prep.folds, visit_weight_of_row, n_configs, rng));
            let params = search.as_ref().map_or(TreeParams::DEFAULT, |r| *r.best_params());
            let forest = fit_forest(rows, &prep.final_mult, &params, rng);
            (forest, search, params)
        }
    };
    let fitted = Fitted {
        forest,
        kind: prep.kind,
        params: Some(params),
    };
    Ok((fitted, search))
}

/// The `calibrate` step: the threshold from the hold-out rows' predictions
/// and the blind-spot fraction of the rows trained on (by count, before
/// oversampling). Degenerate cells keep `t = 0.5`.
pub fn calibrate_prepared(
    rows: &Rows,
    prep: &Prepared,
    model: &Fitted,
    rule: CalibrationRule,
) -> Calibration {
    if prep.kind != ModelKind::Forest {
        return Calibration::fixed(0.5);
    }
    // Copies trained on, and of those the blind spots.
    let (mut n_train, mut n_train_pos) = (0u64, 0u64);
    // The hold-out rows, predicted together.
    let mut held: Vec<usize> = Vec::new();
    let mut x: Vec<f64> = Vec::new();
    for i in 0..rows.len() {
        let (c, h) = (prep.copies[i], prep.holdout[i]);
        n_train += u64::from(c - h);
        n_train_pos += if rows.y[i] { u64::from(c - h) } else { 0 };
        if h > 0 {
            held.push(i);
            x.extend_from_slice(rows.row(i));
        }
    }
    let p = model.predict_many(&x, rows.n_features);
    let mut holdout: Vec<f64> = Vec::new();
    for (&i, &p) in held.iter().zip(&p) {
        holdout.extend(std::iter::repeat_n(p, prep.holdout[i] as usize));
    }
    let prior = n_train_pos as f64 / n_train as f64;
    let threshold = calibrate_with(&holdout, prior, rule);
    Calibration {
        threshold,
        prior,
        predicted_rate: if holdout.is_empty() {
            f64::NAN
        } else {
            predicted_rate(&holdout, threshold)
        },
        n_holdout: holdout.len(),
    }
}

/// docs/METHOD.md §6 end to end for one cell: [`prepare`], [`fit_prepared`],
/// [`calibrate_prepared`] on the rows with positive weight.
/// `visit_weight_of_row[i]` is the visit weight of row `i`'s state;
/// `settings.mode` affects only the search (the final fit never trains on
/// the hold-out).
pub fn learn_with<R: Rng + ?Sized>(
    rows: &Rows,
    visit_weight_of_row: &[f64],
    settings: &LearnSettings,
    rng: &mut R,
) -> Result<(Model, LearnLog), ForestError> {
    rows.check();
    assert_eq!(visit_weight_of_row.len(), rows.len());
    let keep: Vec<usize> = (0..rows.len()).filter(|&i| rows.w[i] > 0.0).collect();
    let rows = rows.subset(|i| rows.w[i] > 0.0);
    let visit: Vec<f64> = keep.iter().map(|&i| visit_weight_of_row[i]).collect();
    let prep = prepare(&rows, settings.mode, rng);
    let (fitted, search) = fit_prepared(&rows, &prep, &visit, settings.n_configs, &settings.learner, rng)?;
    let calibration = calibrate_prepared(&rows, &prep, &fitted, settings.calibration);
    let model = fitted.with_threshold(calibration.threshold);
    let log = LearnLog {
        roles: prep.roles,
        search,
        calibration,
    };
    Ok((model, log))
}
