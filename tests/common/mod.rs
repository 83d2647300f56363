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
