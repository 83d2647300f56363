//! A random forest of bagged linfa decision trees, and the node-table form in
//! which fitted trees are stored and evaluated without linfa.
//!
//! Each tree is grown from `linfa_trees::DecisionTree` split searches on a
//! bootstrap sample expressed as weights on the unique rows, and stored as a
//! flat table of [`Node`]s (one Parquet row per node downstream). Prediction
//! walks that table; linfa is only needed to fit. By default every node is
//! split by its own depth-1 linfa fit ([`Grower::PerNode`]) because linfa's
//! recursion misses most splits below the root on grid data.
//!
//! Differences from scikit-learn's `RandomForestClassifier`, which the
//! authors used: linfa has no per-split feature subsampling
//! (`max_features="sqrt"`), so this is a forest of bagged trees that consider
//! every feature at every split; and linfa needs a strictly positive
//! impurity decrease to split, so (unlike scikit-learn, which also takes
//! zero-gain splits) a node whose every split keeps the class ratio, as on an
//! exact diagonal `player_x == fruit_x`, stays a leaf unless bootstrap and
//! oversampling noise break the symmetry.
//!
//! Parameter mapping onto linfa (see [`TreeParams`]):
//! - `criterion` → `SplitQuality::{Gini, Entropy}`.
//! - `max_depth` → linfa `max_depth` (same meaning: the root has depth 0).
//! - `min_samples_split` s → linfa `min_weight_split = s`. Despite its name
//!   linfa compares this with the *number of rows* in the node; because our
//!   copies are weights, it counts distinct states, not copies.
//! - `min_samples_leaf` l → linfa `min_weight_leaf = max(l, 1)`, compared with
//!   each child's total weight (multiplicity × bootstrap count × confidence).
//!   Keeping it ≥ 1 also guarantees linfa never sees an empty child, which
//!   panics. A lone row with confidence below 1 therefore cannot form a leaf.
//! - `max_leaf_nodes` L → post-pruning: the fitted tree is cut back to the
//!   subtree that best-first growth (scikit-learn's strategy when
//!   `max_leaf_nodes` is set) would reach with L leaves: starting from the
//!   root, repeatedly expand the frontier node whose split has the largest
//!   weighted impurity decrease. Since a node's best split depends only on
//!   its own rows, this equals growing best-first, whereas a depth cap of
//!   `ceil(log2 L)` would allow up to 2^depth leaves and forbid unbalanced
//!   trees.
//! - `n_estimators` → number of bootstrap trees.
//! - linfa's `min_impurity_decrease` (scikit-learn has 0, linfa needs > 0) is
//!   set to [`MIN_IMPURITY_DECREASE`].

use linfa::prelude::*;
use linfa_trees::{DecisionTree, SplitQuality, TreeNode};
use ndarray::{Array1, Array2};
use rand::Rng;

use super::Rows;

/// Smallest impurity decrease for which linfa splits a node. linfa rejects 0.
pub const MIN_IMPURITY_DECREASE: f64 = 1e-6;

/// Relative growth of the safe rows' weights handed to linfa. linfa picks a
/// leaf's majority by iterating a `HashMap` with a random hasher, so an exact
/// weight tie (common: integer weights) would be broken differently from run
/// to run, and linfa's merging of equal-majority siblings would change the
/// tree shape. The growth makes exact ties resolve to "safe" every time. It
/// enlarges safe weights rather than shrinking blind-spot ones so that no
/// weight drops below `min_weight_leaf`. Leaf values in the node table are
/// computed from the unmodified weights.
const TIE_BREAK_GROWTH: f32 = 1.0 + 1.0 / 4096.0;

/// Split criterion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Criterion {
    Gini,
    Entropy,
}

/// One random-forest configuration of the docs/METHOD.md §6 grid, in scikit-learn's
/// terms; the module docs say how each maps onto linfa.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct TreeParams {
    pub criterion: Criterion,
    pub min_samples_split: usize,
    pub max_depth: Option<usize>,
    pub min_samples_leaf: usize,
    pub max_leaf_nodes: Option<usize>,
    pub n_estimators: usize,
}

impl TreeParams {
    /// scikit-learn's defaults (with the 10 trees of the version the authors
    /// used), for cells where no search is possible.
    pub const DEFAULT: TreeParams = TreeParams {
        criterion: Criterion::Gini,
        min_samples_split: 2,
        max_depth: None,
        min_samples_leaf: 1,
        max_leaf_nodes: None,
        n_estimators: 10,
    };
}

/// The full docs/METHOD.md §6 grid (2 × 3 × 4 × 3 × 4 × 2 = 576 configurations), in a
/// fixed order so that draws from it are reproducible.
pub fn search_space() -> Vec<TreeParams> {
    let mut out = Vec::with_capacity(576);
    for criterion in [Criterion::Gini, Criterion::Entropy] {
        for min_samples_split in [2, 10, 20] {
            for max_depth in [None, Some(2), Some(5), Some(10)] {
                for min_samples_leaf in [1, 5, 10] {
                    for max_leaf_nodes in [None, Some(5), Some(10), Some(20)] {
                        for n_estimators in [10, 100] {
                            out.push(TreeParams {
                                criterion,
                                min_samples_split,
                                max_depth,
                                min_samples_leaf,
                                max_leaf_nodes,
                                n_estimators,
                            });
                        }
                    }
                }
            }
        }
    }
    out
}

/// `n` distinct configurations drawn uniformly without replacement from
/// [`search_space`] (as scikit-learn's sampler does for a finite grid); at most
/// the whole grid.
pub fn sample_configs<R: Rng + ?Sized>(n: usize, rng: &mut R) -> Vec<TreeParams> {
    crate::seed::sample_distinct(search_space(), n, rng)
}

/// One node of a fitted tree. Nodes are stored in pre-order; the root is 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Node {
    /// Split feature, `-1` for a leaf.
    pub feature: i32,
    /// A row goes left when `x[feature] <= threshold`, as in scikit-learn.
    /// Thresholds are midpoints between values the node's training rows
    /// hold, so no training row is at one: the rule decides only for other
    /// states, one at the midpoint itself going left. (linfa-trees
    /// partitions its training rows by the same rule; its `predict` sends
    /// a state at the midpoint right.) `0.0` for leaves.
    pub threshold: f64,
    /// Child indices, `-1` for a leaf.
    pub left: i32,
    pub right: i32,
    /// Blind-spot weight fraction of the tree's training rows (bootstrap- and
    /// oversampling-weighted, unshrunk) that reach this node. At a leaf this
    /// is the tree's vote for P(blind spot); it is a fraction, not the 0/1
    /// majority, as in scikit-learn's `predict_proba`. Informational at
    /// internal nodes.
    pub value: f64,
}

impl Node {
    pub fn is_leaf(&self) -> bool {
        self.feature < 0
    }
}

/// A fitted tree as a node table.
#[derive(Clone, Debug, PartialEq)]
pub struct Tree {
    pub nodes: Vec<Node>,
}

/// Why a node table is not a tree.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TreeError {
    #[error("a tree needs at least one node")]
    Empty,
    #[error("node {node}: value {value} is no blind-spot fraction; expected a number from 0 to 1")]
    Value { node: usize, value: f64 },
    #[error("node {node}: split threshold {threshold} is not a number")]
    Threshold { node: usize, threshold: f64 },
    #[error("node {node}: split feature {feature} is not one of the {n_features} features")]
    Feature {
        node: usize,
        feature: i32,
        n_features: usize,
    },
    #[error("node {node}: children {left} and {right} must come after it, below {n_nodes}")]
    Children {
        node: usize,
        left: i32,
        right: i32,
        n_nodes: usize,
    },
}

impl Tree {
    /// A tree from a node table (a stored forest, say), checked: at least
    /// one node, values within 0 and 1 (a NaN would call every state safe),
    /// split thresholds not NaN, split features below `n_features`, and
    /// children after their parent (pre-order), which also rules out cycles
    /// a walk could loop on for ever.
    pub fn from_nodes(nodes: Vec<Node>, n_features: usize) -> Result<Tree, TreeError> {
        if nodes.is_empty() {
            return Err(TreeError::Empty);
        }
        let n = nodes.len();
        if let Some((i, nd)) = nodes
            .iter()
            .enumerate()
            .find(|(_, nd)| !(0.0..=1.0).contains(&nd.value))
        {
            return Err(TreeError::Value {
                node: i,
                value: nd.value,
            });
        }
        for (i, nd) in nodes.iter().enumerate().filter(|(_, nd)| !nd.is_leaf()) {
            if nd.threshold.is_nan() {
                return Err(TreeError::Threshold {
                    node: i,
                    threshold: nd.threshold,
                });
            }
            if nd.feature as usize >= n_features {
                return Err(TreeError::Feature {
                    node: i,
                    feature: nd.feature,
                    n_features,
                });
            }
            let child_ok = |c: i32| c > i as i32 && (c as usize) < n;
            if !child_ok(nd.left) || !child_ok(nd.right) {
                return Err(TreeError::Children {
                    node: i,
                    left: nd.left,
                    right: nd.right,
                    n_nodes: n,
                });
            }
        }
        Ok(Tree { nodes })
    }

    /// Index of the leaf that row `x` reaches.
    pub fn leaf_of(&self, x: &[f64]) -> usize {
        let mut i = 0usize;
        loop {
            let node = &self.nodes[i];
            if node.is_leaf() {
                return i;
            }
            i = if x[node.feature as usize] <= node.threshold {
                node.left as usize
            } else {
                node.right as usize
            };
        }
    }

    /// This tree's P(blind spot) for row `x`.
    pub fn predict(&self, x: &[f64]) -> f64 {
        self.nodes[self.leaf_of(x)].value
    }

    pub fn n_leaves(&self) -> usize {
        self.nodes.iter().filter(|n| n.is_leaf()).count()
    }
}

/// A fitted forest.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Forest {
    pub trees: Vec<Tree>,
}

impl Forest {
    /// P(blind spot) of one row: the mean of the trees' leaf values; 0 for an
    /// empty forest.
    pub fn predict_proba(&self, x: &[f64]) -> f64 {
        if self.trees.is_empty() {
            return 0.0;
        }
        self.trees.iter().map(|t| t.predict(x)).sum::<f64>() / self.trees.len() as f64
    }

    /// [`Forest::predict_proba`] of every row of a row-major matrix, the
    /// same values bit for bit: tree by tree, each tree's rows sent down it
    /// together (a node's rows split in one branch-free pass, rather than
    /// each row walking the tree alone and mispredicting its branches), and
    /// each row adding its trees' values in their order.
    pub fn predict_many(&self, x: &[f64], n_features: usize) -> Vec<f64> {
        assert!(n_features > 0 && x.len().is_multiple_of(n_features));
        let n = x.len() / n_features;
        if self.trees.is_empty() {
            return vec![0.0; n];
        }
        // From -0.0, as `Sum` for f64 starts.
        let mut sum = vec![-0.0; n];
        let mut idx: Vec<u32> = Vec::with_capacity(n);
        let (mut left, mut right) = (vec![0u32; n], vec![0u32; n]);
        let mut stack: Vec<(usize, usize, usize)> = Vec::new();
        for tree in &self.trees {
            idx.clear();
            idx.extend(0..n as u32);
            stack.push((0, 0, n));
            while let Some((node, s, e)) = stack.pop() {
                let nd = &tree.nodes[node];
                if nd.is_leaf() {
                    for &i in &idx[s..e] {
                        sum[i as usize] += nd.value;
                    }
                    continue;
                }
                let (f, t) = (nd.feature as usize, nd.threshold);
                let (mut l, mut r) = (0, 0);
                for &i in &idx[s..e] {
                    // `x <= t` goes left, as in [`Tree::leaf_of`] (NaN right).
                    let go = usize::from(x[i as usize * n_features + f] <= t);
                    left[l] = i;
                    right[r] = i;
                    l += go;
                    r += 1 - go;
                }
                idx[s..s + l].copy_from_slice(&left[..l]);
                idx[s + l..e].copy_from_slice(&right[..r]);
                if l > 0 {
                    stack.push((nd.left as usize, s, s + l));
                }
                if r > 0 {
                    stack.push((nd.right as usize, s + l, e));
                }
            }
        }
        let k = self.trees.len() as f64;
        sum.iter().map(|v| v / k).collect()
    }
}

/// Fits a forest of `params.n_estimators` bagged trees on the rows with
/// `multiplicity > 0`.
///
/// Bagging reproduces scikit-learn's bootstrap on the oversampled data: with
/// `N = Σ multiplicity` (the size of the oversampled set), each tree draws `N`
/// rows with replacement, row `i` with probability `multiplicity[i] / N`; the
/// row's training weight is then (number of draws) × `rows.w[i]`, and rows
/// never drawn are left out (linfa panics on zero weights). The RNG is used in
/// tree order, so a seed fixes the forest.
pub fn fit_forest<R: Rng + ?Sized>(
    rows: &Rows,
    multiplicity: &[u32],
    params: &TreeParams,
    rng: &mut R,
) -> Forest {
    fit_forest_with(rows, multiplicity, params, Grower::PerNode, rng)
}

/// [`fit_forest`] with a choice of [`Grower`].
pub fn fit_forest_with<R: Rng + ?Sized>(
    rows: &Rows,
    multiplicity: &[u32],
    params: &TreeParams,
    grower: Grower,
    rng: &mut R,
) -> Forest {
    assert_eq!(multiplicity.len(), rows.len());
    // Rows that are copies of one another (same state, label and weight, as
    // all-labels aggregation makes) are pooled into one row carrying their
    // summed multiplicity: a multinomial bootstrap over the pooled rows has
    // the same distribution as one over the copies, and linfa, which fits
    // weighted rows, then sees each distinct row once. Without copies the
    // pool, and so every draw, is exactly as if nothing were pooled.
    let mut pool: Vec<usize> = Vec::new();
    let mut pooled_mult: Vec<u64> = Vec::new();
    let mut slot: std::collections::HashMap<(u32, bool, u64), usize> = std::collections::HashMap::new();
    for i in (0..rows.len()).filter(|&i| multiplicity[i] > 0 && rows.w[i] > 0.0) {
        let key = (rows.state[i], rows.y[i], rows.w[i].to_bits());
        match slot.get(&key) {
            Some(&s) if rows.row(pool[s]) == rows.row(i) => pooled_mult[s] += u64::from(multiplicity[i]),
            _ => {
                slot.insert(key, pool.len());
                pool.push(i);
                pooled_mult.push(u64::from(multiplicity[i]));
            }
        }
    }
    if pool.is_empty() {
        return Forest::default();
    }
    // Cumulative multiplicities for inverse-CDF draws.
    let mut cumulative = Vec::with_capacity(pool.len());
    let mut total = 0u64;
    for &m in &pooled_mult {
        total += m;
        cumulative.push(total);
    }
    let mut counts = vec![0u32; pool.len()];
    let mut trees = Vec::with_capacity(params.n_estimators);
    for _ in 0..params.n_estimators {
        counts.iter_mut().for_each(|c| *c = 0);
        for _ in 0..total {
            let u = rng.random_range(0..total);
            counts[cumulative.partition_point(|&c| c <= u)] += 1;
        }
        let bag: Vec<(usize, f64)> = pool
            .iter()
            .zip(&counts)
            .filter(|&(_, &c)| c > 0)
            .map(|(&i, &c)| (i, f64::from(c) * rows.w[i]))
            .collect();
        trees.push(fit_tree(rows, &bag, params, grower));
    }
    Forest { trees }
}

/// How a tree is grown from linfa's split search.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Grower {
    /// One depth-1 linfa fit per node, on that node's rows only; we recurse.
    /// linfa 0.8.1's own recursion scans each feature in the *global* sorted
    /// order and compares a row with its global successor rather than the
    /// next row of the node, so below the root a boundary between values
    /// `v` and `v'` is only considered when the globally last row with value
    /// `v` happens to be in the node. On grid states listed in lexicographic
    /// order that disables most splits (a tree on the Catcher diagonal stops
    /// at 3 leaves). Fitting each node on its own rows avoids this: every
    /// split is still chosen by linfa (criterion, `min_weight_leaf`,
    /// `min_impurity_decrease`), we only apply the stopping rules
    /// `max_depth` and `min_samples_split` and do not merge same-majority
    /// siblings (scikit-learn does not either).
    #[default]
    PerNode,
    /// linfa's own recursive fit, converted node by node (kept to document
    /// and test the conversion; see [`Grower::PerNode`] for why it is not
    /// the default).
    Linfa,
}

/// Fits one tree on `bag` (row index, training weight > 0) and returns its
/// node table, pruned to `max_leaf_nodes`.
pub(crate) fn fit_tree(rows: &Rows, bag: &[(usize, f64)], params: &TreeParams, grower: Grower) -> Tree {
    let tree = match grower {
        Grower::PerNode => grow_per_node(rows, bag, params),
        Grower::Linfa => fit_linfa_tree(rows, bag, params).0,
    };
    match params.max_leaf_nodes {
        Some(max_leaves) => {
            let stats = node_stats(&tree, rows, bag);
            prune_best_first(&tree, &stats, params.criterion, max_leaves)
        }
        None => tree,
    }
}

/// The linfa dataset of `bag`, safe weights grown for tie-breaking.
fn linfa_dataset(rows: &Rows, bag: &[(usize, f64)]) -> Dataset<f64, bool, ndarray::Ix1> {
    let nf = rows.n_features;
    let mut records = Array2::<f64>::zeros((bag.len(), nf));
    let mut targets = Array1::<bool>::from_elem(bag.len(), false);
    let mut weights = Array1::<f32>::zeros(bag.len());
    for (k, &(i, wt)) in bag.iter().enumerate() {
        records.row_mut(k).assign(&ndarray::ArrayView1::from(rows.row(i)));
        targets[k] = rows.y[i];
        weights[k] = wt as f32 * if rows.y[i] { 1.0 } else { TIE_BREAK_GROWTH };
    }
    Dataset::new(records, targets).with_weights(weights)
}

fn linfa_fit(
    dataset: &Dataset<f64, bool, ndarray::Ix1>,
    params: &TreeParams,
    max_depth: Option<usize>,
) -> DecisionTree<f64, bool> {
    let quality = match params.criterion {
        Criterion::Gini => SplitQuality::Gini,
        Criterion::Entropy => SplitQuality::Entropy,
    };
    DecisionTree::params()
        .split_quality(quality)
        .max_depth(max_depth)
        .min_weight_split(params.min_samples_split as f32)
        .min_weight_leaf(params.min_samples_leaf.max(1) as f32)
        .min_impurity_decrease(MIN_IMPURITY_DECREASE)
        .fit(dataset)
        .expect("linfa rejected parameters that are valid by construction")
}

/// linfa's own recursive fit of `bag`, as a node table with fraction leaf
/// values, plus the linfa tree itself (ignores `max_leaf_nodes`).
pub(crate) fn fit_linfa_tree(
    rows: &Rows,
    bag: &[(usize, f64)],
    params: &TreeParams,
) -> (Tree, DecisionTree<f64, bool>) {
    let fitted = linfa_fit(&linfa_dataset(rows, bag), params, params.max_depth);
    let mut nodes = Vec::new();
    push_linfa_node(fitted.root_node(), &mut nodes);
    let mut tree = Tree { nodes };
    let stats = node_stats(&tree, rows, bag);
    for (node, s) in tree.nodes.iter_mut().zip(&stats) {
        if s.total > 0.0 {
            node.value = s.positive / s.total;
        }
    }
    (tree, fitted)
}

/// The [`Grower::PerNode`] tree of `bag` (ignores `max_leaf_nodes`).
pub(crate) fn grow_per_node(rows: &Rows, bag: &[(usize, f64)], params: &TreeParams) -> Tree {
    let mut nodes = Vec::new();
    grow_node(rows, bag.to_vec(), params, 0, &mut nodes);
    Tree { nodes }
}

fn grow_node(
    rows: &Rows,
    bag: Vec<(usize, f64)>,
    params: &TreeParams,
    depth: usize,
    out: &mut Vec<Node>,
) -> i32 {
    let index = out.len();
    let (positive, total) = bag.iter().fold((0.0, 0.0), |(p, t), &(i, w)| {
        (if rows.y[i] { p + w } else { p }, t + w)
    });
    out.push(leaf(positive / total));
    let pure = positive == 0.0 || positive == total;
    if pure || bag.len() < params.min_samples_split || params.max_depth.is_some_and(|d| depth >= d) {
        return index as i32;
    }
    let stump = linfa_fit(&linfa_dataset(rows, &bag), params, Some(1));
    // A stump whose two leaves share a majority is pruned to a leaf by
    // linfa, but `split()` still reports the chosen split; a node where no
    // split was acceptable reports an impurity decrease of 0.
    let (feature, threshold, decrease) = stump.root_node().split();
    if decrease <= 0.0 {
        return index as i32;
    }
    let (left, right): (Vec<_>, Vec<_>) = bag
        .into_iter()
        .partition(|&(i, _)| rows.row(i)[feature] <= threshold);
    if left.is_empty() || right.is_empty() {
        return index as i32;
    }
    out[index].feature = feature as i32;
    out[index].threshold = threshold;
    let l = grow_node(rows, left, params, depth + 1, out);
    let r = grow_node(rows, right, params, depth + 1, out);
    out[index].left = l;
    out[index].right = r;
    index as i32
}

/// Appends `node` and its subtree to `out` in pre-order; returns its index.
/// Leaf values start as linfa's majority and are overwritten by fractions.
fn push_linfa_node(node: &TreeNode<f64, bool>, out: &mut Vec<Node>) -> i32 {
    let index = out.len();
    if node.is_leaf() {
        let majority = node.prediction().unwrap_or(false);
        out.push(leaf(if majority { 1.0 } else { 0.0 }));
        return index as i32;
    }
    let (feature, threshold, _) = node.split();
    out.push(Node {
        feature: feature as i32,
        threshold,
        left: -1,
        right: -1,
        value: 0.0,
    });
    let children = node.children();
    // A non-leaf linfa node always has both children (linfa marks a node
    // with a missing child as a leaf).
    let left = push_linfa_node(children[0].as_deref().expect("left child"), out);
    let right = push_linfa_node(children[1].as_deref().expect("right child"), out);
    out[index].left = left;
    out[index].right = right;
    index as i32
}

pub(super) fn leaf(value: f64) -> Node {
    Node {
        feature: -1,
        threshold: 0.0,
        left: -1,
        right: -1,
        value,
    }
}

#[derive(Clone, Copy, Default)]
struct Stat {
    positive: f64,
    total: f64,
}

/// Class weights of the bag at every node, by routing each bag row down the
/// node table (so the table, not linfa's internal partition, defines them).
fn node_stats(tree: &Tree, rows: &Rows, bag: &[(usize, f64)]) -> Vec<Stat> {
    let mut stats = vec![Stat::default(); tree.nodes.len()];
    for &(i, wt) in bag {
        let x = rows.row(i);
        let mut k = 0usize;
        loop {
            stats[k].total += wt;
            if rows.y[i] {
                stats[k].positive += wt;
            }
            let node = &tree.nodes[k];
            if node.is_leaf() {
                break;
            }
            k = if x[node.feature as usize] <= node.threshold {
                node.left as usize
            } else {
                node.right as usize
            };
        }
    }
    stats
}

fn impurity(criterion: Criterion, s: Stat) -> f64 {
    if s.total <= 0.0 {
        return 0.0;
    }
    let p = s.positive / s.total;
    two_class_impurity(criterion, p, 1.0 - p)
}

/// Gini or entropy (bits) of a node with class shares `p` and `q`.
pub(crate) fn two_class_impurity(criterion: Criterion, p: f64, q: f64) -> f64 {
    match criterion {
        Criterion::Gini => 1.0 - p * p - q * q,
        Criterion::Entropy => {
            let h = |v: f64| if v > 0.0 { -v * v.log2() } else { 0.0 };
            h(p) + h(q)
        }
    }
}

/// Keeps the first `max_leaves - 1` best-first expansions of `tree` (see the
/// module docs) and makes every other node a leaf. Ties in gain go to the
/// node earliest in pre-order, so the result is deterministic.
fn prune_best_first(tree: &Tree, stats: &[Stat], criterion: Criterion, max_leaves: usize) -> Tree {
    let gain = |k: usize| {
        let n = &tree.nodes[k];
        let (l, r) = (n.left as usize, n.right as usize);
        stats[k].total * impurity(criterion, stats[k])
            - stats[l].total * impurity(criterion, stats[l])
            - stats[r].total * impurity(criterion, stats[r])
    };
    let mut expanded = vec![false; tree.nodes.len()];
    let mut frontier: Vec<usize> = Vec::new();
    if !tree.nodes[0].is_leaf() {
        frontier.push(0);
    }
    let mut leaves = 1usize;
    while leaves < max_leaves.max(1) && !frontier.is_empty() {
        // The frontier holds at most a few dozen nodes: a linear scan is
        // simpler and no slower than a heap here.
        let mut best = 0usize;
        for j in 1..frontier.len() {
            let (a, b) = (gain(frontier[j]), gain(frontier[best]));
            if a > b || (a == b && frontier[j] < frontier[best]) {
                best = j;
            }
        }
        let k = frontier.swap_remove(best);
        expanded[k] = true;
        leaves += 1;
        for child in [tree.nodes[k].left as usize, tree.nodes[k].right as usize] {
            if !tree.nodes[child].is_leaf() {
                frontier.push(child);
            }
        }
    }
    let mut out = Vec::new();
    copy_pruned(tree, &expanded, 0, &mut out);
    Tree { nodes: out }
}

fn copy_pruned(tree: &Tree, expanded: &[bool], k: usize, out: &mut Vec<Node>) -> i32 {
    let index = out.len();
    let node = tree.nodes[k];
    if !expanded[k] {
        out.push(leaf(node.value));
        return index as i32;
    }
    out.push(node);
    let left = copy_pruned(tree, expanded, node.left as usize, out);
    let right = copy_pruned(tree, expanded, node.right as usize, out);
    out[index].left = left;
    out[index].right = right;
    index as i32
}
