//! Stage `aggregate` of the feedback study: each (budget, run) cell's
//! labels (the first `budget` in time order, or `budget` drawn per run) to
//! one training set, by Dawid-Skene with a confusion matrix per observer,
//! majority vote or all labels. The algorithms are `crate::aggregate`'s,
//! the tables the paper study's `labels` and `ds_params`.

use rayon::prelude::*;

use super::tables::{FEEDBACK, OBSERVERS, STATES, TRUTH};
use super::{FeedbackConfig, Order};
use crate::aggregate::{Aggregation, CellObservations, CellResult, DsOptions, DsVariant, aggregate_cell};
use crate::pipeline::{Ctx, Outputs, Partition, Read, Stage};
use crate::study::aggregate::{ds_params_frame, labels_frame};
use crate::study::model::ModelStudy;
use crate::study::{CellKey, Method, tables};
use crate::table::TableSpec;

pub struct Aggregate;

impl Stage<FeedbackConfig> for Aggregate {
    fn name(&self) -> &'static str {
        "aggregate"
    }
    fn about(&self) -> &'static str {
        "Aggregate each (budget, run) cell's labels by Dawid-Skene (a confusion per observer), majority vote or all labels"
    }
    fn parallel_inside(&self) -> bool {
        true
    }
    fn memory(&self, cfg: &FeedbackConfig, _: &Partition) -> u64 {
        crate::study::costs::AGGREGATE.memory_of(cfg.partition_size())
    }
    fn work(&self, cfg: &FeedbackConfig, _: &Partition) -> u64 {
        crate::study::costs::AGGREGATE.work_of(cfg.partition_size())
    }
    fn version(&self) -> u32 {
        1
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &["method"]
    }
    fn reads(&self) -> Vec<Read<FeedbackConfig>> {
        vec![
            Read::keys(&FEEDBACK, &[]),
            Read::keys(&OBSERVERS, &[]),
            Read::keys(&STATES, &[]),
            Read::keys(&TRUTH, &[]),
        ]
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&tables::LABELS, &tables::DS_PARAMS]
    }
    fn partitions(&self, cfg: &FeedbackConfig) -> Vec<Partition> {
        cfg.model_partitions()
    }
    fn settings(&self, cfg: &FeedbackConfig, part: &Partition) -> serde_json::Value {
        let s = &cfg.sample;
        let mut v = serde_json::json!({
            "budgets": cfg.budgets(),
            "runs": s.runs.0,
            "order": s.order,
        });
        if method(part) == Method::Ds {
            v["variant"] = serde_json::json!(cfg.aggregate.ds_variant);
            v["max_iter"] = serde_json::json!(cfg.aggregate.max_iter.0);
            v["tol"] = serde_json::json!(cfg.aggregate.tol);
        }
        v
    }
    fn run(&self, ctx: &Ctx<'_, FeedbackConfig>) -> anyhow::Result<Outputs> {
        let cfg = ctx.cfg;
        let root = Partition::root();
        let fb = ctx.read_columns(
            &FEEDBACK,
            &root,
            Some(&["sim_state_id", "observer", "label", "reviewed"]),
        )?;
        let observers = ctx
            .read_columns(&OBSERVERS, &root, Some(&["name"]))?
            .str("name")
            .to_vec();
        let states = super::tables::read_states(ctx)?;
        let n_states = states.keys.len();
        let truth = super::tables::read_truth(ctx, n_states)?;
        let origin = ctx.path_of(&FEEDBACK, &root).display().to_string();
        let (sim, observer, label) = (fb.i32("sim_state_id"), fb.i32("observer"), fb.i32("label"));
        for i in 0..fb.len() {
            if sim[i] < 0
                || sim[i] as usize >= n_states
                || observer[i] < 0
                || observer[i] as usize >= observers.len()
                || !(0..=1).contains(&label[i])
            {
                anyhow::bail!(
                    "{origin}: row {i} does not match `states` and `observers`; rerun `blindspots ingest`"
                );
            }
        }
        let variant = (method(ctx.partition) == Method::Ds).then_some(cfg.aggregate.ds_variant);
        let how = match method(ctx.partition) {
            Method::Ds => Aggregation::Ds(DsOptions {
                max_iter: cfg.aggregate.max_iter.0 as usize,
                tol: cfg.aggregate.tol,
                constrained: variant == Some(DsVariant::Constrained),
                ..DsOptions::default()
            }),
            Method::Mv => Aggregation::Mv,
            Method::Al => Aggregation::Al,
        };
        let keys = cells(cfg);
        let outs: Vec<CellResult> = keys
            .par_iter()
            .map(|key| {
                let rows = cell_rows(ctx, fb.len(), *key);
                let obs = CellObservations {
                    rows: &rows,
                    sim_state: sim,
                    label,
                    reviewed: fb.bool("reviewed"),
                    observer: Some(observer),
                    n_observers: observers.len(),
                };
                aggregate_cell(&obs, n_states, truth.as_deref(), how)
            })
            .collect();
        let labels = labels_frame(tables::LABELS.with_components(&[]), &keys, &outs, Vec::new())?;
        let params = ds_params_frame(&keys, &outs, variant, &observers)?;
        Ok(vec![labels, params].into())
    }
}

fn method(part: &Partition) -> Method {
    part.get("method")
        .parse::<Method>()
        .expect("partitions come from the config")
}

/// Every (budget, run) cell, by budget then run.
pub fn cells(cfg: &FeedbackConfig) -> Vec<CellKey> {
    let mut v = Vec::new();
    for &b in &cfg.budgets() {
        for r in 0..cfg.sample.runs.0 {
            v.push(CellKey {
                budget: b as i32,
                run: r as i32,
            });
        }
    }
    v
}

/// The rows of `feedback` (in time order) a cell holds: the first `budget`
/// of them, or, ordered at random, `budget` drawn without replacement from
/// the run's own stream (so a run's budgets are nested, and every method
/// sees the same labels).
fn cell_rows(ctx: &Ctx<'_, FeedbackConfig>, n: usize, key: CellKey) -> Vec<u32> {
    let b = key.budget as usize;
    match ctx.cfg.sample.order {
        Order::Time => (0..b as u32).collect(),
        Order::Random => {
            // Fisher-Yates from the front, stopped after `budget` places:
            // draw `i` depends on `i` and `n` alone, so a run's smaller
            // budgets hold a prefix of its larger ones' draws.
            use rand::Rng;
            let mut rng = ctx.global_seed().with("sample").with_u64(key.run as u64).rng();
            let mut all: Vec<u32> = (0..n as u32).collect();
            for i in 0..b.min(n) {
                let j = rng.random_range(i..n);
                all.swap(i, j);
            }
            all.truncate(b);
            all.sort_unstable();
            all
        }
    }
}
