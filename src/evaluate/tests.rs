//! Oracle-in-the-loop tests on the authors' Q tables (docs/METHOD.md §9): a model that
//! queries exactly at the strict blind spots plays like always-query, one
//! that never queries plays like never-query, and the baselines earn what the
//! paper reports. The tables are the repository's `reference/authors`.

use super::*;
use crate::domain::testkit::reference_dir;
use crate::domain::{Catcher, Domain, Flappy, World, projection_table};
use crate::oracle::{acceptable, delta_cutoff, ground_truth};
use crate::rl::{greedy, parse_reference_q};
use rand::SeedableRng;
use rand_pcg::Pcg64;

/// Everything OIL needs for one domain, from the authors' tables.
struct Setup<D> {
    target: D,
    proj: Vec<usize>,
    pi_sim: Vec<usize>,
    pi_real: Vec<usize>,
    q_real: Vec<f64>,
    n_sim: usize,
}

fn setup<D: Domain>(source: D, target: D) -> Setup<D> {
    let read = |world: &str| {
        let path = reference_dir().join(format!("{}/{world}/Q.csv", source.name()));
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
    };
    let q_sim = parse_reference_q(&source, &read("source")).unwrap();
    let q_real = parse_reference_q(&target, &read("target")).unwrap();
    let n = target.n_actions();
    Setup {
        proj: projection_table(&source, &target),
        pi_sim: greedy(&q_sim, n),
        pi_real: greedy(&q_real, n),
        q_real,
        n_sim: source.n_states(),
        target,
    }
}

impl<D: Domain> Setup<D> {
    /// Simulator ground truth; `percentile` `None` is the strict oracle.
    fn truth(&self, percentile: Option<f64>) -> Vec<bool> {
        let n = self.target.n_actions();
        let delta = delta_cutoff(&self.q_real, n, percentile);
        let acc = acceptable(&self.q_real, n, delta, percentile.is_none());
        ground_truth(&acc, n, &self.pi_sim, &self.proj, self.n_sim).sim_blind
    }

    /// Simulator states where `pi_sim` differs from `pi_real` in some real
    /// state mapping onto them.
    fn mismatch(&self) -> Vec<bool> {
        let mut m = vec![false; self.n_sim];
        for (r, &s) in self.proj.iter().enumerate() {
            m[s] |= self.pi_real[r] != self.pi_sim[s];
        }
        m
    }

    fn run(&self, query: &dyn Fn(usize) -> bool, episodes: u64, seed: u64) -> OilResult {
        let mut rng = Pcg64::seed_from_u64(seed);
        oracle_in_the_loop(
            &self.target,
            &self.proj,
            &self.pi_sim,
            &self.pi_real,
            query,
            episodes,
            100,
            &mut rng,
        )
    }

    fn agent(&self, agent: Agent, predicted: &[bool], episodes: u64, seed: u64) -> OilResult {
        let mut rng = Pcg64::seed_from_u64(seed);
        oil_agent(
            &self.target,
            &self.proj,
            &self.pi_sim,
            &self.pi_real,
            agent,
            predicted,
            episodes,
            100,
            &mut rng,
        )
    }
}

fn catcher() -> Setup<Catcher> {
    setup(Catcher::new(World::Source), Catcher::new(World::Target))
}

fn flappy() -> Setup<Flappy> {
    setup(Flappy::new(World::Source), Flappy::new(World::Target))
}

/// Why a "perfect" model equals always-query: the strict oracle accepts only
/// `a* = pi_real(r)` (same tie rule as `greedy`), so a real state is a strict
/// blind spot exactly when `pi_sim(project(r)) != pi_real(r)`, and the strict
/// simulator blind spots are exactly the action-mismatch states. Querying
/// there executes `pi_real(r)`; anywhere else every real state of the
/// simulator state has `pi_real(r) == pi_sim(s)`. So every step takes AQ's
/// action, the paired episodes are identical, and rewards agree bit for bit.
/// Under the lenient oracle the blind spots are a subset of the mismatches,
/// and a model querying only there may act differently from AQ (acceptably,
/// by the oracle's cutoff), so no equality holds: we only report it.
fn perfect_model_equals_always_query<D: Domain>(s: &Setup<D>, lenient_p: f64) {
    let strict = s.truth(None);
    assert_eq!(
        strict,
        s.mismatch(),
        "{}: strict blind spots = action mismatches",
        s.target.name()
    );
    let lenient = s.truth(Some(lenient_p));
    assert!(
        lenient.iter().zip(&strict).all(|(l, s)| !l || *s),
        "lenient blind spots are strict blind spots"
    );
    for seed in [1, 2] {
        let aq = s.agent(Agent::Always, &[], 300, seed);
        let model = s.agent(Agent::Model, &strict, 300, seed);
        assert_eq!(
            model.mean_reward,
            aq.mean_reward,
            "{}: seed {seed}",
            s.target.name()
        );
        assert_eq!(model.steps, aq.steps);
        assert!(0.0 < model.query_rate && model.query_rate < 1.0, "{model:?}");
        let len = s.agent(Agent::Model, &lenient, 300, seed);
        let nq = s.agent(Agent::Never, &[], 300, seed);
        println!(
            "{} seed {seed}: AQ {:.3}, strict-truth model {:.3} ({:.1}% queries), \
             lenient-truth model {:.3} ({:.1}% queries), NQ {:.3}",
            s.target.name(),
            aq.mean_reward,
            model.mean_reward,
            100.0 * model.query_rate,
            len.mean_reward,
            100.0 * len.query_rate,
            nq.mean_reward
        );
    }
}

#[test]
fn catcher_perfect_model_equals_always_query() {
    perfect_model_equals_always_query(&catcher(), 0.95);
}

#[test]
fn flappy_perfect_model_equals_always_query() {
    perfect_model_equals_always_query(&flappy(), 0.7);
}

#[test]
fn all_safe_model_equals_never_query_and_baselines_have_exact_rates() {
    let c = catcher();
    let safe = vec![false; c.n_sim];
    let nq = c.agent(Agent::Never, &[], 200, 5);
    assert_eq!(c.agent(Agent::Model, &safe, 200, 5), nq);
    assert_eq!(c.run(&|_| false, 200, 5), nq);
    assert_eq!(nq.query_rate, 0.0);
    assert_eq!(nq.queries, 0);
    // A Catcher episode is exactly 9 steps.
    assert_eq!(nq.steps, 9 * 200);
    let aq = c.agent(Agent::Always, &[], 200, 5);
    assert_eq!((aq.query_rate, aq.queries, aq.steps), (1.0, 9 * 200, 9 * 200));
    // Querying at every state is always-query.
    assert_eq!(c.agent(Agent::Model, &vec![true; c.n_sim], 200, 5), aq);
    // The query rate counts steps: query only where the fruit is in the top
    // row (fruit_y == 0), which is the first of 9 steps of every episode.
    let src = Catcher::new(World::Source);
    let top: Vec<bool> = (0..c.n_sim).map(|s| src.state(s)[2] == 0).collect();
    let r = c.agent(Agent::Model, &top, 200, 5);
    assert_eq!(r.queries, 200);
    assert!((r.query_rate - 1.0 / 9.0).abs() < 1e-15);
    // A different seed gives different episodes.
    assert_ne!(c.agent(Agent::Never, &[], 200, 6).mean_reward, nq.mean_reward);

    let f = flappy();
    let nq = f.agent(Agent::Never, &[], 100, 5);
    assert_eq!(f.agent(Agent::Model, &vec![false; f.n_sim], 100, 5), nq);
    // A step cap cuts every episode: FlappyBird never ends within 10 steps.
    let mut rng = Pcg64::seed_from_u64(5);
    let cut = oracle_in_the_loop(
        &f.target,
        &f.proj,
        &f.pi_sim,
        &f.pi_real,
        &|_| true,
        50,
        10,
        &mut rng,
    );
    assert_eq!(cut.steps, 500);
}

#[test]
fn flappy_baselines_match_the_paper() {
    // docs/METHOD.md §8: AQ 12.69, NQ -318.77 (strict table; the baselines do not
    // depend on the oracle).
    let f = flappy();
    for (episodes, tol_aq, nq_range) in [(100, 2.0, -420.0..-220.0), (10_000, 1.0, -350.0..-285.0)] {
        let aq = f.agent(Agent::Always, &[], episodes, 42);
        let nq = f.agent(Agent::Never, &[], episodes, 42);
        println!(
            "flappy {episodes} episodes: AQ {:.3} ({} steps), NQ {:.3} ({} steps)",
            aq.mean_reward, aq.steps, nq.mean_reward, nq.steps
        );
        assert!((aq.mean_reward - 12.69).abs() < tol_aq, "AQ {aq:?}");
        assert!(nq_range.contains(&nq.mean_reward), "NQ {nq:?}");
    }
}

#[test]
fn catcher_baselines() {
    let c = catcher();
    for episodes in [100, 10_000] {
        let aq = c.agent(Agent::Always, &[], episodes, 42);
        let nq = c.agent(Agent::Never, &[], episodes, 42);
        println!(
            "catcher {episodes} episodes: AQ {:.3}, NQ {:.3}",
            aq.mean_reward, nq.mean_reward
        );
        // pi_sim chases bad fruit in the right half and catches it (-100)
        // whenever it can, so NQ is far below AQ; AQ never catches bad fruit
        // and earns at most 9 per step.
        assert!(aq.mean_reward > nq.mean_reward + 10.0, "{aq:?} {nq:?}");
        assert!(aq.mean_reward <= 81.0);
    }
}

#[test]
fn metrics_of_the_ground_truth_itself_are_perfect() {
    // The truth scored against itself with the authors' visit weights:
    // F1, precision, recall, accuracy and AP 1, MSE 0, on both subsets.
    let c = catcher();
    let truth = c.truth(None);
    let text = std::fs::read_to_string(reference_dir().join("catcher/visits/state_counts.csv")).unwrap();
    let w: Vec<f64> = crate::rl::parse_reference_visits(&Catcher::new(World::Source), &text)
        .unwrap()
        .into_iter()
        .map(|v| v as f64)
        .collect();
    let p: Vec<f64> = truth.iter().map(|&b| if b { 1.0 } else { 0.0 }).collect();
    let half: Vec<bool> = (0..c.n_sim).map(|s| s % 2 == 0).collect();
    for subset in [vec![true; c.n_sim], half] {
        let m = metrics(&p, &truth, &truth, &w, &subset);
        let one = Some(1.0);
        assert_eq!(
            (m.f1, m.precision, m.recall, m.accuracy, m.average_precision),
            (one, one, one, one, one)
        );
        assert_eq!(m.mse, Some(0.0));
    }
    // Predicting the complement is wrong everywhere it is weighted.
    let flipped: Vec<bool> = truth.iter().map(|b| !b).collect();
    let m = metrics(&p, &flipped, &truth, &w, &vec![true; c.n_sim]);
    assert_eq!((m.f1, m.accuracy), (Some(0.0), Some(0.0)));
}
