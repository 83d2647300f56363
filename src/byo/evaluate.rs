//! Stage `evaluate` of the feedback study: each (budget, run) model's
//! figures, with or without ground truth, and every state's P(blind spot)
//! at the largest budget over runs.
//!
//! Without `blind`, what can be known from the labels alone: the search's
//! cross-validated F1, the calibration hold-out's prior and predicted rate,
//! the visit-weighted predicted blind-spot share and the query rate (the
//! share of the agent's visits where it would ask for help). With it, the
//! visit-weighted F1, precision and recall over every state, and F1 over
//! the states the cell's labels touch and those they do not.

use std::collections::{BTreeMap, BTreeSet};

use anyhow::Context;

use super::FeedbackConfig;
use super::tables::{EVALUATION, STATE_SCORES, STATES, TRUTH, read_states, read_truth};
use crate::evaluate::metrics;
use crate::pipeline::{Ctx, Outputs, Partition, Read, Stage};
use crate::study::model::ModelStudy;
use crate::study::store::read_calibrated;
use crate::study::{CellKey, tables};
use crate::table::{Column, Frame, TableSpec};

pub struct Evaluate;

impl Stage<FeedbackConfig> for Evaluate {
    fn name(&self) -> &'static str {
        "evaluate"
    }
    fn about(&self) -> &'static str {
        "Score each model: cross-validated F1, calibration, query rate, and F1 against `blind` when you gave it"
    }
    fn parallel_inside(&self) -> bool {
        true
    }
    fn memory(&self, cfg: &FeedbackConfig, part: &Partition) -> u64 {
        crate::study::costs::EVALUATE.memory_of(cfg.partition_size(part))
    }
    fn work(&self, cfg: &FeedbackConfig, part: &Partition) -> u64 {
        crate::study::costs::EVALUATE.work_of(cfg.partition_size(part))
    }
    fn version(&self) -> u32 {
        // 2: a query rate of nothing is 0, not -0.
        // 3: no standard error of P over one run (null, not 0).
        // 4: a row goes left when `x <= threshold` (fit's v7).
        4
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &["method"]
    }
    fn reads(&self) -> Vec<Read<FeedbackConfig>> {
        vec![
            Read::keys(&STATES, &[]),
            Read::keys(&TRUTH, &[]),
            Read::same(&tables::LABELS),
            Read::same(&tables::SEARCH_LOG),
            Read::same(&tables::MODELS),
            Read::same(&tables::FOREST),
            Read::same(&tables::THRESHOLDS),
        ]
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&EVALUATION, &STATE_SCORES]
    }
    fn partitions(&self, cfg: &FeedbackConfig) -> Vec<Partition> {
        cfg.model_partitions()
    }
    fn settings(&self, _: &FeedbackConfig, _: &Partition) -> serde_json::Value {
        serde_json::json!({})
    }
    fn uses_seed(&self) -> bool {
        false
    }
    fn run(&self, ctx: &Ctx<'_, FeedbackConfig>) -> anyhow::Result<Outputs> {
        let part = ctx.partition;
        let states = read_states(ctx)?;
        let space = &states.space;
        let truth = read_truth(ctx, space.n_states)?;
        let models = read_calibrated(ctx, part, space.n_features)?;
        let labels = ctx.read_columns(
            states.space.labels,
            part,
            Some(&["run", "budget", "sim_state_id"]),
        )?;
        let mut labelled: BTreeMap<CellKey, BTreeSet<i32>> = BTreeMap::new();
        for i in 0..labels.len() {
            let key = CellKey {
                budget: labels.i32("budget")[i],
                run: labels.i32("run")[i],
            };
            labelled
                .entry(key)
                .or_default()
                .insert(labels.i32("sim_state_id")[i]);
        }
        let cv = best_cv_f1(&ctx.read(&tables::SEARCH_LOG, part)?);
        let th = ctx.read(&tables::THRESHOLDS, part)?;
        let mut holdout: BTreeMap<CellKey, (Option<f64>, Option<f64>, i32)> = BTreeMap::new();
        for i in 0..th.len() {
            let key = CellKey {
                budget: th.i32("budget")[i],
                run: th.i32("run")[i],
            };
            holdout.insert(
                key,
                (
                    th.opt_f64("prior")[i],
                    th.opt_f64("predicted_rate")[i],
                    th.i32("n_holdout")[i],
                ),
            );
        }
        let keys: Vec<CellKey> = super::aggregate::cells(ctx.cfg);
        let largest = *ctx.cfg.budgets().last().expect("budgets are checked non-empty") as i32;
        let w = &states.weight;
        let all = vec![true; space.n_states];
        // Per cell, every state's P (kept for the largest budget's scores).
        let evaluate_cell = |key: &CellKey, m: &crate::model::Model| -> (Row, Vec<f64>) {
            let p: Vec<f64> = (0..space.n_states)
                .map(|s| m.predict_proba(space.features(s)))
                .collect();
            let ask: Vec<bool> = p.iter().map(|&x| x >= m.threshold).collect();
            let seen: Vec<bool> = {
                let mut v = vec![false; space.n_states];
                for &s in labelled.get(key).into_iter().flatten() {
                    v[s as usize] = true;
                }
                v
            };
            let (prior, rate, n_holdout) = holdout.get(key).copied().unwrap_or((None, None, 0));
            let scored = truth.as_ref().map(|t| {
                let unseen: Vec<bool> = seen.iter().map(|s| !s).collect();
                (
                    metrics(&p, &ask, t, w, &all),
                    metrics(&p, &ask, t, w, &seen).f1,
                    metrics(&p, &ask, t, w, &unseen).f1,
                )
            });
            let row = Row {
                key: *key,
                n_labelled: seen.iter().filter(|&&s| s).count() as i32,
                threshold: m.threshold,
                cv_f1: cv.get(key).copied().flatten(),
                prior,
                rate,
                n_holdout,
                predicted_share: p.iter().zip(w).map(|(p, w)| p * w).sum(),
                // From 0.0: an empty f64 sum is -0.0, shown as "-0.000".
                query_rate: ask
                    .iter()
                    .zip(w)
                    .filter(|(a, _)| **a)
                    .fold(0.0, |s, (_, w)| s + w),
                f1: scored.as_ref().and_then(|s| s.0.f1),
                precision: scored.as_ref().and_then(|s| s.0.precision),
                recall: scored.as_ref().and_then(|s| s.0.recall),
                f1_labelled: scored.as_ref().and_then(|s| s.1),
                f1_unlabelled: scored.as_ref().and_then(|s| s.2),
            };
            (row, if key.budget == largest { p } else { Vec::new() })
        };
        // The tables in the cells' order.
        let mut by_key = models.map_calibrated(evaluate_cell)?;
        let rows: Vec<(Row, Vec<f64>)> = keys
            .iter()
            .map(|k| {
                by_key
                    .remove(k)
                    .with_context(|| format!("no model for {k}; rerun `blindspots fit`"))
            })
            .collect::<anyhow::Result<_>>()?;
        let evaluation = evaluation_frame(&rows)?;
        let scores = scores_frame(&rows, space.n_states, w)?;
        Ok(vec![evaluation, scores].into())
    }
}

struct Row {
    key: CellKey,
    n_labelled: i32,
    threshold: f64,
    cv_f1: Option<f64>,
    prior: Option<f64>,
    rate: Option<f64>,
    n_holdout: i32,
    predicted_share: f64,
    query_rate: f64,
    f1: Option<f64>,
    precision: Option<f64>,
    recall: Option<f64>,
    f1_labelled: Option<f64>,
    f1_unlabelled: Option<f64>,
}

/// Per cell, the best configuration's mean cross-validated F1.
fn best_cv_f1(log: &Frame) -> BTreeMap<CellKey, Option<f64>> {
    let mut out = BTreeMap::new();
    for i in (0..log.len()).filter(|&i| log.bool("best")[i]) {
        let key = CellKey {
            budget: log.i32("budget")[i],
            run: log.i32("run")[i],
        };
        out.insert(key, log.opt_f64("mean_f1")[i]);
    }
    out
}

fn evaluation_frame(rows: &[(Row, Vec<f64>)]) -> anyhow::Result<Frame> {
    let r = || rows.iter().map(|(r, _)| r);
    let opt = |f: fn(&Row) -> Option<f64>| Column::OptF64(r().map(f).collect());
    Ok(Frame::new(
        &EVALUATION,
        vec![
            ("run", Column::I32(r().map(|r| r.key.run).collect())),
            ("budget", Column::I32(r().map(|r| r.key.budget).collect())),
            (
                "n_states_labelled",
                Column::I32(r().map(|r| r.n_labelled).collect()),
            ),
            ("threshold", Column::F64(r().map(|r| r.threshold).collect())),
            ("cv_f1", opt(|r| r.cv_f1)),
            ("holdout_prior", opt(|r| r.prior)),
            ("holdout_predicted_rate", opt(|r| r.rate)),
            ("n_holdout", Column::I32(r().map(|r| r.n_holdout).collect())),
            (
                "predicted_share",
                Column::F64(r().map(|r| r.predicted_share).collect()),
            ),
            ("query_rate", Column::F64(r().map(|r| r.query_rate).collect())),
            ("f1", opt(|r| r.f1)),
            ("precision", opt(|r| r.precision)),
            ("recall", opt(|r| r.recall)),
            ("f1_labelled", opt(|r| r.f1_labelled)),
            ("f1_unlabelled", opt(|r| r.f1_unlabelled)),
        ],
    )?)
}

/// Every state's P over the runs of the largest budget.
fn scores_frame(rows: &[(Row, Vec<f64>)], n_states: usize, w: &[f64]) -> anyhow::Result<Frame> {
    let last: Vec<(&Row, &Vec<f64>)> = rows
        .iter()
        .filter(|(_, p)| !p.is_empty())
        .map(|(r, p)| (r, p))
        .collect();
    let (mut mean, mut se, mut ask) = (
        Vec::with_capacity(n_states),
        Vec::with_capacity(n_states),
        Vec::with_capacity(n_states),
    );
    for s in 0..n_states {
        let ps: Vec<f64> = last.iter().map(|(_, p)| p[s]).collect();
        let (m, e) = crate::evaluate::mean_sem(&ps).unwrap_or((0.0, 0.0));
        mean.push(m);
        // One run has no spread: no standard error, rather than a 0 that
        // reads as certainty.
        se.push((ps.len() >= 2).then_some(e));
        let asks = last.iter().filter(|(r, p)| p[s] >= r.threshold).count();
        ask.push(asks as f64 / last.len().max(1) as f64);
    }
    Ok(Frame::new(
        &STATE_SCORES,
        vec![
            ("sim_state_id", Column::I32((0..n_states as i32).collect())),
            ("p_blind", Column::F64(mean)),
            ("p_blind_se", Column::OptF64(se)),
            ("ask_share", Column::F64(ask)),
            ("weight", Column::F64(w.to_vec())),
        ],
    )?)
}
