//! The feedback study's report (`crate::byo`): who labelled how well, how
//! the model improves with labels, and where the agent should ask for help.
//! Pure: the stage reads the tables and writes the files.

use super::figures::{Pending, place};
use super::md::{num, table};
use super::plot::{self, Chart, LegendEntry, Panel, Series};
use super::summary::Stat;
use super::{Cell, Report, SummaryTable};
use crate::evaluate::Estimate;

/// One observer, with the rates their labels show against `blind` when the
/// user gave it.
pub struct ObserverRow {
    pub name: String,
    pub n_labels: i64,
    /// P(label 1 | blind spot) and P(label 0 | safe) over their labels.
    pub true_pi_1_1: Option<f64>,
    pub true_pi_0_0: Option<f64>,
}

/// One `ds_params` row.
pub struct DsRow {
    pub observer: String,
    pub budget: i32,
    pub pi_1_1: f64,
    pub pi_0_0: f64,
}

/// One `evaluation` row, with its method.
pub struct EvalRow {
    pub method: String,
    pub budget: i32,
    pub cv_f1: Option<f64>,
    pub f1: Option<f64>,
    pub query_rate: f64,
    pub predicted_share: f64,
}

/// One of the states most likely to be blind spots.
pub struct TopRow {
    pub key: String,
    pub features: Vec<f64>,
    pub weight: f64,
    pub p_blind: f64,
    /// `None` over one run.
    pub p_blind_se: Option<f64>,
    pub ask_share: f64,
    pub blind: Option<bool>,
}

pub struct FeedbackReport {
    pub n_states: usize,
    pub n_labels: usize,
    pub runs: u64,
    pub budgets: Vec<i32>,
    pub methods: Vec<String>,
    /// Every run holds the same labels (`sample.order = "time"`).
    pub same_labels: bool,
    pub has_truth: bool,
    pub observers: Vec<ObserverRow>,
    pub ds: Vec<DsRow>,
    /// The (budget, run) cells whose DS stopped at `max_iter` unconverged,
    /// by budget then run.
    pub ds_unconverged: Vec<(i32, i32)>,
    pub evaluation: Vec<EvalRow>,
    pub feature_names: Vec<String>,
    /// The method whose scores rank the states, and its top states.
    pub top_method: String,
    pub top: Vec<TopRow>,
}

/// Mean ± standard error over the runs' values (`n` = runs).
fn est(xs: &[f64]) -> Option<Stat> {
    Estimate::of(xs).map(|est| Stat { est, n: xs.len() })
}

fn show(e: Option<Stat>) -> String {
    super::md::est(e, 3)
}

fn float(x: Option<f64>) -> Cell {
    Cell::Float(x)
}

pub fn build(r: &FeedbackReport) -> Report {
    let last = r.budgets.last().copied().unwrap_or(0);
    let mut md = String::from("# Blind spots of your agent\n\n");
    md.push_str(&format!(
        "{} states, {} labels from {} observer{}; {} budgets ({}), {} run{} each; methods: {}. \
         Every figure is a mean ± standard error over runs{}; \"(1 run)\" marks one over a \
         single run, which has no standard error.\n\n",
        r.n_states,
        r.n_labels,
        r.observers.len(),
        if r.observers.len() == 1 { "" } else { "s" },
        r.budgets.len(),
        r.budgets
            .iter()
            .map(|b| b.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        r.runs,
        if r.runs == 1 { "" } else { "s" },
        r.methods.join(", "),
        if r.has_truth {
            "; F1 is against the states table's `blind` column, weighted by visits"
        } else {
            "; without a `blind` column, F1 is the search's cross-validated F1 on the labels"
        }
    ));
    let mut tables = Vec::new();

    // Observers.
    md.push_str(&format!(
        "## Observers\n\nDawid-Skene's estimate of each observer's confusion at budget {last}: \
        sensitivity P(label 1 | blind spot) and specificity P(label 0 | safe)"
    ));
    md.push_str(if r.has_truth {
        ", beside the rates their labels show against `blind`."
    } else {
        "."
    });
    md.push_str(if r.same_labels {
        " In time order every run holds the same labels, so these estimates do not vary over runs."
    } else {
        ""
    });
    if !r.ds_unconverged.is_empty() {
        let mut budgets: Vec<i32> = r.ds_unconverged.iter().map(|c| c.0).collect();
        budgets.dedup();
        md.push_str(&format!(
            " Its EM stopped at aggregate.max_iter without converging in {} of {} cells (budget{} {}): \
             their labels are its last iterate, so raise max_iter or read them with care.",
            r.ds_unconverged.len(),
            r.budgets.len() as u64 * r.runs,
            if budgets.len() == 1 { "" } else { "s" },
            budgets
                .iter()
                .map(|b| b.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    md.push_str("\n\n");
    let mut rows = Vec::new();
    let mut data = Vec::new();
    for o in &r.observers {
        let of = |f: fn(&DsRow) -> f64| {
            let v: Vec<f64> =
                r.ds.iter()
                    .filter(|d| d.observer == o.name && d.budget == last)
                    .map(f)
                    .collect();
            est(&v)
        };
        let (sens, spec) = (of(|d| d.pi_1_1), of(|d| d.pi_0_0));
        let mut row = vec![o.name.clone(), o.n_labels.to_string(), show(sens), show(spec)];
        if r.has_truth {
            row.push(num(o.true_pi_1_1, 3));
            row.push(num(o.true_pi_0_0, 3));
        }
        rows.push(row);
        data.push(vec![
            Cell::Str(o.name.clone()),
            Cell::Int(o.n_labels),
            float(sens.map(|e| e.est.mean)),
            float(sens.and_then(|e| e.sem())),
            float(spec.map(|e| e.est.mean)),
            float(spec.and_then(|e| e.sem())),
            float(o.true_pi_1_1),
            float(o.true_pi_0_0),
        ]);
    }
    let mut header = vec!["Observer", "Labels", "Sensitivity (DS)", "Specificity (DS)"];
    if r.has_truth {
        header.extend(["Sensitivity (true)", "Specificity (true)"]);
    }
    if r.ds.is_empty() {
        md.push_str("(DS is not among `aggregate.methods`, so no confusion was estimated.)\n\n");
    }
    md.push_str(&table(&header, &rows));
    tables.push(SummaryTable {
        name: "observers".into(),
        columns: [
            "observer",
            "n_labels",
            "sensitivity",
            "sensitivity_se",
            "specificity",
            "specificity_se",
            "true_sensitivity",
            "true_specificity",
        ]
        .map(String::from)
        .to_vec(),
        rows: data,
    });

    // Learning curve.
    let score_name = if r.has_truth { "F1" } else { "CV F1" };
    md.push_str(&format!(
        "## Learning curve\n\n{score_name} and query rate (the share of the agent's visits where the model asks for help) against budget. \
         The predicted blind share is the visit-weighted mean of the forest's P(blind spot): a score of a forest trained on \
         oversampled blind spots, so not calibrated to the true share of blind spots (usually above it); the query rate is what \
         the agent would do.{}\n\n",
        if r.methods.iter().any(|m| m == "al") {
            " An all-labels (AL) model is scored here on the states file, where most states have labels and its trees \
             repeat each state's own mix of them (a state that noisy observers often flag is flagged); on states without \
             labels it can score otherwise (`f1_unlabelled` of the `evaluation` table, where there are such states)."
        } else {
            ""
        }
    ));
    let colors = [
        plot::BLUE,
        plot::ORANGE,
        plot::GREEN,
        plot::VERMILLION,
        plot::PURPLE,
    ];
    let (mut f1_series, mut q_series, mut legend, mut data, mut rows) =
        (vec![], vec![], vec![], vec![], vec![]);
    for (mi, m) in r.methods.iter().enumerate() {
        let color = colors[mi % colors.len()];
        let (mut f1_pts, mut q_pts) = (vec![], vec![]);
        for &b in &r.budgets {
            let cell: Vec<&EvalRow> = r
                .evaluation
                .iter()
                .filter(|e| &e.method == m && e.budget == b)
                .collect();
            let score: Vec<f64> = cell
                .iter()
                .filter_map(|e| if r.has_truth { e.f1 } else { e.cv_f1 })
                .collect();
            let q: Vec<f64> = cell.iter().map(|e| e.query_rate).collect();
            let share: Vec<f64> = cell.iter().map(|e| e.predicted_share).collect();
            let (s, q, share) = (est(&score), est(&q), est(&share));
            if let Some(s) = s {
                f1_pts.push((f64::from(b), s.est.mean, s.est.sem));
            }
            if let Some(q) = q {
                q_pts.push((f64::from(b), q.est.mean, q.est.sem));
            }
            rows.push(vec![m.clone(), b.to_string(), show(s), show(q), show(share)]);
            data.push(vec![
                Cell::Str(m.clone()),
                Cell::Int(b.into()),
                float(s.map(|e| e.est.mean)),
                float(s.and_then(|e| e.sem())),
                float(q.map(|e| e.est.mean)),
                float(q.and_then(|e| e.sem())),
                float(share.map(|e| e.est.mean)),
                float(share.and_then(|e| e.sem())),
            ]);
        }
        let line = |points| Series {
            color,
            dashed: false,
            band: true,
            secondary: false,
            points,
        };
        f1_series.push(line(f1_pts));
        q_series.push(line(q_pts));
        legend.push(LegendEntry {
            label: m.to_uppercase(),
            color,
            dashed: false,
        });
    }
    md.push_str(&table(
        &[
            "Method",
            "Budget",
            score_name,
            "Query rate",
            "Predicted blind share",
        ],
        &rows,
    ));
    let chart = Chart {
        title: "Learning curve".into(),
        cols: 2,
        panels: vec![
            Panel {
                title: score_name.into(),
                x_label: "Budget (labels)".into(),
                y_label: score_name.into(),
                y_range: Some((0.0, 1.0)),
                y2: None,
                series: f1_series,
            },
            Panel {
                title: "Query rate".into(),
                x_label: "Budget (labels)".into(),
                y_label: "Share of visits asking for help".into(),
                y_range: Some((0.0, 1.0)),
                y2: None,
                series: q_series,
            },
        ],
        legend,
    };
    let fig = Pending::lines(
        "learning_curve".into(),
        format!("{score_name} and query rate against budget, mean ± standard error over runs."),
        chart,
    );
    md.push_str(&place(&fig));
    tables.push(SummaryTable {
        name: "learning_curve_data".into(),
        columns: [
            "method",
            "budget",
            "score",
            "score_se",
            "query_rate",
            "query_rate_se",
            "predicted_share",
            "predicted_share_se",
        ]
        .map(String::from)
        .to_vec(),
        rows: data,
    });

    // Top states.
    md.push_str(&format!(
        "## Where to ask for help\n\nThe {} states with the largest P(blind spot) × visit weight under {} at budget {last}: \
         the blind spots that cost the agent most. `asks` is the share of runs whose model asks for help there.\n\n",
        r.top.len(),
        r.top_method.to_uppercase()
    ));
    let mut header: Vec<&str> = vec!["Key"];
    header.extend(r.feature_names.iter().map(|s| s.as_str()));
    header.extend(["Weight", "P(blind spot)", "asks"]);
    if r.has_truth {
        header.push("blind");
    }
    let mut rows = Vec::new();
    let mut data = Vec::new();
    for t in &r.top {
        let mut row = vec![t.key.clone()];
        row.extend(t.features.iter().map(|&x| crate::ui::number(x)));
        // Four decimals, or three significant digits below 0.001 (a weight
        // among 50,000 states is 2e-5).
        row.push(if t.weight >= 1e-3 || t.weight == 0.0 {
            format!("{:.4}", t.weight)
        } else {
            format!("{:.2e}", t.weight)
        });
        row.push(super::md::mean_and_sem(t.p_blind, t.p_blind_se, 3));
        row.push(format!("{:.2}", t.ask_share));
        if let Some(b) = t.blind {
            row.push(if b { "yes" } else { "no" }.into());
        }
        rows.push(row);
        let mut d = vec![Cell::Str(t.key.clone())];
        d.extend(t.features.iter().map(|&x| Cell::Float(Some(x))));
        d.extend([
            Cell::Float(Some(t.weight)),
            Cell::Float(Some(t.p_blind)),
            Cell::Float(t.p_blind_se),
            Cell::Float(Some(t.ask_share)),
            Cell::Int(t.blind.map_or(-1, i64::from)),
        ]);
        data.push(d);
    }
    md.push_str(&table(&header, &rows));
    let mut columns = vec!["key".to_string()];
    columns.extend(r.feature_names.iter().cloned());
    columns.extend(["weight", "p_blind", "p_blind_se", "ask_share", "blind"].map(String::from));
    tables.push(SummaryTable {
        name: "top_states".into(),
        columns,
        rows: data,
    });
    md.push_str(
        "`blind` in `top_states.parquet` is 1 or 0, and -1 where the states table has no `blind` column.\n",
    );

    let figures = match fig.render() {
        Ok(f) => vec![f],
        Err(e) => {
            md.push_str(&format!("\n(The figure could not be drawn: {e}.)\n"));
            Vec::new()
        }
    };
    Report {
        markdown: md,
        figures,
        tables,
    }
}
