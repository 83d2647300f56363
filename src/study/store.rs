//! The model store: how fitted models, their forests and their thresholds
//! are written to and read from the `models`, `forest` and `thresholds`
//! tables. Used by `fit` and `calibrate` (which write them) and by
//! `calibrate`, `evaluate` and `predict` (which read them back).

use std::collections::BTreeMap;
use std::path::PathBuf;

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

/// A partition's models as their tables hold them. The forests are read
/// from the `forest` table a batch of cells at a time, in the table's
/// order ([`Models::each`]): the node table of an al partition holds ten
/// million nodes and more, and neither it nor its trees are ever whole in
/// memory.
pub struct Models {
    n_features: usize,
    /// The `forest` table's file, and its name in errors.
    forest: PathBuf,
    origin: String,
    /// The cells in the `models` table's order (which is the `forest`
    /// table's): key, kind, threshold once read.
    order: Vec<(CellKey, ModelKind, Option<f64>)>,
    /// Each cell's training rows (`n_rows`), which batch the cells.
    rows: Vec<u64>,
    /// Where each cell is in `order`.
    index: BTreeMap<CellKey, usize>,
}

impl Models {
    /// The cells' keys, in key order.
    pub fn keys(&self) -> impl Iterator<Item = &CellKey> {
        self.index.keys()
    }

    /// Every cell's fitted model, its trees checked, a batch at a time in
    /// the tables' order (`costs::batches` of the cells' training rows, at
    /// most `batch` cells), handed to `f`.
    pub fn each(
        &self,
        batch: usize,
        mut f: impl FnMut(Vec<(CellKey, Fitted)>) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        let mut rows = ForestRows::open(&self.forest, &self.origin)?;
        let threads = rayon::current_num_threads();
        let batches = super::costs::batches(&self.rows, threads)
            .into_iter()
            .flat_map(|r| {
                // At most `batch` cells.
                let b = batch.max(1);
                (r.start..r.end).step_by(b).map(move |s| s..(s + b).min(r.end))
            });
        for range in batches {
            let cells = &self.order[range];
            let mut out = Vec::with_capacity(cells.len());
            for &(key, kind, _) in cells {
                out.push((key, self.cell(&mut rows, key, kind)?));
            }
            f(out)?;
        }
        rows.finish()
    }

    /// [`Models::each`] of the calibrated models (from [`read_calibrated`]).
    pub fn each_calibrated(
        &self,
        batch: usize,
        mut f: impl FnMut(Vec<(CellKey, Model)>) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        self.each(batch, |cells| {
            let models = cells
                .into_iter()
                .map(|(key, m)| {
                    let t = self.order[self.index[&key]].2.with_context(|| {
                        format!(
                            "{}: no calibrated model for {key}; rerun `blindspots calibrate`",
                            self.origin
                        )
                    })?;
                    Ok((key, m.with_threshold(t)))
                })
                .collect::<anyhow::Result<_>>()?;
            f(models)
        })
    }

    /// `f` of every calibrated model, by cell: a batch of cells at a time
    /// ([`Models::each_calibrated`]), each batch's cells at once.
    pub fn map_calibrated<T: Send>(
        &self,
        f: impl Fn(&CellKey, &Model) -> T + Sync,
    ) -> anyhow::Result<BTreeMap<CellKey, T>> {
        use rayon::prelude::*;
        let mut by_key = BTreeMap::new();
        self.each_calibrated(super::costs::BATCH_CELLS, |batch| {
            let done: Vec<(CellKey, T)> = batch
                .into_par_iter()
                .map(|(key, m)| {
                    let t = f(&key, &m);
                    (key, t)
                })
                .collect();
            by_key.extend(done);
            Ok(())
        })?;
        Ok(by_key)
    }

    /// The fitted model of cell `key` alone (the table is read up to it).
    pub fn fitted(&self, key: CellKey) -> anyhow::Result<Fitted> {
        let at = *self
            .index
            .get(&key)
            .with_context(|| format!("{}: no model for {key}", self.origin))?;
        let mut rows = ForestRows::open(&self.forest, &self.origin)?;
        for &(k, kind, _) in &self.order[..=at] {
            let fitted = self.cell(&mut rows, k, kind)?;
            if k == key {
                return Ok(fitted);
            }
        }
        unreachable!("`at` indexes `order`")
    }

    /// Cell `key`'s model, its trees the next rows of `rows`.
    fn cell(&self, rows: &mut ForestRows, key: CellKey, kind: ModelKind) -> anyhow::Result<Fitted> {
        let forest = rows.forest(key, self.n_features)?;
        if forest.trees.is_empty() && !matches!(kind, ModelKind::Constant(_)) {
            bail!(
                "{}: no trees for {key}, a model with a forest ({})",
                self.origin,
                rows.next_row()?
            );
        }
        Ok(Fitted {
            forest,
            kind,
            params: None,
        })
    }
}

/// The `forest` table's rows in order, taken a cell at a time.
struct ForestRows {
    reader: crate::table::TableReader,
    origin: String,
    /// The batch being taken from, where in it, and its first row's index
    /// in the table.
    frame: Option<Frame>,
    at: usize,
    start: usize,
}

impl ForestRows {
    fn open(path: &std::path::Path, origin: &str) -> anyhow::Result<ForestRows> {
        Ok(ForestRows {
            reader: crate::table::TableReader::open(path, &tables::FOREST, None)?,
            origin: origin.to_string(),
            frame: None,
            at: 0,
            start: 0,
        })
    }

    /// Whether there is a next row, reading the next batch when the last
    /// is used up.
    fn ensure(&mut self) -> anyhow::Result<bool> {
        while self.frame.as_ref().is_none_or(|f| self.at >= f.len()) {
            if let Some(f) = self.frame.take() {
                self.start += f.len();
                self.at = 0;
            }
            match self.reader.next() {
                Some(f) => self.frame = Some(f?),
                None => return Ok(false),
            }
        }
        Ok(true)
    }

    /// Cell `key`'s trees: the rows from here on that are its, which must
    /// come tree by tree and node by node.
    fn forest(&mut self, key: CellKey, n_features: usize) -> anyhow::Result<Forest> {
        let mut forest = Forest::default();
        while self.ensure()? {
            let f = self.frame.as_ref().expect("ensured");
            // The batch's columns once, not by name per row.
            let (budget, run, tree, node) = (f.i32("budget"), f.i32("run"), f.i32("tree"), f.i32("node"));
            let (feature, threshold, left, right, value) = (
                f.i32("feature"),
                f.f64("threshold"),
                f.i32("left"),
                f.i32("right"),
                f.f64("value"),
            );
            let mut at = self.at;
            while at < f.len() && budget[at] == key.budget && run[at] == key.run {
                let row = self.start + at;
                let t = tree[at] as usize;
                if tree[at] < 0 || t > forest.trees.len() {
                    bail!(
                        "{}: forest row {row}: tree {} out of order",
                        self.origin,
                        tree[at]
                    );
                }
                if t == forest.trees.len() {
                    forest.trees.push(Tree { nodes: Vec::new() });
                }
                let nodes = &mut forest.trees[t].nodes;
                if node[at] as usize != nodes.len() {
                    bail!(
                        "{}: forest row {row}: node {} out of order",
                        self.origin,
                        node[at]
                    );
                }
                nodes.push(Node {
                    feature: feature[at],
                    threshold: threshold[at],
                    left: left[at],
                    right: right[at],
                    value: value[at],
                });
                at += 1;
            }
            let ended = at < f.len();
            self.at = at;
            if ended {
                // The next row is another cell's.
                break;
            }
        }
        for (t, tree) in forest.trees.iter_mut().enumerate() {
            *tree = Tree::from_nodes(std::mem::take(&mut tree.nodes), n_features)
                .with_context(|| format!("{}: {key} tree {t}", self.origin))?;
        }
        Ok(forest)
    }

    /// What the next row is, for errors.
    fn next_row(&mut self) -> anyhow::Result<String> {
        Ok(if self.ensure()? {
            let (f, at) = (self.frame.as_ref().expect("ensured"), self.at);
            format!(
                "forest row {} is budget {} run {}: rows must come in the models table's order",
                self.start + at,
                f.i32("budget")[at],
                f.i32("run")[at]
            )
        } else {
            "the forest table ends before them".into()
        })
    }

    /// Every row was some cell's: rows left over belong to no model, or
    /// came out of the models table's order.
    fn finish(mut self) -> anyhow::Result<()> {
        if self.ensure()? {
            let (f, at) = (self.frame.as_ref().expect("ensured"), self.at);
            bail!(
                "{}: forest row {}: budget {} run {} has no model here (forest rows must come in the models table's order, a cell's together)",
                self.origin,
                self.start + at,
                f.i32("budget")[at],
                f.i32("run")[at]
            );
        }
        Ok(())
    }
}

/// The fitted (not yet calibrated) models of a partition, by cell, from
/// its `models` table and its `forest` table's file (read later, a batch
/// of cells at a time).
pub fn models_from(
    n_features: usize,
    models: &Frame,
    forest: PathBuf,
    origin: &str,
) -> anyhow::Result<Models> {
    let mut order = Vec::with_capacity(models.len());
    let mut cell_rows = Vec::with_capacity(models.len());
    let mut index = BTreeMap::new();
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
        if index.insert(key, order.len()).is_some() {
            bail!("{origin}: models row {i}: a second model for {key}");
        }
        order.push((key, kind, None));
        cell_rows.push(u64::try_from(models.i32("n_rows")[i]).unwrap_or(0));
    }
    Ok(Models {
        n_features,
        forest,
        origin: origin.to_string(),
        order,
        rows: cell_rows,
        index,
    })
}

pub fn read_models<C: crate::pipeline::PipelineConfig>(
    ctx: &Ctx<'_, C>,
    part: &Partition,
    n_features: usize,
) -> anyhow::Result<Models> {
    let models = ctx.read(&tables::MODELS, part)?;
    models_from(
        n_features,
        &models,
        ctx.input_path(&tables::FOREST, part)?,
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
        match models.index.get(&key).map(|&at| &mut models.order[at].2) {
            Some(_) if t.f64("threshold")[i].is_nan() => {
                bail!(
                    "{origin}: row {i}: the threshold for {key} is NaN; expected a probability (or inf: flag nothing); rerun `blindspots calibrate`"
                )
            }
            Some(c) if c.is_none() => *c = Some(t.f64("threshold")[i]),
            _ => bail!("{origin}: row {i}: a threshold for {key} without a model (or a second one)"),
        }
    }
    if let Some((key, ..)) = models.order.iter().find(|c| c.2.is_none()) {
        bail!("{origin}: no threshold for {key}; rerun `blindspots calibrate`");
    }
    Ok(models)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::table::{self, Column};

    /// A `models` table of `cells` (all forests) and a `forest` file of
    /// one-leaf trees, its rows for the cells in `rows`' order.
    fn tables_of(cells: &[(i32, i32)], rows: &[(i32, i32, i32)], dir: &std::path::Path) -> Models {
        let n = cells.len();
        let mut params = ParamCols::default();
        for _ in 0..n {
            params.push(Some(&crate::model::TreeParams::DEFAULT));
        }
        let mut cols = vec![
            ("run", Column::I32(cells.iter().map(|c| c.1).collect())),
            ("budget", Column::I32(cells.iter().map(|c| c.0).collect())),
            ("kind", Column::Str(vec!["forest".into(); n])),
            ("constant", Column::Bool(vec![false; n])),
        ];
        cols.extend(params.columns());
        cols.push(("cv_f1", Column::OptF64(vec![None; n])));
        cols.push(("n_rows", Column::I32(vec![1; n])));
        let models = Frame::new(&tables::MODELS, cols).unwrap();
        let r = rows.len();
        let forest = Frame::new(
            &tables::FOREST,
            vec![
                ("run", Column::I32(rows.iter().map(|x| x.1).collect())),
                ("budget", Column::I32(rows.iter().map(|x| x.0).collect())),
                ("tree", Column::I32(rows.iter().map(|x| x.2).collect())),
                ("node", Column::I32(vec![0; r])),
                ("feature", Column::I32(vec![-1; r])),
                ("threshold", Column::F64(vec![0.0; r])),
                ("left", Column::I32(vec![-1; r])),
                ("right", Column::I32(vec![-1; r])),
                ("value", Column::F64((0..r).map(|i| i as f64 / 10.0).collect())),
            ],
        )
        .unwrap();
        std::fs::create_dir_all(dir).unwrap();
        let path = dir.join("forest.parquet");
        std::fs::write(&path, table::encode(&forest)).unwrap();
        models_from(2, &models, path, "forest.parquet").unwrap()
    }

    #[test]
    fn forests_are_read_a_batch_of_cells_at_a_time_in_table_order() {
        let dir = std::env::temp_dir().join(format!("blindspots-store-{}", std::process::id()));
        let cells = [(250, 0), (250, 1), (500, 0)];
        let m = tables_of(
            &cells,
            &[(250, 0, 0), (250, 0, 1), (250, 1, 0), (500, 0, 0)],
            &dir,
        );
        let mut seen = Vec::new();
        m.each(2, |batch| {
            seen.push(
                batch
                    .iter()
                    .map(|(k, f)| (k.budget, k.run, f.forest.trees.len()))
                    .collect::<Vec<_>>(),
            );
            Ok(())
        })
        .unwrap();
        assert_eq!(seen, [vec![(250, 0, 2), (250, 1, 1)], vec![(500, 0, 1)]]);
        // One cell alone, read up to it.
        let f = m.fitted(CellKey { budget: 250, run: 1 }).unwrap();
        assert_eq!(f.forest.predict_proba(&[0.0, 0.0]), 0.2);
        // A cell's rows apart from each other, or rows of no model, are
        // refused naming the row.
        let m = tables_of(
            &cells,
            &[(250, 0, 0), (250, 1, 0), (250, 0, 1), (500, 0, 0)],
            &dir,
        );
        let e = m.each(8, |_| Ok(())).unwrap_err().to_string();
        assert!(
            e.contains(
                "no trees for budget 500 run 0, a model with a forest (forest row 2 is budget 250 run 0"
            ),
            "{e}"
        );
        let m = tables_of(&cells[..2], &[(250, 0, 0), (250, 1, 0), (500, 0, 0)], &dir);
        let e = m.each(8, |_| Ok(())).unwrap_err().to_string();
        assert!(
            e.contains("forest row 2: budget 500 run 0 has no model here"),
            "{e}"
        );
        // A forest model without trees is refused.
        let m = tables_of(&cells, &[(250, 0, 0), (500, 0, 0)], &dir);
        let e = m.each(8, |_| Ok(())).unwrap_err().to_string();
        assert!(e.contains("no trees for budget 250 run 1"), "{e}");
        let m = tables_of(&cells, &[(250, 0, 0), (250, 1, 0)], &dir);
        let e = m.each(8, |_| Ok(())).unwrap_err().to_string();
        assert!(
            e.contains(
                "no trees for budget 500 run 0, a model with a forest (the forest table ends before them)"
            ),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
