//! Label aggregation (docs/METHOD.md §5): turns per-item lists of noisy labels into one
//! estimated label, a confidence and, for Dawid-Skene, the estimated class
//! prior and per-observer confusion matrices.
//!
//! - [`Counts`] / [`Obs`]: the input, per item × observer × label counts.
//! - [`dawid_skene`]: classic DS EM (K classes, several observers) and the
//!   constrained variant for feedback without action-mismatch noise.
//! - [`majority_vote`], [`all_labels`]: the baselines.
//! - [`quality`]: accuracy, MSE and recall against ground truth.
//! - [`aggregate_cell`]: one (budget, run) cell end to end: its observations
//!   to training rows (al copies pooled) and their quality, with the true
//!   noise rates of the observations.
//!
//! Everything here is pure computation: no IO, no randomness (random
//! numbers appear only in the tests), no knowledge of domains or policies.

mod cell;
mod counts;
mod ds;
mod simple;

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_1979;

pub use cell::{
    Aggregation, CellObservations, CellQuality, CellResult, DsVariant, TrainingRow, aggregate_cell,
};
pub use counts::{Counts, Obs};
pub use ds::{DsOptions, DsResult, dawid_skene};
pub use simple::{Quality, all_labels, majority_vote, quality};
