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
    fn memory(&self, cfg: &FeedbackConfig, part: &Partition) -> u64 {
        crate::study::costs::AGGREGATE.memory_of(cfg.partition_size(part))
    }
    fn work(&self, cfg: &FeedbackConfig, part: &Partition) -> u64 {
        crate::study::costs::AGGREGATE.work_of(cfg.partition_size(part))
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
            // Only when set: folders fitted before the setting existed stay
            // fresh.
            if cfg.aggregate.min_observer_labels.0 > 1 {
                v["min_observer_labels"] = serde_json::json!(cfg.aggregate.min_observer_labels.0);
            }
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
        let pool_below = if variant.is_some() {
            cfg.aggregate.min_observer_labels.0
        } else {
            1
        };
        let cells: Vec<(CellResult, Observers)> = keys
            .par_iter()
            .map(|key| {
                let rows = cell_rows(ctx, fb.len(), *key);
                let who = Observers::of_cell(&rows, observer, observers.len(), pool_below);
                let pooled = who.pooled(observer);
                let obs = CellObservations {
                    rows: &rows,
                    sim_state: sim,
                    label,
                    reviewed: fb.bool("reviewed"),
                    observer: Some(pooled.as_deref().unwrap_or(observer)),
                    n_observers: who.n_ds,
                };
                (aggregate_cell(&obs, n_states, truth.as_deref(), how), who)
            })
            .collect();
        if variant.is_some()
            && let Some((key, who)) = keys
                .iter()
                .zip(cells.iter().map(|c| &c.1))
                .max_by(|a, b| a.1.lonely_share.total_cmp(&b.1.lonely_share))
            && who.lonely_share >= 0.1
        {
            ctx.ui.warn(&format!(
                "{origin}: at budget {}, run {}, {:.0}% of the labels come from observers with no other label there: \
                 Dawid-Skene estimates an observer's reliability from their own labels, so such labels count for nothing \
                 in method=ds (where most labels are so, it finds no blind spot anywhere); set aggregate.min_observer_labels \
                 (e.g. 5) to pool the observers with fewer labels into one",
                key.budget,
                key.run,
                100.0 * who.lonely_share
            ));
        }
        let (outs, who): (Vec<CellResult>, Vec<Observers>) = cells.into_iter().unzip();
        let labels = labels_frame(tables::LABELS.with_components(&[]), &keys, &outs, Vec::new())?;
        let params = ds_params_frame(&keys, &outs, variant, &observers, &|cell, o| who[cell].index[o])?;
        Ok(vec![labels, params].into())
    }
}

/// Who Dawid-Skene takes a cell's labels to be from: each observer with at
/// least `pool_below` labels in the cell on their own, the others (those
/// without a label there too, so that they are shown the pooled confusion)
/// as one pooled observer (index `n` of `n` observers). `pool_below` 1
/// pools nobody.
struct Observers {
    /// Per observer, their index in DS.
    index: Vec<usize>,
    /// Observers DS estimates a confusion for.
    n_ds: usize,
    /// The share of the cell's labels whose observer (as DS sees them) gave
    /// no other label in it.
    lonely_share: f64,
}

impl Observers {
    fn of_cell(rows: &[u32], observer: &[i32], n: usize, pool_below: u64) -> Observers {
        let mut labels = vec![0u64; n];
        for &r in rows {
            labels[observer[r as usize] as usize] += 1;
        }
        let index: Vec<usize> = (0..n)
            .map(|o| {
                if pool_below > 1 && labels[o] < pool_below {
                    n
                } else {
                    o
                }
            })
            .collect();
        let n_ds = if index.contains(&n) { n + 1 } else { n };
        let mut per_ds = vec![0u64; n_ds];
        for (o, &l) in labels.iter().enumerate() {
            per_ds[index[o]] += l;
        }
        let lonely = per_ds.iter().filter(|&&l| l == 1).count();
        Observers {
            index,
            n_ds,
            lonely_share: if rows.is_empty() {
                0.0
            } else {
                lonely as f64 / rows.len() as f64
            },
        }
    }

    /// Every feedback row's observer as DS sees it, where some are pooled.
    fn pooled(&self, observer: &[i32]) -> Option<Vec<i32>> {
        (self.n_ds > self.index.len())
            .then(|| observer.iter().map(|&o| self.index[o as usize] as i32).collect())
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
