//! The paper's claims (docs/METHOD.md §8) as checks over summarised numbers, each
//! giving a verdict and the numbers it compared, so the report can show why
//! a claim held or not rather than a bare yes/no.
//!
//! Every claim comes in two forms. The plain form compares means: "a beats
//! b" is `a - b > margin` (strictly, so equal numbers never confirm a
//! claim). The `_se` form takes `Estimate`s (mean and standard error over
//! runs) and asks for the difference to exceed the margin plus `k` combined
//! standard errors, `sqrt(se_a^2 + se_b^2)`; `k = 2` is roughly a two-sided
//! 95% test for independent means. Runs of one study share seeds, so the
//! two estimates are usually positively correlated and the combined
//! standard error overstates the noise of the difference: the `_se` form is
//! conservative. Where per-run values are at hand, the difference of paired
//! runs (`stats::paired_differences`) gives a tighter test: pass its
//! estimate as `a` and `Estimate::new(0.0, 0.0)` as `b`.

use super::stats::Estimate;
use serde::{Deserialize, Serialize};

/// Whether a claim holds on the numbers given, and those numbers.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Verdict {
    pub holds: bool,
    pub detail: String,
}

/// The ratio to always-query's query rate at or below which a model
/// "queries far less" in `model_beats_never_and_queries_less`: half.
pub const FAR_LESS_RATIO: f64 = 0.5;

fn word(holds: bool) -> &'static str {
    if holds { "holds" } else { "does not hold" }
}

/// `a` beats `b` by more than `margin + k * sqrt(se_a^2 + se_b^2)`; returns
/// the verdict, the difference and the difference required.
fn beats(a: Estimate, b: Estimate, margin: f64, k: f64) -> (bool, f64, f64) {
    let diff = a.mean - b.mean;
    let need = margin + k * a.sem.hypot(b.sem);
    (diff > need, diff, need)
}

fn exact(x: f64) -> Estimate {
    Estimate::new(x, 0.0)
}

fn show(e: Estimate) -> String {
    if e.sem > 0.0 {
        format!("{:.4} ± {:.4}", e.mean, e.sem)
    } else {
        format!("{:.4}", e.mean)
    }
}

/// DS scores higher than both MV and AL, each by more than `margin` (use 0
/// for "beats", a positive margin for "by a wide margin" on random data).
pub fn ds_beats_mv_and_al(ds: f64, mv: f64, al: f64, margin: f64) -> Verdict {
    ds_beats_mv_and_al_se(exact(ds), exact(mv), exact(al), margin, 0.0)
}

/// `ds_beats_mv_and_al` on means with standard errors: each difference must
/// exceed `margin + k` combined standard errors.
pub fn ds_beats_mv_and_al_se(ds: Estimate, mv: Estimate, al: Estimate, margin: f64, k: f64) -> Verdict {
    let (over_mv, d_mv, need_mv) = beats(ds, mv, margin, k);
    let (over_al, d_al, need_al) = beats(ds, al, margin, k);
    let holds = over_mv && over_al;
    Verdict {
        holds,
        detail: format!(
            "DS {} vs MV {} (diff {d_mv:+.4}, needs > {need_mv:.4}) and AL {} \
             (diff {d_al:+.4}, needs > {need_al:.4}): {}",
            show(ds),
            show(mv),
            show(al),
            word(holds)
        ),
    }
}

/// Performance drops with biased (trajectory) feedback: the trajectory
/// score is below the random-data score.
pub fn drops_with_bias(random: f64, trajectory: f64) -> Verdict {
    drops_with_bias_se(exact(random), exact(trajectory), 0.0)
}

/// `drops_with_bias` requiring the drop to exceed `k` combined standard errors.
pub fn drops_with_bias_se(random: Estimate, trajectory: Estimate, k: f64) -> Verdict {
    let (holds, diff, need) = beats(random, trajectory, 0.0, k);
    Verdict {
        holds,
        detail: format!(
            "random {} vs trajectory {} (drop {diff:+.4}, needs > {need:.4}): {}",
            show(random),
            show(trajectory),
            word(holds)
        ),
    }
}

/// Performance drops with a lenient oracle: the lenient score is below the
/// strict one.
pub fn drops_with_lenient(strict: f64, lenient: f64) -> Verdict {
    drops_with_lenient_se(exact(strict), exact(lenient), 0.0)
}

/// `drops_with_lenient` requiring the drop to exceed `k` combined standard
/// errors.
pub fn drops_with_lenient_se(strict: Estimate, lenient: Estimate, k: f64) -> Verdict {
    let (holds, diff, need) = beats(strict, lenient, 0.0, k);
    Verdict {
        holds,
        detail: format!(
            "strict {} vs lenient {} (drop {diff:+.4}, needs > {need:.4}): {}",
            show(strict),
            show(lenient),
            word(holds)
        ),
    }
}

/// The learned model earns more reward than never querying, while its query
/// rate is at most `max_ratio` (e.g. `FAR_LESS_RATIO`) times always-query's.
/// Rates are fractions or percentages alike, as long as both use the same.
pub fn model_beats_never_and_queries_less(
    model_reward: f64,
    model_query_rate: f64,
    never_reward: f64,
    always_query_rate: f64,
    max_ratio: f64,
) -> Verdict {
    model_beats_never_and_queries_less_se(
        exact(model_reward),
        exact(model_query_rate),
        exact(never_reward),
        always_query_rate,
        max_ratio,
        0.0,
    )
}

/// `model_beats_never_and_queries_less` with standard errors: the reward gain
/// must exceed `k` combined standard errors, and the model's query rate must
/// stay within `max_ratio` of always-query's even `k` standard errors above
/// its mean. Always-query's rate is exact (it queries on every step).
pub fn model_beats_never_and_queries_less_se(
    model_reward: Estimate,
    model_query_rate: Estimate,
    never_reward: Estimate,
    always_query_rate: f64,
    max_ratio: f64,
    k: f64,
) -> Verdict {
    let (more_reward, gain, need) = beats(model_reward, never_reward, 0.0, k);
    let rate_high = model_query_rate.mean + k * model_query_rate.sem;
    let cap = max_ratio * always_query_rate;
    let fewer_queries = rate_high <= cap;
    let holds = more_reward && fewer_queries;
    Verdict {
        holds,
        detail: format!(
            "reward: model {} vs never {} (gain {gain:+.4}, needs > {need:.4}); \
             queries: model {} (upper {rate_high:.4}) vs cap {max_ratio} x always \
             {always_query_rate:.4} = {cap:.4}: {}",
            show(model_reward),
            show(never_reward),
            show(model_query_rate),
            word(holds)
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ds_claim_both_ways() {
        // The paper's Catcher strict R-AM F1 with doctored MV and AL.
        assert!(ds_beats_mv_and_al(0.997, 0.90, 0.80, 0.05).holds);
        let v = ds_beats_mv_and_al(0.997, 0.99, 0.80, 0.05);
        assert!(!v.holds, "MV within the margin: {}", v.detail);
        assert!(
            v.detail.contains("0.9970") && v.detail.contains("0.9900"),
            "{}",
            v.detail
        );
        assert!(ds_beats_mv_and_al(0.997, 0.99, 0.80, 0.0).holds, "no margin");
        assert!(!ds_beats_mv_and_al(0.8, 0.9, 0.7, 0.0).holds, "MV better");
        assert!(!ds_beats_mv_and_al(0.8, 0.7, 0.9, 0.0).holds, "AL better");
        assert!(
            !ds_beats_mv_and_al(0.8, 0.8, 0.7, 0.0).holds,
            "a tie confirms nothing"
        );
    }

    #[test]
    fn ds_claim_with_standard_errors() {
        let ds = Estimate::new(0.90, 0.01);
        let mv = Estimate::new(0.85, 0.01);
        let al = Estimate::new(0.70, 0.02);
        // diff to MV 0.05 vs 2 * sqrt(0.0002) = 0.0283: holds.
        assert!(ds_beats_mv_and_al_se(ds, mv, al, 0.0, 2.0).holds);
        // With sem 0.03 each: needs 2 * sqrt(0.0018) = 0.0849 > 0.05.
        let noisy = Estimate::new(0.85, 0.03);
        let v = ds_beats_mv_and_al_se(Estimate::new(0.90, 0.03), noisy, al, 0.0, 2.0);
        assert!(!v.holds, "{}", v.detail);
        assert!(v.detail.contains("±"), "{}", v.detail);
    }

    #[test]
    fn bias_and_lenient_claims_both_ways() {
        // Paper, Catcher strict seen: R-A 0.996 vs D-A 0.476.
        assert!(drops_with_bias(0.996, 0.476).holds);
        assert!(!drops_with_bias(0.476, 0.996).holds);
        assert!(!drops_with_bias(0.5, 0.5).holds);
        // Paper, C: strict 0.478 vs lenient 0.636 is a rise, not a drop.
        assert!(drops_with_lenient(0.996, 0.825).holds);
        assert!(!drops_with_lenient(0.478, 0.636).holds);
        let (a, b) = (Estimate::new(0.6, 0.05), Estimate::new(0.5, 0.05));
        // drop 0.1 vs 2 * 0.0707 = 0.141: not significant; at k = 1 it is.
        assert!(!drops_with_bias_se(a, b, 2.0).holds);
        assert!(drops_with_bias_se(a, b, 1.0).holds);
        assert!(!drops_with_lenient_se(a, b, 2.0).holds);
        assert!(drops_with_lenient_se(a, b, 1.0).holds);
    }

    #[test]
    fn oil_claim_both_ways() {
        // Paper, FlappyBird strict C: -147.21 at 21% vs NQ -318.77, AQ 100%.
        let v = model_beats_never_and_queries_less(-147.21, 0.21, -318.77, 1.0, FAR_LESS_RATIO);
        assert!(v.holds, "{}", v.detail);
        // Paper, lenient D-A: -373.46 is below NQ.
        assert!(!model_beats_never_and_queries_less(-373.46, 0.05, -316.17, 1.0, 0.5).holds);
        // More reward, but queries 60% of the time.
        assert!(!model_beats_never_and_queries_less(-147.0, 0.6, -318.0, 1.0, 0.5).holds);
        // Percentages work as well as fractions.
        assert!(model_beats_never_and_queries_less(-147.0, 21.0, -318.0, 100.0, 0.5).holds);
        // With standard errors: the rate's upper bound 0.45 + 2 * 0.03 > 0.5.
        let m = Estimate::new(-150.0, 10.0);
        let nq = Estimate::new(-318.0, 10.0);
        assert!(model_beats_never_and_queries_less_se(m, Estimate::new(0.2, 0.03), nq, 1.0, 0.5, 2.0).holds);
        assert!(
            !model_beats_never_and_queries_less_se(m, Estimate::new(0.45, 0.03), nq, 1.0, 0.5, 2.0).holds
        );
        // Reward gain 168 vs 2 * sqrt(2) * 80 = 226: not significant.
        let wide = Estimate::new(-150.0, 80.0);
        let v = model_beats_never_and_queries_less_se(
            wide,
            Estimate::new(0.2, 0.0),
            Estimate::new(-318.0, 80.0),
            1.0,
            0.5,
            2.0,
        );
        assert!(!v.holds, "{}", v.detail);
    }
}
