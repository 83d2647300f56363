//! Tables users bring (the feedback study's states and feedback, the states
//! `predict` decides for, an imported Q table): Parquet or CSV, any column
//! types, read whole and typed per column, so that the caller can check
//! each column's values and name the row at fault.

use std::borrow::Cow;
use std::path::Path;

use arrow_array::types::*;
use arrow_array::{Array, BooleanArray, LargeStringArray, PrimitiveArray, StringArray, StringViewArray};
use parquet::arrow::arrow_reader::{ArrowReaderOptions, ParquetRecordBatchReaderBuilder};

use super::TableError;

/// One column of a user's table; `None` is a null (Parquet) or an empty
/// field (CSV).
#[derive(Clone, Debug, PartialEq)]
pub enum UserColumn {
    Int(Vec<Option<i64>>),
    Float(Vec<Option<f64>>),
    Bool(Vec<Option<bool>>),
    Str(Vec<Option<String>>),
    /// Dates, date-times and durations (Parquet): their type's name, and
    /// each value in the type's own unit (days, or ticks of its
    /// resolution), which orders them. Only a time column takes them.
    Time(String, Vec<Option<i64>>),
    /// A column of a type the tool never reads (a date, a list, unsigned
    /// integers beyond 2^63 - 1): its type's name, for errors, and its rows.
    Other(String, usize),
}

impl UserColumn {
    pub fn len(&self) -> usize {
        match self {
            UserColumn::Int(v) => v.len(),
            UserColumn::Float(v) => v.len(),
            UserColumn::Bool(v) => v.len(),
            UserColumn::Str(v) => v.len(),
            UserColumn::Time(_, v) => v.len(),
            UserColumn::Other(_, n) => *n,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The type's name in errors.
    pub fn type_name(&self) -> &str {
        match self {
            UserColumn::Int(_) => "integer",
            UserColumn::Float(_) => "float",
            UserColumn::Bool(_) => "boolean",
            UserColumn::Str(_) => "string",
            UserColumn::Time(t, _) | UserColumn::Other(t, _) => t,
        }
    }

    /// Row `i` as text, for errors.
    pub fn show(&self, i: usize) -> String {
        match self {
            UserColumn::Int(v) => v[i].map_or("null".into(), |x| x.to_string()),
            // `240.0`, not `240`: the value is a float's.
            UserColumn::Float(v) => v[i].map_or("null".into(), |x| format!("{x:?}")),
            UserColumn::Bool(v) => v[i].map_or("null".into(), |x| x.to_string()),
            UserColumn::Str(v) => v[i].as_ref().map_or("null".into(), |x| format!("{x:?}")),
            UserColumn::Time(t, v) => v[i].map_or("null".into(), |x| format!("a {t} value ({x})")),
            UserColumn::Other(t, _) => format!("a {t} value"),
        }
    }

    /// The first row of a column that should be numeric whose value is no
    /// number (nor empty): where it went wrong. `None` when every value is
    /// one (numbers as text), when there are no rows, and for a column of
    /// another type (a date), which is wrong by its type alone.
    fn first_non_number(&self) -> Option<usize> {
        if matches!(self, UserColumn::Other(..) | UserColumn::Time(..)) {
            return None;
        }
        (0..self.len()).find(|&i| {
            !self.is_null(i)
                && !matches!(self, UserColumn::Str(v) if v[i].as_deref().is_some_and(|s| csv_number(s).is_some()))
        })
    }

    pub fn is_null(&self, i: usize) -> bool {
        match self {
            UserColumn::Int(v) => v[i].is_none(),
            UserColumn::Float(v) => v[i].is_none(),
            UserColumn::Bool(v) => v[i].is_none(),
            UserColumn::Str(v) => v[i].is_none(),
            UserColumn::Time(_, v) => v[i].is_none(),
            UserColumn::Other(..) => false,
        }
    }
}

/// A user's table, read whole.
#[derive(Clone, Debug)]
pub struct UserTable {
    /// The file, for errors.
    pub origin: String,
    /// Rows are named by their line in a CSV file, by their index otherwise.
    lines: Option<Vec<usize>>,
    pub columns: Vec<(String, UserColumn)>,
    pub n_rows: usize,
}

impl UserTable {
    pub fn column(&self, name: &str) -> Option<&UserColumn> {
        self.columns.iter().find(|(n, _)| n == name).map(|(_, c)| c)
    }

    /// Column `name`, or an error naming the file, what the column is
    /// for (`what`: `input.features.2`, `an action index`) and the
    /// columns the table has.
    pub fn require(&self, name: &str, what: &str) -> Result<&UserColumn, TableError> {
        self.column(name).ok_or_else(|| {
            TableError::Input(format!(
                "{}: no column `{name}` ({what}); its columns are {}",
                self.origin,
                self.names().join(", ")
            ))
        })
    }

    pub fn names(&self) -> Vec<&str> {
        self.columns.iter().map(|(n, _)| n.as_str()).collect()
    }

    /// Why column `name`, `c`, which is not numbers, is refused: its first
    /// value that is no number, at its line or row, or else its type.
    pub fn not_numeric(&self, name: &str, c: &UserColumn, expected: &str) -> String {
        match c.first_non_number() {
            Some(i) => format!(
                "{}: column `{name}` is {} (a {} column); expected {expected}",
                self.place(i),
                c.show(i),
                c.type_name()
            ),
            None => format!(
                "column `{name}` is a {} column; expected {expected}",
                c.type_name()
            ),
        }
    }

    /// Where row `i` is: `line 12` of a CSV file, `row 10` of a Parquet file.
    pub fn place(&self, i: usize) -> String {
        match &self.lines {
            Some(l) => format!("line {}", l[i]),
            None => format!("row {i}"),
        }
    }
}

/// Whether a user's table at `path` is CSV: its name ends in `.csv` (any
/// case); anything else is Parquet.
pub fn is_csv(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"))
}

/// Reads a user's table from its bytes: CSV when the name ends in `.csv`,
/// else Parquet. Columns named twice are refused. The CSV columns named in
/// `text` (keys, observers) are read as the text they hold, never as
/// numbers, so `00240` stays `00240`.
pub fn read_user_table(path: &Path, bytes: &[u8], text: &[&str]) -> Result<UserTable, TableError> {
    let origin = path.display().to_string();
    let t = if is_csv(path) {
        read_csv(&origin, bytes, text)?
    } else if bytes.starts_with(b"PAR1") {
        read_parquet(path, bytes)?
    } else {
        return Err(TableError::Input(format!(
            "{origin}: neither a Parquet file nor named *.csv; expected a Parquet table or a CSV file with a header line"
        )));
    };
    for (i, (n, _)) in t.columns.iter().enumerate() {
        if let Some(j) = t.columns[..i].iter().position(|(m, _)| m == n) {
            return Err(TableError::Input(format!(
                "{origin}: column `{n}` appears twice (columns {} and {}); expected each name once",
                j + 1,
                i + 1
            )));
        }
    }
    Ok(t)
}

fn read_parquet(path: &Path, bytes: &[u8]) -> Result<UserTable, TableError> {
    let corrupt = |e: &dyn std::fmt::Display| TableError::Corrupt {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    // Without the embedded Arrow schema, strings read as Utf8 whichever
    // writer (Polars' views, pandas' large strings) made the file.
    let options = ArrowReaderOptions::new().with_skip_arrow_metadata(true);
    let builder =
        ParquetRecordBatchReaderBuilder::try_new_with_options(bytes::Bytes::copy_from_slice(bytes), options)
            .map_err(|e| corrupt(&e))?;
    let schema = builder.schema().clone();
    let mut columns: Vec<(String, UserColumn)> = schema
        .fields()
        .iter()
        .map(|f| {
            let t = f.data_type();
            let c = if t.is_integer() {
                UserColumn::Int(Vec::new())
            } else if t.is_floating() {
                UserColumn::Float(Vec::new())
            } else if *t == arrow_schema::DataType::Boolean {
                UserColumn::Bool(Vec::new())
            } else if matches!(
                t,
                arrow_schema::DataType::Date32
                    | arrow_schema::DataType::Date64
                    | arrow_schema::DataType::Timestamp(..)
                    | arrow_schema::DataType::Duration(_)
            ) {
                UserColumn::Time(super::type_name(t), Vec::new())
            } else if matches!(
                t,
                arrow_schema::DataType::Utf8
                    | arrow_schema::DataType::LargeUtf8
                    | arrow_schema::DataType::Utf8View
            ) {
                UserColumn::Str(Vec::new())
            } else {
                UserColumn::Other(super::type_name(t), 0)
            };
            (f.name().clone(), c)
        })
        .collect();
    let reader = builder.build().map_err(|e| corrupt(&e))?;
    let mut n_rows = 0;
    for b in reader {
        let b = b.map_err(|e| corrupt(&e))?;
        for (k, (_, col)) in columns.iter_mut().enumerate() {
            // An unsigned column with a value beyond the 64-bit signed
            // integers (a hash, say) is no number the tool can take; it is
            // refused only where a caller reads it, by its type.
            if append(b.column(k).as_ref(), col).is_err() {
                *col = UserColumn::Other("UInt64 (values beyond 2^63 - 1)".into(), n_rows + b.num_rows());
            }
        }
        n_rows += b.num_rows();
    }
    Ok(UserTable {
        origin: path.display().to_string(),
        lines: None,
        columns,
        n_rows,
    })
}

/// Appends an Arrow array to a column of its kind; an unsigned value above
/// `i64::MAX` is returned with its index in `a` (the column is then left
/// part-filled: the caller makes it [`UserColumn::Other`]).
fn append(a: &dyn Array, out: &mut UserColumn) -> Result<(), (usize, u64)> {
    fn prim<T: arrow_array::ArrowPrimitiveType, U>(
        a: &dyn Array,
        out: &mut Vec<Option<U>>,
        f: impl Fn(T::Native) -> U,
    ) -> bool {
        match a.as_any().downcast_ref::<PrimitiveArray<T>>() {
            Some(v) => {
                out.extend((0..v.len()).map(|i| (!v.is_null(i)).then(|| f(v.value(i)))));
                true
            }
            None => false,
        }
    }
    match out {
        UserColumn::Int(v) => {
            if let Some(u) = a.as_any().downcast_ref::<PrimitiveArray<UInt64Type>>() {
                for i in 0..u.len() {
                    v.push(if u.is_null(i) {
                        None
                    } else {
                        Some(i64::try_from(u.value(i)).map_err(|_| (i, u.value(i)))?)
                    });
                }
                return Ok(());
            }
            let _ = prim::<Int8Type, _>(a, v, i64::from)
                || prim::<Int16Type, _>(a, v, i64::from)
                || prim::<Int32Type, _>(a, v, i64::from)
                || prim::<Int64Type, _>(a, v, |x| x)
                || prim::<UInt8Type, _>(a, v, i64::from)
                || prim::<UInt16Type, _>(a, v, i64::from)
                || prim::<UInt32Type, _>(a, v, i64::from);
        }
        UserColumn::Float(v) => {
            let _ = prim::<Float16Type, _>(a, v, |x| x.to_f64())
                || prim::<Float32Type, _>(a, v, f64::from)
                || prim::<Float64Type, _>(a, v, |x| x);
        }
        UserColumn::Bool(v) => {
            if let Some(b) = a.as_any().downcast_ref::<BooleanArray>() {
                v.extend((0..b.len()).map(|i| (!b.is_null(i)).then(|| b.value(i))));
            }
        }
        UserColumn::Str(v) => {
            let any = a.as_any();
            if let Some(s) = any.downcast_ref::<StringArray>() {
                v.extend((0..s.len()).map(|i| (!s.is_null(i)).then(|| s.value(i).to_string())));
            } else if let Some(s) = any.downcast_ref::<LargeStringArray>() {
                v.extend((0..s.len()).map(|i| (!s.is_null(i)).then(|| s.value(i).to_string())));
            } else if let Some(s) = any.downcast_ref::<StringViewArray>() {
                v.extend((0..s.len()).map(|i| (!s.is_null(i)).then(|| s.value(i).to_string())));
            }
        }
        UserColumn::Time(_, v) => {
            let _ = prim::<Date32Type, _>(a, v, i64::from)
                || prim::<Date64Type, _>(a, v, |x| x)
                || prim::<TimestampSecondType, _>(a, v, |x| x)
                || prim::<TimestampMillisecondType, _>(a, v, |x| x)
                || prim::<TimestampMicrosecondType, _>(a, v, |x| x)
                || prim::<TimestampNanosecondType, _>(a, v, |x| x)
                || prim::<DurationSecondType, _>(a, v, |x| x)
                || prim::<DurationMillisecondType, _>(a, v, |x| x)
                || prim::<DurationMicrosecondType, _>(a, v, |x| x)
                || prim::<DurationNanosecondType, _>(a, v, |x| x);
        }
        UserColumn::Other(_, n) => *n += a.len(),
    }
    Ok(())
}

/// CSV as RFC 4180 writes it: a header line, fields separated by commas,
/// fields in double quotes may hold commas, line breaks and `""`. Each
/// column's type is what all its non-empty fields parse as: integers, else
/// floats, else booleans (`true`/`false`, any case), else strings; the
/// columns named in `as_text` are strings whatever they hold.
fn read_csv(origin: &str, bytes: &[u8], as_text: &[&str]) -> Result<UserTable, TableError> {
    let err = |m: String| TableError::Input(format!("{origin}: {m}"));
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = 1 + bytes[..e.valid_up_to()].iter().filter(|&&b| b == b'\n').count();
        err(format!("line {line}: not UTF-8 text; expected a CSV file"))
    })?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut records = Records::new(text);
    let mut header: Vec<Cow<str>> = Vec::new();
    let header_line = records
        .next_into(&mut header)
        .map_err(|(line, m)| err(format!("line {line}: {m}")))?;
    if header_line.is_none() {
        return Err(err("empty; expected a header line naming the columns".into()));
    }
    if let [only] = &header[..]
        && let Some(sep) = [';', '\t', '|'].into_iter().find(|&c| only.contains(c))
    {
        return Err(err(format!(
            "line 1: one column, named {only:?}; expected fields separated by commas (this file seems to separate them by {sep:?})"
        )));
    }
    // A column without a name (the index pandas' `to_csv` and R's
    // `write.csv` write first) cannot be asked for by name: it is dropped,
    // its fields still counted in every row.
    let named: Vec<bool> = header.iter().map(|h| !h.trim().is_empty()).collect();
    if !named.contains(&true) {
        return Err(err(
            "line 1: no column has a name; expected a header line naming the columns".into(),
        ));
    }
    // Fields borrow the text (a quoted field with `""` in it is the only
    // one that owns its text), and go to their column as
    // each record is read.
    let mut fields: Vec<Vec<Cow<str>>> = vec![Vec::new(); header.len()];
    let mut lines = Vec::new();
    let mut rec: Vec<Cow<str>> = Vec::new();
    while let Some(line) = records
        .next_into(&mut rec)
        .map_err(|(line, m)| err(format!("line {line}: {m}")))?
    {
        // A blank line, one of spaces, or one of empty fields (the rows of
        // bare commas spreadsheets leave below their data).
        if rec.iter().all(|f| f.trim().is_empty()) {
            continue;
        }
        if rec.len() != header.len() {
            return Err(err(format!(
                "line {line}: {} fields; the header has {}",
                rec.len(),
                header.len()
            )));
        }
        for ((f, v), &keep) in fields.iter_mut().zip(rec.drain(..)).zip(&named) {
            if keep {
                f.push(v);
            }
        }
        lines.push(line);
    }
    let columns = header
        .into_iter()
        .zip(fields)
        .zip(named)
        .filter_map(|(c, named)| named.then_some(c))
        .map(|(h, f)| {
            let h = h.trim().to_string();
            let c = if as_text.contains(&h.as_str()) {
                UserColumn::Str(
                    f.iter()
                        .map(|v| Some(v.trim()).filter(|v| !v.is_empty()).map(str::to_string))
                        .collect(),
                )
            } else {
                infer(&f)
            };
            (h, c)
        })
        .collect();
    Ok(UserTable {
        origin: origin.to_string(),
        n_rows: lines.len(),
        lines: Some(lines),
        columns,
    })
}

/// A CSV text's records, one at a time.
struct Records<'a> {
    text: &'a str,
    /// Where the next record starts, and its line (1-based).
    at: usize,
    line: usize,
}

impl<'a> Records<'a> {
    fn new(text: &'a str) -> Self {
        Records { text, at: 0, line: 1 }
    }

    /// Reads the next record's fields into `rec` (cleared first): the line
    /// it starts on, `None` at the end of the text, or the line and what is
    /// wrong there.
    fn next_into(&mut self, rec: &mut Vec<Cow<'a, str>>) -> Result<Option<usize>, (usize, String)> {
        rec.clear();
        let text = self.text;
        let bytes = text.as_bytes();
        if self.at >= bytes.len() {
            return Ok(None);
        }
        let start = self.line;
        let mut i = self.at;
        loop {
            // One field from `i`: spaces, then a quoted field, or text up
            // to a comma or the record's end.
            let mut j = i;
            while j < bytes.len() && matches!(bytes[j], b' ' | b'\t') {
                j += 1;
            }
            if bytes.get(j) == Some(&b'"') {
                // Quoted: `""` is a quote; line breaks are counted.
                let mut owned: Option<String> = None;
                let mut k = j + 1;
                let mut piece = k;
                loop {
                    match bytes.get(k) {
                        None => return Err((start, "a quoted field is not closed".into())),
                        Some(b'"') if bytes.get(k + 1) == Some(&b'"') => {
                            owned.get_or_insert_with(String::new).push_str(&text[piece..=k]);
                            k += 2;
                            piece = k;
                        }
                        Some(b'"') => break,
                        Some(b'\n') => {
                            self.line += 1;
                            k += 1;
                        }
                        Some(b'\r') => {
                            if bytes.get(k + 1) != Some(&b'\n') {
                                self.line += 1;
                            }
                            k += 1;
                        }
                        Some(_) => k += 1,
                    }
                }
                rec.push(match owned {
                    Some(mut o) => {
                        o.push_str(&text[piece..k]);
                        Cow::Owned(o)
                    }
                    None => Cow::Borrowed(&text[piece..k]),
                });
                // Only spaces may follow the closing quote.
                k += 1;
                while k < bytes.len() && matches!(bytes[k], b' ' | b'\t') {
                    k += 1;
                }
                i = k;
                if !matches!(bytes.get(i), None | Some(b',' | b'\n' | b'\r')) {
                    return Err((
                        self.line,
                        "text after the closing quote of a field; quote the whole field".into(),
                    ));
                }
            } else {
                let mut k = i;
                while k < bytes.len() && !matches!(bytes[k], b',' | b'\n' | b'\r') {
                    k += 1;
                }
                rec.push(Cow::Borrowed(&text[i..k]));
                i = k;
            }
            // The field ends at a comma, or the record at LF, CRLF, a lone
            // CR (old Mac files) or the end of the text.
            match bytes.get(i) {
                Some(b',') => i += 1,
                Some(b'\r') if bytes.get(i + 1) == Some(&b'\n') => {
                    self.at = i + 2;
                    break;
                }
                Some(b'\n' | b'\r') => {
                    self.at = i + 1;
                    break;
                }
                None => {
                    self.at = bytes.len();
                    break;
                }
                Some(_) => unreachable!("a field ends at a comma or a line end"),
            }
        }
        if self.at <= bytes.len() && self.at > 0 && matches!(bytes[self.at - 1], b'\n' | b'\r') {
            self.line += 1;
        }
        Ok(Some(start))
    }
}

/// The number a CSV field holds: a float, written any way Rust reads one
/// (`inf` and `nan` too), but not one beyond the range of a float (`1e400`
/// would read as infinity, and an error would then name `inf`, not what the
/// file says).
pub(crate) fn csv_number(f: &str) -> Option<f64> {
    let x: f64 = f.parse().ok()?;
    let spelled_infinite = || {
        let t = f.trim_start_matches(['+', '-']);
        t.eq_ignore_ascii_case("inf") || t.eq_ignore_ascii_case("infinity")
    };
    (!x.is_infinite() || spelled_infinite()).then_some(x)
}

/// A CSV column typed by what all its non-empty fields parse as.
fn infer(fields: &[Cow<str>]) -> UserColumn {
    let present = || fields.iter().filter(|f| !f.trim().is_empty()).map(|f| f.trim());
    fn opt(f: &str) -> Option<&str> {
        Some(f.trim()).filter(|v| !v.is_empty())
    }
    if present().all(|f| f.parse::<i64>().is_ok()) {
        UserColumn::Int(
            fields
                .iter()
                .map(|f| opt(f).map(|v| v.parse().expect("checked")))
                .collect(),
        )
    } else if present().all(|f| csv_number(f).is_some()) {
        UserColumn::Float(
            fields
                .iter()
                .map(|f| opt(f).map(|v| csv_number(v).expect("checked")))
                .collect(),
        )
    } else if present().all(|f| f.eq_ignore_ascii_case("true") || f.eq_ignore_ascii_case("false")) {
        UserColumn::Bool(
            fields
                .iter()
                .map(|f| opt(f).map(|v| v.eq_ignore_ascii_case("true")))
                .collect(),
        )
    } else {
        UserColumn::Str(fields.iter().map(|f| opt(f).map(str::to_string)).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn csv(text: &str) -> Result<UserTable, TableError> {
        read_user_table(Path::new("t.csv"), text.as_bytes(), &["name"])
    }

    #[test]
    fn an_unsigned_column_beyond_the_signed_integers_is_refused_only_where_read() {
        // A hash id (UInt64, half its values at 2^63 or more) beside a
        // state component: the table reads, the hash is of a type no
        // caller takes, the component is numbers.
        use std::sync::Arc;
        let batch = arrow_array::RecordBatch::try_from_iter([
            (
                "x",
                Arc::new(arrow_array::Int32Array::from(vec![1, 2])) as arrow_array::ArrayRef,
            ),
            (
                "h",
                Arc::new(arrow_array::UInt64Array::from(vec![7, u64::MAX])) as arrow_array::ArrayRef,
            ),
        ])
        .unwrap();
        let mut bytes = Vec::new();
        let mut w = parquet::arrow::ArrowWriter::try_new(&mut bytes, batch.schema(), None).unwrap();
        w.write(&batch).unwrap();
        w.close().unwrap();
        let t = read_user_table(Path::new("s.parquet"), &bytes, &[]).unwrap();
        assert_eq!(t.column("x"), Some(&UserColumn::Int(vec![Some(1), Some(2)])));
        let h = t.column("h").unwrap();
        assert_eq!(h.len(), 2);
        assert!(
            t.not_numeric("h", h, "numbers")
                .contains("UInt64 (values beyond 2^63 - 1)"),
            "{h:?}"
        );
    }

    #[test]
    fn csv_columns_are_typed_by_their_values_and_rows_named_by_line() {
        let t = csv("key,x,ok,name\r\n1,0.5,true,\"a, b\"\n2,,False,\"say \"\"hi\"\"\"\n\n3,2,true,\"two\nlines\"\n4,1e3,false,z\n").unwrap();
        assert_eq!(t.n_rows, 4);
        assert_eq!(
            t.column("key"),
            Some(&UserColumn::Int(vec![Some(1), Some(2), Some(3), Some(4)]))
        );
        assert_eq!(
            t.column("x"),
            Some(&UserColumn::Float(vec![Some(0.5), None, Some(2.0), Some(1000.0)]))
        );
        assert_eq!(
            t.column("ok"),
            Some(&UserColumn::Bool(vec![
                Some(true),
                Some(false),
                Some(true),
                Some(false)
            ]))
        );
        let UserColumn::Str(names) = t.column("name").unwrap() else {
            panic!("strings")
        };
        assert_eq!(names[0].as_deref(), Some("a, b"));
        assert_eq!(names[1].as_deref(), Some("say \"hi\""));
        assert_eq!(names[2].as_deref(), Some("two\nlines"));
        // Line 4 is blank; the record with a line break starts on line 5.
        assert_eq!(t.place(2), "line 5");
        assert_eq!(t.place(3), "line 7");
    }

    #[test]
    fn a_number_beyond_a_floats_range_is_named_as_written() {
        // `inf` spelled out is a float; `1e400` would read as one only by
        // overflowing, and is named as the file has it.
        let t = csv("x,y\n1,-Infinity\n1e400,inf\n").unwrap();
        assert_eq!(
            t.column("y"),
            Some(&UserColumn::Float(vec![
                Some(f64::NEG_INFINITY),
                Some(f64::INFINITY)
            ]))
        );
        let x = t.column("x").unwrap();
        assert!(matches!(x, UserColumn::Str(_)), "{x:?}");
        let e = t.not_numeric("x", x, "numbers");
        assert!(e.starts_with("line 3: column `x` is \"1e400\""), "{e}");
    }

    #[test]
    fn text_columns_keep_their_text_and_any_line_ending_ends_a_record() {
        // `name` is read as text: zero-padded and long digit strings stay
        // as written, where the same values elsewhere are numbers.
        let t = csv("key,name\r00240,00240\r\n  \n7, 12345678901234567890 \r").unwrap();
        assert_eq!(t.n_rows, 2);
        assert_eq!(t.column("key"), Some(&UserColumn::Int(vec![Some(240), Some(7)])));
        assert_eq!(
            t.column("name"),
            Some(&UserColumn::Str(vec![
                Some("00240".into()),
                Some("12345678901234567890".into())
            ]))
        );
        assert_eq!((t.place(0), t.place(1)), ("line 2".into(), "line 4".into()));
    }

    #[test]
    fn csv_written_by_encode_csv_reads_back_to_the_same_values() {
        use crate::table::{Column, DType, Frame, dynamic_spec, encode_csv};
        let spec = dynamic_spec(
            "t",
            &[
                ("name".into(), DType::Str, false),
                ("p".into(), DType::F64, true),
                ("ok".into(), DType::Bool, false),
                ("w".into(), DType::F64, false),
            ],
        );
        let names = vec![
            "a, b".to_string(),
            "say \"hi\"".into(),
            "two\nlines".into(),
            "plain".into(),
        ];
        let p = vec![Some(0.1 + 0.2), None, Some(1e-300), Some(1.0)];
        // Whole-valued floats stay floats (1.0, not 1), and -0 stays -0.
        let w = vec![1.0, -0.0, 2.0, 3.0];
        let f = Frame::new(
            spec,
            vec![
                ("name", Column::Str(names.clone())),
                ("p", Column::OptF64(p.clone())),
                ("ok", Column::Bool(vec![true, false, true, false])),
                ("w", Column::F64(w.clone())),
            ],
        )
        .unwrap();
        let t = read_user_table(Path::new("t.csv"), &encode_csv(&f), &["name"]).unwrap();
        assert_eq!(
            t.column("name"),
            Some(&UserColumn::Str(names.into_iter().map(Some).collect()))
        );
        assert_eq!(t.column("p"), Some(&UserColumn::Float(p)));
        let Some(UserColumn::Float(back)) = t.column("w") else {
            panic!("w is a float column: {:?}", t.column("w"))
        };
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&back.iter().flatten().copied().collect::<Vec<_>>()),
            bits(&w)
        );
        assert_eq!(
            t.column("ok"),
            Some(&UserColumn::Bool(vec![
                Some(true),
                Some(false),
                Some(true),
                Some(false)
            ]))
        );
    }

    #[test]
    fn malformed_csv_is_refused_with_its_line() {
        let e = csv("a,b\n1,2\n3\n").unwrap_err().to_string();
        assert!(e.contains("t.csv: line 3: 1 fields; the header has 2"), "{e}");
        let e = csv("a,b\n1,\"2\n").unwrap_err().to_string();
        assert!(e.contains("line 2: a quoted field is not closed"), "{e}");
        let e = csv("a,a\n1,2\n").unwrap_err().to_string();
        assert!(e.contains("column `a` appears twice"), "{e}");
        // Text after a closing quote is an error, not glued on (`"a"b`);
        // spaces around a quoted field are allowed.
        let e = csv("name,b\n\"a\"b,1\n").unwrap_err().to_string();
        assert!(
            e.contains("line 2: text after the closing quote of a field"),
            "{e}"
        );
        let t = csv("name,b\n  \"a, z\"  ,1\n").unwrap();
        assert_eq!(
            t.column("name"),
            Some(&UserColumn::Str(vec![Some("a, z".into())]))
        );
        // Lines are counted in quoted fields by every line ending.
        let e = csv("name,b\r\"x\ry\",1\r1,2,3\r").unwrap_err().to_string();
        assert!(e.contains("line 4: 3 fields"), "{e}");
        let e = csv("").unwrap_err().to_string();
        assert!(e.contains("expected a header line"), "{e}");
        let e = csv("key;label\na;1\n").unwrap_err().to_string();
        assert!(e.contains("line 1: one column, named \"key;label\"; expected fields separated by commas (this file seems to separate them by ';')"), "{e}");
        let e = read_user_table(Path::new("t.txt"), b"a,b\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("neither a Parquet file nor named *.csv"), "{e}");
        let e = csv(" ,\n1,2\n").unwrap_err().to_string();
        assert!(e.contains("line 1: no column has a name"), "{e}");
    }

    #[test]
    fn an_unnamed_index_column_and_rows_of_empty_fields_are_left_out() {
        // pandas' `to_csv()` (an unnamed index first), R's `write.csv`
        // (`""`), and a spreadsheet's rows of bare commas below the data.
        for text in [
            ",key,x\n0,a,1\n1,b,2\n,,\n , ,\n",
            "\"\",\"key\",\"x\"\r\n\"1\",\"a\",1\r\n\"2\",\"b\",2\r\n",
        ] {
            let t = read_user_table(Path::new("t.csv"), text.as_bytes(), &["key"]).unwrap();
            assert_eq!(t.n_rows, 2, "{text:?}");
            let names: Vec<&str> = t.columns.iter().map(|(n, _)| n.as_str()).collect();
            assert_eq!(names, ["key", "x"], "{text:?}");
            assert_eq!(t.column("x"), Some(&UserColumn::Int(vec![Some(1), Some(2)])));
        }
        // A row with some field filled is still a row, and still counted.
        let t = csv(",key\n0,\n,\n").unwrap();
        assert_eq!(t.n_rows, 1);
        assert!(t.column("key").unwrap().is_null(0));
    }
}
