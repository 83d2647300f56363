//! The stage frame: what a stage declares, and the runner that decides which
//! partitions are stale, runs them in data-flow order and records them.
//!
//! A [`Stage`] names itself, its partition keys, the tables it reads (once:
//! [`Read`] gives both the stage graph and each partition's inputs) and
//! writes, its logic version, and its own slice of the configuration; its
//! `run` turns input frames into output frames. The [`Session`] does all
//! the disk work around it, each concern in its own module:
//!
//! - [`fresh`]: whether a partition is fresh, and if not why
//!   ([`StaleReason`]), from its manifest record;
//! - [`lock`]: an OS file lock per partition, so two processes never run
//!   the same partition and a killed one leaves no lock held;
//! - [`execute`]: running the stage under `catch_unwind`, writing its
//!   outputs atomically, then committing the record;
//! - [`session`]: the plan (which stages and partitions, in data-flow
//!   order), `status`, and the parallel run;
//! - [`gc`]: the files the current configuration would not write;
//! - [`tables`]: every table and how much of it is on disk.
//!
//! It knows nothing about the study itself (its stage names, its program
//! name beyond what [`Pipeline::new`] is given, its command line); the
//! study's stages live in `crate::study`.

use std::collections::BTreeMap;
use std::fmt;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::de::DeserializeOwned;

use crate::manifest;
use crate::seed::SeedPath;
use crate::table::{self, Frame, TableSpec};
use crate::ui::Ui;

mod execute;
pub mod fresh;
mod gc;
mod lock;
mod session;
mod snakefile;
mod summary;
mod tables;

pub use fresh::StaleReason;

pub use crate::table::MAX_INPUT_FILE;
pub use gc::Garbage;
pub use session::{LOCK_TIMEOUT, Session, Status};
pub use snakefile::{Filesystem, SnakefileOptions};
pub use summary::status_lines;
pub use tables::{ColumnInfo, TableInfo};

/// What the frame needs from any configuration type.
pub trait PipelineConfig: DeserializeOwned + Send + Sync {
    /// The one global seed every random draw derives from.
    fn seed(&self) -> u64;

    /// Checks what serde cannot (settings that depend on each other) and
    /// resolves relative paths, after parsing.
    fn finish(&mut self, _src: &crate::config::Source<'_>) -> Result<(), crate::config::ConfigError> {
        Ok(())
    }

    /// Into how many shard jobs `snakefile` splits each partition of
    /// `stage` (a shardable stage's; 1: none).
    fn shards(&self, _stage: &str) -> u32 {
        1
    }

    /// The columns a spec's placeholder column (`<features>`, say) stands
    /// for in every table of this study, for `tables`; `None` where they
    /// differ by partition (or the study has no such placeholder).
    fn placeholder_columns(&self, _placeholder: &str) -> Option<Vec<String>> {
        None
    }
}

/// How a stage's partitioning reads in help texts, `dag` and data/README.md:
/// `domain × oracle`, or `one partition` for a stage without keys.
pub fn keys_label(keys: &[&str]) -> String {
    if keys.is_empty() {
        "one partition".to_string()
    } else {
        keys.join(" × ")
    }
}

/// A partition: ordered `key=value` pairs, written as hive-style folders.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Partition(Vec<(String, String)>);

impl Partition {
    pub fn new(pairs: &[(&str, &str)]) -> Self {
        Partition(
            pairs
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect(),
        )
    }

    /// The partition of a stage that has no partition keys.
    pub fn root() -> Self {
        Partition(Vec::new())
    }

    /// `domain=catcher/oracle=strict`; empty for the root partition.
    pub fn path(&self) -> String {
        self.0
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join("/")
    }

    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.0.iter().map(|(k, _)| k.as_str())
    }

    /// The value of `key`. Stages only ask for their own keys, so a missing
    /// key is a programming error.
    pub fn get(&self, key: &str) -> &str {
        self.0
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
            .unwrap_or_else(|| panic!("partition {} has no key `{key}`", self.path()))
    }

    /// Whether the partition passes `-p key=value` filters: for every key
    /// it has among them, its value is one of that key's values (so
    /// `-p type=R-A -p type=C` selects both types). Keys it lacks do not
    /// restrict it.
    pub fn matches(&self, filters: &[(String, String)]) -> bool {
        self.0.iter().all(|(k, v)| {
            let mut given = filters.iter().filter(|(fk, _)| fk == k).peekable();
            given.peek().is_none() || given.any(|(_, fv)| fv == v)
        })
    }

    /// A new partition made of this one's values for `keys`, in that order.
    pub fn project(&self, keys: &[&str]) -> Partition {
        Partition(
            keys.iter()
                .map(|k| (k.to_string(), self.get(k).to_string()))
                .collect(),
        )
    }
}

impl std::fmt::Display for Partition {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.is_empty() {
            f.write_str("(all)")
        } else {
            f.write_str(&self.path())
        }
    }
}

/// One input of a stage partition.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Input {
    /// A pipeline table, as written by the partition of its producing stage.
    Table {
        table: &'static TableSpec,
        partition: Partition,
    },
    /// A file outside the pipeline (a user's Q table, say), hashed like any
    /// other input so that editing it reruns what depends on it.
    File(PathBuf),
}

/// One table a stage reads, and which of its partitions each partition of
/// the stage reads. Declared once, so the stage graph (`dag`,
/// `--downstream`, the graph checks) and each partition's inputs (what
/// freshness hashes, what [`Ctx::read`] allows) cannot drift apart.
pub struct Read<C> {
    pub table: &'static TableSpec,
    which: Which<C>,
}

enum Which<C> {
    Same,
    Keys(&'static [&'static str]),
    With(fn(&C, &Partition) -> Vec<Partition>),
}

impl<C> Read<C> {
    /// The reading partition's own partition of `table` (same keys).
    pub fn same(table: &'static TableSpec) -> Self {
        Read {
            table,
            which: Which::Same,
        }
    }

    /// The partition of `table` made of the reading partition's values for
    /// `keys`, in that order.
    pub fn keys(table: &'static TableSpec, keys: &'static [&'static str]) -> Self {
        Read {
            table,
            which: Which::Keys(keys),
        }
    }

    /// Any partitions of `table` (possibly none), from the configuration
    /// and the reading partition.
    pub fn with(table: &'static TableSpec, f: fn(&C, &Partition) -> Vec<Partition>) -> Self {
        Read {
            table,
            which: Which::With(f),
        }
    }

    /// The partitions of the table that `part` reads.
    pub fn partitions(&self, cfg: &C, part: &Partition) -> Vec<Partition> {
        match self.which {
            Which::Same => vec![part.clone()],
            Which::Keys(keys) => vec![part.project(keys)],
            Which::With(f) => f(cfg, part),
        }
    }
}

/// Where a file `out` would be written, resolved: its folder must exist
/// (the file need not).
pub fn out_target(out: &Path) -> anyhow::Result<PathBuf> {
    let folder = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let folder = folder
        .canonicalize()
        .with_context(|| format!("--out {}: its folder does not exist", out.display()))?;
    Ok(folder.join(out.file_name().context("--out: a file name")?))
}

/// Refuses an `--out` that exists and is not a regular file (a device, a
/// FIFO, a folder: the file is written by renaming a new one onto it), that
/// is the study's own config file or one of the files its stages read
/// (`inputs`), or that is inside the data folder `data` (the pipeline's
/// tables and records live there): writing there would destroy the study's
/// input or its tables.
pub fn check_out(out: &Path, data: &Path, config: &Path, inputs: &[PathBuf]) -> anyhow::Result<()> {
    if out
        .as_os_str()
        .to_string_lossy()
        .ends_with(std::path::is_separator)
    {
        bail!(
            "--out {}: names a folder (it ends in a path separator); expected a file's path",
            out.display()
        );
    }
    if let Ok(meta) = fs::metadata(out)
        && !meta.is_file()
    {
        bail!(
            "--out {}: exists and is not a regular file; give a new file's path",
            out.display()
        );
    }
    let target = out_target(out)?;
    let same = |p: &Path| p.canonicalize().is_ok_and(|c| c == target);
    if same(config) {
        bail!(
            "--out {}: is the study's config file {}; write it elsewhere",
            out.display(),
            config.display()
        );
    }
    if let Some(f) = inputs.iter().find(|f| same(f)) {
        bail!(
            "--out {}: is {}, a file the study reads; write it elsewhere",
            out.display(),
            f.display()
        );
    }
    if data.canonicalize().is_ok_and(|d| target.starts_with(d)) {
        bail!(
            "--out {}: is inside the data folder {}, which holds the pipeline's own tables; write it elsewhere",
            out.display(),
            data.display()
        );
    }
    Ok(())
}

/// Every input of a stage partition: its tables, in declaration order, then
/// its external files.
pub fn inputs_of<C>(stage: &dyn Stage<C>, cfg: &C, part: &Partition) -> Vec<Input> {
    let mut v: Vec<Input> = stage
        .reads()
        .iter()
        .flat_map(|r| {
            r.partitions(cfg, part).into_iter().map(|partition| Input::Table {
                table: r.table,
                partition,
            })
        })
        .collect();
    v.extend(stage.files(cfg, part).into_iter().map(Input::File));
    v
}

/// A stage of the pipeline. Implementations hold no state; everything they
/// compute is a function of the configuration and their input frames.
pub trait Stage<C>: Send + Sync {
    fn name(&self) -> &'static str;
    /// One line for `--help` and `dag`.
    fn about(&self) -> &'static str;
    /// Bump when the stage's code changes what it writes.
    fn version(&self) -> u32;
    /// The keys of this stage's partitions, in folder order.
    fn partition_keys(&self) -> &'static [&'static str];
    /// Tables of upstream stages this stage reads, and which partitions.
    fn reads(&self) -> Vec<Read<C>>;
    /// Tables this stage writes, one file per partition each, in this order.
    fn writes(&self) -> Vec<&'static TableSpec>;
    fn partitions(&self, cfg: &C) -> Vec<Partition>;
    /// This stage's own settings for one partition. Only what is returned
    /// here can make the partition stale, so return exactly what `run` uses.
    fn settings(&self, cfg: &C, part: &Partition) -> serde_json::Value;
    /// Files outside the pipeline that a partition reads (a user's Q
    /// table, say); none by default.
    fn files(&self, _cfg: &C, _part: &Partition) -> Vec<PathBuf> {
        Vec::new()
    }
    /// Whether a partition can run as shards (`--shard K/N`, then
    /// `--merge N`): the stage then computes, under [`Ctx::shard`], only
    /// shard K's share of its work, and its tables (fixed schemas, no other
    /// files) are the concatenation of its shards' tables in shard order.
    fn shardable(&self) -> bool {
        false
    }
    /// Whether the stage draws random numbers. If so, the global seed is part
    /// of its settings, so changing the seed reruns it (and only it).
    fn uses_seed(&self) -> bool {
        true
    }
    /// Whether the stage spreads one partition's work over all threads
    /// itself. Such a stage runs at most one partition per thread at a
    /// time, so that only that many partitions' data is in memory; the
    /// others run all their partitions at once.
    fn parallel_inside(&self) -> bool {
        false
    }
    /// Called once a run has ended this stage's partitions (however they
    /// ended), before the next stage starts: drops what the stage keeps
    /// from one partition to the next, so that later stages do not carry
    /// it in memory.
    fn done(&self, _cfg: &C) {}
    /// About how much work one partition is, in nanoseconds of one thread:
    /// it apportions the run's progress line among partitions (the ETA
    /// comes from the rate of the work done). [`DEFAULT_WORK`] unless the
    /// stage knows better.
    fn work(&self, _cfg: &C, _part: &Partition) -> u64 {
        DEFAULT_WORK
    }
    /// About how many bytes one partition holds at its peak while it runs,
    /// beyond [`BASE_MEMORY`]; 0 (the default) when that is small. The
    /// runner adds up the partitions in flight at once and refuses a run
    /// whose peak exceeds `--max-memory` before anything runs.
    fn memory(&self, _cfg: &C, _part: &Partition) -> u64 {
        0
    }
    /// What the stage writes besides its tables, for `--help` (e.g.
    /// "REPORT.md, figures as PNG and SVG"); empty when nothing.
    fn files_about(&self) -> &'static str {
        ""
    }
    /// The file of the partition's folder a user opens first (a report),
    /// if any: its path is printed after the partition ran.
    fn headline(&self) -> Option<&'static str> {
        None
    }
    /// Computes the partition's outputs: one frame per `writes()` table, and
    /// any other files (a report, figures) for the partition's folder.
    fn run(&self, ctx: &Ctx<'_, C>) -> anyhow::Result<Outputs>;
}

/// What a stage partition produces: its tables, and other files written to
/// `<data>/<stage>/<partition>/<name>` (recorded and checked like tables).
#[derive(Debug, Default)]
pub struct Outputs {
    /// The declared tables, in order: as rows, or already encoded.
    pub frames: Vec<crate::table::Table>,
    pub files: Vec<(String, Vec<u8>)>,
}

impl From<Vec<Frame>> for Outputs {
    fn from(frames: Vec<Frame>) -> Self {
        frames
            .into_iter()
            .map(crate::table::Table::from)
            .collect::<Vec<_>>()
            .into()
    }
}

impl From<Vec<crate::table::Table>> for Outputs {
    fn from(frames: Vec<crate::table::Table>) -> Self {
        Outputs {
            frames,
            files: Vec::new(),
        }
    }
}

/// The folder of a stage partition's non-table files.
pub fn files_dir(data: &Path, stage: &str, partition: &Partition) -> PathBuf {
    let mut p = data.join(stage);
    if !partition.0.is_empty() {
        p = p.join(partition.path());
    }
    p
}

/// What a running stage partition may use: its configuration, its declared
/// inputs, its seed and the user interface.
pub struct Ctx<'a, C> {
    pub cfg: &'a C,
    pub partition: &'a Partition,
    pub ui: &'a Ui,
    stage: &'static str,
    data: &'a Path,
    inputs: &'a [Input],
    progress: &'a Progress,
    /// Shard `(index, count)` when the run computes only that shard.
    shard: Option<(u32, u32)>,
}

/// A partition's share of the run's progress line: its work
/// ([`Stage::work`]), advanced as its cells finish and in full when it
/// ends.
pub(crate) struct Progress {
    line: indicatif::ProgressBar,
    work: u64,
    done: std::sync::atomic::AtomicU64,
}

impl Progress {
    pub(crate) fn new(line: indicatif::ProgressBar, work: u64) -> Self {
        Progress {
            line,
            work,
            done: std::sync::atomic::AtomicU64::new(0),
        }
    }

    fn advance(&self, by: u64) {
        use std::sync::atomic::Ordering::Relaxed;
        let before = self.done.fetch_add(by, Relaxed);
        self.line.inc(by.min(self.work.saturating_sub(before)));
    }

    /// Moves the line by whatever of the partition's work is left.
    pub(crate) fn finish(&self) {
        let left = self
            .work
            .saturating_sub(self.done.load(std::sync::atomic::Ordering::Relaxed));
        self.advance(left);
    }
}

/// `n` equal steps of a partition's work (its cells), for the progress
/// line; from [`Ctx::cells`].
pub struct Cells<'a> {
    progress: &'a Progress,
    step: u64,
}

impl Cells<'_> {
    /// One cell done.
    pub fn inc(&self) {
        self.progress.advance(self.step);
    }
}

impl<C: PipelineConfig> Ctx<'_, C> {
    /// The partition's work split into `n` cells, each moving the run's
    /// progress line as it finishes.
    pub fn cells(&self, n: usize) -> Cells<'_> {
        Cells {
            progress: self.progress,
            step: self.progress.work / (n.max(1) as u64),
        }
    }

    /// Reads one of the partition's declared input tables.
    pub fn read(&self, table: &'static TableSpec, partition: &Partition) -> anyhow::Result<Frame> {
        self.read_columns(table, partition, None)
    }

    /// Reads some columns (all with `None`) of a declared input table.
    pub fn read_columns(
        &self,
        table: &'static TableSpec,
        partition: &Partition,
        columns: Option<&[&str]>,
    ) -> anyhow::Result<Frame> {
        Ok(table::read_columns(
            &self.input_path(table, partition)?,
            table,
            columns,
        )?)
    }

    /// The file of a declared input table, for reading it a batch at a time
    /// ([`table::TableReader`]).
    pub fn input_path(&self, table: &'static TableSpec, partition: &Partition) -> anyhow::Result<PathBuf> {
        let declared = self.inputs.iter().any(|i| {
            matches!(i, Input::Table { table: t, partition: p } if t.name == table.name && p == partition)
        });
        if !declared {
            bail!(
                "stage `{}` read table `{}` partition {partition} without declaring it as an input",
                self.stage,
                table.name
            );
        }
        Ok(table_path(self.data, table, partition))
    }

    /// Where a table's file for one partition lives (for error messages).
    pub fn path_of(&self, table: &TableSpec, partition: &Partition) -> PathBuf {
        table_path(self.data, table, partition)
    }

    /// Reads a declared external input file: a regular file of at most
    /// [`MAX_INPUT_FILE`] bytes.
    pub fn read_file(&self, path: &Path) -> anyhow::Result<Vec<u8>> {
        if !self
            .inputs
            .iter()
            .any(|i| matches!(i, Input::File(p) if p == path))
        {
            bail!(
                "stage `{}` read {} without declaring it as an input",
                self.stage,
                path.display()
            );
        }
        Ok(crate::table::read_input_file(path)?)
    }

    /// `(index, count)` when this run computes only shard `index` of
    /// `count` of the partition ([`Stage::shardable`]).
    pub fn shard(&self) -> Option<(u32, u32)> {
        self.shard
    }

    /// The seed path of this stage partition: (global seed, stage, partition).
    pub fn seed(&self) -> SeedPath {
        SeedPath::new(self.cfg.seed())
            .with(self.stage)
            .with(&self.partition.path())
    }

    /// The global seed alone, for draws that several stages or partitions
    /// must share (a run's train/test split, say).
    pub fn global_seed(&self) -> SeedPath {
        SeedPath::new(self.cfg.seed())
    }
}

/// Where a table's file for one partition lives.
pub fn table_path(data: &Path, table: &TableSpec, partition: &Partition) -> PathBuf {
    let mut p = data.join(table.name);
    if !partition.0.is_empty() {
        p = p.join(partition.path());
    }
    p.join("part-0.parquet")
}

/// A partition's settings as its record holds them: the stage's own, and
/// the global seed when the stage draws random numbers.
pub(crate) fn recorded_settings<C: PipelineConfig>(
    stage: &dyn Stage<C>,
    cfg: &C,
    part: &Partition,
) -> serde_json::Value {
    let mut s = stage.settings(cfg, part);
    if stage.uses_seed() {
        match &mut s {
            serde_json::Value::Object(m) => {
                m.insert("seed".into(), cfg.seed().into());
            }
            other => *other = serde_json::json!({"seed": cfg.seed(), "stage": other.clone()}),
        }
    }
    s
}

/// Where a shard's table lives inside its folder
/// ([`manifest::shard_dir`]).
pub fn shard_table_path(shard_dir: &Path, table: &TableSpec) -> PathBuf {
    shard_dir.join("tables").join(format!("{}.parquet", table.name))
}

/// The commands of the frame itself; no stage may take their names.
pub const COMMANDS: [&str; 6] = ["run", "status", "dag", "gc", "tables", "snakefile"];

/// The stages of a study in data-flow order, checked for consistency.
pub struct Pipeline<C> {
    /// The program's name, as messages print it ("run `NAME fit` first").
    program: &'static str,
    stages: Vec<Box<dyn Stage<C>>>,
    /// The kind of study, written to `<data>/_manifest/study` by the first
    /// run so that another kind's run or `gc` in the same folder is refused
    /// (empty: no check).
    study: &'static str,
    /// `--data` when not given.
    default_data: &'static str,
    /// The settings that size the study, for the advice of a run over
    /// `--max-memory` (empty: none named).
    size_settings: &'static str,
}

impl<C: PipelineConfig> Pipeline<C> {
    /// Checks that names are unique and none is one of [`COMMANDS`], every
    /// table has one producer, and every table read is written by an
    /// earlier stage.
    pub fn new(program: &'static str, stages: Vec<Box<dyn Stage<C>>>) -> anyhow::Result<Self> {
        let mut producers: BTreeMap<&str, &str> = BTreeMap::new();
        let mut names = Vec::new();
        for s in &stages {
            if names.contains(&s.name()) || COMMANDS.contains(&s.name()) {
                bail!("stage name `{}` is taken", s.name());
            }
            for t in s.reads().iter().map(|r| r.table) {
                if !producers.contains_key(t.name) {
                    bail!(
                        "stage `{}` reads table `{}`, which no earlier stage writes",
                        s.name(),
                        t.name
                    );
                }
            }
            for t in s.writes() {
                if let Some(p) = producers.insert(t.name, s.name()) {
                    bail!("table `{}` is written by both `{p}` and `{}`", t.name, s.name());
                }
            }
            names.push(s.name());
        }
        // A stage's files and a table share `<data>/<name>/`: a folder must
        // belong to one stage, so that its partitions' folders hold only
        // their own outputs; `_manifest` holds the records.
        for s in &stages {
            if let Some(p) = producers.get(s.name())
                && *p != s.name()
            {
                bail!(
                    "stage `{}` has the name of table `{}`, which `{p}` writes",
                    s.name(),
                    s.name()
                );
            }
        }
        for reserved in [manifest::FOLDER, manifest::SHARDS] {
            if producers.contains_key(reserved) || names.contains(&reserved) {
                bail!("`{reserved}` is the name of the tool's own folder: no stage or table may take it");
            }
        }
        Ok(Pipeline {
            program,
            stages,
            study: "",
            default_data: "data",
            size_settings: "",
        })
    }

    /// Names the kind of study (see [`Pipeline::study`]) and the data folder
    /// used when `--data` is not given.
    pub fn with_study(mut self, study: &'static str, default_data: &'static str) -> Self {
        self.study = study;
        self.default_data = default_data;
        self
    }

    /// Names the settings that size the study (`split.runs, collect.budgets`),
    /// which a run over `--max-memory` advises shrinking.
    pub fn with_size_settings(mut self, settings: &'static str) -> Self {
        self.size_settings = settings;
        self
    }

    pub fn program(&self) -> &'static str {
        self.program
    }

    /// Every partition's status for the study `cfg` under `data` (for the
    /// commands that read stage outputs directly, like `predict`).
    pub fn status_of(&self, cfg: &C, data: &Path, ui: &crate::ui::Ui) -> Vec<Status> {
        Session {
            pipeline: self,
            cfg,
            data: data.to_path_buf(),
            ui,
            lock_timeout: LOCK_TIMEOUT,
        }
        .status()
    }

    /// The kind of study; a data folder holds one kind's tables.
    pub fn study(&self) -> &'static str {
        self.study
    }

    pub fn default_data(&self) -> &'static str {
        self.default_data
    }

    pub fn stages(&self) -> &[Box<dyn Stage<C>>] {
        &self.stages
    }

    /// Every file outside the pipeline that some partition of `cfg` reads
    /// (a user's Q table, a feedback log), each once, in stage order.
    pub fn external_files(&self, cfg: &C) -> Vec<PathBuf> {
        let mut files: Vec<PathBuf> = Vec::new();
        for stage in &self.stages {
            for part in stage.partitions(cfg) {
                for f in stage.files(cfg, &part) {
                    if !files.contains(&f) {
                        files.push(f);
                    }
                }
            }
        }
        files
    }

    /// The names of the tables stage `i` reads, in declaration order.
    pub fn read_tables(&self, i: usize) -> Vec<&'static TableSpec> {
        self.stages[i].reads().iter().map(|r| r.table).collect()
    }

    pub fn index(&self, name: &str) -> Option<usize> {
        self.stages.iter().position(|s| s.name() == name)
    }

    /// The stage that writes `table`.
    pub fn producer(&self, table: &TableSpec) -> usize {
        self.stages
            .iter()
            .position(|s| s.writes().iter().any(|t| t.name == table.name))
            .expect("checked in Pipeline::new")
    }

    /// Stage `i` and every stage that depends on it, directly or not.
    pub fn downstream(&self, i: usize) -> Vec<usize> {
        let mut set = vec![i];
        for j in i + 1..self.stages.len() {
            let reads_from_set = self
                .read_tables(j)
                .iter()
                .any(|t| set.contains(&self.producer(t)));
            if reads_from_set {
                set.push(j);
            }
        }
        set
    }

    /// The stage graph as Mermaid (`mermaid`) or Graphviz (`dot`).
    pub fn dag(&self, format: DagFormat) -> String {
        let mut edges: BTreeMap<(usize, usize), Vec<&str>> = BTreeMap::new();
        for j in 0..self.stages.len() {
            for t in self.read_tables(j) {
                edges.entry((self.producer(t), j)).or_default().push(t.name);
            }
        }
        let keys = |s: &dyn Stage<C>| keys_label(s.partition_keys());
        let mut out = String::new();
        match format {
            DagFormat::Mermaid => {
                out.push_str("flowchart LR\n");
                for s in &self.stages {
                    out.push_str(&format!(
                        "  {}[\"{}<br/><small>{}</small>\"]\n",
                        s.name(),
                        s.name(),
                        keys(s.as_ref())
                    ));
                }
                for ((a, b), tables) in &edges {
                    out.push_str(&format!(
                        "  {} -->|{}| {}\n",
                        self.stages[*a].name(),
                        tables.join(", "),
                        self.stages[*b].name()
                    ));
                }
            }
            DagFormat::Dot => {
                out.push_str(&format!("digraph {} {{\n  rankdir=LR;\n", self.program));
                for s in &self.stages {
                    out.push_str(&format!(
                        "  \"{}\" [shape=box, label=\"{}\\n{}\"];\n",
                        s.name(),
                        s.name(),
                        keys(s.as_ref())
                    ));
                }
                for ((a, b), tables) in &edges {
                    out.push_str(&format!(
                        "  \"{}\" -> \"{}\" [label=\"{}\"];\n",
                        self.stages[*a].name(),
                        self.stages[*b].name(),
                        tables.join(", ")
                    ));
                }
                out.push_str("}\n");
            }
        }
        out
    }
}

/// The formats of [`Pipeline::dag`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DagFormat {
    Mermaid,
    Dot,
}

/// A sharded run of one stage's partitions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShardMode {
    /// Compute shard `index` of `count` into `_shards/`.
    Run { index: u32, count: u32 },
    /// Concatenate the `count` shards into the partition's tables.
    Merge { count: u32 },
}

/// Which partitions a run covers.
#[derive(Clone, Debug, Default)]
pub struct Selection {
    /// Run only this stage (and, with `downstream`, what depends on it).
    pub stage: Option<String>,
    pub downstream: bool,
    /// `key=value` filters; a partition without the key is not filtered.
    pub filters: Vec<(String, String)>,
    /// Rerun selected partitions even when fresh.
    pub force: bool,
    /// With a stage: run only the selected stages, and refuse (with
    /// [`UpstreamStale`]) when a partition they read from is stale, rather
    /// than running it first.
    pub single: bool,
    /// With `single`: the data folder holds only what the selection reads
    /// (a cluster job without a shared filesystem, its inputs downloaded),
    /// so a partition read from is judged by its record, its settings and
    /// its tables, and the inputs it read itself are not looked for (the
    /// scheduler ran it, against them, first).
    pub isolated: bool,
    /// Run shard K of N of each selected partition, or merge its N shards
    /// (the selected stage must be [`Stage::shardable`]; implies `single`).
    pub shard: Option<ShardMode>,
    /// When a partition fails, go on with every partition that does not read
    /// it (directly or through others), as `make -k` does, and fail at the
    /// end naming each failure and what was left out because of it.
    pub keep_going: bool,
    /// Refuse to start (with the estimate) when the run's peak memory, by
    /// the stages' own estimates ([`Stage::memory`]), would exceed this
    /// many bytes; `None` checks nothing.
    pub max_memory: Option<u64>,
}

/// The largest memory estimate of a run: the stage whose partitions in
/// flight at once (one per thread) need the most, with the process's base.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Peak {
    pub bytes: u64,
    pub stage: String,
    /// How many partitions run at once, and the largest one's estimate.
    pub at_once: usize,
    pub largest: u64,
}

/// The work of a partition whose stage gives none (0.1 s).
pub const DEFAULT_WORK: u64 = 100_000_000;

/// What the process itself holds whatever runs: code, the configuration,
/// the thread pool (measured at 9–12 MB on the study's small stages), the
/// report's drawing (30 MB for the quick study's report alone), and what
/// the allocator keeps of earlier stages (the quick study's whole run
/// peaks at 41 MiB, its largest stage alone at 29 MiB).
pub const BASE_MEMORY: u64 = 48 << 20;

/// A byte count for people: "1.4 GiB", "310 MiB", "12 KiB".
pub fn human_bytes(b: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = b as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{b} B")
    } else if v < 10.0 {
        format!("{v:.1} {}", UNITS[u])
    } else {
        format!("{v:.0} {}", UNITS[u])
    }
}

/// A `--single` run refused: the stale partitions the selection reads from
/// (`stage partition`), which would make its results stale on arrival.
#[derive(Debug, thiserror::Error)]
pub struct UpstreamStale(pub Vec<String>);

impl fmt::Display for UpstreamStale {
    /// The count, and the first ten partitions.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} the selection reads from {} stale; run {} first (drop --single, or use `run`):",
            crate::ui::count(self.0.len(), "partition"),
            if self.0.len() == 1 { "is" } else { "are" },
            if self.0.len() == 1 { "it" } else { "them" }
        )?;
        for p in self.0.iter().take(10) {
            write!(f, "\n  {p}")?;
        }
        if self.0.len() > 10 {
            write!(f, "\n  … and {} more (`status` says why)", self.0.len() - 10)?;
        }
        Ok(())
    }
}

/// What a run did.
#[derive(Clone, Debug, Default)]
pub struct Summary {
    pub ran: Vec<(String, String)>,
    pub fresh: usize,
}

#[cfg(test)]
mod progress_tests {
    use super::*;

    #[test]
    fn a_partition_moves_the_run_line_by_exactly_its_work() {
        let line =
            indicatif::ProgressBar::with_draw_target(Some(1000), indicatif::ProgressDrawTarget::hidden());
        let p = Progress::new(line.clone(), 100);
        let cells = Cells {
            progress: &p,
            step: p.work / 3,
        };
        for _ in 0..3 {
            cells.inc();
        }
        assert_eq!(line.position(), 99);
        p.finish();
        assert_eq!(line.position(), 100);
        // A stage that reports more cells than it said never overshoots.
        cells.inc();
        p.finish();
        assert_eq!(line.position(), 100);
        // A partition that did not run (fresh) counts nothing.
        Progress::new(line.clone(), 0).finish();
        assert_eq!(line.position(), 100);
    }
}
