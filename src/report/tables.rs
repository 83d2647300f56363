//! The paper's Tables 2 and 3 for every domain with rows: ours (mean ± SEM
//! over runs at the table budget) beside the paper's published values.
//! Each comes as Markdown and as one long-format `SummaryTable` (one row
//! per cell) so the numbers can be read back without parsing text.

use super::md::{self, DASH};
use super::summary::{Index, ORACLES, TYPES, domain_title, oracle_title};
use super::{Cell, ReportSettings, SummaryTable, paper};

const SUBSETS: [&str; 2] = ["seen", "unseen"];

fn s(x: &str) -> Cell {
    Cell::Str(x.to_string())
}

/// Table 2: F1 of DS by feedback type, strict/lenient × seen/unseen.
pub(crate) fn table2(ix: &Index, st: &ReportSettings) -> (String, SummaryTable) {
    let mut text = String::from("## Table 2: classifier F1 by feedback type (DS)\n\n");
    let mut rows = Vec::new();
    let mut any = false;
    let mut any_degenerate = false;
    for &d in ix.domains() {
        if !ix.has_metrics(d) {
            continue;
        }
        any = true;
        let budget = ix.table_budget_metrics(d, st.table_budget);
        // The paper's five rows always show, so its values are visible even
        // where our rows lack a type; other types present follow.
        let mut types: Vec<&str> = TYPES.to_vec();
        types.extend(ix.types(d).into_iter().filter(|t| !TYPES.contains(t)));
        let mut md_rows = Vec::new();
        let mut ns = Vec::new();
        for &t in &types {
            let mut line = vec![t.to_string()];
            for o in ORACLES {
                for sub in SUBSETS {
                    let ours = budget.and_then(|b| ix.f1(d, o, t, "ds", sub, b));
                    let pv = paper::table2(d, t, o, sub);
                    let deg = budget
                        .map(|b| ix.degenerate(d, o, t, "ds", sub, b))
                        .unwrap_or_default();
                    any_degenerate |= deg.any();
                    if let Some(x) = ours {
                        ns.push(x.n);
                    }
                    line.push(format!("{}{}", md::est(ours, 3), md::degenerate(deg)));
                    line.push(md::num(pv, 3));
                    rows.push(vec![
                        s(d),
                        s(t),
                        s(o),
                        s(sub),
                        budget.map_or(Cell::Float(None), |b| Cell::Int(b.into())),
                        Cell::Float(ours.map(|x| x.est.mean)),
                        Cell::Float(ours.and_then(|x| x.sem())),
                        Cell::Int(ours.map_or(0, |x| x.n as i64)),
                        Cell::Float(pv),
                        Cell::Int(deg.flags_none as i64),
                        Cell::Int(deg.flags_all as i64),
                        Cell::Int(deg.f1_undefined as i64),
                    ]);
                }
            }
            md_rows.push(line);
        }
        text.push_str(&format!(
            "### {}: F1 (visit-weighted) at budget {}, {}\n\n",
            domain_title(d),
            budget.map_or(DASH.to_string(), |b| b.to_string()),
            md::runs(ns)
        ));
        text.push_str(&md::table(
            &[
                "Feedback",
                "Strict seen",
                "paper",
                "Strict unseen",
                "paper",
                "Lenient seen",
                "paper",
                "Lenient unseen",
                "paper",
            ],
            &md_rows,
        ));
    }
    if !any {
        text.push_str("No classifier rows.\n\n");
    } else if any_degenerate {
        text.push_str(md::DEGENERATE_LEGEND);
        text.push_str("\n\n");
    }
    let table = SummaryTable {
        name: "table2".into(),
        columns: [
            "domain",
            "feedback",
            "oracle",
            "subset",
            "budget",
            "mean",
            "sem",
            "n",
            "paper",
            "runs_flagging_none",
            "runs_flagging_all",
            "runs_f1_undefined",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    };
    (text, table)
}

/// Table 3: oracle-in-the-loop reward and % of steps queried, for AQ, NQ
/// and the DS model learned from each feedback type.
pub(crate) fn table3(ix: &Index, st: &ReportSettings) -> (String, SummaryTable) {
    let mut text = String::from("## Table 3: oracle-in-the-loop reward and queries\n\n");
    let mut rows = Vec::new();
    let mut pooled_note = false;
    let mut any = false;
    let mut any_degenerate = false;
    for &d in ix.domains() {
        if !ix.has_oil(d) {
            continue;
        }
        any = true;
        let budget = ix.table_budget_oil(d, st.table_budget);
        let mut agents: Vec<&str> = vec!["AQ", "NQ"];
        let mut types = ix.oil_types(d);
        for t in ["D-A", "D-AM", "C"] {
            // The paper's rows always show, beside ours or "—".
            if !types.contains(&t) {
                types.push(t);
            }
        }
        types.sort_by_key(|t| TYPES.iter().position(|x| x == t).unwrap_or(TYPES.len()));
        agents.extend(types);
        let mut md_rows = Vec::new();
        let mut ns = Vec::new();
        for &a in &agents {
            let mut line = vec![a.to_string()];
            for o in ORACLES {
                let ours = budget.and_then(|b| match a {
                    "AQ" | "NQ" => {
                        let agent = if a == "AQ" { "always" } else { "never" };
                        ix.oil_baseline(d, o, agent, b).map(|(x, pooled)| {
                            pooled_note |= pooled;
                            x
                        })
                    }
                    t => ix.oil_model(d, o, t, b),
                });
                let pv = paper::table3(d, a, o);
                if let Some(x) = ours {
                    ns.push(x.reward.n);
                }
                line.push(md::est(ours.map(|x| x.reward), 2));
                line.push(md::num(pv.map(|p| p.0), 2));
                // A model that flags nothing plays as NQ, one that flags
                // everything as AQ: the query column says how many runs did.
                let deg = match (a, budget) {
                    ("AQ" | "NQ", _) | (_, None) => Default::default(),
                    (t, Some(b)) => super::summary::Degenerate {
                        f1_undefined: 0,
                        ..ix.degenerate(d, o, t, "ds", "all", b)
                    },
                };
                any_degenerate |= deg.any();
                line.push(format!(
                    "{}{}",
                    md::est(ours.map(|x| x.query_pct), 1),
                    md::degenerate(deg)
                ));
                line.push(pv.map_or(DASH.to_string(), |p| format!("{:.0}", p.1)));
                rows.push(vec![
                    s(d),
                    s(a),
                    s(o),
                    budget.map_or(Cell::Float(None), |b| Cell::Int(b.into())),
                    Cell::Float(ours.map(|x| x.reward.est.mean)),
                    Cell::Float(ours.and_then(|x| x.reward.sem())),
                    Cell::Float(ours.map(|x| x.query_pct.est.mean)),
                    Cell::Float(ours.and_then(|x| x.query_pct.sem())),
                    Cell::Int(ours.map_or(0, |x| x.reward.n as i64)),
                    Cell::Float(pv.map(|p| p.0)),
                    Cell::Float(pv.map(|p| p.1)),
                    Cell::Int(deg.flags_none as i64),
                    Cell::Int(deg.flags_all as i64),
                ]);
            }
            md_rows.push(line);
        }
        text.push_str(&format!(
            "### {}: reward and % queries at budget {}, {}\n\n",
            domain_title(d),
            budget.map_or(DASH.to_string(), |b| b.to_string()),
            md::runs(ns)
        ));
        let h: Vec<String> = ORACLES
            .iter()
            .flat_map(|o| {
                let o = oracle_title(o);
                [
                    format!("{o} reward"),
                    "paper".into(),
                    format!("{o} % queries"),
                    "paper".into(),
                ]
            })
            .collect();
        let mut header = vec!["Agent"];
        header.extend(h.iter().map(String::as_str));
        text.push_str(&md::table(&header, &md_rows));
    }
    if !any {
        text.push_str("No oracle-in-the-loop rows.\n\n");
    } else {
        text.push_str(
            "AQ always queries, NQ never does; the other rows query where the DS model \
             learned from that feedback type predicts a blind spot.",
        );
        if any_degenerate {
            text.push_str(
                " In brackets, the runs whose DS model flags no state (*none*) or every state (*all*).",
            );
        }
        if pooled_note {
            text.push_str(
                " Where the rows have no AQ or NQ result at the table budget, all budgets \
                 are pooled (these agents do not use the model).",
            );
        }
        text.push_str("\n\n");
    }
    let table = SummaryTable {
        name: "table3".into(),
        columns: [
            "domain",
            "agent",
            "oracle",
            "budget",
            "reward_mean",
            "reward_sem",
            "query_pct_mean",
            "query_pct_sem",
            "n",
            "paper_reward",
            "paper_query_pct",
            "runs_flagging_none",
            "runs_flagging_all",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    };
    (text, table)
}
