//! Evaluation of a learned blind-spot model (docs/METHOD.md §7) and the checks of the
//! paper's claims (docs/METHOD.md §8), all pure: no IO, no clock, and every random draw
//! comes from the caller's RNG. `metrics` scores a classifier against the
//! ground truth with visit weights; `oil` runs the oracle-in-the-loop
//! simulation; `subsets` scores it on the seen, unseen and all states;
//! `stats` summarises runs as mean and standard error; `claims`
//! turns summarised numbers into verdicts with the numbers compared.

mod claims;
mod metrics;
mod oil;
mod stats;
mod subsets;

pub use claims::{
    FAR_LESS_RATIO, Verdict, drops_with_bias, drops_with_bias_se, drops_with_lenient, drops_with_lenient_se,
    ds_beats_mv_and_al, ds_beats_mv_and_al_se, model_beats_never_and_queries_less,
    model_beats_never_and_queries_less_se,
};
pub use metrics::{Metrics, average_precision, metrics};
pub use oil::{Agent, OilResult, oil_agent, oracle_in_the_loop};
pub use stats::{Estimate, mean_sem, mean_sem_opt, paired_differences};
pub use subsets::{Subset, SubsetScore, subset_scores};

#[cfg(test)]
mod tests;
