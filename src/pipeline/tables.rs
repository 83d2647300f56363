//! `tables`: every table of the pipeline, where it is, and how much of it
//! is on disk (partitions written, rows, bytes).

use std::path::PathBuf;

use crate::table;

use super::{PipelineConfig, Session, table_path};

/// One table as it is on disk now.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TableInfo {
    pub table: String,
    /// The stage that writes it.
    pub stage: String,
    pub doc: String,
    /// Its partition keys (the stage's), in folder order.
    pub keys: Vec<String>,
    /// Partitions the config has, and how many of them have a file.
    pub partitions: usize,
    pub written: usize,
    /// Rows and bytes over the written files; files that cannot be read as
    /// Parquet count in `unreadable` instead.
    pub rows: u64,
    pub bytes: u64,
    pub unreadable: usize,
    /// Those files (relative to the data folder), each with why it cannot
    /// be read.
    pub unreadable_files: Vec<(String, String)>,
    /// Files (relative to the data folder) that are not what the run of
    /// their partition recorded: edited, swapped or put there since, or of
    /// a partition with no readable record. A glob over the table reads
    /// them too; `status` says why each partition is stale.
    pub altered_files: Vec<String>,
    /// Parquet files in the table's folder that belong to no partition of
    /// the config (a copied part-1.parquet, a dropped domain's tables, a
    /// file at the table's root): a glob over the table's folder reads them
    /// too, `gc` removes them. Relative to the data folder.
    pub stray_files: Vec<String>,
    /// A glob of its files, relative to the data folder, that Polars can
    /// scan as one table: where the files' columns differ by partition
    /// (state components per domain), those of one value of `schema_keys`.
    pub glob: String,
    /// The partition keys the files' columns depend on (empty: one schema).
    pub schema_keys: Vec<String>,
    /// Its columns as its spec declares them (the same source as
    /// data/README.md).
    pub columns: Vec<ColumnInfo>,
}

/// One declared column: name, type as data/README.md prints it (Int32,
/// Int64, Float64, Boolean, String), whether it may hold nulls.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ColumnInfo {
    pub name: String,
    #[serde(rename = "type")]
    pub dtype: String,
    pub nullable: bool,
}

impl<C: PipelineConfig> Session<'_, C> {
    /// Every table, in data-flow order of the stages that write them.
    pub fn tables(&self) -> Vec<TableInfo> {
        let mut out = Vec::new();
        for stage in self.pipeline.stages() {
            let parts = stage.partitions(self.cfg);
            for t in stage.writes() {
                let files: Vec<(&super::Partition, PathBuf)> = parts
                    .iter()
                    .map(|p| (p, table_path(&self.data, t, p)))
                    .filter(|(_, f)| f.is_file())
                    .collect();
                let mut info = TableInfo {
                    table: t.name.to_string(),
                    stage: stage.name().to_string(),
                    doc: doc_here(t.doc, stage.partition_keys(), self.pipeline.study()),
                    keys: stage.partition_keys().iter().map(|k| k.to_string()).collect(),
                    partitions: parts.len(),
                    written: files.len(),
                    rows: 0,
                    bytes: 0,
                    unreadable: 0,
                    unreadable_files: Vec::new(),
                    altered_files: Vec::new(),
                    stray_files: Vec::new(),
                    glob: if stage.partition_keys().is_empty() {
                        format!("{}/part-0.parquet", t.name)
                    } else {
                        format!("{}/**/*.parquet", t.name)
                    },
                    schema_keys: Vec::new(),
                    columns: t
                        .columns
                        .iter()
                        .flat_map(|c| {
                            let names = match self.cfg.placeholder_columns(c.name) {
                                Some(names) => names,
                                None => vec![c.name.to_string()],
                            };
                            names.into_iter().map(|name| ColumnInfo {
                                name,
                                dtype: c.dtype.name().to_string(),
                                nullable: c.nullable,
                            })
                        })
                        .collect(),
                };
                let own: std::collections::BTreeSet<PathBuf> =
                    parts.iter().map(|p| table_path(&self.data, t, p)).collect();
                info.stray_files = super::gc::walk(&self.data.join(t.name))
                    .into_iter()
                    .filter(|f| !own.contains(f) && f.extension().is_some_and(|e| e == "parquet"))
                    .map(|f| f.strip_prefix(&self.data).unwrap_or(&f).display().to_string())
                    .collect();
                info.stray_files.sort();
                let mut schemas: Vec<(&super::Partition, Vec<String>)> = Vec::new();
                for (p, f) in &files {
                    let at = f.strip_prefix(&self.data).unwrap_or(f).display().to_string();
                    let recorded = match crate::manifest::load(&self.data, stage.name(), &p.path()) {
                        crate::manifest::Loaded::Found(r) => r.outputs.into_iter().find(|e| e.path == at),
                        _ => None,
                    };
                    if matches!(
                        super::fresh::compare(f, recorded.as_ref()),
                        super::fresh::File::Changed | super::fresh::File::Unrecorded
                    ) {
                        info.altered_files.push(at.clone());
                    }
                    info.bytes += f.metadata().map_or(0, |m| m.len());
                    match table::footer(f) {
                        Ok((n, names)) => {
                            info.rows += n;
                            schemas.push((p, names));
                        }
                        Err(e) => {
                            info.unreadable += 1;
                            info.unreadable_files.push((at, e.to_string()));
                        }
                    }
                }
                let keys = stage.partition_keys();
                if let Some(n) = schema_prefix(&schemas, keys) {
                    let first = schemas[0].0;
                    let fixed: Vec<String> = keys[..n]
                        .iter()
                        .map(|k| format!("{k}={}", first.get(k)))
                        .collect();
                    let rest = if n == keys.len() {
                        "part-0.parquet"
                    } else {
                        "**/*.parquet"
                    };
                    info.glob = format!("{}/{}/{rest}", t.name, fixed.join("/"));
                    info.schema_keys = keys[..n].iter().map(|k| k.to_string()).collect();
                }
                out.push(info);
            }
        }
        out
    }
}

/// How many of the leading partition `keys` the files' columns depend on,
/// when they differ at all: the fewest whose values fix the columns.
fn schema_prefix(schemas: &[(&super::Partition, Vec<String>)], keys: &[&str]) -> Option<usize> {
    if schemas.iter().all(|(_, s)| *s == schemas[0].1) {
        return None;
    }
    (1..=keys.len()).find(|&n| {
        let mut by: std::collections::BTreeMap<Vec<&str>, &Vec<String>> = std::collections::BTreeMap::new();
        schemas.iter().all(|(p, s)| {
            let at: Vec<&str> = keys[..n].iter().map(|k| p.get(k)).collect();
            *by.entry(at).or_insert(s) == s
        })
    })
}

/// A table's description as this pipeline writes it. A spec shared by both
/// studies names the paper study's partition keys and simulator states; in
/// a pipeline whose stage has other keys, or a feedback study (no
/// simulator), the description says what is true there.
fn doc_here(doc: &str, keys: &[&str], study: &str) -> String {
    let mut doc = doc.to_string();
    if let Some(at) = doc.find("partition ") {
        let start = at + "partition ".len();
        let end = doc[start..]
            .find([';', ')', ','])
            .map_or(doc.len(), |i| start + i);
        let here = if keys.is_empty() {
            "none".to_string()
        } else {
            keys.join(" × ")
        };
        if doc[start..end]
            .split(" × ")
            .all(|k| !k.is_empty() && k.chars().all(|c| c.is_ascii_lowercase() || c == '_'))
        {
            doc.replace_range(start..end, &here);
        }
    }
    if study == "feedback" {
        doc = doc.replace("simulator state", "state");
    }
    doc
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_shared_description_names_this_pipelines_partition_and_states() {
        let doc = "Labels (stage `aggregate`, partition domain × oracle × type × method; see §5): one row per seen simulator state.";
        assert_eq!(
            super::doc_here(doc, &["domain", "oracle", "type", "method"], "paper"),
            doc
        );
        assert_eq!(
            super::doc_here(doc, &["method"], "feedback"),
            "Labels (stage `aggregate`, partition method; see §5): one row per seen state."
        );
    }
}
