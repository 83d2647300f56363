//! The study's report (docs/METHOD.md §7–§8): from the evaluation rows of every run to
//! REPORT.md text, the paper's figures as SVG and PNG, and the summarised
//! data behind every table and figure, ready to be written as Parquet. The
//! module is pure: no IO, no clock, no randomness, so the same rows always
//! give byte-identical output. Every number in the text, and every verdict
//! on the paper's claims, is computed here from the rows (claims through
//! `crate::evaluate`'s checks); nothing is written by hand but the paper's
//! own published values, which are shown beside ours.
//!
//! Layout: `summary` indexes the rows and summarises them per cell as mean ±
//! standard error over runs; `paper` holds the published values; `tables`
//! builds Tables 2 and 3; `figures` builds Figures 4 and 6 and `plot` draws
//! them; `checks` states and checks each claim; `md` formats Markdown.

mod checks;
mod coverage;
pub mod feedback;
mod figures;
mod md;
mod paper;
mod plot;
mod summary;
mod tables;

#[cfg(test)]
mod tests;

use serde::{Deserialize, Serialize};

pub(crate) use md::table as markdown_table;
pub(crate) use md::{DEGENERATE_LEGEND, degenerate as degenerate_marks, mean_and_sem};
pub use summary::TYPES;
pub(crate) use summary::{Degenerate, decides};
pub(crate) use summary::{ORACLES, domain_title, oracle_title};

/// One classifier score of one run (docs/METHOD.md §7): a domain, oracle, feedback
/// type, aggregation method, run, budget and subset of simulator states.
/// Undefined scores (e.g. precision with nothing predicted) are `None`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricRow {
    pub domain: String,
    /// `strict` or `lenient`.
    pub oracle: String,
    /// `R-A`, `R-AM`, `D-A`, `D-AM` or `C`.
    pub feedback: String,
    /// `ds`, `mv` or `al`.
    pub method: String,
    pub run: i32,
    pub budget: i32,
    /// `seen`, `unseen` or `all`.
    pub subset: String,
    pub f1: Option<f64>,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    pub accuracy: Option<f64>,
    pub average_precision: Option<f64>,
    pub mse: Option<f64>,
    /// States of the subset the model flags as blind spots, and the
    /// subset's size: on the `all` subset, 0 is a model that flags nothing
    /// and `n_states` one that flags everything.
    pub n_flagged: i32,
    pub n_states: i32,
}

/// One oracle-in-the-loop result of one run (docs/METHOD.md §7).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OilRow {
    pub domain: String,
    pub oracle: String,
    pub feedback: String,
    pub run: i32,
    pub budget: i32,
    /// `model` (queries where the learned model says "blind spot"),
    /// `always` (AQ) or `never` (NQ).
    pub agent: String,
    /// Average episode reward.
    pub reward: f64,
    /// Fraction of steps with a query, 0..1.
    pub query_rate: f64,
}

/// Where one feedback type's observations fell at one budget (the
/// `coverage` table of one domain × oracle × type): every real state.
#[derive(Clone, Debug, PartialEq)]
pub struct CoverageSet {
    pub domain: String,
    pub oracle: String,
    pub feedback: String,
    pub budget: i32,
    /// The target state's component names, the hidden feature last.
    pub components: Vec<String>,
    pub states: Vec<CoverageState>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct CoverageState {
    /// Component values, in `components` order.
    pub state: Vec<i32>,
    /// Observations summed over runs.
    pub observations: i64,
    pub blind: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReportSettings {
    /// The budget of Tables 2 and 3 and of the claim checks; `None` takes the
    /// largest budget present, per domain.
    pub table_budget: Option<i32>,
    /// Standard errors a difference must exceed for a claim to hold.
    pub claim_k: f64,
    /// F1 margin of "by a wide margin on random data" (DS over MV and AL).
    pub wide_margin: f64,
    /// "Queries far less": at most this times always-query's rate.
    pub far_less_ratio: f64,
}

impl Default for ReportSettings {
    fn default() -> Self {
        ReportSettings {
            table_budget: None,
            claim_k: 1.0,
            wide_margin: 0.1,
            far_less_ratio: crate::evaluate::FAR_LESS_RATIO,
        }
    }
}

/// Everything the report stage writes.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// REPORT.md; figures are referenced as `<name>.png` beside it.
    pub markdown: String,
    pub figures: Vec<Figure>,
    /// Tables 2 and 3, the claim checks and the data of every figure.
    pub tables: Vec<SummaryTable>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// File stem, e.g. `figure4_catcher`.
    pub name: String,
    pub svg: String,
    pub png: Vec<u8>,
    pub caption: String,
}

/// A summarised table, one row per cell of a table or point of a figure.
#[derive(Clone, Debug, PartialEq)]
pub struct SummaryTable {
    /// File stem, e.g. `table2` or `figure4_catcher_data`.
    pub name: String,
    pub columns: Vec<String>,
    pub rows: Vec<Vec<Cell>>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Cell {
    Str(String),
    Int(i64),
    /// `None` where there was no data.
    Float(Option<f64>),
}

/// Builds the whole report. Missing data (a domain, oracle, feedback type or
/// budget absent from the rows) never panics: it is left out or shown as
/// "—".
pub fn build(metrics: &[MetricRow], oil: &[OilRow], coverage: &[CoverageSet], s: &ReportSettings) -> Report {
    let ix = summary::Index::new(metrics, oil);
    let mut md = String::new();
    let mut tables = Vec::new();
    let mut figures = Vec::new();

    md.push_str("# Discovering Blind Spots in Reinforcement Learning: reproduction report\n\n");
    md.push_str(&overview(&ix, metrics.len(), oil.len(), s));

    let (t2_md, t2) = tables::table2(&ix, s);
    md.push_str(&t2_md);
    tables.push(t2);
    let (t3_md, t3) = tables::table3(&ix, s);
    md.push_str(&t3_md);
    tables.push(t3);

    let mut fig_md = String::new();
    let all = figures::figure4(&ix)
        .into_iter()
        .chain(figures::figure_f1_by_type(&ix))
        .chain(coverage::figure5(coverage))
        .chain(figures::figure6(&ix));
    for (fig, data) in all {
        fig_md.push_str(&figures::place(&fig));
        match fig.render() {
            Ok(f) => figures.push(f),
            Err(e) => fig_md.push_str(&format!("(Figure `{}` could not be drawn: {e}.)\n\n", fig.name)),
        }
        tables.push(data);
    }
    if fig_md.is_empty() {
        md.push_str("## Figures\n\nNo rows to plot.\n\n");
    } else {
        md.push_str("## Figures\n\n");
        md.push_str(&fig_md);
    }

    let (c_md, c) = checks::claims(&ix, s);
    md.push_str(&c_md);
    tables.push(c);

    md.push_str(NOTES);
    Report {
        markdown: md,
        figures,
        tables,
    }
}

fn overview(ix: &summary::Index, n_metrics: usize, n_oil: usize, s: &ReportSettings) -> String {
    let doms: Vec<String> = ix.domains().iter().map(|d| summary::domain_title(d)).collect();
    let budget = match s.table_budget {
        Some(b) => format!("budget {b}"),
        None => "the largest budget present in each domain's rows".to_string(),
    };
    let (runs, budgets) = ix.size();
    let smaller = md::smaller_than_paper(runs, budgets).map_or(String::new(), |s| format!("{s}\n\n"));
    let one = if runs >= 2 {
        " and decides no claim"
    } else {
        " (in a study of one run, claims compare means)"
    };
    format!(
        "{smaller}Generated from {n_metrics} classifier rows and {n_oil} oracle-in-the-loop rows \
         (domains: {}). Every number is a mean ± standard error over runs (sample standard \
         deviation over √n; values within one run are averaged first, so n counts runs); \
         \"(1 run)\" marks a number with a single defined run, which has no standard error{one}. \
         Tables and claim checks use {budget}. A claim holds when each difference exceeds \
         its margin plus k = {} combined standard errors, √(se₁² + se₂²).\n\n",
        if doms.is_empty() {
            "none".to_string()
        } else {
            doms.join(", ")
        },
        s.claim_k
    )
}

const NOTES: &str = "## Notes\n\n\
- The paper publishes Table 2 for Catcher only and Table 3 for FlappyBird only; the \
other domain's paper columns show \"—\". Figures 4 and 6 of the paper are plots whose \
numbers are not in its text, so the claims about them are checked on our rows alone.\n\
- The paper's Figure 4 compares the aggregation methods on states seen in the feedback \
(§5.1), so our Figure 4 and the DS-vs-baselines claim use the `seen` subset.\n\
- The oracle-in-the-loop rows are those of the DS model. Always-query and never-query do \
not depend on the feedback type; where the rows repeat them per type, a run's values are \
averaged before the mean over runs.\n";
