//! The model store: how fitted models, their forests and their thresholds
//! are written to and read from the `models`, `forest` and `thresholds`
//! tables. Used by `fit` and `calibrate` (which write them) and by
//! `calibrate`, `evaluate` and `predict` (which read them back).

use std::collections::BTreeMap;

use anyhow::{Context, bail};

use super::{CellKey, tables};
use crate::model::{self, Calibration, Criterion, Fitted, Forest, Model, ModelKind, Node, Tree, TreeParams};
use crate::pipeline::{Ctx, Partition};
use crate::table::{Column, Frame};

pub(super) fn kind_name(k: ModelKind) -> &'static str {
    match k {
        ModelKind::Forest => "forest",
        ModelKind::SingleBlindSpot => "single_blind_spot",
        ModelKind::Constant(_) => "constant",
    }
}

/// Columns for configurations, one entry per row.
#[derive(Default)]
pub(super) struct ParamCols {
    criterion: Vec<String>,
    min_samples_split: Vec<i32>,
    max_depth: Vec<i32>,
    min_samples_leaf: Vec<i32>,
    max_leaf_nodes: Vec<i32>,
    n_estimators: Vec<i32>,
}

impl ParamCols {
    /// Appends one configuration; a constant model (`None`) is written as
    /// an empty criterion, zeros and -1 ("none").
    pub(super) fn push(&mut self, p: Option<&TreeParams>) {
        self.criterion.push(match p.map(|p| p.criterion) {
            None => String::new(),
            Some(Criterion::Gini) => "gini".into(),
            Some(Criterion::Entropy) => "entropy".into(),
        });
        let none = -1;
        self.min_samples_split
            .push(p.map_or(0, |p| p.min_samples_split as i32));
        self.max_depth
            .push(p.and_then(|p| p.max_depth).map_or(none, |d| d as i32));
        self.min_samples_leaf
            .push(p.map_or(0, |p| p.min_samples_leaf as i32));
        self.max_leaf_nodes
            .push(p.and_then(|p| p.max_leaf_nodes).map_or(none, |l| l as i32));
        self.n_estimators.push(p.map_or(0, |p| p.n_estimators as i32));
    }
    pub(super) fn columns(self) -> Vec<(&'static str, Column)> {
        vec![
            ("criterion", Column::Str(self.criterion)),
            ("min_samples_split", Column::I32(self.min_samples_split)),
            ("max_depth", Column::I32(self.max_depth)),
            ("min_samples_leaf", Column::I32(self.min_samples_leaf)),
            ("max_leaf_nodes", Column::I32(self.max_leaf_nodes)),
            ("n_estimators", Column::I32(self.n_estimators)),
        ]
    }
}

pub fn models_frame(
    keys: &[CellKey],
    n_rows: &[i32],
    fitted: &[(Fitted, Option<model::SearchResult>)],
) -> anyhow::Result<Frame> {
    let mut params = ParamCols::default();
    for (m, _) in fitted {
        params.push(m.params.as_ref());
    }
    let mut cols = vec![
        ("run", Column::I32(keys.iter().map(|k| k.run).collect())),
        ("budget", Column::I32(keys.iter().map(|k| k.budget).collect())),
        (
            "kind",
            Column::Str(
                fitted
                    .iter()
                    .map(|(m, _)| kind_name(m.kind).to_string())
                    .collect(),
            ),
        ),
        (
            "constant",
            Column::Bool(
                fitted
                    .iter()
                    .map(|(m, _)| m.kind == ModelKind::Constant(true))
                    .collect(),
            ),
        ),
    ];
    cols.extend(params.columns());
    cols.push((
        "cv_f1",
        Column::OptF64(
            fitted
                .iter()
                .map(|(_, s)| s.as_ref().and_then(|s| s.mean_scores[s.best]))
                .collect(),
        ),
    ));
    cols.push(("n_rows", Column::I32(n_rows.to_vec())));
    Ok(Frame::new(&tables::MODELS, cols)?)
}

pub fn forest_frame(
    keys: &[CellKey],
    fitted: &[(Fitted, Option<model::SearchResult>)],
) -> anyhow::Result<Frame> {
    // Columns sized exactly (the al partitions hold ten million nodes and
    // more), filled in one pass.
    let n: usize = fitted
        .iter()
        .flat_map(|(m, _)| &m.forest.trees)
        .map(|t| t.nodes.len())
        .sum();
    let i32s = || Vec::<i32>::with_capacity(n);
    let (mut run, mut budget, mut tree, mut node) = (i32s(), i32s(), i32s(), i32s());
    let (mut feature, mut left, mut right) = (i32s(), i32s(), i32s());
    let (mut threshold, mut value) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for (key, (m, _)) in keys.iter().zip(fitted) {
        for (t, tr) in m.forest.trees.iter().enumerate() {
            for (k, nd) in tr.nodes.iter().enumerate() {
                run.push(key.run);
                budget.push(key.budget);
                tree.push(t as i32);
                node.push(k as i32);
                feature.push(nd.feature);
                threshold.push(nd.threshold);
                left.push(nd.left);
                right.push(nd.right);
                value.push(nd.value);
            }
        }
    }
    Ok(Frame::new(
        &tables::FOREST,
        vec![
            ("run", Column::I32(run)),
            ("budget", Column::I32(budget)),
            ("tree", Column::I32(tree)),
            ("node", Column::I32(node)),
            ("feature", Column::I32(feature)),
            ("threshold", Column::F64(threshold)),
            ("left", Column::I32(left)),
            ("right", Column::I32(right)),
            ("value", Column::F64(value)),
        ],
    )?)
}

/// The fitted (not yet calibrated) models of a partition, by cell, from
/// its `models` and `forest` tables.
pub fn models_from_frames(
    n_features: usize,
    models: &Frame,
    forest: &Frame,
    origin: &str,
) -> anyhow::Result<BTreeMap<CellKey, Fitted>> {
    let mut out: BTreeMap<CellKey, Fitted> = BTreeMap::new();
    for i in 0..models.len() {
        let kind = match models.str("kind")[i].as_str() {
            "forest" => ModelKind::Forest,
            "single_blind_spot" => ModelKind::SingleBlindSpot,
            "constant" => ModelKind::Constant(models.bool("constant")[i]),
            other => bail!(
                "{origin}: row {i}: column `kind` is `{other}`; expected forest, single_blind_spot or constant"
            ),
        };
        let key = CellKey {
            budget: models.i32("budget")[i],
            run: models.i32("run")[i],
        };
        out.insert(
            key,
            Fitted {
                forest: Forest::default(),
                kind,
                params: None,
            },
        );
    }
    let (budget, run, tree, node) = (
        forest.i32("budget"),
        forest.i32("run"),
        forest.i32("tree"),
        forest.i32("node"),
    );
    for i in 0..forest.len() {
        let key = CellKey {
            budget: budget[i],
            run: run[i],
        };
        let m = out.get_mut(&key).with_context(|| {
            format!(
                "{origin}: forest rows for budget {} run {} without a model",
                key.budget, key.run
            )
        })?;
        let t = tree[i] as usize;
        if tree[i] < 0 || t > m.forest.trees.len() {
            bail!("{origin}: forest row {i}: tree {} out of order", tree[i]);
        }
        if t == m.forest.trees.len() {
            m.forest.trees.push(Tree { nodes: Vec::new() });
        }
        let nodes = &mut m.forest.trees[t].nodes;
        if node[i] as usize != nodes.len() {
            bail!("{origin}: forest row {i}: node {} out of order", node[i]);
        }
        nodes.push(Node {
            feature: forest.i32("feature")[i],
            threshold: forest.f64("threshold")[i],
            left: forest.i32("left")[i],
            right: forest.i32("right")[i],
            value: forest.f64("value")[i],
        });
    }
    for (key, m) in out.iter_mut() {
        for (t, tree) in m.forest.trees.iter_mut().enumerate() {
            *tree = Tree::from_nodes(std::mem::take(&mut tree.nodes), n_features)
                .with_context(|| format!("{origin}: {key} tree {t}"))?;
        }
    }
    Ok(out)
}

pub fn read_models<C: crate::pipeline::PipelineConfig>(
    ctx: &Ctx<'_, C>,
    part: &Partition,
    n_features: usize,
) -> anyhow::Result<BTreeMap<CellKey, Fitted>> {
    let models = ctx.read(&tables::MODELS, part)?;
    let forest = ctx.read(&tables::FOREST, part)?;
    models_from_frames(
        n_features,
        &models,
        &forest,
        &ctx.path_of(&tables::FOREST, part).display().to_string(),
    )
}

/// The `thresholds` table: one row per cell, its calibration.
pub fn thresholds_frame(keys: &[CellKey], cals: &[Calibration]) -> anyhow::Result<Frame> {
    let opt = |v: f64| (!v.is_nan()).then_some(v);
    Ok(Frame::new(
        &tables::THRESHOLDS,
        vec![
            ("run", Column::I32(keys.iter().map(|k| k.run).collect())),
            ("budget", Column::I32(keys.iter().map(|k| k.budget).collect())),
            (
                "threshold",
                Column::F64(cals.iter().map(|c| c.threshold).collect()),
            ),
            (
                "prior",
                Column::OptF64(cals.iter().map(|c| opt(c.prior)).collect()),
            ),
            (
                "predicted_rate",
                Column::OptF64(cals.iter().map(|c| opt(c.predicted_rate)).collect()),
            ),
            (
                "n_holdout",
                Column::I32(cals.iter().map(|c| c.n_holdout as i32).collect()),
            ),
        ],
    )?)
}

/// The calibrated models of a partition: `read_models`, each with its
/// threshold from `thresholds` (one per model, no other).
pub fn read_calibrated<C: crate::pipeline::PipelineConfig>(
    ctx: &Ctx<'_, C>,
    part: &Partition,
    n_features: usize,
) -> anyhow::Result<BTreeMap<CellKey, Model>> {
    let mut fitted = read_models(ctx, part, n_features)?;
    let t = ctx.read(&tables::THRESHOLDS, part)?;
    let origin = ctx.path_of(&tables::THRESHOLDS, part).display().to_string();
    let mut out = BTreeMap::new();
    for i in 0..t.len() {
        let key = CellKey {
            budget: t.i32("budget")[i],
            run: t.i32("run")[i],
        };
        let m = fitted.remove(&key).with_context(|| {
            format!("{origin}: row {i}: a threshold for {key} without a model (or a second one)")
        })?;
        out.insert(key, m.with_threshold(t.f64("threshold")[i]));
    }
    if let Some(key) = fitted.keys().next() {
        bail!("{origin}: no threshold for {key}; rerun `blindspots calibrate`");
    }
    Ok(out)
}
