//! A pipeline bound to one configuration and one data folder: the plan
//! (which stages and partitions, in data-flow order), `status`, and the run
//! of each stale partition (lock, freshness, execute, commit).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use rayon::prelude::*;

use crate::manifest::{self, FileEntry, Loaded, Record};
use crate::table;
use crate::ui::Ui;

use super::execute::{self, Destination};
use super::fresh::{self, Check, Expected, StaleReason};
use super::{
    BASE_MEMORY, Ctx, Input, Outputs, Partition, Peak, Pipeline, PipelineConfig, Progress, Selection,
    ShardMode, Stage, Summary, UpstreamStale, files_dir, human_bytes, inputs_of, lock, table_path,
};

/// The freshness of one partition and, when stale, why.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Status {
    pub stage: String,
    pub partition: String,
    pub fresh: bool,
    pub reasons: Vec<StaleReason>,
}

impl Status {
    /// The reasons as one line of text, `; ` between them.
    pub fn why(&self) -> String {
        let text: Vec<String> = self.reasons.iter().map(ToString::to_string).collect();
        text.join("; ")
    }
}

/// A pipeline bound to one configuration and one data folder.
pub struct Session<'a, C> {
    pub pipeline: &'a Pipeline<C>,
    pub cfg: &'a C,
    pub data: PathBuf,
    pub ui: &'a Ui,
    /// How long to wait for a partition another process is running.
    pub lock_timeout: std::time::Duration,
}

/// The default of `--lock-timeout`: longer than any one partition takes.
pub const LOCK_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(3600);

impl<C: PipelineConfig> Session<'_, C> {
    /// A stage's settings for one partition, with the global seed added for
    /// stages that draw random numbers.
    fn settings(&self, stage: &dyn Stage<C>, part: &Partition) -> serde_json::Value {
        super::recorded_settings(stage, self.cfg, part)
    }

    fn stage_partitions(&self, i: usize) -> Vec<Partition> {
        self.pipeline.stages[i].partitions(self.cfg)
    }

    fn relative(&self, p: &Path) -> String {
        p.strip_prefix(&self.data)
            .unwrap_or(p)
            .to_string_lossy()
            .into_owned()
    }

    /// The declared output tables: (name in the record, path).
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

    /// The inputs: (name in the record, path).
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

    /// Removes the temporary files in a partition's folders. Only under its
    /// lock: then nobody else writes the partition, so they were left by a
    /// killed process.
    fn remove_temporaries(&self, stage: &dyn Stage<C>, part: &Partition) {
        for f in self.write_folders(stage, part) {
            table::remove_stale_temporaries(&f);
        }
    }

    /// The folders a partition writes to: its record's, its files', and
    /// each output table's.
    fn write_folders(&self, stage: &dyn Stage<C>, part: &Partition) -> Vec<PathBuf> {
        let mut folders = vec![
            manifest::record_dir(&self.data, stage.name(), &part.path()),
            files_dir(&self.data, stage.name(), part),
        ];
        folders.extend(
            self.output_paths(stage, part)
                .into_iter()
                .filter_map(|(_, p)| p.parent().map(Path::to_path_buf)),
        );
        folders
    }

    /// Checks a partition against its record; `inputs` are its inputs (from
    /// [`inputs_of`], computed once by the caller).
    fn check(&self, stage: &dyn Stage<C>, part: &Partition, inputs: &[Input]) -> Check {
        let settings = self.settings(stage, part);
        let inputs = self.input_paths(inputs);
        let tables = self.output_paths(stage, part);
        let files_dir = files_dir(&self.data, stage.name(), part);
        let now = Expected {
            version: stage.version(),
            settings: &settings,
            inputs: &inputs,
            tables: &tables,
            files_dir: &files_dir,
            data: &self.data,
        };
        fresh::check(manifest::load(&self.data, stage.name(), &part.path()), &now)
    }

    /// Every partition's freshness, in data-flow order. A partition whose
    /// input comes from a stale partition is stale too.
    pub fn status(&self) -> Vec<Status> {
        let mut stale: BTreeSet<(usize, Partition)> = BTreeSet::new();
        let mut out = Vec::new();
        let root = self.data.canonicalize().ok();
        for (i, stage) in self.pipeline.stages.iter().enumerate() {
            for part in self.stage_partitions(i) {
                let inputs = inputs_of(stage.as_ref(), self.cfg, &part);
                let mut reasons = match self.check(stage.as_ref(), &part, &inputs) {
                    Check::Fresh(..) => Vec::new(),
                    Check::Stale(mut r) => {
                        let dir = manifest::record_dir(&self.data, stage.name(), &part.path());
                        if let Some(who) = lock::running(&dir) {
                            r.push(StaleReason::Running(who));
                        }
                        r
                    }
                };
                // `run` refuses a partition whose folders lead out of the
                // data folder, so it is not fresh, whatever its record says.
                if let Some(root) = &root {
                    for f in self.write_folders(stage.as_ref(), &part) {
                        if let Ok(Some(out)) = execute::outside_data(&self.data, root, &f) {
                            let why = StaleReason::LeadsOutside(out.to_string());
                            if !reasons.contains(&why) {
                                reasons.push(why);
                            }
                        }
                    }
                }
                for input in inputs {
                    if let Input::Table { table, partition } = input {
                        let j = self.pipeline.producer(table);
                        if stale.contains(&(j, partition.clone())) {
                            let why = StaleReason::UpstreamStale {
                                stage: self.pipeline.stages[j].name().to_string(),
                                partition,
                            };
                            if !reasons.contains(&why) {
                                reasons.push(why);
                            }
                        }
                    }
                }
                if !reasons.is_empty() {
                    stale.insert((i, part.clone()));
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

    /// The stages a selection covers, in data-flow order.
    fn selected_stages(&self, sel: &Selection) -> anyhow::Result<Vec<usize>> {
        let Some(name) = &sel.stage else {
            return Ok((0..self.pipeline.stages.len()).collect());
        };
        let i = self.pipeline.index(name).with_context(|| {
            let names: Vec<&str> = self.pipeline.stages.iter().map(|s| s.name()).collect();
            format!(
                "no stage named `{name}`; stages are: {}{}",
                names.join(", "),
                did_you_mean(name, &names)
            )
        })?;
        Ok(if sel.downstream {
            self.pipeline.downstream(i)
        } else {
            vec![i]
        })
    }

    /// Checks that the data folder holds this kind of study's tables (its
    /// `_manifest/study` names it) or none yet; with `write`, a folder that
    /// names no study is claimed for this one. So the paper's study and a
    /// feedback study never write, or collect garbage, in one folder.
    pub fn claim_data(&self, write: bool) -> anyhow::Result<()> {
        let name = self.pipeline.study();
        if name.is_empty() {
            return Ok(());
        }
        let marker = self.data.join(manifest::FOLDER).join(manifest::STUDY_MARKER);
        match std::fs::read_to_string(&marker) {
            Ok(text) if text.trim() == name => Ok(()),
            Ok(text) if !manifest::STUDY_KINDS.contains(&text.trim()) => bail!(
                "{}: damaged: it holds {:?}, where it names the kind of study whose tables the folder holds ({}); if this folder is this {name} study's, remove that file and run again",
                marker.display(),
                text.trim(),
                manifest::STUDY_KINDS.join(" or ")
            ),
            Ok(text) => bail!(
                "{}: holds the tables of a {} study ({} says so), not of this {name} study; give this one its own folder with --data",
                self.data.display(),
                text.trim(),
                marker.display()
            ),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                // A folder without the marker may still hold records (of a
                // version before it): it is this study's only when every
                // stage recorded there is one of its stages.
                let root = self.data.join(manifest::FOLDER);
                if let Ok(entries) = std::fs::read_dir(&root) {
                    for e in entries.flatten() {
                        let stage = e.file_name().to_string_lossy().into_owned();
                        if e.path().is_dir() && self.pipeline.index(&stage).is_none() {
                            bail!(
                                "{}: holds records of stage `{stage}`, which this {name} study does not have: it is another study's folder; give this one its own folder with --data",
                                self.data.display()
                            );
                        }
                    }
                }
                // (`run` has refused a folder of the user's files before.)
                if write {
                    std::fs::create_dir_all(&root)
                        .with_context(|| format!("cannot create {}", root.display()))?;
                    crate::table::write_atomic(&marker, format!("{name}\n").as_bytes())
                        .with_context(|| format!("cannot write {}", marker.display()))?;
                }
                Ok(())
            }
            Err(e) => Err(e).with_context(|| format!("cannot read {}", marker.display())),
        }
    }

    /// What a run checks of the data folder beyond [`Session::claim_data`]
    /// (which every command that reads the folder runs first), and
    /// `run --dry-run` and `status` too, so that they never promise or list
    /// a run `run` refuses: a study's folder is not one of the user's own
    /// files ([`Session::refuse_foreign_files`]).
    pub fn refuse_foreign_folder(&self) -> anyhow::Result<()> {
        if self.pipeline.study().is_empty() {
            return Ok(());
        }
        self.refuse_foreign_files()
    }

    /// Refuses a folder the tool never wrote to (no records at all) that
    /// holds files where the study's tables go: the user's own, which a
    /// run or `gc` would remove as strays.
    pub fn refuse_foreign_files(&self) -> anyhow::Result<()> {
        if self.holds_records() {
            return Ok(());
        }
        // A temporary file is the tool's own (a first run killed before
        // its first record), never the user's.
        let mut foreign = self.garbage().files;
        foreign.retain(|f| {
            !f.file_name()
                .is_some_and(|n| crate::table::is_temporary(&n.to_string_lossy()))
        });
        if foreign.is_empty() {
            return Ok(());
        }
        let shown: Vec<String> = foreign.iter().take(3).map(|f| self.relative(f)).collect();
        let more = match foreign.len() - shown.len() {
            0 => String::new(),
            n => format!(" and {n} more"),
        };
        bail!(
            "{}: holds no records of this tool (nothing under {}) but files where the study's tables go, which a run or gc would remove as strays: {}{more}; give --data an empty or new folder, or move those files out (if the folder was this tool's and you removed its records to start again, remove those files too)",
            self.data.display(),
            manifest::FOLDER,
            shown.join(", ")
        )
    }

    /// Whether the tool has written here: a study marker or a record.
    fn holds_records(&self) -> bool {
        let root = self.data.join(manifest::FOLDER);
        if root.join(manifest::STUDY_MARKER).exists() {
            return true;
        }
        let mut stack = vec![root];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
                if e.file_type().is_ok_and(|t| t.is_dir()) {
                    stack.push(e.path());
                } else if e.file_name() == "record.json" {
                    return true;
                }
            }
        }
        false
    }

    /// Holds the data folder for `gc`: waits while any run holds it, and
    /// keeps runs from starting until the lock is dropped (a `dry_run`
    /// does not close the gate: runs that come after it do not wait for
    /// it, and it may wait behind them). `None` where
    /// the tool has no manifest folder: nothing of its is there to collect,
    /// and gc creates nothing there, not even the lock.
    pub fn hold_for_gc(&self, dry_run: bool) -> anyhow::Result<Option<lock::FolderLock>> {
        if !self.data.join(manifest::FOLDER).is_dir() {
            return Ok(None);
        }
        if let Ok(root) = self.data.canonicalize()
            && let Some(out) = execute::outside_data(&self.data, &root, &self.data.join(manifest::FOLDER))?
        {
            bail!("the manifest: {out}");
        }
        lock::folder(
            &self.data,
            true,
            !dry_run,
            self.pipeline.program(),
            self.lock_timeout,
            self.ui,
        )
        .map(Some)
    }

    /// Runs the selected stale partitions in data-flow order, after
    /// checking the run's memory estimate against `sel.max_memory`.
    pub fn run(&self, sel: &Selection) -> anyhow::Result<Summary> {
        self.claim_data(false)?;
        self.refuse_foreign_folder()?;
        let would = self.dry_run(sel)?;
        if let Some(max) = sel.max_memory
            && let Some(peak) = self.peak_of(&would)
            && peak.bytes > max
        {
            let over = format!(
                "this run needs about {} at its peak, more than --max-memory {}",
                human_bytes(peak.bytes),
                human_bytes(max)
            );
            // Where the process alone is over, no smaller run fits.
            if peak.largest == 0 || max < BASE_MEMORY {
                bail!(
                    "{over}: the tool reserves {} for the process itself; raise --max-memory",
                    human_bytes(BASE_MEMORY)
                );
            }
            let shrink = match self.pipeline.size_settings {
                "" => String::new(),
                s => format!(", shrink the study ({s})"),
            };
            bail!(
                "{over}: about {} for the process, and stage {} runs {} at once, the largest needing about {}. \
                 Run fewer partitions at once (RAYON_NUM_THREADS=1), select fewer (-p key=value){shrink}, or raise --max-memory",
                human_bytes(BASE_MEMORY),
                peak.stage,
                crate::ui::count(peak.at_once, "partition"),
                human_bytes(peak.largest)
            );
        }
        // Nothing is written before the checks above have passed. The
        // folder's lock and the study's marker go to the manifest, the lock
        // first (held to the end, so that `gc` waits for this run and never
        // takes the marker's temporary file for a dead write's).
        execute::inside_data(&self.data, &self.data.join(manifest::FOLDER), "the manifest")?;
        let _folder = lock::folder(
            &self.data,
            false,
            true,
            self.pipeline.program(),
            self.lock_timeout,
            self.ui,
        )?;
        self.claim_data(true)?;
        let plan = self.plan(sel)?;
        // The run's progress line: each partition that would run counts
        // with its work.
        let work: BTreeMap<(String, String), u64> = would
            .iter()
            .flat_map(|(name, parts, _)| {
                let stage = &self.pipeline.stages[self.pipeline.index(name).expect("planned stages exist")];
                parts
                    .iter()
                    .map(move |p| ((name.clone(), p.path()), stage.work(self.cfg, p)))
            })
            .collect();
        let line = self
            .ui
            .run_line(work.values().fold(0u64, |a, &b| a.saturating_add(b)));
        let result = self.execute(sel, plan, &work, &line);
        self.ui.end_line();
        result
    }

    /// The memory estimate of a [`Session::dry_run`]'s plan: per stage,
    /// the largest partitions that can be in flight at once (one per
    /// thread), and the stage where that is most. `None` when nothing
    /// would run.
    pub fn peak_of(&self, plan: &[(String, Vec<Partition>, usize)]) -> Option<Peak> {
        let threads = rayon::current_num_threads().max(1);
        let mut peak: Option<Peak> = None;
        for (name, would, _) in plan {
            if would.is_empty() {
                continue;
            }
            let stage = &self.pipeline.stages[self.pipeline.index(name).expect("planned stages exist")];
            let mut each: Vec<u64> = would.iter().map(|p| stage.memory(self.cfg, p)).collect();
            each.sort_unstable_by(|a, b| b.cmp(a));
            let at_once = threads.min(each.len());
            let bytes =
                BASE_MEMORY.saturating_add(each[..at_once].iter().fold(0u64, |a, &b| a.saturating_add(b)));
            if peak.as_ref().is_none_or(|p| bytes > p.bytes) {
                peak = Some(Peak {
                    bytes,
                    stage: name.clone(),
                    at_once,
                    largest: each[0],
                });
            }
        }
        peak
    }

    /// What [`Session::run`] would run, per stage in data-flow order: the
    /// planned partitions that `status` calls stale (directly, or because
    /// something they read from is), and with `force` every selected one.
    pub fn dry_run(&self, sel: &Selection) -> anyhow::Result<Vec<(String, Vec<Partition>, usize)>> {
        let plan = self.plan(sel)?;
        let stale: BTreeSet<(String, String)> = self
            .status()
            .into_iter()
            .filter(|r| !r.fresh)
            .map(|r| (r.stage, r.partition))
            .collect();
        let would: Vec<(String, Vec<Partition>, usize)> = plan
            .into_iter()
            .map(|(i, parts, selected)| {
                let name = self.pipeline.stages[i].name().to_string();
                let n = parts.len();
                let would: Vec<Partition> = parts
                    .into_iter()
                    .filter(|p| (sel.force && selected) || stale.contains(&(name.clone(), p.path())))
                    .collect();
                (name, would, n)
            })
            .collect();
        // Under keep_going the partitions that read a missing file fail on
        // their own (and what reads them is left out); else nothing runs.
        if let Some(missing) = self.missing_user_files(&would) {
            if !sel.keep_going {
                bail!("{missing}; nothing ran (--keep-going would run what does not read them)");
            }
            self.ui.warn(&format!(
                "{missing}: the partitions that read them will fail, and what reads those is left out"
            ));
        }
        Ok(would)
    }

    /// The files of the user's that the partitions `would` run read (a Q
    /// table, a feedback log) that are not there, or no regular files, as a
    /// message naming each with a partition that reads it. A run would stop
    /// at the first partition reading one, after the work before it, so it
    /// is refused before anything runs (and a dry run says so), unless it
    /// keeps going.
    fn missing_user_files(&self, would: &[(String, Vec<Partition>, usize)]) -> Option<String> {
        let mut missing: BTreeMap<PathBuf, Vec<String>> = BTreeMap::new();
        for (name, parts, _) in would {
            let stage =
                self.pipeline.stages[self.pipeline.index(name).expect("planned stages exist")].as_ref();
            for p in parts {
                for input in inputs_of(stage, self.cfg, p) {
                    if let Input::File(f) = input
                        && !f.is_file()
                    {
                        let readers = missing.entry(f).or_default();
                        let reader = format!("{name} {p}");
                        if !readers.contains(&reader) {
                            readers.push(reader);
                        }
                    }
                }
            }
        }
        if missing.is_empty() {
            return None;
        }
        let listed: Vec<String> = missing
            .iter()
            .map(|(f, readers)| {
                let what = if f.exists() {
                    "is not a regular file"
                } else {
                    "is missing"
                };
                let more = match readers.len() {
                    1 => String::new(),
                    n => format!(" and {} more", n - 1),
                };
                format!("{} {what} (read by {}{more})", f.display(), readers[0])
            })
            .collect();
        Some(format!(
            "{} the run needs {}: {}",
            crate::ui::count(missing.len(), "input file"),
            if missing.len() == 1 {
                "is not there"
            } else {
                "are not there"
            },
            listed.join("; ")
        ))
    }

    /// The stages and partitions a selection covers, in data-flow order,
    /// each marked whether it was selected (rather than read from).
    fn plan(&self, sel: &Selection) -> anyhow::Result<Vec<(usize, Vec<Partition>, bool)>> {
        let stages = self.selected_stages(sel)?;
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
            plan.push((i, parts, true));
        }
        self.check_filters(&stages, &plan, &sel.filters)?;
        // A stage selection also covers what it reads from, as `dvc repro
        // STAGE` does: stale upstream partitions run first (or, with
        // `single`, make the run refuse), so a stage never reports fresh
        // results computed from stale inputs.
        if sel.stage.is_some() {
            if sel.isolated {
                let stale = self.isolated_stale(&plan);
                if !stale.is_empty() {
                    return Err(UpstreamStale(stale).into());
                }
            } else if sel.single {
                let upstream = self.upstream_of(&plan);
                let stale: Vec<String> = upstream
                    .iter()
                    .flat_map(|(i, parts)| parts.iter().map(move |p| (*i, p)))
                    .filter(|(i, p)| {
                        let stage = self.pipeline.stages[*i].as_ref();
                        let inputs = inputs_of(stage, self.cfg, p);
                        matches!(self.check(stage, p, &inputs), Check::Stale(_))
                    })
                    .map(|(i, p)| format!("{} {p}", self.pipeline.stages[i].name()))
                    .collect();
                if !stale.is_empty() {
                    return Err(UpstreamStale(stale).into());
                }
            } else {
                let upstream = self.upstream_of(&plan);
                plan.extend(upstream.into_iter().map(|(i, parts)| (i, parts, false)));
                plan.sort_by_key(|(i, ..)| *i);
            }
        }
        // Also where a stage selection covers what it reads from: its own
        // stages' partitions outside the filter are not covered.
        if !sel.filters.is_empty() && !sel.isolated {
            self.skip_behind(&mut plan);
        }
        Ok(plan)
    }

    /// Whether partition `key` is stale, or reads one that is, however far
    /// up: what it holds is not what the config makes. Memoised in `seen`.
    fn behind(&self, key: &(usize, Partition), seen: &mut BTreeMap<(usize, Partition), bool>) -> bool {
        if let Some(&b) = seen.get(key) {
            return b;
        }
        let stage = self.pipeline.stages[key.0].as_ref();
        let inputs = inputs_of(stage, self.cfg, &key.1);
        let b = matches!(self.check(stage, &key.1, &inputs), Check::Stale(_))
            || inputs.into_iter().any(|input| match input {
                Input::Table { table, partition } => {
                    self.behind(&(self.pipeline.producer(table), partition), seen)
                }
                Input::File(_) => false,
            });
        seen.insert(key.clone(), b);
        b
    }

    /// A run that `-p` filters leaves partitions of its stages out; one it
    /// keeps that reads a stale partition left out would compute from stale
    /// inputs (the report from one domain's new metrics and another's old
    /// ones). Such partitions, and what reads them in turn, are dropped from
    /// the plan, and said so (once per process: the plan is made twice).
    fn skip_behind(&self, plan: &mut [(usize, Vec<Partition>, bool)]) {
        static SAID: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
        let planned: BTreeSet<(usize, Partition)> = plan
            .iter()
            .flat_map(|(i, parts, _)| parts.iter().map(move |p| (*i, p.clone())))
            .collect();
        let mut stale: BTreeMap<(usize, Partition), bool> = BTreeMap::new();
        let mut behind: BTreeSet<(usize, Partition)> = BTreeSet::new();
        let mut skipped: Vec<String> = Vec::new();
        for (i, parts, _) in plan.iter_mut() {
            let stage = self.pipeline.stages[*i].as_ref();
            parts.retain(|p| {
                let mut reads: Vec<String> = inputs_of(stage, self.cfg, p)
                    .into_iter()
                    .filter_map(|input| match input {
                        Input::Table { table, partition } => Some((self.pipeline.producer(table), partition)),
                        Input::File(_) => None,
                    })
                    .filter(|key| {
                        behind.contains(key) || (!planned.contains(key) && self.behind(key, &mut stale))
                    })
                    .map(|(j, q)| format!("{} {q}", self.pipeline.stages[j].name()))
                    .collect();
                // A partition read for two of its tables counts once.
                reads.sort();
                reads.dedup();
                if reads.is_empty() {
                    return true;
                }
                behind.insert((*i, p.clone()));
                skipped.push(format!(
                    "{} {p} (it reads {}{})",
                    stage.name(),
                    reads[0],
                    if reads.len() > 1 {
                        format!(" and {} more", reads.len() - 1)
                    } else {
                        String::new()
                    }
                ));
                false
            });
        }
        if !skipped.is_empty() && !SAID.swap(true, std::sync::atomic::Ordering::Relaxed) {
            self.ui.warn(&format!(
                "skipped {} that read stale partitions -p leaves out: {}; widen -p, or run without it",
                crate::ui::count(skipped.len(), "partition"),
                skipped.join("; ")
            ));
        }
    }

    /// The partitions an isolated selection reads from directly that are
    /// stale (`stage partition`), judged without what an isolated folder
    /// lacks: the inputs those partitions read, and the tables of theirs
    /// the selection does not read.
    fn isolated_stale(&self, plan: &[(usize, Vec<Partition>, bool)]) -> Vec<String> {
        let mut direct: BTreeSet<(usize, Partition)> = BTreeSet::new();
        let mut read: BTreeSet<String> = BTreeSet::new();
        for (i, parts, _) in plan {
            for p in parts {
                let inputs = inputs_of(self.pipeline.stages[*i].as_ref(), self.cfg, p);
                for (input, (name, _)) in inputs.iter().zip(self.input_paths(&inputs)) {
                    if let Input::Table { table, partition } = input {
                        direct.insert((self.pipeline.producer(table), partition.clone()));
                        read.insert(name);
                    }
                }
            }
        }
        direct
            .into_iter()
            .filter(|(i, p)| {
                let stage = self.pipeline.stages[*i].as_ref();
                match self.check(stage, p, &inputs_of(stage, self.cfg, p)) {
                    Check::Fresh(..) => false,
                    Check::Stale(why) => why.iter().any(|r| match r {
                        StaleReason::InputMissing(_) => false,
                        StaleReason::OutputMissing(name) => read.contains(name),
                        _ => true,
                    }),
                }
            })
            .map(|(i, p)| format!("{} {p}", self.pipeline.stages[i].name()))
            .collect()
    }

    fn execute(
        &self,
        sel: &Selection,
        plan: Vec<(usize, Vec<Partition>, bool)>,
        work: &BTreeMap<(String, String), u64>,
        line: &indicatif::ProgressBar,
    ) -> anyhow::Result<Summary> {
        let mut summary = Summary::default();
        let total = work.len();
        let done = std::sync::atomic::AtomicUsize::new(0);
        // The partitions running now, by when they started, for the line.
        let running: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
        // With `keep_going`: the partitions that failed, and those left out
        // because they read one (transitively), as `stage partition`.
        let mut failed: BTreeSet<(usize, Partition)> = BTreeSet::new();
        let (mut failures, mut left_out): (Vec<String>, Vec<String>) = (Vec::new(), Vec::new());
        for (i, mut parts, selected) in plan {
            let stage = self.pipeline.stages[i].as_ref();
            let started = Instant::now();
            let of = parts.len();
            if !failed.is_empty() {
                parts.retain(|p| {
                    let reads_failed = inputs_of(stage, self.cfg, p)
                        .into_iter()
                        .any(|input| match input {
                            Input::Table { table, partition } => {
                                failed.contains(&(self.pipeline.producer(table), partition))
                            }
                            Input::File(_) => false,
                        });
                    if reads_failed {
                        failed.insert((i, p.clone()));
                        left_out.push(format!("{} {p}", stage.name()));
                    }
                    !reads_failed
                });
            }
            // A stage's partitions depend only on upstream stages, so they may
            // run at once; results are taken in partition order, and each
            // partition's tables depend on nothing but its own inputs.
            let force = sel.force && selected;
            let run = |part: &Partition| {
                let key = (stage.name().to_string(), part.path());
                if work.contains_key(&key) {
                    let mut r = running.lock().unwrap_or_else(|e| e.into_inner());
                    r.push(format!("{} {part}", stage.name()));
                    line.set_message(progress_message(
                        done.load(std::sync::atomic::Ordering::Relaxed),
                        total,
                        &r,
                    ));
                }
                let progress = Progress::new(line.clone(), work.get(&key).copied().unwrap_or(0));
                let result = match (sel.shard, selected) {
                    (Some(ShardMode::Run { index, count }), true) => {
                        self.run_shard(stage, part, index, count, &progress)
                    }
                    (mode, _) => self.run_partition(
                        stage,
                        part,
                        force,
                        mode.filter(|_| selected),
                        !sel.isolated,
                        &progress,
                    ),
                };
                progress.finish();
                // Under keep_going the run goes on: say the error now, not
                // when the stage's last partition ends.
                if let (Err(e), true) = (&result, sel.keep_going) {
                    self.ui.error(&format!("{e:#}"));
                }
                if work.contains_key(&key) {
                    let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                    let mut r = running.lock().unwrap_or_else(|e| e.into_inner());
                    let me = format!("{} {part}", stage.name());
                    if let Some(at) = r.iter().position(|x| *x == me) {
                        r.remove(at);
                    }
                    line.set_message(progress_message(n, total, &r));
                }
                result
            };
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
            stage.done(self.cfg);
            let mut ran_here = Vec::new();
            for (part, ran) in parts.iter().zip(results) {
                match ran {
                    Ok(true) => {
                        summary.ran.push((stage.name().to_string(), part.to_string()));
                        ran_here.push(part);
                    }
                    Ok(false) => summary.fresh += 1,
                    Err(_) if sel.keep_going => {
                        failed.insert((i, part.clone()));
                        failures.push(format!("{} {part}", stage.name()));
                    }
                    Err(e) => return Err(e),
                }
            }
            if !ran_here.is_empty() {
                self.ui.info(&format!(
                    "stage  {}: {} of {} ran ({:.1} s)",
                    stage.name(),
                    ran_here.len(),
                    crate::ui::count(of, "partition"),
                    started.elapsed().as_secs_f64()
                ));
            }
            if let Some(file) = stage.headline() {
                for part in ran_here {
                    let path = files_dir(&self.data, stage.name(), part).join(file);
                    self.ui.info(&format!("{}: {}", stage.name(), path.display()));
                }
            }
        }
        if !failures.is_empty() {
            let listed = |names: &[String]| {
                let shown = names.iter().take(5).cloned().collect::<Vec<_>>().join(", ");
                match names.len() {
                    n if n > 5 => format!("{shown} and {} more", n - 5),
                    _ => shown,
                }
            };
            let mut msg = format!(
                "{} failed (each error is above): {}",
                crate::ui::count(failures.len(), "partition"),
                listed(&failures)
            );
            if !left_out.is_empty() {
                msg += &format!(
                    "; {} not run because {} what failed: {}",
                    crate::ui::count(left_out.len(), "partition"),
                    if left_out.len() == 1 {
                        "it reads"
                    } else {
                        "they read"
                    },
                    listed(&left_out)
                );
            }
            msg += &format!(
                "; {} ran, {} fresh",
                crate::ui::count(summary.ran.len(), "partition"),
                summary.fresh
            );
            bail!(msg);
        }
        Ok(summary)
    }

    /// The partitions of stages outside `plan` that the planned partitions
    /// read from, directly or through each other, per stage in data-flow
    /// order (partitions in the stage's order). Partitions of planned
    /// stages are not added: a filter that left them out stands.
    fn upstream_of(&self, plan: &[(usize, Vec<Partition>, bool)]) -> Vec<(usize, Vec<Partition>)> {
        let planned: BTreeSet<usize> = plan.iter().map(|(i, ..)| *i).collect();
        let mut need: BTreeSet<(usize, Partition)> = BTreeSet::new();
        let mut queue: Vec<(usize, Partition)> = plan
            .iter()
            .flat_map(|(i, parts, _)| parts.iter().map(move |p| (*i, p.clone())))
            .collect();
        while let Some((i, part)) = queue.pop() {
            for input in inputs_of(self.pipeline.stages[i].as_ref(), self.cfg, &part) {
                if let Input::Table { table, partition } = input {
                    let j = self.pipeline.producer(table);
                    if !planned.contains(&j) && need.insert((j, partition.clone())) {
                        queue.push((j, partition));
                    }
                }
            }
        }
        let stages: BTreeSet<usize> = need.iter().map(|(j, _)| *j).collect();
        stages
            .into_iter()
            .map(|j| {
                let parts = self
                    .stage_partitions(j)
                    .into_iter()
                    .filter(|p| need.contains(&(j, p.clone())))
                    .collect();
                (j, parts)
            })
            .collect()
    }

    fn check_filters(
        &self,
        stages: &[usize],
        plan: &[(usize, Vec<Partition>, bool)],
        filters: &[(String, String)],
    ) -> anyhow::Result<()> {
        for (key, value) in filters {
            let having: Vec<usize> = stages
                .iter()
                .copied()
                .filter(|&i| self.pipeline.stages[i].partition_keys().contains(&key.as_str()))
                .collect();
            if having.is_empty() {
                let mut keys: Vec<&str> = Vec::new();
                for k in stages
                    .iter()
                    .flat_map(|&i| self.pipeline.stages[i].partition_keys().iter().copied())
                {
                    if !keys.contains(&k) {
                        keys.push(k);
                    }
                }
                bail!(
                    "--partition {key}={value}: no selected stage has the key `{key}` (keys: {}){}",
                    if keys.is_empty() {
                        "none".into()
                    } else {
                        keys.join(", ")
                    },
                    did_you_mean(key, &keys),
                );
            }
            let matched = plan.iter().any(|(i, parts, _)| {
                having.contains(i)
                    && parts
                        .iter()
                        .any(|p| p.0.iter().any(|(k, v)| k == key && v == value))
            });
            if !matched {
                let mut values: Vec<String> = having
                    .iter()
                    .flat_map(|&i| self.stage_partitions(i))
                    .filter_map(|p| p.0.into_iter().find(|(k, _)| k == key).map(|(_, v)| v))
                    .collect();
                values.sort();
                values.dedup();
                let names: Vec<&str> = values.iter().map(String::as_str).collect();
                bail!(
                    "--partition {key}={value}: no partition matches (`{key}` takes: {}){}",
                    values.join(", "),
                    did_you_mean(value, &names),
                );
            }
        }
        Ok(())
    }

    /// Runs one partition if it is stale (or `force`), or with
    /// `ShardMode::Merge` merges its shards. Returns whether it ran.
    fn run_partition(
        &self,
        stage: &dyn Stage<C>,
        part: &Partition,
        force: bool,
        mode: Option<ShardMode>,
        check_upstream: bool,
        progress: &Progress,
    ) -> anyhow::Result<bool> {
        let label = format!("{} {part}", stage.name());
        let dir = manifest::record_dir(&self.data, stage.name(), &part.path());
        // Every folder this partition writes to stays inside the data
        // folder, also through symlinks.
        for f in &self.write_folders(stage, part) {
            execute::inside_data(&self.data, f, &label)?;
        }
        // A partition that is fresh as it stands needs no lock (nor a
        // writable folder): it is tidied (a killed write's temporary files
        // removed, new stats recorded) only if its lock is free at once. One
        // that is not fresh is checked again under the lock.
        let inputs = inputs_of(stage, self.cfg, part);
        if !force && let Check::Fresh(_, restat) = self.check(stage, part, &inputs) {
            if let Some(_lock) = lock::try_acquire(&dir) {
                self.remove_temporaries(stage, part);
                if restat && let Check::Fresh(record, true) = self.check(stage, part, &inputs) {
                    self.refresh_stats(stage, part, &inputs, record);
                }
            }
            self.ui.detail(&format!("fresh  {label}"));
            return Ok(false);
        }
        let _lock = lock::acquire(&dir, &label, self.pipeline.program(), self.lock_timeout, self.ui)?;
        self.remove_temporaries(stage, part);
        // Checked under the lock: another process may have just run it.
        if !force {
            match self.check(stage, part, &inputs) {
                Check::Fresh(record, restat) => {
                    if restat {
                        self.refresh_stats(stage, part, &inputs, record);
                    }
                    self.ui.detail(&format!("fresh  {label}"));
                    return Ok(false);
                }
                Check::Stale(reasons) => {
                    let why: Vec<String> = reasons.iter().map(ToString::to_string).collect();
                    self.ui.detail(&format!("stale  {label}: {}", why.join("; ")));
                }
            }
        }
        // What it reads must be what this config makes: in data-flow order
        // it is, unless another process (another config's run on the same
        // folder) rewrote it meanwhile. (An isolated folder holds no
        // records of what its inputs read, so their freshness is not
        // judged here.)
        if check_upstream {
            let behind: Vec<String> = inputs
                .iter()
                .filter_map(|input| match input {
                    Input::Table { table, partition } => Some((self.pipeline.producer(table), partition)),
                    Input::File(_) => None,
                })
                .filter_map(|(j, q)| {
                    let up = self.pipeline.stages[j].as_ref();
                    match self.check(up, q, &inputs_of(up, self.cfg, q)) {
                        Check::Stale(why) => Some(format!(
                            "{} {q}, which is stale ({})",
                            up.name(),
                            why.iter().map(ToString::to_string).collect::<Vec<_>>().join("; ")
                        )),
                        _ => None,
                    }
                })
                .collect();
            if let Some(first) = behind.first() {
                bail!(
                    "{label}: it reads {first}: not what this config makes, since it ran (another process may have rewritten it with other settings, or one of its input files changed, meanwhile); stopped rather than build on it: run again (once any other run on this folder has finished)"
                );
            }
        }
        let started = Instant::now();
        let previous = match manifest::load(&self.data, stage.name(), &part.path()) {
            Loaded::Found(r) => Some(r),
            _ => None,
        };
        let input_entries = self.hash_inputs(&inputs, previous.as_ref(), &label)?;
        let ctx = self.ctx(stage, part, &inputs, progress, None);
        let outputs = match mode {
            Some(ShardMode::Merge { count }) => self.merge_shards(stage, part, &inputs, count, &label)?,
            _ => execute::run_stage(stage, &ctx, &label, self.pipeline.program())?,
        };
        let to = Destination {
            tables: self.output_paths(stage, part),
            files_dir: files_dir(&self.data, stage.name(), part),
            data: &self.data,
        };
        let output_entries = execute::write_outputs(outputs, &to, previous.as_ref(), &label)?;
        for p in execute::remove_unexpected(&to, &output_entries) {
            self.ui.warn(&format!(
                "{label}: removed {}, which its run did not write",
                self.relative(&p)
            ));
        }
        let record = self.record(stage, part, input_entries, output_entries);
        execute::commit(&self.data, &record, &label)?;
        if matches!(mode, Some(ShardMode::Merge { .. })) {
            // The shards, and the folders they leave empty.
            let dir = manifest::shards_dir(&self.data, stage.name(), &part.path());
            let _ = std::fs::remove_dir_all(&dir);
            let root = self.data.join(manifest::SHARDS);
            let mut at = dir.parent();
            while let Some(d) = at.filter(|d| d.starts_with(&root)) {
                if std::fs::remove_dir(d).is_err() {
                    break;
                }
                at = d.parent();
            }
        }
        self.ui.detail(&format!(
            "ran    {label} ({:.2} s)",
            started.elapsed().as_secs_f64()
        ));
        Ok(true)
    }

    /// The record of a run of `part` (or of one of its shards).
    fn record(
        &self,
        stage: &dyn Stage<C>,
        part: &Partition,
        inputs: Vec<FileEntry>,
        outputs: Vec<FileEntry>,
    ) -> Record {
        Record {
            format: manifest::FORMAT,
            stage: stage.name().to_string(),
            partition: part.path(),
            version: stage.version(),
            settings: self.settings(stage, part),
            inputs,
            outputs,
        }
    }

    /// What a stage's run of `part` (or of one of its shards) sees.
    fn ctx<'s>(
        &'s self,
        stage: &dyn Stage<C>,
        part: &'s Partition,
        inputs: &'s [Input],
        progress: &'s Progress,
        shard: Option<(u32, u32)>,
    ) -> Ctx<'s, C> {
        Ctx {
            cfg: self.cfg,
            partition: part,
            ui: self.ui,
            stage: stage.name(),
            data: &self.data,
            inputs,
            progress,
            shard,
        }
    }

    /// Where shard `index` of `count` of a partition writes: its tables
    /// (name in the record, path), its folder, its record.
    fn shard_paths(
        &self,
        stage: &dyn Stage<C>,
        part: &Partition,
        index: u32,
        count: u32,
    ) -> (Vec<(String, PathBuf)>, PathBuf, PathBuf) {
        let dir = manifest::shard_dir(&self.data, stage.name(), &part.path(), index, count);
        let tables = stage
            .writes()
            .iter()
            .map(|t| {
                let p = super::shard_table_path(&dir, t);
                (self.relative(&p), p)
            })
            .collect();
        (tables, dir.join("tables"), dir.join("record.json"))
    }

    /// Whether shard `index` of `count` is what the partition's inputs and
    /// settings now make, by its record (as a partition's freshness).
    fn shard_check(
        &self,
        stage: &dyn Stage<C>,
        part: &Partition,
        inputs: &[Input],
        index: u32,
        count: u32,
    ) -> Check {
        let (tables, files_dir, record) = self.shard_paths(stage, part, index, count);
        let settings = self.settings(stage, part);
        let inputs = self.input_paths(inputs);
        let now = Expected {
            version: stage.version(),
            settings: &settings,
            inputs: &inputs,
            tables: &tables,
            files_dir: &files_dir,
            data: &self.data,
        };
        fresh::check(manifest::load_at(&record, stage.name(), &part.path()), &now)
    }

    /// Runs shard `index` of `count` of a partition into `_shards/`, unless
    /// the partition is fresh or the shard already is. Returns whether it
    /// ran.
    fn run_shard(
        &self,
        stage: &dyn Stage<C>,
        part: &Partition,
        index: u32,
        count: u32,
        progress: &Progress,
    ) -> anyhow::Result<bool> {
        let label = format!("{} {part} shard {index}/{count}", stage.name());
        if !stage.shardable() {
            bail!("{}: stage `{}` cannot run as shards", label, stage.name());
        }
        if index >= count {
            bail!("{label}: the shard must be 0 to {}", count - 1);
        }
        let inputs = inputs_of(stage, self.cfg, part);
        if matches!(self.check(stage, part, &inputs), Check::Fresh(..)) {
            self.ui.detail(&format!("fresh  {} {part}", stage.name()));
            return Ok(false);
        }
        let (tables, files_dir, record_path) = self.shard_paths(stage, part, index, count);
        let dir = record_path.parent().expect("in its folder").to_path_buf();
        execute::inside_data(&self.data, &files_dir, &label)?;
        let _lock = lock::acquire(&dir, &label, self.pipeline.program(), self.lock_timeout, self.ui)?;
        table::remove_stale_temporaries(&files_dir);
        if let Check::Fresh(..) = self.shard_check(stage, part, &inputs, index, count) {
            self.ui.detail(&format!("fresh  {label}"));
            return Ok(false);
        }
        let previous = match manifest::load_at(&record_path, stage.name(), &part.path()) {
            Loaded::Found(r) => Some(r),
            _ => None,
        };
        let input_entries = self.hash_inputs(&inputs, previous.as_ref(), &label)?;
        let ctx = self.ctx(stage, part, &inputs, progress, Some((index, count)));
        let outputs = execute::run_stage(stage, &ctx, &label, self.pipeline.program())?;
        if !outputs.files.is_empty() {
            bail!("{label}: a shard writes tables only");
        }
        let to = Destination {
            tables,
            files_dir,
            data: &self.data,
        };
        let output_entries = execute::write_outputs(outputs, &to, previous.as_ref(), &label)?;
        let record = self.record(stage, part, input_entries, output_entries);
        manifest::store_at(&record_path, &record)
            .with_context(|| format!("cannot write {}", record_path.display()))?;
        Ok(true)
    }

    /// The partition's tables from its `count` shards, each of which must be
    /// fresh (what the current inputs and settings make): every table the
    /// concatenation of the shards' in shard order.
    fn merge_shards(
        &self,
        stage: &dyn Stage<C>,
        part: &Partition,
        inputs: &[Input],
        count: u32,
        label: &str,
    ) -> anyhow::Result<Outputs> {
        if !stage.shardable() {
            bail!("{label}: stage `{}` cannot run as shards", stage.name());
        }
        for index in 0..count {
            if let Check::Stale(why) = self.shard_check(stage, part, inputs, index, count) {
                let why: Vec<String> = why.iter().take(2).map(ToString::to_string).collect();
                bail!(
                    "{label}: shard {index} of {count} is not ready ({}); run `{} {} --shard {index}/{count}` for it first",
                    why.join("; "),
                    self.pipeline.program(),
                    stage.name()
                );
            }
        }
        // A shard's table at a time, its row groups encoded as they fill:
        // the merged table is never whole in memory as rows.
        let mut frames = Vec::new();
        for t in stage.writes() {
            let mut merged = table::TableWriter::new(t);
            for index in 0..count {
                let (tables, ..) = self.shard_paths(stage, part, index, count);
                let (_, path) = tables
                    .iter()
                    .find(|(n, _)| n.ends_with(&format!("/{}.parquet", t.name)))
                    .expect("one path per table");
                merged.push(table::read(path, t)?)?;
            }
            frames.push(merged.finish());
        }
        Ok(Outputs {
            frames,
            files: Vec::new(),
        })
    }

    /// The record entries of a partition's inputs, hashed now (trusting the
    /// previous record's hash where the stat is unchanged). A missing input
    /// is an error that names the stage to run first.
    fn hash_inputs(
        &self,
        inputs: &[Input],
        previous: Option<&Record>,
        label: &str,
    ) -> anyhow::Result<Vec<FileEntry>> {
        let mut entries = Vec::new();
        for (input, (name, p)) in inputs.iter().zip(self.input_paths(inputs)) {
            let known = previous.and_then(|r| r.inputs.iter().find(|e| e.path == name));
            let read = manifest::read_hash(&p, known);
            if let Err(e) = &read
                && !std::fs::metadata(&p).is_ok_and(|m| !m.is_file())
            {
                bail!("{label}: cannot read input {}: {e}", p.display());
            }
            let Ok(Some((hash, stat))) = read else {
                let hint = match input {
                    Input::Table { table, .. } => format!(
                        "; run `{} {}` first",
                        self.pipeline.program(),
                        self.pipeline.stages[self.pipeline.producer(table)].name()
                    ),
                    Input::File(_) => String::new(),
                };
                if std::fs::metadata(&p).is_ok_and(|m| !m.is_file()) {
                    bail!(
                        "{label}: input {} is not a regular file (a folder, FIFO or device); expected a file",
                        p.display()
                    );
                }
                bail!("{label}: input {} is missing{hint}", p.display());
            };
            entries.push(FileEntry {
                path: name,
                hash,
                stat,
            });
        }
        Ok(entries)
    }

    /// Records new stats for files whose content was rehashed and found
    /// unchanged (after `touch`, say), so the next check reads nothing.
    fn refresh_stats(&self, stage: &dyn Stage<C>, part: &Partition, inputs: &[Input], mut record: Record) {
        let mut paths: std::collections::BTreeMap<String, PathBuf> =
            self.input_paths(inputs).into_iter().collect();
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

/// "; did you mean `x`?" for the candidate nearest to `word` by edit
/// distance, when it is near (at most a third of its letters differ, or
/// two, and not all of them); otherwise nothing.
fn did_you_mean(word: &str, candidates: &[&str]) -> String {
    let n = word.chars().count();
    let near = candidates
        .iter()
        .map(|c| (edit_distance(&word.to_lowercase(), &c.to_lowercase()), *c))
        .min();
    match near {
        Some((d, c)) if d <= (n / 3).max(2) && d < n => format!("; did you mean `{c}`?"),
        _ => String::new(),
    }
}

/// Levenshtein distance over characters.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diagonal = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let above = row[j + 1];
            row[j + 1] = (diagonal + usize::from(ca != cb)).min(row[j] + 1).min(above + 1);
            diagonal = above;
        }
    }
    row[b.len()]
}

/// The progress line's message: partitions done, and those running.
fn progress_message(done: usize, total: usize, running: &[String]) -> String {
    if running.is_empty() {
        format!("{done}/{total} partitions done")
    } else {
        format!("{done}/{total} partitions done; running {}", running.join(", "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn near_misses_are_suggested_and_far_ones_not() {
        assert_eq!(edit_distance("domian", "domain"), 2);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        let keys = ["domain", "oracle", "type", "method"];
        assert_eq!(did_you_mean("domian", &keys), "; did you mean `domain`?");
        assert_eq!(did_you_mean("Type", &keys), "; did you mean `type`?");
        assert_eq!(did_you_mean("budget", &keys), "");
        assert_eq!(did_you_mean("c", &["a", "b"]), "");
        assert_eq!(
            did_you_mean("RAM", &["R-A", "R-AM", "C"]),
            "; did you mean `R-AM`?"
        );
    }
}
