//! Indexes the rows once and summarises any cell of the report as a mean ±
//! standard error over runs (`crate::evaluate::Estimate`). A run counts
//! once per cell: rows of one run in one cell (e.g. always-query repeated
//! for every feedback type) are averaged first, so `n` is the number of
//! runs and the standard error is over runs, as docs/METHOD.md §7 asks. Undefined
//! (`None`) and non-finite values are left out rather than counted as 0.
//! Also fixes the order and display names of domains, oracles and types.

use super::{MetricRow, OilRow};
use crate::evaluate::Estimate;
use std::collections::{BTreeMap, BTreeSet};

/// Feedback types in the paper's order.
pub const TYPES: [&str; 5] = ["R-A", "R-AM", "D-A", "D-AM", "C"];
pub(crate) const ORACLES: [&str; 2] = ["strict", "lenient"];
const DOMAINS: [&str; 2] = ["catcher", "flappy"];

/// A mean ± standard error over `n` runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Stat {
    pub est: Estimate,
    pub n: usize,
}

impl Stat {
    /// The standard error, `None` over fewer than two runs: one run has no
    /// spread to estimate, and its `Estimate`'s 0 would read as certainty.
    pub fn sem(&self) -> Option<f64> {
        (self.n >= 2).then_some(self.est.sem)
    }
}

/// Whether a number can decide a comparison (a claim, a difference from
/// the paper): it has a standard error, or the study has one run (`runs`),
/// whose means are compared plainly.
pub(crate) fn decides(sem: Option<f64>, runs: usize) -> bool {
    sem.is_some() || runs < 2
}

/// Mean over runs of the per-run means of the defined, finite values.
pub(crate) fn over_runs(values: impl IntoIterator<Item = (i32, Option<f64>)>) -> Option<Stat> {
    let mut per_run: BTreeMap<i32, (f64, usize)> = BTreeMap::new();
    for (run, v) in values {
        if let Some(v) = v.filter(|v| v.is_finite()) {
            let e = per_run.entry(run).or_insert((0.0, 0));
            e.0 += v;
            e.1 += 1;
        }
    }
    let means: Vec<f64> = per_run.values().map(|(s, c)| s / *c as f64).collect();
    Estimate::of(&means).map(|est| Stat { est, n: means.len() })
}

/// The paper's name for a domain.
pub(crate) fn domain_title(d: &str) -> String {
    match d {
        "catcher" => "Catcher".into(),
        "flappy" | "flappybird" => "FlappyBird".into(),
        other => other.to_string(),
    }
}

pub(crate) fn oracle_title(o: &str) -> String {
    let mut c = o.chars();
    match c.next() {
        Some(f) => f.to_uppercase().chain(c).collect(),
        None => String::new(),
    }
}

/// `known` first in their order, then any others present, sorted.
fn ordered<'a>(present: &BTreeSet<&'a str>, known: &[&'a str]) -> Vec<&'a str> {
    let mut out: Vec<&str> = known.iter().copied().filter(|k| present.contains(k)).collect();
    out.extend(present.iter().copied().filter(|p| !known.contains(p)));
    out
}

/// domain, oracle, feedback, method, subset, budget
type MKey<'a> = (&'a str, &'a str, &'a str, &'a str, &'a str, i32);
/// domain, oracle, agent, budget
type OKey<'a> = (&'a str, &'a str, &'a str, i32);

pub(crate) struct Index<'a> {
    metrics: BTreeMap<MKey<'a>, Vec<&'a MetricRow>>,
    oil: BTreeMap<OKey<'a>, Vec<&'a OilRow>>,
    domains: Vec<&'a str>,
}

/// How many runs of a cell are degenerate: their model flags no state, or
/// every state (counted on the `all` subset, whichever subset the cell
/// scores), or the cell's F1 is undefined (left out of its mean).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Degenerate {
    pub flags_none: usize,
    pub flags_all: usize,
    pub f1_undefined: usize,
}

impl Degenerate {
    pub fn any(&self) -> bool {
        self.flags_none + self.flags_all + self.f1_undefined > 0
    }
}

/// Reward and query rate (in percent) of one agent in one cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct OilStat {
    pub reward: Stat,
    pub query_pct: Stat,
}

impl<'a> Index<'a> {
    pub fn new(metrics: &'a [MetricRow], oil: &'a [OilRow]) -> Self {
        let mut m: BTreeMap<MKey, Vec<&MetricRow>> = BTreeMap::new();
        for r in metrics {
            let k = (
                r.domain.as_str(),
                r.oracle.as_str(),
                r.feedback.as_str(),
                r.method.as_str(),
                r.subset.as_str(),
                r.budget,
            );
            m.entry(k).or_default().push(r);
        }
        let mut o: BTreeMap<OKey, Vec<&OilRow>> = BTreeMap::new();
        for r in oil {
            let k = (r.domain.as_str(), r.oracle.as_str(), r.agent.as_str(), r.budget);
            o.entry(k).or_default().push(r);
        }
        let present: BTreeSet<&str> = m.keys().map(|k| k.0).chain(o.keys().map(|k| k.0)).collect();
        Index {
            domains: ordered(&present, &DOMAINS),
            metrics: m,
            oil: o,
        }
    }

    /// The study's size as its classifier rows show it: the most runs of
    /// any cell and the number of budgets.
    pub fn size(&self) -> (usize, usize) {
        let mut runs: BTreeMap<&MKey<'a>, BTreeSet<i32>> = BTreeMap::new();
        let mut budgets = BTreeSet::new();
        for (k, rows) in &self.metrics {
            runs.entry(k).or_default().extend(rows.iter().map(|r| r.run));
            budgets.insert(k.5);
        }
        (runs.values().map(BTreeSet::len).max().unwrap_or(0), budgets.len())
    }

    /// Domains with any row, the paper's two first.
    pub fn domains(&self) -> &[&'a str] {
        &self.domains
    }

    pub fn has_metrics(&self, d: &str) -> bool {
        self.metrics.keys().any(|k| k.0 == d)
    }

    pub fn has_oil(&self, d: &str) -> bool {
        self.oil.keys().any(|k| k.0 == d)
    }

    /// Feedback types with rows in the domain (either kind), paper order first.
    pub fn types(&self, d: &str) -> Vec<&'a str> {
        let present: BTreeSet<&str> = self
            .metrics
            .keys()
            .filter(|k| k.0 == d)
            .map(|k| k.2)
            .chain(
                self.oil
                    .iter()
                    .filter(|(k, _)| k.0 == d && k.2 == "model")
                    .flat_map(|(_, rows)| rows.iter().map(|r| r.feedback.as_str())),
            )
            .collect();
        ordered(&present, &TYPES)
    }

    /// Types with model OIL rows in the domain.
    pub fn oil_types(&self, d: &str) -> Vec<&'a str> {
        let present: BTreeSet<&str> = self
            .oil
            .iter()
            .filter(|(k, _)| k.0 == d && k.2 == "model")
            .flat_map(|(_, rows)| rows.iter().map(|r| r.feedback.as_str()))
            .collect();
        ordered(&present, &TYPES)
    }

    /// Sorted budgets of the domain's classifier rows.
    pub fn metric_budgets(&self, d: &str) -> Vec<i32> {
        let b: BTreeSet<i32> = self.metrics.keys().filter(|k| k.0 == d).map(|k| k.5).collect();
        b.into_iter().collect()
    }

    /// Sorted budgets of the domain's model OIL rows.
    pub fn oil_budgets(&self, d: &str) -> Vec<i32> {
        let b: BTreeSet<i32> = self
            .oil
            .keys()
            .filter(|k| k.0 == d && k.2 == "model")
            .map(|k| k.3)
            .collect();
        b.into_iter().collect()
    }

    /// A classifier metric of one cell.
    #[allow(clippy::too_many_arguments)]
    pub fn metric(
        &self,
        d: &str,
        o: &str,
        fb: &str,
        method: &str,
        subset: &str,
        budget: i32,
        pick: fn(&MetricRow) -> Option<f64>,
    ) -> Option<Stat> {
        let rows = self.metrics.get(&(d, o, fb, method, subset, budget))?;
        over_runs(rows.iter().map(|r| (r.run, pick(r))))
    }

    /// The degenerate runs of one classifier cell (see [`Degenerate`]).
    pub fn degenerate(
        &self,
        d: &str,
        o: &str,
        fb: &str,
        method: &str,
        subset: &str,
        budget: i32,
    ) -> Degenerate {
        let mut out = Degenerate::default();
        if let Some(rows) = self.metrics.get(&(d, o, fb, method, "all", budget)) {
            let runs = |pred: fn(&MetricRow) -> bool| {
                rows.iter()
                    .filter(|r| pred(r))
                    .map(|r| r.run)
                    .collect::<BTreeSet<i32>>()
                    .len()
            };
            out.flags_none = runs(|r| r.n_flagged == 0);
            out.flags_all = runs(|r| r.n_states > 0 && r.n_flagged == r.n_states);
        }
        if let Some(rows) = self.metrics.get(&(d, o, fb, method, subset, budget)) {
            let defined: BTreeSet<i32> = rows.iter().filter(|r| r.f1.is_some()).map(|r| r.run).collect();
            let all: BTreeSet<i32> = rows.iter().map(|r| r.run).collect();
            out.f1_undefined = all.difference(&defined).count();
        }
        out
    }

    /// Visit-weighted F1 of one cell.
    pub fn f1(&self, d: &str, o: &str, fb: &str, method: &str, subset: &str, budget: i32) -> Option<Stat> {
        self.metric(d, o, fb, method, subset, budget, |r| r.f1)
    }

    fn oil_stat<'r>(rows: impl Iterator<Item = &'r OilRow> + Clone) -> Option<OilStat> {
        Some(OilStat {
            reward: over_runs(rows.clone().map(|r| (r.run, Some(r.reward))))?,
            query_pct: over_runs(rows.map(|r| (r.run, Some(100.0 * r.query_rate))))?,
        })
    }

    /// The learned model's OIL result for one feedback type.
    pub fn oil_model(&self, d: &str, o: &str, fb: &str, budget: i32) -> Option<OilStat> {
        let rows = self.oil.get(&(d, o, "model", budget))?;
        Self::oil_stat(rows.iter().copied().filter(|r| r.feedback == fb))
    }

    /// Always- (`always`) or never-query (`never`) at a budget, pooled over
    /// feedback types. These agents ignore the model, so when the rows have
    /// none at this budget every budget is pooled (`pooled` = true).
    pub fn oil_baseline(&self, d: &str, o: &str, agent: &str, budget: i32) -> Option<(OilStat, bool)> {
        if let Some(rows) = self.oil.get(&(d, o, agent, budget))
            && let Some(st) = Self::oil_stat(rows.iter().copied())
        {
            return Some((st, false));
        }
        let all = self
            .oil
            .iter()
            .filter(|(k, _)| k.0 == d && k.1 == o && k.2 == agent)
            .flat_map(|(_, rows)| rows.iter().copied());
        Self::oil_stat(all).map(|st| (st, true))
    }

    /// The budget of the tables and claims for this domain's classifier rows.
    pub fn table_budget_metrics(&self, d: &str, fixed: Option<i32>) -> Option<i32> {
        fixed.or_else(|| self.metric_budgets(d).last().copied())
    }

    /// The budget of the tables and claims for this domain's OIL rows.
    pub fn table_budget_oil(&self, d: &str, fixed: Option<i32>) -> Option<i32> {
        fixed.or_else(|| self.oil_budgets(d).last().copied())
    }
}
