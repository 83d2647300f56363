//! `gc`: what the current configuration would not write, found and removed.
//!
//! Three kinds of file are garbage: a file in a table's or a stage's folder
//! that no current partition writes (a stray `part-1.parquet`, the tables
//! of a domain the config dropped); the record folder of a partition the
//! config no longer has; and the outputs such a record lists elsewhere (a
//! stage or table a newer build no longer has); and the temporary files of
//! a write that was killed. Nothing under `--data` outside these folders is
//! garbage. Links are removed as links, never followed. `gc` holds the data
//! folder's lock exclusively (`Session::hold_for_gc`), so no run writes
//! while it looks, and no write is in progress.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use crate::manifest::{self, Loaded};

use super::{PipelineConfig, Session, table_path};

/// What `gc` removes: files, then the folders left empty.
#[derive(Debug, Default)]
pub struct Garbage {
    /// Files, sorted.
    pub files: Vec<PathBuf>,
    /// Their total size in bytes.
    pub bytes: u64,
}

impl<C: PipelineConfig> Session<'_, C> {
    /// Every file under the data folder that the current configuration
    /// would not write and no current record lists.
    pub fn garbage(&self) -> Garbage {
        let mut expected: BTreeSet<PathBuf> = BTreeSet::new();
        let mut records: BTreeSet<PathBuf> = BTreeSet::new();
        let mut roots: BTreeSet<PathBuf> = BTreeSet::new();
        for stage in self.pipeline.stages() {
            roots.insert(self.data.join(stage.name()));
            for t in stage.writes() {
                roots.insert(self.data.join(t.name));
            }
            for part in stage.partitions(self.cfg) {
                for t in stage.writes() {
                    expected.insert(table_path(&self.data, t, &part));
                }
                records.insert(manifest::record_dir(&self.data, stage.name(), &part.path()));
                if let Loaded::Found(r) = manifest::load(&self.data, stage.name(), &part.path()) {
                    expected.extend(r.outputs.iter().map(|e| self.data.join(&e.path)));
                }
            }
        }
        let mut files = BTreeSet::new();
        for root in &roots {
            for f in walk(root) {
                if !expected.contains(&f) {
                    files.insert(f);
                }
            }
        }
        let marker = self.data.join(manifest::FOLDER).join(manifest::STUDY_MARKER);
        let locks = [super::lock::FOLDER_LOCK, super::lock::GATE_LOCK]
            .map(|n| self.data.join(manifest::FOLDER).join(n));
        for f in walk(&self.data.join(manifest::FOLDER)) {
            let dir = f.parent().map(Path::to_path_buf).unwrap_or_default();
            let temporary = f
                .file_name()
                .is_some_and(|n| crate::table::is_temporary(&n.to_string_lossy()));
            if (records.contains(&dir) && !temporary) || f == marker || locks.contains(&f) {
                continue;
            }
            // A record of a partition the config no longer has: its outputs
            // go with it, wherever they are.
            if f.file_name().is_some_and(|n| n == "record.json")
                && let Ok(text) = fs::read_to_string(&f)
                && let Ok(r) = serde_json::from_str::<manifest::Record>(&text)
            {
                for e in r.outputs.iter().filter(|e| manifest::plain_relative(&e.path)) {
                    let p = self.data.join(&e.path);
                    if !expected.contains(&p)
                        && manifest::really_inside(&self.data, &p)
                        && p.symlink_metadata().is_ok()
                    {
                        files.insert(p);
                    }
                }
            }
            files.insert(f);
        }
        let bytes = files
            .iter()
            .filter_map(|f| f.symlink_metadata().ok())
            .map(|m| m.len())
            .sum();
        Garbage {
            files: files.into_iter().collect(),
            bytes,
        }
    }
}

impl Garbage {
    /// Removes the files, then every folder under `data` they leave empty;
    /// returns how many folders went.
    pub fn remove(&self, data: &Path) -> anyhow::Result<usize> {
        use anyhow::Context;
        let mut folders = BTreeSet::new();
        for f in &self.files {
            match fs::remove_file(f) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(e).with_context(|| format!("cannot remove {}", f.display())),
            }
            let mut at = f.parent();
            while let Some(d) = at {
                if d == data || !d.starts_with(data) {
                    break;
                }
                folders.insert(d.to_path_buf());
                at = d.parent();
            }
        }
        // Deepest first, so a parent is tried after its children.
        let mut removed = 0;
        for d in folders.iter().rev() {
            if fs::remove_dir(d).is_ok() {
                removed += 1;
            }
        }
        Ok(removed)
    }
}

/// Every file (anything but a folder) under `root`, links not followed,
/// Snakemake's timestamps left out. A root that is itself a link is not
/// walked: a run refuses it, and gc leaves it to the user.
pub(super) fn walk(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if !root.symlink_metadata().is_ok_and(|m| m.is_dir()) {
        return out;
    }
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                stack.push(e.path());
            } else if e.file_name() != super::fresh::SNAKEMAKE_TIMESTAMP {
                out.push(e.path());
            }
        }
    }
    out
}
