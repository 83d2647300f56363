//! `snakefile`: the pipeline as a Snakemake workflow, so that a cluster
//! scheduler (SLURM, Kubernetes, or any through Snakemake's cluster-generic
//! executor) runs its partitions as jobs. The graph is the pipeline's: one
//! rule per stage, one job per partition (its keys are the rule's
//! wildcards). A job's inputs are the tables of the partitions it reads,
//! their manifest records and the external files it hashes; its outputs
//! are its own tables, its record and (for a report) its folder of files.
//!
//! The manifest stays the authority on freshness. A job runs
//! `STAGE --single -p key=value…`: the runner reruns the partition only when
//! its record says it is stale, and returns at once otherwise. The job then
//! touches its outputs, so that Snakemake's own rule ("rerun when an input
//! is newer than an output") sees it done: a rerun upstream makes every
//! downstream job run once, and each of those does work only when its
//! inputs' contents changed. The outputs are marked `update()`, so
//! Snakemake does not delete them before the job (which would make the
//! manifest rerun a fresh partition). Mtimes mean nothing to the manifest
//! (it hashes a file whose stat changed and finds it the same), so
//! touching changes no freshness.
//!
//! With [`Filesystem::Storage`] the jobs share no folder: Snakemake
//! downloads each job's inputs from object storage into a folder of the
//! job's own and uploads its outputs. Each job then runs `--isolated` (what
//! it reads is checked against its records, what those read is not looked
//! for), finds its data folder from where its record's local copy lies,
//! and the outputs are plain (nothing is kept between jobs to update).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::{
    BASE_MEMORY, Input, Partition, Pipeline, PipelineConfig, files_dir, inputs_of, recorded_settings,
    shard_table_path, table_path,
};
use crate::manifest;

/// What the generated jobs call and with which global options.
pub struct SnakefileOptions {
    /// The program, as the jobs should call it (an absolute path by default).
    pub program: PathBuf,
    pub config: PathBuf,
    pub data: PathBuf,
    /// `--set` overrides, passed on to every job.
    pub sets: Vec<(String, String)>,
    pub filesystem: Filesystem,
}

/// A Python string literal (JSON's escapes are Python's for these).
fn py(s: &str) -> String {
    serde_json::to_string(s).expect("a string serialises")
}

/// A word for `sh`, single-quoted unless plain.
fn sh(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// Literal text inside a Snakemake `shell` template: braces doubled.
fn template(s: &str) -> String {
    s.replace('{', "{{").replace('}', "}}")
}

/// Whether every job sees one filesystem (the data folder shared) or only
/// object storage (each job's inputs downloaded into a folder of its own,
/// its outputs uploaded: `--shared-fs-usage none`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Filesystem {
    Shared,
    Storage,
}

/// A job's declared files: the patterns of what it writes (its record
/// first) and how many folders its record lies below the data folder.
struct JobFiles {
    outputs: Vec<String>,
    depth: usize,
}

/// How many folders `record` lies below `data` (the file's own name counted).
fn depth_below(data: &Path, record: &Path) -> usize {
    record.components().count() - data.components().count()
}

impl<C: PipelineConfig> Pipeline<C> {
    /// The Snakefile of this pipeline under `cfg`.
    pub fn snakefile(&self, cfg: &C, o: &SnakefileOptions) -> anyhow::Result<String> {
        let data = o.data.as_path();
        if o.filesystem == Filesystem::Storage
            && (data.is_absolute()
                || data
                    .components()
                    .any(|c| !matches!(c, std::path::Component::Normal(_))))
        {
            anyhow::bail!(
                "--data {}: with --storage the data folder must be a plain relative path (its objects are named \
                 by it under the storage prefix), e.g. --data data",
                data.display()
            );
        }
        // Which stage writes each table, for the records of a partition's inputs.
        let writer: BTreeMap<&str, &str> = self
            .stages()
            .iter()
            .flat_map(|s| s.writes().into_iter().map(move |t| (t.name, s.name())))
            .collect();
        let record = |stage: &str, part: &str| manifest::record_path(data, stage, part);
        let text = |p: &Path| p.to_string_lossy().into_owned();
        // Shared: a job updates its outputs in place (Snakemake would delete
        // them first, and the manifest would then rerun a fresh partition).
        let kept = |p: String| match o.filesystem {
            Filesystem::Shared => format!("update({})", p),
            Filesystem::Storage => p,
        };

        let mut out = String::new();
        let mode = match o.filesystem {
            Filesystem::Shared => "a shared filesystem: run Snakemake from the folder it was generated in",
            Filesystem::Storage => {
                "object storage (--storage): run Snakemake with --default-storage-provider, \
                 --default-storage-prefix and --shared-fs-usage none"
            }
        };
        let _ = writeln!(
            out,
            "# Generated by `{} snakefile` from {}: regenerate it after changing the study, do not edit.\n\
             # For {mode}.\n\
             # Each job runs one partition (`STAGE --single -p key=value`): its inputs are the tables it\n\
             # reads and their records, its outputs its tables and its record. The manifest under the\n\
             # data folder decides whether it has work to do, so a fresh partition returns at once.\n\
             import os\n",
            self.program(),
            o.config.display()
        );
        let mut global = vec![
            sh(&o.program.to_string_lossy()),
            "--config".into(),
            sh(&o.config.to_string_lossy()),
        ];
        for (k, v) in &o.sets {
            global.push("--set".into());
            global.push(sh(&format!("{k}={v}")));
        }
        let _ = writeln!(out, "BLINDSPOTS = {}\n", py(&global.join(" ")));
        let _ = writeln!(
            out,
            "def data_of(record, depth):\n    \
                 \"\"\"The data folder a job's record lies `depth` folders below (a local copy under storage).\"\"\"\n    \
                 for _ in range(depth):\n        record = os.path.dirname(record)\n    \
                 return record or \".\"\n"
        );
        let _ = writeln!(
            out,
            "# The threads of a job of a stage that spreads a partition over threads\n\
             # (`snakemake --config threads=N`; Snakemake caps them at --cores).\n\
             THREADS = int(config.get(\"threads\", 4))\n"
        );
        if o.filesystem == Filesystem::Storage && self.stages().iter().any(|s| !s.files_about().is_empty()) {
            // The report's folder is a directory() output. The S3 plugin
            // (0.3.6) remembers that such a folder was absent when the
            // workflow started, and then misses it once its job uploaded it:
            // make it look again.
            let _ = writeln!(
                out,
                "# snakemake-storage-plugin-s3 (0.3.6) caches that a folder output was absent before its\n\
                 # job ran, and then finds it missing after: check folders afresh each time.\n\
                 try:\n    \
                     from snakemake_storage_plugin_s3 import StorageObject as _S3Object\n\
                 except ImportError:\n    \
                     _S3Object = None\n\
                 if _S3Object is not None and not getattr(_S3Object, \"_blindspots_fresh_dirs\", False):\n    \
                     _cached_is_dir = _S3Object.is_dir\n\n    \
                     def _fresh_is_dir(self):\n        \
                         self._is_dir = None\n        \
                         return _cached_is_dir(self)\n\n    \
                     _S3Object.is_dir = _fresh_is_dir\n    \
                     _S3Object._blindspots_fresh_dirs = True\n"
            );
        }
        let isolated = match o.filesystem {
            Filesystem::Shared => "",
            Filesystem::Storage => " --isolated",
        };

        let mut all = Vec::new();
        for stage in self.stages() {
            let name = stage.name();
            let keys = stage.partition_keys();
            let parts: Vec<Partition> = stage.partitions(cfg);
            let mut inputs: BTreeMap<String, Vec<String>> = BTreeMap::new();
            let mut memory: BTreeMap<String, u64> = BTreeMap::new();
            let mut settings: BTreeMap<String, String> = BTreeMap::new();
            for p in &parts {
                // What the manifest would rerun the partition for, as a
                // param: Snakemake reruns a job whose params changed.
                let recorded = recorded_settings(stage.as_ref(), cfg, p);
                let fingerprint = format!("{} {}", stage.version(), recorded);
                settings.insert(
                    p.path(),
                    manifest::hash_bytes(fingerprint.as_bytes())[..16].to_string(),
                );
                let mut files: Vec<String> = Vec::new();
                for i in inputs_of(stage.as_ref(), cfg, p) {
                    match i {
                        Input::Table { table, partition } => {
                            if let Some(w) = writer.get(table.name) {
                                files.push(py(&text(&record(w, &partition.path()))));
                            }
                            files.push(py(&text(&table_path(data, table, &partition))));
                        }
                        // Outside the data folder: at this path on every node.
                        Input::File(f) => files.push(format!("local({})", py(&text(&f)))),
                    }
                }
                let mut seen = std::collections::BTreeSet::new();
                files.retain(|f| seen.insert(f.clone()));
                let path = p.path();
                all.push(text(&record(name, &path)));
                memory.insert(
                    path.clone(),
                    (stage.memory(cfg, p) + BASE_MEMORY).div_ceil(1 << 20),
                );
                inputs.insert(path, files);
            }
            let ident = name.replace('-', "_");
            let pattern: String = keys
                .iter()
                .map(|k| format!("{k}={{{k}}}"))
                .collect::<Vec<_>>()
                .join("/");
            let _ = writeln!(out, "INPUTS_{ident} = {{");
            for (k, v) in &inputs {
                let _ = writeln!(out, "    {}: [{}],", py(k), v.join(", "));
            }
            let _ = writeln!(out, "}}");
            let _ = writeln!(out, "SETTINGS_{ident} = {{");
            for (k, v) in &settings {
                let _ = writeln!(out, "    {}: {},", py(k), py(v));
            }
            let _ = writeln!(out, "}}");
            let _ = writeln!(out, "MEM_MB_{ident} = {{");
            for (k, v) in &memory {
                let _ = writeln!(out, "    {}: {v},", py(k));
            }
            let _ = writeln!(out, "}}\n");
            let key_of = if keys.is_empty() {
                "\"\"".to_string()
            } else {
                format!("{}.format(**wc)", py(&pattern))
            };
            // The partition's own files, as patterns over its keys.
            let pattern_part = Partition(keys.iter().map(|k| (k.to_string(), format!("{{{k}}}"))).collect());
            let own =
                JobFiles {
                    outputs: std::iter::once(text(&record(name, &pattern)))
                        .chain(
                            stage
                                .writes()
                                .iter()
                                .map(|t| text(&table_path(data, t, &pattern_part))),
                        )
                        .map(|f| py(&f))
                        .chain((!stage.files_about().is_empty()).then(|| {
                            format!("directory({})", py(&text(&files_dir(data, name, &pattern_part))))
                        }))
                        .collect(),
                    depth: depth_below(data, &record(name, &pattern)),
                };
            let filters: String = keys
                .iter()
                .map(|k| format!(" -p {k}={{wildcards.{k}}}"))
                .collect();
            let threads = if stage.parallel_inside() { "THREADS" } else { "1" };
            let constraints: Vec<String> = keys.iter().map(|k| format!("{k}=r\"[^/]+\"")).collect();
            let shards = if stage.shardable() { cfg.shards(name) } else { 1 };
            let rule = |out: &mut String,
                        rule: &str,
                        input: &str,
                        files: &JobFiles,
                        wrap: &dyn Fn(String) -> String,
                        constraints: &[String],
                        run: &str| {
                let _ = writeln!(out, "rule {rule}:");
                let _ = writeln!(out, "    input: {input}");
                let outputs: Vec<String> = files.outputs.iter().cloned().map(wrap).collect();
                let _ = writeln!(out, "    output: {}", outputs.join(", "));
                if !constraints.is_empty() {
                    let _ = writeln!(out, "    wildcard_constraints: {}", constraints.join(", "));
                }
                let _ = writeln!(out, "    threads: {threads}");
                let _ = writeln!(out, "    resources: mem_mb=lambda wc: MEM_MB_{ident}[{key_of}]");
                let _ = writeln!(
                    out,
                    "    params: data=lambda wc, output: data_of(output[0], {}), settings=lambda wc: SETTINGS_{ident}[{key_of}]",
                    files.depth
                );
                // Then every output is newer than every input, for
                // Snakemake's mtime rule (the manifest trusts content, not
                // mtimes); a shard job of a fresh partition leaves its
                // outputs empty, and the merge then ignores them.
                let _ = writeln!(
                    out,
                    "    shell: \"RAYON_NUM_THREADS={{threads}} {{BLINDSPOTS}} --data {{params.data:q}} -q {} {run}{isolated}{} && \
                     for f in {{output:q}}; do mkdir -p \\\"$(dirname \\\"$f\\\")\\\" && touch \\\"$f\\\"; done\"\n",
                    template(name),
                    filters
                );
            };
            // The description above the rule: Snakemake's parser stumbles
            // over an apostrophe in a comment inside one.
            let _ = writeln!(out, "# {}: {}", name, stage.about());
            let own_inputs = format!("INPUTS_{ident}[{key_of}]");
            if shards > 1 {
                // One job per shard, then the merge (the rule named after
                // the stage). The shards' files are temporary: the merge
                // removes them once their tables are in.
                let dir = manifest::shard_dir(data, name, &pattern, 0, shards);
                let shard = |p: PathBuf| text(&p).replace("shard-0-of-", "shard-{shard}-of-");
                let files = JobFiles {
                    outputs: std::iter::once(shard(dir.join("record.json")))
                        .chain(stage.writes().iter().map(|t| shard(shard_table_path(&dir, t))))
                        .map(|f| py(&f))
                        .collect(),
                    depth: depth_below(data, &dir.join("record.json")),
                };
                let _ = writeln!(out, "SHARDS_{ident} = [{}]\n", files.outputs.join(", "));
                let mut c = constraints.clone();
                c.push("shard=r\"[0-9]+\"".into());
                rule(
                    &mut out,
                    &format!("{ident}_shard"),
                    &format!("lambda wc: {own_inputs}"),
                    &files,
                    &|f| format!("temp({f})"),
                    &c,
                    &format!("--shard {{wildcards.shard}}/{shards}"),
                );
                let _ = writeln!(out, "# {name}: the merge of each partition's {shards} shards");
                let input = format!(
                    "lambda wc: {own_inputs} + [f.format(**wc, shard=k) for k in range({shards}) for f in SHARDS_{ident}]"
                );
                rule(
                    &mut out,
                    &ident,
                    &input,
                    &own,
                    &kept,
                    &constraints,
                    &format!("--merge {shards}"),
                );
            } else {
                rule(
                    &mut out,
                    &ident,
                    &format!("lambda wc: {own_inputs}"),
                    &own,
                    &kept,
                    &constraints,
                    "--single",
                );
            }
        }
        let list: Vec<String> = all.iter().map(|f| format!("    {},", py(f))).collect();
        // The list outside the rule: Snakemake's rule parser takes a
        // bracket closed on its own line for the next keyword.
        let _ = writeln!(
            out,
            "# Every partition of the study.\nALL = [\n{}\n]\n\nrule all:\n    default_target: True\n    input: ALL",
            list.join("\n")
        );
        Ok(out)
    }
}
