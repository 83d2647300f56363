//! The study's cost estimates (peak memory, and work for the progress
//! line's ETA), one per stage that holds a whole partition's observations
//! (collect and every stage after it).
//!
//! A partition of those stages holds every (budget, run) cell of one
//! domain × oracle × type (× method): `runs × Σ budgets` observation rows.
//! Its peak memory is linear in three sizes ([`Size`], [`PerRow`]): all its
//! rows; the rows of its largest batch of [`BATCH_CELLS`] cells, for `fit`,
//! `calibrate` and `evaluate`, which stream a partition's forests a batch
//! of cells at a time; and the rows of its first row group, for `collect`,
//! which writes its observations a row group at a time. Each stage alone
//! was measured (`/usr/bin/time`, one partition, its largest: FlappyBird
//! or Catcher strict R-AM, al for the model stages) on the full protocol
//! (5,812,500 rows; its largest 64 cells 476,500, and its largest batch,
//! in (budget, run) order, 469,500) and on `studies/quick.toml`
//! at `split.runs = 20` (205,000 rows, one batch), less the 9 MB of a
//! process that runs nothing; the two give the per-row figures, used with
//! about 15% added:
//!
//! | stage | full, quick (MB) | per row, per batch row, per group row | used |
//! |---|---|---|---|
//! | collect | 194.5, 22.9 | 16, —, 96 | 19, —, 110 |
//! | aggregate | 384.0, 23.2 | 66 | 75 |
//! | oversample | 300.0, 18.1 | 52 | 60 |
//! | fit | 381.5, 46.2 | 51, 174 | 59, 200 |
//! | calibrate | 225.6, 24.2 | 32, 86 | 37, 100 |
//! | evaluate | 145.0, 22.5 | 17, 92 | 20, 106 |
//!
//! (aggregate and oversample were linear in the rows with a fixed part of
//! 8–10 MB, which the runner's base covers.) A third size checks them: at
//! `split.runs = 100` of the quick study (1,025,000 rows, a batch of
//! 480,000) each stage's estimate, base included, is above what it
//! measured alone (fit 197 MiB against 174, collect 174 against 93). With two partitions at once
//! the full protocol's largest estimate is fit's, 0.88 GB over the base (884 MiB in all);
//! its `make all` peaked at 781 MiB.
//!
//! `coverage` reads three Int32 columns of `observations` and counts them
//! into a (budget × real state) grid: 40 B/row is those columns with their
//! Arrow buffers; its work, 60 ns/row, is what the full protocol measured
//! (3.9 s over 116 M rows on 2 threads: 67 ns/row).
//!
//! The stages before collect (train, visits, oracle, split) hold Q tables
//! and visit counts of a few megabytes, within the runner's base.
//!
//! Work is in estimated nanoseconds of one thread, from the quick runs
//! (Catcher: CPU time over the partitions' rows): collect 490, aggregate
//! 210, fit 6,800 per row; oversample, calibrate and evaluate took 25%, 29%
//! and 41% of their earlier time on the full protocol once al copies stayed
//! pooled, so 450, 770 and 1,030 became 120, 230 and 420.
//! It only apportions the progress line among partitions; the ETA itself
//! comes from the rate of the work already done.

use super::StudyConfig;

/// The cells `fit`, `calibrate` and `evaluate` take at once: a partition's
/// forests stream through them a batch of cells at a time.
pub const BATCH_CELLS: usize = 64;

/// The training rows a batch holds at most, unless a batch of one cell per
/// thread holds more: a partition of huge cells (a million labels each)
/// streams through a few cells at a time, and the full protocol's batches
/// (at most 476,500 rows) are [`BATCH_CELLS`] cells.
pub const BATCH_ROWS: u64 = 500_000;

/// The most cells a batch takes beyond [`BATCH_ROWS`], one per thread up
/// to this many: the estimates assume this many, so that they bound the
/// peak on any machine and a Snakefile's `mem_mb` does not depend on the
/// one that wrote it.
pub const BATCH_THREADS: usize = 4;

/// Cells of `rows` training rows each, in order, cut into batches: at most
/// [`BATCH_CELLS`] cells and [`BATCH_ROWS`] rows, but at least one cell
/// per thread (`threads`, at most [`BATCH_THREADS`]). The batches change
/// only how much is in memory at once, never a table's bytes.
pub fn batches(rows: &[u64], threads: usize) -> Vec<std::ops::Range<usize>> {
    let least = threads.clamp(1, BATCH_THREADS);
    let mut out = Vec::new();
    let (mut start, mut sum) = (0, 0u64);
    for (i, &r) in rows.iter().enumerate() {
        let n = i - start;
        if n > 0 && (n >= BATCH_CELLS || (n >= least && sum.saturating_add(r) > BATCH_ROWS)) {
            out.push(start..i);
            (start, sum) = (i, 0);
        }
        sum = sum.saturating_add(r);
    }
    if start < rows.len() {
        out.push(start..rows.len());
    }
    out
}

/// The size of one partition, as the estimates read it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Size {
    /// Observation rows: every budget's labels, per run.
    pub rows: u64,
    /// Those of the largest batch of cells ([`batches`]), at most: of the
    /// largest [`BATCH_CELLS`] cells (the largest budgets'), or beyond
    /// [`BATCH_ROWS`] those of the largest [`BATCH_THREADS`].
    pub batch: u64,
}

/// The size of a partition of `runs` cells per budget.
pub fn size(budgets: &[u64], runs: u64) -> Size {
    let rows = budgets
        .iter()
        .fold(0u64, |a, &b| a.saturating_add(b))
        .saturating_mul(runs);
    let mut desc = budgets.to_vec();
    desc.sort_unstable_by(|a, b| b.cmp(a));
    // The rows of the largest `k` cells: `runs` of the largest budget,
    // then of the next, until there are `k`.
    let largest = |k: usize| {
        let (mut left, mut sum) = (k as u64, 0u64);
        for &b in &desc {
            let n = left.min(runs);
            sum = sum.saturating_add(b.saturating_mul(n));
            left -= n;
            if left == 0 {
                break;
            }
        }
        sum
    };
    Size {
        rows,
        batch: largest(BATCH_CELLS).min(BATCH_ROWS.max(largest(BATCH_THREADS))),
    }
}

/// A stage's costs per observation row of one partition.
pub struct PerRow {
    /// Peak bytes per row of the partition.
    bytes: u64,
    /// Peak bytes per row of its largest batch of cells (stages that
    /// stream a partition a batch of cells at a time).
    batch_bytes: u64,
    /// Peak bytes per row of its first row group (at most
    /// [`crate::table::ROW_GROUP_ROWS`]: a table written a row group at a
    /// time).
    group_bytes: u64,
    /// Nanoseconds of one thread.
    nanos: u64,
}

pub const COLLECT: PerRow = PerRow {
    bytes: 19,
    batch_bytes: 0,
    group_bytes: 110,
    nanos: 490,
};
pub const COVERAGE: PerRow = PerRow {
    bytes: 40,
    batch_bytes: 0,
    group_bytes: 0,
    nanos: 60,
};
pub const AGGREGATE: PerRow = PerRow {
    bytes: 75,
    batch_bytes: 0,
    group_bytes: 0,
    nanos: 210,
};
pub const OVERSAMPLE: PerRow = PerRow {
    bytes: 60,
    batch_bytes: 0,
    group_bytes: 0,
    nanos: 120,
};
pub const FIT: PerRow = PerRow {
    bytes: 59,
    batch_bytes: 200,
    group_bytes: 0,
    nanos: 6800,
};
pub const CALIBRATE: PerRow = PerRow {
    bytes: 37,
    batch_bytes: 100,
    group_bytes: 0,
    nanos: 230,
};
pub const EVALUATE: PerRow = PerRow {
    bytes: 20,
    batch_bytes: 106,
    group_bytes: 0,
    nanos: 420,
};

impl PerRow {
    /// The peak memory of one partition of the study `cfg`.
    pub fn memory(&self, cfg: &StudyConfig) -> u64 {
        self.memory_of(partition_size(cfg))
    }

    /// The work of one partition of the study `cfg`.
    pub fn work(&self, cfg: &StudyConfig) -> u64 {
        self.work_of(partition_size(cfg))
    }

    /// The peak memory of a partition of this size.
    pub fn memory_of(&self, size: Size) -> u64 {
        let group = size.rows.min(crate::table::ROW_GROUP_ROWS as u64);
        self.bytes
            .saturating_mul(size.rows)
            .saturating_add(self.batch_bytes.saturating_mul(size.batch))
            .saturating_add(self.group_bytes.saturating_mul(group))
    }

    /// The work of a partition of this size.
    pub fn work_of(&self, size: Size) -> u64 {
        self.nanos.saturating_mul(size.rows)
    }
}

/// The size of one partition of the paper's study.
pub fn partition_size(cfg: &StudyConfig) -> Size {
    size(&cfg.collect.budgets.values(), cfg.split.runs.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_hold_at_most_64_cells_and_half_a_million_rows_but_a_cell_per_thread_up_to_four() {
        // The full protocol's cells: 64 at a time.
        let small = vec![7500u64; 150];
        assert_eq!(batches(&small, 2), vec![0..64, 64..128, 128..150]);
        // A million rows a cell: one per thread.
        let huge = vec![1_000_000u64; 5];
        assert_eq!(batches(&huge, 2), vec![0..2, 2..4, 4..5]);
        assert_eq!(batches(&huge, 1), vec![0..1, 1..2, 2..3, 3..4, 4..5]);
        // At most BATCH_THREADS of them, however many threads.
        assert_eq!(batches(&huge, 64), vec![0..4, 4..5]);
        // Growing cells: the small ones together, until the rows are full.
        let growing = [100_000u64, 100_000, 200_000, 300_000, 400_000];
        assert_eq!(batches(&growing, 2), vec![0..3, 3..5]);
        assert_eq!(batches(&growing, 1), vec![0..3, 3..4, 4..5]);
        assert_eq!(batches(&[], 2), Vec::<std::ops::Range<usize>>::new());
    }

    #[test]
    fn the_full_protocol_is_estimated_from_its_rows() {
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/pipeline.toml")).unwrap();
        let cfg: StudyConfig = crate::config::parse(std::path::Path::new("pipeline.toml"), &text).unwrap();
        // 50 runs × (250 + 500 + … + 7500) labels; the largest 64 cells are
        // 50 at 7500 and 14 at 7250.
        let size = partition_size(&cfg);
        assert_eq!(size.rows, 50 * 250 * (30 * 31 / 2));
        assert_eq!(size.batch, 50 * 7500 + 14 * 7250);
        assert_eq!(OVERSAMPLE.memory(&cfg), 60 * 5_812_500);
        assert_eq!(FIT.memory(&cfg), 59 * 5_812_500 + 200 * 476_500);
        assert_eq!(COLLECT.memory(&cfg), 19 * 5_812_500 + 110 * 1_048_576);
        assert_eq!(FIT.work(&cfg), 6800 * 5_812_500);
        // Every figure the full protocol needs is under 1 GiB with two
        // partitions at once, over the process's base.
        for stage in [COLLECT, COVERAGE, AGGREGATE, OVERSAMPLE, FIT, CALIBRATE, EVALUATE] {
            assert!(crate::pipeline::BASE_MEMORY + 2 * stage.memory(&cfg) < 1 << 30);
        }
    }

    #[test]
    fn a_batch_holds_the_largest_cells_or_the_whole_partition() {
        // Fewer cells than a batch: the batch is the partition.
        assert_eq!(
            size(&[250, 2500, 7500], 20),
            Size {
                rows: 205_000,
                batch: 205_000
            }
        );
        // 100 runs: 64 cells of the largest budget.
        assert_eq!(size(&[250, 2500, 7500], 100).batch, 64 * 7500);
        // Budgets in any order; no budgets or runs, nothing.
        assert_eq!(size(&[7500, 250], 40).batch, 40 * 7500 + 24 * 250);
        assert_eq!(size(&[], 5), Size { rows: 0, batch: 0 });
        assert_eq!(size(&[100], 0), Size { rows: 0, batch: 0 });
    }
}
