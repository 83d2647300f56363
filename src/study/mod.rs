//! The study of the paper: its configuration (pipeline.toml) and its stages
//! in data-flow order. Each stage lives in its own file, with the settings it
//! reads; the tables they write are all in `tables`.

pub mod aggregate;
pub mod collect;
pub mod compare;
pub mod costs;
pub mod coverage;
pub mod domains;
pub mod evaluate;
pub mod model;
pub mod oracle;
pub mod predict;
pub mod report;
pub mod split;
pub mod store;
pub mod tables;
pub mod train;
pub mod visits;

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::aggregate::DsVariant;
use crate::cli::Extras;
use crate::config::{ConfigError, Fraction, Positive, Share, Source};
use crate::feedback::FeedbackType;
use crate::pipeline::{Pipeline, PipelineConfig};
use crate::rl::QParams;
pub use domains::DomainName;

pub const ABOUT: &str = "Find the blind spots of a simulator-trained policy from noisy oracle feedback \
(Ramakrishnan et al., AAMAS 2018). Each stage reads and writes Parquet tables under --data; \
`blindspots run` rebuilds whatever is stale.";

/// The whole of pipeline.toml. Unknown keys anywhere are errors.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyConfig {
    /// Optional: `study = "paper"` (a feedback study's file says "feedback"
    /// and is read as `crate::byo::FeedbackConfig`).
    #[serde(default)]
    pub study: Option<crate::byo::StudyKind>,
    /// The one global seed every random draw derives from.
    pub seed: u64,
    /// The domains studied.
    pub domains: Vec<DomainName>,
    pub train: TrainConfig,
    pub visits: VisitsConfig,
    pub oracle: OracleConfig,
    pub split: SplitConfig,
    pub collect: CollectConfig,
    pub aggregate: AggregateConfig,
    pub model: ModelConfig,
    pub evaluate: EvaluateConfig,
    pub report: ReportConfig,
    /// Optional: how `snakefile` splits the heavy stages' partitions.
    #[serde(default)]
    pub cluster: ClusterConfig,
}

/// `[cluster]`: how a cluster run splits the work. It changes no table:
/// only the jobs `snakefile` writes.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClusterConfig {
    /// Shard jobs per partition of a stage (`fit` only), e.g. `{ fit = 10 }`.
    #[serde(default)]
    pub shards: BTreeMap<String, Positive>,
}

impl ClusterConfig {
    pub fn shards(&self, stage: &str) -> u32 {
        self.shards.get(stage).map_or(1, |p| p.0 as u32)
    }

    /// Only `fit` shards; at most 10,000 shards.
    pub fn check(&self, src: &Source<'_>) -> Result<(), ConfigError> {
        for (stage, n) in &self.shards {
            if stage != "fit" {
                return Err(src.error_at(
                    &format!("cluster.shards.{stage}"),
                    format!("cluster.shards.{stage}: only `fit` runs as shards"),
                ));
            }
            if n.0 > 10_000 {
                return Err(src.error_at(
                    &format!("cluster.shards.{stage}"),
                    format!("cluster.shards.{stage} = {}: at most 10000", n.0),
                ));
            }
        }
        Ok(())
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReportConfig {
    /// The budget of Tables 2 and 3; the largest budget when absent.
    #[serde(default)]
    pub table_budget: Option<Positive>,
    /// A claim holds when the difference exceeds this many standard errors.
    pub claim_k: f64,
    /// "By a wide margin": DS must beat MV and AL on random feedback by this F1.
    pub wide_margin: f64,
    /// "Querying far less": the model's query rate at most this share of AQ's.
    pub far_less_ratio: Fraction,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluateConfig {
    /// Oracle-in-the-loop episodes per (run, budget).
    pub oil_episodes: Positive,
    pub max_steps: Positive,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Configurations drawn by the randomised search.
    pub n_configs: Positive,
    pub oversample: crate::model::OversampleMode,
    /// The threshold rule on the calibration hold-out.
    pub calibration: crate::model::CalibrationRule,
    /// The tree learner: the project's forest or linfa-trees.
    pub learner: crate::model::Learner,
    /// Features searched per split by the forest ("sqrt" or "all").
    pub max_features: crate::model::MaxFeatures,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    Ds,
    Mv,
    Al,
}

crate::named!(Method, "aggregation method", [Ds => "ds", Mv => "mv", Al => "al"]);

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AggregateConfig {
    pub methods: Vec<Method>,
    /// EM iterations at most.
    pub max_iter: Positive,
    /// EM stops when prior and confusion change by less than this.
    pub tol: f64,
    /// DS variant per feedback type; types not listed follow docs/METHOD.md §5
    /// (constrained without action-mismatch noise, classic with it).
    #[serde(default)]
    pub ds_variant: BTreeMap<FeedbackType, DsVariant>,
}

impl AggregateConfig {
    pub fn variant(&self, t: FeedbackType) -> DsVariant {
        self.ds_variant.get(&t).copied().unwrap_or(if t.has_am_noise() {
            DsVariant::Classic
        } else {
            DsVariant::Constrained
        })
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SplitConfig {
    /// Independent runs of the protocol, each with its own split and draws.
    pub runs: Positive,
    /// Share of the world open while feedback is collected (docs/METHOD.md §4.1);
    /// 1 opens all of it.
    pub percent_data: Share,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectConfig {
    /// Feedback types collected (docs/METHOD.md §4.2).
    pub types: Vec<FeedbackType>,
    pub budgets: Budgets,
    /// Steps per feedback episode at most.
    pub max_steps: Positive,
}

/// Budgets: an explicit list, or `{ start, stop, step }` (inclusive).
#[derive(Clone, Debug)]
pub enum Budgets {
    List(Vec<Positive>),
    Range {
        start: Positive,
        stop: Positive,
        step: Positive,
    },
}

/// By hand rather than `untagged`, so that a bad value is named: the
/// element or key at fault and the two forms accepted.
impl<'de> Deserialize<'de> for Budgets {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::{Error, MapAccess, SeqAccess, Visitor};
        struct Form;
        impl<'de> Visitor<'de> for Form {
            type Value = Budgets;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(
                    "a list of budgets, e.g. [250, 500, 1000], or a range, e.g. { start = 250, stop = 7500, step = 250 }",
                )
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Budgets, A::Error> {
                let mut v = Vec::new();
                while let Some(b) = seq.next_element::<Positive>()? {
                    v.push(b);
                }
                Ok(Budgets::List(v))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Budgets, A::Error> {
                const KEYS: [&str; 3] = ["start", "stop", "step"];
                let mut got: [Option<Positive>; 3] = [None, None, None];
                while let Some(key) = map.next_key::<String>()? {
                    let Some(i) = KEYS.iter().position(|k| *k == key) else {
                        return Err(A::Error::unknown_field(&key, &KEYS));
                    };
                    if got[i].is_some() {
                        return Err(A::Error::duplicate_field(KEYS[i]));
                    }
                    got[i] = Some(map.next_value()?);
                }
                let [start, stop, step] = got;
                Ok(Budgets::Range {
                    start: start.ok_or_else(|| A::Error::missing_field("start"))?,
                    stop: stop.ok_or_else(|| A::Error::missing_field("stop"))?,
                    step: step.ok_or_else(|| A::Error::missing_field("step"))?,
                })
            }
        }
        d.deserialize_any(Form)
    }
}

impl Budgets {
    /// How many budgets [`Budgets::values`] lists, without listing them.
    pub fn count(&self) -> u64 {
        match self {
            Budgets::List(v) => v.len() as u64,
            Budgets::Range { start, stop, step } if stop.0 >= start.0 => (stop.0 - start.0) / step.0 + 1,
            Budgets::Range { .. } => 0,
        }
    }

    pub fn values(&self) -> Vec<u64> {
        match self {
            Budgets::List(v) => v.iter().map(|b| b.0).collect(),
            Budgets::Range { start, stop, step } => (start.0..=stop.0).step_by(step.0 as usize).collect(),
        }
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Needed for the domains `domains` lists (checked in `finish`).
    #[serde(default)]
    pub catcher: Option<TrainDomain>,
    #[serde(default)]
    pub flappy: Option<TrainDomain>,
}

impl TrainConfig {
    pub fn get(&self, d: DomainName) -> &TrainDomain {
        self.slot(d)
            .as_ref()
            .expect("a listed domain has its [train] table (checked when the config is loaded)")
    }

    fn slot(&self, d: DomainName) -> &Option<TrainDomain> {
        match d {
            DomainName::Catcher => &self.catcher,
            DomainName::Flappy => &self.flappy,
        }
    }
}

/// How one domain's policies are obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicySource {
    QLearning,
    ValueIteration,
    Import,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainDomain {
    pub policy: toml::Spanned<PolicySource>,
    /// Greedy episodes for the summary's `eval_reward`.
    pub eval_episodes: Positive,
    pub q_learning: QParams,
    /// Q tables to import when `policy = "import"`.
    #[serde(default)]
    pub import: Option<ImportQ>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImportQ {
    pub source: PathBuf,
    pub target: PathBuf,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisitsConfig {
    /// Episodes of pi_sim run in the target world.
    pub episodes: Positive,
    pub max_steps: Positive,
    /// Per domain, a visit-count file to use instead of running episodes.
    #[serde(default)]
    pub import: BTreeMap<DomainName, PathBuf>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum OracleKind {
    Strict,
    Lenient,
}

crate::named!(OracleKind, "oracle", [Strict => "strict", Lenient => "lenient"]);

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OracleConfig {
    pub oracles: Vec<OracleKind>,
    /// Percentile p of the lenient oracle, per domain.
    pub lenient_percentile: LenientPercentile,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LenientPercentile {
    /// Needed for the domains `domains` lists (checked in `finish`).
    #[serde(default)]
    pub catcher: Option<Fraction>,
    #[serde(default)]
    pub flappy: Option<Fraction>,
}

impl LenientPercentile {
    pub fn get(&self, d: DomainName) -> f64 {
        self.slot(d)
            .expect("a listed domain has its percentile (checked when the config is loaded)")
            .0
    }

    fn slot(&self, d: DomainName) -> Option<Fraction> {
        match d {
            DomainName::Catcher => self.catcher,
            DomainName::Flappy => self.flappy,
        }
    }
}

impl PipelineConfig for StudyConfig {
    fn seed(&self) -> u64 {
        self.seed
    }

    fn shards(&self, stage: &str) -> u32 {
        self.cluster.shards(stage)
    }

    fn finish(&mut self, src: &Source<'_>) -> Result<(), ConfigError> {
        if self.study == Some(crate::byo::StudyKind::Feedback) {
            return Err(src.error_at(
                "study",
                "study = \"feedback\" cannot be set with --set; write it in the config file (see examples/icy-gridworld/study.toml)".into(),
            ));
        }
        self.cluster.check(src)?;
        if self.domains.is_empty() {
            return Err(src.error_at(
                "domains",
                "`domains` is empty: list at least one of \"catcher\", \"flappy\"".into(),
            ));
        }
        // A domain the study leaves out needs no settings; one it lists
        // needs them all.
        for &d in &self.domains {
            let name = d.name();
            if self.train.slot(d).is_none() {
                return Err(src.error_at(
                    "domains",
                    format!("`domains` lists \"{name}\" but there is no [train.{name}] table; add one (pipeline.toml has one for each domain), or leave \"{name}\" out"),
                ));
            }
            if self.oracle.lenient_percentile.slot(d).is_none() {
                return Err(src.error_at(
                    "oracle.lenient_percentile",
                    format!("oracle.lenient_percentile has no `{name}`, and `domains` lists \"{name}\"; expected {name} = a fraction (pipeline.toml: catcher = 0.95, flappy = 0.7)"),
                ));
            }
        }
        for d in [DomainName::Catcher, DomainName::Flappy] {
            let t = match d {
                DomainName::Catcher => &mut self.train.catcher,
                DomainName::Flappy => &mut self.train.flappy,
            };
            let Some(t) = t.as_mut() else {
                continue;
            };
            let span = Some(t.policy.span());
            let name = d.name();
            match (*t.policy.get_ref(), &mut t.import) {
                (PolicySource::ValueIteration, _) if d == DomainName::Flappy => {
                    return Err(src.error(
                        span,
                        "train.flappy.policy: FlappyBird has no exact model; expected \"q_learning\" or \"import\"".into(),
                    ));
                }
                (PolicySource::Import, None) => {
                    return Err(src.error(
                        span,
                        format!("train.{name}.policy = \"import\" needs `import = {{ source = \"...\", target = \"...\" }}`"),
                    ));
                }
                (PolicySource::Import, Some(imp)) => {
                    imp.source = src.resolve(&imp.source);
                    imp.target = src.resolve(&imp.target);
                }
                (policy, Some(_)) => {
                    let policy = serde_json::to_value(policy).expect("plain data");
                    return Err(src.error_at(
                        &format!("train.{name}.import"),
                        format!(
                            "train.{name}.import: policy = {policy} does not read it; remove it, or set policy = \"import\""
                        ),
                    ));
                }
                (_, None) => {}
            }
        }
        for (d, t) in [("catcher", &self.train.catcher), ("flappy", &self.train.flappy)] {
            let Some(t) = t else {
                continue;
            };
            if let Some((field, value, allowed)) = t.q_learning.problem() {
                return Err(src.error_at(
                    &format!("train.{d}.q_learning.{field}"),
                    format!("train.{d}.q_learning.{field} = {value}: expected {allowed}"),
                ));
            }
        }
        for p in self.visits.import.values_mut() {
            *p = src.resolve(p);
        }
        if self.collect.types.is_empty() {
            return Err(src.error_at(
                "collect.types",
                "`collect.types` is empty: list some of \"R-A\", \"R-AM\", \"D-A\", \"D-AM\", \"C\"".into(),
            ));
        }
        let budgets = check_budgets(src, "collect.budgets", &self.collect.budgets)?;
        check_runs(src, "split.runs", self.split.runs.0)?;
        // Episodes cost time, not memory; the bound keeps a typo (an extra
        // few zeros) from running for days.
        let eval = |t: &Option<TrainDomain>| t.as_ref().map_or(0, |t| t.eval_episodes.0);
        for (key, v) in [
            ("train.catcher.eval_episodes", eval(&self.train.catcher)),
            ("train.flappy.eval_episodes", eval(&self.train.flappy)),
            ("visits.episodes", self.visits.episodes.0),
            ("evaluate.oil_episodes", self.evaluate.oil_episodes.0),
        ] {
            if v > MAX_EPISODES {
                return Err(src.error_at(key, format!("{key} = {v}: at most {MAX_EPISODES}")));
            }
        }
        // Steps per episode, and EM iterations, cost time; DS also keeps a
        // trace of one entry per iteration.
        for (key, v, max) in [
            ("visits.max_steps", self.visits.max_steps.0, crate::rl::MAX_STEPS),
            (
                "collect.max_steps",
                self.collect.max_steps.0,
                crate::rl::MAX_STEPS,
            ),
            (
                "evaluate.max_steps",
                self.evaluate.max_steps.0,
                crate::rl::MAX_STEPS,
            ),
            ("aggregate.max_iter", self.aggregate.max_iter.0, MAX_ITER),
        ] {
            if v > max {
                return Err(src.error_at(key, format!("{key} = {v}: at most {max}")));
            }
        }
        let r = &self.report;
        for (key, v) in [("claim_k", r.claim_k), ("wide_margin", r.wide_margin)] {
            src.finite(&format!("report.{key}"), v, false)?;
        }
        if r.wide_margin > 1.0 {
            return Err(src.error_at(
                "report.wide_margin",
                format!(
                    "report.wide_margin = {}: an F1 margin, at most 1 (F1 lies in [0, 1])",
                    r.wide_margin
                ),
            ));
        }
        if let Some(b) = r.table_budget
            && !budgets.contains(&b.0)
        {
            return Err(src.error_at(
                "report.table_budget",
                format!(
                    "report.table_budget = {}: not one of collect.budgets ({budgets:?})",
                    b.0
                ),
            ));
        }
        check_n_configs(src, self.model.n_configs.0)?;
        once(src, "domains", &self.domains)?;
        once(src, "oracle.oracles", &self.oracle.oracles)?;
        once(src, "collect.types", &self.collect.types)?;
        check_methods(src, &self.aggregate.methods, self.aggregate.tol)?;
        if self.oracle.oracles.is_empty() {
            return Err(src.error_at(
                "oracle.oracles",
                "`oracle.oracles` is empty: list \"strict\" and/or \"lenient\"".into(),
            ));
        }
        Ok(())
    }
}

/// A list item twice would make two partitions (or cells) of one name:
/// refused, naming it.
fn once<T: PartialEq + std::fmt::Display>(
    src: &Source<'_>,
    key: &str,
    items: &[T],
) -> Result<(), ConfigError> {
    match items.iter().enumerate().find(|(i, x)| items[..*i].contains(x)) {
        Some((i, x)) => Err(src.error_at(&format!("{key}.{i}"), format!("`{key}` lists {x} twice"))),
        None => Ok(()),
    }
}

/// The budgets at `key`, checked as both studies check them: sizes a
/// machine can hold (the tables keep budgets in 32 bits, and every
/// (budget, run) cell is held in memory at once), each once, increasing.
pub(crate) fn check_budgets(src: &Source<'_>, key: &str, budgets: &Budgets) -> Result<Vec<u64>, ConfigError> {
    let n = budgets.count();
    if n > MAX_BUDGETS {
        return Err(src.error_at(key, format!("`{key}` holds {n} budgets; at most {MAX_BUDGETS}")));
    }
    // Safe to list now that their number is bounded.
    let values = budgets.values();
    if values.is_empty() {
        return Err(src.error_at(
            key,
            format!("`{key}` holds no budget (an empty list, or start above stop)"),
        ));
    }
    if let Some(i) = values.iter().position(|&b| b > MAX_BUDGET) {
        return Err(src.error_at(
            &format!("{key}.{i}"),
            format!(
                "{key}: {} labels is more than the {MAX_BUDGET} a budget may hold",
                values[i]
            ),
        ));
    }
    once(src, key, &values)?;
    if let Some(i) = (1..values.len()).find(|&i| values[i] < values[i - 1]) {
        return Err(src.error_at(
            &format!("{key}.{i}"),
            format!(
                "{key}: {} after {}; list the budgets in increasing order",
                values[i],
                values[i - 1]
            ),
        ));
    }
    Ok(values)
}

/// The runs at `key`: at most [`MAX_RUNS`] (the tables keep them in 32 bits).
pub(crate) fn check_runs(src: &Source<'_>, key: &str, runs: u64) -> Result<(), ConfigError> {
    if runs > MAX_RUNS {
        return Err(src.error_at(key, format!("{key} = {runs}: at most {MAX_RUNS}")));
    }
    Ok(())
}

/// `aggregate.methods` (some, each once) and `aggregate.tol`.
pub(crate) fn check_methods(src: &Source<'_>, methods: &[Method], tol: f64) -> Result<(), ConfigError> {
    if methods.is_empty() {
        return Err(src.error_at(
            "aggregate.methods",
            "`aggregate.methods` is empty: list some of \"ds\", \"mv\", \"al\"".into(),
        ));
    }
    once(src, "aggregate.methods", methods)?;
    src.finite("aggregate.tol", tol, true)
}

/// `model.n_configs`: at most the search space's configurations.
pub(crate) fn check_n_configs(src: &Source<'_>, n: u64) -> Result<(), ConfigError> {
    let grid = crate::model::search_space().len() as u64;
    if n > grid {
        return Err(src.error_at(
            "model.n_configs",
            format!("model.n_configs = {n}: the search space holds {grid} configurations; at most {grid}"),
        ));
    }
    Ok(())
}

/// The most runs, budgets, and labels per budget a study may ask for.
pub const MAX_RUNS: u64 = 100_000;
pub const MAX_BUDGETS: u64 = 10_000;
pub const MAX_BUDGET: u64 = 10_000_000;
/// The most episodes one setting may ask for (training, visits, evaluation).
pub const MAX_EPISODES: u64 = crate::rl::MAX_EPISODES;
/// The most EM iterations of Dawid-Skene (it converges within a hundred).
pub const MAX_ITER: u64 = 100_000;

/// One (budget, run) cell of a partition: the unit each table's rows are
/// grouped by and each cell's seed is derived from. Ordered by budget,
/// then run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct CellKey {
    pub budget: i32,
    pub run: i32,
}

impl std::fmt::Display for CellKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "budget {} run {}", self.budget, self.run)
    }
}

/// The study's stages in data-flow order.
pub fn pipeline() -> anyhow::Result<Pipeline<StudyConfig>> {
    pipeline_with_data("data")
}

/// The paper study's data folder when `--data` is not given: `data` for a
/// config named `pipeline.toml`, `data-<its file stem>` for any other
/// (`data-quick` for studies/quick.toml), so that another config's run
/// does not write over the shipped study's tables (a config named
/// pipeline.toml elsewhere still has `data`).
pub fn default_data(args: &[std::ffi::OsString]) -> &'static str {
    let path = crate::byo::config_path(args);
    match path.file_stem().map(|s| s.to_string_lossy().into_owned()) {
        Some(stem) if path.file_name().is_some_and(|n| n != "pipeline.toml") => {
            Box::leak(format!("data-{stem}").into_boxed_str())
        }
        _ => "data",
    }
}

/// The pipeline with `data` as the default data folder.
pub fn pipeline_with_data(data: &'static str) -> anyhow::Result<Pipeline<StudyConfig>> {
    Ok(Pipeline::new(
        "blindspots",
        vec![
            Box::new(train::Train),
            Box::new(visits::Visits),
            Box::new(oracle::Oracle),
            Box::new(split::Split),
            Box::new(collect::Collect),
            Box::new(coverage::Coverage),
            Box::new(aggregate::Aggregate),
            Box::new(model::Oversample),
            Box::new(model::Fit),
            Box::new(model::Calibrate),
            Box::new(evaluate::Evaluate),
            Box::new(report::Report),
        ],
    )?
    .with_study("paper", data)
    .with_size_settings("split.runs, collect.budgets"))
}

/// The status of every partition of the study `cfg` under `data`, for the
/// commands that read stage outputs directly (`predict`, `compare`).
pub(crate) fn status(
    cfg: &StudyConfig,
    data: &std::path::Path,
    ui: &crate::ui::Ui,
) -> anyhow::Result<Vec<crate::pipeline::Status>> {
    Ok(pipeline()?.status_of(cfg, data, ui))
}

/// Study-specific commands beyond the stages.
pub fn extras() -> Extras<StudyConfig> {
    Extras {
        predict: Some(predict::predict),
        compare: Some(compare::compare),
        elsewhere: (Vec::new(), ""),
    }
}

/// The text of data/README.md: the layout of the data folder and every
/// table's columns, generated from the specs so it cannot drift.
pub fn data_readme() -> String {
    let mut s = String::from(
        "# The data folder\n\n\
         Everything `blindspots` writes lives here (this file excepted, the folder is git-ignored).\n\
         This file is generated from `src/study/tables.rs`; a test fails when it is out of date\n\
         (`BLINDSPOTS_UPDATE_DOCS=1 cargo test --test study data_readme` rewrites it).\n\n\
         ## Layout\n\n\
         - `<table>/<key>=<value>/.../part-0.parquet`: one Parquet file per table and stage partition,\n\
         \x20 in hive-style folders. Open them with Polars:\n\
         \x20 `pl.scan_parquet(\"data/oracle_summary/**/*.parquet\", hive_partitioning=True)`.\n\
         - Tables with `<state components>` have one Int32 column per state component of the domain\n\
         \x20 and world (Catcher: `player_x, fruit_x, fruit_y`; FlappyBird: `next_pipe_bottom_y,\n\
         \x20 next_pipe_dist_to_player, next_pipe_top_y, player_vel, player_y`; target-world tables add\n\
         \x20 `type`). Their schema differs between domains and worlds, so scan one at a time\n\
         \x20 (`data/q/domain=catcher/world=source/*.parquet`) or concatenate with `how=\"diagonal\"`.\n\
         - `_manifest/<stage>/<partition>/record.json`: what each stage partition was computed from\n\
         \x20 (logic version, settings, input hashes) and what it wrote (output hashes); `lock` beside it\n\
         \x20 is the partition's OS file lock. Delete a record to force that partition to rerun.\n\n\
         ## Tables\n\n",
    );
    let p = pipeline().expect("the study pipeline is consistent");
    for t in tables::all() {
        let stage = &p.stages()[p.producer(t)];
        let keys = crate::pipeline::keys_label(stage.partition_keys());
        s.push_str(&t.markdown());
        s.push_str(&format!(
            "\nWritten by `{}`; partitions: {keys}.\n\n```python\n{}\n```\n\n",
            stage.name(),
            polars_snippet(t, stage.partition_keys())
        ));
    }
    s
}

/// How to read table `t` with Polars. A table with state components has a
/// schema per domain (and per world), so its snippet scans one of them.
fn polars_snippet(t: &crate::table::TableSpec, keys: &[&str]) -> String {
    let mut path = format!("data/{}", t.name);
    if t.columns.iter().any(|c| c.name == crate::table::COMPONENTS) {
        for k in keys.iter().take_while(|k| ["domain", "world"].contains(k)) {
            path.push_str(if *k == "domain" {
                "/domain=catcher"
            } else {
                "/world=source"
            });
        }
    }
    if keys.is_empty() {
        path.push_str("/part-0.parquet");
    } else {
        path.push_str("/**/*.parquet");
    }
    format!("pl.scan_parquet(\"{path}\", hive_partitioning=True).collect()")
}
