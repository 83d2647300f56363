//! The project's random forest: scikit-learn's `RandomForestClassifier`
//! semantics (the learner the authors used), written for the small integer
//! lattices of the study and exposed as a linfa estimator.
//!
//! What it does (docs/METHOD.md §6, docs/METHOD.md):
//! - **Bootstrap as weights.** Each tree draws `N` rows with replacement
//!   from the `N` training rows (an oversampled copy is a row of its own).
//!   A row's weight in the tree is (times drawn) × (its sample weight);
//!   `min_samples_split`/`min_samples_leaf` count the rows drawn, each once
//!   however often it was drawn. Identical rows (same features, label and
//!   weight) are pooled into one row carrying their number of copies; the
//!   draw is still over copies, so this changes nothing but the speed.
//!   Where pooled rows have many copies each (all-labels cells), the draw
//!   is made per pooled row with the same law ([`pooled`]).
//! - **Per-split feature sampling.** At every node the features are drawn
//!   in random order; the first `max_features` are searched, and when none
//!   of them has a valid split, drawing goes on one feature at a time until
//!   one does or all were tried. The best split (lowest weighted child
//!   impurity, Gini or entropy) wins; ties go to the feature drawn first and,
//!   within it, to the lowest threshold.
//! - **Zero-gain splits are taken**: a node is a leaf only when it is pure,
//!   at `max_depth`, has fewer than `min_samples_split` (or
//!   `2 × min_samples_leaf`) rows, or has no split leaving
//!   `min_samples_leaf` rows on each side.
//! - **Exact split search**: every feature value is replaced by its rank
//!   among the feature's distinct values (a bin), and a node's candidate
//!   thresholds are the midpoints between consecutive distinct values present
//!   in the node, found from per-bin class-weight histograms (or a sort, when
//!   a feature has many more distinct values than the node has rows).
//! - **`max_leaf_nodes` by best-first growth**: expand the frontier node
//!   with the largest weighted impurity decrease until that many leaves.
//! - A leaf's value is its weighted blind-spot fraction; `P(blind spot)` is
//!   the mean over trees.
//!
//! **What is shared between configurations.** Every node draws its features
//! from its own random stream, derived from the tree's seed and the node's
//! path from the root, never from growth order. A node's split therefore
//! depends only on its rows, `criterion`, `min_samples_leaf`, `max_features`
//! and its stream, not on `max_depth`, `min_samples_split` or
//! `max_leaf_nodes`, which only decide whether a node is split at all. So
//! one tree, cut back per configuration ([`Growing::cut_into`]), *is* the
//! tree each configuration would have grown, and the tree is grown lazily:
//! a node is searched the first time some configuration's cut reaches it
//! (a depth-2 or 5-leaf configuration never pays for the full tree). The
//! search ([`cv_probabilities`]) uses this: per fold and tree index there
//! is one bootstrap, shared by all configurations; per (criterion,
//! min_samples_leaf) group one tree is grown on it, as far as the group's
//! cuts reach, and each configuration of the group reads its predictions
//! off that tree. The groups' trees on one bag start from the same root
//! with the same streams, so they hold the same nodes until their splits
//! differ: a node's row set, its per-feature bins and its partition are
//! computed once per bag ([`Bagged`]) and shared. A row set keeps its rows
//! in ascending order, so its sums do not depend on which tree made it.

mod pooled;

use std::fmt;

use linfa::dataset::{AsSingleTargets, DatasetBase};
use linfa::prelude::{Fit, ParamGuard, PredictInplace};
use ndarray::{Array1, ArrayBase, Data, Ix2};

use super::forest::{Criterion, Forest, Node, Tree, TreeParams, two_class_impurity};

/// How many features a split searches.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MaxFeatures {
    /// `max(1, floor(sqrt(d)))`, scikit-learn's default for classifiers.
    #[default]
    Sqrt,
    /// Every feature at every split.
    All,
}

impl MaxFeatures {
    /// The number of features searched per split for `d` features.
    pub fn count(self, d: usize) -> usize {
        match self {
            MaxFeatures::Sqrt => ((d as f64).sqrt().floor() as usize).max(1),
            MaxFeatures::All => d,
        }
        .min(d)
    }

    pub fn name(self) -> &'static str {
        match self {
            MaxFeatures::Sqrt => "sqrt",
            MaxFeatures::All => "all",
        }
    }
}

/// Errors of the forest learner.
#[derive(Debug, thiserror::Error)]
pub enum ForestError {
    #[error("invalid forest parameter: {0}")]
    Param(String),
    #[error("row {row}, feature {feature}: value {value} is not a finite number")]
    NotFinite { row: usize, feature: usize, value: f64 },
    #[error("row {row}: weight {weight} is not a finite number >= 0")]
    BadWeight { row: usize, weight: f64 },
    #[error("the data has {0} features; expected at least 1")]
    NoFeatures(usize),
    #[error(transparent)]
    Linfa(#[from] linfa::Error),
}

// ---------------------------------------------------------------------------
// Random streams.

/// SplitMix64: the small, fast stream of each bootstrap and node. Its seeds
/// come from the caller's seed, so a seed fixes the forest.
#[derive(Clone, Debug)]
pub(crate) struct Stream(u64);

pub(crate) fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The seed of the stream `index` under `seed` (a tree under a fold, a node
/// child under its parent).
pub(crate) fn derive(seed: u64, index: u64) -> u64 {
    mix(seed ^ mix(index.wrapping_add(0x9e37_79b9_7f4a_7c15)))
}

impl Stream {
    pub(crate) fn new(seed: u64) -> Self {
        Stream(seed)
    }

    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix(self.0)
    }

    /// Two draws uniform in `0..n` from the halves of one output (Lemire's
    /// multiply-and-reject on 32 bits, exact); a rejected half is redrawn.
    #[inline]
    pub(crate) fn below_pair(&mut self, n: u32) -> (u32, u32) {
        debug_assert!(n > 0);
        let x = self.next_u64();
        let (a, b) = (Self::lemire32(x as u32, n), Self::lemire32((x >> 32) as u32, n));
        match (a, b) {
            (Some(a), Some(b)) => (a, b),
            _ => (
                a.unwrap_or_else(|| self.below(u64::from(n)) as u32),
                b.unwrap_or_else(|| self.below(u64::from(n)) as u32),
            ),
        }
    }

    /// `K` draws uniform in `0..n` (`n <= 2^16`) from the `64 / K`-bit
    /// lanes of one output (Lemire's multiply-and-reject per lane, exact);
    /// a rejected lane is redrawn. Worth it only where rejection is rare:
    /// see [`Stream::lanes_worthwhile`].
    #[cfg(test)]
    pub(crate) fn below_lanes<const K: usize>(&mut self, n: u32) -> [u32; K] {
        self.lanes(&Lanes::<K>::new(n))
    }

    /// [`Stream::below_lanes`] with its bounds computed once ([`Lanes`]).
    #[inline]
    fn lanes<const K: usize>(&mut self, l: &Lanes<K>) -> [u32; K] {
        let x = self.next_u64();
        let lane = |k: usize| ((x >> (l.bits as usize * k)) & l.mask) * l.n;
        let mut out = [0u32; K];
        let mut rejected = false;
        for (k, o) in out.iter_mut().enumerate() {
            let m = lane(k);
            rejected |= (m & l.mask) < l.threshold;
            *o = (m >> l.bits) as u32;
        }
        if rejected {
            for (k, o) in out.iter_mut().enumerate() {
                if (lane(k) & l.mask) < l.threshold {
                    *o = self.below(l.n) as u32;
                }
            }
        }
        out
    }

    /// Whether [`Stream::below_lanes`] with `K` lanes over `0..n` rejects
    /// at most 1 lane in 32 (its rejection rate is `(2^b mod n) / 2^b` for
    /// `b = 64 / K` bits; with 3 lanes of 21 bits, any `n <= 2^16`).
    pub(crate) fn lanes_worthwhile<const K: usize>(n: u32) -> bool {
        let bits = 64 / K as u32;
        n > 0 && n <= 1 << 16 && ((1u64 << bits) % u64::from(n)) << 5 <= 1u64 << bits
    }

    /// `x` mapped onto `0..n`, or `None` when it falls in the rejected
    /// sliver (probability below n / 2^32).
    fn lemire32(x: u32, n: u32) -> Option<u32> {
        let m = u64::from(x) * u64::from(n);
        if (m as u32) < n {
            let threshold = n.wrapping_neg() % n;
            if (m as u32) < threshold {
                return None;
            }
        }
        Some((m >> 32) as u32)
    }

    /// Uniform in `0..n` (Lemire's multiply-and-reject, exact).
    fn below(&mut self, n: u64) -> u64 {
        debug_assert!(n > 0);
        let m = u128::from(self.next_u64()) * u128::from(n);
        if (m as u64) < n {
            // Rare (probability n / 2^64): only now is the exact rejection
            // bound, a division, needed.
            let threshold = n.wrapping_neg() % n;
            let mut m = m;
            while (m as u64) < threshold {
                m = u128::from(self.next_u64()) * u128::from(n);
            }
            return (m >> 64) as u64;
        }
        (m >> 64) as u64
    }
}

/// The bounds of `K`-lane draws over `0..n` ([`Stream::below_lanes`]),
/// computed once per bootstrap rather than once per draw (the rejection
/// bound is a division).
pub(crate) struct Lanes<const K: usize> {
    n: u64,
    bits: u32,
    mask: u64,
    threshold: u64,
}

impl<const K: usize> Lanes<K> {
    pub(crate) fn new(n: u32) -> Self {
        assert!(
            n > 0 && n <= 1 << 16 && (2..=4).contains(&K),
            "{K} lanes over 0..{n}"
        );
        let bits = 64 / K as u32;
        Lanes {
            n: u64::from(n),
            bits,
            mask: (1u64 << bits) - 1,
            threshold: (1u64 << bits) % u64::from(n),
        }
    }
}

// ---------------------------------------------------------------------------
// Training data.

/// Rows pooled and binned once per cell; every tree of the cell reads them.
///
/// Two levels: a **point** is a distinct feature vector (all the split
/// search and prediction need), a **pooled row** a distinct (point, label,
/// weight), whose copies the bootstrap draws from. All-labels cells hold
/// several labels of one state: several pooled rows, one point.
#[derive(Clone, Debug)]
pub struct Binned {
    n_features: usize,
    /// Number of points.
    n: usize,
    /// `codes[f * n + p]`: the bin (rank among the feature's distinct
    /// values) of point `p`.
    codes: Vec<u32>,
    /// Distinct values per feature, ascending.
    values: Vec<Vec<f64>>,
    /// Per pooled row: its point, label and weight.
    point: Vec<u32>,
    y: Vec<bool>,
    w: Vec<f64>,
    /// Pooled row of every input row.
    pool_of: Vec<u32>,
    /// The pooled rows ordered by point, each point's in ascending order.
    by_point: Vec<u32>,
}

/// Numbers the distinct keys of `0..n` by first occurrence: the id of
/// every index and the first index of every id. `cmp` orders two indices'
/// keys; equal keys share an id.
fn first_occurrence(n: usize, cmp: impl Fn(usize, usize) -> std::cmp::Ordering) -> (Vec<u32>, Vec<usize>) {
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| cmp(a, b).then(a.cmp(&b)));
    // The first index of each group (the smallest, by the tie-break above).
    let mut first_of = vec![0usize; n];
    let mut k = 0;
    while k < n {
        let mut j = k;
        while j < n && cmp(order[j], order[k]).is_eq() {
            first_of[order[j]] = order[k];
            j += 1;
        }
        k = j;
    }
    let mut id = vec![0u32; n];
    let mut reps = Vec::new();
    let mut slot = vec![u32::MAX; n];
    for i in 0..n {
        let r = first_of[i];
        if slot[r] == u32::MAX {
            slot[r] = reps.len() as u32;
            reps.push(r);
        }
        id[i] = slot[r];
    }
    (id, reps)
}

impl Binned {
    /// Pools identical rows and bins the features. `x` is row-major,
    /// `n_rows × n_features`; rows are equal when their features, label and
    /// weight are equal bit for bit.
    pub fn new(x: &[f64], n_features: usize, y: &[bool], w: &[f64]) -> Result<Binned, ForestError> {
        if n_features == 0 {
            return Err(ForestError::NoFeatures(0));
        }
        let n_rows = y.len();
        assert_eq!(x.len(), n_rows * n_features, "x is not n_rows × n_features");
        assert_eq!(w.len(), n_rows, "one weight per row");
        for (i, row) in x.chunks_exact(n_features).enumerate() {
            if let Some(f) = row.iter().position(|v| !v.is_finite()) {
                return Err(ForestError::NotFinite {
                    row: i,
                    feature: f,
                    value: row[f],
                });
            }
            if !(w[i] >= 0.0 && w[i].is_finite()) {
                return Err(ForestError::BadWeight { row: i, weight: w[i] });
            }
        }
        let row = |i: usize| &x[i * n_features..(i + 1) * n_features];
        let (point_of_row, point_reps) = first_occurrence(n_rows, |a, b| {
            row(a)
                .iter()
                .zip(row(b))
                .map(|(u, v)| u.total_cmp(v))
                .find(|o| o.is_ne())
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        let (pool_of, pool_reps) = first_occurrence(n_rows, |a, b| {
            (point_of_row[a], y[a], w[a].to_bits()).cmp(&(point_of_row[b], y[b], w[b].to_bits()))
        });
        let n = point_reps.len();
        let mut values = Vec::with_capacity(n_features);
        let mut codes = vec![0u32; n_features * n];
        for f in 0..n_features {
            let mut v: Vec<f64> = point_reps.iter().map(|&r| x[r * n_features + f]).collect();
            v.sort_by(f64::total_cmp);
            v.dedup();
            for (p, &r) in point_reps.iter().enumerate() {
                let value = x[r * n_features + f];
                codes[f * n + p] = v.partition_point(|&u| u < value) as u32;
            }
            values.push(v);
        }
        let point: Vec<u32> = pool_reps.iter().map(|&r| point_of_row[r]).collect();
        let mut by_point: Vec<u32> = (0..point.len() as u32).collect();
        by_point.sort_by_key(|&r| point[r as usize]);
        Ok(Binned {
            n_features,
            n,
            codes,
            values,
            point,
            y: pool_reps.iter().map(|&r| y[r]).collect(),
            w: pool_reps.iter().map(|&r| w[r]).collect(),
            pool_of,
            by_point,
        })
    }

    /// From the study's training rows.
    pub fn from_rows(rows: &super::Rows) -> Result<Binned, ForestError> {
        Binned::new(&rows.x, rows.n_features, &rows.y, &rows.w)
    }

    /// Number of distinct feature vectors.
    pub fn n_points(&self) -> usize {
        self.n
    }

    /// Number of distinct (features, label, weight) rows.
    pub fn n_pooled(&self) -> usize {
        self.y.len()
    }

    /// The point (distinct feature vector) of input row `i`.
    pub fn point_of(&self, i: usize) -> usize {
        self.point[self.pool_of[i] as usize] as usize
    }

    /// Per pooled row, the summed multiplicity of its input rows.
    pub fn pool_multiplicity(&self, multiplicity: &[u32]) -> Vec<u64> {
        assert_eq!(multiplicity.len(), self.pool_of.len());
        let mut m = vec![0u64; self.y.len()];
        for (i, &k) in multiplicity.iter().enumerate() {
            m[self.pool_of[i] as usize] += u64::from(k);
        }
        m
    }

    pub(crate) fn code(&self, f: usize, p: usize) -> u32 {
        self.codes[f * self.n + p]
    }
}

// ---------------------------------------------------------------------------
// Bootstrap.

/// What one tree is grown on: per point drawn at least once, the weight of
/// its blind-spot and safe rows ((times drawn) × sample weight) and the
/// number of distinct copies drawn (what the sample-count limits count).
#[derive(Clone, Debug, Default)]
pub struct Bag {
    points: Vec<u32>,
    /// Per point: copies drawn, blind-spot and safe weight.
    rows: Vec<Totals>,
}

impl Bag {
    /// Total training weight and rows drawn (tests and diagnostics).
    pub fn totals(&self) -> (f64, u64) {
        (
            self.rows.iter().map(|t| t.pos + t.neg).sum(),
            self.rows.iter().map(|t| u64::from(t.count)).sum(),
        )
    }

    /// Fills the bag from the drawable rows' (times drawn, distinct copies
    /// drawn), given each row's index and copies: points in ascending
    /// order, each summing its rows in ascending order.
    fn fill(&mut self, rows: &Drawable, drawn: impl Fn(usize, &DrawableRow) -> (u32, u32)) {
        // Every point's slot written, and kept when drawn: no branch on
        // which points were drawn (that is random).
        let n = rows.points.len();
        self.points.resize(n, 0);
        self.rows.resize(n, Totals::default());
        let mut kept = 0;
        let mut start = 0;
        for &(p, end) in &rows.points {
            let mut a = Totals::default();
            for (i, r) in rows.rows[start..end as usize].iter().enumerate() {
                let (times, distinct) = drawn(start + i, r);
                let times = f64::from(times);
                // One of the two weights is 0: the sum gains exactly 0.
                a.pos += times * r.pos;
                a.neg += times * r.neg;
                a.count += distinct;
            }
            start = end as usize;
            self.points[kept] = p;
            self.rows[kept] = a;
            kept += usize::from(a.count > 0);
        }
        self.points.truncate(kept);
        self.rows.truncate(kept);
    }
}

/// The pooled rows a bootstrap can draw into a tree (at least one copy,
/// weight above 0), grouped by point.
#[derive(Default)]
struct Drawable {
    /// By point, ascending within one.
    rows: Vec<DrawableRow>,
    /// (point, end of its entries in `rows`), ascending.
    points: Vec<(u32, u32)>,
}

/// A pooled row as a bootstrap draws it: its copies `c0..c1` and its sample
/// weight as blind-spot or safe weight (the other 0).
#[derive(Clone, Copy)]
struct DrawableRow {
    c0: u32,
    c1: u32,
    pos: f64,
    neg: f64,
}

impl Drawable {
    /// Rows of weight 0 are drawn (they are copies among the others) but
    /// neither weigh nor count in the tree, so they are left out here.
    fn new(data: &Binned, end: &[u32]) -> Drawable {
        let mut d = Drawable::default();
        for &r in &data.by_point {
            let r = r as usize;
            let c0 = if r == 0 { 0 } else { end[r - 1] };
            let w = data.w[r];
            if end[r] == c0 || w <= 0.0 {
                continue;
            }
            let p = data.point[r];
            if d.points.last().is_none_or(|&(q, _)| q != p) {
                d.points.push((p, d.rows.len() as u32));
            }
            let (pos, neg) = if data.y[r] { (w, 0.0) } else { (0.0, w) };
            d.rows.push(DrawableRow {
                c0,
                c1: end[r],
                pos,
                neg,
            });
            d.points.last_mut().expect("pushed above").1 = d.rows.len() as u32;
        }
        d
    }
}

/// Draws bootstraps over pooled rows with multiplicities (copies).
pub struct Bootstrap {
    /// The copies of pooled row `r` are `end[r - 1]..end[r]` (from 0 for
    /// the first).
    end: Vec<u32>,
    /// Times each copy was drawn: in 16 bits when there are fewer than 2^16
    /// copies (no count can then exceed 16 bits, and the counters stay in
    /// the L1 cache), else in 32.
    hits: Hits,
    drawable: Drawable,
    /// The draw per pooled row, where rows have many copies each
    /// ([`pooled`]); else every copy is drawn.
    pooled: Option<pooled::PooledDraw>,
}

enum Hits {
    Small(Vec<u16>),
    Large(Vec<u32>),
}

impl Bootstrap {
    pub fn new(data: &Binned, pool_mult: &[u64]) -> Bootstrap {
        Self::with_pooled(data, pool_mult, None)
    }

    /// [`Bootstrap::new`], drawing per pooled row or per copy as `pooled`
    /// says, or whichever is faster (`None`).
    pub(crate) fn with_pooled(data: &Binned, pool_mult: &[u64], pooled: Option<bool>) -> Bootstrap {
        let mut end = Vec::with_capacity(pool_mult.len());
        let mut at = 0u64;
        for &m in pool_mult {
            at += m;
            end.push(u32::try_from(at).expect("fewer than 2^32 copies"));
        }
        let n = at as usize;
        let drawable = Drawable::new(data, &end);
        let pooled = match pooled {
            _ if n == 0 => None,
            Some(false) => None,
            Some(true) => Some(pooled::PooledDraw::new(&drawable, n as u32)),
            None => pooled::PooledDraw::worthwhile_for(&drawable, n as u32)
                .then(|| pooled::PooledDraw::new(&drawable, n as u32)),
        };
        Bootstrap {
            drawable,
            end,
            hits: match (&pooled, n < 1 << 16) {
                (Some(_), _) => Hits::Small(Vec::new()),
                (None, true) => Hits::Small(vec![0; n]),
                (None, false) => Hits::Large(vec![0; n]),
            },
            pooled,
        }
    }

    /// `N` draws with replacement from the `N` copies, as scikit-learn's
    /// bootstrap; `seed` fixes them.
    pub fn draw(&mut self, seed: u64, bag: &mut Bag) {
        let mut s = Stream::new(seed);
        if let Some(p) = &mut self.pooled {
            p.draw(&mut s);
            let (times, distinct) = (&p.times, &p.distinct);
            bag.fill(&self.drawable, |r, _| (times[r], distinct[r]));
            return;
        }
        match &mut self.hits {
            Hits::Small(hits) => per_copy(&mut s, hits, &self.drawable, bag),
            Hits::Large(hits) => per_copy(&mut s, hits, &self.drawable, bag),
        }
    }

    /// Every copy once (no bootstrap): weight = copies × sample weight.
    pub fn all(&mut self, bag: &mut Bag) {
        bag.fill(&self.drawable, |_, r| {
            let copies = r.c1 - r.c0;
            (copies, copies)
        });
    }

    fn is_empty(&self) -> bool {
        self.end.last().is_none_or(|&n| n == 0)
    }
}

/// `count` draws uniform in `0..n`, each passed to `hit`: four 16-bit or
/// three 21-bit draws from each 64-bit output where `n` allows, then two
/// 32-bit ones, or one of 64 bits when `n` needs them.
#[inline]
fn uniform_draws(s: &mut Stream, n: usize, count: usize, mut hit: impl FnMut(usize)) {
    let mut left = count;
    let Ok(n32) = u32::try_from(n) else {
        for _ in 0..count {
            hit(s.below(n as u64) as usize);
        }
        return;
    };
    if n < 1 << 16 {
        if Stream::lanes_worthwhile::<4>(n32) {
            let lanes = Lanes::<4>::new(n32);
            while left >= 4 {
                for c in s.lanes(&lanes) {
                    hit(c as usize);
                }
                left -= 4;
            }
        } else if n > 0 {
            let lanes = Lanes::<3>::new(n32);
            while left >= 3 {
                for c in s.lanes(&lanes) {
                    hit(c as usize);
                }
                left -= 3;
            }
        }
    }
    while left >= 2 {
        let (a, b) = s.below_pair(n32);
        hit(a as usize);
        hit(b as usize);
        left -= 2;
    }
    if left == 1 {
        hit(s.below_pair(n32).0 as usize);
    }
}

/// Draws every copy, counting its hits in `hits`, and fills `bag` from them.
fn per_copy<H>(s: &mut Stream, hits: &mut [H], rows: &Drawable, bag: &mut Bag)
where
    H: Copy + Into<u32> + From<u8> + std::ops::AddAssign,
{
    hits.fill(H::from(0));
    let n = hits.len();
    uniform_draws(s, n, n, |c| hits[c] += H::from(1));
    tally(rows, hits, bag);
}

/// Fills `bag` from the copies' hit counts: per pooled row, times drawn
/// and distinct copies drawn.
fn tally<H: Copy + Into<u32>>(rows: &Drawable, hits: &[H], bag: &mut Bag) {
    bag.fill(rows, |_, r| {
        let (c0, c1) = (r.c0 as usize, r.c1 as usize);
        if c1 == c0 + 1 {
            // One copy (every DS row): no loop.
            let h: u32 = hits[c0].into();
            return (h, u32::from(h > 0));
        }
        hits[c0..c1].iter().fold((0, 0), |(times, distinct), &h| {
            let h: u32 = h.into();
            (times + h, distinct + u32::from(h > 0))
        })
    });
}

// ---------------------------------------------------------------------------
// Growing one tree.

const LEAF: u32 = u32::MAX;

/// Settings that decide a node's split (the rest only decide whether a
/// node is split: see [`Cut`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GrowParams {
    pub criterion: Criterion,
    pub min_samples_leaf: u32,
    pub max_features: usize,
}

/// One node of a tree being grown, with what cutting and best-first need.
/// (What routing a point reads comes first, in one cache line.)
#[derive(Clone, Copy, Debug)]
#[repr(C)]
struct GNode {
    /// Split feature, [`LEAF`] for a leaf or a node not searched yet.
    feature: u32,
    /// Rows with a bin `<= bin` go left (`x <= threshold`).
    bin: u32,
    left: u32,
    right: u32,
    /// Whether the split search ran on the node.
    searched: bool,
    threshold: f64,
    parent: u32,
    /// 0 = root, 1 = left child, 2 = right child.
    side: u8,
    depth: u32,
    /// Rows drawn (the sample-count limits' unit).
    count: u32,
    pos: f64,
    neg: f64,
    /// Weighted impurity decrease of the split (0 for a leaf).
    gain: f64,
    /// The node's row set ([`Range`]).
    range: u32,
    /// The node's feature-draw stream.
    seed: u64,
}

impl GNode {
    /// A node not searched yet.
    fn unsearched(parent: u32, side: u8, depth: u32, t: Totals, range: u32, seed: u64) -> GNode {
        GNode {
            feature: LEAF,
            bin: 0,
            left: LEAF,
            right: LEAF,
            searched: false,
            threshold: 0.0,
            parent,
            side,
            depth,
            count: t.count,
            pos: t.pos,
            neg: t.neg,
            gain: 0.0,
            range,
            seed,
        }
    }

    fn value(&self) -> f64 {
        self.pos / (self.pos + self.neg)
    }
}

/// A tree grown as far as some cuts needed it; parents before children
/// (node ids in the order nodes were created, root 0).
#[derive(Clone, Debug, Default)]
pub struct Grown {
    nodes: Vec<GNode>,
}

/// A configuration's limits applied to a grown tree.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cut {
    pub max_depth: Option<u32>,
    pub min_samples_split: u32,
    pub max_leaf_nodes: Option<u32>,
}

#[derive(Clone, Copy, Debug, Default)]
struct Totals {
    count: u32,
    pos: f64,
    neg: f64,
}

impl Totals {
    fn w(&self) -> f64 {
        self.pos + self.neg
    }

    /// Adds `t` (rows, then blind-spot and safe weight, each in turn).
    #[inline]
    fn add(&mut self, t: &Totals) {
        self.count += t.count;
        self.pos += t.pos;
        self.neg += t.neg;
    }
}

fn impurity(c: Criterion, t: Totals) -> f64 {
    let w = t.w();
    if w <= 0.0 {
        return 0.0;
    }
    two_class_impurity(c, t.pos / w, t.neg / w)
}

/// Weighted impurity of a child (`w × impurity`), lower is better.
fn child_cost(c: Criterion, t: Totals) -> f64 {
    t.w() * impurity(c, t)
}

/// A node's rows on one feature that share a bin: the bin and their sums.
/// Laid out without padding, so that a histogram of them is zeroed and
/// copied in plain 8-byte words.
#[derive(Clone, Copy, Default)]
#[repr(C)]
struct Bin {
    code: u32,
    count: u32,
    pos: f64,
    neg: f64,
}

impl Bin {
    fn new(code: u32, t: Totals) -> Bin {
        Bin {
            code,
            count: t.count,
            pos: t.pos,
            neg: t.neg,
        }
    }

    fn totals(&self) -> Totals {
        Totals {
            count: self.count,
            pos: self.pos,
            neg: self.neg,
        }
    }
}

/// Scratch space reused by every tree of a cell.
#[derive(Default)]
pub struct Workspace {
    /// The bag's points' bins, feature-major, so that the split search
    /// reads them in bag order.
    codes: Vec<u32>,
    /// Row sets of the nodes searched on this bag, by any tree: bag
    /// positions `idx[start..end]` and routed points `ridx[rstart..rend]`,
    /// each in ascending order (children are written, stably, after their
    /// parent), so a row set's sums do not depend on which tree made it.
    idx: Vec<u32>,
    ridx: Vec<u32>,
    /// Per bag position, its point's place among the routed points, or
    /// their count (a slot nothing reads) when it is not routed; empty when
    /// every routed point goes down `ridx` ([`Bagged::routing`]).
    bag_routed: Vec<u32>,
    ranges: Vec<Range>,
    /// Per range and feature, its nonempty bins in `bin_store` (offset,
    /// length; offset `u32::MAX` = not computed yet).
    range_bins: Vec<(u32, u32)>,
    bin_store: Vec<Bin>,
    /// The splits of ranges taken so far, as lists through `next`.
    memo: Vec<SplitMemo>,
    /// Per range and criterion, the search with the smallest
    /// `min_samples_leaf` run on it so far ([`Searched`]).
    searched: Vec<[Searched; 2]>,
    sorted: Vec<(u32, u32)>,
    perm: Vec<usize>,
    spill: Vec<u32>,
    /// The node buffer of the last tree dropped, for the next one.
    spare: Vec<GNode>,
}

/// A set of rows some node holds.
#[derive(Clone, Copy)]
struct Range {
    start: u32,
    end: u32,
    rstart: u32,
    rend: u32,
    /// First of the range's splits in `memo`, `u32::MAX` for none.
    splits: u32,
}

/// The outcome of a split search on a range under `min_samples_leaf =
/// msl` (0: none run). It is also the outcome under any larger `m` when it
/// found no split, or a split leaving at least `m` rows on each side: the
/// candidates valid under `m` are a subset of those valid under `msl`, the
/// feature draws are the range's own, so the search under `m` stops at the
/// same feature and its best candidate is the same one.
#[derive(Clone, Copy, Default)]
struct Searched {
    msl: u32,
    split: Option<Split>,
}

impl Searched {
    /// The outcome under `msl` for a node of `count` rows, if this one
    /// decides it.
    fn answers(&self, msl: u32, count: u32) -> Option<Option<Split>> {
        if self.msl == 0 || self.msl > msl {
            return None;
        }
        match self.split {
            None => Some(None),
            Some(s) if s.left.count.min(count - s.left.count) >= msl => Some(Some(s)),
            Some(_) => None,
        }
    }
}

/// A split taken of a range, and the ranges of its two sides.
#[derive(Clone, Copy)]
struct SplitMemo {
    feature: u32,
    bin: u32,
    left: u32,
    right: u32,
    next: u32,
}

#[derive(Clone, Copy)]
struct Split {
    feature: usize,
    bin: u32,
    threshold: f64,
    cost: f64,
    left: Totals,
    /// The right side's sums, added up from its own bins (not the node's
    /// less the left side's, whose rounding would leave a side with no
    /// blind-spot weight a trace of it, so impure, and split on).
    right: Totals,
}

/// One bag, and the node row sets its trees have searched. The trees of
/// all (criterion, min_samples_leaf) groups grown on one bag start from
/// the same root with the same streams, so until their splits differ they
/// hold the same nodes: a node's per-feature bins and its partition are
/// computed once, by whichever tree reaches it first, and reused by the
/// others.
pub struct Bagged<'a> {
    data: &'a Binned,
    bag: &'a Bag,
    ws: &'a mut Workspace,
    /// Feature-major bins of the points routed down the trees as they grow.
    routed: &'a [u32],
    /// Whether the trees are grown only for the routed points' predictions:
    /// then a depth-first cut leaves a node no routed point reaches
    /// unsearched, as nothing read from the tree depends on it.
    routed_only: bool,
    /// Whether the routed points drawn into the bag are read off the bag's
    /// own row sets (`ws.bag_routed`), so that only the others go down
    /// `ridx`.
    via_bag: bool,
    root: Totals,
    /// The trees' `max_features` (the same for all).
    max_features: Option<usize>,
}

impl<'a> Bagged<'a> {
    /// A bag whose trees are grown in full (as far as the cuts reach).
    pub fn new(data: &'a Binned, bag: &'a Bag, ws: &'a mut Workspace) -> Self {
        Self::with_routed(data, bag, ws, &[], None)
    }

    /// A bag whose trees serve only to predict the points `routed`: their
    /// bins, feature-major (`routed[f * n + k]` for point `k` of `n`), sent
    /// down every split so that [`Growing::routed_leaves`] tells where
    /// each ends. Depth-first cuts grow only the nodes some routed point
    /// reaches (best-first cuts need every frontier node's gain, and grow
    /// them all).
    ///
    /// `points` are the routed points' ids, ascending, when many of them
    /// may be in the bag (all-labels cells, where a state's labels fall in
    /// every fold), or empty. Given them, the routed points drawn into the
    /// bag are read off the bag's own row sets, and only the others are
    /// partitioned down the splits beside them; every node holding bag rows
    /// then counts as reached. Either way the routed points end in the
    /// same leaves.
    pub fn routing(
        data: &'a Binned,
        bag: &'a Bag,
        ws: &'a mut Workspace,
        routed: &'a [u32],
        points: &[u32],
    ) -> Self {
        Self::with_routed(data, bag, ws, routed, Some(points))
    }

    fn with_routed(
        data: &'a Binned,
        bag: &'a Bag,
        ws: &'a mut Workspace,
        routed: &'a [u32],
        points: Option<&[u32]>,
    ) -> Self {
        let m = bag.points.len();
        let d = data.n_features;
        let n_routed = routed.len() / d;
        ws.codes.clear();
        for f in 0..d {
            let col = &data.codes[f * data.n..(f + 1) * data.n];
            ws.codes.extend(bag.points.iter().map(|&p| col[p as usize]));
        }
        ws.idx.clear();
        ws.idx.extend(0..m as u32);
        ws.ridx.clear();
        ws.bag_routed.clear();
        let via_bag = match points {
            Some(points) if !points.is_empty() => {
                assert_eq!(points.len(), n_routed, "one point id per routed point");
                // Both lists ascend: one merge.
                ws.bag_routed.resize(m, n_routed as u32);
                let mut pos = 0;
                for (k, &p) in points.iter().enumerate() {
                    while pos < m && bag.points[pos] < p {
                        pos += 1;
                    }
                    if pos < m && bag.points[pos] == p {
                        ws.bag_routed[pos] = k as u32;
                    } else {
                        ws.ridx.push(k as u32);
                    }
                }
                true
            }
            _ => {
                ws.ridx.extend(0..n_routed as u32);
                false
            }
        };
        ws.ranges.clear();
        ws.range_bins.clear();
        ws.bin_store.clear();
        ws.memo.clear();
        ws.searched.clear();
        ws.searched.push(Default::default());
        ws.ranges.push(Range {
            start: 0,
            end: m as u32,
            rstart: 0,
            rend: ws.ridx.len() as u32,
            splits: u32::MAX,
        });
        ws.range_bins.resize(d, (u32::MAX, 0));
        let mut root = Totals::default();
        for t in &bag.rows {
            root.add(t);
        }
        Bagged {
            data,
            bag,
            ws,
            routed,
            routed_only: points.is_some(),
            via_bag,
            root,
            max_features: None,
        }
    }

    /// A tree of this bag, with `seed` deciding every node's feature draws;
    /// nothing searched yet.
    ///
    /// All trees of one bag must search the same number of features (their
    /// searches are shared: [`Searched`]).
    pub fn tree(&mut self, params: &GrowParams, seed: u64) -> Growing<'_, 'a> {
        assert!(
            *self.max_features.get_or_insert(params.max_features) == params.max_features,
            "the trees of one bag search the same number of features"
        );
        let mut tree = Grown {
            nodes: std::mem::take(&mut self.ws.spare),
        };
        tree.nodes.clear();
        if !self.ws.idx.is_empty() {
            tree.nodes.push(GNode::unsearched(0, 0, 0, self.root, 0, seed));
        }
        Growing {
            bagged: self,
            params: *params,
            tree,
        }
    }

    /// The nonempty bins of feature `f` in range `r`, ascending: their place
    /// in `ws.bin_store`, computed the first time they are asked for.
    fn bins(&mut self, r: usize, f: usize) -> (usize, usize) {
        let d = self.data.n_features;
        let (at, len) = self.ws.range_bins[r * d + f];
        if at != u32::MAX {
            return (at as usize, len as usize);
        }
        let ws = &mut *self.ws;
        let at = ws.bin_store.len();
        let Range { start, end, .. } = ws.ranges[r];
        let (s, e) = (start as usize, end as usize);
        let n_bins = self.data.values[f].len();
        let rows = &self.bag.rows;
        let m = rows.len();
        let col = &ws.codes[f * m..(f + 1) * m];
        if n_bins <= 2 * (e - s) {
            // The histogram is built where its nonempty bins are kept, then
            // compacted in place.
            ws.bin_store.resize(at + n_bins, Bin::default());
            let hist = &mut ws.bin_store[at..];
            // Rows of one bin often follow each other (points are in
            // lattice order): their sums are kept in registers until the
            // bin changes rather than stored and reloaded per row. Each bin
            // still adds its rows in ascending order, from 0.
            let mut cur = col[ws.idx[s] as usize] as usize;
            let mut acc = Totals::default();
            for &k in &ws.idx[s..e] {
                let k = k as usize;
                let c = col[k] as usize;
                if c != cur {
                    hist[cur] = Bin::new(0, acc);
                    cur = c;
                    acc = hist[c].totals();
                }
                acc.add(&rows[k]);
            }
            hist[cur] = Bin::new(0, acc);
            // Every bin moved down, kept when nonempty: no branch on which
            // bins the node holds (a bin is read before any write reaches
            // it, as `kept <= c`).
            let mut kept = 0;
            for c in 0..n_bins {
                let b = hist[c];
                hist[kept] = Bin { code: c as u32, ..b };
                kept += usize::from(b.count > 0);
            }
            ws.bin_store.truncate(at + kept);
        } else {
            // More bins than half the rows (small nodes, or features with
            // many values): sort the rows by bin (and by position, so each
            // bin sums its rows in the same order as the histogram does).
            ws.sorted.clear();
            ws.sorted
                .extend(ws.idx[s..e].iter().map(|&k| (col[k as usize], k)));
            ws.sorted.sort_unstable();
            if let Some(&(first, _)) = ws.sorted.first() {
                let (mut cur, mut acc) = (first, Totals::default());
                for &(c, k) in &ws.sorted {
                    if c != cur {
                        ws.bin_store.push(Bin::new(cur, acc));
                        (cur, acc) = (c, Totals::default());
                    }
                    acc.add(&rows[k as usize]);
                }
                ws.bin_store.push(Bin::new(cur, acc));
            }
        }
        let len = ws.bin_store.len() - at;
        ws.range_bins[r * d + f] = (at as u32, len as u32);
        (at, len)
    }

    /// The ranges of the two sides of range `r` split at (`f`, `bin`),
    /// written the first time that split is taken.
    fn split(&mut self, r: usize, f: usize, bin: u32) -> (u32, u32) {
        let ws = &mut *self.ws;
        let mut s = ws.ranges[r].splits;
        while s != u32::MAX {
            let m = ws.memo[s as usize];
            if m.feature as usize == f && m.bin == bin {
                return (m.left, m.right);
            }
            s = m.next;
        }
        let Range {
            start,
            end,
            rstart,
            rend,
            splits,
        } = ws.ranges[r];
        let m = self.bag.rows.len();
        let (a, b, c) = partition(
            &mut ws.idx,
            &mut ws.spill,
            &ws.codes[f * m..(f + 1) * m],
            bin,
            start..end,
        );
        let n_routed = self.routed.len() / self.data.n_features;
        let rcol = &self.routed[f * n_routed..(f + 1) * n_routed];
        let (ra, rb, rc) = partition(&mut ws.ridx, &mut ws.spill, rcol, bin, rstart..rend);
        let left = ws.ranges.len() as u32;
        for (start, end, rstart, rend) in [(a, b, ra, rb), (b, c, rb, rc)] {
            ws.ranges.push(Range {
                start,
                end,
                rstart,
                rend,
                splits: u32::MAX,
            });
        }
        let d = self.data.n_features;
        ws.range_bins.resize(ws.ranges.len() * d, (u32::MAX, 0));
        ws.searched.resize(ws.ranges.len(), Default::default());
        ws.memo.push(SplitMemo {
            feature: f as u32,
            bin,
            left,
            right: left + 1,
            next: splits,
        });
        ws.ranges[r].splits = ws.memo.len() as u32 - 1;
        (left, left + 1)
    }
}

/// Appends the entries `idx[rows]` whose bin in `col` is at most `bin`,
/// then the others: each side keeps the ascending order of its parent
/// (stable). Returns where the left side starts, where the right side
/// starts and where it ends. Branch-free (the side a row goes to is data,
/// and would mispredict): every row is written to both places, and only
/// the right place's end moves on.
pub(crate) fn partition(
    idx: &mut Vec<u32>,
    spill: &mut Vec<u32>,
    col: &[u32],
    bin: u32,
    rows: std::ops::Range<u32>,
) -> (u32, u32, u32) {
    let (s, e) = (rows.start as usize, rows.end as usize);
    let n = e - s;
    let first = idx.len();
    idx.resize(first + n, 0);
    if spill.len() < n {
        spill.resize(n, 0);
    }
    let (head, tail) = idx.split_at_mut(first);
    let (dst, spill) = (&mut tail[..n], &mut spill[..n]);
    let (mut l, mut r) = (0, 0);
    for &k in &head[s..e] {
        let left = usize::from(col[k as usize] <= bin);
        dst[l] = k;
        spill[r] = k;
        l += left;
        r += 1 - left;
    }
    dst[l..].copy_from_slice(&spill[..r]);
    (first as u32, (first + l) as u32, (first + n) as u32)
}

/// A leaf's routed points: bag positions `start..end` (read through
/// [`RoutedPoints`]) and routed points `rstart..rend` of `ridx`.
#[derive(Clone, Copy, Debug)]
struct LeafSpan {
    node: usize,
    start: u32,
    end: u32,
    rstart: u32,
    rend: u32,
}

/// The lists [`LeafSpan`]s index.
struct RoutedPoints<'w> {
    idx: &'w [u32],
    bag_routed: &'w [u32],
    ridx: &'w [u32],
    n_routed: u32,
}

impl RoutedPoints<'_> {
    /// The routed points of a leaf, as places among the routed points, with
    /// [`RoutedPoints::dummy`] for each of its bag rows that is not routed.
    fn of(&self, s: &LeafSpan) -> impl Iterator<Item = u32> + '_ {
        let (bagged, others) = self.split(s);
        let bagged = bagged.iter().map(|&pos| self.bag_routed[pos as usize]);
        bagged.chain(others.iter().copied())
    }

    /// A leaf's bag positions (their places: `bag_routed`) and its other
    /// routed points' places.
    fn split(&self, s: &LeafSpan) -> (&[u32], &[u32]) {
        (
            &self.idx[s.start as usize..s.end as usize],
            &self.ridx[s.rstart as usize..s.rend as usize],
        )
    }

    /// The place that stands for "not routed" (one past the last).
    fn dummy(&self) -> u32 {
        self.n_routed
    }
}

/// A tree on one bag, grown on demand: a node's split is searched the
/// first time a cut asks whether it is split. A node's split depends only
/// on its rows and its stream, so the order in which cuts grow the tree
/// changes nothing (docs in the module header).
pub struct Growing<'b, 'a> {
    bagged: &'b mut Bagged<'a>,
    params: GrowParams,
    tree: Grown,
}

impl Drop for Growing<'_, '_> {
    /// Hands the node buffer on to the bag's next tree.
    fn drop(&mut self) {
        self.bagged.ws.spare = std::mem::take(&mut self.tree.nodes);
    }
}

impl Growing<'_, '_> {
    /// The tree as grown so far.
    pub fn tree(&self) -> &Grown {
        &self.tree
    }

    /// Per node not split (yet) that some routed point reaches, the
    /// routed points that end there, ascending.
    pub fn routed_leaves(&self) -> impl Iterator<Item = (usize, Vec<u32>)> + '_ {
        let routed = self.routed_points();
        self.routed_leaf_spans().filter_map(move |s| {
            let mut ks: Vec<u32> = routed.of(&s).filter(|&k| k < routed.dummy()).collect();
            ks.sort_unstable();
            (!ks.is_empty()).then_some((s.node, ks))
        })
    }

    /// Per node not split (yet) that some routed point may reach, where its
    /// routed points are ([`RoutedPoints::of`]).
    fn routed_leaf_spans(&self) -> impl Iterator<Item = LeafSpan> + '_ {
        let (ws, via_bag) = (&*self.bagged.ws, self.bagged.via_bag);
        self.tree
            .nodes
            .iter()
            .enumerate()
            .filter(|(_, g)| g.feature == LEAF)
            .map(move |(i, g)| {
                let r = ws.ranges[g.range as usize];
                let (start, end) = if via_bag { (r.start, r.end) } else { (0, 0) };
                LeafSpan {
                    node: i,
                    start,
                    end,
                    rstart: r.rstart,
                    rend: r.rend,
                }
            })
            .filter(|s| s.start < s.end || s.rstart < s.rend)
    }

    /// Where the leaves' spans point into.
    fn routed_points(&self) -> RoutedPoints<'_> {
        let ws = &*self.bagged.ws;
        RoutedPoints {
            idx: &ws.idx,
            bag_routed: &ws.bag_routed,
            ridx: &ws.ridx,
            n_routed: (self.bagged.routed.len() / self.bagged.data.n_features) as u32,
        }
    }

    /// Whether node `i` matters to what is read off the tree: always, unless
    /// the tree serves only its routed points and none reaches the node
    /// (when routed points are read off the bag, any node with bag rows
    /// counts as reached).
    fn reached(&self, i: usize) -> bool {
        let r = &self.bagged.ws.ranges[self.tree.nodes[i].range as usize];
        !self.bagged.routed_only || r.rstart < r.rend || (self.bagged.via_bag && r.start < r.end)
    }

    /// Whether node `i` is split under `cut`, searching it if needed.
    fn can_split(&mut self, i: usize, cut: &Cut) -> bool {
        let g = &self.tree.nodes[i];
        if cut.max_depth.is_some_and(|d| g.depth >= d) || g.count < cut.min_samples_split {
            return false;
        }
        self.search(i);
        self.tree.nodes[i].feature != LEAF
    }

    /// Searches node `i` once: a split, with its two children created (not
    /// searched), or a leaf.
    fn search(&mut self, i: usize) {
        let node = self.tree.nodes[i];
        if node.searched {
            return;
        }
        self.tree.nodes[i].searched = true;
        let tot = Totals {
            count: node.count,
            pos: node.pos,
            neg: node.neg,
        };
        let r = node.range as usize;
        let range = self.bagged.ws.ranges[r];
        let min_split = (2 * self.params.min_samples_leaf).max(2);
        // Pure, or one point (all rows share their features, so no feature
        // splits it), or too few rows for two leaves: a leaf.
        if tot.pos <= 0.0 || tot.neg <= 0.0 || range.end - range.start < 2 || tot.count < min_split {
            return;
        }
        // Another tree of the bag may have searched this range already.
        let msl = self.params.min_samples_leaf.max(1);
        let c = self.params.criterion as usize;
        let known = self.bagged.ws.searched[r][c];
        let found = match known.answers(msl, tot.count) {
            Some(found) => found,
            None => {
                let found = self.best_split(r, tot, node.seed);
                if known.msl == 0 || msl < known.msl {
                    self.bagged.ws.searched[r][c] = Searched { msl, split: found };
                }
                found
            }
        };
        let Some(split) = found else {
            return;
        };
        let (lr, rr) = self.bagged.split(r, split.feature, split.bin);
        let right = split.right;
        let id = self.tree.nodes.len() as u32;
        let child = |side: u8, t: Totals, range: u32| {
            GNode::unsearched(
                i as u32,
                side,
                node.depth + 1,
                t,
                range,
                derive(node.seed, u64::from(side)),
            )
        };
        self.tree.nodes.push(child(1, split.left, lr));
        self.tree.nodes.push(child(2, right, rr));
        let g = &mut self.tree.nodes[i];
        g.feature = split.feature as u32;
        g.bin = split.bin;
        g.threshold = split.threshold;
        g.gain = child_cost(self.params.criterion, tot) - split.cost;
        g.left = id;
        g.right = id + 1;
    }

    fn best_split(&mut self, r: usize, tot: Totals, node_seed: u64) -> Option<Split> {
        let data = self.bagged.data;
        let params = self.params;
        let d = data.n_features;
        let mut perm = std::mem::take(&mut self.bagged.ws.perm);
        perm.clear();
        perm.extend(0..d);
        let mut rng = Stream::new(node_seed);
        // The best candidate so far: feature, the codes of the node's bins
        // on either side of the threshold, cost and left-side sums. Its
        // threshold is worked out for the winner only, after the scan.
        let mut best: Option<(usize, u32, u32, f64, Totals)> = None;
        let msl = params.min_samples_leaf.max(1);
        for i in 0..d {
            let j = i + rng.below((d - i) as u64) as usize;
            perm.swap(i, j);
            let f = perm[i];
            let (at, len) = self.bagged.bins(r, f);
            let bins = &self.bagged.ws.bin_store[at..at + len];
            // Scan the thresholds between consecutive bins present in the node.
            let mut left = Totals::default();
            for k in 0..bins.len().saturating_sub(1) {
                left.add(&bins[k].totals());
                if left.count < msl {
                    continue;
                }
                let right = Totals {
                    count: tot.count - left.count,
                    pos: tot.pos - left.pos,
                    neg: tot.neg - left.neg,
                };
                if right.count < msl {
                    break;
                }
                let cost = child_cost(params.criterion, left) + child_cost(params.criterion, right);
                if best.is_none_or(|b| cost < b.3) {
                    best = Some((f, bins[k].code, bins[k + 1].code, cost, left));
                }
            }
            if i + 1 >= params.max_features && best.is_some() {
                break;
            }
        }
        self.bagged.ws.perm = perm;
        best.map(|(feature, lo_code, hi_code, cost, left)| {
            let v = &data.values[feature];
            let (lo, hi) = (v[lo_code as usize], v[hi_code as usize]);
            // Halves first, as scikit-learn: `lo + hi` overflows to
            // infinity near f64::MAX (and is the same midpoint everywhere
            // else).
            let mut threshold = lo / 2.0 + hi / 2.0;
            if threshold >= hi {
                // Adjacent floats: the midpoint rounded up onto `hi`
                // (scikit-learn then takes `lo`).
                threshold = lo;
            }
            // Rows go left when `x <= threshold`, as in scikit-learn: in
            // bins, when the bin is at most the last one not above the
            // threshold. That is the node's `lo` bin for the node's rows,
            // and decides the rows with values between `lo` and `hi` that
            // the node lacks, the one at the midpoint itself going left.
            // `v[lo] <= threshold < v[hi]`: only the values between them
            // (none, between a lattice's adjacent values) are searched.
            let bin = lo_code
                + v[lo_code as usize + 1..hi_code as usize].partition_point(|&u| u <= threshold) as u32;
            let mut right = Totals::default();
            let (at, len) = self.bagged.bins(r, feature);
            for b in &self.bagged.ws.bin_store[at..at + len] {
                if b.code > bin {
                    right.add(&b.totals());
                }
            }
            Split {
                feature,
                bin,
                threshold,
                cost,
                left,
                right,
            }
        })
    }

    /// Which nodes stay split under `cut`, growing the tree where the cut
    /// reaches nodes not searched yet: the nodes within `max_depth` and
    /// `min_samples_split`, and with `max_leaf_nodes` the first
    /// `max_leaf_nodes - 1` expansions of best-first growth (largest gain
    /// first, ties to the node first in pre-order). `expanded` is sized to
    /// the tree as grown when this returns.
    pub fn cut_into(&mut self, cut: &Cut, expanded: &mut Vec<bool>, frontier: &mut Vec<usize>) {
        expanded.clear();
        frontier.clear();
        if self.tree.nodes.is_empty() {
            return;
        }
        let mark = |expanded: &mut Vec<bool>, n: usize, i: usize| {
            if expanded.len() < n {
                expanded.resize(n, false);
            }
            expanded[i] = true;
        };
        match cut.max_leaf_nodes {
            None => {
                // Depth first; a node's children exist once it is split.
                frontier.push(0);
                while let Some(i) = frontier.pop() {
                    if self.reached(i) && self.can_split(i, cut) {
                        mark(expanded, self.tree.nodes.len(), i);
                        let g = &self.tree.nodes[i];
                        frontier.push(g.right as usize);
                        frontier.push(g.left as usize);
                    }
                }
            }
            Some(max_leaves) => {
                if self.can_split(0, cut) {
                    frontier.push(0);
                }
                let mut leaves = 1;
                while leaves < max_leaves.max(1) && !frontier.is_empty() {
                    let tree = &self.tree;
                    let mut best = 0;
                    for k in 1..frontier.len() {
                        let (a, b) = (&tree.nodes[frontier[k]], &tree.nodes[frontier[best]]);
                        if a.gain > b.gain
                            || (a.gain == b.gain && tree.preorder_before(frontier[k], frontier[best]))
                        {
                            best = k;
                        }
                    }
                    let i = frontier.swap_remove(best);
                    mark(expanded, self.tree.nodes.len(), i);
                    leaves += 1;
                    let g = self.tree.nodes[i];
                    for c in [g.left as usize, g.right as usize] {
                        if self.can_split(c, cut) {
                            frontier.push(c);
                        }
                    }
                }
            }
        }
        expanded.resize(self.tree.nodes.len(), false);
    }
}

impl Grown {
    pub fn n_nodes(&self) -> usize {
        self.nodes.len()
    }

    /// Whether node `a` comes before node `b` in pre-order (left subtree
    /// first): an ancestor first, else the side taken where their paths
    /// part.
    fn preorder_before(&self, mut a: usize, mut b: usize) -> bool {
        if a == b {
            return false;
        }
        let depth = |i: usize| self.nodes[i].depth;
        while depth(a) > depth(b) {
            let up = self.nodes[a].parent as usize;
            if up == b {
                return false;
            }
            a = up;
        }
        while depth(b) > depth(a) {
            let up = self.nodes[b].parent as usize;
            if up == a {
                return true;
            }
            b = up;
        }
        while self.nodes[a].parent != self.nodes[b].parent {
            a = self.nodes[a].parent as usize;
            b = self.nodes[b].parent as usize;
        }
        self.nodes[a].side < self.nodes[b].side
    }

    /// Per node, the value a row reaching it gets under `expanded`: its own
    /// value where it is reached, its cut-off ancestor's value below a cut.
    /// `expanded` holds only nodes reachable through expanded nodes.
    pub(crate) fn cut_values(&self, expanded: &[bool], out: &mut Vec<f64>) {
        let n = self.nodes.len();
        out.clear();
        out.resize(n, 0.0);
        if n == 0 {
            return;
        }
        out[0] = self.nodes[0].value();
        for i in 0..n {
            let g = &self.nodes[i];
            if g.feature == LEAF {
                continue;
            }
            let (l, r) = (g.left as usize, g.right as usize);
            if expanded[i] {
                out[l] = self.nodes[l].value();
                out[r] = self.nodes[r].value();
            } else {
                out[l] = out[i];
                out[r] = out[i];
            }
        }
    }

    /// The node table of the tree cut to `expanded`, in pre-order.
    pub fn to_tree(&self, expanded: &[bool]) -> Tree {
        let mut nodes = Vec::new();
        if self.nodes.is_empty() {
            return Tree { nodes };
        }
        let mut stack: Vec<(usize, usize, u8)> = vec![(0, 0, 0)];
        while let Some((i, parent, side)) = stack.pop() {
            let id = nodes.len() as i32;
            match side {
                1 => nodes[parent].left = id,
                2 => nodes[parent].right = id,
                _ => {}
            }
            let g = &self.nodes[i];
            let split = expanded[i];
            nodes.push(Node {
                feature: if split { g.feature as i32 } else { -1 },
                threshold: if split { g.threshold } else { 0.0 },
                left: -1,
                right: -1,
                value: g.value(),
            });
            if split {
                let me = id as usize;
                stack.push((g.right as usize, me, 2));
                stack.push((g.left as usize, me, 1));
            }
        }
        Tree { nodes }
    }
}

// ---------------------------------------------------------------------------
// Forests for the study.

/// The cut of a configuration.
pub fn cut_of(p: &TreeParams) -> Cut {
    Cut {
        max_depth: p.max_depth.map(|d| d as u32),
        min_samples_split: p.min_samples_split as u32,
        max_leaf_nodes: p.max_leaf_nodes.map(|l| l as u32),
    }
}

pub(crate) fn grow_params(p: &TreeParams, max_features: usize) -> GrowParams {
    GrowParams {
        criterion: p.criterion,
        min_samples_leaf: p.min_samples_leaf as u32,
        max_features,
    }
}

/// Fits the forest of `params` on the rows' `multiplicity` (copies; 0 =
/// not trained on). Tree `t` uses the bootstrap and node streams of
/// `derive(seed, t)`.
pub fn fit(
    data: &Binned,
    multiplicity: &[u32],
    params: &TreeParams,
    max_features: MaxFeatures,
    bootstrap: bool,
    seed: u64,
) -> Forest {
    let mut boot = Bootstrap::new(data, &data.pool_multiplicity(multiplicity));
    if boot.is_empty() {
        return Forest::default();
    }
    let gp = grow_params(params, max_features.count(data.n_features));
    let cut = cut_of(params);
    let (mut bag, mut ws) = (Bag::default(), Workspace::default());
    let (mut expanded, mut frontier) = (Vec::new(), Vec::new());
    let mut trees = Vec::with_capacity(params.n_estimators);
    for t in 0..params.n_estimators {
        let tree_seed = derive(seed, t as u64);
        if bootstrap {
            boot.draw(derive(tree_seed, 0), &mut bag);
        } else {
            boot.all(&mut bag);
        }
        let mut bagged = Bagged::new(data, &bag, &mut ws);
        let mut growing = bagged.tree(&gp, derive(tree_seed, 1));
        growing.cut_into(&cut, &mut expanded, &mut frontier);
        if growing.tree().nodes.is_empty() {
            continue;
        }
        trees.push(growing.tree().to_tree(&expanded));
    }
    Forest { trees }
}

/// Cross-validation predictions of many configurations at once.
///
/// For fold `f` with training multiplicities `folds[f]`, returns per
/// configuration `P(blind spot)` of every input row (the caller scores the
/// rows it wants). Tree `t` of fold `f` uses the bootstrap of
/// `derive(derive(seed, f), t)` whatever the configuration, and one tree is
/// grown per (criterion, min_samples_leaf) group, as far as the group's
/// configurations reach, and cut back for each of them (see the module
/// docs).
pub fn cv_probabilities(
    data: &Binned,
    train: &[u32],
    scored: &[usize],
    configs: &[TreeParams],
    max_features: MaxFeatures,
    seed: u64,
) -> Vec<Vec<f64>> {
    let mtry = max_features.count(data.n_features);
    let mut boot = Bootstrap::new(data, &data.pool_multiplicity(train));
    if boot.is_empty() {
        return vec![vec![0.0; scored.len()]; configs.len()];
    }
    // Groups: configurations that share criterion and min_samples_leaf.
    let mut groups: Vec<(GrowParams, Vec<usize>)> = Vec::new();
    for (c, p) in configs.iter().enumerate() {
        let gp = grow_params(p, mtry);
        match groups.iter_mut().find(|g| g.0 == gp) {
            Some(g) => g.1.push(c),
            None => groups.push((gp, vec![c])),
        }
    }
    // Smaller min_samples_leaf first: its searches answer the larger ones'
    // on the ranges they share ([`Searched`]). (The order changes no result.)
    groups.sort_by_key(|(gp, _)| (gp.criterion as u8, gp.min_samples_leaf));
    let cuts: Vec<Cut> = configs.iter().map(cut_of).collect();
    // Scored rows with equal features share a prediction: predict each
    // point once.
    let mut distinct: Vec<usize> = scored.iter().map(|&i| data.point_of(i)).collect();
    distinct.sort_unstable();
    distinct.dedup();
    // Their bins, feature-major, routed down every tree as it grows.
    let routed: Vec<u32> = (0..data.n_features)
        .flat_map(|f| distinct.iter().map(move |&p| data.code(f, p)))
        .collect();
    // All-labels cells hold a state's labels in every fold, so most scored
    // points are in most bags: read them off the bags' row sets, and route
    // only the others ([`Bagged::routing`]). (Either way, the same leaves.)
    let mut is_trained = vec![false; data.n_points()];
    for (i, &m) in train.iter().enumerate() {
        is_trained[data.point_of(i)] |= m > 0;
    }
    let shared = distinct.iter().filter(|&&p| is_trained[p]).count();
    let points: Vec<u32> = if 2 * shared >= distinct.len() {
        distinct.iter().map(|&p| p as u32).collect()
    } else {
        Vec::new()
    };
    // One slot past the points: where bag rows not routed add up, unread.
    let mut sums = vec![vec![0.0; distinct.len() + 1]; configs.len()];
    let max_trees = configs.iter().map(|c| c.n_estimators).max().unwrap_or(0);
    let (mut bag, mut ws) = (Bag::default(), Workspace::default());
    let (mut values, mut frontier, mut leaves) = (Vec::new(), Vec::new(), Vec::new());
    let mut expanded: Vec<Vec<bool>> = vec![Vec::new(); configs.len()];
    for t in 0..max_trees {
        let tree_seed = derive(seed, t as u64);
        boot.draw(derive(tree_seed, 0), &mut bag);
        // One bag for every group, and the same node streams: the groups'
        // trees share the nodes they have in common.
        let mut bagged = Bagged::routing(data, &bag, &mut ws, &routed, &points);
        for (gp, members) in &groups {
            let members = || members.iter().copied().filter(|&c| t < configs[c].n_estimators);
            if members().next().is_none() {
                continue;
            }
            let mut growing = bagged.tree(gp, derive(tree_seed, 1));
            if growing.tree().nodes.is_empty() {
                continue;
            }
            // Grow as far as every member's cut reaches, then read each
            // member's values off the tree.
            for c in members() {
                growing.cut_into(&cuts[c], &mut expanded[c], &mut frontier);
            }
            // The tree's leaves are the same for every member.
            leaves.clear();
            leaves.extend(growing.routed_leaf_spans());
            let routed = growing.routed_points();
            for c in members() {
                expanded[c].resize(growing.tree().nodes.len(), false);
                growing.tree().cut_values(&expanded[c], &mut values);
                let sums = &mut sums[c];
                for s in &leaves {
                    let v = values[s.node];
                    let (bagged, others) = routed.split(s);
                    for &pos in bagged {
                        sums[routed.bag_routed[pos as usize] as usize] += v;
                    }
                    for &k in others {
                        sums[k as usize] += v;
                    }
                }
            }
        }
    }
    scored
        .iter()
        .map(|&i| {
            distinct
                .binary_search(&data.point_of(i))
                .expect("a scored row's point")
        })
        .fold(
            vec![Vec::with_capacity(scored.len()); configs.len()],
            |mut out, k| {
                for (c, o) in out.iter_mut().enumerate() {
                    o.push(sums[c][k] / configs[c].n_estimators as f64);
                }
                out
            },
        )
}

// ---------------------------------------------------------------------------
// The linfa estimator.

/// Validated settings of [`RandomForest`] (linfa's checked parameters).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RandomForestValidParams {
    pub tree: TreeParams,
    pub max_features: MaxFeatures,
    pub bootstrap: bool,
    pub seed: u64,
}

/// Settings of [`RandomForest`], checked on `fit` (linfa's `ParamGuard`).
/// Defaults: scikit-learn's (`n_estimators = 10` as in the authors'
/// version, Gini, no depth or leaf limit, `max_features = "sqrt"`,
/// bootstrap on).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RandomForestParams(RandomForestValidParams);

impl Default for RandomForestParams {
    fn default() -> Self {
        RandomForestParams(RandomForestValidParams {
            tree: TreeParams::DEFAULT,
            max_features: MaxFeatures::Sqrt,
            bootstrap: true,
            seed: 0,
        })
    }
}

impl RandomForestParams {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn criterion(mut self, c: Criterion) -> Self {
        self.0.tree.criterion = c;
        self
    }
    pub fn n_estimators(mut self, n: usize) -> Self {
        self.0.tree.n_estimators = n;
        self
    }
    pub fn max_depth(mut self, d: Option<usize>) -> Self {
        self.0.tree.max_depth = d;
        self
    }
    pub fn min_samples_split(mut self, n: usize) -> Self {
        self.0.tree.min_samples_split = n;
        self
    }
    pub fn min_samples_leaf(mut self, n: usize) -> Self {
        self.0.tree.min_samples_leaf = n;
        self
    }
    pub fn max_leaf_nodes(mut self, n: Option<usize>) -> Self {
        self.0.tree.max_leaf_nodes = n;
        self
    }
    pub fn max_features(mut self, m: MaxFeatures) -> Self {
        self.0.max_features = m;
        self
    }
    pub fn bootstrap(mut self, b: bool) -> Self {
        self.0.bootstrap = b;
        self
    }
    pub fn seed(mut self, s: u64) -> Self {
        self.0.seed = s;
        self
    }
    /// All of a [`TreeParams`] at once.
    pub fn tree(mut self, p: TreeParams) -> Self {
        self.0.tree = p;
        self
    }
}

impl ParamGuard for RandomForestParams {
    type Checked = RandomForestValidParams;
    type Error = ForestError;

    fn check_ref(&self) -> Result<&Self::Checked, Self::Error> {
        let t = &self.0.tree;
        let bad = |m: &str| Err(ForestError::Param(m.to_string()));
        if t.n_estimators < 1 {
            return bad("n_estimators must be at least 1");
        }
        if t.min_samples_split < 2 {
            return bad("min_samples_split must be at least 2");
        }
        if t.min_samples_leaf < 1 {
            return bad("min_samples_leaf must be at least 1");
        }
        if t.max_depth == Some(0) {
            return bad("max_depth must be at least 1 (or none)");
        }
        if t.max_leaf_nodes.is_some_and(|l| l < 2) {
            return bad("max_leaf_nodes must be at least 2 (or none)");
        }
        if t.min_samples_split > u32::MAX as usize || t.min_samples_leaf > u32::MAX as usize {
            return bad("min_samples_split and min_samples_leaf must fit in 32 bits");
        }
        Ok(&self.0)
    }

    fn check(self) -> Result<Self::Checked, Self::Error> {
        self.check_ref()?;
        Ok(self.0)
    }
}

/// A fitted forest (node tables) and the number of features it expects.
#[derive(Clone, Debug, PartialEq)]
pub struct RandomForest {
    pub forest: Forest,
    pub n_features: usize,
}

impl<D, T> Fit<ArrayBase<D, Ix2>, T, ForestError> for RandomForestValidParams
where
    D: Data<Elem = f64>,
    T: AsSingleTargets<Elem = bool>,
{
    type Object = RandomForest;

    /// Fits on the dataset's rows, weighted by its weights (1 when absent);
    /// identical rows are pooled, which changes nothing but the speed.
    fn fit(&self, dataset: &DatasetBase<ArrayBase<D, Ix2>, T>) -> Result<RandomForest, ForestError> {
        let x = dataset.records();
        let (n, d) = x.dim();
        let flat: Vec<f64> = x.rows().into_iter().flat_map(|r| r.to_vec()).collect();
        let y: Vec<bool> = dataset.as_single_targets().to_vec();
        let w: Vec<f64> = (0..n).map(|i| f64::from(dataset.weight_for(i))).collect();
        let data = Binned::new(&flat, d, &y, &w)?;
        let forest = fit(
            &data,
            &vec![1; n],
            &self.tree,
            self.max_features,
            self.bootstrap,
            self.seed,
        );
        Ok(RandomForest {
            forest,
            n_features: d,
        })
    }
}

impl<D: Data<Elem = f64>> PredictInplace<ArrayBase<D, Ix2>, Array1<f64>> for RandomForest {
    /// `P(blind spot)` of every row (scikit-learn's `predict_proba[:, 1]`).
    fn predict_inplace(&self, x: &ArrayBase<D, Ix2>, y: &mut Array1<f64>) {
        assert_eq!(x.ncols(), self.n_features, "wrong number of features");
        assert_eq!(x.nrows(), y.len(), "one target per row");
        for (row, out) in x.rows().into_iter().zip(y.iter_mut()) {
            *out = match row.as_slice() {
                Some(r) => self.forest.predict_proba(r),
                None => self.forest.predict_proba(&row.to_vec()),
            };
        }
    }
    fn default_target(&self, x: &ArrayBase<D, Ix2>) -> Array1<f64> {
        Array1::zeros(x.nrows())
    }
}

impl<D: Data<Elem = f64>> PredictInplace<ArrayBase<D, Ix2>, Array1<bool>> for RandomForest {
    /// The class: blind spot when `P >= 0.5`.
    fn predict_inplace(&self, x: &ArrayBase<D, Ix2>, y: &mut Array1<bool>) {
        let mut p: Array1<f64> = Array1::zeros(x.nrows());
        PredictInplace::<ArrayBase<D, Ix2>, Array1<f64>>::predict_inplace(self, x, &mut p);
        for (o, &v) in y.iter_mut().zip(&p) {
            *o = v >= super::SCORE_THRESHOLD;
        }
    }
    fn default_target(&self, x: &ArrayBase<D, Ix2>) -> Array1<bool> {
        Array1::from_elem(x.nrows(), false)
    }
}

impl fmt::Display for MaxFeatures {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}
