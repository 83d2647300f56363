//! Compact per-item label counts: the one input format of every aggregator.
//!
//! An observation is `(item, observer, label, reviewed)`. Aggregation only
//! needs, per item, how many times each observer gave each label, plus one
//! bit per item saying whether a *reviewed* label 1 was seen. [`Counts`]
//! stores each distinct count row ("pattern") once, with its non-zero cells
//! contiguous, and maps every item to its pattern. Items with equal rows
//! have equal posteriors, so EM works per pattern: with ~8 labels per item
//! and K = 2 the study's 900 items share a few dozen patterns, which cuts
//! the exp/ln work of every E-step by an order of magnitude. Only non-zero
//! cells are stored, so a zero count is never multiplied by `log 0`. This
//! file does not aggregate anything and does no IO.

use std::collections::HashMap;
use std::hash::BuildHasherDefault;

/// One piece of feedback about one item.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Obs {
    /// Item index in `0..n_items` (in the study: a simulator state).
    pub item: u32,
    /// Observer index in `0..n_observers` (in the study: a feedback type).
    pub observer: u16,
    /// Label in `0..k` (in the study: 0 = acceptable, 1 = blind spot).
    pub label: u16,
    /// True when the label is a verified oracle answer, false when it is an
    /// unverified action mismatch.
    pub reviewed: bool,
}

/// Label counts per item, observer and label, stored sparsely.
///
/// Items are `0..n_items`; an item that received no label is allowed and is
/// simply an empty row (see the aggregators for how each treats it).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Counts {
    k: usize,
    n_observers: usize,
    /// Pattern of each item.
    item_pattern: Vec<u32>,
    /// Number of items per pattern.
    pattern_items: Vec<u32>,
    /// Pattern `p` is `cells[row_start[p]..row_start[p + 1]]`.
    row_start: Vec<usize>,
    /// `observer * k + label`, ascending within a row; counts are > 0.
    cells: Vec<u32>,
    counts: Vec<u32>,
}

/// A small multiplicative hasher for pattern de-duplication: keys are short
/// slices of small integers from our own input, so SipHash's protection
/// against adversarial keys buys nothing and costs most of the build time.
#[derive(Default)]
struct RowHasher(u64);

impl std::hash::Hasher for RowHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut word = [0u8; 8];
            word[..chunk.len()].copy_from_slice(chunk);
            self.write_u64(u64::from_le_bytes(word));
        }
    }
    fn write_u32(&mut self, x: u32) {
        self.write_u64(u64::from(x));
    }
    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    fn write_usize(&mut self, x: usize) {
        self.write_u64(x as u64);
    }
}

/// An observation's item, observer and label must be in range. (Inlined:
/// it runs once per label.)
#[inline(always)]
fn check_obs(o: &Obs, n_items: usize, k: usize, n_observers: usize) {
    let (i, ob, l) = (o.item as usize, o.observer as usize, o.label as usize);
    assert!(i < n_items, "item {i} out of range 0..{n_items}");
    assert!(ob < n_observers, "observer {ob} out of range 0..{n_observers}");
    assert!(l < k, "label {l} out of range 0..{k}");
}

/// Up to this many dense cells (items × observers × labels), or four per
/// observation, counts are built through a dense table.
const DENSE_CELLS: usize = 1 << 20;

/// `Counts` being built an item at a time, patterns numbered in order of
/// first appearance (the caller finds whether an item's row is new).
#[derive(Default)]
struct Builder {
    item_pattern: Vec<u32>,
    pattern_items: Vec<u32>,
    row_start: Vec<usize>,
    cells: Vec<u32>,
    counts: Vec<u32>,
}

impl Builder {
    fn new(n_items: usize) -> Builder {
        Builder {
            item_pattern: Vec::with_capacity(n_items),
            row_start: vec![0],
            ..Builder::default()
        }
    }

    /// The number the next new pattern gets.
    fn next(&self) -> u32 {
        self.pattern_items.len() as u32
    }

    /// The next item has pattern `p`; when `p` is new (`p == next()`), its
    /// row's non-zero (cell, count) pairs, cells ascending.
    fn push(&mut self, p: u32, row: impl FnOnce() -> Vec<(u32, u32)>) {
        if p == self.next() {
            self.pattern_items.push(0);
            for (cell, n) in row() {
                self.cells.push(cell);
                self.counts.push(n);
            }
            self.row_start.push(self.cells.len());
        }
        self.pattern_items[p as usize] += 1;
        self.item_pattern.push(p);
    }

    fn finish(self, k: usize, n_observers: usize) -> Counts {
        Counts {
            k,
            n_observers,
            item_pattern: self.item_pattern,
            pattern_items: self.pattern_items,
            row_start: self.row_start,
            cells: self.cells,
            counts: self.counts,
        }
    }
}

impl Counts {
    /// Builds counts from a dense array `dense[(item * n_observers + o) * k + l]`.
    ///
    /// # Panics
    /// If `k == 0`, `n_observers == 0`, or `dense.len()` is not a multiple of
    /// `n_observers * k`.
    pub fn from_dense(k: usize, n_observers: usize, dense: &[u32]) -> Counts {
        assert!(k >= 1, "need at least one class");
        assert!(n_observers >= 1, "need at least one observer");
        let width = n_observers * k;
        assert!(
            dense.len().is_multiple_of(width),
            "dense length {} is not a multiple of n_observers * k = {width}",
            dense.len()
        );
        let n_items = dense.len() / width;
        let mut seen: HashMap<&[u32], u32, BuildHasherDefault<RowHasher>> = HashMap::default();
        let mut b = Builder::new(n_items);
        // Patterns are numbered in order of first appearance, so equal
        // dense input always gives an equal (and comparable) `Counts`.
        for row in dense.chunks_exact(width) {
            let p = *seen.entry(row).or_insert(b.next());
            b.push(p, || {
                row.iter()
                    .enumerate()
                    .filter(|&(_, &n)| n > 0)
                    .map(|(cell, &n)| (cell as u32, n))
                    .collect()
            });
        }
        b.finish(k, n_observers)
    }

    /// Builds counts from observations and also returns, per item, whether
    /// it has a reviewed label-1 observation (the `reviewed_positive` input
    /// of the aggregators).
    ///
    /// # Panics
    /// If an observation's item, observer or label is out of range, or
    /// `k == 0`, or `n_observers == 0`.
    pub fn from_observations<I>(n_items: usize, k: usize, n_observers: usize, obs: I) -> (Counts, Vec<bool>)
    where
        I: IntoIterator<Item = Obs>,
    {
        assert!(k >= 1, "need at least one class");
        assert!(n_observers >= 1, "need at least one observer");
        // A dense scratch table (items × observers × k) is small with one
        // observer or a few, and the fastest; with many observers (a crowd)
        // it would dwarf the observations, so their sorted cells are
        // counted instead. Both give the same `Counts`.
        let cells = n_items.saturating_mul(n_observers * k);
        if cells <= DENSE_CELLS {
            return Self::through_dense(n_items, k, n_observers, obs);
        }
        let obs: Vec<Obs> = obs.into_iter().collect();
        if cells <= 4 * obs.len() {
            return Self::through_dense(n_items, k, n_observers, obs);
        }
        let mut reviewed_positive = vec![false; n_items];
        for o in &obs {
            check_obs(o, n_items, k, n_observers);
            if o.reviewed && o.label == 1 {
                reviewed_positive[o.item as usize] = true;
            }
        }
        (
            Counts::from_sorted_cells(n_items, k, n_observers, &obs),
            reviewed_positive,
        )
    }

    /// [`Counts::from_observations`] through a dense table.
    fn through_dense<I>(n_items: usize, k: usize, n_observers: usize, obs: I) -> (Counts, Vec<bool>)
    where
        I: IntoIterator<Item = Obs>,
    {
        let mut dense = vec![0u32; n_items * n_observers * k];
        let mut reviewed_positive = vec![false; n_items];
        for o in obs {
            check_obs(&o, n_items, k, n_observers);
            let (i, ob, l) = (o.item as usize, o.observer as usize, o.label as usize);
            dense[(i * n_observers + ob) * k + l] += 1;
            if o.reviewed && l == 1 {
                reviewed_positive[i] = true;
            }
        }
        (Counts::from_dense(k, n_observers, &dense), reviewed_positive)
    }

    /// [`Counts::from_dense`] of the observations' dense table, without
    /// making it: each item's non-zero cells from the sorted observations,
    /// patterns numbered in order of first appearance as there.
    fn from_sorted_cells(n_items: usize, k: usize, n_observers: usize, obs: &[Obs]) -> Counts {
        let mut keyed: Vec<(u32, u32)> = obs
            .iter()
            .map(|o| (o.item, u32::from(o.observer) * k as u32 + u32::from(o.label)))
            .collect();
        keyed.sort_unstable();
        let mut seen: HashMap<Vec<(u32, u32)>, u32> = HashMap::new();
        let mut b = Builder::new(n_items);
        let mut at = 0;
        for item in 0..n_items as u32 {
            // The item's row as (cell, count) pairs, cells ascending.
            let mut row = Vec::new();
            while at < keyed.len() && keyed[at].0 == item {
                let cell = keyed[at].1;
                let mut n = 0;
                while at < keyed.len() && keyed[at] == (item, cell) {
                    n += 1;
                    at += 1;
                }
                row.push((cell, n));
            }
            let p = *seen.entry(row.clone()).or_insert(b.next());
            b.push(p, || row);
        }
        b.finish(k, n_observers)
    }

    /// Number of classes (= number of possible labels).
    pub fn k(&self) -> usize {
        self.k
    }

    /// Number of observers.
    pub fn n_observers(&self) -> usize {
        self.n_observers
    }

    /// Number of items, including items without labels.
    pub fn n_items(&self) -> usize {
        self.item_pattern.len()
    }

    /// Number of distinct count rows among the items.
    pub fn n_patterns(&self) -> usize {
        self.pattern_items.len()
    }

    /// The pattern (distinct count row) of `item`.
    pub fn item_pattern(&self, item: usize) -> usize {
        self.item_pattern[item] as usize
    }

    /// Total number of labels over all items and observers.
    pub fn n_labels(&self) -> u64 {
        (0..self.n_patterns())
            .map(|p| {
                let (_, counts) = self.pattern_row(p);
                let per_item: u64 = counts.iter().map(|&n| u64::from(n)).sum();
                per_item * u64::from(self.pattern_items[p])
            })
            .sum()
    }

    /// Number of items whose count row is pattern `p`.
    pub fn pattern_items(&self, p: usize) -> u32 {
        self.pattern_items[p]
    }

    /// The non-zero cells of pattern `p` as `(observer * k + label, count)`.
    pub(crate) fn pattern_row(&self, p: usize) -> (&[u32], &[u32]) {
        let (a, b) = (self.row_start[p], self.row_start[p + 1]);
        (&self.cells[a..b], &self.counts[a..b])
    }

    /// The non-zero cells of `item` as `(observer, label, count)`, ascending
    /// by observer then label.
    pub fn item_cells(&self, item: usize) -> impl Iterator<Item = (usize, usize, u32)> + '_ {
        let (cells, counts) = self.pattern_row(self.item_pattern(item));
        let k = self.k;
        cells
            .iter()
            .zip(counts)
            .map(move |(&c, &n)| (c as usize / k, c as usize % k, n))
    }

    /// How many times `observer` gave `label` to `item`.
    pub fn count(&self, item: usize, observer: usize, label: usize) -> u32 {
        let want = (observer * self.k + label) as u32;
        let (cells, counts) = self.pattern_row(self.item_pattern(item));
        match cells.binary_search(&want) {
            Ok(pos) => counts[pos],
            Err(_) => 0,
        }
    }

    /// Writes the counts of `item` pooled over observers into `out[0..k]`.
    pub fn pooled_into(&self, item: usize, out: &mut [u32]) {
        out[..self.k].fill(0);
        for (_, l, n) in self.item_cells(item) {
            out[l] += n;
        }
    }

    /// Counts of `item` pooled over observers, one entry per label.
    pub fn pooled(&self, item: usize) -> Vec<u32> {
        let mut out = vec![0; self.k];
        self.pooled_into(item, &mut out);
        out
    }
}

#[cfg(test)]
mod sparse_tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The sorted-cells build equals the dense one, patterns and all, on
    /// crowds of many observers, items without labels included.
    #[test]
    fn sorted_cells_give_the_dense_counts() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        for (n_items, n_observers, k, n_obs) in
            [(50, 30, 2, 400), (7, 3, 3, 5), (200, 1000, 2, 3000), (1, 1, 2, 0)]
        {
            let obs: Vec<Obs> = (0..n_obs)
                .map(|_| Obs {
                    item: rng.random_range(0..n_items as u32),
                    observer: rng.random_range(0..n_observers as u16),
                    label: rng.random_range(0..k as u16),
                    reviewed: false,
                })
                .collect();
            let width = n_observers * k;
            let mut dense = vec![0u32; n_items * width];
            for o in &obs {
                dense[o.item as usize * width + o.observer as usize * k + o.label as usize] += 1;
            }
            assert_eq!(
                Counts::from_sorted_cells(n_items, k, n_observers, &obs),
                Counts::from_dense(k, n_observers, &dense),
                "{n_items} items, {n_observers} observers"
            );
        }
    }
}
