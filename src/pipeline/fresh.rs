//! Freshness: whether a partition's record still describes what it would
//! compute now, and if not, every reason why.
//!
//! A partition is fresh when its record exists and is whole, and its logic
//! version, its canonical settings, the content of every input and the
//! content of every output are what the record says. A recorded hash is
//! trusted without reading the file while the file's stat is unchanged
//! (see `crate::manifest`).

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};

use crate::manifest::{self, FileEntry, Loaded, Record};

use super::Partition;

/// Why a partition is stale. Rendered as text only to be printed (and in
/// `status --json`, as that text).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum StaleReason {
    NeverRun,
    /// The record could not be read: why.
    RecordDamaged(String),
    VersionChanged {
        recorded: u32,
        current: u32,
    },
    /// The settings that differ, by dotted path, with their values.
    SettingsChanged(Vec<manifest::SettingChange>),
    /// An input (named as in the record) is missing.
    InputMissing(String),
    /// An input the record does not list.
    NewInput(String),
    InputChanged(String),
    /// An input the record lists and the stage no longer reads.
    InputUnused(String),
    OutputMissing(String),
    /// An output the record does not list.
    OutputUnrecorded(String),
    /// An output whose content differs from what the run wrote.
    OutputAltered(String),
    /// A file in one of the partition's folders that its run did not write
    /// (Polars globs would read it as part of the table); a rerun or `gc`
    /// removes it.
    UnexpectedFile(String),
    /// A folder the partition writes to is a symlink (or lies under one)
    /// that leads out of the data folder: why, in full. `run` refuses the
    /// partition until the link is gone.
    LeadsOutside(String),
    /// An input (named as in the record) that is there but cannot be
    /// read, and why.
    InputUnreadable(String, String),
    /// An output that is there but cannot be read, and why.
    OutputUnreadable(String, String),
    /// Another process is running the partition now: who.
    Running(String),
    /// A partition this one reads from is itself stale.
    UpstreamStale {
        stage: String,
        partition: Partition,
    },
}

impl StaleReason {
    /// Whether the partition's own outputs are not what its last run wrote
    /// (or there was no run, or its record is unreadable): the tables
    /// cannot be trusted at all, unlike a partition that is merely stale
    /// against a changed config or input.
    pub fn outputs_untrusted(&self) -> bool {
        matches!(
            self,
            StaleReason::NeverRun
                | StaleReason::RecordDamaged(_)
                | StaleReason::OutputMissing(_)
                | StaleReason::OutputUnrecorded(_)
                | StaleReason::OutputAltered(_)
                | StaleReason::OutputUnreadable(..)
        )
    }
}

impl fmt::Display for StaleReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StaleReason::NeverRun => write!(f, "never run"),
            StaleReason::RecordDamaged(why) => write!(f, "manifest record damaged: {why}"),
            StaleReason::VersionChanged { recorded, current } => {
                write!(f, "logic version changed (v{recorded} -> v{current})")
            }
            StaleReason::SettingsChanged(changes) => {
                let text: Vec<String> = changes.iter().map(ToString::to_string).collect();
                write!(f, "settings changed: {}", text.join(", "))
            }
            StaleReason::InputMissing(name) => write!(f, "input {name} missing"),
            StaleReason::NewInput(name) => write!(f, "new input {name}"),
            StaleReason::InputChanged(name) => write!(f, "input {name} changed"),
            StaleReason::InputUnused(name) => write!(f, "input {name} no longer used"),
            StaleReason::OutputMissing(name) => write!(f, "output {name} missing"),
            StaleReason::OutputUnrecorded(name) => write!(f, "output {name} not recorded"),
            StaleReason::OutputAltered(name) => write!(
                f,
                "output {name} altered since it was written (edited, or a run was stopped while rewriting its partition)"
            ),
            StaleReason::UnexpectedFile(name) => {
                write!(
                    f,
                    "unexpected file {name} (not written by this partition's run; a rerun or gc removes it)"
                )
            }
            StaleReason::LeadsOutside(why) => write!(f, "{why}"),
            StaleReason::Running(who) => write!(f, "being run now (by {who})"),
            StaleReason::InputUnreadable(name, why) | StaleReason::OutputUnreadable(name, why) => {
                write!(f, "cannot read {name}: {why}")
            }
            StaleReason::UpstreamStale { stage, partition } => {
                write!(f, "upstream {stage} {partition} is stale")
            }
        }
    }
}

impl serde::Serialize for StaleReason {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// The outcome of checking one partition.
pub(super) enum Check {
    /// Fresh; `true` when some file was rehashed (its stat changed, its
    /// content did not), so the record's stats are worth refreshing.
    Fresh(Record, bool),
    Stale(Vec<StaleReason>),
}

/// What a partition would be recorded with if it ran now.
pub(super) struct Expected<'a> {
    pub version: u32,
    pub settings: &'a serde_json::Value,
    /// Inputs and declared output tables: (name in the record, path).
    pub inputs: &'a [(String, PathBuf)],
    pub tables: &'a [(String, PathBuf)],
    /// The folder of the partition's non-table files.
    pub files_dir: &'a Path,
    /// The data folder (recorded non-table outputs are relative to it).
    pub data: &'a Path,
}

/// Compares a partition's record with what it would be recorded with now.
/// Reads file content only where a stat changed.
pub(super) fn check(loaded: Loaded, now: &Expected<'_>) -> Check {
    let record = match loaded {
        Loaded::Missing => return Check::Stale(vec![StaleReason::NeverRun]),
        Loaded::Corrupt(why) => return Check::Stale(vec![StaleReason::RecordDamaged(why)]),
        Loaded::Found(r) => r,
    };
    let mut reasons = Vec::new();
    if record.version != now.version {
        reasons.push(StaleReason::VersionChanged {
            recorded: record.version,
            current: now.version,
        });
    }
    let changed = manifest::changed_settings(&record.settings, now.settings);
    if !changed.is_empty() {
        reasons.push(StaleReason::SettingsChanged(changed));
    }
    let mut restat = false;
    let mut recorded: BTreeMap<&str, &FileEntry> =
        record.inputs.iter().map(|e| (e.path.as_str(), e)).collect();
    for (name, p) in now.inputs {
        match compare(p, recorded.remove(name.as_str())) {
            File::Missing => reasons.push(StaleReason::InputMissing(name.clone())),
            File::Unreadable(why) => reasons.push(StaleReason::InputUnreadable(name.clone(), why)),
            File::Unrecorded => reasons.push(StaleReason::NewInput(name.clone())),
            File::Changed => reasons.push(StaleReason::InputChanged(name.clone())),
            File::Same { restat: r } => restat |= r,
        }
    }
    for name in recorded.keys() {
        reasons.push(StaleReason::InputUnused(name.to_string()));
    }
    let outs: BTreeMap<&str, &FileEntry> = record.outputs.iter().map(|e| (e.path.as_str(), e)).collect();
    // Files beyond the declared tables are whatever the last run wrote.
    let files: Vec<(String, PathBuf)> = record
        .outputs
        .iter()
        .filter(|e| !now.tables.iter().any(|(n, _)| *n == e.path))
        .map(|e| (e.path.clone(), now.data.join(&e.path)))
        .collect();
    for (name, p) in now.tables.iter().chain(&files) {
        match compare(p, outs.get(name.as_str()).copied()) {
            File::Missing => reasons.push(StaleReason::OutputMissing(name.clone())),
            File::Unreadable(why) => reasons.push(StaleReason::OutputUnreadable(name.clone(), why)),
            File::Unrecorded => reasons.push(StaleReason::OutputUnrecorded(name.clone())),
            File::Changed => reasons.push(StaleReason::OutputAltered(name.clone())),
            File::Same { restat: r } => restat |= r,
        }
    }
    let expected: BTreeSet<&Path> = now
        .tables
        .iter()
        .chain(&files)
        .map(|(_, p)| p.as_path())
        .collect();
    for p in unexpected(&folders(now.tables, now.files_dir), &expected) {
        let name = p
            .strip_prefix(now.data)
            .unwrap_or(&p)
            .to_string_lossy()
            .into_owned();
        reasons.push(StaleReason::UnexpectedFile(name));
    }
    if reasons.is_empty() {
        Check::Fresh(record, restat)
    } else {
        Check::Stale(reasons)
    }
}

/// A file against its record entry.
pub(crate) enum File {
    Missing,
    /// There, but it cannot be read: why.
    Unreadable(String),
    /// Present, but the record does not list it.
    Unrecorded,
    /// Its content differs from the recorded hash.
    Changed,
    /// Its content is the recorded one; `restat` when it had to be rehashed
    /// (its stat changed).
    Same {
        restat: bool,
    },
}

pub(crate) fn compare(p: &Path, known: Option<&FileEntry>) -> File {
    match (manifest::read_hash(p, known), known) {
        (Err(e), _) => File::Unreadable(e.to_string()),
        (Ok(None), _) => File::Missing,
        (Ok(Some(_)), None) => File::Unrecorded,
        (Ok(Some((h, _))), Some(k)) if h != k.hash => File::Changed,
        (Ok(Some((_, st))), Some(k)) => File::Same { restat: st != k.stat },
    }
}

impl File {
    /// Why the file is not what its record says, for messages; `None` when
    /// it is.
    pub(crate) fn why_not(&self) -> Option<String> {
        match self {
            File::Missing => Some("is missing".into()),
            File::Unreadable(e) => Some(format!("cannot be read ({e})")),
            File::Unrecorded => Some("is not in the record of a run".into()),
            File::Changed => Some("is not what its run wrote (altered, swapped or copied in since)".into()),
            File::Same { .. } => None,
        }
    }
}

/// The folders a partition writes to: those of its tables and of its files.
pub(super) fn folders(tables: &[(String, PathBuf)], files_dir: &Path) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = tables
        .iter()
        .filter_map(|(_, p)| p.parent().map(Path::to_path_buf))
        .collect();
    out.push(files_dir.to_path_buf());
    out.sort();
    out.dedup();
    out
}

/// A file in a partition's folder that is never stray: a temporary file of
/// a write in progress, the marker Snakemake keeps in a `directory()`
/// output (the report's folder, in a generated Snakefile), or what a file
/// browser leaves in a folder it shows (macOS Finder's `.DS_Store`,
/// Windows Explorer's `Thumbs.db` and `desktop.ini`), which no glob of
/// the tables reads.
pub(super) fn never_stray(name: &str) -> bool {
    crate::table::is_temporary(name)
        || name == SNAKEMAKE_TIMESTAMP
        || [".DS_Store", "Thumbs.db", "desktop.ini"].contains(&name)
}

/// What Snakemake leaves in an output folder.
pub(super) const SNAKEMAKE_TIMESTAMP: &str = ".snakemake_timestamp";

/// The files in `folders` that are not in `expected`, sorted: anything but
/// a folder (a partition's folder may hold other partitions' folders) or a
/// file that is [`never_stray`].
pub(super) fn unexpected(folders: &[PathBuf], expected: &BTreeSet<&Path>) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for dir in folders {
        let Ok(entries) = std::fs::read_dir(dir) else {
            continue;
        };
        for e in entries.flatten() {
            let is_dir = e.file_type().is_ok_and(|t| t.is_dir());
            let p = e.path();
            if !is_dir && !never_stray(&e.file_name().to_string_lossy()) && !expected.contains(p.as_path()) {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}
