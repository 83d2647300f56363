//! Reading pipeline.toml: typed, strict, with errors that point at the line.
//!
//! Any serde type can be a pipeline configuration; [`load`] parses it and turns
//! every problem (a typo in a key, a value out of range, a TOML syntax error)
//! into a [`ConfigError`] that names `file:line:column`, quotes the line and
//! says what is allowed. Validation lives in the types themselves (see
//! [`Fraction`]) so that serde reports it with the offending value's position.
//! This module knows nothing about stages.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Deserializer, Serialize};

/// A configuration error with its position in the file.
#[derive(Debug, thiserror::Error)]
pub struct ConfigError {
    pub path: PathBuf,
    /// 1-based line and column, when the error has a position.
    pub position: Option<(usize, usize)>,
    pub message: String,
    pub line_text: Option<String>,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // A value can be megabytes long: the message and the quoted line
        // are cut to a window around the column.
        let message = crate::ui::clip(&self.message, MESSAGE_WIDTH);
        match self.position {
            Some((line, column)) => {
                write!(f, "{}:{line}:{column}: {message}", self.path.display())?;
                if let Some(text) = &self.line_text {
                    let (shown, caret) = window(text, column);
                    write!(f, "\n  {line:>4} | {shown}\n       | {:>caret$}", "^")?;
                }
                Ok(())
            }
            None => write!(f, "{}: {message}", self.path.display()),
        }
    }
}

/// At most this many characters of an error message are shown.
const MESSAGE_WIDTH: usize = 400;
/// At most this many characters of the quoted line are shown, around the
/// error's column.
const LINE_WIDTH: usize = 120;

/// The part of `text` shown around 1-based `column`, and the caret's
/// column in it.
fn window(text: &str, column: usize) -> (String, usize) {
    let n = text.chars().count();
    if n <= LINE_WIDTH {
        return (text.to_string(), column);
    }
    let start = column
        .saturating_sub(LINE_WIDTH / 2)
        .min(n.saturating_sub(LINE_WIDTH));
    let mut shown: String = text.chars().skip(start).take(LINE_WIDTH).collect();
    let mut caret = column - start;
    if start > 0 {
        shown.insert(0, '…');
        caret += 1;
    }
    if start + LINE_WIDTH < n {
        shown.push('…');
    }
    (shown, caret)
}

/// The largest configuration file read (a config is a few kilobytes).
pub const MAX_CONFIG_BYTES: u64 = 16 << 20;

/// Parses `text` (read from `path`) into `C`.
pub fn parse<C: DeserializeOwned>(path: &Path, text: &str) -> Result<C, ConfigError> {
    toml::from_str(text).map_err(|e| {
        let position = e.span().map(|span| line_column(text, span.start));
        ConfigError {
            path: path.to_path_buf(),
            position,
            message: plain(e.message().trim()),
            line_text: position.map(|(line, _)| text.lines().nth(line - 1).unwrap_or("").to_string()),
        }
    })
}

/// serde's messages for an integer out of its type's range (`invalid type:
/// integer `1e30` as i128, expected u64`) in words: the value and the whole
/// numbers allowed. Other messages are kept.
fn plain(message: &str) -> String {
    let range = |ty: &str| -> Option<String> {
        let (lo, hi): (i128, i128) = match ty {
            "u8" => (0, u8::MAX.into()),
            "u16" => (0, u16::MAX.into()),
            "u32" => (0, u32::MAX.into()),
            "u64" | "usize" => (0, u64::MAX.into()),
            "i8" => (i8::MIN.into(), i8::MAX.into()),
            "i16" => (i16::MIN.into(), i16::MAX.into()),
            "i32" => (i32::MIN.into(), i32::MAX.into()),
            "i64" | "isize" => (i64::MIN.into(), i64::MAX.into()),
            _ => return None,
        };
        Some(format!("a whole number from {lo} to {hi}"))
    };
    let parsed = message
        .strip_prefix("invalid type: integer `")
        .or_else(|| message.strip_prefix("invalid value: integer `"))
        .and_then(|rest| rest.split_once('`'))
        .and_then(|(value, rest)| {
            let ty = rest
                .strip_prefix(" as i128, expected ")
                .or_else(|| rest.strip_prefix(", expected "))?;
            // A type of ours says what it takes in words already.
            Some((value, range(ty).unwrap_or_else(|| ty.to_string())))
        });
    match parsed {
        Some((value, allowed)) => format!("{value} is not allowed here: expected {allowed}"),
        // Any other value where a number was expected: the type in words.
        None => match message.rsplit_once(", expected ") {
            Some((head, ty)) if range(ty).is_some() || ty == "f64" || ty == "f32" => {
                let words = range(ty).unwrap_or_else(|| "a number".into());
                format!("{head}, expected {words}")
            }
            _ => message.to_string(),
        },
    }
}

/// Reads the configuration file: a regular file (a device or a FIFO would
/// be read for ever) of at most [`MAX_CONFIG_BYTES`].
fn read(path: &Path) -> Result<String, ConfigError> {
    let refuse = |message: String| ConfigError {
        path: path.to_path_buf(),
        position: None,
        message,
        line_text: None,
    };
    match std::fs::metadata(path) {
        Ok(m) if !m.is_file() => {
            return Err(refuse("not a regular file; give the path of a TOML file".into()));
        }
        Ok(m) if m.len() > MAX_CONFIG_BYTES => {
            return Err(refuse(format!(
                "{} bytes; a configuration is at most {MAX_CONFIG_BYTES} bytes",
                m.len()
            )));
        }
        Ok(_) => {}
        Err(e) => return Err(refuse(format!("cannot read the configuration: {e}"))),
    }
    std::fs::read_to_string(path).map_err(|e| refuse(format!("cannot read the configuration: {e}")))
}

/// Reads and parses the configuration file at `path`.
pub fn load<C: DeserializeOwned>(path: &Path) -> Result<C, ConfigError> {
    load_with(path, |_: &mut C, _| Ok(()))
}

/// Reads and parses `path`, then lets `finish` check what serde cannot
/// (settings that depend on each other) and resolve paths, with the source
/// at hand to point at the offending value.
pub fn load_with<C: DeserializeOwned>(
    path: &Path,
    finish: impl FnOnce(&mut C, &Source<'_>) -> Result<(), ConfigError>,
) -> Result<C, ConfigError> {
    let text = read(path)?;
    let mut cfg = parse(path, &text)?;
    finish(&mut cfg, &Source { path, text: &text })?;
    Ok(cfg)
}

/// [`load_with`], with `--set key=value` overrides applied to the file's
/// text first (see [`apply_sets`]); an error on a line an override wrote
/// says which override it came from.
pub fn load_with_sets<C: DeserializeOwned>(
    path: &Path,
    sets: &[(String, String)],
    finish: impl FnOnce(&mut C, &Source<'_>) -> Result<(), ConfigError>,
) -> Result<C, ConfigError> {
    if sets.is_empty() {
        return load_with(path, finish);
    }
    let file_error = |message: String| ConfigError {
        path: path.to_path_buf(),
        position: None,
        message,
        line_text: None,
    };
    let file = read(path)?;
    // The file as it is must parse (its errors point at its own lines).
    parse::<toml::Table>(path, &file)?;
    let (text, origin) = apply_sets(&file, sets).map_err(file_error)?;
    // An error is told at the file's own line and column, or, where an
    // override wrote the text, against that override.
    let blame = |mut e: ConfigError| {
        let Some((line, column)) = e.position else {
            return e;
        };
        let offset = line_starts(&text)
            .nth(line - 1)
            .map(|start| {
                text[start..]
                    .char_indices()
                    .nth(column - 1)
                    .map_or(text.len(), |(i, _)| start + i)
            })
            .unwrap_or(text.len());
        let at = origin.get(offset.min(origin.len().saturating_sub(1))).copied();
        match at {
            Some(Origin::Set(k)) => {
                let (key, value) = &sets[k];
                e.message = format!("{} (from --set {key}={value})", e.message);
                e.position = None;
                e.line_text = None;
            }
            Some(Origin::File(o)) => {
                let (line, column) = line_column(&file, o);
                e.position = Some((line, column));
                e.line_text = Some(file.lines().nth(line - 1).unwrap_or("").to_string());
            }
            None => {}
        }
        e
    };
    let mut cfg = parse(path, &text).map_err(blame)?;
    finish(&mut cfg, &Source { path, text: &text }).map_err(blame)?;
    Ok(cfg)
}

/// Where a byte of the overridden text came from: the file's byte at this
/// offset, or override number `k`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Origin {
    File(usize),
    Set(usize),
}

/// Applies `key=value` overrides to a TOML text: the value replaces the
/// key's value where the file has it (dotted keys reach into tables, and
/// into inline tables), or is added under its table's header, or in a new
/// table at the end. A value that is not TOML is taken as a string
/// (`--set model.calibration=nearest`). Returns the text and, per byte,
/// where it came from, so that an error is told against the file's own
/// line or against the override that wrote it.
pub fn apply_sets(text: &str, sets: &[(String, String)]) -> Result<(String, Vec<Origin>), String> {
    let mut origin: Vec<Origin> = (0..text.len()).map(Origin::File).collect();
    let mut text = text.to_string();
    for (k, (key, value)) in sets.iter().enumerate() {
        let parts: Vec<&str> = key.split('.').collect();
        let bare = |p: &str| {
            !p.is_empty()
                && p.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        };
        if !parts.iter().all(|p| bare(p)) {
            return Err(format!(
                "--set {key}={value}: expected a dotted key of plain names (e.g. model.n_configs=10)"
            ));
        }
        let value_text = match toml::de::DeValue::parse(value) {
            Ok(_) => value.clone(),
            Err(_) => format!("{value:?}"),
        };
        let root = toml::de::DeTable::parse(&text)
            .map_err(|e| format!("--set {key}={value}: {}", e.message().trim()))?;
        // Follow the key as far as the file has it.
        let mut table = root.get_ref();
        let mut found = None;
        // The innermost inline table (`{ ... }`) the walk went into, and
        // the depth of its key.
        let mut inline: Option<(std::ops::Range<usize>, usize)> = None;
        let mut missing = parts.len();
        for (depth, part) in parts.iter().enumerate() {
            let Some((_, v)) = table.iter().find(|(k, _)| k.get_ref() == part) else {
                missing = depth;
                break;
            };
            let braced = text[v.span()].trim_start().starts_with('{');
            let is_table = matches!(v.get_ref(), toml::de::DeValue::Table(_));
            if depth + 1 == parts.len() {
                // A section (`[model]`) is not one value to replace.
                if is_table && !braced {
                    return Err(format!(
                        "--set {key}={value}: `{key}` is a table in the file; set one of its keys ({key}.KEY=VALUE)"
                    ));
                }
                found = Some(v.span());
                break;
            }
            match v.get_ref() {
                toml::de::DeValue::Table(t) => {
                    table = t;
                    if braced {
                        inline = Some((v.span(), depth));
                    }
                }
                _ => {
                    return Err(format!(
                        "--set {key}={value}: `{}` is not a table in the file",
                        parts[..=depth].join(".")
                    ));
                }
            }
        }
        let mut splice = |text: &mut String, range: std::ops::Range<usize>, with: &str| {
            text.replace_range(range.clone(), with);
            origin.splice(range, std::iter::repeat_n(Origin::Set(k), with.len()));
        };
        let entry = |from: usize| format!("{} = {value_text}", parts[from..].join("."));
        match (found, inline) {
            (Some(span), _) => splice(&mut text, span, &value_text),
            // A key new to an inline table goes inside it (a section of its
            // name would define the table twice), as a dotted key from that
            // table, first: no comment or trailing comma is then in the way.
            (None, Some((span, depth))) => {
                let open = span.start
                    + text[span.clone()]
                        .find('{')
                        .expect("an inline table starts with {")
                    + 1;
                let close = span.start + text[span.clone()].rfind('}').expect("and ends with }");
                let with = if text[open..close].trim().is_empty() {
                    format!(" {} ", entry(depth + 1))
                } else {
                    format!(" {},", entry(depth + 1))
                };
                splice(&mut text, open..open, &with);
            }
            (None, None) => {
                let section = &parts[..parts.len() - 1];
                let header = |sec: &[&str]| line_starts(&text).find(|&i| is_header(&text[i..], sec));
                // Below the header of the key's table; where that table is
                // made by dotted keys (`[oracle]` with `percentile.a = 1`),
                // it has none, and the key goes, dotted, below the nearest
                // header above it, or at the top. (A table the file lacks
                // gets a section of its own.)
                let at = match header(section) {
                    Some(h) => Some((Some(h), section.len())),
                    None if missing == section.len() => Some(
                        (1..section.len())
                            .rev()
                            .find_map(|p| header(&parts[..p]).map(|h| (Some(h), p)))
                            .unwrap_or((None, 0)),
                    ),
                    None => None,
                };
                let (place, with) = match at {
                    Some((Some(h), from)) => (
                        text[h..].find('\n').map_or(text.len(), |e| h + e + 1),
                        format!("{}\n", entry(from)),
                    ),
                    // Top-level keys come before the first table.
                    Some((None, _)) => (
                        line_starts(&text)
                            .find(|&i| text[i..].trim_start().starts_with('['))
                            .unwrap_or(text.len())
                            .min(text.len()),
                        format!("{}\n", entry(0)),
                    ),
                    None => (
                        text.len(),
                        format!("\n[{}]\n{}\n", section.join("."), entry(section.len())),
                    ),
                };
                // After a last line without its newline, on a line of its own.
                let nl = if place == text.len() && !text.is_empty() && !text.ends_with('\n') {
                    "\n"
                } else {
                    ""
                };
                splice(&mut text, place..place, &format!("{nl}{with}"));
            }
        }
    }
    Ok((text, origin))
}

/// The offsets at which `text`'s lines start.
fn line_starts(text: &str) -> impl Iterator<Item = usize> + '_ {
    std::iter::once(0).chain(text.match_indices('\n').map(|(i, _)| i + 1))
}

/// Whether the line at the start of `line` is the header of table
/// `section` (`[a.b]`, spaces allowed around the brackets and dots, a
/// comment after it).
fn is_header(line: &str, section: &[&str]) -> bool {
    let line = line.split('\n').next().unwrap_or("");
    let line = line.split('#').next().unwrap_or("").trim();
    let Some(inner) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) else {
        return false;
    };
    if inner.starts_with('[') {
        return false;
    }
    let names: Vec<&str> = inner.split('.').map(str::trim).collect();
    names == section
}

/// The configuration file being loaded, for errors found after parsing.
pub struct Source<'a> {
    pub path: &'a Path,
    pub text: &'a str,
}

impl Source<'_> {
    /// An error at the dotted `key` unless its value `v` is a finite number
    /// above 0 (`positive`) or at least 0.
    pub fn finite(&self, key: &str, v: f64, positive: bool) -> Result<(), ConfigError> {
        let ok = v.is_finite() && if positive { v > 0.0 } else { v >= 0.0 };
        if ok {
            return Ok(());
        }
        let expected = if positive {
            "a finite number above 0"
        } else {
            "a finite number of at least 0"
        };
        Err(self.error_at(key, format!("{key} = {v}: expected {expected}")))
    }

    /// An error pointing at the byte range `span` of the file (from a
    /// `toml::Spanned` value), or at the file alone when `span` is `None`.
    pub fn error(&self, span: Option<std::ops::Range<usize>>, message: String) -> ConfigError {
        let position = span.map(|s| line_column(self.text, s.start));
        ConfigError {
            path: self.path.to_path_buf(),
            position,
            message,
            line_text: position.map(|(line, _)| self.text.lines().nth(line - 1).unwrap_or("").to_string()),
        }
    }

    /// An error pointing at the value of a dotted key (`collect.budgets`,
    /// `collect.budgets.2` for an array's third item), or at the file alone
    /// when the file does not spell that key (e.g. a budget from a range).
    pub fn error_at(&self, key: &str, message: String) -> ConfigError {
        self.error(self.span_of(key), message)
    }

    /// Where the value of a dotted key is written, if it is.
    pub fn span_of(&self, key: &str) -> Option<std::ops::Range<usize>> {
        use toml::de::{DeTable, DeValue};
        let root = DeTable::parse(self.text).ok()?;
        let mut span = root.span();
        let top = DeValue::Table(root.into_inner());
        let mut at = &top;
        for part in key.split('.') {
            let next = match at {
                DeValue::Table(t) => t.iter().find(|(k, _)| k.get_ref() == part).map(|(_, v)| v),
                DeValue::Array(a) => part.parse::<usize>().ok().and_then(|i| a.get(i)),
                _ => None,
            }?;
            span = next.span();
            at = next.get_ref();
        }
        Some(span)
    }

    /// The folder relative paths in the file are resolved against.
    pub fn base_dir(&self) -> PathBuf {
        match self.path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        }
    }

    /// A path the file names, resolved against its folder to one spelling
    /// whatever the working directory and however `--config` was written
    /// (canonical when the file exists, else absolute), so that the
    /// manifest's records of it do not change with either.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        let joined = self.base_dir().join(p);
        joined
            .canonicalize()
            .or_else(|_| std::path::absolute(&joined))
            .unwrap_or(joined)
    }
}

fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// A number in the open interval (0, 1): a percentile or a fraction of data.
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd, Serialize)]
#[serde(transparent)]
pub struct Fraction(pub f64);

impl<'de> Deserialize<'de> for Fraction {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = f64::deserialize(d)?;
        if v > 0.0 && v < 1.0 {
            Ok(Fraction(v))
        } else {
            Err(serde::de::Error::custom(format!(
                "{v} is not allowed here: expected a number strictly between 0 and 1"
            )))
        }
    }
}

/// A number in (0, 1]: a share of something that may be all of it.
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd, Serialize)]
#[serde(transparent)]
pub struct Share(pub f64);

impl<'de> Deserialize<'de> for Share {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = f64::deserialize(d)?;
        if v > 0.0 && v <= 1.0 {
            Ok(Share(v))
        } else {
            Err(serde::de::Error::custom(format!(
                "{v} is not allowed here: expected a number above 0 and at most 1"
            )))
        }
    }
}

/// A count that must be at least 1 (runs, episodes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(transparent)]
pub struct Positive(pub u64);

impl<'de> Deserialize<'de> for Positive {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        // A visitor of its own, so that a value of another type is told
        // what is expected in words (not "expected i64").
        struct Whole;
        impl serde::de::Visitor<'_> for Whole {
            type Value = i64;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a whole number of at least 1")
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<i64, E> {
                Ok(v)
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<i64, E> {
                i64::try_from(v).map_err(|_| E::custom(format!("{v} is too large")))
            }
        }
        let v = d.deserialize_i64(Whole)?;
        if v >= 1 {
            Ok(Positive(v as u64))
        } else {
            Err(serde::de::Error::custom(format!(
                "{v} is not allowed here: expected a whole number of at least 1"
            )))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_integer_out_of_range_is_named_with_the_numbers_allowed() {
        #[derive(Debug, Deserialize)]
        #[allow(dead_code)]
        struct Seeded {
            seed: u64,
            small: i32,
        }
        let err = |text: &str| {
            parse::<Seeded>(Path::new("p.toml"), text)
                .unwrap_err()
                .to_string()
        };
        let e = err("seed = 99999999999999999999999\nsmall = 1\n");
        assert!(
            e.contains("p.toml:1:8: 99999999999999999999999 is not allowed here: expected a whole number from 0 to 18446744073709551615"),
            "{e}"
        );
        let e = err("seed = -1\nsmall = 1\n");
        assert!(
            e.contains("-1 is not allowed here: expected a whole number from 0 to"),
            "{e}"
        );
        let e = err("seed = 1\nsmall = 3000000000\n");
        assert!(
            e.contains(
                "3000000000 is not allowed here: expected a whole number from -2147483648 to 2147483647"
            ),
            "{e}"
        );
        // Other values where a number belongs: the type in words too.
        let e = err("seed = \"x\"\nsmall = 1\n");
        assert!(
            e.contains("invalid type: string \"x\", expected a whole number from 0 to 18446744073709551615"),
            "{e}"
        );
        let e = err("seed = 1\nsmall = true\n");
        assert!(
            e.contains(
                "invalid type: boolean `true`, expected a whole number from -2147483648 to 2147483647"
            ),
            "{e}"
        );
        // Other messages are kept.
        let e = err("seed = 1\n");
        assert!(e.contains("missing field `small`"), "{e}");
        // A type of ours keeps its own words for what it takes.
        let e = parse::<Demo>(
            Path::new("p.toml"),
            "seed = 1\n[section]\np = 0.5\nruns = 99999999999999999999\n",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("99999999999999999999 is not allowed here: expected a whole number of at least 1"),
            "{e}"
        );
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Demo {
        seed: u64,
        section: Section,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Section {
        p: Fraction,
        runs: Positive,
    }

    #[test]
    fn unknown_key_names_line_column_and_allowed_keys() {
        let text = "seed = 1\n[section]\np = 0.5\nrunz = 3\n";
        let e = parse::<Demo>(Path::new("pipeline.toml"), text).unwrap_err();
        let s = e.to_string();
        assert_eq!(e.position, Some((4, 1)), "{s}");
        assert!(s.starts_with("pipeline.toml:4:1:"), "{s}");
        assert!(s.contains("runz") && s.contains("runs"), "{s}");
    }

    #[test]
    fn bad_value_says_what_is_allowed() {
        let text = "seed = 1\n[section]\np = 1.5\nruns = 3\n";
        let s = parse::<Demo>(Path::new("x.toml"), text).unwrap_err().to_string();
        assert!(s.starts_with("x.toml:3:5:"), "{s}");
        assert!(s.contains("strictly between 0 and 1"), "{s}");
        let text = "seed = 1\n[section]\np = 0.5\nruns = 0\n";
        let s = parse::<Demo>(Path::new("x.toml"), text).unwrap_err().to_string();
        assert!(s.starts_with("x.toml:4:8:") && s.contains("at least 1"), "{s}");
    }

    fn set(pairs: &[(&str, &str)]) -> Vec<(String, String)> {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    }

    #[test]
    fn sets_replace_add_and_quote() {
        let text = "seed = 1 # the seed\n[section]\np = 0.5\nruns = 3\n[other]\nt = { a = 1, b = 2 }\n";
        let (out, origin) = apply_sets(
            text,
            &set(&[
                ("section.runs", "7"),
                ("seed", "9"),
                ("other.t.b", "5"),
                ("other.name", "nearest"),
                ("top", "true"),
                ("new.x", "[1, 2]"),
            ]),
        )
        .unwrap();
        let v: toml::Table = toml::from_str(&out).unwrap();
        assert_eq!(v["section"]["runs"].as_integer(), Some(7));
        assert_eq!(v["section"]["p"].as_float(), Some(0.5));
        assert_eq!(v["seed"].as_integer(), Some(9));
        assert_eq!(v["other"]["t"]["b"].as_integer(), Some(5));
        assert_eq!(v["other"]["t"]["a"].as_integer(), Some(1));
        // Not TOML: a string.
        assert_eq!(v["other"]["name"].as_str(), Some("nearest"));
        assert_eq!(v["top"].as_bool(), Some(true));
        assert_eq!(v["new"]["x"].as_array().map(Vec::len), Some(2));
        // The comment on the replaced line survives.
        assert!(out.starts_with("seed = 9 # the seed\n"), "{out}");
        // Every byte is the file's (at its own offset) or an override's.
        assert_eq!(origin.len(), out.len());
        for (i, o) in origin.iter().enumerate() {
            if let Origin::File(f) = o {
                assert_eq!(out.as_bytes()[i], text.as_bytes()[*f], "byte {i}");
            }
        }
        let written = |k: usize| -> String {
            origin
                .iter()
                .zip(out.bytes())
                .filter(|(o, _)| **o == Origin::Set(k))
                .map(|(_, b)| b as char)
                .collect()
        };
        assert_eq!(written(0), "7");
        assert_eq!(written(4), "top = true\n");
        assert_eq!(written(5), "\n[new]\nx = [1, 2]\n");
        assert!(apply_sets(text, &set(&[("section.p.q", "1")])).is_err());
        assert!(apply_sets(text, &set(&[("bad key", "1")])).is_err());
        // A section is no value to replace.
        let e = apply_sets(text, &set(&[("section", "5")])).unwrap_err();
        assert!(e.contains("`section` is a table in the file"), "{e}");
        // A header may have spaces; a later override may replace an
        // earlier one's text, multibyte values too.
        let spaced = "seed = 1\n[ section ] # here\np = 0.5\n";
        let (out, _) = apply_sets(spaced, &set(&[("section.runs", "2")])).unwrap();
        assert_eq!(out, "seed = 1\n[ section ] # here\nruns = 2\np = 0.5\n");
        let (out, origin) = apply_sets(text, &set(&[("other.t.b", "7"), ("other.t", "\"€€\"")])).unwrap();
        assert!(out.contains("t = \"€€\""), "{out}");
        assert_eq!(origin.len(), out.len());
        // A key new to an inline table goes inside it (a section of its
        // name would define the table twice), first, nested ones in the
        // innermost; a comment or a trailing comma is not in the way.
        let inline = "[other]\nt = { a = 1, b = 2 } # kept\ne = {}\nn = { a = { x = 1 } }\n\
                      m = {\n  \"R-A\" = 1, # c\n}\nc = { a = 1, }\nd = { p.x = 1 }\n";
        let (out, origin) = apply_sets(
            inline,
            &set(&[
                ("other.t.c", "3"),
                ("other.e.R-A", "\"x\""),
                ("other.n.a.y", "2"),
                ("other.t.d.e", "4"),
                ("other.t.d.f", "5"),
                ("other.m.C", "2"),
                ("other.c.b", "2"),
                ("other.d.p.y", "2"),
            ]),
        )
        .unwrap();
        assert_eq!(
            out,
            "[other]\nt = { d.f = 5, d.e = 4, c = 3, a = 1, b = 2 } # kept\ne = { R-A = \"x\" }\n\
             n = { a = { y = 2, x = 1 } }\nm = { C = 2,\n  \"R-A\" = 1, # c\n}\nc = { b = 2, a = 1, }\n\
             d = { p.y = 2, p.x = 1 }\n"
        );
        let v: toml::Table = toml::from_str(&out).unwrap();
        assert_eq!(v["other"]["t"]["d"]["e"].as_integer(), Some(4));
        assert_eq!(v["other"]["m"]["C"].as_integer(), Some(2));
        assert_eq!(v["other"]["d"]["p"]["y"].as_integer(), Some(2));
        assert_eq!(origin.len(), out.len());
        // A table made by dotted keys has no header: the key goes, dotted,
        // below the nearest header above it, or at the top.
        let dotted = "top.p.a = 1\n[other]\npercentile.a = 1\n";
        let (out, _) = apply_sets(dotted, &set(&[("other.percentile.b", "2"), ("top.p.b", "2")])).unwrap();
        assert_eq!(
            out,
            "top.p.a = 1\ntop.p.b = 2\n[other]\npercentile.b = 2\npercentile.a = 1\n"
        );
        let v: toml::Table = toml::from_str(&out).unwrap();
        assert_eq!(v["other"]["percentile"]["b"].as_integer(), Some(2));
    }

    #[test]
    fn a_bad_set_is_reported_against_the_override() {
        let dir = std::env::temp_dir().join(format!("blindspots-sets-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("pipeline.toml");
        std::fs::write(&path, "seed = 1\n[section]\np = 0.5\nruns = 3\n").unwrap();
        let load = |sets: &[(&str, &str)]| load_with_sets::<Demo>(&path, &set(sets), |_, _| Ok(()));
        assert_eq!(load(&[("section.runs", "4")]).unwrap().section.runs.0, 4);
        let e = load(&[("section.runs", "0")]).unwrap_err().to_string();
        assert!(
            e.contains("at least 1") && e.contains("(from --set section.runs=0)"),
            "{e}"
        );
        let e = load(&[("section.runz", "2")]).unwrap_err().to_string();
        assert!(
            e.contains("unknown field `runz`") && e.contains("--set section.runz=2"),
            "{e}"
        );
        // A new section is the override's, not a line past the file's end.
        let e = load(&[("foo.bar", "1")]).unwrap_err().to_string();
        assert!(
            e.contains("unknown field `foo`") && e.contains("(from --set foo.bar=1)") && !e.contains(":6:"),
            "{e}"
        );
        // An error elsewhere is told at the file's own line, whatever the
        // overrides inserted above it.
        std::fs::write(&path, "seed = 1\n[section]\np = 0.5\nruns = 0\n").unwrap();
        let e = load(&[("section.extra_is_unknown", "1"), ("seed", "2")])
            .unwrap_err()
            .to_string();
        assert!(e.contains("(from --set section.extra_is_unknown=1)"), "{e}");
        let e = load(&[("seed", "2")]).unwrap_err().to_string();
        assert!(
            e.contains("pipeline.toml:4:8:") && e.contains("at least 1"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn syntax_error_has_a_position() {
        let e = parse::<Demo>(Path::new("x.toml"), "seed = = 1\n").unwrap_err();
        assert_eq!(e.position.map(|p| p.0), Some(1));
    }
}
