//! Stage `aggregate`: from each cell's noisy labels to one training set per
//! (run, budget), by Dawid-Skene (classic or constrained), majority vote or
//! all-labels (docs/METHOD.md §5); with the DS estimates and the estimation quality
//! against the ground truth of the seen states.
//!
//! Deterministic (no random draws). Cells are independent and run in
//! parallel; the algorithms are `crate::aggregate`.

use std::collections::BTreeMap;

use anyhow::bail;
use rayon::prelude::*;

use super::domains::{DomainName, component_columns, spec_for};
use super::{CellKey, Method, StudyConfig, tables};
use crate::aggregate::{
    self as agg, Aggregation, CellObservations, CellResult, DsOptions, DsVariant, aggregate_cell,
};
use crate::domain::Domain;
use crate::feedback::FeedbackType;
use crate::pipeline::{Ctx, Outputs, Partition, Read, Stage};
use crate::table::{Column, Frame, TableSpec};

pub struct Aggregate;

impl Stage<StudyConfig> for Aggregate {
    fn name(&self) -> &'static str {
        "aggregate"
    }
    fn about(&self) -> &'static str {
        "Aggregate each cell's labels by Dawid-Skene, majority vote or all-labels"
    }
    fn parallel_inside(&self) -> bool {
        true
    }
    fn memory(&self, cfg: &StudyConfig, _: &Partition) -> u64 {
        super::costs::AGGREGATE.memory(cfg)
    }
    fn work(&self, cfg: &StudyConfig, _: &Partition) -> u64 {
        super::costs::AGGREGATE.work(cfg)
    }
    fn version(&self) -> u32 {
        // 2: `ds_params.observer`.
        2
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &["domain", "oracle", "type", "method"]
    }
    fn reads(&self) -> Vec<Read<StudyConfig>> {
        vec![
            Read::keys(&tables::OBSERVATIONS, &["domain", "oracle", "type"]),
            Read::keys(&tables::TRUTH_SIM, &["domain", "oracle"]),
        ]
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&tables::LABELS, &tables::DS_PARAMS, &tables::AGGREGATE_QUALITY]
    }
    fn uses_seed(&self) -> bool {
        false
    }
    fn partitions(&self, cfg: &StudyConfig) -> Vec<Partition> {
        let mut out = Vec::new();
        for d in &cfg.domains {
            for o in &cfg.oracle.oracles {
                for t in &cfg.collect.types {
                    for m in &cfg.aggregate.methods {
                        out.push(Partition::new(&[
                            ("domain", d.name()),
                            ("oracle", o.name()),
                            ("type", t.name()),
                            ("method", m.name()),
                        ]));
                    }
                }
            }
        }
        out
    }
    fn settings(&self, cfg: &StudyConfig, part: &Partition) -> serde_json::Value {
        match part
            .get("method")
            .parse::<Method>()
            .expect("partitions come from the config")
        {
            Method::Ds => {
                let t = part
                    .get("type")
                    .parse::<FeedbackType>()
                    .expect("partitions come from the config");
                serde_json::json!({
                    "variant": cfg.aggregate.variant(t),
                    "max_iter": cfg.aggregate.max_iter.0,
                    "tol": cfg.aggregate.tol,
                })
            }
            _ => serde_json::json!({}),
        }
    }
    fn run(&self, ctx: &Ctx<'_, StudyConfig>) -> anyhow::Result<Outputs> {
        let d = ctx.partition.get("domain").parse::<DomainName>()?;
        crate::with_domain!(d, |source, _target| aggregate(ctx, &source)).map(Outputs::from)
    }
    /// The observation tables kept for the next partitions go: a hundred
    /// MB each on the full protocol, which `fit` would otherwise carry.
    fn done(&self, _: &StudyConfig) {
        RECENT.lock().unwrap_or_else(|e| e.into_inner()).clear();
    }
}

/// The observation tables [`read_observations`] keeps, with the file's
/// stat when read.
type Recent = std::sync::Mutex<Vec<((std::path::PathBuf, crate::manifest::Stat), std::sync::Arc<Frame>)>>;
static RECENT: Recent = std::sync::Mutex::new(Vec::new());

/// The columns of `observations` this stage uses, shared between the ds, mv
/// and al partitions of one feedback type: the table is by far the largest
/// input, and decoding it once instead of three times is most of this
/// stage's time. An entry is reused only while the file's stat (size,
/// times, inode) is unchanged, so a rewritten file is always read again;
/// the most recent tables are kept, one per thread (partitions run one per
/// thread at a time, in the order that keeps a type's methods together),
/// until the stage is done ([`Stage::done`]).
fn read_observations(
    ctx: &Ctx<'_, StudyConfig>,
    spec: &'static TableSpec,
    part: &Partition,
) -> anyhow::Result<std::sync::Arc<Frame>> {
    use std::sync::Arc;
    let keep = rayon::current_num_threads().max(2);
    let path = ctx.path_of(spec, part);
    let key = crate::manifest::Stat::of(&path).ok().map(|s| (path.clone(), s));
    if let Some(k) = &key {
        let cache = RECENT.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((_, f)) = cache.iter().find(|(c, _)| c == k) {
            return Ok(f.clone());
        }
    }
    let frame = Arc::new(ctx.read_columns(
        spec,
        part,
        Some(&["run", "budget", "sim_state_id", "label", "reviewed"]),
    )?);
    if let Some(k) = key {
        let mut cache = RECENT.lock().unwrap_or_else(|e| e.into_inner());
        cache.push((k, frame.clone()));
        if cache.len() > keep {
            cache.remove(0);
        }
    }
    Ok(frame)
}

fn aggregate<D: Domain>(ctx: &Ctx<'_, StudyConfig>, source: &D) -> anyhow::Result<Vec<Frame>> {
    let part = ctx.partition;
    let obs_part = part.project(&["domain", "oracle", "type"]);
    let obs_spec = spec_for(&tables::OBSERVATIONS, source);
    let obs = read_observations(ctx, obs_spec, &obs_part)?;
    let obs_origin = ctx.path_of(obs_spec, &obs_part).display().to_string();
    let truth_part = part.project(&["domain", "oracle"]);
    let truth_spec = spec_for(&tables::TRUTH_SIM, source);
    let truth = ctx.read(truth_spec, &truth_part)?.bool("blind").to_vec();
    if truth.len() != source.n_states() {
        bail!(
            "{}: {} rows; expected {}",
            ctx.path_of(truth_spec, &truth_part).display(),
            truth.len(),
            source.n_states()
        );
    }
    let kind = part
        .get("type")
        .parse::<FeedbackType>()
        .expect("partitions come from the config");
    let cfg = &ctx.cfg.aggregate;
    let method = part
        .get("method")
        .parse::<Method>()
        .expect("partitions come from the config");
    let variant = (method == Method::Ds).then(|| cfg.variant(kind));
    let how = match method {
        Method::Ds => Aggregation::Ds(DsOptions {
            max_iter: cfg.max_iter.0 as usize,
            tol: cfg.tol,
            constrained: variant == Some(DsVariant::Constrained),
            ..DsOptions::default()
        }),
        Method::Mv => Aggregation::Mv,
        Method::Al => Aggregation::Al,
    };

    let (budget, run) = (obs.i32("budget"), obs.i32("run"));
    let (sim, label, reviewed) = (obs.i32("sim_state_id"), obs.i32("label"), obs.bool("reviewed"));
    for i in 0..obs.len() {
        if sim[i] < 0 || sim[i] as usize >= source.n_states() {
            bail!(
                "{obs_origin}: row {i}: sim_state_id {} is not a {} state",
                sim[i],
                source.name()
            );
        }
        if !(0..=1).contains(&label[i]) {
            bail!(
                "{obs_origin}: row {i}: column `label` is {}; expected 0 or 1",
                label[i]
            );
        }
    }
    let (order, cells) = group_cells(budget, run);
    let outs: Vec<CellResult> = order
        .par_iter()
        .zip(&cells)
        .map(|(_, rows)| {
            let obs = CellObservations {
                rows,
                sim_state: sim,
                label,
                reviewed,
                observer: None,
                n_observers: 1,
            };
            aggregate_cell(&obs, truth.len(), Some(&truth), how)
        })
        .collect();
    frames(source, &order, &outs, variant)
}

/// Row indices per (budget, run) cell, cells in order of first appearance.
/// `collect` writes each cell's rows together, so the map is consulted only
/// when the key changes; a table from elsewhere may interleave cells.
pub(super) fn group_cells(budget: &[i32], run: &[i32]) -> (Vec<CellKey>, Vec<Vec<u32>>) {
    let mut slot: BTreeMap<CellKey, usize> = BTreeMap::new();
    let (mut order, mut cells): (Vec<CellKey>, Vec<Vec<u32>>) = (Vec::new(), Vec::new());
    let mut last: Option<(CellKey, usize)> = None;
    for i in 0..budget.len() {
        let key = CellKey {
            budget: budget[i],
            run: run[i],
        };
        let s = match last {
            Some((k, s)) if k == key => s,
            _ => *slot.entry(key).or_insert_with(|| {
                order.push(key);
                cells.push(Vec::new());
                cells.len() - 1
            }),
        };
        last = Some((key, s));
        cells[s].push(i as u32);
    }
    (order, cells)
}

fn frames<D: Domain>(
    source: &D,
    order: &[CellKey],
    outs: &[CellResult],
    variant: Option<DsVariant>,
) -> anyhow::Result<Vec<Frame>> {
    let states = outs.iter().flat_map(|o| o.rows.iter()).map(|r| r.state as usize);
    let labels = labels_frame(
        spec_for(&tables::LABELS, source),
        order,
        outs,
        component_columns(source, states),
    )?;
    let params = ds_params_frame(order, outs, variant, &["oracle".to_string()], &|_, o| o)?;

    let q = || {
        outs.iter()
            .map(|o| o.quality.as_ref().expect("the paper's cells have ground truth"))
    };
    let quality = Frame::new(
        &tables::AGGREGATE_QUALITY,
        vec![
            ("run", Column::I32(order.iter().map(|k| k.run).collect())),
            ("budget", Column::I32(order.iter().map(|k| k.budget).collect())),
            ("n_states", Column::I32(q().map(|q| q.n_states as i32).collect())),
            (
                "n_rows",
                Column::I32(
                    outs.iter()
                        .map(|o| o.rows.iter().map(|r| r.copies as i32).sum())
                        .collect(),
                ),
            ),
            ("accuracy", Column::F64(q().map(|q| q.accuracy).collect())),
            ("mse", Column::F64(q().map(|q| q.mse).collect())),
            ("recall", Column::OptF64(q().map(|q| q.recall).collect())),
            (
                "true_prior_blind",
                Column::F64(q().map(|q| q.true_prior).collect()),
            ),
            ("true_pi_0_1", Column::OptF64(q().map(|q| q.true_pi_01).collect())),
            ("true_pi_1_0", Column::OptF64(q().map(|q| q.true_pi_10).collect())),
        ],
    )?;
    Ok(vec![labels, params, quality])
}

/// The `labels` table of a partition's cells, with `components` (one
/// column per state component, a value per training row) after
/// `sim_state_id`.
pub(crate) fn labels_frame(
    spec: &'static TableSpec,
    order: &[CellKey],
    outs: &[CellResult],
    components: Vec<(&'static str, Column)>,
) -> anyhow::Result<Frame> {
    let all_rows = || outs.iter().flat_map(|o| o.rows.iter());
    let per_row = |f: fn(&CellKey) -> i32| {
        order
            .iter()
            .zip(outs)
            .flat_map(move |(k, o)| std::iter::repeat_n(f(k), o.rows.len()))
            .collect::<Vec<_>>()
    };
    let mut cols = vec![
        ("run", Column::I32(per_row(|k| k.run))),
        ("budget", Column::I32(per_row(|k| k.budget))),
        (
            "sim_state_id",
            Column::I32(all_rows().map(|r| r.state as i32).collect()),
        ),
    ];
    cols.extend(components);
    cols.push(("label", Column::I32(all_rows().map(|r| r.label as i32).collect())));
    cols.push(("p_blind", Column::F64(all_rows().map(|r| r.p_blind).collect())));
    cols.push(("weight", Column::F64(all_rows().map(|r| r.weight).collect())));
    cols.push((
        "copies",
        Column::I32(all_rows().map(|r| r.copies as i32).collect()),
    ));
    cols.push((
        "n_labels",
        Column::I32(all_rows().map(|r| r.n_labels as i32).collect()),
    ));
    cols.push((
        "reviewed_positive",
        Column::Bool(all_rows().map(|r| r.reviewed_positive).collect()),
    ));
    Ok(Frame::new(spec, cols)?)
}

/// The `ds_params` table of a partition's cells: one row per (cell,
/// observer) for the cells DS aggregated, observers named by `observers`
/// (index order). Empty for mv and al (`variant` None).
pub(crate) fn ds_params_frame(
    order: &[CellKey],
    outs: &[CellResult],
    variant: Option<DsVariant>,
    observers: &[String],
    ds_index: &(dyn Fn(usize, usize) -> usize + Sync),
) -> anyhow::Result<Frame> {
    // (cell, its result, variant, observer, the observer's index in DS)
    let mut rows: Vec<(&CellKey, &agg::DsResult, DsVariant, usize, usize)> = Vec::new();
    for (c, (k, o)) in order.iter().zip(outs).enumerate() {
        if let (Some(r), Some(v)) = (o.ds.as_ref(), variant) {
            rows.extend((0..observers.len()).map(|ob| (k, r, v, ob, ds_index(c, ob))));
        }
    }
    let f64s = |f: &dyn Fn(&agg::DsResult, usize) -> f64| {
        Column::F64(rows.iter().map(|(_, r, _, _, i)| f(r, *i)).collect())
    };
    let pi = |j: usize, l: usize| f64s(&move |r, o| r.pi(o, j, l));
    Ok(Frame::new(
        &tables::DS_PARAMS,
        vec![
            ("run", Column::I32(rows.iter().map(|(k, ..)| k.run).collect())),
            (
                "budget",
                Column::I32(rows.iter().map(|(k, ..)| k.budget).collect()),
            ),
            (
                "observer",
                Column::Str(rows.iter().map(|(_, _, _, o, _)| observers[*o].clone()).collect()),
            ),
            (
                "variant",
                Column::Str(rows.iter().map(|(_, _, v, ..)| v.name().to_string()).collect()),
            ),
            ("prior_blind", f64s(&|r, _| r.prior[1])),
            ("pi_0_0", pi(0, 0)),
            ("pi_0_1", pi(0, 1)),
            ("pi_1_0", pi(1, 0)),
            ("pi_1_1", pi(1, 1)),
            (
                "iterations",
                Column::I32(rows.iter().map(|(_, r, ..)| r.iterations as i32).collect()),
            ),
            ("log_likelihood", f64s(&|r, _| r.log_likelihood)),
            (
                "converged",
                Column::Bool(rows.iter().map(|(_, r, ..)| r.converged).collect()),
            ),
        ],
    )?)
}
