//! Stage `collect`: oracle feedback of one type, for every budget and run
//! (docs/METHOD.md §4), per domain × oracle × feedback type.
//!
//! Each (budget, run) cell is its own seeded draw on the run's split, so
//! cells run in parallel and the table is the same whatever the thread
//! count. The sampling itself is `crate::feedback`.

use rayon::prelude::*;

use super::domains::{DomainName, component_columns, spec_for};
use super::split::splits_from_frame;
use super::{StudyConfig, oracle, tables};
use crate::domain::Domain;
use crate::feedback::{self, Observation, OracleView, Preimages};
use crate::pipeline::{Ctx, Outputs, Partition, Read, Stage};
use crate::table::{Column, Frame, Table, TableSpec, TableWriter};

pub struct Collect;

impl Stage<StudyConfig> for Collect {
    fn name(&self) -> &'static str {
        "collect"
    }
    fn about(&self) -> &'static str {
        "Collect oracle feedback (R-A, R-AM, D-A, D-AM, C) for every budget and run"
    }
    fn parallel_inside(&self) -> bool {
        true
    }
    fn memory(&self, cfg: &StudyConfig, _: &Partition) -> u64 {
        super::costs::COLLECT.memory(cfg)
    }
    fn work(&self, cfg: &StudyConfig, _: &Partition) -> u64 {
        super::costs::COLLECT.work(cfg)
    }
    fn version(&self) -> u32 {
        1
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &["domain", "oracle", "type"]
    }
    fn reads(&self) -> Vec<Read<StudyConfig>> {
        let mut v = oracle::oracle_reads();
        v.push(Read::keys(&tables::SPLITS, &["domain"]));
        v
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&tables::OBSERVATIONS]
    }
    fn partitions(&self, cfg: &StudyConfig) -> Vec<Partition> {
        let mut out = Vec::new();
        for d in &cfg.domains {
            for o in &cfg.oracle.oracles {
                for t in &cfg.collect.types {
                    out.push(Partition::new(&[
                        ("domain", d.name()),
                        ("oracle", o.name()),
                        ("type", t.name()),
                    ]));
                }
            }
        }
        out
    }
    fn settings(&self, cfg: &StudyConfig, part: &Partition) -> serde_json::Value {
        let mut v = serde_json::json!({ "budgets": cfg.collect.budgets.values() });
        // Random feedback draws states, not episodes: max_steps is not its.
        if part
            .get("type")
            .parse::<feedback::FeedbackType>()
            .is_ok_and(|t| !t.is_random())
        {
            v["max_steps"] = serde_json::json!(cfg.collect.max_steps.0);
        }
        v
    }
    fn run(&self, ctx: &Ctx<'_, StudyConfig>) -> anyhow::Result<Outputs> {
        let d = ctx.partition.get("domain").parse::<DomainName>()?;
        let kind: feedback::FeedbackType = ctx.partition.get("type").parse()?;
        crate::with_domain!(d, |source, target| collect(ctx, kind, &source, &target)).map(Outputs::from)
    }
}

fn collect<D: Domain>(
    ctx: &Ctx<'_, StudyConfig>,
    kind: feedback::FeedbackType,
    source: &D,
    target: &D,
) -> anyhow::Result<Vec<Table>> {
    let o = oracle::load(ctx, source, target, ctx.partition.get("oracle"))?;
    let split_part = Partition::new(&[("domain", source.name())]);
    let splits = splits_from_frame(
        &ctx.read(&tables::SPLITS, &split_part)?,
        &ctx.path_of(&tables::SPLITS, &split_part).display().to_string(),
    )?;
    let preimages = Preimages::new(&o.projection, source.n_states());
    let view = OracleView {
        n_actions: o.n_actions,
        projection: &o.projection,
        pi_sim: &o.pi_sim,
        pi_real: &o.pi_real,
        acceptable: &o.acceptable,
        preimages: &preimages,
    };
    let budgets = ctx.cfg.collect.budgets.values();
    let max_steps = ctx.cfg.collect.max_steps.0 as usize;
    let cells: Vec<(u64, usize)> = budgets
        .iter()
        .flat_map(|&b| (0..splits.len()).map(move |r| (b, r)))
        .collect();
    let seed = ctx.seed();
    let bar = ctx.cells(cells.len());
    // A batch of cells at a time, their rows encoded as soon as a row group
    // fills: a partition's observations (millions of rows) are never all in
    // memory, and the bytes are those of one write of them all.
    let mut table = TableWriter::new(spec_for(&tables::OBSERVATIONS, source));
    for batch in cells.chunks(64) {
        let draws: Vec<Vec<Observation>> = batch
            .par_iter()
            .map(|&(budget, run)| {
                let mut out = Vec::with_capacity(budget as usize + 100);
                let mut rng = seed.with_u64(budget).with_u64(run as u64).rng();
                feedback::collect(
                    target,
                    &view,
                    kind,
                    budget as usize,
                    &splits[run],
                    max_steps,
                    &mut rng,
                    &mut out,
                );
                bar.inc();
                out
            })
            .collect();
        table.push(observations_frame(source, batch, &draws)?)?;
    }
    Ok(vec![table.finish()])
}

fn observations_frame<D: Domain>(
    source: &D,
    cells: &[(u64, usize)],
    draws: &[Vec<Observation>],
) -> anyhow::Result<Frame> {
    let n: usize = draws.iter().map(Vec::len).sum();
    let (mut run, mut budget) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for (&(b, r), obs) in cells.iter().zip(draws) {
        run.extend(std::iter::repeat_n(r as i32, obs.len()));
        budget.extend(std::iter::repeat_n(b as i32, obs.len()));
    }
    let all = || draws.iter().flatten();
    let mut cols = vec![
        ("run", Column::I32(run)),
        ("budget", Column::I32(budget)),
        ("episode", Column::I32(all().map(|o| o.episode).collect())),
        ("step", Column::I32(all().map(|o| o.step).collect())),
        (
            "real_state_id",
            Column::I32(all().map(|o| o.real_state as i32).collect()),
        ),
        (
            "sim_state_id",
            Column::I32(all().map(|o| o.sim_state as i32).collect()),
        ),
    ];
    cols.extend(component_columns(source, all().map(|o| o.sim_state as usize)));
    cols.push(("label", Column::I32(all().map(|o| o.label as i32).collect())));
    cols.push(("reviewed", Column::Bool(all().map(|o| o.reviewed).collect())));
    cols.push((
        "oracle_action",
        Column::I32(all().map(|o| o.oracle_action as i32).collect()),
    ));
    cols.push((
        "agent_action",
        Column::I32(all().map(|o| o.agent_action as i32).collect()),
    ));
    Ok(Frame::new(spec_for(&tables::OBSERVATIONS, source), cols)?)
}
