//! The study's cost estimates (peak memory, and work for the progress
//! line's ETA), one per stage that holds a whole partition's observations
//! (collect and every stage after it).
//!
//! A partition of those stages holds every (budget, run) cell of one
//! domain × oracle × type (× method): `runs × Σ budgets` observation rows,
//! and its peak memory grows linearly in them. collect and aggregate were
//! measured with one thread on `studies/quick.toml` at `split.runs = 20`
//! (205,000 rows a partition), less the process's base, taking the larger
//! of the two domains and adding about 15%. The model stages keep al copies
//! pooled (one row per `labels` row), so an al partition, the largest of
//! each, holds its forests' nodes more than its rows: they were measured on
//! the full protocol's (5,812,500 rows a partition, one partition in the
//! process), the largest of the al partitions measured, plus about 15%:
//!
//! | stage | measured B/row | used |
//! |---|---|---|
//! | collect | 110, 130 (quick) | 150 |
//! | aggregate | 135, 136 (quick) | 160 |
//! | oversample | 52 (Catcher al), 24 (FlappyBird al) | 60 |
//! | fit | 68, 160 | 185 |
//! | calibrate | 52, 144 | 165 |
//! | evaluate | 29, 128 | 150 |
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

/// A stage's cost per observation row of one partition.
pub struct PerRow {
    /// Peak bytes.
    bytes: u64,
    /// Nanoseconds of one thread.
    nanos: u64,
}

pub const COLLECT: PerRow = PerRow {
    bytes: 150,
    nanos: 490,
};
pub const COVERAGE: PerRow = PerRow { bytes: 40, nanos: 60 };
pub const AGGREGATE: PerRow = PerRow {
    bytes: 160,
    nanos: 210,
};
pub const OVERSAMPLE: PerRow = PerRow {
    bytes: 60,
    nanos: 120,
};
pub const FIT: PerRow = PerRow {
    bytes: 185,
    nanos: 6800,
};
pub const CALIBRATE: PerRow = PerRow {
    bytes: 165,
    nanos: 230,
};
pub const EVALUATE: PerRow = PerRow {
    bytes: 150,
    nanos: 420,
};

impl PerRow {
    /// The peak memory of one partition of the study `cfg`.
    pub fn memory(&self, cfg: &StudyConfig) -> u64 {
        self.memory_of(observation_rows(cfg))
    }

    /// The work of one partition of the study `cfg`.
    pub fn work(&self, cfg: &StudyConfig) -> u64 {
        self.work_of(observation_rows(cfg))
    }

    /// The peak memory of a partition of `rows` observation rows.
    pub fn memory_of(&self, rows: u64) -> u64 {
        self.bytes.saturating_mul(rows)
    }

    /// The work of a partition of `rows` observation rows.
    pub fn work_of(&self, rows: u64) -> u64 {
        self.nanos.saturating_mul(rows)
    }
}

/// The observation rows of one partition: every budget's labels, per run.
pub fn observation_rows(cfg: &StudyConfig) -> u64 {
    let labels: u64 = cfg
        .collect
        .budgets
        .values()
        .iter()
        .fold(0u64, |a, &b| a.saturating_add(b));
    labels.saturating_mul(cfg.split.runs.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_full_protocol_is_estimated_from_its_rows() {
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/pipeline.toml")).unwrap();
        let cfg: StudyConfig = crate::config::parse(std::path::Path::new("pipeline.toml"), &text).unwrap();
        // 50 runs × (250 + 500 + … + 7500) labels.
        assert_eq!(observation_rows(&cfg), 50 * 250 * (30 * 31 / 2));
        assert_eq!(OVERSAMPLE.memory(&cfg), 60 * 5_812_500);
        assert_eq!(FIT.work(&cfg), 6800 * 5_812_500);
    }
}
