//! The paper's Figures 4 and 6, one figure per domain, each with the
//! summarised data it plots (a `SummaryTable` named `<figure>_data`).
//!
//! Figure 4 (§5.1 of the paper) compares DS, MV and AL aggregation on the
//! states *seen* in the feedback — the paper says so explicitly — for R-AM
//! and D-AM, strict and lenient: F1 against budget, 2 × 2 panels.
//! Figure 6 (§5.3) shows oracle-in-the-loop reward against budget for the DS
//! model of each feedback type, with always- and never-query as reference
//! lines and the model's query percentage on a second axis, one column per
//! feedback type and one row per oracle.

use super::plot::{self, Axis2, Chart, LegendEntry, Panel, Series};
use super::summary::{Index, ORACLES, Stat, domain_title, oracle_title};
use super::{Cell, Figure, SummaryTable};

/// A figure described but not yet drawn.
pub(crate) struct Pending {
    pub name: String,
    pub caption: String,
    chart: Drawn,
}

enum Drawn {
    Lines(Chart),
    Heat(plot::HeatChart),
}

impl Pending {
    pub fn lines(name: String, caption: String, chart: Chart) -> Self {
        Pending {
            name,
            caption,
            chart: Drawn::Lines(chart),
        }
    }

    pub fn heat(name: String, caption: String, chart: plot::HeatChart) -> Self {
        Pending {
            name,
            caption,
            chart: Drawn::Heat(chart),
        }
    }

    pub fn render(&self) -> Result<Figure, String> {
        let (svg, png) = match &self.chart {
            Drawn::Lines(c) => plot::render(c)?,
            Drawn::Heat(c) => plot::render(c)?,
        };
        Ok(Figure {
            name: self.name.clone(),
            svg,
            png,
            caption: self.caption.clone(),
        })
    }
}

/// The figure's Markdown: the PNG inline, a link to the SVG, the caption.
pub(crate) fn place(f: &Pending) -> String {
    // Alt text must not close the image syntax early.
    let alt = f.caption.replace(['[', ']'], "");
    format!(
        "![{alt}]({name}.png)\n\n{caption} ([SVG]({name}.svg); data: `{name}_data`.)\n\n",
        name = f.name,
        caption = f.caption
    )
}

fn str_cell(x: &str) -> Cell {
    Cell::Str(x.to_string())
}

fn stat_cells(x: Stat) -> [Cell; 2] {
    [Cell::Float(Some(x.est.mean)), Cell::Float(x.sem())]
}

/// A file stem part from a domain name: lower case, alphanumerics and `_`.
pub(crate) fn stem(d: &str) -> String {
    d.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect()
}

/// Which F1 a line of a figure plots.
#[derive(Clone, Copy)]
struct F1Cell<'s> {
    d: &'s str,
    o: &'s str,
    t: &'s str,
    m: &'s str,
    sub: &'s str,
}

/// F1 against budget for one cell, as a line with its band, and its points
/// as rows of the figure's data table (domain, oracle, type, method,
/// subset, budget, mean, sem, n).
fn f1_line(
    ix: &Index,
    c: F1Cell,
    budgets: &[i32],
    color: plot::RGBColor,
    rows: &mut Vec<Vec<Cell>>,
) -> Series {
    let mut points = Vec::new();
    for &b in budgets {
        if let Some(x) = ix.f1(c.d, c.o, c.t, c.m, c.sub, b) {
            points.push((f64::from(b), x.est.mean, x.est.sem));
            let [mean, sem] = stat_cells(x);
            rows.push(vec![
                str_cell(c.d),
                str_cell(c.o),
                str_cell(c.t),
                str_cell(c.m),
                str_cell(c.sub),
                Cell::Int(b.into()),
                mean,
                sem,
                Cell::Int(x.n as i64),
            ]);
        }
    }
    Series {
        color,
        dashed: false,
        band: true,
        secondary: false,
        points,
    }
}

/// The data table of an F1-against-budget figure: the rows `f1_line` wrote.
fn f1_data(name: &str, rows: Vec<Vec<Cell>>) -> SummaryTable {
    SummaryTable {
        name: format!("{name}_data"),
        columns: [
            "domain", "oracle", "type", "method", "subset", "budget", "mean", "sem", "n",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    }
}

const METHODS: [(&str, &str, plot::RGBColor); 3] = [
    ("ds", "DS (Dawid–Skene)", plot::BLUE),
    ("mv", "MV (majority vote)", plot::ORANGE),
    ("al", "AL (all labels)", plot::GREEN),
];

pub(crate) fn figure4(ix: &Index) -> Vec<(Pending, SummaryTable)> {
    let mut out = Vec::new();
    for &d in ix.domains() {
        if !ix.has_metrics(d) {
            continue;
        }
        let budgets = ix.metric_budgets(d);
        let mut panels = Vec::new();
        let mut rows = Vec::new();
        for t in ["R-AM", "D-AM"] {
            for o in ORACLES {
                let mut series = Vec::new();
                for (m, _, color) in METHODS {
                    let cell = F1Cell {
                        d,
                        o,
                        t,
                        m,
                        sub: "seen",
                    };
                    series.push(f1_line(ix, cell, &budgets, color, &mut rows));
                }
                panels.push(Panel {
                    title: format!("{t}, {}", oracle_title(o)),
                    x_label: "Budget (oracle labels)".into(),
                    y_label: "F1 on seen states".into(),
                    // A little room below 0 so a line at F1 = 0 is not hidden by the axis.
                    y_range: Some((-0.03, 1.05)),
                    y2: None,
                    series,
                });
            }
        }
        let title = domain_title(d);
        let name = format!("figure4_{}", stem(d));
        let caption = format!(
            "Figure 4, {title}: visit-weighted F1 on states seen in the feedback against budget, \
             for DS, MV and AL aggregation of R-AM and D-AM feedback with a strict and a lenient \
             oracle. Lines are means over runs; shaded bands are ± 1 standard error."
        );
        let chart = Chart {
            title: format!("{title}: aggregation methods (F1 on seen states)"),
            cols: 2,
            panels,
            legend: METHODS
                .iter()
                .map(|(_, label, color)| LegendEntry {
                    label: label.to_string(),
                    color: *color,
                    dashed: false,
                })
                .collect(),
        };
        let data = f1_data(&name, rows);
        out.push((Pending::lines(name, caption, chart), data));
    }
    out
}

/// The five feedback types' colours, in the paper's order.
const TYPE_COLORS: [(&str, plot::RGBColor); 5] = [
    ("R-A", plot::BLUE),
    ("R-AM", plot::GREEN),
    ("D-A", plot::ORANGE),
    ("D-AM", plot::VERMILLION),
    ("C", plot::PURPLE),
];

/// F1 against budget for every feedback type (DS), one panel per oracle
/// and subset: how much each kind of feedback teaches, and how fast.
pub(crate) fn figure_f1_by_type(ix: &Index) -> Vec<(Pending, SummaryTable)> {
    let mut out = Vec::new();
    for &d in ix.domains() {
        if !ix.has_metrics(d) {
            continue;
        }
        let budgets = ix.metric_budgets(d);
        let mut panels = Vec::new();
        let mut rows = Vec::new();
        for o in ORACLES {
            for sub in ["seen", "unseen"] {
                let mut series = Vec::new();
                for (t, color) in TYPE_COLORS {
                    let cell = F1Cell {
                        d,
                        o,
                        t,
                        m: "ds",
                        sub,
                    };
                    series.push(f1_line(ix, cell, &budgets, color, &mut rows));
                }
                panels.push(Panel {
                    title: format!("{}, {sub} states", oracle_title(o)),
                    x_label: "Budget (oracle labels)".into(),
                    y_label: format!("F1 on {sub} states"),
                    y_range: Some((-0.03, 1.05)),
                    y2: None,
                    series,
                });
            }
        }
        let title = domain_title(d);
        let name = format!("figure_f1_{}", stem(d));
        let caption = format!(
            "F1 by feedback type, {title}: visit-weighted F1 of the DS model against budget for \
             each of the five feedback types, on states seen in the feedback and on unseen states, \
             with a strict (top) and a lenient (bottom) oracle. Lines are means over runs; shaded \
             bands are ± 1 standard error. Table 2 is this figure at the table budget."
        );
        let chart = Chart {
            title: format!("{title}: F1 by feedback type (DS)"),
            cols: 2,
            panels,
            legend: TYPE_COLORS
                .iter()
                .map(|(t, color)| LegendEntry {
                    label: t.to_string(),
                    color: *color,
                    dashed: false,
                })
                .collect(),
        };
        let data = f1_data(&name, rows);
        out.push((Pending::lines(name, caption, chart), data));
    }
    out
}

pub(crate) fn figure6(ix: &Index) -> Vec<(Pending, SummaryTable)> {
    let mut out = Vec::new();
    for &d in ix.domains() {
        let types = ix.oil_types(d);
        if types.is_empty() {
            continue;
        }
        let budgets = ix.oil_budgets(d);
        let mut panels = Vec::new();
        let mut rows = Vec::new();
        for o in ORACLES {
            for &t in &types {
                let mut model_r = Vec::new();
                let mut model_q = Vec::new();
                let mut aq = Vec::new();
                let mut nq = Vec::new();
                for &b in &budgets {
                    let x = f64::from(b);
                    let cells = [
                        ("model", ix.oil_model(d, o, t, b)),
                        ("AQ", ix.oil_baseline(d, o, "always", b).map(|v| v.0)),
                        ("NQ", ix.oil_baseline(d, o, "never", b).map(|v| v.0)),
                    ];
                    for (agent, st) in cells {
                        let Some(st) = st else { continue };
                        let r = (x, st.reward.est.mean, st.reward.est.sem);
                        match agent {
                            "model" => {
                                model_r.push(r);
                                model_q.push((x, st.query_pct.est.mean, st.query_pct.est.sem));
                            }
                            "AQ" => aq.push(r),
                            _ => nq.push(r),
                        }
                        let [rm, rs] = stat_cells(st.reward);
                        let [qm, qs] = stat_cells(st.query_pct);
                        rows.push(vec![
                            str_cell(d),
                            str_cell(o),
                            str_cell(t),
                            str_cell(agent),
                            Cell::Int(b.into()),
                            rm,
                            rs,
                            qm,
                            qs,
                            Cell::Int(st.reward.n as i64),
                        ]);
                    }
                }
                let line = |color, points, secondary, dashed| Series {
                    color,
                    dashed,
                    band: true,
                    secondary,
                    points,
                };
                panels.push(Panel {
                    title: format!("{}, {t}", oracle_title(o)),
                    x_label: "Budget (oracle labels)".into(),
                    y_label: "Reward per episode".into(),
                    y_range: None,
                    y2: Some(Axis2 {
                        label: "% steps queried".into(),
                        range: (0.0, 105.0),
                    }),
                    series: vec![
                        line(plot::GREEN, aq, false, false),
                        line(plot::VERMILLION, nq, false, false),
                        line(plot::BLUE, model_r, false, false),
                        line(plot::PURPLE, model_q, true, true),
                    ],
                });
            }
        }
        let title = domain_title(d);
        let name = format!("figure6_{}", stem(d));
        let caption = format!(
            "Figure 6, {title}: oracle-in-the-loop reward per episode (left axis) against budget \
             for the DS model of each feedback type, with always-query (AQ) and never-query (NQ); \
             the dashed line is the percentage of steps on which the model queried (right axis). \
             Top row strict oracle, bottom row lenient. Lines are means over runs; shaded bands \
             are ± 1 standard error."
        );
        let entry = |label: &str, color, dashed| LegendEntry {
            label: label.into(),
            color,
            dashed,
        };
        let chart = Chart {
            title: format!("{title}: oracle-in-the-loop evaluation"),
            cols: types.len(),
            panels,
            legend: vec![
                entry("Model reward", plot::BLUE, false),
                entry("AQ reward", plot::GREEN, false),
                entry("NQ reward", plot::VERMILLION, false),
                entry("Model % queries (right axis)", plot::PURPLE, true),
            ],
        };
        let data = SummaryTable {
            name: format!("{name}_data"),
            columns: [
                "domain",
                "oracle",
                "type",
                "agent",
                "budget",
                "reward_mean",
                "reward_sem",
                "query_pct_mean",
                "query_pct_sem",
                "n",
            ]
            .map(String::from)
            .to_vec(),
            rows,
        };
        out.push((Pending::lines(name, caption, chart), data));
    }
    out
}
