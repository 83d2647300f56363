//! The on-disk table format: fixed Arrow schemas, Parquet files, atomic writes.
//!
//! Every table the pipeline writes is described once, as a static [`TableSpec`]
//! (name, documentation, columns with explicit types). Stages build and read
//! [`Frame`]s, plain column vectors checked against a spec; only this module
//! knows Arrow and Parquet. It does not know about stages, partitions or the
//! manifest: it turns frames into bytes and bytes into frames, and says
//! exactly which file and which column is wrong when it cannot.
//!
//! Arrow implementation: arrow-rs (`arrow-array` + `parquet`), not polars.
//! The pipeline only needs columnar IO, not a query engine, and arrow-rs
//! builds in a fraction of polars' time on two cores.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{
    Array, ArrayRef, BooleanArray, Float64Array, Int32Array, Int64Array, LargeStringArray, RecordBatch,
    StringArray, StringViewArray,
};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;

/// The logical type of a column. Each maps to exactly one Arrow type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DType {
    I32,
    I64,
    F64,
    Bool,
    Str,
}

impl DType {
    fn arrow(self) -> DataType {
        match self {
            DType::I32 => DataType::Int32,
            DType::I64 => DataType::Int64,
            DType::F64 => DataType::Float64,
            DType::Bool => DataType::Boolean,
            DType::Str => DataType::Utf8,
        }
    }

    /// Whether a file's column of Arrow type `t` is read as this type: its
    /// own, and for strings each of Arrow's three layouts (Polars writes
    /// large or view strings).
    fn reads(self, t: &DataType) -> bool {
        match self {
            DType::Str => matches!(t, DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View),
            _ => *t == self.arrow(),
        }
    }

    /// The name used in documentation and error messages (Polars' names).
    pub fn name(self) -> &'static str {
        match self {
            DType::I32 => "Int32",
            DType::I64 => "Int64",
            DType::F64 => "Float64",
            DType::Bool => "Boolean",
            DType::Str => "String",
        }
    }
}

/// One column of a table: its name, type, whether it may hold nulls, and what
/// it means.
#[derive(Clone, Copy, Debug)]
pub struct ColumnSpec {
    pub name: &'static str,
    pub dtype: DType,
    pub nullable: bool,
    pub doc: &'static str,
}

/// Whether a column of `dtype` may hold nulls in a table ([`col_null`]).
const fn nullable_type(dtype: DType) -> bool {
    matches!(dtype, DType::F64)
}

/// Shorthand for a non-nullable column.
pub const fn col(name: &'static str, dtype: DType, doc: &'static str) -> ColumnSpec {
    ColumnSpec {
        name,
        dtype,
        nullable: false,
        doc,
    }
}

/// Shorthand for a nullable column. Only Float64 columns may be nullable:
/// theirs is the one decoded form that keeps a null (`Column::OptF64`), so
/// a nullable column of another type would read its nulls back as 0, false
/// or "" (a spec that asks for one does not compile).
pub const fn col_null(name: &'static str, dtype: DType, doc: &'static str) -> ColumnSpec {
    assert!(nullable_type(dtype), "only Float64 columns may be nullable");
    ColumnSpec {
        name,
        dtype,
        nullable: true,
        doc,
    }
}

/// The name of the placeholder column that stands for a domain's state
/// components (one Int32 column each, named as in docs/METHOD.md §2).
pub const COMPONENTS: &str = "<state components>";

/// A table's fixed schema. `name` is also the table's folder under the data
/// directory. A spec may hold the [`COMPONENTS`] placeholder; it is then a
/// family of schemas, one per domain, made concrete by
/// [`TableSpec::with_components`] before any IO.
#[derive(Debug)]
pub struct TableSpec {
    pub name: &'static str,
    pub doc: &'static str,
    pub columns: &'static [ColumnSpec],
}

// Table names are unique in a pipeline, so a name identifies a spec.
impl PartialEq for TableSpec {
    fn eq(&self, other: &Self) -> bool {
        self.name == other.name
    }
}
impl Eq for TableSpec {}

impl TableSpec {
    pub fn arrow_schema(&self) -> Schema {
        Schema::new(
            self.columns
                .iter()
                .map(|c| Field::new(c.name, c.dtype.arrow(), c.nullable))
                .collect::<Vec<_>>(),
        )
    }

    /// This spec with the [`COMPONENTS`] placeholder replaced by one Int32
    /// column per name. The result is built once per (table, names) and
    /// lives for the whole process, like the static specs.
    pub fn with_components(&'static self, names: &[&'static str]) -> &'static TableSpec {
        self.with_placeholder(
            COMPONENTS,
            DType::I32,
            "state component (docs/METHOD.md §2)",
            names,
        )
    }

    /// This spec with its column `placeholder` replaced by one column of
    /// type `dtype` per name (documented as `doc`). Cached per table,
    /// placeholder and names, so each concrete spec is made once.
    pub fn with_placeholder(
        &'static self,
        placeholder: &'static str,
        dtype: DType,
        doc: &'static str,
        names: &[&'static str],
    ) -> &'static TableSpec {
        use std::collections::HashMap;
        use std::sync::{Mutex, OnceLock};
        type Cache = Mutex<HashMap<(&'static str, &'static str, Vec<&'static str>), &'static TableSpec>>;
        static CACHE: OnceLock<Cache> = OnceLock::new();
        let cache = CACHE.get_or_init(Default::default);
        let mut cache = cache.lock().unwrap_or_else(|e| e.into_inner());
        cache
            .entry((self.name, placeholder, names.to_vec()))
            .or_insert_with(|| {
                let mut columns = Vec::with_capacity(self.columns.len() + names.len());
                for c in self.columns {
                    if c.name == placeholder {
                        columns.extend(names.iter().map(|&n| col(n, dtype, doc)));
                    } else {
                        columns.push(*c);
                    }
                }
                Box::leak(Box::new(TableSpec {
                    name: self.name,
                    doc: self.doc,
                    columns: Box::leak(columns.into_boxed_slice()),
                }))
            })
    }

    /// This spec restricted to the columns named (kept in spec order), for
    /// reading only what a stage needs. Cached like `with_components`.
    pub fn project(&'static self, names: &[&str]) -> &'static TableSpec {
        use std::collections::HashMap;
        use std::sync::{Mutex, OnceLock};
        type Cache = Mutex<HashMap<(usize, Vec<String>), &'static TableSpec>>;
        static CACHE: OnceLock<Cache> = OnceLock::new();
        let key = (
            self as *const TableSpec as usize,
            names.iter().map(|n| n.to_string()).collect(),
        );
        let cache = CACHE.get_or_init(Default::default);
        let mut cache = cache.lock().unwrap_or_else(|e| e.into_inner());
        cache.entry(key).or_insert_with(|| {
            let columns: Vec<ColumnSpec> = self
                .columns
                .iter()
                .filter(|c| names.contains(&c.name))
                .copied()
                .collect();
            assert_eq!(
                columns.len(),
                names.len(),
                "table `{}` lacks some of {names:?}",
                self.name
            );
            Box::leak(Box::new(TableSpec {
                name: self.name,
                doc: self.doc,
                columns: Box::leak(columns.into_boxed_slice()),
            }))
        })
    }

    /// A Markdown section documenting the table (used for data/README.md).
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "### `{}`\n\n{}\n\n| column | type | null | meaning |\n|---|---|---|---|\n",
            self.name, self.doc
        );
        for c in self.columns {
            s.push_str(&format!(
                "| `{}` | {} | {} | {} |\n",
                c.name,
                if c.name == COMPONENTS {
                    "Int32 each"
                } else {
                    c.dtype.name()
                },
                if c.nullable { "yes" } else { "no" },
                c.doc
            ));
        }
        s
    }
}

/// Column data. Nullable columns use the `Opt` variants.
#[derive(Clone, Debug, PartialEq)]
pub enum Column {
    I32(Vec<i32>),
    I64(Vec<i64>),
    F64(Vec<f64>),
    OptF64(Vec<Option<f64>>),
    Bool(Vec<bool>),
    Str(Vec<String>),
    /// A string column written from runs: each value and how many rows in a
    /// row it fills. It encodes exactly as the `Str` column of the expanded
    /// values, without a heap string per row (for columns that repeat one
    /// value per cell over millions of rows). Frames read back hold `Str`.
    StrRuns(Vec<(String, usize)>),
}

impl Column {
    pub fn len(&self) -> usize {
        match self {
            Column::I32(v) => v.len(),
            Column::I64(v) => v.len(),
            Column::F64(v) => v.len(),
            Column::OptF64(v) => v.len(),
            Column::Bool(v) => v.len(),
            Column::Str(v) => v.len(),
            Column::StrRuns(v) => v.iter().map(|(_, n)| n).sum(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Moves the rows from `at` on into a column of their own.
    fn split_off(&mut self, at: usize) -> Column {
        match self {
            Column::I32(v) => Column::I32(v.split_off(at)),
            Column::I64(v) => Column::I64(v.split_off(at)),
            Column::F64(v) => Column::F64(v.split_off(at)),
            Column::OptF64(v) => Column::OptF64(v.split_off(at)),
            Column::Bool(v) => Column::Bool(v.split_off(at)),
            Column::Str(v) => Column::Str(v.split_off(at)),
            Column::StrRuns(runs) => {
                let mut start = 0;
                for i in 0..runs.len() {
                    let n = runs[i].1;
                    if start + n > at {
                        let mut tail = runs.split_off(i);
                        let kept = at - start;
                        if kept > 0 {
                            tail[0].1 -= kept;
                            runs.push((tail[0].0.clone(), kept));
                        }
                        return Column::StrRuns(tail);
                    }
                    start += n;
                }
                Column::StrRuns(Vec::new())
            }
        }
    }

    /// Appends `other`'s rows (a column of the same type); `false`, and
    /// nothing appended, when the types differ.
    fn append(&mut self, other: Column) -> bool {
        match (self, other) {
            (Column::I32(a), Column::I32(b)) => a.extend(b),
            (Column::I64(a), Column::I64(b)) => a.extend(b),
            (Column::F64(a), Column::F64(b)) => a.extend(b),
            (Column::OptF64(a), Column::OptF64(b)) => a.extend(b),
            (Column::Bool(a), Column::Bool(b)) => a.extend(b),
            (Column::Str(a), Column::Str(b)) => a.extend(b),
            (Column::StrRuns(a), Column::StrRuns(b)) => a.extend(b),
            _ => return false,
        }
        true
    }

    fn dtype(&self) -> DType {
        match self {
            Column::I32(_) => DType::I32,
            Column::I64(_) => DType::I64,
            Column::F64(_) | Column::OptF64(_) => DType::F64,
            Column::Bool(_) => DType::Bool,
            Column::Str(_) | Column::StrRuns(_) => DType::Str,
        }
    }

    /// The column as an Arrow array, taking its buffer where the layouts
    /// agree (numbers), so that encoding a large frame does not copy it.
    fn into_arrow(self) -> ArrayRef {
        match self {
            Column::I32(v) => Arc::new(Int32Array::from(v)),
            Column::I64(v) => Arc::new(Int64Array::from(v)),
            Column::F64(v) => Arc::new(Float64Array::from(v)),
            Column::OptF64(v) => Arc::new(Float64Array::from(v)),
            Column::Bool(v) => Arc::new(BooleanArray::from(v)),
            Column::Str(v) => Arc::new(StringArray::from_iter_values(v.iter())),
            Column::StrRuns(v) => Arc::new(runs_array(&v)),
        }
    }
}

fn runs_array(runs: &[(String, usize)]) -> StringArray {
    StringArray::from_iter_values(runs.iter().flat_map(|(s, n)| std::iter::repeat_n(s.as_str(), *n)))
}

/// Errors about tables, each naming the file (and column) concerned.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// The reason is in the message, not a source (so an error chain does
    /// not say it twice).
    #[error("{path}: cannot read: {reason}")]
    Io { path: PathBuf, reason: std::io::Error },
    #[error("{path}: not a readable Parquet file ({message})")]
    Corrupt { path: PathBuf, message: String },
    #[error("{path}: column `{column}` is missing; table `{table}` expects it as {expected}")]
    MissingColumn {
        path: PathBuf,
        table: &'static str,
        column: &'static str,
        expected: &'static str,
    },
    #[error("{path}: column `{column}` has type {found}; table `{table}` expects {expected}")]
    WrongType {
        path: PathBuf,
        table: &'static str,
        column: String,
        found: String,
        expected: &'static str,
    },
    #[error("{path}: column `{column}` holds nulls; table `{table}` does not allow them there")]
    UnexpectedNull {
        path: PathBuf,
        table: &'static str,
        column: String,
    },
    #[error("{path}: unexpected column `{column}`; table `{table}` has exactly: {expected}")]
    ExtraColumn {
        path: PathBuf,
        table: &'static str,
        column: String,
        expected: String,
    },
    #[error("{0}")]
    Input(String),
    #[error("table `{table}`: {message}")]
    Shape { table: &'static str, message: String },
}

/// A table in memory: one vector per column of its spec, all the same length.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub spec: &'static TableSpec,
    columns: Vec<Column>,
}

impl Frame {
    /// Builds a frame, checking names, order, types and lengths against `spec`.
    pub fn new(spec: &'static TableSpec, columns: Vec<(&str, Column)>) -> Result<Frame, TableError> {
        let shape = |message: String| TableError::Shape {
            table: spec.name,
            message,
        };
        if columns.len() != spec.columns.len() {
            return Err(shape(format!(
                "{} columns given, the schema has {}",
                columns.len(),
                spec.columns.len()
            )));
        }
        let n = columns.first().map_or(0, |c| c.1.len());
        let mut out = Vec::with_capacity(columns.len());
        for ((name, column), cs) in columns.into_iter().zip(spec.columns) {
            if name != cs.name {
                return Err(shape(format!(
                    "column `{name}` given where `{}` belongs",
                    cs.name
                )));
            }
            if column.dtype() != cs.dtype {
                return Err(shape(format!(
                    "column `{name}` is {}, the schema says {}",
                    column.dtype().name(),
                    cs.dtype.name()
                )));
            }
            if matches!(column, Column::OptF64(_)) && !cs.nullable {
                return Err(shape(format!("column `{name}` is not nullable")));
            }
            if column.len() != n {
                return Err(shape(format!(
                    "column `{name}` has {} rows, expected {n}",
                    column.len()
                )));
            }
            out.push(column);
        }
        Ok(Frame { spec, columns: out })
    }

    pub fn len(&self) -> usize {
        self.columns.first().map_or(0, Column::len)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn column(&self, name: &str) -> &Column {
        let i = self
            .spec
            .columns
            .iter()
            .position(|c| c.name == name)
            .unwrap_or_else(|| panic!("table `{}` has no column `{name}`", self.spec.name));
        &self.columns[i]
    }

    // Typed accessors. The frame was checked against its spec when built or
    // read, so asking for a column the spec does not have, or with the wrong
    // type, is a programming error in the stage and panics with its name.
    pub fn i32(&self, name: &str) -> &[i32] {
        match self.column(name) {
            Column::I32(v) => v,
            other => panic!("column `{name}` is {:?}, not Int32", other.dtype()),
        }
    }
    pub fn i64(&self, name: &str) -> &[i64] {
        match self.column(name) {
            Column::I64(v) => v,
            other => panic!("column `{name}` is {:?}, not Int64", other.dtype()),
        }
    }
    pub fn f64(&self, name: &str) -> &[f64] {
        match self.column(name) {
            Column::F64(v) => v,
            other => panic!("column `{name}` is {:?}, not non-null Float64", other.dtype()),
        }
    }
    pub fn opt_f64(&self, name: &str) -> &[Option<f64>] {
        match self.column(name) {
            Column::OptF64(v) => v,
            other => panic!("column `{name}` is {:?}, not nullable Float64", other.dtype()),
        }
    }
    pub fn bool(&self, name: &str) -> &[bool] {
        match self.column(name) {
            Column::Bool(v) => v,
            other => panic!("column `{name}` is {:?}, not Boolean", other.dtype()),
        }
    }
    pub fn str(&self, name: &str) -> &[String] {
        match self.column(name) {
            Column::Str(v) => v,
            other => panic!("column `{name}` is {:?}, not String", other.dtype()),
        }
    }
}

/// The rows of `frames` (of one spec, at least one frame) one after
/// another, each frame freed once its rows are in.
pub fn concat(frames: Vec<Frame>) -> Result<Frame, TableError> {
    let mut frames = frames.into_iter();
    let mut first = frames.next().expect("at least one frame");
    for f in frames {
        first.append(f)?;
    }
    Ok(first)
}

impl Frame {
    /// Appends the rows of `other`, a frame of the same table, freeing it.
    pub fn append(&mut self, other: Frame) -> Result<(), TableError> {
        let spec = self.spec;
        if other.spec.name != spec.name {
            return Err(TableError::Shape {
                table: spec.name,
                message: format!("cannot append rows of table `{}`", other.spec.name),
            });
        }
        for (into, from) in self.columns.iter_mut().zip(other.columns) {
            if !into.append(from) {
                return Err(TableError::Shape {
                    table: spec.name,
                    message: "frames of one table differ in a column's type".into(),
                });
            }
        }
        Ok(())
    }

    /// Moves the rows from `at` on into a frame of their own.
    fn split_off(&mut self, at: usize) -> Frame {
        Frame {
            spec: self.spec,
            columns: self.columns.iter_mut().map(|c| c.split_off(at)).collect(),
        }
    }
}

/// A spec made at run time (for tables whose columns depend on the data,
/// like the report's summaries). Leaked like the cached specs: a process
/// makes a handful.
pub fn dynamic_spec(name: &str, columns: &[(String, DType, bool)]) -> &'static TableSpec {
    let leak = |s: &str| -> &'static str { Box::leak(s.to_string().into_boxed_str()) };
    let cols: Vec<ColumnSpec> = columns
        .iter()
        .inspect(|(n, t, nullable)| {
            assert!(
                !nullable || nullable_type(*t),
                "column `{n}` of `{name}`: only Float64 columns may be nullable"
            )
        })
        .map(|(n, t, nullable)| ColumnSpec {
            name: leak(n),
            dtype: *t,
            nullable: *nullable,
            doc: "",
        })
        .collect();
    Box::leak(Box::new(TableSpec {
        name: leak(name),
        doc: "",
        columns: Box::leak(cols.into_boxed_slice()),
    }))
}

/// Serialises a frame to Parquet bytes. Deterministic: the same frame always
/// gives the same bytes (no timestamps or host names are embedded).
pub fn encode(frame: &Frame) -> Vec<u8> {
    encode_owned(frame.clone())
}

/// A frame as CSV (RFC 4180, as `read_user_table` reads it): a header
/// line, then a line per row; numbers as Rust prints them (the shortest
/// text that reads back to the same value; a float keeps its point, so
/// `1.0` reads back as a float), booleans as `true`/`false`,
/// nulls empty, and a string holding a comma, a quote or a line break in
/// quotes.
pub fn encode_csv(frame: &Frame) -> Vec<u8> {
    fn field(out: &mut String, s: &str) {
        if s.contains([',', '"', '\n', '\r']) || s.trim() != s {
            out.push('"');
            out.push_str(&s.replace('"', "\"\""));
            out.push('"');
        } else {
            out.push_str(s);
        }
    }
    let mut out = String::new();
    for (i, c) in frame.spec.columns.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        field(&mut out, c.name);
    }
    out.push('\n');
    let runs: Vec<Option<Vec<&str>>> = frame
        .columns
        .iter()
        .map(|c| match c {
            Column::StrRuns(r) => Some(
                r.iter()
                    .flat_map(|(s, n)| std::iter::repeat_n(s.as_str(), *n))
                    .collect(),
            ),
            _ => None,
        })
        .collect();
    for row in 0..frame.len() {
        for (i, c) in frame.columns.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            match c {
                Column::I32(v) => out.push_str(&v[row].to_string()),
                Column::I64(v) => out.push_str(&v[row].to_string()),
                Column::F64(v) => out.push_str(&format!("{:?}", v[row])),
                Column::OptF64(v) => {
                    if let Some(x) = v[row] {
                        out.push_str(&format!("{x:?}"));
                    }
                }
                Column::Bool(v) => out.push_str(if v[row] { "true" } else { "false" }),
                Column::Str(v) => field(&mut out, &v[row]),
                Column::StrRuns(_) => field(&mut out, runs[i].as_ref().expect("expanded")[row]),
            }
        }
        out.push('\n');
    }
    out.into_bytes()
}

/// A frame as the file `path` names: CSV when it ends in `.csv` (as a
/// user's table is read), else Parquet.
pub fn encode_for(path: &Path, frame: &Frame) -> Vec<u8> {
    if is_csv(path) {
        encode_csv(frame)
    } else {
        encode(frame)
    }
}

/// [`encode`], consuming the frame: its number columns become the Arrow
/// arrays without a copy, and are freed as soon as the bytes are made.
pub fn encode_owned(frame: Frame) -> Vec<u8> {
    let mut w = TableWriter::new(frame.spec);
    w.push(frame).expect("a frame is of its own table");
    w.finish().into_bytes()
}

/// Rows per row group of every table written (the Parquet writer's
/// default, fixed here): a table pushed to a [`TableWriter`] in pieces is
/// the file one write of all its rows gives, byte for byte.
pub const ROW_GROUP_ROWS: usize = 1024 * 1024;

/// A table written to Parquet a row group at a time, for tables too large
/// to hold whole in memory: rows are pushed in any pieces, and each row
/// group is encoded as soon as it is full, in one write of exactly
/// [`ROW_GROUP_ROWS`] rows (the Parquet writer's page boundaries depend on
/// how its input is cut, so it is always cut so). The bytes depend only on
/// the rows, never on the pieces they came in.
pub struct TableWriter {
    spec: &'static TableSpec,
    writer: ArrowWriter<Vec<u8>>,
    /// Rows of the row group being filled (fewer than `ROW_GROUP_ROWS`).
    pending: Option<Frame>,
}

impl TableWriter {
    pub fn new(spec: &'static TableSpec) -> TableWriter {
        let props = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .set_created_by(concat!("blindspots ", env!("CARGO_PKG_VERSION")).to_string())
            .set_max_row_group_row_count(Some(ROW_GROUP_ROWS))
            // Row-group statistics only: page-level ones cost a fifth of the
            // encoding time of a large table and no reader here uses them.
            .set_statistics_enabled(parquet::file::properties::EnabledStatistics::Chunk)
            .build();
        let writer = ArrowWriter::try_new(Vec::new(), Arc::new(spec.arrow_schema()), Some(props))
            .expect("a fixed schema is always writable");
        TableWriter {
            spec,
            writer,
            pending: None,
        }
    }

    /// Appends `frame`'s rows (a frame of this writer's table), encoding
    /// every row group they fill.
    pub fn push(&mut self, frame: Frame) -> Result<(), TableError> {
        if frame.spec.name != self.spec.name {
            return Err(TableError::Shape {
                table: self.spec.name,
                message: format!("cannot append rows of table `{}`", frame.spec.name),
            });
        }
        // The file's schema is the writer's spec: rows of a spec of the same
        // name but other columns (a placeholder made concrete otherwise)
        // would give it another.
        let shape = |s: &TableSpec| -> Vec<(&str, DType, bool)> {
            s.columns.iter().map(|c| (c.name, c.dtype, c.nullable)).collect()
        };
        if shape(frame.spec) != shape(self.spec) {
            return Err(TableError::Shape {
                table: self.spec.name,
                message: format!(
                    "cannot append rows with columns {:?}; the table's are {:?}",
                    shape(frame.spec),
                    shape(self.spec)
                ),
            });
        }
        let mut rows = match self.pending.take() {
            Some(mut p) => {
                p.append(frame)?;
                p
            }
            None => frame,
        };
        while rows.len() >= ROW_GROUP_ROWS {
            let rest = rows.split_off(ROW_GROUP_ROWS);
            self.write(rows);
            rows = rest;
        }
        self.pending = Some(rows);
        Ok(())
    }

    fn write(&mut self, rows: Frame) {
        let schema = Arc::new(rows.spec.arrow_schema());
        let arrays = rows.columns.into_iter().map(Column::into_arrow).collect();
        let batch = RecordBatch::try_new(schema, arrays).expect("frame was checked against its spec");
        self.writer.write(&batch).expect("writing to memory cannot fail");
    }

    /// The table's bytes, with its last (partial) row group.
    pub fn finish(mut self) -> Table {
        if let Some(rows) = self.pending.take()
            && !rows.is_empty()
        {
            self.write(rows);
        }
        let bytes = self.writer.into_inner().expect("writing to memory cannot fail");
        Table::Encoded {
            spec: self.spec,
            bytes,
        }
    }
}

/// A table a stage returns: its rows, or its Parquet bytes already made
/// ([`TableWriter`], for tables too large to hold as rows).
#[derive(Debug)]
pub enum Table {
    Rows(Frame),
    Encoded {
        spec: &'static TableSpec,
        bytes: Vec<u8>,
    },
}

impl Table {
    pub fn spec(&self) -> &'static TableSpec {
        match self {
            Table::Rows(f) => f.spec,
            Table::Encoded { spec, .. } => spec,
        }
    }

    /// The table's Parquet bytes.
    pub fn into_bytes(self) -> Vec<u8> {
        match self {
            Table::Rows(f) => encode_owned(f),
            Table::Encoded { bytes, .. } => bytes,
        }
    }
}

impl From<Frame> for Table {
    fn from(f: Frame) -> Table {
        Table::Rows(f)
    }
}

/// Writes `bytes` to `path` atomically: a temporary file in the same folder,
/// flushed to disk, then renamed over the target. Readers see the old file or
/// the new one, never a partial one. The temporary name does not end in
/// `.parquet`, so globs like `**/*.parquet` never pick it up.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().expect("output paths have a parent folder");
    fs::create_dir_all(dir)?;
    let name = path
        .file_name()
        .expect("output paths name a file")
        .to_string_lossy();
    let tmp = dir.join(format!(".{name}.tmp.{}", std::process::id()));
    let result = (|| {
        let mut f = fs::File::create(&tmp)?;
        let (first, rest) = bytes.split_at(bytes.len() / 2);
        f.write_all(first)?;
        if let Some(pause) = write_pause() {
            std::thread::sleep(pause);
        }
        f.write_all(rest)?;
        f.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// A test seam: with `BLINDSPOTS_TEST_WRITE_PAUSE_MS` set, every atomic
/// write pauses that long halfway, so that a test's kills can land while a
/// temporary file is half written. Unset (always, outside tests), nothing
/// pauses.
fn write_pause() -> Option<std::time::Duration> {
    static PAUSE: std::sync::OnceLock<Option<std::time::Duration>> = std::sync::OnceLock::new();
    *PAUSE.get_or_init(|| {
        std::env::var("BLINDSPOTS_TEST_WRITE_PAUSE_MS")
            .ok()
            .and_then(|v| v.parse().ok())
            .map(std::time::Duration::from_millis)
    })
}

/// Whether a file name is one of [`write_atomic`]'s temporary files.
pub fn is_temporary(name: &str) -> bool {
    name.starts_with('.') && name.contains(".tmp.")
}

/// Removes temporary files left in `dir` by a process that was killed mid-write.
pub fn remove_stale_temporaries(dir: &Path) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        if is_temporary(&e.file_name().to_string_lossy()) {
            let _ = fs::remove_file(e.path());
        }
    }
}

/// Reads a Parquet file and checks it against `spec`: every column present
/// with its type, no others, no nulls where none are allowed.
pub fn read(path: &Path, spec: &'static TableSpec) -> Result<Frame, TableError> {
    read_columns(path, spec, None)
}

/// Like [`read`], but decodes only `columns` (all when `None`); the file's
/// whole schema is still checked. The frame's spec is `spec.project(columns)`.
pub fn read_columns(
    path: &Path,
    spec: &'static TableSpec,
    columns: Option<&[&str]>,
) -> Result<Frame, TableError> {
    TableReader::open(path, spec, columns)?.whole()
}

/// The most bytes a file the user names may hold (1 GiB): a table of
/// states or labels, a Q table, a visit log.
pub const MAX_INPUT_FILE: u64 = 1 << 30;

/// Reads a file the user names: a regular file (a device or a FIFO would
/// be read for ever) of at most [`MAX_INPUT_FILE`] bytes.
pub fn read_input_file(path: &Path) -> Result<Vec<u8>, TableError> {
    let meta = fs::metadata(path).map_err(io_error(path))?;
    if !meta.is_file() {
        return Err(TableError::Input(format!(
            "{}: not a regular file; expected a file",
            path.display()
        )));
    }
    if meta.len() > MAX_INPUT_FILE {
        return Err(TableError::Input(format!(
            "{}: {} bytes; an input file may hold at most {MAX_INPUT_FILE} bytes (1 GiB)",
            path.display(),
            meta.len()
        )));
    }
    fs::read(path).map_err(io_error(path))
}

/// The error for an I/O failure on `path`, for `map_err`.
fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> TableError + '_ {
    move |reason| TableError::Io {
        path: path.to_path_buf(),
        reason,
    }
}

/// The number of rows of a Parquet file and its column names, from its
/// footer alone.
pub fn footer(path: &Path) -> Result<(u64, Vec<String>), TableError> {
    let file = fs::File::open(path).map_err(io_error(path))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| TableError::Corrupt {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let names = builder
        .schema()
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .collect();
    Ok((builder.metadata().file_metadata().num_rows().max(0) as u64, names))
}

/// Decodes Parquet bytes (named `path` in errors) against `spec`.
pub fn decode(path: &Path, bytes: &[u8], spec: &'static TableSpec) -> Result<Frame, TableError> {
    decode_columns(path, bytes, spec, None)
}

fn decode_columns(
    path: &Path,
    bytes: &[u8],
    spec: &'static TableSpec,
    columns: Option<&[&str]>,
) -> Result<Frame, TableError> {
    TableReader::new(path, bytes::Bytes::copy_from_slice(bytes), spec, columns)?.whole()
}

/// A table read a batch of rows at a time (some thousands), for tables too
/// large to hold whole as rows: each item a frame of the next rows, its
/// schema checked first as [`read`] checks it.
pub struct TableReader {
    path: PathBuf,
    /// The table's spec, and the columns read (`spec.project`).
    full: &'static TableSpec,
    pub spec: &'static TableSpec,
    pub n_rows: usize,
    batches: parquet::arrow::arrow_reader::ParquetRecordBatchReader,
}

impl TableReader {
    /// Reads the file at `path` as table `spec` (the columns named, or all).
    pub fn open(
        path: &Path,
        spec: &'static TableSpec,
        columns: Option<&[&str]>,
    ) -> Result<TableReader, TableError> {
        let bytes = fs::read(path).map_err(io_error(path))?;
        TableReader::new(path, bytes::Bytes::from(bytes), spec, columns)
    }

    fn new(
        path: &Path,
        bytes: bytes::Bytes,
        spec: &'static TableSpec,
        columns: Option<&[&str]>,
    ) -> Result<TableReader, TableError> {
        let corrupt = |e: parquet::errors::ParquetError| TableError::Corrupt {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let builder = ParquetRecordBatchReaderBuilder::try_new(bytes).map_err(corrupt)?;
        check_schema(path, builder.schema(), spec)?;
        let n_rows = builder.metadata().file_metadata().num_rows().max(0) as usize;
        let out_spec = match columns {
            Some(names) => spec.project(names),
            None => spec,
        };
        let indices: Vec<usize> = out_spec
            .columns
            .iter()
            .map(|c| {
                spec.columns
                    .iter()
                    .position(|d| d.name == c.name)
                    .expect("projected from spec")
            })
            .collect();
        let mask = parquet::arrow::ProjectionMask::roots(builder.parquet_schema(), indices);
        let batches = builder.with_projection(mask).build().map_err(corrupt)?;
        Ok(TableReader {
            path: path.to_path_buf(),
            full: spec,
            spec: out_spec,
            n_rows,
            batches,
        })
    }
}

impl TableReader {
    /// Every remaining row as one frame, batch by batch into its columns,
    /// so that the decoded Arrow batches and the frame are never both
    /// whole in memory.
    pub fn whole(self) -> Result<Frame, TableError> {
        let spec = self.spec;
        let mut out: Vec<Column> = spec
            .columns
            .iter()
            .map(|cs| empty_column(cs, self.n_rows))
            .collect();
        for b in self {
            for (into, from) in out.iter_mut().zip(b?.columns) {
                into.append(from);
            }
        }
        Frame::new(spec, spec.columns.iter().map(|c| c.name).zip(out).collect())
    }
}

impl Iterator for TableReader {
    type Item = Result<Frame, TableError>;

    fn next(&mut self) -> Option<Self::Item> {
        let b = match self.batches.next()? {
            Ok(b) => b,
            Err(e) => {
                return Some(Err(TableError::Corrupt {
                    path: self.path.clone(),
                    message: e.to_string(),
                }));
            }
        };
        let mut columns = Vec::with_capacity(self.spec.columns.len());
        for (i, cs) in self.spec.columns.iter().enumerate() {
            let a = b.column(i).as_ref();
            if !cs.nullable && a.null_count() > 0 {
                return Some(Err(TableError::UnexpectedNull {
                    path: self.path.clone(),
                    table: self.full.name,
                    column: cs.name.to_string(),
                }));
            }
            let mut c = empty_column(cs, a.len());
            append(a, &mut c);
            columns.push(c);
        }
        Some(Ok(Frame {
            spec: self.spec,
            columns,
        }))
    }
}

/// An empty column of `cs`'s type, with room for `n` values.
fn empty_column(cs: &ColumnSpec, n: usize) -> Column {
    match (cs.dtype, cs.nullable) {
        (DType::I32, _) => Column::I32(Vec::with_capacity(n)),
        (DType::I64, _) => Column::I64(Vec::with_capacity(n)),
        (DType::F64, false) => Column::F64(Vec::with_capacity(n)),
        (DType::F64, true) => Column::OptF64(Vec::with_capacity(n)),
        (DType::Bool, _) => Column::Bool(Vec::with_capacity(n)),
        (DType::Str, _) => Column::Str(Vec::with_capacity(n)),
    }
}

/// Appends one decoded array (of the type the schema check found) to its
/// column.
fn append(a: &dyn Array, out: &mut Column) {
    fn cast<T: 'static>(a: &dyn Array) -> &T {
        a.as_any().downcast_ref::<T>().expect("schema was checked")
    }
    match out {
        Column::I32(v) => v.extend_from_slice(cast::<Int32Array>(a).values()),
        Column::I64(v) => v.extend_from_slice(cast::<Int64Array>(a).values()),
        Column::F64(v) => v.extend_from_slice(cast::<Float64Array>(a).values()),
        Column::OptF64(v) => v.extend(cast::<Float64Array>(a).iter()),
        Column::Bool(v) => v.extend(cast::<BooleanArray>(a).values().iter()),
        Column::Str(v) => {
            let text = |s: Option<&str>| s.unwrap_or("").to_string();
            match a.data_type() {
                DataType::LargeUtf8 => v.extend(cast::<LargeStringArray>(a).iter().map(text)),
                DataType::Utf8View => v.extend(cast::<StringViewArray>(a).iter().map(text)),
                _ => v.extend(cast::<StringArray>(a).iter().map(text)),
            }
        }
        Column::StrRuns(_) => unreachable!("decoded strings are Str"),
    }
}

/// A Parquet column's type as users see it in Polars (`String`, not
/// Arrow's `Utf8`, `LargeUtf8` or `Utf8View`), for errors.
pub(crate) fn type_name(t: &DataType) -> String {
    match t {
        DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View => "String".into(),
        DataType::Binary | DataType::LargeBinary | DataType::BinaryView | DataType::FixedSizeBinary(_) => {
            "Binary".into()
        }
        DataType::Date32 | DataType::Date64 => "Date".into(),
        DataType::Timestamp(..) => "Datetime".into(),
        DataType::Dictionary(_, v)
            if matches!(**v, DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View) =>
        {
            "Categorical".into()
        }
        DataType::List(_) | DataType::LargeList(_) | DataType::ListView(_) | DataType::LargeListView(_) => {
            "List".into()
        }
        DataType::Struct(_) => "Struct".into(),
        DataType::Decimal32(..)
        | DataType::Decimal64(..)
        | DataType::Decimal128(..)
        | DataType::Decimal256(..) => "Decimal".into(),
        other => other.to_string(),
    }
}

fn check_schema(path: &Path, schema: &Schema, spec: &'static TableSpec) -> Result<(), TableError> {
    for cs in spec.columns {
        match schema.field_with_name(cs.name) {
            Err(_) => {
                return Err(TableError::MissingColumn {
                    path: path.to_path_buf(),
                    table: spec.name,
                    column: cs.name,
                    expected: cs.dtype.name(),
                });
            }
            Ok(f) if !cs.dtype.reads(f.data_type()) => {
                return Err(TableError::WrongType {
                    path: path.to_path_buf(),
                    table: spec.name,
                    column: cs.name.to_string(),
                    found: type_name(f.data_type()),
                    expected: cs.dtype.name(),
                });
            }
            Ok(_) => {}
        }
    }
    let expected = || spec.columns.iter().map(|c| c.name).collect::<Vec<_>>().join(", ");
    for (i, f) in schema.fields().iter().enumerate() {
        if spec.columns.get(i).map(|c| c.name) != Some(f.name().as_str()) {
            return Err(TableError::ExtraColumn {
                path: path.to_path_buf(),
                table: spec.name,
                column: f.name().clone(),
                expected: expected(),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[should_panic(expected = "only Float64 columns may be nullable")]
    fn a_nullable_column_of_a_type_that_cannot_keep_its_nulls_is_refused() {
        // An Int32 column decodes to plain integers: its nulls would read
        // back as 0, so no spec may declare one nullable.
        dynamic_spec("counts", &[("n".into(), DType::I32, true)]);
    }

    #[test]
    fn a_column_of_the_wrong_type_is_named_with_polars_type_names() {
        // A table whose `id` holds strings: the message says String, as
        // Polars would, not Arrow's Utf8.
        let spec = dynamic_spec("demo", &[("id".into(), DType::Str, false)]);
        let f = Frame::new(spec, vec![("id", Column::Str(vec!["a".into()]))]).unwrap();
        static IDS: TableSpec = TableSpec {
            name: "demo",
            doc: "ids",
            columns: &[col("id", DType::I64, "row id")],
        };
        let e = decode(Path::new("t.parquet"), &encode(&f), &IDS)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "t.parquet: column `id` has type String; table `demo` expects Int64"
        );
        assert_eq!(type_name(&DataType::LargeUtf8), "String");
        assert_eq!(type_name(&DataType::Int16), "Int16");
    }

    #[test]
    fn a_table_written_in_pieces_is_the_table_written_at_once() {
        // Across row-group boundaries, and whatever the pieces: the bytes
        // depend on the rows alone (fit and a shard merge rely on it).
        static NUMS: TableSpec = TableSpec {
            name: "nums",
            doc: "numbers",
            columns: &[col("i", DType::I32, "a number"), col("x", DType::F64, "a value")],
        };
        let n = 2 * ROW_GROUP_ROWS + 12_345;
        let frame = |from: usize, to: usize| {
            Frame::new(
                &NUMS,
                vec![
                    ("i", Column::I32((from..to).map(|i| (i % 1000) as i32).collect())),
                    ("x", Column::F64((from..to).map(|i| i as f64 * 0.5).collect())),
                ],
            )
            .unwrap()
        };
        let whole = encode(&frame(0, n));
        let cuts = [
            0,
            1,
            ROW_GROUP_ROWS - 1,
            ROW_GROUP_ROWS + 7,
            2 * ROW_GROUP_ROWS,
            n,
        ];
        let mut w = TableWriter::new(&NUMS);
        for c in cuts.windows(2) {
            w.push(frame(c[0], c[1])).unwrap();
        }
        assert!(w.finish().into_bytes() == whole, "the pieces' bytes differ");
        let groups = ParquetRecordBatchReaderBuilder::try_new(bytes::Bytes::from(whole.clone()))
            .unwrap()
            .metadata()
            .num_row_groups();
        assert_eq!(groups, 3);
        let back = decode(Path::new("t.parquet"), &whole, &NUMS).unwrap();
        assert_eq!(back.len(), n);
        assert_eq!(back.i32("i")[n - 1], ((n - 1) % 1000) as i32);
        // A frame of another table is refused.
        let mut w = TableWriter::new(&NUMS);
        let other = Frame::new(
            dynamic_spec("other", &[("i".into(), DType::I32, false)]),
            vec![("i", Column::I32(vec![1]))],
        )
        .unwrap();
        assert!(w.push(other).is_err());
        // So is one of the same name with other columns, first or later.
        let narrower = || {
            Frame::new(
                dynamic_spec("nums", &[("i".into(), DType::I32, false)]),
                vec![("i", Column::I32(vec![1]))],
            )
            .unwrap()
        };
        let e = w.push(narrower()).unwrap_err().to_string();
        assert!(e.contains("cannot append rows with columns"), "{e}");
        w.push(frame(0, 2)).unwrap();
        assert!(w.push(narrower()).is_err());
    }

    #[test]
    fn strings_are_read_in_each_of_arrows_layouts() {
        // Polars writes large or view strings; a table rewritten by it is
        // still the tool's.
        static TAGS: TableSpec = TableSpec {
            name: "tags",
            doc: "tags",
            columns: &[col("tag", DType::Str, "a tag")],
        };
        let arrays: [ArrayRef; 3] = [
            Arc::new(StringArray::from(vec!["a", "b"])),
            Arc::new(LargeStringArray::from(vec!["a", "b"])),
            Arc::new(StringViewArray::from(vec!["a", "b"])),
        ];
        for a in arrays {
            let schema = Arc::new(Schema::new(vec![Field::new("tag", a.data_type().clone(), false)]));
            let batch = RecordBatch::try_new(schema.clone(), vec![a]).unwrap();
            let mut buf = Vec::new();
            let mut w = ArrowWriter::try_new(&mut buf, schema, None).unwrap();
            w.write(&batch).unwrap();
            w.close().unwrap();
            let f = decode(Path::new("t.parquet"), &buf, &TAGS).unwrap();
            assert_eq!(f.str("tag"), ["a", "b"]);
        }
    }

    static DEMO: TableSpec = TableSpec {
        name: "demo",
        doc: "A demo table.",
        columns: &[
            col("id", DType::I64, "row id"),
            col("x", DType::F64, "a value"),
            col_null("m", DType::F64, "a metric"),
            col("ok", DType::Bool, "a flag"),
            col("tag", DType::Str, "a tag"),
        ],
    };

    static OTHER: TableSpec = TableSpec {
        name: "other",
        doc: "Same columns, one of another type.",
        columns: &[
            col("id", DType::I64, "row id"),
            col("x", DType::I32, "a value"),
            col_null("m", DType::F64, "a metric"),
            col("ok", DType::Bool, "a flag"),
            col("tag", DType::Str, "a tag"),
        ],
    };

    fn demo() -> Frame {
        Frame::new(
            &DEMO,
            vec![
                ("id", Column::I64(vec![1, 2, 3])),
                ("x", Column::F64(vec![0.5, -1.0, 2.25])),
                ("m", Column::OptF64(vec![Some(1.0), None, Some(3.0)])),
                ("ok", Column::Bool(vec![true, false, true])),
                ("tag", Column::Str(vec!["a".into(), "b".into(), "".into()])),
            ],
        )
        .unwrap()
    }

    #[test]
    fn round_trip_is_lossless_and_deterministic() {
        let f = demo();
        let bytes = encode(&f);
        assert_eq!(bytes, encode(&f), "same frame, same bytes");
        assert_eq!(
            bytes,
            encode_owned(f.clone()),
            "consuming the frame changes no byte"
        );
        let back = decode(Path::new("mem.parquet"), &bytes, &DEMO).unwrap();
        assert_eq!(back, f);
    }

    #[test]
    fn a_string_column_from_runs_writes_the_bytes_of_its_expanded_values() {
        let with = |tag: Column| {
            Frame::new(
                &DEMO,
                vec![
                    ("id", Column::I64(vec![1, 2, 3, 4])),
                    ("x", Column::F64(vec![0.5, -1.0, 2.25, 0.0])),
                    ("m", Column::OptF64(vec![None; 4])),
                    ("ok", Column::Bool(vec![true; 4])),
                    ("tag", tag),
                ],
            )
            .unwrap()
        };
        let plain = with(Column::Str(["a", "a", "a", "b"].map(String::from).to_vec()));
        let runs = with(Column::StrRuns(vec![("a".into(), 3), ("b".into(), 1)]));
        assert_eq!(encode(&runs), encode(&plain));
        assert_eq!(encode_owned(runs.clone()), encode(&plain));
        // Read back, it is a plain string column.
        let back = decode(Path::new("r"), &encode(&runs), &DEMO).unwrap();
        assert_eq!(back.str("tag"), ["a", "a", "a", "b"]);
        // A run count that disagrees with the other columns is refused.
        let short = Frame::new(
            &DEMO,
            vec![
                ("id", Column::I64(vec![1, 2])),
                ("x", Column::F64(vec![0.5, -1.0])),
                ("m", Column::OptF64(vec![None; 2])),
                ("ok", Column::Bool(vec![true; 2])),
                ("tag", Column::StrRuns(vec![("a".into(), 3)])),
            ],
        );
        assert!(short.is_err());
    }

    #[test]
    fn projection_decodes_only_the_columns_asked_for() {
        let bytes = encode(&demo());
        let f = decode_columns(Path::new("m"), &bytes, &DEMO, Some(&["tag", "id"])).unwrap();
        assert_eq!(
            f.spec.columns.iter().map(|c| c.name).collect::<Vec<_>>(),
            ["id", "tag"]
        );
        assert_eq!(f.i64("id"), [1, 2, 3]);
        assert_eq!(f.str("tag")[1], "b");
        // The whole schema is still checked.
        assert!(decode_columns(Path::new("m"), &bytes, &OTHER, Some(&["id"])).is_err());
    }

    #[test]
    fn wrong_type_names_file_and_column() {
        let bytes = encode(&demo());
        let err = decode(Path::new("t/x.parquet"), &bytes, &OTHER)
            .unwrap_err()
            .to_string();
        assert!(err.contains("t/x.parquet"), "{err}");
        assert!(err.contains("`x`") && err.contains("Int32"), "{err}");
    }

    #[test]
    fn corrupt_bytes_are_an_error_not_a_panic() {
        let mut bytes = encode(&demo());
        bytes.truncate(bytes.len() / 2);
        let err = decode(Path::new("c.parquet"), &bytes, &DEMO)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("c.parquet") && err.contains("not a readable Parquet"),
            "{err}"
        );
    }

    #[test]
    fn frame_rejects_columns_out_of_spec() {
        let e = Frame::new(&DEMO, vec![("id", Column::I64(vec![1]))]).unwrap_err();
        assert!(e.to_string().contains("1 columns given"));
    }
}

mod user;
pub(crate) use user::csv_number;
pub use user::{UserColumn, UserTable, is_csv, read_user_table};
