//! The study's domains by name, and the glue between domain types and
//! tables: dispatch from a partition's `domain=` value to the concrete
//! `Domain` type, and conversion of Q tables to and from frames.

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};

use crate::domain::Domain;
use crate::table::{Column, Frame, TableSpec};

use super::tables;

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DomainName {
    Catcher,
    Flappy,
}

crate::named!(DomainName, "domain", [Catcher => "catcher", Flappy => "flappy"]);

/// Runs `$body` with `$source` and `$target` bound to the source and target
/// worlds of the named domain, as concrete types (the `Domain` trait is
/// generic, so dispatch happens once here rather than per step).
#[macro_export]
macro_rules! with_domain {
    ($name:expr, |$source:ident, $target:ident| $body:expr) => {
        match $name {
            $crate::study::DomainName::Catcher => {
                let $source = $crate::domain::Catcher::new($crate::domain::World::Source);
                let $target = $crate::domain::Catcher::new($crate::domain::World::Target);
                $body
            }
            $crate::study::DomainName::Flappy => {
                let $source = $crate::domain::Flappy::new($crate::domain::World::Source);
                let $target = $crate::domain::Flappy::new($crate::domain::World::Target);
                $body
            }
        }
    };
}

/// The concrete schema of a components table for one world of a domain.
pub fn spec_for<D: Domain>(base: &'static TableSpec, d: &D) -> &'static TableSpec {
    base.with_components(d.component_names())
}

/// One Int32 column per state component, for the given state ids.
pub fn component_columns<D: Domain>(
    d: &D,
    ids: impl Iterator<Item = usize> + Clone,
) -> Vec<(&'static str, Column)> {
    d.component_names()
        .iter()
        .enumerate()
        .map(|(c, &name)| (name, Column::I32(ids.clone().map(|s| d.state(s)[c]).collect())))
        .collect()
}

/// A Q table as a frame of the `q` table.
pub fn q_frame<D: Domain>(d: &D, q: &[f64]) -> anyhow::Result<Frame> {
    let na = d.n_actions();
    let greedy = crate::rl::greedy(q, na);
    let rows = 0..d.n_states() * na;
    let mut cols = vec![(
        "state_id",
        Column::I32(rows.clone().map(|r| (r / na) as i32).collect()),
    )];
    cols.extend(component_columns(d, rows.clone().map(|r| r / na)));
    cols.push((
        "action",
        Column::I32(rows.clone().map(|r| (r % na) as i32).collect()),
    ));
    cols.push(("q", Column::F64(q.to_vec())));
    cols.push((
        "greedy_action",
        Column::I32(rows.clone().map(|r| greedy[r / na] as i32).collect()),
    ));
    cols.push((
        "is_greedy",
        Column::Bool(rows.map(|r| greedy[r / na] == r % na).collect()),
    ));
    Ok(Frame::new(spec_for(&tables::Q, d), cols)?)
}

/// Reads a Q table back from a `q` frame (written by `train`, or supplied by
/// a user in the same schema). Rows are matched by their components, so a
/// user's table may list states in any order; every (state, action) must
/// appear exactly once. `origin` names the file in errors.
pub fn q_from_frame<D: Domain>(d: &D, f: &Frame, origin: &str) -> anyhow::Result<Vec<f64>> {
    let comps: Vec<&[i32]> = d.component_names().iter().map(|n| f.i32(n)).collect();
    q_from_columns(d, &comps, f.i32("action"), f.f64("q"), origin, &|row| {
        format!("row {row}")
    })
}

/// A Q table from its columns, one row per state and action: the state's
/// components, the action and its value; `place` names a row in errors.
pub fn q_from_columns<D: Domain>(
    d: &D,
    comps: &[&[i32]],
    actions: &[i32],
    values: &[f64],
    origin: &str,
    place: &dyn Fn(usize) -> String,
) -> anyhow::Result<Vec<f64>> {
    let na = d.n_actions();
    let mut q = vec![0.0; d.n_states() * na];
    let mut seen = vec![false; q.len()];
    // Each cell's row, for the gap check below.
    let mut row_of = vec![0usize; q.len()];
    let mut state = vec![0i32; comps.len()];
    for row in 0..actions.len() {
        for (c, col) in comps.iter().enumerate() {
            state[c] = col[row];
        }
        let s = d
            .state_id(&state)
            .with_context(|| format!("{origin}: {}: {state:?} is not a {} state", place(row), d.name()))?;
        let a = actions[row];
        if a < 0 || a as usize >= na {
            bail!(
                "{origin}: {}: column `action` is {a}; expected {}",
                place(row),
                crate::ui::actions(na)
            );
        }
        let cell = s * na + a as usize;
        if std::mem::replace(&mut seen[cell], true) {
            bail!(
                "{origin}: {}: state {state:?} action {a} appears twice",
                place(row)
            );
        }
        if !values[row].is_finite() {
            let v = if values[row].is_nan() {
                "empty or NaN".to_string()
            } else {
                values[row].to_string()
            };
            bail!(
                "{origin}: {}: column `q` is {v}; expected a finite number",
                place(row)
            );
        }
        q[cell] = values[row];
        row_of[cell] = row;
    }
    if let Some(missing) = seen.iter().position(|v| !v) {
        bail!(
            "{origin}: no row for state {:?} action {}; a Q table lists every state and action",
            d.state(missing / na),
            missing % na
        );
    }
    if let Some((cells, message)) = crate::rl::infinite_gap(d, &q) {
        let row = cells.map(|c| row_of[c]).into_iter().max().expect("two cells");
        bail!("{origin}: {}: {message}", place(row));
    }
    Ok(q)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::{Catcher, World};

    /// Every state and action of Catcher's source, Q = its index, with
    /// `value` overriding some (row, value) pairs.
    fn q_columns(value: &[(usize, f64)]) -> anyhow::Result<Vec<f64>> {
        let d = Catcher::new(World::Source);
        let na = d.n_actions();
        let n = d.n_states() * na;
        let names = d.component_names();
        let comps: Vec<Vec<i32>> = (0..names.len())
            .map(|c| (0..n).map(|r| d.state(r / na)[c]).collect())
            .collect();
        let comps: Vec<&[i32]> = comps.iter().map(Vec::as_slice).collect();
        let actions: Vec<i32> = (0..n).map(|r| (r % na) as i32).collect();
        let mut values: Vec<f64> = (0..n).map(|r| r as f64).collect();
        for &(r, v) in value {
            values[r] = v;
        }
        q_from_columns(&d, &comps, &actions, &values, "q.parquet", &|r| {
            format!("row {r}")
        })
    }

    #[test]
    fn q_values_whose_gap_is_infinite_are_refused_naming_the_row() {
        assert_eq!(
            q_columns(&[(4, 1e308)]).unwrap()[4],
            1e308,
            "one large value is fine"
        );
        let err = q_columns(&[(4, 1e308), (5, -1e308)]).unwrap_err().to_string();
        assert!(
            err.starts_with("q.parquet: row 5: state [0, 0, 50] has Q values 1e308 (action 1) and -1e308 (action 2), whose gap is beyond the largest number"),
            "{err}"
        );
    }
}
