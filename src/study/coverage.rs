//! Stage `coverage`: where each feedback type observes the world (the
//! paper's Figure 5, docs/METHOD.md §4). Per domain × oracle × type, for
//! every budget and every real state: how many observations fell on it,
//! summed over runs, and in how many runs it was observed at all, beside
//! its ground truth. Deterministic: it counts what `collect` drew.

use super::domains::{DomainName, component_columns, spec_for};
use super::{StudyConfig, oracle, tables};
use crate::domain::Domain;
use crate::pipeline::{Ctx, Outputs, Partition, Read, Stage};
use crate::table::{Column, Frame, TableSpec};

pub struct Coverage;

impl Stage<StudyConfig> for Coverage {
    fn name(&self) -> &'static str {
        "coverage"
    }
    fn about(&self) -> &'static str {
        "Count, per budget and real state, the observations of each feedback type (Figure 5)"
    }
    fn memory(&self, cfg: &StudyConfig, _: &Partition) -> u64 {
        super::costs::COVERAGE.memory(cfg)
    }
    fn work(&self, cfg: &StudyConfig, _: &Partition) -> u64 {
        super::costs::COVERAGE.work(cfg)
    }
    fn version(&self) -> u32 {
        // 2: the simulator's components and `hidden` instead of the target's.
        2
    }
    fn uses_seed(&self) -> bool {
        false
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &["domain", "oracle", "type"]
    }
    fn reads(&self) -> Vec<Read<StudyConfig>> {
        let mut v = vec![Read::same(&tables::OBSERVATIONS)];
        v.extend(oracle::oracle_reads());
        v
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&tables::COVERAGE]
    }
    fn partitions(&self, cfg: &StudyConfig) -> Vec<Partition> {
        super::collect::Collect.partitions(cfg)
    }
    fn settings(&self, _: &StudyConfig, _: &Partition) -> serde_json::Value {
        serde_json::json!({})
    }
    fn run(&self, ctx: &Ctx<'_, StudyConfig>) -> anyhow::Result<Outputs> {
        let d = ctx.partition.get("domain").parse::<DomainName>()?;
        crate::with_domain!(d, |source, target| coverage(ctx, &source, &target)).map(Outputs::from)
    }
}

fn coverage<D: Domain>(ctx: &Ctx<'_, StudyConfig>, source: &D, target: &D) -> anyhow::Result<Vec<Frame>> {
    let part = ctx.partition;
    let o = oracle::load(ctx, source, target, part.get("oracle"))?;
    let obs = ctx.read_columns(
        spec_for(&tables::OBSERVATIONS, source),
        part,
        Some(&["run", "budget", "real_state_id"]),
    )?;
    let path = || ctx.path_of(&tables::OBSERVATIONS, part).display().to_string();
    let n_real = target.n_states();
    let budgets = ctx.cfg.collect.budgets.values();
    // Per budget (in the config's order) and real state: observations, and
    // the last run seen there with the number of distinct runs (rows of a
    // run are contiguous in `observations`, but counting does not rely on it).
    let mut count = vec![0i64; budgets.len() * n_real];
    let mut runs: Vec<std::collections::BTreeSet<i32>> = vec![Default::default(); budgets.len() * n_real];
    for ((&b, &r), &s) in obs
        .i32("budget")
        .iter()
        .zip(obs.i32("run"))
        .zip(obs.i32("real_state_id"))
    {
        let bi = budgets.iter().position(|&x| x == b as u64).ok_or_else(|| {
            anyhow::anyhow!(
                "{}: budget {b} is not one of the config's budgets {budgets:?}",
                path()
            )
        })?;
        if s < 0 || s as usize >= n_real {
            anyhow::bail!(
                "{}: real_state_id {s} is outside 0..{n_real} ({} has {n_real} real states)",
                path(),
                target.name()
            );
        }
        let i = bi * n_real + s as usize;
        count[i] += 1;
        runs[i].insert(r);
    }
    let cells = || (0..budgets.len()).flat_map(|b| (0..n_real).map(move |s| (b, s)));
    let mut cols = vec![(
        "budget",
        Column::I32(cells().map(|(b, _)| budgets[b] as i32).collect()),
    )];
    cols.push((
        "real_state_id",
        Column::I32(cells().map(|(_, s)| s as i32).collect()),
    ));
    cols.push((
        "sim_state_id",
        Column::I32(cells().map(|(_, s)| o.projection[s] as i32).collect()),
    ));
    // The simulator's components, and the hidden one as `hidden`: the
    // target's own name for it (`type`) is also the partition key.
    cols.extend(component_columns(source, cells().map(|(_, s)| o.projection[s])));
    cols.push((
        "hidden",
        Column::I32(
            cells()
                .map(|(_, s)| target.state(s).last().copied().unwrap_or_default())
                .collect(),
        ),
    ));
    cols.push(("observations", Column::I64(count)));
    cols.push(("runs", Column::I32(runs.iter().map(|r| r.len() as i32).collect())));
    cols.push((
        "blind",
        Column::Bool(cells().map(|(_, s)| o.real_blind[s]).collect()),
    ));
    Ok(vec![Frame::new(spec_for(&tables::COVERAGE, source), cols)?])
}
