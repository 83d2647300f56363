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

/// Rows of the `forest` table, a cell's forest at a time: a fitted forest
/// is many small node vectors, moved into these few columns as soon as its
/// cell is fitted (and `fit` hands them to the table's writer a batch of
/// cells at a time).
#[derive(Default)]
pub struct ForestColumns {
    run: Vec<i32>,
    budget: Vec<i32>,
    tree: Vec<i32>,
    node: Vec<i32>,
    feature: Vec<i32>,
    threshold: Vec<f64>,
    left: Vec<i32>,
    right: Vec<i32>,
    value: Vec<f64>,
}

impl ForestColumns {
    /// Appends cell `key`'s forest, taking it out of `m` (which keeps its
    /// kind and parameters).
    pub fn push(&mut self, key: CellKey, m: &mut Fitted) {
        let forest = std::mem::take(&mut m.forest);
        for (t, tr) in forest.trees.into_iter().enumerate() {
            for (k, nd) in tr.nodes.iter().enumerate() {
                self.run.push(key.run);
                self.budget.push(key.budget);
                self.tree.push(t as i32);
                self.node.push(k as i32);
                self.feature.push(nd.feature);
                self.threshold.push(nd.threshold);
                self.left.push(nd.left);
                self.right.push(nd.right);
                self.value.push(nd.value);
            }
        }
    }

    pub fn frame(self) -> anyhow::Result<Frame> {
        Ok(Frame::new(
            &tables::FOREST,
            vec![
                ("run", Column::I32(self.run)),
                ("budget", Column::I32(self.budget)),
                ("tree", Column::I32(self.tree)),
                ("node", Column::I32(self.node)),
                ("feature", Column::I32(self.feature)),
                ("threshold", Column::F64(self.threshold)),
                ("left", Column::I32(self.left)),
                ("right", Column::I32(self.right)),
                ("value", Column::F64(self.value)),
            ],
        )?)
    }
}

/// A partition's models as their tables hold them, each cell's forest
/// built only when asked for ([`Models::fitted`]): the node table of an al
/// partition holds ten million nodes and more, and as separate trees of
/// every cell at once it would take as much memory again.
pub struct Models {
    n_features: usize,
    origin: String,
    forest: Frame,
    /// Per cell: its kind, its rows of `forest`, its threshold once read.
    cells: BTreeMap<CellKey, (ModelKind, std::ops::Range<usize>, Option<f64>)>,
}

impl Models {
    pub fn keys(&self) -> impl Iterator<Item = &CellKey> {
        self.cells.keys()
    }

    /// The fitted model of cell `key`, its trees checked.
    pub fn fitted(&self, key: CellKey) -> anyhow::Result<Fitted> {
        let (kind, rows, _) = self
            .cells
            .get(&key)
            .with_context(|| format!("{}: no model for {key}", self.origin))?;
        let f = &self.forest;
        let (tree, node) = (f.i32("tree"), f.i32("node"));
        let mut forest = Forest::default();
        for i in rows.clone() {
            let t = tree[i] as usize;
            if tree[i] < 0 || t > forest.trees.len() {
                bail!("{}: forest row {i}: tree {} out of order", self.origin, tree[i]);
            }
            if t == forest.trees.len() {
                forest.trees.push(Tree { nodes: Vec::new() });
            }
            let nodes = &mut forest.trees[t].nodes;
            if node[i] as usize != nodes.len() {
                bail!("{}: forest row {i}: node {} out of order", self.origin, node[i]);
            }
            nodes.push(Node {
                feature: f.i32("feature")[i],
                threshold: f.f64("threshold")[i],
                left: f.i32("left")[i],
                right: f.i32("right")[i],
                value: f.f64("value")[i],
            });
        }
        for (t, tree) in forest.trees.iter_mut().enumerate() {
            *tree = Tree::from_nodes(std::mem::take(&mut tree.nodes), self.n_features)
                .with_context(|| format!("{}: {key} tree {t}", self.origin))?;
        }
        Ok(Fitted {
            forest,
            kind: *kind,
            params: None,
        })
    }

    /// The calibrated model of cell `key` (from [`read_calibrated`]).
    pub fn model(&self, key: CellKey) -> anyhow::Result<Model> {
        let t = self.cells.get(&key).and_then(|c| c.2).with_context(|| {
            format!(
                "{}: no calibrated model for {key}; rerun `blindspots calibrate`",
                self.origin
            )
        })?;
        Ok(self.fitted(key)?.with_threshold(t))
    }
}

/// The fitted (not yet calibrated) models of a partition, by cell, from
/// its `models` and `forest` tables: each cell's forest rows must be
/// contiguous, and belong to a model.
pub fn models_from_frames(
    n_features: usize,
    models: &Frame,
    forest: Frame,
    origin: &str,
) -> anyhow::Result<Models> {
    let mut cells = BTreeMap::new();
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
        cells.insert(key, (kind, 0..0, None));
    }
    let (budget, run) = (forest.i32("budget"), forest.i32("run"));
    let mut i = 0;
    while i < forest.len() {
        let key = CellKey {
            budget: budget[i],
            run: run[i],
        };
        let start = i;
        while i < forest.len() && budget[i] == key.budget && run[i] == key.run {
            i += 1;
        }
        let cell = cells.get_mut(&key).with_context(|| {
            format!(
                "{origin}: forest rows for budget {} run {} without a model",
                key.budget, key.run
            )
        })?;
        if !cell.1.is_empty() {
            bail!(
                "{origin}: forest row {start}: {key} again after other cells' rows; a cell's rows are together"
            );
        }
        cell.1 = start..i;
    }
    Ok(Models {
        n_features,
        origin: origin.to_string(),
        forest,
        cells,
    })
}

pub fn read_models<C: crate::pipeline::PipelineConfig>(
    ctx: &Ctx<'_, C>,
    part: &Partition,
    n_features: usize,
) -> anyhow::Result<Models> {
    let models = ctx.read(&tables::MODELS, part)?;
    let forest = ctx.read(&tables::FOREST, part)?;
    models_from_frames(
        n_features,
        &models,
        forest,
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
) -> anyhow::Result<Models> {
    let mut models = read_models(ctx, part, n_features)?;
    let t = ctx.read(&tables::THRESHOLDS, part)?;
    let origin = ctx.path_of(&tables::THRESHOLDS, part).display().to_string();
    for i in 0..t.len() {
        let key = CellKey {
            budget: t.i32("budget")[i],
            run: t.i32("run")[i],
        };
        match models.cells.get_mut(&key) {
            Some(c) if c.2.is_none() => c.2 = Some(t.f64("threshold")[i]),
            _ => bail!("{origin}: row {i}: a threshold for {key} without a model (or a second one)"),
        }
    }
    if let Some(key) = models.cells.iter().find(|(_, c)| c.2.is_none()).map(|(k, _)| k) {
        bail!("{origin}: no threshold for {key}; rerun `blindspots calibrate`");
    }
    Ok(models)
}
