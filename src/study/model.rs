//! Stages `oversample`, `fit` and `calibrate`: the blind-spot model of every
//! (run, budget) cell (docs/METHOD.md §6), per domain × oracle × type × method.
//!
//! `oversample` assigns each training row its roles (CV fold, calibration
//! hold-out) and multiplicities; `fit` runs the randomised search on those
//! folds and fits the best configuration, writing forests as node tables;
//! `calibrate` chooses the threshold on the hold-out. The learning itself is
//! `crate::model`; this file moves cells between it and the tables.

use std::collections::BTreeMap;

use anyhow::{Context, bail};
use rayon::prelude::*;

use super::aggregate::group_cells;
use super::domains::{DomainName, spec_for};
use super::store::{self, ParamCols, read_models};
use super::{CellKey, ModelConfig, StudyConfig, tables};
use crate::domain::Domain;
use crate::model::{self, Fitted, FoldWeights, Prepared, Rows};
use crate::pipeline::{Ctx, Outputs, Partition, PipelineConfig, Read, Stage};
use crate::table::{Column, Frame, Table, TableSpec, TableWriter};

/// What the model stages need of a study: its model settings and
/// partitions, and its states' features and visit weights. The paper's
/// study takes them from its domains; the feedback study (`crate::byo`)
/// from the user's states table.
pub trait ModelStudy: PipelineConfig + Sized + 'static {
    /// The keys of the model stages' partitions (those of `aggregate`).
    const KEYS: &'static [&'static str];
    fn model(&self) -> &ModelConfig;
    /// The partitions of `aggregate`, which the model stages share.
    fn model_partitions(&self) -> Vec<Partition>;
    /// The size of partition `part`, for the cost estimates.
    fn partition_size(&self, part: &Partition) -> super::costs::Size;
    /// The tables the states' features are read from (beyond `labels`).
    fn space_reads() -> Vec<Read<Self>>;
    /// The tables `fit` reads the visit weights from, beyond `space_reads`.
    fn visit_reads() -> Vec<Read<Self>>;
    /// The states of a partition's labels: their number and features.
    fn space(ctx: &Ctx<'_, Self>) -> anyhow::Result<Space>;
    /// Visit weight per state.
    fn visit_weights(ctx: &Ctx<'_, Self>, space: &Space) -> anyhow::Result<Vec<f64>>;
}

/// The states a partition's labels refer to by `sim_state_id`: their
/// features, state-major.
pub struct Space {
    /// What the states are, for errors ("catcher", "the states table").
    pub name: String,
    pub n_states: usize,
    pub n_features: usize,
    /// `x[s * n_features + f]`: feature `f` of state `s`.
    pub x: Vec<f64>,
    /// The concrete `labels` schema (the paper's carries the components).
    pub labels: &'static TableSpec,
}

impl Space {
    /// A domain's simulator states, their components as features.
    pub fn of_domain<D: Domain>(d: &D) -> Space {
        let n = d.component_names().len();
        let mut x = Vec::with_capacity(d.n_states() * n);
        for s in 0..d.n_states() {
            x.extend(d.state(s).iter().map(|&v| f64::from(v)));
        }
        Space {
            name: format!("{} state", d.name()),
            n_states: d.n_states(),
            n_features: n,
            x,
            labels: spec_for(&tables::LABELS, d),
        }
    }

    pub fn features(&self, s: usize) -> &[f64] {
        &self.x[s * self.n_features..(s + 1) * self.n_features]
    }
}

impl ModelStudy for StudyConfig {
    const KEYS: &'static [&'static str] = &["domain", "oracle", "type", "method"];
    fn model(&self) -> &ModelConfig {
        &self.model
    }
    fn model_partitions(&self) -> Vec<Partition> {
        super::aggregate::Aggregate.partitions(self)
    }
    fn partition_size(&self, _: &Partition) -> super::costs::Size {
        super::costs::partition_size(self)
    }
    fn space_reads() -> Vec<Read<Self>> {
        Vec::new()
    }
    fn visit_reads() -> Vec<Read<Self>> {
        vec![Read::keys(&tables::VISITS, &["domain"])]
    }
    fn space(ctx: &Ctx<'_, Self>) -> anyhow::Result<Space> {
        let d = ctx.partition.get("domain").parse::<DomainName>()?;
        Ok(crate::with_domain!(d, |source, _target| Space::of_domain(
            &source
        )))
    }
    fn visit_weights(ctx: &Ctx<'_, Self>, _: &Space) -> anyhow::Result<Vec<f64>> {
        let d = ctx.partition.get("domain").parse::<DomainName>()?;
        crate::with_domain!(d, |source, _target| read_visit_weights(ctx, &source))
    }
}

/// One (budget, run) cell's training rows: one per `labels` row, its al
/// copies pooled (`copies`).
pub struct Cell {
    pub key: CellKey,
    pub rows: Rows,
    /// Per row, the identical copies it stands for.
    pub copies: Vec<u32>,
}

impl Cell {
    /// The rows with every copy its own row (what `prepare` draws roles
    /// for: copies of one row may land in different folds).
    fn expanded(&self) -> Rows {
        let mut rows = Rows {
            n_features: self.rows.n_features,
            ..Rows::default()
        };
        for (i, &c) in self.copies.iter().enumerate() {
            for _ in 0..c {
                rows.x.extend_from_slice(self.rows.row(i));
                rows.y.push(self.rows.y[i]);
                rows.w.push(self.rows.w[i]);
                rows.state.push(self.rows.state[i]);
            }
        }
        rows
    }
}

/// The cells of a `labels` frame, in table order, each row's features
/// those of its state in `space`.
fn cells_from_labels(space: &Space, labels: &Frame, origin: &str) -> anyhow::Result<Vec<Cell>> {
    let (state, label, weight, copies) = (
        labels.i32("sim_state_id"),
        labels.i32("label"),
        labels.f64("weight"),
        labels.i32("copies"),
    );
    let (order, groups) = group_cells(labels.i32("budget"), labels.i32("run"));
    let mut cells = Vec::with_capacity(order.len());
    for (key, idx) in order.into_iter().zip(groups) {
        let mut rows = Rows {
            n_features: space.n_features,
            ..Rows::default()
        };
        let mut n_copies = Vec::with_capacity(idx.len());
        for &i in &idx {
            let i = i as usize;
            if state[i] < 0 || state[i] as usize >= space.n_states {
                bail!(
                    "{origin}: row {i}: sim_state_id {} is not a {}",
                    state[i],
                    space.name
                );
            }
            if !(weight[i] > 0.0 && weight[i].is_finite()) || copies[i] < 1 {
                bail!(
                    "{origin}: row {i}: weight {} and copies {}: expected weight > 0 and copies >= 1",
                    weight[i],
                    copies[i]
                );
            }
            rows.x.extend_from_slice(space.features(state[i] as usize));
            rows.y.push(label[i] == 1);
            rows.w.push(weight[i]);
            rows.state.push(state[i] as u32);
            n_copies.push(copies[i] as u32);
        }
        cells.push(Cell {
            key,
            rows,
            copies: n_copies,
        });
    }
    Ok(cells)
}

/// The `labels` columns the model stages read (not the components, which
/// `Space` holds once per state).
const LABELS_READ: [&str; 6] = ["run", "budget", "sim_state_id", "label", "weight", "copies"];

fn read_cells<C: ModelStudy>(ctx: &Ctx<'_, C>, space: &Space) -> anyhow::Result<Vec<Cell>> {
    let f = ctx.read_columns(space.labels, ctx.partition, Some(&LABELS_READ))?;
    cells_from_labels(
        space,
        &f,
        &ctx.path_of(space.labels, ctx.partition).display().to_string(),
    )
}

fn cell_seed<C: ModelStudy>(ctx: &Ctx<'_, C>, key: CellKey) -> crate::seed::Rng {
    ctx.seed()
        .with_u64(key.budget as u64)
        .with_u64(key.run as u64)
        .rng()
}

// ---------------------------------------------------------------------------

pub struct Oversample;

impl<C: ModelStudy> Stage<C> for Oversample {
    fn name(&self) -> &'static str {
        "oversample"
    }
    fn about(&self) -> &'static str {
        "Assign each training row its CV fold and calibration role, and oversample blind spots to 50/50"
    }
    fn parallel_inside(&self) -> bool {
        true
    }
    fn memory(&self, cfg: &C, part: &Partition) -> u64 {
        super::costs::OVERSAMPLE.memory_of(cfg.partition_size(part))
    }
    fn work(&self, cfg: &C, part: &Partition) -> u64 {
        super::costs::OVERSAMPLE.work_of(cfg.partition_size(part))
    }
    fn version(&self) -> u32 {
        // 2: one row per `labels` row, its copies' roles summed.
        2
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        C::KEYS
    }
    fn reads(&self) -> Vec<Read<C>> {
        let mut r = vec![Read::same(&tables::LABELS)];
        r.extend(C::space_reads());
        r
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&tables::ROLES]
    }
    fn partitions(&self, cfg: &C) -> Vec<Partition> {
        cfg.model_partitions()
    }
    fn settings(&self, cfg: &C, _: &Partition) -> serde_json::Value {
        serde_json::json!({ "oversample": cfg.model().oversample })
    }
    fn run(&self, ctx: &Ctx<'_, C>) -> anyhow::Result<Outputs> {
        let mode = ctx.cfg.model().oversample;
        let cells = read_cells(ctx, &C::space(ctx)?)?;
        // Roles are drawn per copy, then summed per row: only one cell's
        // copies per thread are ever expanded.
        let preps: Vec<(Prepared, Prepared)> = cells
            .par_iter()
            .map(|c| {
                let each = model::prepare(&c.expanded(), mode, &mut cell_seed(ctx, c.key));
                (each.pooled(&c.copies), fold_counts(&each).pooled(&c.copies))
            })
            .collect();
        Ok(vec![roles_frame(&cells, &preps)?].into())
    }
}

/// Per copy, its CV fold as a `Prepared` whose `folds[f].train` is 1 for
/// the copies in fold `f`: pooled, it counts each row's copies per fold.
fn fold_counts(each: &Prepared) -> Prepared {
    let n = each.final_mult.len();
    let folds = (0..each.folds.len().min(3))
        .map(|f| FoldWeights {
            train: (0..n)
                .map(|i| u32::from(each.roles.as_ref().is_some_and(|r| usize::from(r.fold[i]) == f)))
                .collect(),
            score: vec![0; n],
        })
        .collect();
    Prepared {
        kind: each.kind,
        roles: None,
        folds,
        final_mult: vec![0; n],
        copies: vec![1; n],
        holdout: vec![0; n],
    }
}

fn roles_frame(cells: &[Cell], preps: &[(Prepared, Prepared)]) -> anyhow::Result<Frame> {
    let n_rows: usize = cells.iter().map(|c| c.rows.len()).sum();
    // The 18 integer columns, in the order of `values` below.
    let mut ints: Vec<Vec<i32>> = (0..18).map(|_| Vec::with_capacity(n_rows)).collect();
    // One kind per cell, repeated over its rows.
    let mut kind: Vec<(String, usize)> = Vec::new();
    for (cell, (p, per_fold)) in cells.iter().zip(preps) {
        let n = cell.rows.len();
        let name = store::kind_name(p.kind);
        match kind.last_mut() {
            Some((k, count)) if k == name => *count += n,
            _ => kind.push((name.to_string(), n)),
        }
        let n_folds = p.folds.len();
        for i in 0..n {
            // Copies of the row in each fold.
            let in_fold = |f: usize| per_fold.folds.get(f).map_or(0, |w| w.train[i] as i32);
            let cv = |f: usize, train: bool| {
                p.folds.get(f).map_or(0, |w| {
                    if train {
                        w.train[i] as i32
                    } else {
                        w.score[i] as i32
                    }
                })
            };
            let values = [
                cell.key.run,
                cell.key.budget,
                i as i32,
                cell.rows.state[i] as i32,
                cell.rows.y[i] as i32,
                p.copies[i] as i32,
                n_folds as i32,
                in_fold(0),
                in_fold(1),
                in_fold(2),
                p.holdout[i] as i32,
                p.final_mult[i] as i32,
                cv(0, true),
                cv(0, false),
                cv(1, true),
                cv(1, false),
                cv(2, true),
                cv(2, false),
            ];
            for (c, v) in ints.iter_mut().zip(values) {
                c.push(v);
            }
        }
    }
    let mut ints = ints.into_iter().map(Column::I32);
    let mut next = || ints.next().expect("one column per name");
    let (run, budget, row, state, label, copies, n_folds) =
        (next(), next(), next(), next(), next(), next(), next());
    let (fold0, fold1, fold2, calibration, final_mult) = (next(), next(), next(), next(), next());
    let (cv0t, cv0s, cv1t, cv1s, cv2t, cv2s) = (next(), next(), next(), next(), next(), next());
    Ok(Frame::new(
        &tables::ROLES,
        vec![
            ("run", run),
            ("budget", budget),
            ("row", row),
            ("sim_state_id", state),
            ("label", label),
            ("copies", copies),
            ("kind", Column::StrRuns(kind)),
            ("n_folds", n_folds),
            ("fold0", fold0),
            ("fold1", fold1),
            ("fold2", fold2),
            ("calibration", calibration),
            ("final_mult", final_mult),
            ("cv0_train", cv0t),
            ("cv0_score", cv0s),
            ("cv1_train", cv1t),
            ("cv1_score", cv1s),
            ("cv2_train", cv2t),
            ("cv2_score", cv2s),
        ],
    )?)
}

/// Rebuilds each cell's `Prepared` from the roles table, checking that it
/// describes exactly the cell's rows.
fn prepared_from_roles(cells: &[Cell], roles: &Frame, origin: &str) -> anyhow::Result<Vec<Prepared>> {
    let (order, groups) = group_cells(roles.i32("budget"), roles.i32("run"));
    let by_key: BTreeMap<CellKey, Vec<u32>> = order.into_iter().zip(groups).collect();
    let col = |n: &str| roles.i32(n);
    cells
        .iter()
        .map(|cell| {
            let idx = by_key.get(&cell.key).with_context(|| {
                format!(
                    "{origin}: no rows for budget {} run {}; rerun `blindspots oversample`",
                    cell.key.budget, cell.key.run
                )
            })?;
            let n = cell.rows.len();
            if idx.len() != n {
                bail!(
                    "{origin}: budget {} run {}: {} rows, but the labels give {n}",
                    cell.key.budget,
                    cell.key.run,
                    idx.len()
                );
            }
            for (i, &r) in idx.iter().enumerate() {
                let r = r as usize;
                if col("row")[r] != i as i32
                    || col("sim_state_id")[r] != cell.rows.state[i] as i32
                    || col("copies")[r] != cell.copies[i] as i32
                {
                    bail!("{origin}: row {r} does not match the labels table; rerun `blindspots oversample`");
                }
            }
            let get = |n: &str| idx.iter().map(|&r| col(n)[r as usize]).collect::<Vec<i32>>();
            let to_u32 = |v: Vec<i32>| v.into_iter().map(|x| x.max(0) as u32).collect::<Vec<u32>>();
            let kind = model::cell_kind_of_copies(&cell.rows.y, &cell.copies);
            let n_folds = col("n_folds")[idx[0] as usize].max(0) as usize;
            let folds: Vec<FoldWeights> = (0..n_folds.min(3))
                .map(|f| FoldWeights {
                    train: to_u32(get(&format!("cv{f}_train"))),
                    score: to_u32(get(&format!("cv{f}_score"))),
                })
                .collect();
            let holdout = to_u32(get("calibration"));
            if let Some(i) = (0..n).find(|&i| holdout[i] > cell.copies[i]) {
                bail!(
                    "{origin}: row {}: {} copies held out of {}; rerun `blindspots oversample`",
                    idx[i],
                    holdout[i],
                    cell.copies[i]
                );
            }
            Ok(Prepared {
                kind,
                roles: None,
                folds,
                final_mult: to_u32(get("final_mult")),
                copies: cell.copies.clone(),
                holdout,
            })
        })
        .collect()
}

/// The `roles` columns `prepared_from_roles` reads: not `kind`, a string
/// per row (a cell's kind follows from its labels), nor the copies per fold.
const ROLES_READ: [&str; 15] = [
    "run",
    "budget",
    "row",
    "sim_state_id",
    "label",
    "copies",
    "n_folds",
    "calibration",
    "final_mult",
    "cv0_train",
    "cv0_score",
    "cv1_train",
    "cv1_score",
    "cv2_train",
    "cv2_score",
];

fn read_prepared<C: ModelStudy>(ctx: &Ctx<'_, C>, cells: &[Cell]) -> anyhow::Result<Vec<Prepared>> {
    let f = ctx.read_columns(&tables::ROLES, ctx.partition, Some(&ROLES_READ))?;
    prepared_from_roles(
        cells,
        &f,
        &ctx.path_of(&tables::ROLES, ctx.partition).display().to_string(),
    )
}

// ---------------------------------------------------------------------------

pub struct Fit;

impl<C: ModelStudy> Stage<C> for Fit {
    fn name(&self) -> &'static str {
        "fit"
    }
    fn about(&self) -> &'static str {
        "Search random-forest configurations ([model] n_configs) by cross-validated, visit-weighted F1 and fit the best"
    }
    fn parallel_inside(&self) -> bool {
        true
    }
    fn memory(&self, cfg: &C, part: &Partition) -> u64 {
        super::costs::FIT.memory_of(cfg.partition_size(part))
    }
    fn work(&self, cfg: &C, part: &Partition) -> u64 {
        super::costs::FIT.work_of(cfg.partition_size(part))
    }
    fn version(&self) -> u32 {
        // 2: copies of a row are pooled before the bootstrap (al cells).
        // 3: the project's forest (scikit-learn semantics), `P >= 0.5` in CV.
        // 4: a node's rows summed in ascending order (trees of one bag share
        //    nodes), so float ties between splits may fall the other way.
        // 5: bootstrap draws from 16- or 21-bit lanes (four or three per
        //    random output) below 2^16 copies.
        // 6: al copies stay pooled (roles summed per row): a scored row's
        //    weight is visit × its summed multiplicity.
        // 7: a row goes left when `x <= threshold` (scikit-learn's rule; it
        //    was `<`), so a held-out state at a split's midpoint goes left.
        // 8: a bootstrap over rows of many copies each (al cells) is drawn
        //    per row, not per copy (same law, other draws).
        8
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        C::KEYS
    }
    fn reads(&self) -> Vec<Read<C>> {
        let mut r = vec![Read::same(&tables::LABELS), Read::same(&tables::ROLES)];
        r.extend(C::visit_reads());
        r.extend(C::space_reads());
        r
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&tables::SEARCH_LOG, &tables::MODELS, &tables::FOREST]
    }
    fn partitions(&self, cfg: &C) -> Vec<Partition> {
        cfg.model_partitions()
    }
    fn settings(&self, cfg: &C, _: &Partition) -> serde_json::Value {
        let m = cfg.model();
        serde_json::json!({
            "n_configs": m.n_configs.0,
            "learner": m.learner,
            "max_features": m.max_features,
        })
    }
    fn shardable(&self) -> bool {
        true
    }
    fn run(&self, ctx: &Ctx<'_, C>) -> anyhow::Result<Outputs> {
        fit(ctx).map(Outputs::from)
    }
}

/// Visit weight per simulator state.
pub fn read_visit_weights<D: Domain>(ctx: &Ctx<'_, StudyConfig>, source: &D) -> anyhow::Result<Vec<f64>> {
    let part = Partition::new(&[("domain", source.name())]);
    let spec = spec_for(&tables::VISITS, source);
    let f = ctx.read_columns(spec, &part, Some(&["sim_state_id", "weight"]))?;
    let ids = f.i32("sim_state_id");
    if ids.len() != source.n_states() || ids.iter().enumerate().any(|(i, &s)| s != i as i32) {
        bail!(
            "{}: expected one row per simulator state, in order",
            ctx.path_of(spec, &part).display()
        );
    }
    Ok(f.f64("weight").to_vec())
}

fn fit<C: ModelStudy>(ctx: &Ctx<'_, C>) -> anyhow::Result<Vec<Table>> {
    let space = C::space(ctx)?;
    let mut cells = read_cells(ctx, &space)?;
    // A shard fits a contiguous share of the cells in table order, so the
    // shards' tables one after another are the partition's.
    if let Some((index, count)) = ctx.shard() {
        let n = cells.len();
        let (from, to) = (
            n * index as usize / count as usize,
            n * (index as usize + 1) / count as usize,
        );
        cells.truncate(to);
        cells.drain(..from);
    }
    let preps = read_prepared(ctx, &cells)?;
    let visits = C::visit_weights(ctx, &space)?;
    drop(space);
    let m = ctx.cfg.model();
    let n_configs = m.n_configs.0 as usize;
    let learner = model::LearnerSettings {
        learner: m.learner,
        max_features: m.max_features,
    };
    let bar = ctx.cells(cells.len());
    // Cells are fitted a batch at a time, their forests moved into the
    // table's columns before the next batch (see `ForestColumns`), and the
    // table's full row groups encoded: an al partition's forests are ten
    // million nodes and more, never all in memory at once.
    let rows: Vec<u64> = cells
        .iter()
        .map(|c| c.copies.iter().map(|&k| u64::from(k)).sum())
        .collect();
    let mut table = TableWriter::new(&tables::FOREST);
    let mut fitted: Vec<(Fitted, Option<model::SearchResult>)> = Vec::with_capacity(cells.len());
    for range in super::costs::batches(&rows, rayon::current_num_threads()) {
        let (batch, preps, sizes) = (&cells[range.clone()], &preps[range.clone()], &rows[range]);
        // The largest cells handed out first (`par_bridge` takes them in
        // this order as threads come free), so that no thread is left with
        // a large one at the end; the results go back in cell order.
        let mut by_size: Vec<usize> = (0..batch.len()).collect();
        by_size.sort_by_key(|&i| std::cmp::Reverse(sizes[i]));
        type Done = (Fitted, Option<model::SearchResult>);
        let mut done: Vec<(usize, anyhow::Result<Done>)> = by_size
            .into_iter()
            .par_bridge()
            .map(|i| {
                let (c, p) = (&batch[i], &preps[i]);
                let visit: Vec<f64> = c.rows.state.iter().map(|&s| visits[s as usize]).collect();
                let out = model::fit_prepared(
                    &c.rows,
                    p,
                    &visit,
                    n_configs,
                    &learner,
                    &mut cell_seed(ctx, c.key),
                )
                .with_context(|| format!("budget {} run {}", c.key.budget, c.key.run));
                bar.inc();
                (i, out)
            })
            .collect();
        done.sort_by_key(|(i, _)| *i);
        let done: Vec<Done> = done.into_iter().map(|(_, r)| r).collect::<anyhow::Result<_>>()?;
        let mut forest = store::ForestColumns::default();
        for (c, (mut m, s)) in batch.iter().zip(done) {
            forest.push(c.key, &mut m);
            fitted.push((m, s));
        }
        table.push(forest.frame()?)?;
    }
    // The frames need only each cell's key and row count: the rows and
    // their roles go before the largest frames are built.
    let keys: Vec<CellKey> = cells.iter().map(|c| c.key).collect();
    let n_rows: Vec<i32> = cells
        .iter()
        .map(|c| c.copies.iter().sum::<u32>() as i32)
        .collect();
    drop((cells, preps));
    let search_log = search_log_frame(&keys, &fitted)?;
    let models = store::models_frame(&keys, &n_rows, &fitted)?;
    drop(fitted);
    Ok(vec![search_log.into(), models.into(), table.finish()])
}

fn search_log_frame(
    keys: &[CellKey],
    fitted: &[(Fitted, Option<model::SearchResult>)],
) -> anyhow::Result<Frame> {
    let (mut run, mut budget, mut config, mut fold, mut f1, mut mean, mut best) =
        (vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
    let mut params = ParamCols::default();
    for (key, (_, search)) in keys.iter().zip(fitted) {
        let Some(s) = search else { continue };
        for (c, cfg) in s.configs.iter().enumerate() {
            for (f, score) in s.fold_scores[c].iter().enumerate() {
                run.push(key.run);
                budget.push(key.budget);
                config.push(c as i32);
                params.push(Some(cfg));
                fold.push(f as i32);
                f1.push(*score);
                mean.push(s.mean_scores[c]);
                best.push(c == s.best);
            }
        }
    }
    let mut cols = vec![
        ("run", Column::I32(run)),
        ("budget", Column::I32(budget)),
        ("config", Column::I32(config)),
    ];
    cols.extend(params.columns());
    cols.extend([
        ("fold", Column::I32(fold)),
        ("f1", Column::OptF64(f1)),
        ("mean_f1", Column::OptF64(mean)),
        ("best", Column::Bool(best)),
    ]);
    Ok(Frame::new(&tables::SEARCH_LOG, cols)?)
}

// ---------------------------------------------------------------------------

pub struct Calibrate;

impl<C: ModelStudy> Stage<C> for Calibrate {
    fn name(&self) -> &'static str {
        "calibrate"
    }
    fn about(&self) -> &'static str {
        "Choose each model's threshold so the held-out predicted blind-spot rate matches the training prior"
    }
    fn parallel_inside(&self) -> bool {
        true
    }
    fn memory(&self, cfg: &C, part: &Partition) -> u64 {
        super::costs::CALIBRATE.memory_of(cfg.partition_size(part))
    }
    fn work(&self, cfg: &C, part: &Partition) -> u64 {
        super::costs::CALIBRATE.work_of(cfg.partition_size(part))
    }
    fn version(&self) -> u32 {
        // 2: the calibration forest as the fit stage's v4 grows it.
        // 3: al copies stay pooled (held-out copies counted per row).
        // 4: a row goes left when `x <= threshold` (fit's v7).
        4
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        C::KEYS
    }
    fn reads(&self) -> Vec<Read<C>> {
        let mut r: Vec<Read<C>> = [&tables::LABELS, &tables::ROLES, &tables::MODELS, &tables::FOREST]
            .map(Read::same)
            .into();
        r.extend(C::space_reads());
        r
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&tables::THRESHOLDS]
    }
    fn uses_seed(&self) -> bool {
        false
    }
    fn partitions(&self, cfg: &C) -> Vec<Partition> {
        cfg.model_partitions()
    }
    fn settings(&self, cfg: &C, _: &Partition) -> serde_json::Value {
        serde_json::json!({ "calibration": cfg.model().calibration })
    }
    fn run(&self, ctx: &Ctx<'_, C>) -> anyhow::Result<Outputs> {
        let rule = ctx.cfg.model().calibration;
        let space = C::space(ctx)?;
        let n_features = space.n_features;
        let cells = read_cells(ctx, &space)?;
        drop(space);
        let preps = read_prepared(ctx, &cells)?;
        let models = read_models(ctx, ctx.partition, n_features)?;
        // The forests a batch of cells at a time (see `Models::each`).
        let at: BTreeMap<CellKey, usize> = cells.iter().enumerate().map(|(i, c)| (c.key, i)).collect();
        let mut cals: Vec<Option<model::Calibration>> = vec![None; cells.len()];
        models.each(super::costs::BATCH_CELLS, |batch| {
            for (key, m) in batch {
                let i = *at
                    .get(&key)
                    .with_context(|| format!("a model for {key}, which the labels have no cell for"))?;
                cals[i] = Some(model::calibrate_prepared(&cells[i].rows, &preps[i], &m, rule));
            }
            Ok(())
        })?;
        let cals: Vec<model::Calibration> = cells
            .iter()
            .zip(cals)
            .map(|(c, cal)| cal.with_context(|| format!("no model for {}; rerun `blindspots fit`", c.key)))
            .collect::<anyhow::Result<_>>()?;
        let keys: Vec<CellKey> = cells.iter().map(|c| c.key).collect();
        Ok(vec![store::thresholds_frame(&keys, &cals)?].into())
    }
}
