//! The paper's claims (docs/METHOD.md §8), each checked on our rows through
//! `crate::evaluate`'s claim functions with standard errors, part by part
//! (one part per domain, oracle, subset and comparison), so the report shows
//! exactly which numbers were compared and how each came out. A claim is
//! "reproduced" when every part that has data holds; parts without data are
//! listed as unchecked, never counted as holding, and so are parts comparing
//! a number that rests on one run in a study of several (it has no standard
//! error; a study of one run compares its means plainly). Where the paper publishes
//! the numbers a part compares, the same check is also run on the paper's
//! numbers (plain form, no standard errors), so a reader sees whether the
//! paper itself supports that part.
//!
//! What each claim compares, at the table budget (per domain):
//! 1. DS beats MV and AL: F1 on seen states (the paper's Figure 4 subset),
//!    R-AM (margin `wide_margin`, "by a wide margin on random data") and
//!    D-AM (margin 0), strict and lenient.
//! 2. Drop with biased data: DS F1, random vs trajectory feedback with the
//!    same labelling — R-A vs D-A, R-AM vs D-AM, R-A vs C — per oracle,
//!    seen and unseen (the paper's Table 2).
//! 3. Drop with a lenient oracle: DS F1, strict vs lenient, for R-A, R-AM,
//!    D-A and D-AM, seen and unseen. The paper itself reports the opposite
//!    for corrections (lenient corrections are more informative, §5.2), so
//!    C is shown for information and not counted.
//! 4. The model earns more reward than never-query while querying at most
//!    `far_less_ratio` times always-query's rate: every feedback type with
//!    oracle-in-the-loop rows, per oracle.

use super::md::{self, DASH};
use super::summary::{Index, ORACLES, Stat, decides, domain_title};
use super::{Cell, ReportSettings, SummaryTable, paper};
use crate::evaluate::{
    Estimate, Verdict, drops_with_bias, drops_with_bias_se, drops_with_lenient, drops_with_lenient_se,
    ds_beats_mv_and_al_se, model_beats_never_and_queries_less, model_beats_never_and_queries_less_se,
};

/// One part of a claim.
struct Part {
    claim: usize,
    domain: String,
    oracle: String,
    subset: String,
    comparison: String,
    verdict: Result<Verdict, Unchecked>,
    /// The same check on the paper's numbers, where it publishes them.
    paper: Option<bool>,
    /// Shown but not counted towards the claim's verdict.
    informational: bool,
}

const CLAIMS: [&str; 4] = [
    "DS beats MV and AL on R-AM and D-AM, strict and lenient, by a wide margin on random data",
    "Performance drops with biased (trajectory) data",
    "Performance drops with a lenient oracle",
    "The model earns more reward than never-query while querying far less than always-query",
];

/// Why a part has no verdict.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Unchecked {
    /// Some number it compares has no data.
    NoData,
    /// Some number it compares rests on one run of a study of several: it
    /// has no standard error, and its `± 0` would decide the part as if it
    /// were certain.
    OneRun,
}

impl Unchecked {
    fn words(self) -> &'static str {
        match self {
            Unchecked::NoData => "no data",
            Unchecked::OneRun => "one run",
        }
    }
}

/// The numbers a part compares, as the claim functions take them: `Err`
/// when one is missing, or rests on one run while the study has more
/// (`runs`). In a study of one run every number is one run, and the means
/// are compared plainly (their standard errors are 0).
fn usable<const N: usize>(stats: [Option<Stat>; N], runs: usize) -> Result<[Estimate; N], Unchecked> {
    let mut out = [Estimate::new(0.0, 0.0); N];
    let mut why = None;
    for (o, s) in out.iter_mut().zip(stats) {
        match s {
            None => why = Some(Unchecked::NoData),
            Some(s) if !decides(s.sem(), runs) => {
                why.get_or_insert(Unchecked::OneRun);
            }
            Some(s) => *o = s.est,
        }
    }
    why.map_or(Ok(out), Err)
}

fn word(holds: bool) -> &'static str {
    if holds { "reproduced" } else { "not reproduced" }
}

pub(crate) fn claims(ix: &Index, st: &ReportSettings) -> (String, SummaryTable) {
    let k = st.claim_k;
    let runs = ix.size().0;
    let mut parts: Vec<Part> = Vec::new();
    let part = |claim, d: &str, o: &str, sub: &str, cmp: String, v, p| Part {
        claim,
        domain: d.to_string(),
        oracle: o.to_string(),
        subset: sub.to_string(),
        comparison: cmp,
        verdict: v,
        paper: p,
        informational: false,
    };

    for &d in ix.domains() {
        let Some(b) = ix
            .table_budget_metrics(d, st.table_budget)
            .filter(|_| ix.has_metrics(d))
        else {
            continue;
        };
        let f1 = |o: &str, t: &str, m: &str, sub: &str| ix.f1(d, o, t, m, sub, b);
        // 1. DS vs MV and AL on seen states.
        for (t, margin) in [("R-AM", st.wide_margin), ("D-AM", 0.0)] {
            for o in ORACLES {
                let v = usable(
                    [
                        f1(o, t, "ds", "seen"),
                        f1(o, t, "mv", "seen"),
                        f1(o, t, "al", "seen"),
                    ],
                    runs,
                )
                .map(|[ds, mv, al]| ds_beats_mv_and_al_se(ds, mv, al, margin, k));
                let cmp = format!("{t} at budget {b}: DS − MV and DS − AL > {margin}");
                parts.push(part(1, d, o, "seen", cmp, v, None));
            }
        }
        // 2. Random vs trajectory feedback.
        for o in ORACLES {
            for sub in ["seen", "unseen"] {
                for (r, tr) in [("R-A", "D-A"), ("R-AM", "D-AM"), ("R-A", "C")] {
                    let v = usable([f1(o, r, "ds", sub), f1(o, tr, "ds", sub)], runs)
                        .map(|[a, c]| drops_with_bias_se(a, c, k));
                    let p = paper::table2(d, r, o, sub)
                        .zip(paper::table2(d, tr, o, sub))
                        .map(|(a, c)| drops_with_bias(a, c).holds);
                    let cmp = format!("DS F1 at budget {b}: {r} (random) vs {tr} (trajectory)");
                    parts.push(part(2, d, o, sub, cmp, v, p));
                }
            }
        }
        // 3. Strict vs lenient.
        for sub in ["seen", "unseen"] {
            for t in ["R-A", "R-AM", "D-A", "D-AM", "C"] {
                let v = usable([f1("strict", t, "ds", sub), f1("lenient", t, "ds", sub)], runs)
                    .map(|[a, c]| drops_with_lenient_se(a, c, k));
                let p = paper::table2(d, t, "strict", sub)
                    .zip(paper::table2(d, t, "lenient", sub))
                    .map(|(a, c)| drops_with_lenient(a, c).holds);
                let mut cmp = format!("DS F1 of {t} at budget {b}: strict vs lenient");
                let info = t == "C";
                if info {
                    cmp.push_str(" (the paper reports a rise for C; not counted)");
                }
                let mut pt = part(3, d, "strict vs lenient", sub, cmp, v, p);
                pt.informational = info;
                parts.push(pt);
            }
        }
    }
    // 4. Oracle in the loop.
    for &d in ix.domains() {
        let Some(b) = ix.table_budget_oil(d, st.table_budget).filter(|_| ix.has_oil(d)) else {
            continue;
        };
        for o in ORACLES {
            let nq = ix.oil_baseline(d, o, "never", b).map(|v| v.0);
            // Always-query queries on every step by definition; its measured
            // rate is used where present.
            let aq_rate = ix
                .oil_baseline(d, o, "always", b)
                .map_or(1.0, |v| v.0.query_pct.est.mean / 100.0);
            for t in ix.oil_types(d) {
                let m = ix.oil_model(d, o, t, b);
                let v = usable(
                    [
                        m.map(|m| m.reward),
                        m.map(|m| m.query_pct),
                        nq.map(|nq| nq.reward),
                    ],
                    runs,
                )
                .map(|[reward, query_pct, nq_reward]| {
                    model_beats_never_and_queries_less_se(
                        reward,
                        Estimate::new(query_pct.mean / 100.0, query_pct.sem / 100.0),
                        nq_reward,
                        aq_rate,
                        st.far_less_ratio,
                        k,
                    )
                });
                let p = paper::table3(d, t, o)
                    .zip(paper::table3(d, "NQ", o))
                    .map(|(m, n)| {
                        model_beats_never_and_queries_less(m.0, m.1 / 100.0, n.0, 1.0, st.far_less_ratio)
                            .holds
                    });
                let cmp = format!(
                    "{t} model at budget {b}: reward vs NQ, query rate vs {} × AQ",
                    st.far_less_ratio
                );
                parts.push(part(4, d, o, "—", cmp, v, p));
            }
        }
    }

    let mut text = String::from("## Claims\n\n");
    text.push_str(&format!(
        "Each claim of the paper is checked part by part at the table budget, with k = {k} \
         standard errors. \"paper\" applies the same check to the paper's published numbers \
         where it has them (Catcher Table 2, FlappyBird Table 3).\n\n"
    ));
    for (i, title) in CLAIMS.iter().enumerate() {
        let c = i + 1;
        let mine: Vec<&Part> = parts.iter().filter(|p| p.claim == c).collect();
        let counted: Vec<&Part> = mine.iter().copied().filter(|p| !p.informational).collect();
        let checked: Vec<&Verdict> = counted.iter().filter_map(|p| p.verdict.as_ref().ok()).collect();
        let held = checked.iter().filter(|v| v.holds).count();
        let without = |why| {
            counted
                .iter()
                .filter(|p| p.verdict.as_ref().err() == Some(&why))
                .count()
        };
        let unchecked: Vec<String> = [
            (without(Unchecked::NoData), "without data"),
            (without(Unchecked::OneRun), "on one run"),
        ]
        .into_iter()
        .filter(|&(n, _)| n > 0)
        .map(|(n, what)| format!("{n} {what}"))
        .collect();
        let overall = if checked.is_empty() {
            format!(
                "not checked ({})",
                if unchecked.is_empty() {
                    "no data".into()
                } else {
                    unchecked.join(", ")
                }
            )
        } else {
            format!(
                "{} ({held} of {} parts hold{})",
                word(held == checked.len()),
                checked.len(),
                unchecked.iter().map(|u| format!("; {u}")).collect::<String>()
            )
        };
        let (runs, budgets) = ix.size();
        let size = if md::smaller_than_paper(runs, budgets).is_some() {
            format!(
                " (at {runs} runs and {budgets} budgets; the paper: {} and {})",
                super::paper::RUNS,
                super::paper::BUDGETS
            )
        } else {
            String::new()
        };
        text.push_str(&format!(
            "### Claim {c}: {title}\n\n{}\n\n**Verdict: {overall}{size}.**\n\n",
            what(c, st)
        ));
        if mine.is_empty() {
            continue;
        }
        let rows: Vec<Vec<String>> = mine
            .iter()
            .map(|p| {
                vec![
                    domain_title(&p.domain),
                    p.oracle.clone(),
                    p.subset.clone(),
                    p.comparison.clone(),
                    match &p.verdict {
                        Ok(v) => v.detail.clone(),
                        Err(why) => why.words().into(),
                    },
                    match (&p.verdict, p.informational) {
                        (Err(_), _) => DASH.to_string(),
                        (Ok(v), false) => word(v.holds).to_string(),
                        (Ok(v), true) => format!("({})", word(v.holds)),
                    },
                    p.paper.map_or(DASH.to_string(), |h| word(h).to_string()),
                ]
            })
            .collect();
        text.push_str(&md::table(
            &[
                "Domain",
                "Oracle",
                "States",
                "Comparison",
                "Numbers",
                "Ours",
                "Paper",
            ],
            &rows,
        ));
    }

    let rows = parts
        .iter()
        .map(|p| {
            vec![
                Cell::Int(p.claim as i64),
                Cell::Str(p.domain.clone()),
                Cell::Str(p.oracle.clone()),
                Cell::Str(p.subset.clone()),
                Cell::Str(p.comparison.clone()),
                Cell::Str(match &p.verdict {
                    Err(why) => why.words().into(),
                    Ok(v) => word(v.holds).into(),
                }),
                Cell::Str(p.verdict.as_ref().map_or(String::new(), |v| v.detail.clone())),
                Cell::Str(p.paper.map_or(String::new(), |h| word(h).into())),
                Cell::Int(i64::from(!p.informational)),
            ]
        })
        .collect();
    let table = SummaryTable {
        name: "claims".into(),
        columns: [
            "claim",
            "domain",
            "oracle",
            "subset",
            "comparison",
            "verdict",
            "detail",
            "paper",
            "counted",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    };
    (text, table)
}

/// The sentence saying exactly what a claim compares.
fn what(c: usize, st: &ReportSettings) -> String {
    match c {
        1 => format!(
            "Compared: visit-weighted F1 on seen states (the paper's Figure 4) of DS against MV \
             and against AL, per domain and oracle. On random data (R-AM) DS must lead each by \
             more than the wide margin {}; on demonstrations (D-AM) by more than 0.",
            st.wide_margin
        ),
        2 => "Compared: DS F1 of random feedback against trajectory feedback labelled the same \
              way (R-A vs D-A, R-AM vs D-AM, and R-A vs corrections C), per domain, oracle and \
              subset (seen, unseen); the trajectory score must be lower."
            .into(),
        3 => "Compared: DS F1 with the strict oracle against the lenient one, for R-A, R-AM, D-A \
              and D-AM, per domain and subset; the lenient score must be lower. C is listed but \
              not counted: the paper finds lenient corrections more informative (§5.2)."
            .into(),
        _ => format!(
            "Compared, per domain, oracle and feedback type: the DS model's oracle-in-the-loop \
             reward against never-query's (must be higher), and its query rate against {} × \
             always-query's (its mean plus k standard errors must not exceed it).",
            st.far_less_ratio
        ),
    }
}
