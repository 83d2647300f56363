//! Tabular reinforcement learning on any `crate::domain::Domain`: Q-learning
//! as in the paper (docs/METHOD.md §3), exact value iteration on a known model, reading
//! a greedy policy off a Q table, and running a fixed policy to collect
//! rewards or visit counts. Parsing the authors' CSV tables lives in
//! `reference`. Everything is pure: randomness comes from the caller's `rng`,
//! and no function here does IO or reads a clock.

mod reference;

pub use reference::{infinite_gap, parse_reference_q, parse_reference_visits};

use crate::domain::{Domain, TabularModel, projection_table};
use rand::Rng;

/// Q-learning settings. `Default` gives docs/METHOD.md §3's values and a stopping rule
/// that both benchmark domains meet (see `q_learning`).
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct QParams {
    pub discount: f64,
    pub lr_start: f64,
    pub lr_end: f64,
    pub eps_start: f64,
    pub eps_end: f64,
    /// Learning rate and epsilon move linearly from start to end over this
    /// many updates, then stay at the end values.
    pub anneal_updates: u64,
    pub max_steps: usize,
    /// Episodes between two policy-stability checks (and curve points).
    pub check_every: u64,
    /// Consecutive unchanged checks, counted once annealing has ended, that
    /// declare convergence.
    pub stable_checks: u32,
    pub max_episodes: u64,
    /// Episodes averaged in each curve point.
    pub curve_window: usize,
    /// Greedy evaluation episodes at every check once annealing has ended;
    /// 0 (the default) turns it off. When on, the returned table is the one
    /// whose greedy policy earned the most at a check (ties to the later),
    /// not the last one. This is a model-selection step the paper does not
    /// describe; it exists because FlappyBird's greedy policy never stops
    /// changing under a learning rate of 0.1 and an arbitrary snapshot may
    /// fail a whole pipe type (see the crate's report).
    pub eval_episodes: u64,
}

impl Default for QParams {
    fn default() -> Self {
        QParams {
            discount: 0.9,
            lr_start: 0.5,
            lr_end: 0.1,
            eps_start: 1.0,
            eps_end: 0.1,
            anneal_updates: 1_000_000,
            max_steps: 100,
            check_every: 1_000,
            stable_checks: 10,
            max_episodes: 1_000_000,
            curve_window: 100,
            eval_episodes: 0,
        }
    }
}

/// The most steps an episode may be cut at (Catcher's episodes end within
/// ten steps; FlappyBird's at the first crash, which a good policy delays).
pub const MAX_STEPS: u64 = 1_000_000;
/// The most episodes (or episodes between checks) one setting may ask for.
pub const MAX_EPISODES: u64 = 100_000_000;

impl QParams {
    /// What is wrong with these settings, if anything: `(field, value,
    /// what is allowed)`. A discount and an epsilon are in [0, 1], a
    /// learning rate in (0, 1] (0 would learn nothing), and the episode,
    /// step and check counts are at least 1 and at most [`MAX_STEPS`] or
    /// [`MAX_EPISODES`].
    pub fn problem(&self) -> Option<(&'static str, String, &'static str)> {
        let unit = |v: f64| (0.0..=1.0).contains(&v);
        let rate = |v: f64| v > 0.0 && v <= 1.0;
        let reals = [
            (
                "discount",
                self.discount,
                unit(self.discount),
                "a number in [0, 1]",
            ),
            (
                "lr_start",
                self.lr_start,
                rate(self.lr_start),
                "a number in (0, 1]",
            ),
            ("lr_end", self.lr_end, rate(self.lr_end), "a number in (0, 1]"),
            (
                "eps_start",
                self.eps_start,
                unit(self.eps_start),
                "a number in [0, 1]",
            ),
            ("eps_end", self.eps_end, unit(self.eps_end), "a number in [0, 1]"),
        ];
        if let Some((name, v, _, allowed)) = reals.into_iter().find(|r| !r.2) {
            return Some((name, v.to_string(), allowed));
        }
        // The upper bounds keep a typo (a few extra zeros) from running for
        // days or allocating without bound: the curve window is a buffer of
        // that many rewards.
        let counts = [
            (
                "max_steps",
                self.max_steps as u64,
                MAX_STEPS,
                "an integer in [1, 1000000]",
            ),
            (
                "check_every",
                self.check_every,
                MAX_EPISODES,
                "an integer in [1, 100000000]",
            ),
            (
                "max_episodes",
                self.max_episodes,
                MAX_EPISODES,
                "an integer in [1, 100000000]",
            ),
            (
                "curve_window",
                self.curve_window as u64,
                MAX_STEPS,
                "an integer in [1, 1000000]",
            ),
            (
                "eval_episodes",
                self.eval_episodes,
                MAX_EPISODES,
                "an integer in [0, 100000000]",
            ),
        ];
        counts
            .into_iter()
            .find(|c| (c.1 == 0 && c.0 != "eval_episodes") || c.1 > c.2)
            .map(|(name, v, _, allowed)| (name, v.to_string(), allowed))
    }

    /// The settings this crate recommends per benchmark domain: the defaults,
    /// plus for FlappyBird greedy-evaluated checkpoint selection (20 episodes
    /// a check) within 300,000 episodes, since its policy never settles.
    pub fn for_domain(name: &str) -> Self {
        match name {
            "flappy" => QParams {
                eval_episodes: 20,
                max_episodes: 300_000,
                ..QParams::default()
            },
            _ => QParams::default(),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurvePoint {
    pub episode: u64,
    /// Mean episode reward over the last `curve_window` episodes.
    pub mean_reward: f64,
    /// States whose greedy action differs from the previous check's (all
    /// states at the first check that differ from the all-zero table's).
    pub changed: usize,
    /// Mean reward of the greedy policy over `eval_episodes`, when evaluated.
    pub greedy_reward: Option<f64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct QLearned {
    /// `n_states * n_actions`, row-major by state.
    pub q: Vec<f64>,
    pub episodes: u64,
    pub updates: u64,
    /// False when `max_episodes` ran out before the policy settled.
    pub converged: bool,
    pub curve: Vec<CurvePoint>,
    /// The episode after which `q` was taken: `episodes`, unless
    /// `eval_episodes` selected an earlier check.
    pub selected_episode: u64,
}

/// The greedy action of every state; ties go to the highest action index
/// (docs/METHOD.md §3), so a never-visited all-zero row picks the last action.
pub fn greedy(q: &[f64], n_actions: usize) -> Vec<usize> {
    q.chunks_exact(n_actions).map(argmax_last).collect()
}

/// Index of the maximum, the last one among equals.
#[inline]
pub fn argmax_last(row: &[f64]) -> usize {
    let mut best = 0;
    for (a, &v) in row.iter().enumerate().skip(1) {
        if v >= row[best] {
            best = a;
        }
    }
    best
}

/// Index of the maximum, uniformly at random among equals. The RNG is only
/// drawn from when there is a tie, so untied choices consume no randomness.
#[inline]
fn argmax_random<R: Rng + ?Sized>(row: &[f64], rng: &mut R) -> usize {
    let mut best = row[0];
    let mut ties = 1u32;
    for &v in &row[1..] {
        if v > best {
            best = v;
            ties = 1;
        } else if v == best {
            ties += 1;
        }
    }
    if ties == 1 {
        return row.iter().position(|&v| v == best).unwrap_or(0);
    }
    let mut k = rng.random_range(0..ties);
    for (a, &v) in row.iter().enumerate() {
        if v == best {
            if k == 0 {
                return a;
            }
            k -= 1;
        }
    }
    unreachable!("tie count matches the row")
}

/// Tabular epsilon-greedy Q-learning (docs/METHOD.md §3) from the given start options.
///
/// Learning rate and epsilon are annealed by update count, terminal states
/// have value 0, and an episode is cut after `max_steps` steps (the cut
/// state is bootstrapped as usual, being a real state). Every `check_every`
/// episodes the greedy policy is read off (ties to the highest action) and a
/// curve point recorded; learning stops once annealing is over and the
/// policy has not changed for `stable_checks` checks in a row.
pub fn q_learning<D: Domain, R: Rng + ?Sized>(
    d: &D,
    allowed_starts: &[usize],
    p: &QParams,
    rng: &mut R,
) -> QLearned {
    let n_actions = d.n_actions();
    let mut q = vec![0.0f64; d.n_states() * n_actions];
    let mut updates = 0u64;
    let mut window = vec![0.0f64; p.curve_window.max(1)];
    let mut curve = Vec::new();
    let mut last_policy: Option<Vec<usize>> = None;
    let mut stable = 0u32;
    let mut converged = false;
    let mut episodes = 0u64;
    let mut best: Option<(f64, Vec<f64>, u64)> = None;
    let anneal = p.anneal_updates.max(1) as f64;
    let check_every = p.check_every.max(1);

    while episodes < p.max_episodes {
        let mut ep = d.reset(allowed_starts, rng);
        let mut s = d.observe(&ep);
        let mut total = 0.0;
        for _ in 0..p.max_steps {
            let frac = (updates as f64 / anneal).min(1.0);
            let eps = p.eps_start + (p.eps_end - p.eps_start) * frac;
            let lr = p.lr_start + (p.lr_end - p.lr_start) * frac;
            let row = s * n_actions;
            let a = if rng.random::<f64>() < eps {
                rng.random_range(0..n_actions)
            } else {
                argmax_random(&q[row..row + n_actions], rng)
            };
            let st = d.step(&mut ep, a, rng);
            total += st.reward;
            let (target, next) = if st.done {
                (st.reward, s)
            } else {
                let s2 = d.observe(&ep);
                let r2 = s2 * n_actions;
                let best = q[r2..r2 + n_actions]
                    .iter()
                    .copied()
                    .fold(f64::NEG_INFINITY, f64::max);
                (st.reward + p.discount * best, s2)
            };
            q[row + a] += lr * (target - q[row + a]);
            updates += 1;
            if st.done {
                break;
            }
            s = next;
        }
        let slot = (episodes % window.len() as u64) as usize;
        window[slot] = total;
        episodes += 1;

        if episodes.is_multiple_of(check_every) {
            let policy = greedy(&q, n_actions);
            let changed = match &last_policy {
                Some(prev) => prev.iter().zip(&policy).filter(|(a, b)| a != b).count(),
                None => policy.iter().filter(|&&a| a != n_actions - 1).count(),
            };
            let greedy_reward = if p.eval_episodes > 0 && updates >= p.anneal_updates {
                let rewards = run_policy(
                    d,
                    |s| policy[s],
                    allowed_starts,
                    p.eval_episodes,
                    p.max_steps,
                    rng,
                );
                let m = rewards.iter().sum::<f64>() / rewards.len() as f64;
                if best.as_ref().is_none_or(|(b, _, _)| m >= *b) {
                    best = Some((m, q.clone(), episodes));
                }
                Some(m)
            } else {
                None
            };
            let filled = (episodes as usize).min(window.len());
            curve.push(CurvePoint {
                episode: episodes,
                mean_reward: window[..filled].iter().sum::<f64>() / filled as f64,
                changed,
                greedy_reward,
            });
            if updates >= p.anneal_updates && changed == 0 && last_policy.is_some() {
                stable += 1;
            } else {
                stable = 0;
            }
            last_policy = Some(policy);
            if stable >= p.stable_checks {
                converged = true;
                break;
            }
        }
    }
    let (q, selected_episode) = match best {
        Some((_, bq, at)) => (bq, at),
        None => (q, episodes),
    };
    QLearned {
        q,
        episodes,
        updates,
        converged,
        curve,
        selected_episode,
    }
}

/// Exact Q values of a known model (terminal value 0), by synchronous sweeps
/// until no Q value moves by `tol` or more.
pub fn value_iteration(m: &TabularModel, discount: f64, tol: f64) -> Vec<f64> {
    let mut q = vec![0.0f64; m.n_states * m.n_actions];
    let mut v = vec![0.0f64; m.n_states];
    // A discounted model converges geometrically; the cap only guards a
    // discount of 1 on a model with cycles.
    for _ in 0..100_000 {
        for (s, vs) in v.iter_mut().enumerate() {
            *vs = q[s * m.n_actions..(s + 1) * m.n_actions]
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max);
        }
        let mut change = 0.0f64;
        for (i, qi) in q.iter_mut().enumerate() {
            let new: f64 = m.outcomes[i]
                .iter()
                .map(|o| o.prob * (o.reward + discount * o.next.map_or(0.0, |n| v[n])))
                .sum();
            change = change.max((new - *qi).abs());
            *qi = new;
        }
        if change < tol {
            break;
        }
    }
    q
}

/// Episode rewards of `policy` (a map from this world's state id to an
/// action), one per episode, from the given start options.
pub fn run_policy<D: Domain, R: Rng + ?Sized>(
    d: &D,
    policy: impl Fn(usize) -> usize,
    allowed_starts: &[usize],
    episodes: u64,
    max_steps: usize,
    rng: &mut R,
) -> Vec<f64> {
    (0..episodes)
        .map(|_| {
            let mut ep = d.reset(allowed_starts, rng);
            let mut total = 0.0;
            for _ in 0..max_steps {
                let a = policy(d.observe(&ep));
                let st = d.step(&mut ep, a, rng);
                total += st.reward;
                if st.done {
                    break;
                }
            }
            total
        })
        .collect()
}

/// Visits per source state when `pi_sim` (indexed by source state) plays
/// greedily in the target world from every start option (docs/METHOD.md §3: the
/// weights of every F1). Each state the agent acts in counts once.
pub fn visit_counts<D: Domain, R: Rng + ?Sized>(
    source: &D,
    target: &D,
    pi_sim: &[usize],
    episodes: u64,
    max_steps: usize,
    rng: &mut R,
) -> Vec<u64> {
    let proj = projection_table(source, target);
    let starts = target.all_starts();
    let mut counts = vec![0u64; source.n_states()];
    for _ in 0..episodes {
        let mut ep = target.reset(&starts, rng);
        for _ in 0..max_steps {
            let s = proj[target.observe(&ep)];
            counts[s] += 1;
            if target.step(&mut ep, pi_sim[s], rng).done {
                break;
            }
        }
    }
    counts
}

#[cfg(test)]
pub(crate) mod tests;
