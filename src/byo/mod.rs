//! The feedback study: bring your own states and feedback. A user's agent,
//! trained in their own simulator, and a log of labels about it (a person
//! vetoed an action, took over, or approved) go through the same chain as
//! the paper's study: aggregate the labels (Dawid-Skene with one confusion
//! matrix per observer, majority vote, all labels), oversample, fit,
//! calibrate, evaluate, report, predict. The config says `study =
//! "feedback"`; its first stage, `ingest`, reads and checks the user's
//! files, and every later stage reads only the pipeline's own tables.
//!
//! The model stages are the paper study's (`study::model`, through
//! [`ModelStudy`]); aggregation reuses `crate::aggregate`; the tables the
//! two studies share (`labels`, `ds_params`, `roles`, `models`, `forest`,
//! `thresholds`, `search_log`) keep one schema.

pub mod aggregate;
pub mod evaluate;
pub mod ingest;
pub mod predict;
pub mod report;
pub mod tables;

use std::path::PathBuf;

use serde::Deserialize;

use crate::aggregate::DsVariant;
use crate::cli::Extras;
use crate::config::{ConfigError, Positive, Source};
use crate::pipeline::{Ctx, Partition, Pipeline, PipelineConfig, Read};
use crate::study::model::{ModelStudy, Space};
use crate::study::{Budgets, Method, ModelConfig};

pub const ABOUT: &str = "Find the blind spots of your own agent from your own states and noisy feedback \
(the feedback study: `study = \"feedback\"` in the config). Each stage reads and writes Parquet tables \
under --data; `blindspots run` rebuilds whatever is stale.";

/// The study kind a config file names (`study = "..."`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StudyKind {
    /// The paper's study on its simulated domains (pipeline.toml).
    Paper,
    /// Your own states and feedback.
    Feedback,
}

/// A feedback study's config file. Unknown keys anywhere are errors.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeedbackConfig {
    /// Always "feedback" here.
    pub study: StudyKind,
    pub seed: u64,
    pub input: InputConfig,
    pub sample: SampleConfig,
    pub aggregate: AggregateConfig,
    pub model: ModelConfig,
    pub report: ReportConfig,
    /// Optional: how `snakefile` splits `fit`'s partitions.
    #[serde(default)]
    pub cluster: crate::study::ClusterConfig,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputConfig {
    /// One row per state: a key, the feature columns, optional weight and blind.
    pub states: PathBuf,
    /// One row per label.
    pub feedback: PathBuf,
    /// The states' feature columns (numeric), in model order.
    pub features: Vec<String>,
    #[serde(default)]
    pub columns: ColumnNames,
}

/// Column names in the user's files, where they differ from the defaults.
#[derive(Clone, Debug, Default, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ColumnNames {
    /// The states file's key column, and the feedback file's unless
    /// `feedback_key` names another.
    pub key: Option<String>,
    /// The feedback file's key column, where it differs from the states
    /// file's (states keyed `id`, a crowd-kit file keyed `task`). Left out
    /// of the settings when unset, so older studies keep their records.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feedback_key: Option<String>,
    pub label: Option<String>,
    pub observer: Option<String>,
    pub reviewed: Option<String>,
    pub time: Option<String>,
    pub weight: Option<String>,
    pub blind: Option<String>,
}

/// The columns `predict` writes beside the key and the features.
const PREDICT_COLUMNS: [&str; 4] = ["row", "valid", "p_blind", "blind_spot"];

/// The default names of a user's key column (ours, crowd-kit's), first
/// found first.
pub const KEY_NAMES: [&str; 2] = ["key", "task"];
/// The default names of the feedback file's observer column.
pub const OBSERVER_NAMES: [&str; 2] = ["observer", "worker"];

impl ColumnNames {
    /// The configured key column of the feedback file (`feedback` true) or
    /// of the states file, if any.
    pub fn key_of(&self, feedback: bool) -> &Option<String> {
        match &self.feedback_key {
            Some(_) if feedback => &self.feedback_key,
            _ => &self.key,
        }
    }

    /// The setting that names the key column of a file, for messages.
    pub fn key_setting(&self, feedback: bool) -> &'static str {
        if feedback && self.feedback_key.is_some() {
            "feedback_key"
        } else {
            "key"
        }
    }

    /// Why `name` cannot be a feature column, if it cannot: the states
    /// file's key, weight and ground-truth columns are read as such, and
    /// the tool's own tables and `predict`'s output have columns of these
    /// names beside the features.
    pub fn reserved(&self, name: &str) -> Option<String> {
        let configured = |c: &Option<String>| c.as_deref() == Some(name);
        if KEY_NAMES.contains(&name) || configured(&self.key) {
            return Some("it is read as the states' key".into());
        }
        if name == "weight" || configured(&self.weight) {
            return Some("it is read as the visit weight, and the states table has a `weight` column".into());
        }
        if name == "blind" || configured(&self.blind) {
            return Some("it is read as the ground truth".into());
        }
        if name == "sim_state_id" {
            return Some("the states table has a column of that name".into());
        }
        if PREDICT_COLUMNS.contains(&name) {
            return Some(format!("`predict` writes a column `{name}` beside the features"));
        }
        None
    }
}

/// Which labels a (budget, run) cell holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Order {
    /// The first `budget` labels in time order (every run the same labels).
    Time,
    /// `budget` labels drawn at random per run (nested over budgets).
    Random,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SampleConfig {
    pub budgets: Budgets,
    pub runs: Positive,
    pub order: Order,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AggregateConfig {
    pub methods: Vec<Method>,
    pub max_iter: Positive,
    pub tol: f64,
    /// "classic" (free confusion per observer) or "constrained".
    pub ds_variant: DsVariant,
    /// Optional (default 1): in a cell, the observers with fewer labels
    /// than this are one observer to Dawid-Skene (one confusion for them
    /// all), since an observer's confusion is estimated from their labels
    /// alone, and one label gives it no information.
    #[serde(default = "one_label")]
    pub min_observer_labels: Positive,
}

fn one_label() -> Positive {
    Positive(1)
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReportConfig {
    /// States listed as the most likely blind spots.
    pub top: Positive,
}

/// The most observers a study may name (DS keeps a confusion per observer).
pub const MAX_OBSERVERS: usize = 10_000;

impl FeedbackConfig {
    pub fn budgets(&self) -> Vec<u64> {
        self.sample.budgets.values()
    }
}

impl PipelineConfig for FeedbackConfig {
    fn seed(&self) -> u64 {
        self.seed
    }

    fn shards(&self, stage: &str) -> u32 {
        self.cluster.shards(stage)
    }

    /// The tables shared with the paper's study carry no simulator state
    /// components here (a feedback study's states are its features, in
    /// `states` alone).
    fn placeholder_columns(&self, placeholder: &str) -> Option<Vec<String>> {
        match placeholder {
            crate::table::COMPONENTS => Some(Vec::new()),
            tables::FEATURES => Some(self.input.features.clone()),
            _ => None,
        }
    }

    fn finish(&mut self, src: &Source<'_>) -> Result<(), ConfigError> {
        if self.study != StudyKind::Feedback {
            return Err(src.error_at(
                "study",
                "expected study = \"feedback\": the file says this is a feedback study, and the kind of study \
                 is the file's, not an override's (the paper's study has a config of its own, as pipeline.toml)"
                    .into(),
            ));
        }
        self.cluster.check(src)?;
        self.input.states = src.resolve(&self.input.states);
        self.input.feedback = src.resolve(&self.input.feedback);
        if self.input.features.is_empty() {
            return Err(src.error_at(
                "input.features",
                "`input.features` is empty: name the states table's feature columns".into(),
            ));
        }
        if let Some(i) = (0..self.input.features.len())
            .find(|&i| self.input.features[..i].contains(&self.input.features[i]))
        {
            return Err(src.error_at(
                &format!("input.features.{i}"),
                format!("`input.features` lists `{}` twice", self.input.features[i]),
            ));
        }
        for (i, f) in self.input.features.iter().enumerate() {
            if let Some(why) = self.input.columns.reserved(f) {
                return Err(src.error_at(
                    &format!("input.features.{i}"),
                    format!(
                        "`{f}` cannot be a feature: {why}; rename that column in your states file (and here)"
                    ),
                ));
            }
        }
        // predict's output keeps the states' key beside columns of its own.
        if let Some(k) = &self.input.columns.key
            && PREDICT_COLUMNS.contains(&k.as_str())
        {
            return Err(src.error_at(
                "input.columns.key",
                format!("the key cannot be named `{k}`: `predict` writes a column `{k}` beside the key; rename that column in your files (and here)"),
            ));
        }
        crate::study::check_budgets(src, "sample.budgets", &self.sample.budgets)?;
        crate::study::check_runs(src, "sample.runs", self.sample.runs.0)?;
        crate::study::check_methods(src, &self.aggregate.methods, self.aggregate.tol)?;
        if self.aggregate.max_iter.0 > crate::study::MAX_ITER {
            return Err(src.error_at(
                "aggregate.max_iter",
                format!(
                    "aggregate.max_iter = {}: at most {}",
                    self.aggregate.max_iter.0,
                    crate::study::MAX_ITER
                ),
            ));
        }
        crate::study::check_n_configs(src, self.model.n_configs.0)?;
        Ok(())
    }
}

/// The feature names as the `'static` strings table specs hold (a process
/// loads one config, so leaking them costs a few bytes once).
pub fn feature_names(cfg: &FeedbackConfig) -> Vec<&'static str> {
    use std::collections::HashMap;
    use std::sync::Mutex;
    static NAMES: Mutex<Option<HashMap<String, &'static str>>> = Mutex::new(None);
    let mut names = NAMES.lock().unwrap_or_else(|e| e.into_inner());
    let names = names.get_or_insert_with(HashMap::new);
    cfg.input
        .features
        .iter()
        .map(|f| {
            *names
                .entry(f.clone())
                .or_insert_with(|| Box::leak(f.clone().into_boxed_str()))
        })
        .collect()
}

impl ModelStudy for FeedbackConfig {
    const KEYS: &'static [&'static str] = &["method"];
    fn model(&self) -> &ModelConfig {
        &self.model
    }
    fn model_partitions(&self) -> Vec<Partition> {
        self.aggregate
            .methods
            .iter()
            .map(|m| Partition::new(&[("method", m.name())]))
            .collect()
    }
    fn partition_size(&self, part: &Partition) -> crate::study::costs::Size {
        // A DS or MV cell holds a row per state labelled, at most every
        // state; an al cell a pooled row per label.
        let budgets = match (
            part.get("method").parse::<Method>(),
            input_rows(&self.input.states),
        ) {
            (Ok(Method::Ds | Method::Mv), Some(n)) => self.budgets().iter().map(|&b| b.min(n)).collect(),
            _ => self.budgets(),
        };
        crate::study::costs::size(&budgets, self.sample.runs.0)
    }
    fn space_reads() -> Vec<Read<Self>> {
        vec![Read::keys(&tables::STATES, &[])]
    }
    fn visit_reads() -> Vec<Read<Self>> {
        Vec::new()
    }
    fn space(ctx: &Ctx<'_, Self>) -> anyhow::Result<Space> {
        Ok(tables::read_states(ctx)?.space)
    }
    fn visit_weights(ctx: &Ctx<'_, Self>, _: &Space) -> anyhow::Result<Vec<f64>> {
        Ok(tables::read_states(ctx)?.weight)
    }
}

/// About how many rows a user's table holds, for the cost estimates: a
/// Parquet file's footer says; a CSV file's lines are counted in its first
/// MiB and scaled to its size. `None` when the file cannot be read.
pub(crate) fn input_rows(path: &std::path::Path) -> Option<u64> {
    use std::io::Read as _;
    if !crate::table::is_csv(path) {
        return crate::table::footer(path).ok().map(|(n, _)| n);
    }
    let size = std::fs::metadata(path).ok()?.len();
    let mut head = Vec::with_capacity(1 << 20);
    std::fs::File::open(path)
        .ok()?
        .take(1 << 20)
        .read_to_end(&mut head)
        .ok()?;
    let lines = head.iter().filter(|&&b| b == b'\n').count().max(1) as u64;
    // Less the header line.
    Some((lines as f64 * size as f64 / head.len().max(1) as f64) as u64).map(|n| n.saturating_sub(1))
}

/// The feedback study's stages in data-flow order.
pub fn pipeline() -> anyhow::Result<Pipeline<FeedbackConfig>> {
    pipeline_with_data("data-feedback")
}

/// The pipeline with `data` as the default data folder.
pub fn pipeline_with_data(data: &'static str) -> anyhow::Result<Pipeline<FeedbackConfig>> {
    use crate::study::model;
    Ok(Pipeline::new(
        "blindspots",
        vec![
            Box::new(ingest::Ingest),
            Box::new(aggregate::Aggregate),
            Box::new(model::Oversample),
            Box::new(model::Fit),
            Box::new(model::Calibrate),
            Box::new(evaluate::Evaluate),
            Box::new(report::Report),
        ],
    )?
    .with_study("feedback", data)
    .with_size_settings("sample.runs, sample.budgets"))
}

/// The status of every partition of the study `cfg` under `data` (for
/// `predict`).
pub(crate) fn status(
    cfg: &FeedbackConfig,
    data: &std::path::Path,
    ui: &crate::ui::Ui,
) -> anyhow::Result<Vec<crate::pipeline::Status>> {
    Ok(pipeline()?.status_of(cfg, data, ui))
}

/// The feedback study's commands beyond the stages.
pub fn extras() -> Extras<FeedbackConfig> {
    Extras {
        predict: Some(predict::predict),
        compare: None,
        elsewhere: (Vec::new(), ""),
    }
}

/// The config file the command line names: `--config`, else pipeline.toml.
pub(crate) fn config_path(args: &[std::ffi::OsString]) -> PathBuf {
    let mut path = PathBuf::from("pipeline.toml");
    let mut it = args.iter().skip(1);
    while let Some(a) = it.next() {
        let a = a.to_string_lossy();
        if a == "--" {
            break;
        }
        if a == "--config" {
            if let Some(p) = it.next() {
                path = PathBuf::from(p);
            }
        } else if let Some(p) = a.strip_prefix("--config=") {
            path = PathBuf::from(p);
        }
    }
    path
}

/// The study kind of the config file the command line names: `Feedback`
/// when the file says `study = "feedback"` (in any case; its loading names
/// a spelling other than the lower-case one). No file, a file that does not
/// parse, or no `study` key is the paper's study, whose loading then reports
/// the problem in full. A `study` that names neither study is an error at
/// its line (the paper's loader would report some other key first), and so
/// is a file without `study` that has a feedback study's `[input]` table.
pub fn kind_of_args(args: &[std::ffi::OsString]) -> Result<StudyKind, crate::config::ConfigError> {
    let path = config_path(args);
    let Ok(meta) = std::fs::metadata(&path) else {
        return Ok(StudyKind::Paper);
    };
    if !meta.is_file() || meta.len() > 16 << 20 {
        return Ok(StudyKind::Paper);
    }
    // Read lexically, so that a value out of range elsewhere (an integer
    // past i64) does not hide the kind.
    let text = std::fs::read_to_string(&path).unwrap_or_default();
    let Ok(doc) = toml::de::DeTable::parse(&text) else {
        return Ok(StudyKind::Paper);
    };
    let src = crate::config::Source {
        path: &path,
        text: &text,
    };
    let top = doc.get_ref();
    let study = top.iter().find(|(k, _)| k.get_ref() == "study").map(|(_, v)| v);
    match study.map(|v| (v.get_ref(), v.span())) {
        Some((toml::de::DeValue::String(s), _)) if s.eq_ignore_ascii_case("feedback") => Ok(StudyKind::Feedback),
        Some((toml::de::DeValue::String(s), _)) if s.eq_ignore_ascii_case("paper") => Ok(StudyKind::Paper),
        Some((v, span)) => Err(src.error(
            Some(span.clone()),
            format!(
                "`study` is {}: expected \"paper\" (the paper's study) or \"feedback\" (your own states and labels)",
                match v {
                    toml::de::DeValue::Table(_) => "a table".to_string(),
                    _ => text[span].to_string(),
                }
            ),
        )),
        None if top.iter().any(|(k, _)| k.get_ref() == "input") => Err(src.error(
            None,
            "no `study` key, and an [input] table: a feedback study's file starts with study = \"feedback\" \
             (see examples/icy-gridworld/study.toml); the paper's study has no [input]"
                .into(),
        )),
        None => Ok(StudyKind::Paper),
    }
}

/// A feedback study's data folder when `--data` is not given:
/// `data-<the config's folder name>` (`data-icy-gridworld` for
/// examples/icy-gridworld/study.toml), or `data-<its file stem>` for a
/// config in the working folder, so that it never mixes with the paper
/// study's `data`.
pub fn default_data(args: &[std::ffi::OsString]) -> &'static str {
    let path = config_path(args);
    let folder = std::path::absolute(&path).ok().and_then(|p| {
        p.parent()
            .and_then(|d| d.file_name())
            .map(|n| n.to_string_lossy().into_owned())
    });
    let cwd = std::env::current_dir().ok();
    let in_cwd = std::path::absolute(&path)
        .ok()
        .and_then(|p| p.parent().map(|d| d.to_path_buf()))
        == cwd;
    let name = match folder {
        Some(f) if !in_cwd => f,
        _ => path
            .file_stem()
            .map_or("feedback".into(), |s| s.to_string_lossy().into_owned()),
    };
    Box::leak(format!("data-{name}").into_boxed_str())
}
