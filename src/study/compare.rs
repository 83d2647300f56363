//! `blindspots compare OTHER_DATA`: this study's Tables 2 and 3 beside
//! another study's (the same protocol on the authors' Q tables, say) and
//! the paper's, from the report tables both studies wrote
//! (`report/table2.parquet`, `report/table3.parquet`), then every cell
//! where a study differs from the paper by more than the threshold.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, bail};

use super::StudyConfig;
use crate::cli::{CompareArgs, Exit};
use crate::report::{
    DEGENERATE_LEGEND, Degenerate, ORACLES, TYPES, decides, degenerate_marks, domain_title, markdown_table,
    mean_and_sem, oracle_title,
};
use crate::table::{self, DType, Frame, TableSpec};
use crate::ui::Ui;

/// A value of one study in one cell: mean, standard error (none over one
/// run) and the cell's degenerate runs, as its report shows them.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Est {
    mean: f64,
    sem: Option<f64>,
    marks: Degenerate,
}

/// A Table 2 cell: (domain, feedback, oracle, subset).
type T2Key = (String, String, String, String);

/// One report's Table 2 (F1) and Table 3 (reward, % queries) cells.
#[derive(Default)]
struct Tables {
    /// The study's F1 and the paper's.
    t2: BTreeMap<T2Key, (Option<Est>, Option<f64>)>,
    /// (domain, agent, oracle) -> reward, % queries, paper reward, paper %
    t3: BTreeMap<(String, String, String), T3Cell>,
    /// (domain) -> budget of each table
    budget2: BTreeMap<String, i64>,
    budget3: BTreeMap<String, i64>,
    /// The most runs of any cell (the study's runs).
    runs: i64,
}

#[derive(Clone, Copy, Default)]
struct T3Cell {
    reward: Option<Est>,
    query: Option<Est>,
    paper_reward: Option<f64>,
    paper_query: Option<f64>,
}

const T2_COLUMNS: [(&str, DType, bool); 12] = [
    ("domain", DType::Str, false),
    ("feedback", DType::Str, false),
    ("oracle", DType::Str, false),
    ("subset", DType::Str, false),
    ("budget", DType::I64, false),
    ("mean", DType::F64, true),
    ("sem", DType::F64, true),
    ("n", DType::I64, false),
    ("paper", DType::F64, true),
    ("runs_flagging_none", DType::I64, false),
    ("runs_flagging_all", DType::I64, false),
    ("runs_f1_undefined", DType::I64, false),
];

const T3_COLUMNS: [(&str, DType, bool); 13] = [
    ("domain", DType::Str, false),
    ("agent", DType::Str, false),
    ("oracle", DType::Str, false),
    ("budget", DType::I64, false),
    ("reward_mean", DType::F64, true),
    ("reward_sem", DType::F64, true),
    ("query_pct_mean", DType::F64, true),
    ("query_pct_sem", DType::F64, true),
    ("n", DType::I64, false),
    ("paper_reward", DType::F64, true),
    ("paper_query_pct", DType::F64, true),
    ("runs_flagging_none", DType::I64, false),
    ("runs_flagging_all", DType::I64, false),
];

/// Reads a report table written by this version's `report` stage.
fn read(path: &Path, name: &str, columns: &[(&str, DType, bool)]) -> anyhow::Result<Frame> {
    let cols: Vec<(String, DType, bool)> = columns.iter().map(|(n, t, z)| (n.to_string(), *t, *z)).collect();
    let spec: &'static TableSpec = table::dynamic_spec(name, &cols);
    let names: Vec<&str> = columns.iter().map(|c| c.0).collect();
    table::read_columns(path, spec, Some(&names)).with_context(|| {
        format!(
            "{}: not a report table of this tool (run `blindspots report` for that study first, with its own config)",
            path.display()
        )
    })
}

fn est(mean: Option<f64>, sem: Option<f64>, marks: Degenerate) -> Option<Est> {
    Some(Est {
        mean: mean?,
        sem,
        marks,
    })
}

/// Row `i`'s degenerate runs (`runs_f1_undefined` only in Table 2).
fn marks(f: &Frame, i: usize, f1: bool) -> Degenerate {
    let n = |c: &str| f.i64(c)[i].max(0) as usize;
    Degenerate {
        flags_none: n("runs_flagging_none"),
        flags_all: n("runs_flagging_all"),
        f1_undefined: if f1 { n("runs_f1_undefined") } else { 0 },
    }
}

fn load(report: &Path) -> anyhow::Result<Tables> {
    let mut t = Tables::default();
    let f = read(&report.join("table2.parquet"), "table2", &T2_COLUMNS)?;
    for i in 0..f.len() {
        let key = (
            f.str("domain")[i].clone(),
            f.str("feedback")[i].clone(),
            f.str("oracle")[i].clone(),
            f.str("subset")[i].clone(),
        );
        t.budget2.insert(key.0.clone(), f.i64("budget")[i]);
        t.runs = t.runs.max(f.i64("n")[i]);
        t.t2.insert(
            key,
            (
                est(f.opt_f64("mean")[i], f.opt_f64("sem")[i], marks(&f, i, true)),
                f.opt_f64("paper")[i],
            ),
        );
    }
    let f = read(&report.join("table3.parquet"), "table3", &T3_COLUMNS)?;
    for i in 0..f.len() {
        let key = (
            f.str("domain")[i].clone(),
            f.str("agent")[i].clone(),
            f.str("oracle")[i].clone(),
        );
        t.budget3.insert(key.0.clone(), f.i64("budget")[i]);
        t.runs = t.runs.max(f.i64("n")[i]);
        t.t3.insert(
            key,
            T3Cell {
                // The report puts a cell's marks on its % queries.
                reward: est(
                    f.opt_f64("reward_mean")[i],
                    f.opt_f64("reward_sem")[i],
                    Degenerate::default(),
                ),
                query: est(
                    f.opt_f64("query_pct_mean")[i],
                    f.opt_f64("query_pct_sem")[i],
                    marks(&f, i, false),
                ),
                paper_reward: f.opt_f64("paper_reward")[i],
                paper_query: f.opt_f64("paper_query_pct")[i],
            },
        );
    }
    Ok(t)
}

/// This study's report must be fresh: numbers from a stale one would
/// belong to another config.
fn check_fresh(cfg: &StudyConfig, data: &Path, ui: &Ui) -> anyhow::Result<()> {
    let stale: Vec<String> = super::status(cfg, data, ui)?
        .into_iter()
        .filter(|r| r.stage == "report")
        .flat_map(|r| r.reasons.iter().map(ToString::to_string).collect::<Vec<_>>())
        .collect();
    if !stale.is_empty() {
        let mut why = stale.iter().take(3).cloned().collect::<Vec<_>>().join("; ");
        if stale.len() > 3 {
            why.push_str(&format!("; and {} more", stale.len() - 3));
        }
        bail!(
            "the report under {} is stale ({why}); run `blindspots run` (or `blindspots report`) first",
            data.display()
        );
    }
    Ok(())
}

/// The other study's report tables must be what its report run wrote (its
/// config is not at hand, so whether they are current cannot be judged,
/// but a table edited, swapped or copied in without its record can be).
fn check_recorded(other: &Path) -> anyhow::Result<()> {
    use crate::manifest::{self, Loaded};
    let record = match manifest::load(other, "report", "") {
        Loaded::Found(r) => r,
        Loaded::Missing => bail!(
            "{}: no record of a report run (expected {}); run `blindspots report` for that study, with its own config",
            other.display(),
            manifest::record_path(other, "report", "").display()
        ),
        Loaded::Corrupt(why) => bail!(
            "{}: the report's record cannot be used ({why}); run `blindspots report` for that study",
            other.display()
        ),
    };
    for name in ["table2", "table3"] {
        let rel = format!("report/{name}.parquet");
        let path = other.join(&rel);
        let entry = record.outputs.iter().find(|e| e.path == rel);
        if let Some(why) = crate::pipeline::fresh::compare(&path, entry).why_not() {
            bail!(
                "{}: {why}; run `blindspots report` for that study, with its own config",
                path.display()
            );
        }
    }
    Ok(())
}

/// The paper's value differs from a study's by more than the threshold:
/// `max(floor, k · se)`. A cell of one defined run in a study of several
/// (`runs`) has no standard error and decides nothing, as in the report's
/// claims; a study of one run compares its means plainly.
fn deviates(x: Option<Est>, paper: Option<f64>, floor: f64, k: f64, runs: i64) -> Option<f64> {
    let (x, p) = (x?, paper?);
    if !decides(x.sem, usize::try_from(runs).unwrap_or(0)) {
        return None;
    }
    let d = x.mean - p;
    (d.abs() > floor.max(k * x.sem.unwrap_or(0.0))).then_some(d)
}

/// As the report shows a cell: `mean ± sem`, or `mean (1 run)`, and its
/// degenerate runs in brackets.
fn show(x: Option<Est>, decimals: usize) -> String {
    match x {
        Some(e) => mean_and_sem(e.mean, e.sem, decimals) + &degenerate_marks(e.marks),
        None => "—".to_string(),
    }
}

fn show_paper(x: Option<f64>, decimals: usize) -> String {
    x.map_or("—".to_string(), |v| format!("{v:.decimals$}"))
}

/// A domain's heading, with each study's table budget.
fn heading(d: &str, budgets: [&BTreeMap<String, i64>; 2], a: &str, b: &str) -> String {
    let budget = |t: &BTreeMap<String, i64>| t.get(d).map_or("—".into(), |b| b.to_string());
    format!(
        "### {} (budget {a}: {}, {b}: {})\n\n",
        domain_title(d),
        budget(budgets[0]),
        budget(budgets[1])
    )
}

/// A comparison table: per oracle and `what`, the three columns ours,
/// the other study's and the paper's, and the rows under it.
fn three_columns(first: &str, whats: [&str; 2], a: &str, b: &str, rows: &[Vec<String>]) -> String {
    let mut header = vec![first.to_string()];
    for o in ORACLES {
        for what in whats {
            header.push(format!("{} {what}: {a}", oracle_title(o)));
            header.push(b.to_string());
            header.push("paper".into());
        }
    }
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    markdown_table(&header, rows)
}

/// The row names (feedback types or agents) either study has in domain
/// `d`, in `order` first.
fn row_names<'a>(
    keys: impl Iterator<Item = (&'a String, &'a String)>,
    d: &str,
    order: &[&str],
) -> Vec<String> {
    let mut names: Vec<&String> = keys.filter(|(k, _)| k.as_str() == d).map(|(_, n)| n).collect();
    names.sort_by_key(|t| (order.iter().position(|x| x == t), t.to_string()));
    names.dedup();
    names.into_iter().cloned().collect()
}

/// The domains of either study's table, the paper's two first.
fn domains_of<'a>(a: &'a BTreeMap<String, i64>, b: &'a BTreeMap<String, i64>) -> Vec<&'a String> {
    let mut d: Vec<&String> = a.keys().chain(b.keys()).collect();
    d.sort_by_key(|d| (["catcher", "flappy"].iter().position(|x| x == d), d.to_string()));
    d.dedup();
    d
}

/// The Markdown of the comparison.
fn render(ours: &Tables, other: &Tables, a: &str, b: &str) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# {a} beside {b} and the paper\n");
    let _ = writeln!(
        md,
        "Each cell: {a}, {b}, the paper (mean ± standard error over runs, at each report's table budget).\n"
    );
    let domains = domains_of(&ours.budget2, &other.budget2);
    let mut flagged = Vec::new();
    md.push_str("## Table 2: F1 by feedback type (DS)\n\n");
    for d in &domains {
        md.push_str(&heading(d, [&ours.budget2, &other.budget2], a, b));
        let keys = ours.t2.keys().chain(other.t2.keys()).map(|k| (&k.0, &k.1));
        let types = row_names(keys, d, &TYPES);
        let mut rows = Vec::new();
        for t in types {
            let mut line = vec![t.clone()];
            for o in ORACLES {
                for sub in ["seen", "unseen"] {
                    let key = (d.to_string(), t.to_string(), o.to_string(), sub.to_string());
                    let x = ours.t2.get(&key).copied().unwrap_or((None, None));
                    let y = other.t2.get(&key).copied().unwrap_or((None, None));
                    let paper = x.1.or(y.1);
                    line.push(show(x.0, 3));
                    line.push(show(y.0, 3));
                    line.push(show_paper(paper, 3));
                    for (who, v, runs) in [(a, x.0, ours.runs), (b, y.0, other.runs)] {
                        if let Some(diff) = deviates(v, paper, 0.05, 2.0, runs) {
                            flagged.push(format!(
                                "- Table 2, {}, {t}, {o} {sub}: {who} {} vs the paper {} ({diff:+.3})",
                                domain_title(d),
                                show(v, 3),
                                show_paper(paper, 3)
                            ));
                        }
                    }
                }
            }
            rows.push(line);
        }
        md.push_str(&three_columns("Feedback", ["seen", "unseen"], a, b, &rows));
    }
    md.push_str("## Table 3: oracle-in-the-loop reward and % queries\n\n");
    let domains3 = domains_of(&ours.budget3, &other.budget3);
    for d in &domains3 {
        md.push_str(&heading(d, [&ours.budget3, &other.budget3], a, b));
        let keys = ours.t3.keys().chain(other.t3.keys()).map(|k| (&k.0, &k.1));
        let agents = row_names(keys, d, &["AQ", "NQ", "R-A", "R-AM", "D-A", "D-AM", "C"]);
        let mut rows = Vec::new();
        for ag in agents {
            let mut line = vec![ag.clone()];
            for o in ORACLES {
                let key = (d.to_string(), ag.to_string(), o.to_string());
                let x = ours.t3.get(&key).copied().unwrap_or_default();
                let y = other.t3.get(&key).copied().unwrap_or_default();
                let pr = x.paper_reward.or(y.paper_reward);
                let pq = x.paper_query.or(y.paper_query);
                line.extend([show(x.reward, 2), show(y.reward, 2), show_paper(pr, 2)]);
                line.extend([show(x.query, 1), show(y.query, 1), show_paper(pq, 0)]);
                for (who, r, q, runs) in [
                    (a, x.reward, x.query, ours.runs),
                    (b, y.reward, y.query, other.runs),
                ] {
                    if let Some(diff) = deviates(r, pr, 5.0, 2.0, runs) {
                        flagged.push(format!(
                            "- Table 3, {}, {ag}, {o} reward: {who} {} vs the paper {} ({diff:+.2})",
                            domain_title(d),
                            show(r, 2),
                            show_paper(pr, 2)
                        ));
                    }
                    if let Some(diff) = deviates(q, pq, 5.0, 2.0, runs) {
                        flagged.push(format!(
                            "- Table 3, {}, {ag}, {o} % queries: {who} {} vs the paper {} ({diff:+.1})",
                            domain_title(d),
                            show(q, 1),
                            show_paper(pq, 0)
                        ));
                    }
                }
            }
            rows.push(line);
        }
        md.push_str(&three_columns("Agent", ["reward", "% queries"], a, b, &rows));
    }
    let marked = |e: &Option<Est>| e.is_some_and(|e| e.marks.any());
    if [ours, other]
        .iter()
        .any(|t| t.t2.values().any(|c| marked(&c.0)) || t.t3.values().any(|c| marked(&c.query)))
    {
        md.push_str(DEGENERATE_LEGEND);
        md.push_str("\n\n");
    }
    md.push_str(
        "## Cells that differ from the paper\n\nBy more than max(0.05, 2 standard errors) for F1, \
         max(5, 2 SE) for reward and max(5 points, 2 SE) for % queries (a cell of one run among \
         several has no standard error, and is not listed):\n\n",
    );
    if flagged.is_empty() {
        md.push_str("None.\n");
    } else {
        md.push_str(&flagged.join("\n"));
        md.push('\n');
    }
    md
}

pub fn compare(cfg: &StudyConfig, data: &Path, ui: &Ui, a: &CompareArgs) -> anyhow::Result<Exit> {
    if !a.other.is_dir() {
        bail!(
            "{}: not a folder (expected another study's --data folder)",
            a.other.display()
        );
    }
    let marker = a
        .other
        .join(crate::manifest::FOLDER)
        .join(crate::manifest::STUDY_MARKER);
    if let Ok(kind) = std::fs::read_to_string(&marker)
        && kind.trim() != "paper"
    {
        bail!(
            "{}: holds the tables of a {} study ({} says so); compare puts two paper studies' Tables 2 and 3 side by side",
            a.other.display(),
            kind.trim(),
            marker.display()
        );
    }
    check_fresh(cfg, data, ui)?;
    check_recorded(&a.other)?;
    let ours = load(&data.join("report"))?;
    let other = load(&a.other.join("report"))?;
    let label = a.label.clone().unwrap_or_else(|| {
        a.other
            .canonicalize()
            .ok()
            .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_else(|| a.other.display().to_string())
    });
    let md = render(&ours, &other, &a.ours, &label);
    match &a.out {
        Some(out) => {
            table::write_atomic(out, md.as_bytes()).with_context(|| format!("--out {}", out.display()))?;
            ui.info(&format!("comparison: {}", out.display()));
        }
        None => {
            use std::io::Write as _;
            // A closed pipe (`| head`) ends the command quietly.
            if let Err(e) = std::io::stdout().write_all(md.as_bytes()) {
                crate::cli::stdout_failed(&e);
            }
        }
    }
    Ok(Exit::Success)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cell_of_one_run_among_several_is_not_listed_as_differing() {
        let one = Some(Est {
            mean: 0.5,
            sem: None,
            marks: Degenerate::default(),
        });
        let many = Some(Est {
            mean: 0.5,
            sem: Some(0.01),
            marks: Degenerate::default(),
        });
        // 0.3 from the paper's 0.8: beyond max(0.05, 2 SE) either way.
        assert_eq!(
            deviates(many, Some(0.8), 0.05, 2.0, 3).map(|d| (d * 10.0).round()),
            Some(-3.0)
        );
        assert_eq!(deviates(one, Some(0.8), 0.05, 2.0, 3), None);
        // A study of one run compares its means plainly.
        assert!(deviates(one, Some(0.8), 0.05, 2.0, 1).is_some());
        assert_eq!(show(one, 3), "0.500 (1 run)");
        assert_eq!(show(many, 3), "0.500 ± 0.010");
    }
}
