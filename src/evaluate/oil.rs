//! Oracle-in-the-loop simulation (docs/METHOD.md §7): the agent plays in the target
//! world, sees only the simulator state (the projection of the real one),
//! and wherever its model says "blind spot" asks the oracle, who acts with
//! `pi_real` in the real state; elsewhere it acts with `pi_sim`. The two
//! baselines are the same loop with a constant answer: always query (AQ,
//! the oracle plays every step) and never query (NQ, the agent alone).
//!
//! Episodes are paired across agents: each episode runs on its own RNG
//! stream, seeded by one `u64` drawn from the caller's RNG, so that with the
//! same caller seed the k-th episode of every agent starts in the same state
//! and sees the same randomness, however many draws the agents' different
//! trajectories consume inside a (possibly stochastic) step. The difference
//! between two agents' rewards is then due to their actions alone, and an
//! agent that acts like AQ everywhere earns exactly AQ's reward.

use crate::domain::Domain;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

/// Which agent plays: the learned model's queries, or a baseline.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Agent {
    /// Queries where the model predicts a blind spot.
    Model,
    /// Always query (AQ): the oracle's policy everywhere.
    Always,
    /// Never query (NQ): the simulator policy everywhere.
    Never,
}

impl Agent {
    /// The short label the paper's table uses.
    pub fn label(&self) -> &'static str {
        match self {
            Agent::Model => "model",
            Agent::Always => "AQ",
            Agent::Never => "NQ",
        }
    }
}

/// The outcome of one oracle-in-the-loop evaluation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OilResult {
    /// Mean total reward per episode (an episode cut at `max_steps` counts
    /// what it earned until then).
    pub mean_reward: f64,
    /// Fraction (0..=1, not percent) of all steps on which the agent queried.
    pub query_rate: f64,
    pub episodes: u64,
    pub steps: u64,
    /// Steps with a query; `query_rate = queries / steps`.
    pub queries: u64,
}

/// Run `episodes` target episodes from every start option, at most
/// `max_steps` steps each. At each step the observed target state `r` is
/// projected to `s = projection[r]`; if `query(s)` the action is
/// `pi_real[r]`, else `pi_sim[s]`.
///
/// Panics when `episodes` or `max_steps` is 0 (there would be no reward to
/// average) or when `projection` or `pi_real` does not cover the target's
/// states.
#[allow(clippy::too_many_arguments)]
pub fn oracle_in_the_loop<D: Domain, R: Rng + ?Sized>(
    target: &D,
    projection: &[usize],
    pi_sim: &[usize],
    pi_real: &[usize],
    query: &dyn Fn(usize) -> bool,
    episodes: u64,
    max_steps: usize,
    rng: &mut R,
) -> OilResult {
    assert!(
        episodes > 0 && max_steps > 0,
        "oracle_in_the_loop: need at least one episode and one step"
    );
    let n = target.n_states();
    assert!(
        projection.len() == n && pi_real.len() == n,
        "oracle_in_the_loop: projection ({}) and pi_real ({}) must cover the {n} target states",
        projection.len(),
        pi_real.len()
    );
    let starts = target.all_starts();
    let (mut total, mut steps, mut queries) = (0.0f64, 0u64, 0u64);
    for _ in 0..episodes {
        let mut ep_rng = Pcg64::seed_from_u64(rng.random::<u64>());
        let mut ep = target.reset(&starts, &mut ep_rng);
        for _ in 0..max_steps {
            let real = target.observe(&ep);
            let sim = projection[real];
            let action = if query(sim) {
                queries += 1;
                pi_real[real]
            } else {
                pi_sim[sim]
            };
            steps += 1;
            let st = target.step(&mut ep, action, &mut ep_rng);
            total += st.reward;
            if st.done {
                break;
            }
        }
    }
    OilResult {
        mean_reward: total / episodes as f64,
        query_rate: queries as f64 / steps as f64,
        episodes,
        steps,
        queries,
    }
}

/// `oracle_in_the_loop` for one of the three agents; `predicted_blind` (per
/// simulator state) is the model's thresholded decision and is only read by
/// `Agent::Model`.
#[allow(clippy::too_many_arguments)]
pub fn oil_agent<D: Domain, R: Rng + ?Sized>(
    target: &D,
    projection: &[usize],
    pi_sim: &[usize],
    pi_real: &[usize],
    agent: Agent,
    predicted_blind: &[bool],
    episodes: u64,
    max_steps: usize,
    rng: &mut R,
) -> OilResult {
    let query: &dyn Fn(usize) -> bool = match agent {
        Agent::Model => &|s| predicted_blind[s],
        Agent::Always => &|_| true,
        Agent::Never => &|_| false,
    };
    oracle_in_the_loop(
        target, projection, pi_sim, pi_real, query, episodes, max_steps, rng,
    )
}
