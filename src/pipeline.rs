//! The stage frame: what a stage declares, and the runner that decides which
//! partitions are stale, runs them in data-flow order and records them.
//!
//! A [`Stage`] names itself, its partition keys, the tables it reads and
//! writes, its logic version, and its own slice of the configuration; its
//! `run` turns input frames into output frames. The [`Session`] does all the
//! disk work around it: locking a partition (an OS file lock, so two
//! processes never run the same partition and a killed one leaves no lock
//! held), checking freshness against the manifest, writing outputs
//! atomically, then committing the record. It knows nothing about the study
//! itself; the study's stages live in `crate::study`.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use rayon::prelude::*;
use serde::de::DeserializeOwned;

use crate::manifest::{self, FileEntry, Loaded, Record};
use crate::seed::SeedPath;
use crate::table::{self, Frame, TableSpec};
use crate::ui::Ui;

/// What the frame needs from any configuration type.
pub trait PipelineConfig: DeserializeOwned + Send + Sync {
    /// The one global seed every random draw derives from.
    fn seed(&self) -> u64;

    /// Checks what serde cannot (settings that depend on each other) and
    /// resolves relative paths, after parsing.
    fn finish(&mut self, _src: &crate::config::Source<'_>) -> Result<(), crate::config::ConfigError> {
        Ok(())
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

    /// True when every filter whose key this partition has agrees with it.
    pub fn matches(&self, filters: &[(String, String)]) -> bool {
        filters
            .iter()
            .all(|(fk, fv)| self.0.iter().find(|(k, _)| k == fk).is_none_or(|(_, v)| v == fv))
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
    /// Tables of upstream stages this stage reads.
    fn reads(&self) -> Vec<&'static TableSpec>;
    /// Tables this stage writes, one file per partition each, in this order.
    fn writes(&self) -> Vec<&'static TableSpec>;
    fn partitions(&self, cfg: &C) -> Vec<Partition>;
    /// This stage's own settings for one partition. Only what is returned
    /// here can make the partition stale, so return exactly what `run` uses.
    fn settings(&self, cfg: &C, part: &Partition) -> serde_json::Value;
    fn inputs(&self, cfg: &C, part: &Partition) -> Vec<Input>;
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
    /// Computes the partition's outputs: one frame per `writes()` table, and
    /// any other files (a report, figures) for the partition's folder.
    fn run(&self, ctx: &Ctx<'_, C>) -> anyhow::Result<Outputs>;
}

/// What a stage partition produces: its tables, and other files written to
/// `<data>/<stage>/<partition>/<name>` (recorded and checked like tables).
#[derive(Debug, Default)]
pub struct Outputs {
    pub frames: Vec<Frame>,
    pub files: Vec<(String, Vec<u8>)>,
}

impl From<Vec<Frame>> for Outputs {
    fn from(frames: Vec<Frame>) -> Self {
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
}

impl<C: PipelineConfig> Ctx<'_, C> {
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
        Ok(table::read_columns(
            &table_path(self.data, table, partition),
            table,
            columns,
        )?)
    }

    /// Where a table's file for one partition lives (for error messages).
    pub fn path_of(&self, table: &TableSpec, partition: &Partition) -> PathBuf {
        table_path(self.data, table, partition)
    }

    /// Reads a declared external input file.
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
        fs::read(path).with_context(|| format!("cannot read {}", path.display()))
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

/// The stages of a study in data-flow order, checked for consistency.
pub struct Pipeline<C> {
    stages: Vec<Box<dyn Stage<C>>>,
}

impl<C: PipelineConfig> Pipeline<C> {
    /// Checks that names are unique, every table has one producer, and every
    /// table read is written by an earlier stage.
    pub fn new(stages: Vec<Box<dyn Stage<C>>>) -> anyhow::Result<Self> {
        let mut producers: BTreeMap<&str, &str> = BTreeMap::new();
        let mut names = Vec::new();
        for s in &stages {
            if names.contains(&s.name()) || ["run", "status", "dag", "predict"].contains(&s.name()) {
                bail!("stage name `{}` is taken", s.name());
            }
            for t in s.reads() {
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
        Ok(Pipeline { stages })
    }

    pub fn stages(&self) -> &[Box<dyn Stage<C>>] {
        &self.stages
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
            let reads_from_set = self.stages[j]
                .reads()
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
        for (j, s) in self.stages.iter().enumerate() {
            for t in s.reads() {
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
                out.push_str("digraph blindspots {\n  rankdir=LR;\n");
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

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DagFormat {
    Mermaid,
    Dot,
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
}

/// The freshness of one partition and, when stale, why.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Status {
    pub stage: String,
    pub partition: String,
    pub fresh: bool,
    pub reasons: Vec<String>,
}

/// What a run did.
#[derive(Clone, Debug, Default)]
pub struct Summary {
    pub ran: Vec<(String, String)>,
    pub fresh: usize,
}

enum Check {
    Fresh(Record, bool),
    Stale(Vec<String>),
}

/// A pipeline bound to one configuration and one data folder.
pub struct Session<'a, C> {
    pub pipeline: &'a Pipeline<C>,
    pub cfg: &'a C,
    pub data: PathBuf,
    pub ui: &'a Ui,
}

impl<C: PipelineConfig> Session<'_, C> {
    /// A stage's settings for one partition, with the global seed added for
    /// stages that draw random numbers.
    fn settings(&self, stage: &dyn Stage<C>, part: &Partition) -> serde_json::Value {
        let mut s = stage.settings(self.cfg, part);
        if stage.uses_seed() {
            match &mut s {
                serde_json::Value::Object(m) => {
                    m.insert("seed".into(), self.cfg.seed().into());
                }
                other => *other = serde_json::json!({"seed": self.cfg.seed(), "stage": other.clone()}),
            }
        }
        s
    }

    fn stage_partitions(&self, i: usize) -> Vec<Partition> {
        self.pipeline.stages[i].partitions(self.cfg)
    }

    fn output_paths(&self, stage: &dyn Stage<C>, part: &Partition) -> Vec<(String, PathBuf)> {
        stage
            .writes()
            .iter()
            .map(|t| {
                let p = table_path(&self.data, t, part);
                (self.relative(&p), p)
            })
            .collect()
    }

    fn relative(&self, p: &Path) -> String {
        p.strip_prefix(&self.data)
            .unwrap_or(p)
            .to_string_lossy()
            .into_owned()
    }

    fn input_paths(&self, inputs: &[Input]) -> Vec<(String, PathBuf)> {
        inputs
            .iter()
            .map(|i| match i {
                Input::Table { table, partition } => {
                    let p = table_path(&self.data, table, partition);
                    (self.relative(&p), p)
                }
                Input::File(p) => (p.to_string_lossy().into_owned(), p.clone()),
            })
            .collect()
    }

    /// Compares a partition's record with its current settings, inputs and
    /// outputs. Reads file content only where a stat changed.
    fn check(&self, stage: &dyn Stage<C>, part: &Partition) -> Check {
        let path = part.path();
        let record = match manifest::load(&self.data, stage.name(), &path) {
            Loaded::Missing => return Check::Stale(vec!["never run".into()]),
            Loaded::Corrupt(why) => {
                return Check::Stale(vec![format!("manifest record damaged: {why}")]);
            }
            Loaded::Found(r) => r,
        };
        let mut reasons = Vec::new();
        if record.version != stage.version() {
            reasons.push(format!(
                "logic version changed (v{} -> v{})",
                record.version,
                stage.version()
            ));
        }
        let settings = self.settings(stage, part);
        let changed = manifest::changed_settings(&record.settings, &settings);
        if !changed.is_empty() {
            reasons.push(format!("settings changed: {}", changed.join(", ")));
        }
        let mut restat = false;
        let inputs = self.input_paths(&stage.inputs(self.cfg, part));
        let mut recorded: BTreeMap<&str, &FileEntry> =
            record.inputs.iter().map(|e| (e.path.as_str(), e)).collect();
        for (name, p) in &inputs {
            let known = recorded.remove(name.as_str());
            match (manifest::current_hash(p, known), known) {
                (None, _) => reasons.push(format!("input {name} missing")),
                (Some(_), None) => reasons.push(format!("new input {name}")),
                (Some((h, st)), Some(k)) => {
                    if h != k.hash {
                        reasons.push(format!("input {name} changed"));
                    } else if st != k.stat {
                        restat = true;
                    }
                }
            }
        }
        for name in recorded.keys() {
            reasons.push(format!("input {name} no longer used"));
        }
        let outs: BTreeMap<&str, &FileEntry> = record.outputs.iter().map(|e| (e.path.as_str(), e)).collect();
        let tables = self.output_paths(stage, part);
        // Files beyond the declared tables are whatever the last run wrote.
        let files: Vec<(String, PathBuf)> = record
            .outputs
            .iter()
            .filter(|e| !tables.iter().any(|(n, _)| *n == e.path))
            .map(|e| (e.path.clone(), self.data.join(&e.path)))
            .collect();
        for (name, p) in tables.into_iter().chain(files) {
            let known = outs.get(name.as_str()).copied();
            match (manifest::current_hash(&p, known), known) {
                (None, _) => reasons.push(format!("output {name} missing")),
                (Some(_), None) => reasons.push(format!("output {name} not recorded")),
                (Some((h, st)), Some(k)) => {
                    if h != k.hash {
                        reasons.push(format!("output {name} altered since it was written"));
                    } else if st != k.stat {
                        restat = true;
                    }
                }
            }
        }
        if reasons.is_empty() {
            Check::Fresh(record, restat)
        } else {
            Check::Stale(reasons)
        }
    }

    /// Every partition's freshness, in data-flow order. A partition whose
    /// input comes from a stale partition is stale too.
    pub fn status(&self) -> Vec<Status> {
        let mut stale: BTreeMap<(usize, Partition), ()> = BTreeMap::new();
        let mut out = Vec::new();
        for (i, stage) in self.pipeline.stages.iter().enumerate() {
            for part in self.stage_partitions(i) {
                let mut reasons = match self.check(stage.as_ref(), &part) {
                    Check::Fresh(..) => Vec::new(),
                    Check::Stale(r) => r,
                };
                for input in stage.inputs(self.cfg, &part) {
                    if let Input::Table { table, partition } = input {
                        let j = self.pipeline.producer(table);
                        if stale.contains_key(&(j, partition.clone())) {
                            let why =
                                format!("upstream {} {partition} is stale", self.pipeline.stages[j].name());
                            if !reasons.contains(&why) {
                                reasons.push(why);
                            }
                        }
                    }
                }
                if !reasons.is_empty() {
                    stale.insert((i, part.clone()), ());
                }
                out.push(Status {
                    stage: stage.name().to_string(),
                    partition: part.path(),
                    fresh: reasons.is_empty(),
                    reasons,
                });
            }
        }
        out
    }

    /// Runs the selected stale partitions in data-flow order.
    pub fn run(&self, sel: &Selection) -> anyhow::Result<Summary> {
        let stages: Vec<usize> = match &sel.stage {
            None => (0..self.pipeline.stages.len()).collect(),
            Some(name) => {
                let i = self.pipeline.index(name).with_context(|| {
                    format!(
                        "no stage named `{name}`; stages are: {}",
                        self.pipeline
                            .stages
                            .iter()
                            .map(|s| s.name())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )
                })?;
                if sel.downstream {
                    self.pipeline.downstream(i)
                } else {
                    vec![i]
                }
            }
        };
        let mut plan = Vec::new();
        for &i in &stages {
            for p in self.stage_partitions(i) {
                let safe = p.0.iter().all(|(k, v)| {
                    [k, v].iter().all(|x| {
                        !x.is_empty()
                            && *x != ".."
                            && x.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
                    })
                });
                if !safe {
                    bail!("partition {p}: keys and values may hold only letters, digits, - _ and .");
                }
            }
            let parts: Vec<Partition> = self
                .stage_partitions(i)
                .into_iter()
                .filter(|p| p.matches(&sel.filters))
                .collect();
            plan.push((i, parts));
        }
        self.check_filters(&stages, &plan, &sel.filters)?;
        let mut summary = Summary::default();
        for (i, parts) in plan {
            let stage = self.pipeline.stages[i].as_ref();
            // A stage's partitions depend only on upstream stages, so they may
            // run at once; results are taken in partition order, and each
            // partition's tables depend on nothing but its own inputs.
            let run = |part: &Partition| self.run_partition(stage, part, sel.force);
            let results: Vec<anyhow::Result<bool>> = if stage.parallel_inside() {
                // At most one partition per thread in flight (a stage's
                // serial part, its frames and encoding, still overlaps).
                parts
                    .chunks(rayon::current_num_threads().max(1))
                    .flat_map(|chunk| chunk.par_iter().map(run).collect::<Vec<_>>())
                    .collect()
            } else {
                parts.par_iter().map(run).collect()
            };
            for (part, ran) in parts.iter().zip(results) {
                if ran? {
                    summary.ran.push((stage.name().to_string(), part.to_string()));
                } else {
                    summary.fresh += 1;
                }
            }
        }
        Ok(summary)
    }

    fn check_filters(
        &self,
        stages: &[usize],
        plan: &[(usize, Vec<Partition>)],
        filters: &[(String, String)],
    ) -> anyhow::Result<()> {
        for (key, value) in filters {
            let having: Vec<usize> = stages
                .iter()
                .copied()
                .filter(|&i| self.pipeline.stages[i].partition_keys().contains(&key.as_str()))
                .collect();
            if having.is_empty() {
                let keys: Vec<&str> = stages
                    .iter()
                    .flat_map(|&i| self.pipeline.stages[i].partition_keys().iter().copied())
                    .collect();
                bail!(
                    "--partition {key}={value}: no selected stage has the key `{key}` (keys: {})",
                    if keys.is_empty() {
                        "none".into()
                    } else {
                        keys.join(", ")
                    }
                );
            }
            let matched = plan
                .iter()
                .any(|(i, parts)| having.contains(i) && !parts.is_empty());
            if !matched {
                let mut values: Vec<String> = having
                    .iter()
                    .flat_map(|&i| self.stage_partitions(i))
                    .filter_map(|p| p.0.into_iter().find(|(k, _)| k == key).map(|(_, v)| v))
                    .collect();
                values.sort();
                values.dedup();
                bail!(
                    "--partition {key}={value}: no partition matches; `{key}` takes: {}",
                    values.join(", ")
                );
            }
        }
        Ok(())
    }

    /// Runs one partition if it is stale (or `force`). Returns whether it ran.
    fn run_partition(&self, stage: &dyn Stage<C>, part: &Partition, force: bool) -> anyhow::Result<bool> {
        let label = format!("{} {part}", stage.name());
        let dir = manifest::record_dir(&self.data, stage.name(), &part.path());
        fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let lock_path = dir.join("lock");
        let lock = fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&lock_path)
            .with_context(|| format!("cannot open lock {}", lock_path.display()))?;
        match lock.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => {
                self.ui.info(&format!(
                    "waiting for {label}: another blindspots process is running it"
                ));
                lock.lock()
                    .with_context(|| format!("cannot lock {}", lock_path.display()))?;
            }
            Err(fs::TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("cannot lock {}", lock_path.display()));
            }
        }
        // Under the lock nobody else writes this partition, so any temporary
        // file in its folders was left by a killed process.
        table::remove_stale_temporaries(&dir);
        table::remove_stale_temporaries(&files_dir(&self.data, stage.name(), part));
        for (_, p) in self.output_paths(stage, part) {
            if let Some(parent) = p.parent() {
                table::remove_stale_temporaries(parent);
            }
        }
        // Checked under the lock: another process may have just run it.
        if !force {
            match self.check(stage, part) {
                Check::Fresh(record, restat) => {
                    if restat {
                        self.refresh_stats(stage, part, record);
                    }
                    self.ui.detail(&format!("fresh  {label}"));
                    return Ok(false);
                }
                Check::Stale(reasons) => {
                    self.ui.detail(&format!("stale  {label}: {}", reasons.join("; ")));
                }
            }
        }
        let started = Instant::now();
        let inputs = stage.inputs(self.cfg, part);
        let previous = match manifest::load(&self.data, stage.name(), &part.path()) {
            Loaded::Found(r) => Some(r),
            _ => None,
        };
        let mut input_entries = Vec::new();
        for (name, p) in self.input_paths(&inputs) {
            let known = previous
                .as_ref()
                .and_then(|r| r.inputs.iter().find(|e| e.path == name));
            let Some((hash, stat)) = manifest::current_hash(&p, known) else {
                let hint = match inputs.iter().find(|i| match i {
                    Input::Table { table, partition } => table_path(&self.data, table, partition) == p,
                    Input::File(f) => f == &p,
                }) {
                    Some(Input::Table { table, .. }) => format!(
                        "; run `blindspots {}` first",
                        self.pipeline.stages[self.pipeline.producer(table)].name()
                    ),
                    _ => String::new(),
                };
                bail!("{label}: input {} is missing{hint}", p.display());
            };
            input_entries.push(FileEntry {
                path: name,
                hash,
                stat,
            });
        }
        let ctx = Ctx {
            cfg: self.cfg,
            partition: part,
            ui: self.ui,
            stage: stage.name(),
            data: &self.data,
            inputs: &inputs,
        };
        // A panic in a stage is a bug, but it must not take the process down
        // half-way: it becomes this partition's error, and nothing of the
        // partition is written.
        let outputs = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| stage.run(&ctx)))
            .unwrap_or_else(|payload| {
                let msg = payload
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "unknown panic".into());
                Err(anyhow::anyhow!("internal error (a bug in blindspots): {msg}"))
            })
            .with_context(|| format!("{label} failed"))?;
        let Outputs { frames, files } = outputs;
        if frames.len() != stage.writes().len()
            || frames
                .iter()
                .zip(stage.writes())
                .any(|(f, t)| f.spec.name != t.name)
        {
            bail!("{label}: stage returned tables that differ from those it declares");
        }
        let mut output_entries = Vec::new();
        for ((name, p), frame) in self.output_paths(stage, part).into_iter().zip(&frames) {
            let bytes = table::encode(frame);
            table::write_atomic(&p, &bytes).with_context(|| format!("cannot write {}", p.display()))?;
            let stat = manifest::Stat::of(&p).with_context(|| format!("cannot stat {}", p.display()))?;
            output_entries.push(FileEntry {
                path: name,
                hash: manifest::hash_bytes(&bytes),
                stat,
            });
        }
        let dir_files = files_dir(&self.data, stage.name(), part);
        for (name, bytes) in &files {
            let plain = !name.is_empty()
                && !name.starts_with('.')
                && name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c));
            if !plain {
                bail!("{label}: output file name `{name}` is not a plain file name");
            }
            let p = dir_files.join(name);
            table::write_atomic(&p, bytes).with_context(|| format!("cannot write {}", p.display()))?;
            let stat = manifest::Stat::of(&p).with_context(|| format!("cannot stat {}", p.display()))?;
            output_entries.push(FileEntry {
                path: self.relative(&p),
                hash: manifest::hash_bytes(bytes),
                stat,
            });
        }
        // Files the previous run wrote and this one did not are removed, so
        // the folder shows exactly this run's outputs.
        if let Some(prev) = &previous {
            for e in &prev.outputs {
                if !output_entries.iter().any(|o| o.path == e.path) {
                    let _ = fs::remove_file(self.data.join(&e.path));
                }
            }
        }
        let record = Record {
            format: manifest::FORMAT,
            stage: stage.name().to_string(),
            partition: part.path(),
            version: stage.version(),
            settings: self.settings(stage, part),
            inputs: input_entries,
            outputs: output_entries,
        };
        manifest::store(&self.data, &record)
            .with_context(|| format!("cannot write the manifest record of {label}"))?;
        self.ui.info(&format!(
            "ran    {label} ({:.2} s)",
            started.elapsed().as_secs_f64()
        ));
        Ok(true)
    }

    /// Records new stats for files whose content was rehashed and found
    /// unchanged (after `touch`, say), so the next check reads nothing.
    fn refresh_stats(&self, stage: &dyn Stage<C>, part: &Partition, mut record: Record) {
        let mut paths: BTreeMap<String, PathBuf> = self
            .input_paths(&stage.inputs(self.cfg, part))
            .into_iter()
            .collect();
        paths.extend(self.output_paths(stage, part));
        for e in record.inputs.iter_mut().chain(record.outputs.iter_mut()) {
            if let Some(p) = paths.get(&e.path)
                && let Some((h, st)) = manifest::current_hash(p, Some(e))
                && h == e.hash
            {
                e.stat = st;
            }
        }
        // Best effort: a failed refresh only costs a rehash next time.
        let _ = manifest::store(&self.data, &record);
    }
}
