//! Helpers shared by the integration tests (each test file that uses them
//! declares `mod common;`).

use std::fs;
use std::path::Path;
use std::sync::Arc;

/// A Parquet file of these columns, written with Arrow directly (any type,
/// and names the project's own tables never repeat).
pub fn write_arrow(path: &Path, columns: &[(&str, arrow_array::ArrayRef)]) {
    write_arrow_with(path, columns, None);
}

/// [`write_arrow`] with the writer's properties (compression, say).
pub fn write_arrow_with(
    path: &Path,
    columns: &[(&str, arrow_array::ArrayRef)],
    props: Option<parquet::file::properties::WriterProperties>,
) {
    use arrow_schema::{Field, Schema};
    let fields: Vec<Field> = columns
        .iter()
        .map(|(n, a)| Field::new(*n, a.data_type().clone(), false))
        .collect();
    let batch = arrow_array::RecordBatch::try_new(
        Arc::new(Schema::new(fields)),
        columns.iter().map(|(_, a)| a.clone()).collect(),
    )
    .unwrap();
    let mut buf = Vec::new();
    let mut w = parquet::arrow::ArrowWriter::try_new(&mut buf, batch.schema(), props).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
    fs::write(path, buf).unwrap();
}

/// A scratch folder under the system's temporary folder, removed on drop.
#[allow(dead_code)] // not every test crate uses it
pub struct Dir(pub std::path::PathBuf);

#[allow(dead_code)]
impl Dir {
    /// `blindspots-<prefix>-<name>-<pid>`, empty.
    pub fn new(prefix: &str, name: &str) -> Dir {
        let d = std::env::temp_dir().join(format!("blindspots-{prefix}-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        Dir(d)
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.0);
    }
}
