//! GitHub-flavoured Markdown helpers: pipe tables whose cells cannot break
//! the table (pipes escaped, line breaks flattened), and the number formats
//! used throughout, with "—" wherever there is no value.

use super::summary::{Degenerate, Stat};

pub(crate) const DASH: &str = "—";

/// A cell's text made safe inside a pipe table.
fn cell(s: &str) -> String {
    let flat = s.replace(['\n', '\r'], " ").replace('|', "\\|");
    if flat.trim().is_empty() {
        DASH.to_string()
    } else {
        flat
    }
}

/// A pipe table: header, delimiter row, one line per row. Short rows are
/// padded with "—" so every line has the header's column count.
pub(crate) fn table(header: &[&str], rows: &[Vec<String>]) -> String {
    let mut out = String::new();
    let line = |cells: Vec<String>| format!("| {} |\n", cells.join(" | "));
    out.push_str(&line(header.iter().map(|h| cell(h)).collect()));
    out.push_str(&line(header.iter().map(|_| "---".to_string()).collect()));
    for r in rows {
        let mut cells: Vec<String> = r.iter().take(header.len()).map(|c| cell(c)).collect();
        cells.resize(header.len(), DASH.to_string());
        out.push_str(&line(cells));
    }
    out.push('\n');
    out
}

pub(crate) fn num(x: Option<f64>, decimals: usize) -> String {
    match x {
        Some(v) => format!("{v:.decimals$}"),
        None => DASH.to_string(),
    }
}

/// `mean ± sem`, or `mean (1 run)` where one run has no standard error.
pub(crate) fn mean_and_sem(mean: f64, sem: Option<f64>, decimals: usize) -> String {
    match sem {
        Some(sem) => format!("{mean:.decimals$} ± {sem:.decimals$}"),
        None => format!("{mean:.decimals$} (1 run)"),
    }
}

/// [`mean_and_sem`] of a cell, or "—".
pub(crate) fn est(s: Option<Stat>, decimals: usize) -> String {
    match s {
        Some(s) => mean_and_sem(s.est.mean, s.sem(), decimals),
        None => DASH.to_string(),
    }
}

/// "n = 50 runs" or "n = 3–50 runs" over the cells that have data, with
/// "(the paper: 50)" when fewer than the paper's.
pub(crate) fn runs(ns: impl IntoIterator<Item = usize>) -> String {
    let ns: Vec<usize> = ns.into_iter().collect();
    let paper = |hi: usize| {
        if hi < super::paper::RUNS {
            format!(" (the paper: {})", super::paper::RUNS)
        } else {
            String::new()
        }
    };
    match (ns.iter().min(), ns.iter().max()) {
        (Some(lo), Some(hi)) if lo == hi => format!("n = {lo} runs{}", paper(*hi)),
        (Some(lo), Some(hi)) => format!("n = {lo}–{hi} runs{}", paper(*hi)),
        _ => "no runs".to_string(),
    }
}

/// When the study is smaller than the paper's protocol, a sentence saying
/// so and what it means for the verdicts; otherwise nothing.
pub(crate) fn smaller_than_paper(runs: usize, budgets: usize) -> Option<String> {
    use super::paper::{BUDGETS, RUNS};
    if runs >= RUNS && budgets >= BUDGETS {
        return None;
    }
    Some(format!(
        "This study is smaller than the paper's protocol: {runs} runs per cell (the paper: {RUNS}) and \
         {budgets} budgets (the paper: {BUDGETS}). Its standard errors are wider, so a difference must be \
         larger to count and a claim can fail here that holds at the paper's size."
    ))
}

/// A cell's degenerate runs after its mean, as " [3 none, 1 all, 2 undef]",
/// or nothing when there are none (the legend is [`DEGENERATE_LEGEND`]).
pub(crate) fn degenerate(d: Degenerate) -> String {
    let parts: Vec<String> = [
        (d.flags_none, "none"),
        (d.flags_all, "all"),
        (d.f1_undefined, "undef"),
    ]
    .iter()
    .filter(|(n, _)| *n > 0)
    .map(|(n, what)| format!("{n} {what}"))
    .collect();
    if parts.is_empty() {
        String::new()
    } else {
        format!(" [{}]", parts.join(", "))
    }
}

/// What the brackets of [`degenerate`] say.
pub(crate) const DEGENERATE_LEGEND: &str = "In brackets, the runs of a cell that are degenerate: \
    *none*, the model flags no state at all (its threshold is above every probability); *all*, it \
    flags every state; *undef*, F1 is undefined on the cell's states (no blind spot there and none \
    flagged), and the run is left out of the mean.";
