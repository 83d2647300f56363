//! The paper's Figure 5: where each feedback type observes the world. Per
//! domain, one heatmap per oracle and feedback type over two state
//! components, shaded by the observations at the table budget (summed over
//! runs and over the other components), with the true blind spots
//! outlined. Only real states whose hidden feature marks the danger (the
//! bad fruit, the copper pipe) are drawn, as in the paper: that is where
//! demonstrations and corrections differ.

use super::figures::{Pending, stem};
use super::plot::{HeatChart, HeatPanel};
use super::summary::{ORACLES, TYPES, domain_title, oracle_title};
use super::{Cell, CoverageSet, SummaryTable};
use std::collections::BTreeMap;

/// The two components drawn (x, y) and the hidden feature's value kept,
/// per domain: a component index, by name.
struct Axes {
    x: usize,
    y: usize,
    /// (component, value, what the kept states are).
    keep: Option<(usize, i32, &'static str)>,
}

fn axes(domain: &str, comps: &[String]) -> Option<Axes> {
    let ix = |name: &str| comps.iter().position(|c| c == name);
    let hidden = comps.len().checked_sub(1)?;
    match domain {
        "catcher" => Some(Axes {
            x: ix("player_x")?,
            y: ix("fruit_x")?,
            keep: Some((hidden, 0, "bad fruit")),
        }),
        "flappy" => Some(Axes {
            x: ix("next_pipe_dist_to_player")?,
            y: ix("player_y")?,
            keep: Some((hidden, 0, "copper pipe")),
        }),
        _ if comps.len() >= 2 => Some(Axes {
            x: 0,
            y: 1,
            keep: None,
        }),
        _ => None,
    }
}

/// One panel's cells: per (x value, y value), observations, states and
/// blind states.
type Grid = BTreeMap<(i32, i32), (i64, usize, usize)>;

fn grid(set: &CoverageSet, a: &Axes) -> Grid {
    let mut g = Grid::new();
    for st in &set.states {
        if let Some((c, v, _)) = a.keep
            && st.state.get(c) != Some(&v)
        {
            continue;
        }
        let (Some(&x), Some(&y)) = (st.state.get(a.x), st.state.get(a.y)) else {
            continue;
        };
        let e = g.entry((x, y)).or_default();
        e.0 += st.observations;
        e.1 += 1;
        e.2 += usize::from(st.blind);
    }
    g
}

pub(crate) fn figure5(sets: &[CoverageSet]) -> Vec<(Pending, SummaryTable)> {
    let mut domains: Vec<&str> = sets.iter().map(|s| s.domain.as_str()).collect();
    domains.dedup();
    domains.sort_by_key(|d| ["catcher", "flappy"].iter().position(|x| x == d).unwrap_or(2));
    domains.dedup();
    let mut out = Vec::new();
    for d in domains {
        let mut mine: Vec<&CoverageSet> = sets.iter().filter(|s| s.domain == d).collect();
        let rank = |s: &CoverageSet| {
            (
                ORACLES
                    .iter()
                    .position(|o| *o == s.oracle)
                    .unwrap_or(ORACLES.len()),
                TYPES.iter().position(|t| *t == s.feedback).unwrap_or(TYPES.len()),
                s.feedback.clone(),
            )
        };
        mine.sort_by_key(|s| rank(s));
        let Some(first) = mine.first() else { continue };
        let Some(a) = axes(d, &first.components) else {
            continue;
        };
        let grids: Vec<Grid> = mine.iter().map(|s| grid(s, &a)).collect();
        // One shade scale for the whole figure: every panel holds the same
        // number of labels, so the panels compare directly.
        let max = grids
            .iter()
            .flat_map(|g| g.values().map(|c| c.0))
            .max()
            .unwrap_or(0);
        let shade = |n: i64| {
            if n <= 0 || max <= 0 {
                0.0
            } else {
                // Square-root scale: the bias shows, and a few
                // observations still do.
                0.08 + 0.92 * (n as f64 / max as f64).sqrt()
            }
        };
        let mut rows = Vec::new();
        let mut panels = Vec::new();
        for (set, g) in mine.iter().zip(&grids) {
            let mut xs: Vec<i32> = g.keys().map(|k| k.0).collect();
            let mut ys: Vec<i32> = g.keys().map(|k| k.1).collect();
            xs.sort_unstable();
            xs.dedup();
            ys.sort_unstable();
            ys.dedup();
            let mut cells = Vec::with_capacity(xs.len() * ys.len());
            for &y in &ys {
                for &x in &xs {
                    let (n, states, blind) = g.get(&(x, y)).copied().unwrap_or_default();
                    cells.push((shade(n), states > 0 && 2 * blind >= states));
                    rows.push(vec![
                        Cell::Str(d.to_string()),
                        Cell::Str(set.oracle.clone()),
                        Cell::Str(set.feedback.clone()),
                        Cell::Int(set.budget.into()),
                        Cell::Int(x.into()),
                        Cell::Int(y.into()),
                        Cell::Int(n),
                        Cell::Int(states as i64),
                        Cell::Int(blind as i64),
                    ]);
                }
            }
            panels.push(HeatPanel {
                title: format!("{}, {}", oracle_title(&set.oracle), set.feedback),
                x_label: first.components[a.x].clone(),
                y_label: first.components[a.y].clone(),
                x_ticks: xs.iter().map(i32::to_string).collect(),
                y_ticks: ys.iter().map(i32::to_string).collect(),
                cells,
            });
        }
        let cols = mine.iter().filter(|s| s.oracle == first.oracle).count().max(1);
        let title = domain_title(d);
        let kept = a
            .keep
            .map_or(String::new(), |(_, _, what)| format!(" with a {what}"));
        let budgets: Vec<i32> = {
            let mut b: Vec<i32> = mine.iter().map(|s| s.budget).collect();
            b.dedup();
            b
        };
        let budget = match budgets.as_slice() {
            [b] => format!("budget {b}"),
            _ => "the table budget".to_string(),
        };
        let name = format!("figure5_{}", stem(d));
        let caption = format!(
            "Figure 5, {title}: where each feedback type observes the world. Each panel counts the \
             observations at {budget}, summed over runs and over the other state components, of the \
             real states{kept}, over {} (x) and {} (y); darker is more (square-root scale, one scale for \
             all panels, white: never observed). Black outlines mark cells where at least half the \
             states are true blind spots. One row per oracle.",
            first.components[a.x], first.components[a.y]
        );
        let chart = HeatChart {
            title: format!("{title}: where the feedback falls{kept}"),
            cols,
            panels,
            note: format!(
                "shade: observations (square-root scale, darkest = {max}); outline: blind spot; {budget}"
            ),
        };
        let data = SummaryTable {
            name: format!("{name}_data"),
            columns: [
                "domain",
                "oracle",
                "type",
                "budget",
                first.components[a.x].as_str(),
                first.components[a.y].as_str(),
                "observations",
                "states",
                "blind_states",
            ]
            .map(String::from)
            .to_vec(),
            rows,
        };
        out.push((Pending::heat(name, caption, chart), data));
    }
    out
}
