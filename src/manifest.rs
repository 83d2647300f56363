//! The manifest: one record per stage partition, saying what went in and what
//! came out, so that a partition is rerun exactly when that changed.
//!
//! A record lives at `<data>/_manifest/<stage>/<partition>/record.json`, next
//! to the partition's lock file, and is replaced atomically after the
//! partition's outputs are in place. It holds the fingerprint of the run (the
//! stage's logic version, its canonical settings, and the blake3 hash of every
//! input) and the hash of every output. Modification times never decide
//! freshness; a file's (size, mtime, ctime, inode) only decides whether its
//! recorded hash can be trusted without reading it again. `touch` changes the
//! stat, so the file is rehashed and found unchanged; restoring an old mtime
//! after editing cannot restore the ctime, so the edit is still seen.
//!
//! This module owns the record format and file hashing; it does not know what
//! a stage computes.

use std::collections::BTreeMap;
use std::fs;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};

/// Bumped when the record layout changes; older records read as stale.
pub const FORMAT: u32 = 1;

/// What `stat` says about a file. Equal stats mean the recorded hash holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stat {
    pub size: u64,
    pub mtime_ns: i128,
    pub ctime_ns: i128,
    pub ino: u64,
}

impl Stat {
    pub fn of(path: &Path) -> std::io::Result<Stat> {
        let m = fs::metadata(path)?;
        Ok(Stat {
            size: m.len(),
            mtime_ns: m.mtime() as i128 * 1_000_000_000 + m.mtime_nsec() as i128,
            ctime_ns: m.ctime() as i128 * 1_000_000_000 + m.ctime_nsec() as i128,
            ino: m.ino(),
        })
    }
}

/// A file with its content hash and the stat at which the hash was taken.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileEntry {
    /// Relative to the data folder for pipeline tables; absolute (or as the
    /// user wrote it) for files outside it, such as imported Q tables.
    pub path: String,
    pub hash: String,
    pub stat: Stat,
}

/// The record of one run of one stage partition.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Record {
    pub format: u32,
    pub stage: String,
    pub partition: String,
    pub version: u32,
    /// The stage's own settings for this partition, in canonical form (JSON
    /// with sorted keys): kept whole so that `status` can say which changed.
    pub settings: serde_json::Value,
    pub inputs: Vec<FileEntry>,
    pub outputs: Vec<FileEntry>,
}

static FILES_HASHED: AtomicU64 = AtomicU64::new(0);

/// How many files this process has hashed (lets tests check that a no-op run
/// reads no file content).
pub fn files_hashed() -> u64 {
    FILES_HASHED.load(Ordering::Relaxed)
}

pub fn hash_bytes(bytes: &[u8]) -> String {
    blake3::hash(bytes).to_hex().to_string()
}

/// Hashes a regular file's content, returning the hash with the stat taken
/// before reading (a write during hashing then shows up as a stat change
/// next time). Anything else (a FIFO, a device, a folder) is an error.
pub fn hash_file(path: &Path) -> std::io::Result<(String, Stat)> {
    // A FIFO or a device (`/dev/zero`) would be read for ever.
    if !fs::metadata(path)?.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a regular file",
        ));
    }
    let stat = Stat::of(path)?;
    let mut hasher = blake3::Hasher::new();
    hasher.update_reader(fs::File::open(path)?)?;
    FILES_HASHED.fetch_add(1, Ordering::Relaxed);
    Ok((hasher.finalize().to_hex().to_string(), stat))
}

/// The current content hash of `path`, trusting `known` when the stat still
/// matches. Returns `None` when the file is missing or unreadable.
pub fn current_hash(path: &Path, known: Option<&FileEntry>) -> Option<(String, Stat)> {
    read_hash(path, known).ok().flatten()
}

/// [`current_hash`], telling a missing file (`Ok(None)`) from one that
/// cannot be read (permissions, a folder where a file should be).
pub fn read_hash(path: &Path, known: Option<&FileEntry>) -> std::io::Result<Option<(String, Stat)>> {
    let missing = |e: std::io::Error| match e.kind() {
        std::io::ErrorKind::NotFound => Ok(None),
        _ => Err(e),
    };
    let stat = match Stat::of(path) {
        Ok(s) => s,
        Err(e) => return missing(e),
    };
    if let Some(k) = known
        && k.stat == stat
    {
        return Ok(Some((k.hash.clone(), stat)));
    }
    hash_file(path).map(Some).or_else(missing)
}

/// The folder of a data folder's records, `<data>/_manifest`.
pub const FOLDER: &str = "_manifest";
/// The file under [`FOLDER`] naming the kind of study whose tables the data
/// folder holds (`Session::claim_data`).
pub const STUDY_MARKER: &str = "study";
/// The kinds of study the marker names.
pub const STUDY_KINDS: [&str; 2] = ["paper", "feedback"];

/// Where the records of a data folder live.
pub fn record_dir(data: &Path, stage: &str, partition: &str) -> PathBuf {
    let mut p = data.join(FOLDER).join(stage);
    if !partition.is_empty() {
        p = p.join(partition);
    }
    p
}

pub fn record_path(data: &Path, stage: &str, partition: &str) -> PathBuf {
    record_dir(data, stage, partition).join("record.json")
}

/// The result of reading a record: none yet, a valid one, or a damaged one
/// (with the reason, so that the partition is reported stale, not crashed on).
pub enum Loaded {
    Missing,
    Found(Record),
    Corrupt(String),
}

pub fn load(data: &Path, stage: &str, partition: &str) -> Loaded {
    load_at(&record_path(data, stage, partition), stage, partition)
}

/// The folder of the shards of a stage partition (`--shard`, `--merge`):
/// `<data>/_shards/<stage>/<partition>`.
pub fn shards_dir(data: &Path, stage: &str, partition: &str) -> PathBuf {
    let mut p = data.join(SHARDS).join(stage);
    if !partition.is_empty() {
        p = p.join(partition);
    }
    p
}

/// The folder of shard `index` of `count`: its record and lock, and its
/// tables under `tables/`.
pub fn shard_dir(data: &Path, stage: &str, partition: &str, index: u32, count: u32) -> PathBuf {
    shards_dir(data, stage, partition).join(format!("shard-{index}-of-{count}"))
}

/// Where the shards' tables and records live until they are merged.
pub const SHARDS: &str = "_shards";

/// A record at `path` that must belong to `stage` and `partition`.
pub fn load_at(path: &Path, stage: &str, partition: &str) -> Loaded {
    let text = match fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Loaded::Missing,
        Err(e) => return Loaded::Corrupt(format!("{}: {e}", path.display())),
    };
    match serde_json::from_str::<Record>(&text) {
        Ok(ref r) if let Some(e) = r.outputs.iter().find(|e| !plain_relative(&e.path)) => {
            Loaded::Corrupt(format!(
                "{}: output `{}` is no path inside the data folder",
                path.display(),
                e.path
            ))
        }
        Ok(r) if r.format == FORMAT && r.stage == stage && r.partition == partition => Loaded::Found(r),
        Ok(r) if r.format != FORMAT => Loaded::Corrupt(format!(
            "{}: record format {} (this build writes {FORMAT})",
            path.display(),
            r.format
        )),
        Ok(_) => Loaded::Corrupt(format!("{}: record belongs to another partition", path.display())),
        Err(e) => Loaded::Corrupt(format!("{}: unreadable record ({e})", path.display())),
    }
}

/// Whether `path` (a record's output) names a file below the data folder:
/// relative, and with no `..`, `.` or root in it. A record is only ever
/// written so; one that is not was damaged, and its paths are never read
/// or removed.
pub fn plain_relative(path: &str) -> bool {
    !path.is_empty()
        && Path::new(path)
            .components()
            .all(|c| matches!(c, std::path::Component::Normal(_)))
}

/// Whether the folder of `file` (under `data`) is really inside `data`,
/// no link on the way leading out: the one test before removing a file a
/// record names.
pub fn really_inside(data: &Path, file: &Path) -> bool {
    match (data.canonicalize(), file.parent().map(Path::canonicalize)) {
        (Ok(root), Some(Ok(folder))) => folder.starts_with(root),
        _ => false,
    }
}

/// Writes a record atomically (temporary file + rename).
pub fn store(data: &Path, record: &Record) -> std::io::Result<()> {
    store_at(&record_path(data, &record.stage, &record.partition), record)
}

/// Writes a record atomically at `path` (a shard's, say).
pub fn store_at(path: &Path, record: &Record) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(record).expect("records always serialise");
    crate::table::write_atomic(path, text.as_bytes())
}

/// One setting that differs between a record and the config: its dotted
/// path, and its value before and after (`None` where it is absent).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SettingChange {
    pub key: String,
    pub old: Option<serde_json::Value>,
    pub new: Option<serde_json::Value>,
}

impl std::fmt::Display for SettingChange {
    /// `key: old → new`, each value as JSON cut to 40 characters.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let show = |v: &Option<serde_json::Value>| match v {
            None => "(none)".to_string(),
            Some(v) => crate::ui::clip(&v.to_string(), 40),
        };
        write!(f, "{}: {} → {}", self.key, show(&self.old), show(&self.new))
    }
}

/// The settings that differ between two settings objects, by dotted path
/// (nested tables walked), with both values, for `status` messages.
pub fn changed_settings(old: &serde_json::Value, new: &serde_json::Value) -> Vec<SettingChange> {
    fn walk(
        prefix: &str,
        a: Option<&serde_json::Value>,
        b: Option<&serde_json::Value>,
        out: &mut Vec<SettingChange>,
    ) {
        match (a, b) {
            (Some(serde_json::Value::Object(a)), Some(serde_json::Value::Object(b))) => {
                let keys: BTreeMap<&String, ()> = a.keys().chain(b.keys()).map(|k| (k, ())).collect();
                for k in keys.keys() {
                    let name = if prefix.is_empty() {
                        k.to_string()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    walk(&name, a.get(*k), b.get(*k), out);
                }
            }
            _ if a != b => out.push(SettingChange {
                key: if prefix.is_empty() {
                    "(settings)".into()
                } else {
                    prefix.to_string()
                },
                old: a.cloned(),
                new: b.cloned(),
            }),
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk("", Some(old), Some(new), &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn changed_settings_names_nested_keys() {
        let a = json!({"p": 0.95, "q": {"x": 1, "y": 2}});
        let b = json!({"p": 0.9, "q": {"x": 1, "y": 3}, "r": true});
        let changed = changed_settings(&a, &b);
        let keys: Vec<&str> = changed.iter().map(|c| c.key.as_str()).collect();
        assert_eq!(keys, ["p", "q.y", "r"]);
        let text: Vec<String> = changed.iter().map(ToString::to_string).collect();
        assert_eq!(text, ["p: 0.95 → 0.9", "q.y: 2 → 3", "r: (none) → true"]);
        assert!(changed_settings(&a, &a).is_empty());
    }

    #[test]
    fn stored_settings_are_canonical_whatever_the_key_order() {
        // Two settings objects that differ only in key order (at two
        // levels) are the same settings, and are stored as the same bytes,
        // with keys sorted, so a record's text never depends on the order a
        // config was written in.
        let a: serde_json::Value = serde_json::from_str(r#"{"b":1,"a":{"d":[2,1],"c":true}}"#).unwrap();
        let b: serde_json::Value = serde_json::from_str(r#"{"a":{"c":true,"d":[2,1]},"b":1}"#).unwrap();
        assert!(changed_settings(&a, &b).is_empty());
        let dir = std::env::temp_dir().join(format!("blindspots-manifest-{}", std::process::id()));
        let texts: Vec<String> = [a, b]
            .into_iter()
            .enumerate()
            .map(|(k, settings)| {
                let data = dir.join(k.to_string());
                let record = Record {
                    format: FORMAT,
                    stage: "s".into(),
                    partition: "k=v".into(),
                    version: 1,
                    settings,
                    inputs: Vec::new(),
                    outputs: Vec::new(),
                };
                store(&data, &record).unwrap();
                assert!(matches!(load(&data, "s", "k=v"), Loaded::Found(r) if r == record));
                fs::read_to_string(record_path(&data, "s", "k=v")).unwrap()
            })
            .collect();
        let _ = fs::remove_dir_all(&dir);
        assert_eq!(texts[0], texts[1]);
        let compact: String = texts[0].split_whitespace().collect();
        assert!(
            compact.contains(r#""settings":{"a":{"c":true,"d":[2,1]},"b":1}"#),
            "{}",
            texts[0]
        );
    }
}
