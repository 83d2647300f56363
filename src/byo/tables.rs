//! The feedback study's own tables (`ingest`, `evaluate`); the tables it
//! shares with the paper's study (`labels`, `ds_params`, `roles`,
//! `search_log`, `models`, `forest`, `thresholds`) are in
//! `crate::study::tables`.

use anyhow::bail;

use super::FeedbackConfig;
use crate::pipeline::{Ctx, Partition};
use crate::study::model::Space;
use crate::table::{DType, Frame, TableSpec, col, col_null};

/// The placeholder for the states' feature columns (one Float64 column
/// each, named as in `input.features`).
pub const FEATURES: &str = "<features>";

pub static STATES: TableSpec = TableSpec {
    name: "states",
    doc: "The user's states (stage `ingest`, one partition), in the states file's order: one row per state.",
    columns: &[
        col(
            "sim_state_id",
            DType::I32,
            "state index: the row's position in the states file",
        ),
        col("key", DType::Str, "the state's key in the user's files"),
        col(
            FEATURES,
            DType::F64,
            "the feature columns named by `input.features`",
        ),
        col(
            "weight",
            DType::F64,
            "how often the agent visits the state, normalised to sum to 1 (uniform without a weight column)",
        ),
    ],
};

pub static TRUTH: TableSpec = TableSpec {
    name: "truth",
    doc: "Ground truth the user gave (stage `ingest`): one row per state when the states file has a `blind` column, else empty.",
    columns: &[
        col("sim_state_id", DType::I32, "state index"),
        col("blind", DType::Bool, "the state is a blind spot"),
    ],
};

pub static FEEDBACK: TableSpec = TableSpec {
    name: "feedback",
    doc: "Every label, checked and in time order (stage `ingest`): the feedback file's rows sorted by `time` (ties, and files without a time column, in file order).",
    columns: &[
        col("position", DType::I32, "the label's place in time order, 0-based"),
        col("sim_state_id", DType::I32, "the labelled state"),
        col("observer", DType::I32, "who gave it: the index into `observers`"),
        col(
            "label",
            DType::I32,
            "1: the agent's action was unacceptable there; 0: it was fine",
        ),
        col(
            "reviewed",
            DType::Bool,
            "a verified answer, not a bare disagreement with the agent",
        ),
        col(
            "time",
            DType::F64,
            "the file's time value (its row number without a time column; a date or date-time in its type's unit, ISO 8601 text in nanoseconds since 1970 UTC; as a float, so rounded beyond 2^53, where `row` and the table's order keep the exact order)",
        ),
        col("row", DType::I64, "the label's row in the feedback file, 0-based"),
    ],
};

pub static OBSERVERS: TableSpec = TableSpec {
    name: "observers",
    doc: "The observers who gave labels (stage `ingest`), in natural order of their names (`o2` before `o10`); `observer` elsewhere indexes this table.",
    columns: &[
        col("observer", DType::I32, "observer index"),
        col(
            "name",
            DType::Str,
            "the name in the feedback file (`all` without an observer column)",
        ),
        col("n_labels", DType::I64, "labels given"),
    ],
};

pub static EVALUATION: TableSpec = TableSpec {
    name: "evaluation",
    doc: "Each (budget, run) model's figures (stage `evaluate`, partition method). Without ground truth, the search's cross-validated F1, the calibration hold-out, and what the model predicts over the visited states; with it, the visit-weighted F1, precision and recall too.",
    columns: &[
        col("run", DType::I32, "run number"),
        col("budget", DType::I32, "labels in the cell"),
        col(
            "n_states_labelled",
            DType::I32,
            "distinct states the cell's labels touch",
        ),
        col(
            "threshold",
            DType::F64,
            "the calibrated threshold on P(blind spot)",
        ),
        col_null(
            "cv_f1",
            DType::F64,
            "the search's best mean cross-validated F1 (null when no search ran)",
        ),
        col_null(
            "holdout_prior",
            DType::F64,
            "blind-spot share of the calibration hold-out's labels",
        ),
        col_null(
            "holdout_predicted_rate",
            DType::F64,
            "the model's blind-spot rate on the hold-out at the threshold",
        ),
        col("n_holdout", DType::I32, "hold-out rows"),
        col(
            "predicted_share",
            DType::F64,
            "visit-weighted mean P(blind spot) over every state",
        ),
        col(
            "query_rate",
            DType::F64,
            "visit-weighted share of states where the agent would ask for help (P >= threshold)",
        ),
        col_null(
            "f1",
            DType::F64,
            "visit-weighted F1 against `blind`, every state (null without ground truth or when undefined)",
        ),
        col_null("precision", DType::F64, "visit-weighted precision, every state"),
        col_null("recall", DType::F64, "visit-weighted recall, every state"),
        col_null(
            "f1_labelled",
            DType::F64,
            "F1 over the states the cell's labels touch",
        ),
        col_null("f1_unlabelled", DType::F64, "F1 over the states they do not"),
    ],
};

pub static STATE_SCORES: TableSpec = TableSpec {
    name: "state_scores",
    doc: "Every state's P(blind spot) at the largest budget, over runs (stage `evaluate`, partition method).",
    columns: &[
        col("sim_state_id", DType::I32, "state index"),
        col("p_blind", DType::F64, "mean P(blind spot) over runs"),
        col_null(
            "p_blind_se",
            DType::F64,
            "its standard error over runs (null for one run, which has none)",
        ),
        col(
            "ask_share",
            DType::F64,
            "share of runs whose model asks for help here",
        ),
        col("weight", DType::F64, "the state's visit weight"),
    ],
};

pub fn all() -> Vec<&'static TableSpec> {
    vec![&STATES, &TRUTH, &FEEDBACK, &OBSERVERS, &EVALUATION, &STATE_SCORES]
}

/// The concrete `states` schema of a config's features.
pub fn states_spec(cfg: &FeedbackConfig) -> &'static TableSpec {
    STATES.with_placeholder(
        FEATURES,
        DType::F64,
        "state feature (`input.features`)",
        &super::feature_names(cfg),
    )
}

/// The `states` table as the later stages use it.
pub struct States {
    pub keys: Vec<String>,
    pub weight: Vec<f64>,
    pub space: Space,
}

/// Reads `states` (declared as an input of the stage), checking its shape.
pub fn read_states(ctx: &Ctx<'_, FeedbackConfig>) -> anyhow::Result<States> {
    let spec = states_spec(ctx.cfg);
    let part = Partition::root();
    let f: Frame = ctx.read(spec, &part)?;
    let origin = ctx.path_of(spec, &part).display().to_string();
    let ids = f.i32("sim_state_id");
    if let Some(i) = ids.iter().enumerate().position(|(i, &s)| s != i as i32) {
        bail!(
            "{origin}: row {i}: sim_state_id {}; expected {i} (rerun `blindspots ingest`)",
            ids[i]
        );
    }
    let names = super::feature_names(ctx.cfg);
    let cols: Vec<&[f64]> = names.iter().map(|n| f.f64(n)).collect();
    let mut x = Vec::with_capacity(f.len() * names.len());
    for s in 0..f.len() {
        x.extend(cols.iter().map(|c| c[s]));
    }
    Ok(States {
        keys: f.str("key").to_vec(),
        weight: f.f64("weight").to_vec(),
        space: Space {
            name: "state of the states table".into(),
            n_states: f.len(),
            n_features: names.len(),
            x,
            labels: crate::study::tables::LABELS.with_components(&[]),
        },
    })
}

/// The ground truth, when the user gave it.
pub fn read_truth(ctx: &Ctx<'_, FeedbackConfig>, n_states: usize) -> anyhow::Result<Option<Vec<bool>>> {
    let part = Partition::root();
    let f = ctx.read(&TRUTH, &part)?;
    if f.is_empty() {
        return Ok(None);
    }
    let ids = f.i32("sim_state_id");
    if f.len() != n_states || ids.iter().enumerate().any(|(i, &s)| s != i as i32) {
        bail!(
            "{}: expected one row per state, in order (rerun `blindspots ingest`)",
            ctx.path_of(&TRUTH, &part).display()
        );
    }
    Ok(Some(f.bool("blind").to_vec()))
}
