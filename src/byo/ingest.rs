//! Stage `ingest`: the user's states and feedback files (Parquet or CSV),
//! every column checked, into the pipeline's own tables: `states` (features
//! as Float64, visit weights normalised), `truth`, `feedback` (time order,
//! states and observers by index) and `observers`.
//!
//! Column names default to ours (`key`, `label`, `observer`, `reviewed`,
//! `time`, `weight`, `blind`), with crowd-kit's `task` (the state key) and
//! `worker` (the observer) accepted as they are, and `episode` for `time`;
//! `[input.columns]` names others. A feedback file without a key column
//! names its states by their feature values.

use std::cmp::Ordering;
use std::collections::HashMap;

use anyhow::{Context, bail};

use super::tables::{FEEDBACK, OBSERVERS, TRUTH, states_spec};
use super::{FeedbackConfig, KEY_NAMES, MAX_OBSERVERS, OBSERVER_NAMES};
use crate::pipeline::{Ctx, Outputs, Partition, Read, Stage};
use crate::table::{Column, Frame, TableSpec, UserColumn, UserTable, read_user_table};

pub struct Ingest;

impl Stage<FeedbackConfig> for Ingest {
    fn name(&self) -> &'static str {
        "ingest"
    }
    fn about(&self) -> &'static str {
        "Read and check your states and feedback files (Parquet or CSV) into the study's tables"
    }
    fn version(&self) -> u32 {
        // 2: CSV keys and observers kept as text (`01` and `1` are two).
        // 3: observers numbered in natural order (`o2` before `o10`);
        // Parquet keys and observers trimmed, a blank one refused.
        // 4: labels matched by their features take no feature for their
        // time, observer, label or reviewed column.
        4
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &[]
    }
    fn memory(&self, cfg: &FeedbackConfig, _: &Partition) -> u64 {
        // The files' bytes, and per row the typed columns, keys and
        // observers as text, and the sorted tables: measured 1.5 GB for a
        // 5,200,000-row study from CSV (172 MB) and from Parquet (61 MB),
        // so 330 B a row.
        let (rows, bytes) = ingest_size(cfg);
        rows.saturating_mul(330).saturating_add(bytes)
    }
    fn work(&self, cfg: &FeedbackConfig, _: &Partition) -> u64 {
        // 8.4 s for those 5,200,000 rows.
        ingest_size(cfg).0.saturating_mul(1600)
    }
    fn reads(&self) -> Vec<Read<FeedbackConfig>> {
        Vec::new()
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&super::tables::STATES, &TRUTH, &FEEDBACK, &OBSERVERS]
    }
    fn partitions(&self, _: &FeedbackConfig) -> Vec<Partition> {
        vec![Partition::root()]
    }
    fn settings(&self, cfg: &FeedbackConfig, _: &Partition) -> serde_json::Value {
        serde_json::json!({
            "features": cfg.input.features,
            "columns": cfg.input.columns,
            "budgets": cfg.budgets(),
        })
    }
    fn files(&self, cfg: &FeedbackConfig, _: &Partition) -> Vec<std::path::PathBuf> {
        vec![cfg.input.states.clone(), cfg.input.feedback.clone()]
    }
    fn uses_seed(&self) -> bool {
        false
    }
    fn run(&self, ctx: &Ctx<'_, FeedbackConfig>) -> anyhow::Result<Outputs> {
        let input = &ctx.cfg.input;
        let states = read_user_table(
            &input.states,
            &ctx.read_file(&input.states)?,
            &text_columns(ctx.cfg, false),
        )?;
        let feedback = read_user_table(
            &input.feedback,
            &ctx.read_file(&input.feedback)?,
            &text_columns(ctx.cfg, true),
        )?;
        let s = read_states(ctx.cfg, &states)?;
        let f = read_feedback(ctx.cfg, &feedback, &s)?;
        if let Some(&first) = f.label.first()
            && f.label.iter().all(|&l| l == first)
        {
            let (value, learns) = if first {
                (1, "every state a blind spot")
            } else {
                (0, "no blind spot anywhere")
            };
            ctx.ui.warn(&format!(
                "{}: every label is {value}, so the model learns {learns}; is that the label column you meant (input.columns.label)?",
                feedback.origin
            ));
        }
        if f.repeats > 0 {
            ctx.ui.warn(&format!(
                "{}: {} equal to an earlier one in time, state, observer, label and review, each counted as a label of its own; is the log in the file twice?",
                feedback.origin,
                crate::ui::count(f.repeats, "label")
            ));
        }
        let n = f.state.len() as u64;
        if let Some(&b) = ctx.cfg.budgets().iter().find(|&&b| b > n) {
            bail!(
                "{}: {n} labels, fewer than the budget of {b} in sample.budgets; list budgets up to {n}",
                feedback.origin
            );
        }
        Ok(frames(ctx.cfg, s, f)?.into())
    }
}

/// The rows and bytes of the user's two files, as far as they can be read.
fn ingest_size(cfg: &FeedbackConfig) -> (u64, u64) {
    [&cfg.input.states, &cfg.input.feedback]
        .into_iter()
        .fold((0u64, 0u64), |(rows, bytes), f| {
            (
                rows.saturating_add(super::input_rows(f).unwrap_or(0)),
                bytes.saturating_add(std::fs::metadata(f).map_or(0, |m| m.len())),
            )
        })
}

/// The columns a CSV file's text is kept for, never read as numbers: the
/// state key (`00240` is not the key `240`), and in the feedback file the
/// observer; never a feature column.
pub(crate) fn text_columns(cfg: &FeedbackConfig, feedback: bool) -> Vec<&str> {
    let cols = &cfg.input.columns;
    let mut text: Vec<&str> = match cols.key_of(feedback) {
        Some(k) => vec![k],
        None => KEY_NAMES.to_vec(),
    };
    if feedback {
        match &cols.observer {
            Some(o) => text.push(o),
            None => text.extend(OBSERVER_NAMES),
        }
    }
    text.retain(|c| !cfg.input.features.iter().any(|f| f == c));
    text
}

/// A column of a user's table by the configured name, or the first of the
/// default names present; `None` when absent and not configured.
fn find<'t>(
    t: &'t UserTable,
    configured: &Option<String>,
    defaults: &[&str],
    key: &str,
) -> anyhow::Result<Option<(&'t str, &'t UserColumn)>> {
    match configured {
        Some(name) => {
            t.require(name, &format!("input.columns.{key}"))?;
            Ok(t.columns
                .iter()
                .find(|(n, _)| n == name)
                .map(|(n, c)| (n.as_str(), c)))
        }
        None => Ok(defaults
            .iter()
            .find_map(|d| t.columns.iter().find(|(n, _)| n == d))
            .map(|(n, c)| (n.as_str(), c))),
    }
}

/// The error for a null value.
fn null(t: &UserTable, name: &str, i: usize, expected: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "{}: {}: column `{name}` is empty; expected {expected}",
        t.origin,
        t.place(i)
    )
}

/// The error for a column that is not numeric: its first value that is no
/// number, with its line or row.
pub(crate) fn not_numeric(t: &UserTable, name: &str, c: &UserColumn, expected: &str) -> anyhow::Error {
    anyhow::anyhow!("{}: {}", t.origin, t.not_numeric(name, c, expected))
}

/// A numeric column as finite floats.
fn numbers(t: &UserTable, name: &str, c: &UserColumn, expected: &str) -> anyhow::Result<Vec<f64>> {
    let v: Vec<f64> = match c {
        UserColumn::Int(v) => v
            .iter()
            .enumerate()
            .map(|(i, x)| match x {
                Some(x) => crate::study::predict::exact(t, name, i, *x),
                None => Err(null(t, name, i, expected)),
            })
            .collect::<anyhow::Result<_>>()?,
        UserColumn::Float(v) => v
            .iter()
            .enumerate()
            .map(|(i, x)| x.ok_or_else(|| null(t, name, i, expected)))
            .collect::<anyhow::Result<_>>()?,
        other => return Err(not_numeric(t, name, other, expected)),
    };
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        bail!(
            "{}: {}: column `{name}` is {}, not a finite number; expected {expected}",
            t.origin,
            t.place(i),
            v[i]
        );
    }
    Ok(v)
}

/// The labels' times, which only order them: integers exactly whatever
/// their size (so do dates, date-times and durations, in their own unit,
/// and ISO 8601 text, as nanoseconds since 1970 UTC), floats as floats.
enum Times {
    Ints(Vec<i64>),
    Floats(Vec<f64>),
}

fn times(t: &UserTable, name: &str, c: &UserColumn) -> anyhow::Result<Times> {
    const EXPECTED: &str = "the label's time: a number, a date or date-time (Parquet), \
                            or ISO 8601 text such as 2024-05-01, 2024-05-01 12:30:00 or 2024-05-01T12:30:00.5+02:00";
    let ints = |v: &[Option<i64>]| -> anyhow::Result<Times> {
        v.iter()
            .enumerate()
            .map(|(i, x)| x.ok_or_else(|| null(t, name, i, EXPECTED)))
            .collect::<anyhow::Result<_>>()
            .map(Times::Ints)
    };
    match c {
        UserColumn::Int(v) | UserColumn::Time(_, v) => ints(v),
        UserColumn::Str(v) => {
            // Numbers with a cell that is none (a CSV column read as text):
            // that cell is what is wrong, not the first number.
            let first = v.iter().flatten().next();
            if first.is_some_and(|x| parse_iso_time(x).is_none() && crate::table::csv_number(x).is_some()) {
                return Err(not_numeric(t, name, c, EXPECTED));
            }
            let mut zoned = None;
            let mut out = Vec::with_capacity(v.len());
            for (i, x) in v.iter().enumerate() {
                let x = x.as_deref().ok_or_else(|| null(t, name, i, EXPECTED))?;
                let Some((ns, has_offset)) = parse_iso_time(x) else {
                    bail!(
                        "{}: {}: column `{name}` is {x:?}, no ISO 8601 date-time{}; expected {EXPECTED} \
                         (all of one kind)",
                        t.origin,
                        t.place(i),
                        if out.is_empty() {
                            ""
                        } else {
                            " as the times before it are"
                        }
                    );
                };
                if *zoned.get_or_insert(has_offset) != has_offset {
                    bail!(
                        "{}: {}: column `{name}` is {x:?}, {} a UTC offset where the first time is {}: \
                         expected every time with an offset (or Z), or none",
                        t.origin,
                        t.place(i),
                        if has_offset { "with" } else { "without" },
                        if has_offset { "without" } else { "with" }
                    );
                }
                out.push(ns);
            }
            Ok(Times::Ints(out))
        }
        other => Ok(Times::Floats(numbers(t, name, other, EXPECTED)?)),
    }
}

/// An ISO 8601 date (`2024-05-01`) or date-time (`T` or a space, then
/// `HH:MM`, `:SS` and a fraction optional, then `Z`, `+HH:MM`, `+HHMM` or
/// `+HH`, or nothing): nanoseconds since 1970-01-01 (UTC when an offset is
/// given), and whether one was. `None` for anything else, or beyond the
/// years 1677 to 2262 that 64-bit nanoseconds hold.
fn parse_iso_time(s: &str) -> Option<(i64, bool)> {
    let s = s.trim();
    let digits = |r: std::ops::Range<usize>| -> Option<i64> {
        let d = s.get(r)?;
        d.bytes().all(|c| c.is_ascii_digit()).then(|| d.parse().ok())?
    };
    let at = |i: usize| s.as_bytes().get(i).copied();
    if at(4) != Some(b'-') || at(7) != Some(b'-') {
        return None;
    }
    let (y, m, d) = (digits(0..4)?, digits(5..7)?, digits(8..10)?);
    let leap = (y % 4 == 0 && y % 100 != 0) || y % 400 == 0;
    let month_days = [
        31,
        if leap { 29 } else { 28 },
        31,
        30,
        31,
        30,
        31,
        31,
        30,
        31,
        30,
        31,
    ];
    if !(1..=12).contains(&m) || d < 1 || d > month_days[m as usize - 1] {
        return None;
    }
    // Days since 1970-01-01 of the proleptic Gregorian calendar, counted
    // in 400-year eras from 0000-03-01.
    let ya = if m <= 2 { y - 1 } else { y };
    let era = ya.div_euclid(400);
    let yoe = ya - era * 400;
    let doy = (153 * (if m > 2 { m - 3 } else { m + 9 }) + 2) / 5 + d - 1;
    let days = era * 146_097 + yoe * 365 + yoe / 4 - yoe / 100 + doy - 719_468;
    let mut secs = i128::from(days) * 86_400;
    let mut nanos: i128 = 0;
    let mut i = 10;
    let mut has_offset = false;
    if i < s.len() {
        if !matches!(at(i), Some(b'T' | b't' | b' ')) {
            return None;
        }
        let (hh, mm) = (digits(i + 1..i + 3)?, digits(i + 4..i + 6)?);
        if at(i + 3) != Some(b':') || hh > 23 || mm > 59 {
            return None;
        }
        secs += i128::from(hh * 3600 + mm * 60);
        i += 6;
        if at(i) == Some(b':') {
            let ss = digits(i + 1..i + 3)?;
            if ss > 59 {
                return None;
            }
            secs += i128::from(ss);
            i += 3;
            if matches!(at(i), Some(b'.' | b',')) {
                let start = i + 1;
                i = start;
                while at(i).is_some_and(|c| c.is_ascii_digit()) {
                    i += 1;
                }
                if i == start {
                    return None;
                }
                // Nanoseconds: the first nine digits.
                let frac = &s[start..i.min(start + 9)];
                nanos = frac.parse::<i128>().ok()? * 10i128.pow(9 - frac.len() as u32);
            }
        }
        match at(i) {
            None => {}
            Some(b'Z' | b'z') if i + 1 == s.len() => has_offset = true,
            Some(sign @ (b'+' | b'-')) => {
                let rest = &s[i + 1..];
                let (oh, om) = match rest.len() {
                    2 => (digits(i + 1..i + 3)?, 0),
                    4 => (digits(i + 1..i + 3)?, digits(i + 3..i + 5)?),
                    5 if at(i + 3) == Some(b':') => (digits(i + 1..i + 3)?, digits(i + 4..i + 6)?),
                    _ => return None,
                };
                if oh > 23 || om > 59 {
                    return None;
                }
                let offset = i128::from(oh * 3600 + om * 60);
                secs -= if sign == b'+' { offset } else { -offset };
                has_offset = true;
            }
            _ => return None,
        }
    }
    i64::try_from(secs * 1_000_000_000 + nanos)
        .ok()
        .map(|ns| (ns, has_offset))
}

/// A 0/1 column: integers or floats 0 and 1, or booleans; in a column of
/// strings (a CSV column with some other value, a Parquet string column),
/// each value as text: `0`, `1`, `true` or `false`.
fn zero_one(t: &UserTable, name: &str, c: &UserColumn, expected: &str) -> anyhow::Result<Vec<bool>> {
    let bad = |i: usize| {
        anyhow::anyhow!(
            "{}: {}: column `{name}` is {}; expected 0 or 1 ({expected})",
            t.origin,
            t.place(i),
            c.show(i)
        )
    };
    (0..c.len())
        .map(|i| match c {
            _ if c.is_null(i) => Err(null(t, name, i, expected)),
            UserColumn::Bool(v) => Ok(v[i].expect("not null")),
            UserColumn::Int(v) => match v[i] {
                Some(0) => Ok(false),
                Some(1) => Ok(true),
                _ => Err(bad(i)),
            },
            UserColumn::Float(v) => match v[i] {
                Some(0.0) => Ok(false),
                Some(1.0) => Ok(true),
                _ => Err(bad(i)),
            },
            UserColumn::Str(v) => {
                let s = v[i].as_deref().expect("not null").trim();
                match s.parse::<f64>() {
                    Ok(0.0) => Ok(false),
                    Ok(1.0) => Ok(true),
                    Ok(_) => Err(bad(i)),
                    Err(_) if s.eq_ignore_ascii_case("true") => Ok(true),
                    Err(_) if s.eq_ignore_ascii_case("false") => Ok(false),
                    Err(_) => Err(bad(i)),
                }
            }
            _ => Err(bad(i)),
        })
        .collect()
}

/// A key-like column (strings or integers) as strings.
fn names(t: &UserTable, name: &str, c: &UserColumn, expected: &str) -> anyhow::Result<Vec<String>> {
    (0..c.len())
        .map(|i| match c {
            _ if c.is_null(i) => Err(null(t, name, i, expected)),
            // As a CSV field is read: spaces around it are no part of it,
            // and a blank one is empty.
            UserColumn::Str(v) => match v[i].as_deref().map(str::trim) {
                Some(s) if !s.is_empty() => Ok(s.to_string()),
                _ => Err(null(t, name, i, expected)),
            },
            UserColumn::Int(v) => Ok(v[i].expect("not null").to_string()),
            other => bail!(
                "{}: {}: column `{name}` is {} (a {} column); expected {expected}",
                t.origin,
                t.place(i),
                other.show(i),
                other.type_name()
            ),
        })
        .collect()
}

/// The checked states file.
struct States {
    keys: Vec<String>,
    /// The key column held integers (a Parquet integer column).
    int_keys: bool,
    features: Vec<Vec<f64>>,
    weight: Vec<f64>,
    blind: Option<Vec<bool>>,
}

fn read_states(cfg: &FeedbackConfig, t: &UserTable) -> anyhow::Result<States> {
    let cols = &cfg.input.columns;
    if t.n_rows == 0 {
        bail!("{}: no rows; expected one row per state", t.origin);
    }
    if t.n_rows > i32::MAX as usize {
        bail!("{}: {} rows; at most {} states", t.origin, t.n_rows, i32::MAX);
    }
    let (kname, kcol) = find(t, &cols.key, &KEY_NAMES, "key")?.with_context(|| {
        format!(
            "{}: no key column: expected `key` (or crowd-kit's `task`), or name it in input.columns.key; its columns are {}",
            t.origin,
            t.names().join(", ")
        )
    })?;
    let keys = names(t, kname, kcol, "a state key (a string or an integer)")?;
    let mut first: HashMap<&str, usize> = HashMap::with_capacity(keys.len());
    for (i, k) in keys.iter().enumerate() {
        if let Some(j) = first.insert(k, i) {
            bail!(
                "{}: {}: key {k:?} again (first at {}); expected each state once",
                t.origin,
                t.place(i),
                t.place(j)
            );
        }
    }
    let mut features = Vec::with_capacity(cfg.input.features.len());
    for (i, f) in cfg.input.features.iter().enumerate() {
        let c = t.require(f, &format!("input.features.{i}"))?;
        features.push(numbers(t, f, c, "a number (a feature in input.features)")?);
    }
    let weight = match find(t, &cols.weight, &["weight"], "weight")? {
        None => vec![1.0 / t.n_rows as f64; t.n_rows],
        Some((n, c)) => {
            let w = numbers(t, n, c, "a visit weight >= 0")?;
            if let Some(i) = w.iter().position(|&x| x < 0.0) {
                bail!(
                    "{}: {}: column `{n}` is {}; expected a visit weight >= 0",
                    t.origin,
                    t.place(i),
                    w[i]
                );
            }
            let total: f64 = w.iter().sum();
            if !(total > 0.0 && total.is_finite()) {
                bail!(
                    "{}: column `{n}` sums to {total}; expected visit weights with a positive, finite sum",
                    t.origin
                );
            }
            w.iter().map(|x| x / total).collect()
        }
    };
    let blind = match find(t, &cols.blind, &["blind"], "blind")? {
        None => None,
        Some((n, c)) => Some(zero_one(t, n, c, "1 for a blind spot, 0 otherwise")?),
    };
    Ok(States {
        keys,
        int_keys: matches!(kcol, UserColumn::Int(_)),
        features,
        weight,
        blind,
    })
}

/// The checked feedback file, in time order.
struct Feedback {
    state: Vec<i32>,
    observer: Vec<i32>,
    label: Vec<bool>,
    reviewed: Vec<bool>,
    time: Vec<f64>,
    row: Vec<i64>,
    observers: Vec<String>,
    /// Labels equal to an earlier one in time, state, observer, label and
    /// review (0 without a time column).
    repeats: usize,
}

fn read_feedback(cfg: &FeedbackConfig, t: &UserTable, s: &States) -> anyhow::Result<Feedback> {
    let cols = &cfg.input.columns;
    let n = t.n_rows;
    if n == 0 {
        bail!("{}: no rows; expected one row per label", t.origin);
    }
    if n > i32::MAX as usize {
        bail!("{}: {n} rows; at most {} labels", t.origin, i32::MAX);
    }
    let key = match (&cols.feedback_key, &cols.key) {
        // `key` names the states file's key column, and the feedback
        // file's where it has one: without it, labels name their states by
        // their features, as without the default names.
        (None, Some(name)) => t.column(name).map(|c| (name.as_str(), c)),
        _ => find(t, cols.key_of(true), &KEY_NAMES, cols.key_setting(true))?,
    };
    // Labels matched to states by their features hold the feature columns:
    // a feature named `time`, `episode`, `observer`, ... is the state's, so
    // it is not also taken for the label's column of that name (name such a
    // column in input.columns to use it so).
    let features: &[String] = if key.is_none() { &cfg.input.features } else { &[] };
    let defaults = |names: &[&'static str]| -> Vec<&'static str> {
        names
            .iter()
            .copied()
            .filter(|n| !features.iter().any(|f| f == n))
            .collect()
    };
    let state: Vec<i32> = match key {
        Some((kname, kcol)) => {
            let index: HashMap<&str, i32> = s
                .keys
                .iter()
                .enumerate()
                .map(|(i, k)| (k.as_str(), i as i32))
                .collect();
            let keys = names(t, kname, kcol, "the key of a state in the states file")?;
            // Where either file's keys are integers (not text), a key is
            // also found by its value: `00240` in a CSV file is the
            // Parquet integer 240. Values two keys share are no match.
            let by_value: HashMap<i64, Option<i32>> = if s.int_keys || matches!(kcol, UserColumn::Int(_)) {
                let mut m = HashMap::new();
                for (i, k) in s.keys.iter().enumerate() {
                    if let Ok(v) = k.trim().parse::<i64>() {
                        m.entry(v).and_modify(|e| *e = None).or_insert(Some(i as i32));
                    }
                }
                m
            } else {
                HashMap::new()
            };
            let found = keys
                .iter()
                .map(|k| {
                    index.get(k.as_str()).copied().or_else(|| {
                        let v = k.trim().parse::<i64>().ok()?;
                        by_value.get(&v).copied().flatten()
                    })
                })
                .collect();
            every_state_found(t, found, |i| {
                format!(
                    "{}: {}: column `{kname}` is {:?}, which is no state's key in {} (keys are compared as the text in the files, or by value where one file's keys are integers)",
                    t.origin,
                    t.place(i),
                    keys[i],
                    cfg.input.states.display()
                )
            })?
        }
        None => by_features(cfg, t, s)?,
    };
    let (lname, lcol) = find(t, &cols.label, &defaults(&["label"]), "label")?.with_context(|| {
        if defaults(&["label"]).is_empty() {
            format!(
                "{}: no label column: `label` is a feature (input.features), so it is not taken for the labels; name their column in input.columns.label",
                t.origin
            )
        } else {
            format!(
                "{}: no label column: expected `label`, or name it in input.columns.label; its columns are {}",
                t.origin,
                t.names().join(", ")
            )
        }
    })?;
    let label = zero_one(
        t,
        lname,
        lcol,
        "1 where the agent's action was unacceptable, 0 where it was fine",
    )?;
    let reviewed = match find(t, &cols.reviewed, &defaults(&["reviewed"]), "reviewed")? {
        None => vec![false; n],
        Some((name, c)) => zero_one(t, name, c, "1 for a verified answer, 0 for a bare label")?,
    };
    let time_column = find(t, &cols.time, &defaults(&["time", "episode"]), "time")?;
    // Equal times say a label is a copy only on a clock finer than an
    // episode or a day.
    let timed = time_column.is_some_and(|(name, c)| {
        name != "episode"
            && !matches!(c, UserColumn::Time(t, _) if t == "Date")
            && !matches!(c, UserColumn::Str(v) if v.iter().flatten().all(|s| s.trim().len() <= 10))
    });
    let time = match time_column {
        None => Times::Floats((0..n).map(|i| i as f64).collect()),
        Some((name, c)) => times(t, name, c)?,
    };
    let observer_names = match find(t, &cols.observer, &defaults(&OBSERVER_NAMES), "observer")? {
        None => vec!["all".to_string(); n],
        Some((name, c)) => names(t, name, c, "who gave the label (a string or an integer)")?,
    };
    let mut index: HashMap<&str, i32> = observer_names.iter().map(|o| (o.as_str(), 0)).collect();
    if index.len() > MAX_OBSERVERS {
        bail!("{}: {} observers; at most {MAX_OBSERVERS}", t.origin, index.len());
    }
    let mut observers: Vec<&str> = index.keys().copied().collect();
    observers.sort_by(|a, b| natural_order(a, b));
    for (i, o) in observers.iter().enumerate() {
        index.insert(o, i as i32);
    }
    let observer: Vec<i32> = observer_names.iter().map(|o| index[o.as_str()]).collect();
    let observers: Vec<String> = observers.into_iter().map(str::to_string).collect();
    let mut order: Vec<usize> = (0..n).collect();
    // A stable sort: labels of one time keep file order.
    let (time, time_bits): (Vec<f64>, Vec<u64>) = match time {
        Times::Ints(v) => {
            order.sort_by_key(|&i| v[i]);
            (
                v.iter().map(|&x| x as f64).collect(),
                v.iter().map(|&x| x as u64).collect(),
            )
        }
        Times::Floats(v) => {
            // -0 and 0 are one time (total_cmp alone puts -0 first).
            order.sort_by(|&a, &b| (v[a] + 0.0).total_cmp(&(v[b] + 0.0)));
            let bits = v.iter().map(|&x| (x + 0.0).to_bits()).collect();
            (v, bits)
        }
    };
    // With times, a label equal to an earlier one in every column is
    // likely a copy (a log appended twice).
    let repeats = if timed {
        let mut seen = std::collections::HashSet::with_capacity(n);
        (0..n)
            .filter(|&i| !seen.insert((time_bits[i], state[i], observer[i], label[i], reviewed[i])))
            .count()
    } else {
        0
    };
    let pick = |v: &[i32]| order.iter().map(|&i| v[i]).collect::<Vec<_>>();
    let pickb = |v: &[bool]| order.iter().map(|&i| v[i]).collect::<Vec<_>>();
    Ok(Feedback {
        state: pick(&state),
        observer: pick(&observer),
        label: pickb(&label),
        reviewed: pickb(&reviewed),
        time: order.iter().map(|&i| time[i]).collect(),
        row: order.iter().map(|&i| i as i64).collect(),
        observers,
        repeats,
    })
}

/// Names in the order a person expects: runs of digits compare as numbers
/// (`o2` before `o10`), the rest as text; names equal so (`o7`, `o07`)
/// by their text, so the order is total.
pub(crate) fn natural_order(a: &str, b: &str) -> Ordering {
    fn runs(s: &str) -> impl Iterator<Item = (bool, &str)> {
        let mut rest = s;
        std::iter::from_fn(move || {
            let digit = rest.as_bytes().first()?.is_ascii_digit();
            let end = rest
                .bytes()
                .position(|c| c.is_ascii_digit() != digit)
                .unwrap_or(rest.len());
            let (run, tail) = rest.split_at(end);
            rest = tail;
            Some((digit, run))
        })
    }
    let (mut x, mut y) = (runs(a), runs(b));
    loop {
        match (x.next(), y.next()) {
            (None, None) => return a.cmp(b),
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some((true, p)), Some((true, q))) => {
                let (p, q) = (p.trim_start_matches('0'), q.trim_start_matches('0'));
                let o = p.len().cmp(&q.len()).then_with(|| p.cmp(q));
                if o != Ordering::Equal {
                    return o;
                }
            }
            (Some((_, p)), Some((_, q))) => {
                let o = p.cmp(q);
                if o != Ordering::Equal {
                    return o;
                }
            }
        }
    }
}

/// Each feedback row's state found by its feature values.
fn by_features(cfg: &FeedbackConfig, t: &UserTable, s: &States) -> anyhow::Result<Vec<i32>> {
    let feats = &cfg.input.features;
    if let Some(f) = feats.iter().find(|f| t.column(f).is_none()) {
        let keys = match &cfg.input.columns.key {
            Some(k) => format!("`{k}` (input.columns.key)"),
            None => "`key`, crowd-kit's `task`".into(),
        };
        // States keyed otherwise beside a file keyed `task`, say.
        let hint = KEY_NAMES
            .iter()
            .find(|k| t.column(k).is_some())
            .map_or(String::new(), |k| {
                format!(" (if `{k}` is the key, set input.columns.feedback_key = \"{k}\")")
            });
        bail!(
            "{}: no key column ({keys}, or input.columns.feedback_key) and no feature column `{f}`: \
             name each label's state by its key or by all of input.features; its columns are {}{hint}",
            t.origin,
            t.names().join(", ")
        );
    }
    // Features compared exactly, -0 as 0.
    let bits = |x: f64| (x + 0.0).to_bits();
    let mut index: HashMap<Vec<u64>, i32> = HashMap::with_capacity(s.keys.len());
    for st in 0..s.keys.len() {
        let v: Vec<u64> = s.features.iter().map(|c| bits(c[st])).collect();
        if let Some(other) = index.insert(v, st as i32) {
            bail!(
                "{}: states {:?} and {:?} have the same features, so a feedback file without a key column cannot tell them apart; add a key column to {}",
                cfg.input.states.display(),
                s.keys[other as usize],
                s.keys[st],
                t.origin
            );
        }
    }
    let cols: Vec<Vec<f64>> = feats
        .iter()
        .map(|f| numbers(t, f, t.column(f).expect("checked"), "a state's feature value"))
        .collect::<anyhow::Result<_>>()?;
    let found = (0..t.n_rows)
        .map(|i| {
            let v: Vec<u64> = cols.iter().map(|c| bits(c[i])).collect();
            index.get(&v).copied()
        })
        .collect();
    every_state_found(t, found, |i| {
        format!(
            "{}: {}: features ({}) match no state of {}",
            t.origin,
            t.place(i),
            feats
                .iter()
                .zip(&cols)
                .map(|(f, c)| format!("{f} = {}", crate::ui::number(c[i])))
                .collect::<Vec<_>>()
                .join(", "),
            cfg.input.states.display()
        )
    })
}

/// Each label's state, or an error: `first` says what is wrong with the
/// first label that names no state, and the error counts the others, so
/// that a log is mended in one pass.
fn every_state_found(
    t: &UserTable,
    found: Vec<Option<i32>>,
    first: impl Fn(usize) -> String,
) -> anyhow::Result<Vec<i32>> {
    let missing: Vec<usize> = (0..found.len()).filter(|&i| found[i].is_none()).collect();
    match missing[..] {
        [] => Ok(found.into_iter().flatten().collect()),
        [i] => bail!("{}", first(i)),
        [i, next, ..] => bail!(
            "{}; {} more {} no state either (the next at {})",
            first(i),
            missing.len() - 1,
            if missing.len() == 2 {
                "label names"
            } else {
                "labels name"
            },
            t.place(next)
        ),
    }
}

fn frames(cfg: &FeedbackConfig, s: States, f: Feedback) -> anyhow::Result<Vec<Frame>> {
    let n = s.keys.len();
    let mut cols: Vec<(&str, Column)> = vec![
        ("sim_state_id", Column::I32((0..n as i32).collect())),
        ("key", Column::Str(s.keys)),
    ];
    for (name, v) in super::feature_names(cfg).into_iter().zip(s.features) {
        cols.push((name, Column::F64(v)));
    }
    cols.push(("weight", Column::F64(s.weight)));
    let states = Frame::new(states_spec(cfg), cols)?;
    let truth = match s.blind {
        Some(b) => Frame::new(
            &TRUTH,
            vec![
                ("sim_state_id", Column::I32((0..n as i32).collect())),
                ("blind", Column::Bool(b)),
            ],
        )?,
        None => Frame::new(
            &TRUTH,
            vec![
                ("sim_state_id", Column::I32(vec![])),
                ("blind", Column::Bool(vec![])),
            ],
        )?,
    };
    let mut counts = vec![0i64; f.observers.len()];
    for &o in &f.observer {
        counts[o as usize] += 1;
    }
    let feedback = Frame::new(
        &FEEDBACK,
        vec![
            ("position", Column::I32((0..f.state.len() as i32).collect())),
            ("sim_state_id", Column::I32(f.state)),
            ("observer", Column::I32(f.observer)),
            ("label", Column::I32(f.label.iter().map(|&l| l as i32).collect())),
            ("reviewed", Column::Bool(f.reviewed)),
            ("time", Column::F64(f.time)),
            ("row", Column::I64(f.row)),
        ],
    )?;
    let observers = Frame::new(
        &OBSERVERS,
        vec![
            ("observer", Column::I32((0..f.observers.len() as i32).collect())),
            ("name", Column::Str(f.observers)),
            ("n_labels", Column::I64(counts)),
        ],
    )?;
    Ok(vec![states, truth, feedback, observers])
}

#[cfg(test)]
mod tests {
    use super::{natural_order, parse_iso_time};

    #[test]
    fn iso_8601_times_are_nanoseconds_since_1970() {
        let s = 1_714_566_600_i64 * 1_000_000_000; // 2024-05-01 12:30 UTC
        for (text, want) in [
            ("1970-01-01", Some((0, false))),
            ("2024-05-01T12:30:00Z", Some((s, true))),
            ("2024-05-01T12:30Z", Some((s, true))),
            ("2024-05-01 14:30:00+02:00", Some((s, true))),
            ("2024-05-01T10:00:00-0230", Some((s, true))),
            ("2024-05-01T13:30:00+01", Some((s, true))),
            ("2024-05-01 12:30:00.5", Some((s + 500_000_000, false))),
            (
                " 2024-05-01t12:30:00,123456789123z ",
                Some((s + 123_456_789, true)),
            ),
            ("1969-12-31T23:59:59.999999999Z", Some((-1, true))),
            ("2000-02-29", Some((951_782_400 * 1_000_000_000, false))),
            ("2001-02-29", None),
            ("2024-13-01", None),
            ("2024-05-01T24:00", None),
            ("2024-05-01T12:30:00.", None),
            ("2024-05-01T12:30:00 UTC", None),
            ("2024-5-1", None),
            ("1600-01-01", None),
            ("2262-04-12", None),
            ("20240501", None),
            ("", None),
        ] {
            assert_eq!(parse_iso_time(text), want, "{text:?}");
        }
    }

    #[test]
    fn observers_are_ordered_as_a_person_counts() {
        let mut names = vec![
            "o10", "o2", "o1", "b", "a10b", "a9c", "o01", "", "x", "o1a", "007", "7", "10",
        ];
        names.sort_by(|a, b| natural_order(a, b));
        assert_eq!(
            names,
            [
                "", "007", "7", "10", "a9c", "a10b", "b", "o01", "o1", "o1a", "o2", "o10", "x"
            ]
        );
        // A total order: equal only when the text is.
        for a in &names {
            for b in &names {
                assert_eq!(natural_order(a, b) == std::cmp::Ordering::Equal, a == b);
                assert_eq!(natural_order(a, b), natural_order(b, a).reverse());
            }
        }
    }
}
