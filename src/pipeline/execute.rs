//! Running one stage partition: the stage's code under `catch_unwind`, its
//! outputs written atomically, then its record committed. Nothing here
//! decides freshness or takes locks; the session does, before calling in.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use crate::manifest::{self, FileEntry, Record};
use crate::table;

use super::{Ctx, Outputs, PipelineConfig, Stage};

/// Runs the stage; a panic becomes this partition's error (a panic is a
/// bug, but it must not take the process down half-way). The frames must
/// be the stage's declared tables, in order.
pub(super) fn run_stage<C: PipelineConfig>(
    stage: &dyn Stage<C>,
    ctx: &Ctx<'_, C>,
    label: &str,
    program: &str,
) -> anyhow::Result<Outputs> {
    let outputs = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| stage.run(ctx)))
        .unwrap_or_else(|payload| {
            let msg = payload
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            Err(anyhow::anyhow!("internal error (a bug in {program}): {msg}"))
        })
        .with_context(|| format!("{label} failed"))?;
    let declared = stage.writes();
    if outputs.frames.len() != declared.len()
        || outputs
            .frames
            .iter()
            .zip(&declared)
            .any(|(f, t)| f.spec().name != t.name)
    {
        bail!("{label}: stage returned tables that differ from those it declares");
    }
    Ok(outputs)
}

/// Where a partition's outputs go: its tables (name in the record, path),
/// and the folder of its other files.
pub(super) struct Destination<'a> {
    pub tables: Vec<(String, PathBuf)>,
    pub files_dir: PathBuf,
    /// The data folder, which recorded file names are relative to.
    pub data: &'a Path,
}

/// Writes every output atomically (tables, then files) and returns their
/// record entries; then removes the files `previous` recorded that this run
/// did not write, so the folder shows exactly this run's outputs.
pub(super) fn write_outputs(
    outputs: Outputs,
    to: &Destination<'_>,
    previous: Option<&Record>,
    label: &str,
) -> anyhow::Result<Vec<FileEntry>> {
    let mut entries = Vec::new();
    let mut put = |name: String, p: &Path, bytes: &[u8]| -> anyhow::Result<()> {
        table::write_atomic(p, bytes).with_context(|| format!("cannot write {}", p.display()))?;
        let stat = manifest::Stat::of(p).with_context(|| format!("cannot stat {}", p.display()))?;
        entries.push(FileEntry {
            path: name,
            hash: manifest::hash_bytes(bytes),
            stat,
        });
        Ok(())
    };
    // One table's bytes at a time, each frame freed once encoded.
    for ((name, p), t) in to.tables.iter().zip(outputs.frames) {
        put(name.clone(), p, &t.into_bytes())?;
    }
    for (name, bytes) in &outputs.files {
        let plain = !name.is_empty()
            && !name.starts_with('.')
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c));
        if !plain {
            bail!("{label}: output file name `{name}` is not a plain file name");
        }
        let p = to.files_dir.join(name);
        let relative = p
            .strip_prefix(to.data)
            .unwrap_or(&p)
            .to_string_lossy()
            .into_owned();
        put(relative, &p, bytes)?;
    }
    if let Some(prev) = previous {
        for e in &prev.outputs {
            let p = to.data.join(&e.path);
            if !entries.iter().any(|o| o.path == e.path)
                && manifest::plain_relative(&e.path)
                && manifest::really_inside(to.data, &p)
            {
                let _ = fs::remove_file(p);
            }
        }
    }
    Ok(entries)
}

/// Removes the files in the partition's folders that are not among its
/// outputs `written` (see [`super::fresh::unexpected`]), and returns them.
pub(super) fn remove_unexpected(to: &Destination<'_>, written: &[FileEntry]) -> Vec<PathBuf> {
    let paths: Vec<PathBuf> = written.iter().map(|e| to.data.join(&e.path)).collect();
    let expected = paths.iter().map(PathBuf::as_path).collect();
    let stray = super::fresh::unexpected(&super::fresh::folders(&to.tables, &to.files_dir), &expected);
    stray.into_iter().filter(|p| fs::remove_file(p).is_ok()).collect()
}

/// Checks that `folder` (or, while it does not exist yet, its nearest
/// existing ancestor) resolves to a place inside the data folder: a
/// symlink that leads out of it is refused before anything is created
/// or written through it.
pub(super) fn inside_data(data: &Path, folder: &Path, label: &str) -> anyhow::Result<()> {
    fs::create_dir_all(data).with_context(|| format!("cannot create {}", data.display()))?;
    let root = data
        .canonicalize()
        .with_context(|| format!("cannot resolve {}", data.display()))?;
    if let Some(out) = outside_data(data, &root, folder)? {
        bail!("{label}: {out}");
    }
    Ok(())
}

/// A folder of a partition's that resolves to a place outside the data
/// folder: the path that leads out (`folder` or its nearest existing
/// ancestor) and where it leads.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Outside {
    pub path: PathBuf,
    pub real: PathBuf,
    pub root: PathBuf,
}

impl std::fmt::Display for Outside {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} leads to {}, outside the data folder {}; the tool writes only inside it (remove the symlink, or make --data that folder)",
            self.path.display(),
            self.real.display(),
            self.root.display()
        )
    }
}

/// Where `folder` (or, while it does not exist yet, its nearest existing
/// ancestor) resolves to, when that is outside `root`, the canonical form
/// of the data folder `data`. The path named is the first one under
/// `data` that leads out, so the link itself. Creates nothing.
pub(super) fn outside_data(data: &Path, root: &Path, folder: &Path) -> anyhow::Result<Option<Outside>> {
    let mut at = folder;
    while !at.exists() {
        match at.parent() {
            Some(p) => at = p,
            None => return Ok(None),
        }
    }
    let resolve = |p: &Path| {
        p.canonicalize()
            .with_context(|| format!("cannot resolve {}", p.display()))
    };
    if resolve(at)?.starts_with(root) {
        return Ok(None);
    }
    // `at` itself leads out, so the loop ends by the last of these at most.
    let mut under: Vec<&Path> = at.ancestors().filter(|a| a.starts_with(data)).collect();
    under.reverse();
    for p in under.into_iter().chain([at]) {
        let real = resolve(p)?;
        if !real.starts_with(root) {
            return Ok(Some(Outside {
                path: p.to_path_buf(),
                real,
                root: root.to_path_buf(),
            }));
        }
    }
    Ok(None)
}

/// Commits the record, after the outputs are in place.
pub(super) fn commit(data: &Path, record: &Record, label: &str) -> anyhow::Result<()> {
    manifest::store(data, record).with_context(|| format!("cannot write the manifest record of {label}"))
}
