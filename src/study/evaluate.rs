//! Stage `evaluate`: every calibrated model against the ground truth (docs/METHOD.md
//! §7): visit-weighted metrics on seen, unseen and all simulator states, and
//! oracle-in-the-loop episodes for the ds models with the always-query and
//! never-query baselines. The metrics and OIL code is `crate::evaluate`.

use super::domains::{DomainName, spec_for};
use super::model::read_visit_weights;
use super::store::read_calibrated;
use super::{CellKey, Method, StudyConfig, oracle, tables};
use crate::domain::Domain;
use crate::evaluate::{self as ev, Agent};
use crate::model::Model;
use crate::pipeline::{Ctx, Outputs, Partition, Read, Stage};
use crate::table::{Column, Frame, TableSpec};

pub struct Evaluate;

const AGENTS: [Agent; 3] = [Agent::Model, Agent::Always, Agent::Never];

fn agent_name(a: Agent) -> &'static str {
    match a {
        Agent::Model => "model",
        Agent::Always => "always",
        Agent::Never => "never",
    }
}

impl Stage<StudyConfig> for Evaluate {
    fn name(&self) -> &'static str {
        "evaluate"
    }
    fn about(&self) -> &'static str {
        "Score every model on seen, unseen and all states, and run oracle-in-the-loop episodes"
    }
    fn parallel_inside(&self) -> bool {
        true
    }
    fn memory(&self, cfg: &StudyConfig, _: &Partition) -> u64 {
        super::costs::EVALUATE.memory(cfg)
    }
    fn work(&self, cfg: &StudyConfig, _: &Partition) -> u64 {
        super::costs::EVALUATE.work(cfg)
    }
    fn version(&self) -> u32 {
        // 2: metrics gained n_flagged.
        // 3: a row goes left when `x <= threshold` (fit's v7).
        3
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &["domain", "oracle", "type", "method"]
    }
    fn reads(&self) -> Vec<Read<StudyConfig>> {
        let mut v: Vec<Read<StudyConfig>> = [
            &tables::LABELS,
            &tables::MODELS,
            &tables::FOREST,
            &tables::THRESHOLDS,
        ]
        .map(Read::same)
        .into();
        v.push(Read::keys(&tables::VISITS, &["domain"]));
        v.extend(oracle::oracle_reads());
        v
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&tables::METRICS, &tables::OIL]
    }
    fn partitions(&self, cfg: &StudyConfig) -> Vec<Partition> {
        super::aggregate::Aggregate.partitions(cfg)
    }
    fn settings(&self, cfg: &StudyConfig, part: &Partition) -> serde_json::Value {
        match part.get("method").parse::<Method>().ok() {
            Some(Method::Ds) => serde_json::json!({
                "oil_episodes": cfg.evaluate.oil_episodes.0,
                "max_steps": cfg.evaluate.max_steps.0,
            }),
            _ => serde_json::json!({}),
        }
    }
    fn run(&self, ctx: &Ctx<'_, StudyConfig>) -> anyhow::Result<Outputs> {
        let d = ctx.partition.get("domain").parse::<DomainName>()?;
        crate::with_domain!(d, |source, target| evaluate(ctx, &source, &target)).map(Outputs::from)
    }
}

struct CellEval {
    metrics: Vec<ev::SubsetScore>,
    oil: Vec<(Agent, ev::OilResult)>,
}

fn evaluate<D: Domain>(ctx: &Ctx<'_, StudyConfig>, source: &D, target: &D) -> anyhow::Result<Vec<Frame>> {
    let part = ctx.partition;
    let models = read_calibrated(ctx, part, source.component_names().len())?;
    let visits = read_visit_weights(ctx, source)?;
    let o = oracle::load(ctx, source, target, part.get("oracle"))?;
    let labels = ctx.read_columns(
        spec_for(&tables::LABELS, source),
        part,
        Some(&["run", "budget", "sim_state_id"]),
    )?;
    // Seen states per cell: those present in the cell's training rows.
    let n_sim = source.n_states();
    let mut seen: std::collections::BTreeMap<CellKey, Vec<bool>> = Default::default();
    for ((&b, &r), &s) in labels
        .i32("budget")
        .iter()
        .zip(labels.i32("run"))
        .zip(labels.i32("sim_state_id"))
    {
        let v = seen
            .entry(CellKey { budget: b, run: r })
            .or_insert_with(|| vec![false; n_sim]);
        if let Some(x) = v.get_mut(s as usize) {
            *x = true;
        }
    }
    let with_oil = part.get("method").parse::<Method>().ok() == Some(Method::Ds);
    let (episodes, max_steps) = (
        ctx.cfg.evaluate.oil_episodes.0,
        ctx.cfg.evaluate.max_steps.0 as usize,
    );
    // Every state's components, row-major, predicted together per cell.
    let n_features = source.component_names().len();
    let features: Vec<f64> = (0..n_sim)
        .flat_map(|s| source.state(s).iter().map(|&c| f64::from(c)).collect::<Vec<_>>())
        .collect();
    let keys: Vec<CellKey> = models.keys().copied().collect();
    let seed = ctx.seed();
    let evaluate_cell = |key: &CellKey, m: &Model| -> CellEval {
        let p: Vec<f64> = m.predict_many(&features, n_features);
        let pred: Vec<bool> = p.iter().map(|&p| p >= m.threshold).collect();
        let none = vec![false; n_sim];
        let seen_cell = seen.get(key).unwrap_or(&none);
        let metrics = ev::subset_scores(&p, &pred, &o.sim_blind, &visits, seen_cell);
        let oil = if with_oil {
            AGENTS
                .iter()
                .map(|&a| {
                    // The same seed for every agent: all three play the
                    // same episodes.
                    let mut rng = seed.with_u64(key.budget as u64).with_u64(key.run as u64).rng();
                    let r = ev::oil_agent(
                        target,
                        &o.projection,
                        &o.pi_sim,
                        &o.pi_real,
                        a,
                        &pred,
                        episodes,
                        max_steps,
                        &mut rng,
                    );
                    (a, r)
                })
                .collect()
        } else {
            Vec::new()
        };
        CellEval { metrics, oil }
    };
    // The tables in key order.
    let mut by_key = models.map_calibrated(evaluate_cell)?;
    let cells: Vec<CellEval> = keys
        .iter()
        .map(|k| by_key.remove(k).expect("every model was evaluated"))
        .collect();

    let rows = || {
        keys.iter()
            .zip(&cells)
            .flat_map(|(k, c)| c.metrics.iter().map(move |m| (k, m)))
    };
    let opt =
        |f: fn(&ev::Metrics) -> Option<f64>| Column::OptF64(rows().map(|(_, s)| f(&s.metrics)).collect());
    let metrics = Frame::new(
        &tables::METRICS,
        vec![
            ("run", Column::I32(rows().map(|(k, _)| k.run).collect())),
            ("budget", Column::I32(rows().map(|(k, _)| k.budget).collect())),
            (
                "subset",
                Column::Str(rows().map(|(_, s)| s.subset.name().to_string()).collect()),
            ),
            ("f1", opt(|m| m.f1)),
            ("precision", opt(|m| m.precision)),
            ("recall", opt(|m| m.recall)),
            ("accuracy", opt(|m| m.accuracy)),
            ("average_precision", opt(|m| m.average_precision)),
            ("mse", opt(|m| m.mse)),
            (
                "n_states",
                Column::I32(rows().map(|(_, s)| s.n_states as i32).collect()),
            ),
            (
                "n_flagged",
                Column::I32(rows().map(|(_, s)| s.n_flagged as i32).collect()),
            ),
            ("weight", Column::F64(rows().map(|(_, s)| s.weight).collect())),
        ],
    )?;
    let oil_rows = || {
        keys.iter()
            .zip(&cells)
            .flat_map(|(k, c)| c.oil.iter().map(move |o| (k, o)))
    };
    let oil = Frame::new(
        &tables::OIL,
        vec![
            ("run", Column::I32(oil_rows().map(|(k, _)| k.run).collect())),
            ("budget", Column::I32(oil_rows().map(|(k, _)| k.budget).collect())),
            (
                "agent",
                Column::Str(oil_rows().map(|(_, (a, _))| agent_name(*a).to_string()).collect()),
            ),
            (
                "reward",
                Column::F64(oil_rows().map(|(_, (_, r))| r.mean_reward).collect()),
            ),
            (
                "query_rate",
                Column::F64(oil_rows().map(|(_, (_, r))| r.query_rate).collect()),
            ),
            (
                "episodes",
                Column::I32(oil_rows().map(|(_, (_, r))| r.episodes as i32).collect()),
            ),
            (
                "steps",
                Column::I64(oil_rows().map(|(_, (_, r))| r.steps as i64).collect()),
            ),
        ],
    )?;
    Ok(vec![metrics, oil])
}
