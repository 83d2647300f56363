//! Every table the study writes: name, meaning and columns, in one place.
//!
//! Tables whose rows are states carry the domain's state components as named
//! Int32 columns (the `<state components>` placeholder), so their exact
//! schema depends on the domain: open one domain at a time with Polars, or
//! pass `allow_missing_columns=True` when scanning both. `data/README.md` is
//! generated from these specs (the `data_readme_documents_every_table` test
//! in tests/study.rs keeps it current).

use crate::table::{COMPONENTS, DType, TableSpec, col, col_null};

pub static Q: TableSpec = TableSpec {
    name: "q",
    doc: "Q values of one world's policy (stage `train`, partition domain × world): one row per state and action.",
    columns: &[
        col(
            "state_id",
            DType::I32,
            "state index in this world's enumeration (lexicographic over the components)",
        ),
        col(
            COMPONENTS,
            DType::I32,
            "the state's components in docs/METHOD.md §2 order; target states end with `type`",
        ),
        col(
            "action",
            DType::I32,
            "action index (Catcher: 0 left, 1 right, 2 stay; FlappyBird: 0 flap, 1 nothing)",
        ),
        col("q", DType::F64, "Q(state, action)"),
        col(
            "greedy_action",
            DType::I32,
            "the state's greedy action, ties to the highest index (docs/METHOD.md §3)",
        ),
        col("is_greedy", DType::Bool, "action == greedy_action"),
    ],
};

pub static LEARNING_CURVE: TableSpec = TableSpec {
    name: "learning_curve",
    doc: "Q-learning progress (stage `train`), one row per policy-stability check; empty for value iteration and imported tables.",
    columns: &[
        col("episode", DType::I64, "training episodes so far"),
        col(
            "mean_reward",
            DType::F64,
            "mean episode reward over the last `curve_window` training episodes",
        ),
        col(
            "changed",
            DType::I64,
            "states whose greedy action changed since the previous check",
        ),
        col_null(
            "greedy_reward",
            DType::F64,
            "mean reward of the greedy policy at this check, when evaluated (`eval_episodes` > 0)",
        ),
    ],
};

pub static TRAIN_SUMMARY: TableSpec = TableSpec {
    name: "train_summary",
    doc: "How a world's policy was obtained and how good it is (stage `train`), one row.",
    columns: &[
        col("method", DType::Str, "q_learning, value_iteration or import"),
        col("episodes", DType::I64, "Q-learning episodes run (0 otherwise)"),
        col("updates", DType::I64, "Q-learning updates made (0 otherwise)"),
        col(
            "converged",
            DType::Bool,
            "the greedy policy stopped changing (true for value iteration and imports)",
        ),
        col(
            "selected_episode",
            DType::I64,
            "episode after which the kept table was taken: the last one trained, or an earlier check when checkpoint selection (`eval_episodes` > 0) chose it; 0 for value iteration and imports",
        ),
        col(
            "eval_episodes",
            DType::I64,
            "greedy episodes behind `eval_reward`",
        ),
        col(
            "eval_reward",
            DType::F64,
            "mean reward of the greedy policy in its own world, from all starts",
        ),
        col_null(
            "vi_max_abs_diff",
            DType::F64,
            "Catcher: largest |Q_q-learning − Q_value-iteration| over states and actions",
        ),
        col_null(
            "vi_policy_agreement",
            DType::F64,
            "Catcher: share of states where the two greedy policies agree",
        ),
        col_null(
            "vi_policy_optimal",
            DType::F64,
            "Catcher: share of states where the Q-learning greedy action is optimal under value iteration (ties count)",
        ),
    ],
};

pub static VISITS: TableSpec = TableSpec {
    name: "visits",
    doc: "Visit weights (stage `visits`, partition domain): pi_sim run greedily in the target world, visits counted per simulator state. Every F1 is weighted by `weight`.",
    columns: &[
        col("sim_state_id", DType::I32, "simulator state index"),
        col(COMPONENTS, DType::I32, "simulator state components"),
        col("count", DType::I64, "visits"),
        col("weight", DType::F64, "count / total count"),
    ],
};

pub static ACCEPTABLE: TableSpec = TableSpec {
    name: "acceptable",
    doc: "The acceptable function A(s, a) (stage `oracle`, partition domain × oracle): one row per real state and action.",
    columns: &[
        col("real_state_id", DType::I32, "target-world state index"),
        col(
            COMPONENTS,
            DType::I32,
            "target state components (ending with `type`)",
        ),
        col("action", DType::I32, "action index"),
        col(
            "best_action",
            DType::I32,
            "pi_real(s): greedy action of Q_real, ties to the highest index",
        ),
        col("dq", DType::F64, "Q_real(s, best_action) − Q_real(s, action)"),
        col(
            "acceptable",
            DType::Bool,
            "strict: action == best_action; lenient: dq <= delta",
        ),
    ],
};

pub static TRUTH_REAL: TableSpec = TableSpec {
    name: "truth_real",
    doc: "Ground truth per real state (stage `oracle`).",
    columns: &[
        col("real_state_id", DType::I32, "target-world state index"),
        col(COMPONENTS, DType::I32, "target state components"),
        col("sim_state_id", DType::I32, "the simulator state it projects to"),
        col("sim_action", DType::I32, "pi_sim(project(s))"),
        col("real_action", DType::I32, "pi_real(s)"),
        col("blind", DType::Bool, "sim_action is not acceptable in s"),
    ],
};

pub static TRUTH_SIM: TableSpec = TableSpec {
    name: "truth_sim",
    doc: "Ground truth per simulator state (stage `oracle`): a blind spot when any real state mapping to it is.",
    columns: &[
        col("sim_state_id", DType::I32, "simulator state index"),
        col(COMPONENTS, DType::I32, "simulator state components"),
        col("n_real", DType::I32, "real states that project to it"),
        col("n_real_blind", DType::I32, "of those, how many are blind spots"),
        col("blind", DType::Bool, "n_real_blind > 0"),
    ],
};

pub static ORACLE_SUMMARY: TableSpec = TableSpec {
    name: "oracle_summary",
    doc: "The oracle's cutoff and blind-spot counts (stage `oracle`), one row.",
    columns: &[
        col_null(
            "percentile",
            DType::F64,
            "lenient percentile p (null for the strict oracle)",
        ),
        col(
            "delta",
            DType::F64,
            "cutoff on dQ: the sorted positive gaps' element at floor(len * p); 0 for strict",
        ),
        col(
            "n_gaps",
            DType::I64,
            "positive gaps dQ over all real states and actions",
        ),
        col("n_real", DType::I64, "real states"),
        col("n_real_blind", DType::I64, "real blind spots"),
        col("n_sim", DType::I64, "simulator states"),
        col("n_sim_blind", DType::I64, "simulator blind spots"),
    ],
};

/// Every table, in data-flow order (for data/README.md).
pub fn all() -> Vec<&'static TableSpec> {
    vec![
        &Q,
        &LEARNING_CURVE,
        &TRAIN_SUMMARY,
        &VISITS,
        &ACCEPTABLE,
        &TRUTH_REAL,
        &TRUTH_SIM,
        &ORACLE_SUMMARY,
        &SPLITS,
        &OBSERVATIONS,
        &COVERAGE,
        &LABELS,
        &DS_PARAMS,
        &AGGREGATE_QUALITY,
        &ROLES,
        &SEARCH_LOG,
        &MODELS,
        &FOREST,
        &THRESHOLDS,
        &METRICS,
        &OIL,
    ]
}

pub static SPLITS: TableSpec = TableSpec {
    name: "splits",
    doc: "The per-run split of the world (stage `split`, partition domain; docs/METHOD.md §4.1): which start options are open while feedback is collected, and the cap on distinct simulator states for random feedback. Drawn from the global seed and the run alone, so every feedback type and budget of a run shares it.",
    columns: &[
        col("run", DType::I32, "run number, 0-based"),
        col(
            "start",
            DType::I32,
            "start option (Catcher: fruit start column, fruit_x = 50 * start; FlappyBird: the single option 0)",
        ),
        col(
            "open",
            DType::Bool,
            "feedback episodes may start here (evaluation uses every start)",
        ),
        col(
            "max_sim_states",
            DType::I32,
            "random feedback touches at most this many distinct simulator states: floor(percent_data * |S_sim|)",
        ),
    ],
};

pub static COVERAGE: TableSpec = TableSpec {
    name: "coverage",
    doc: "Where the feedback falls (stage `coverage`, partition domain × oracle × type; the paper's Figure 5): one row per (budget, real state), every real state listed, with its observations summed over runs.",
    columns: &[
        col("budget", DType::I32, "budget"),
        col("real_state_id", DType::I32, "the real (target) state"),
        col("sim_state_id", DType::I32, "the simulator state it projects to"),
        col(
            COMPONENTS,
            DType::I32,
            "simulator state components (of sim_state_id)",
        ),
        col(
            "hidden",
            DType::I32,
            "the hidden feature the simulator lacks (Catcher: fruit type, FlappyBird: pipe type; 0 = bad fruit, copper pipe)",
        ),
        col(
            "observations",
            DType::I64,
            "observations of this state at this budget, summed over runs",
        ),
        col("runs", DType::I32, "runs with at least one observation of it"),
        col(
            "blind",
            DType::Bool,
            "the state is a blind spot (truth_real.blind)",
        ),
    ],
};

pub static OBSERVATIONS: TableSpec = TableSpec {
    name: "observations",
    doc: "Oracle feedback (stage `collect`, partition domain × oracle × type; docs/METHOD.md §4): one row per observation, for every budget and run.",
    columns: &[
        col("run", DType::I32, "run number"),
        col(
            "budget",
            DType::I32,
            "the budget B this draw was made for (each (budget, run) is its own draw)",
        ),
        col(
            "episode",
            DType::I32,
            "episode within the draw (trajectory types); -1 for random feedback",
        ),
        col(
            "step",
            DType::I32,
            "step within the episode; for random feedback the draw index",
        ),
        col("real_state_id", DType::I32, "the real (target) state observed"),
        col(
            "sim_state_id",
            DType::I32,
            "its simulator state, what the agent sees",
        ),
        col(COMPONENTS, DType::I32, "simulator state components"),
        col(
            "label",
            DType::I32,
            "1 = unacceptable (a blind-spot label), 0 = acceptable",
        ),
        col(
            "reviewed",
            DType::Bool,
            "a verified answer of the acceptable function (true) or a bare action mismatch (false)",
        ),
        col(
            "oracle_action",
            DType::I32,
            "pi_real(s): the oracle's action (executed in demonstrations, and in corrections when the agent's is unacceptable)",
        ),
        col(
            "agent_action",
            DType::I32,
            "pi_sim(project(s)): the agent's action",
        ),
    ],
};

pub static LABELS: TableSpec = TableSpec {
    name: "labels",
    doc: "Aggregated labels (stage `aggregate`, partition domain × oracle × type × method; docs/METHOD.md §5): the model's training rows. ds and mv give one row per (run, budget, seen simulator state). al makes every label a training row (a state with a reviewed 1 becomes a single row labelled 1); identical rows are stored once, `copies` saying how many they stand for.",
    columns: &[
        col("run", DType::I32, "run number"),
        col("budget", DType::I32, "budget"),
        col("sim_state_id", DType::I32, "simulator state"),
        col(
            COMPONENTS,
            DType::I32,
            "simulator state components (the model's features)",
        ),
        col("label", DType::I32, "estimated label: 1 = blind spot"),
        col(
            "p_blind",
            DType::F64,
            "estimated P(blind spot): the DS posterior; the label itself for mv and al",
        ),
        col(
            "weight",
            DType::F64,
            "training weight: DS confidence (posterior of the chosen label); 1 for mv and al",
        ),
        col(
            "copies",
            DType::I32,
            "training rows this row stands for: 1 for ds and mv; for al the number of labels of this value",
        ),
        col("n_labels", DType::I32, "observations of this state in the cell"),
        col(
            "reviewed_positive",
            DType::Bool,
            "the state has a reviewed label 1 (a verified blind spot)",
        ),
    ],
};

pub static DS_PARAMS: TableSpec = TableSpec {
    name: "ds_params",
    doc: "Dawid-Skene estimates per (run, budget) and observer (stage `aggregate`; empty for mv and al). pi_j_l = P(observed label l | true class j), the observer's confusion.",
    columns: &[
        col("run", DType::I32, "run number"),
        col("budget", DType::I32, "budget"),
        col(
            "observer",
            DType::Str,
            "who gave the labels (the simulated oracle's feedback has the one observer `oracle`)",
        ),
        col("variant", DType::Str, "classic or constrained"),
        col("prior_blind", DType::F64, "estimated P(true class = blind spot)"),
        col("pi_0_0", DType::F64, "P(label 0 | safe)"),
        col("pi_0_1", DType::F64, "P(label 1 | safe)"),
        col("pi_1_0", DType::F64, "P(label 0 | blind spot)"),
        col("pi_1_1", DType::F64, "P(label 1 | blind spot)"),
        col("iterations", DType::I32, "EM iterations run"),
        col("log_likelihood", DType::F64, "final observed-data log-likelihood"),
        col(
            "converged",
            DType::Bool,
            "stopped by the tolerance, not the iteration cap",
        ),
    ],
};

pub static AGGREGATE_QUALITY: TableSpec = TableSpec {
    name: "aggregate_quality",
    doc: "Estimation quality against the ground truth of the seen states, per (run, budget) (stage `aggregate`). For al, every training row counts (its label against its state's truth). The true_* columns are the empirical values DS estimates.",
    columns: &[
        col("run", DType::I32, "run number"),
        col("budget", DType::I32, "budget"),
        col("n_states", DType::I32, "distinct simulator states seen"),
        col("n_rows", DType::I32, "training rows (sum of `copies`)"),
        col(
            "accuracy",
            DType::F64,
            "fraction of rows whose label equals the truth",
        ),
        col("mse", DType::F64, "mean of (p_blind − truth)²"),
        col_null(
            "recall",
            DType::F64,
            "fraction of true blind-spot rows labelled blind (null when none)",
        ),
        col(
            "true_prior_blind",
            DType::F64,
            "fraction of seen states that are blind spots",
        ),
        col_null(
            "true_pi_0_1",
            DType::F64,
            "observed P(label 1 | safe state) over the cell's observations",
        ),
        col_null(
            "true_pi_1_0",
            DType::F64,
            "observed P(label 0 | blind-spot state)",
        ),
    ],
};

pub static ROLES: TableSpec = TableSpec {
    name: "roles",
    doc: "Row roles and oversampling (stage `oversample`, partition domain × oracle × type × method; docs/METHOD.md §6): one row per training row of each (run, budget) cell, in the order of `labels`. An al row stands for its `copies` identical labels: roles are drawn per copy (copies of one row may fall in different folds, or some in the hold-out) and summed here. Multiplicities say how often a row's copies are trained on (oversampled blind spots > 1 each, copies not trained on 0) and how much they weigh when scored; under the default `oversample = \"ours\"` a scored copy is never oversampled, so `cv<f>_score` equals `fold<f>`.",
    columns: &[
        col("run", DType::I32, "run number"),
        col("budget", DType::I32, "budget"),
        col(
            "row",
            DType::I32,
            "row index within the cell (the cell's `labels` rows in order)",
        ),
        col("sim_state_id", DType::I32, "the row's simulator state"),
        col("label", DType::I32, "the row's label (1 = blind spot)"),
        col(
            "copies",
            DType::I32,
            "identical copies the row stands for (al; 1 otherwise)",
        ),
        col(
            "kind",
            DType::Str,
            "the cell's model kind: forest, single_blind_spot (exactly one blind spot), constant (one class only)",
        ),
        col(
            "n_folds",
            DType::I32,
            "cross-validation folds of the cell (0 when there is no search)",
        ),
        col(
            "fold0",
            DType::I32,
            "copies in CV fold 0 (0 when there is no search)",
        ),
        col("fold1", DType::I32, "copies in CV fold 1"),
        col("fold2", DType::I32, "copies in CV fold 2"),
        col(
            "calibration",
            DType::I32,
            "copies held out to calibrate the threshold",
        ),
        col(
            "final_mult",
            DType::I32,
            "times the row's copies are trained on in the final fit, summed",
        ),
        col(
            "cv0_train",
            DType::I32,
            "times trained on when fold 0 is scored, summed over copies",
        ),
        col(
            "cv0_score",
            DType::I32,
            "score multiplicity when fold 0 is scored, summed over copies (0 outside fold 0)",
        ),
        col("cv1_train", DType::I32, "as cv0_train, fold 1"),
        col("cv1_score", DType::I32, "as cv0_score, fold 1"),
        col("cv2_train", DType::I32, "as cv0_train, fold 2"),
        col("cv2_score", DType::I32, "as cv0_score, fold 2"),
    ],
};

pub static SEARCH_LOG: TableSpec = TableSpec {
    name: "search_log",
    doc: "The randomised hyper-parameter search (stage `fit`): one row per (run, budget, configuration, fold). -1 in max_depth / max_leaf_nodes means none.",
    columns: &[
        col("run", DType::I32, "run number"),
        col("budget", DType::I32, "budget"),
        col("config", DType::I32, "configuration index, in draw order"),
        col("criterion", DType::Str, "gini or entropy"),
        col(
            "min_samples_split",
            DType::I32,
            "grid value of the search (docs/METHOD.md §6)",
        ),
        col("max_depth", DType::I32, "-1 = none"),
        col(
            "min_samples_leaf",
            DType::I32,
            "grid value of the search (docs/METHOD.md §6)",
        ),
        col(
            "max_leaf_nodes",
            DType::I32,
            "-1 = none (applied by best-first cutting of the fitted tree)",
        ),
        col("n_estimators", DType::I32, "trees in the forest"),
        col("fold", DType::I32, "the scored fold"),
        col_null(
            "f1",
            DType::F64,
            "visit-weighted F1 on the fold at threshold 0.5 (null when undefined)",
        ),
        col_null("mean_f1", DType::F64, "mean over the folds with a defined F1"),
        col("best", DType::Bool, "the configuration refitted as the model"),
    ],
};

pub static MODELS: TableSpec = TableSpec {
    name: "models",
    doc: "One fitted model per (run, budget) (stage `fit`): its kind and configuration. The trees are in `forest`, the threshold in `thresholds`.",
    columns: &[
        col("run", DType::I32, "run number"),
        col("budget", DType::I32, "budget"),
        col("kind", DType::Str, "forest, single_blind_spot or constant"),
        col(
            "constant",
            DType::Bool,
            "for a constant model: whether it says blind spot everywhere",
        ),
        col(
            "criterion",
            DType::Str,
            "gini or entropy (empty for a constant model)",
        ),
        col(
            "min_samples_split",
            DType::I32,
            "configuration (0 for a constant model)",
        ),
        col("max_depth", DType::I32, "-1 = none"),
        col("min_samples_leaf", DType::I32, "configuration"),
        col("max_leaf_nodes", DType::I32, "-1 = none"),
        col("n_estimators", DType::I32, "trees"),
        col_null(
            "cv_f1",
            DType::F64,
            "the configuration's mean CV F1 (null without a search)",
        ),
        col("n_rows", DType::I32, "training rows of the cell"),
    ],
};

pub static FOREST: TableSpec = TableSpec {
    name: "forest",
    doc: "The fitted forests as node tables (stage `fit`): `predict` evaluates them without linfa. A row goes left when x[feature] <= threshold (scikit-learn's rule); P(blind spot) is the mean over trees of the leaf values.",
    columns: &[
        col("run", DType::I32, "run number"),
        col("budget", DType::I32, "budget"),
        col("tree", DType::I32, "tree index"),
        col(
            "node",
            DType::I32,
            "node index within the tree (pre-order; 0 is the root)",
        ),
        col(
            "feature",
            DType::I32,
            "index into the simulator state components; -1 for a leaf",
        ),
        col("threshold", DType::F64, "split value (0 for leaves)"),
        col("left", DType::I32, "left child node (-1 for leaves)"),
        col("right", DType::I32, "right child node (-1 for leaves)"),
        col(
            "value",
            DType::F64,
            "blind-spot weight fraction of the tree's training rows reaching the node (the vote, at a leaf)",
        ),
    ],
};

pub static THRESHOLDS: TableSpec = TableSpec {
    name: "thresholds",
    doc: "The calibrated threshold t per (run, budget) (stage `calibrate`; docs/METHOD.md §6): a state is a predicted blind spot when P(blind spot) >= t (+inf: none).",
    columns: &[
        col("run", DType::I32, "run number"),
        col("budget", DType::I32, "budget"),
        col("threshold", DType::F64, "t"),
        col_null(
            "prior",
            DType::F64,
            "blind-spot fraction of the rows trained on, before oversampling (null for degenerate cells)",
        ),
        col_null(
            "predicted_rate",
            DType::F64,
            "fraction of held-out rows with P >= t (null without hold-out)",
        ),
        col("n_holdout", DType::I32, "held-out rows"),
    ],
};

pub static METRICS: TableSpec = TableSpec {
    name: "metrics",
    doc: "Classifier quality per (run, budget) and subset (stage `evaluate`, partition domain × oracle × type × method; docs/METHOD.md §7), against the ground truth of every simulator state, visit-weighted. `seen` = states present in the cell's feedback. A subset with zero weight, or a metric with a zero denominator, is null.",
    columns: &[
        col("run", DType::I32, "run number"),
        col("budget", DType::I32, "budget"),
        col("subset", DType::Str, "seen, unseen or all"),
        col_null(
            "f1",
            DType::F64,
            "visit-weighted F1 of the thresholded predictions",
        ),
        col_null("precision", DType::F64, "visit-weighted precision"),
        col_null("recall", DType::F64, "visit-weighted recall"),
        col_null("accuracy", DType::F64, "visit-weighted accuracy"),
        col_null(
            "average_precision",
            DType::F64,
            "visit-weighted average precision of P(blind spot)",
        ),
        col_null(
            "mse",
            DType::F64,
            "visit-weighted mean squared error of P(blind spot)",
        ),
        col("n_states", DType::I32, "simulator states in the subset"),
        col(
            "n_flagged",
            DType::I32,
            "states of the subset the model predicts to be blind spots (0: it flags nothing there; n_states: everything)",
        ),
        col("weight", DType::F64, "their total visit weight"),
    ],
};

pub static OIL: TableSpec = TableSpec {
    name: "oil",
    doc: "Oracle-in-the-loop (stage `evaluate`; docs/METHOD.md §7): target episodes from all start states; the model agent queries the oracle (and executes pi_real) where the model predicts a blind spot. Computed for the ds method; empty for mv and al. always and never are the AQ and NQ baselines, played on the same episodes.",
    columns: &[
        col("run", DType::I32, "run number"),
        col("budget", DType::I32, "budget"),
        col("agent", DType::Str, "model, always or never"),
        col("reward", DType::F64, "mean episode reward"),
        col("query_rate", DType::F64, "fraction of steps with a query"),
        col("episodes", DType::I32, "episodes played"),
        col("steps", DType::I64, "steps played"),
    ],
};
