//! The two benchmark domains (Catcher and FlappyBird, docs/METHOD.md §2) behind one
//! `Domain` trait, plus the pieces every domain shares: the enumerated state
//! lattice, the projection from target (real-world) states to source
//! (simulator) states, and the exact tabular model where one is known.
//!
//! Domain code is pure: it does no IO, reads no clock and owns no randomness;
//! every random draw comes from the `rng` the caller passes, so a seeded
//! caller gets bit-identical episodes. Learning lives in `crate::rl`, the
//! oracle and ground truth in `crate::oracle`.

pub mod catcher;
pub mod flappy;
mod lattice;
#[cfg(test)]
pub mod testkit;

pub use catcher::Catcher;
pub use flappy::{BelowFirstEdge, Flappy};
pub use lattice::Lattice;

use rand::Rng;

/// Which version of a domain: the simulator the agent trains in, or the real
/// world with the hidden feature appended to every state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum World {
    Source,
    Target,
}

impl World {
    pub fn name(&self) -> &'static str {
        match self {
            World::Source => "source",
            World::Target => "target",
        }
    }
}

/// What one environment step returns. The next state is read with
/// `Domain::observe`, and only when `done` is false (terminal states are not
/// in the state space).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    pub reward: f64,
    pub done: bool,
}

/// One possible outcome of taking an action in a state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    pub prob: f64,
    /// `None` when the outcome is terminal (value 0 by docs/METHOD.md §3).
    pub next: Option<usize>,
    pub reward: f64,
}

/// The exact transition model of a finite domain: for state `s` and action
/// `a`, `outcomes[s * n_actions + a]` lists the outcomes, probabilities
/// summing to 1.
#[derive(Clone, Debug, PartialEq)]
pub struct TabularModel {
    pub n_states: usize,
    pub n_actions: usize,
    pub outcomes: Vec<Vec<Outcome>>,
}

impl TabularModel {
    pub fn outcomes(&self, state: usize, action: usize) -> &[Outcome] {
        &self.outcomes[state * self.n_actions + action]
    }
}

/// A domain in one world. State ids are dense (`0..n_states()`), in the
/// lexicographic order of the components (first component slowest), so that
/// every table indexed by state id is deterministic and matches the order of
/// the authors' files.
pub trait Domain: Send + Sync {
    /// The full internal game state of one episode (continuous pixel values
    /// for FlappyBird), richer than the observed state id.
    type Episode: Clone + Send;

    /// "catcher" or "flappy".
    fn name(&self) -> &'static str;
    fn world(&self) -> World;
    /// Names of the state components in docs/METHOD.md §2 order; the target world has the
    /// hidden feature ("type") last.
    fn component_names(&self) -> &'static [&'static str];
    fn n_actions(&self) -> usize;
    fn n_states(&self) -> usize;
    /// The components of state `id`. Panics when `id >= n_states()`.
    fn state(&self, id: usize) -> &[i32];
    /// The id of the state with exactly these components, if it exists.
    fn state_id(&self, comps: &[i32]) -> Option<usize>;

    /// How many start options the world has (Catcher: 10 fruit columns,
    /// FlappyBird: 1).
    fn n_start_options(&self) -> usize;
    /// The start options available during data collection (docs/METHOD.md §4.1),
    /// sorted ascending.
    fn split_starts<R: Rng + ?Sized>(&self, percent_data: f64, rng: &mut R) -> Vec<usize>;
    /// Every start option, for evaluation from all starts.
    fn all_starts(&self) -> Vec<usize> {
        (0..self.n_start_options()).collect()
    }

    /// Start an episode from one of `allowed_starts` (docs/METHOD.md §2).
    fn reset<R: Rng + ?Sized>(&self, allowed_starts: &[usize], rng: &mut R) -> Self::Episode;
    /// The id, in this world, of the state the episode is in. Only meaningful
    /// before the episode has ended.
    fn observe(&self, ep: &Self::Episode) -> usize;
    /// Advance the episode by one action and return the reward of this world.
    fn step<R: Rng + ?Sized>(&self, ep: &mut Self::Episode, action: usize, rng: &mut R) -> Step;

    /// The exact model where it is known in closed form.
    fn model(&self) -> Option<TabularModel> {
        None
    }
}

/// The source state a target state maps onto: drop the last component.
/// Panics if the target state has no source counterpart, which would mean the
/// two domains are not the two worlds of one game.
pub fn project<D: Domain>(source: &D, target: &D, target_id: usize) -> usize {
    let comps = target.state(target_id);
    debug_assert_eq!(comps.len(), source.component_names().len() + 1);
    source
        .state_id(&comps[..comps.len() - 1])
        .unwrap_or_else(|| panic!("target state {comps:?} of {} has no source state", target.name()))
}

/// `project` for every target state, indexed by target id.
pub fn projection_table<D: Domain>(source: &D, target: &D) -> Vec<usize> {
    (0..target.n_states())
        .map(|t| project(source, target, t))
        .collect()
}

/// Draw `k` distinct items of `items` uniformly at random, in draw order
/// (see `seed::sample_distinct`).
pub(crate) fn sample_distinct<R: Rng + ?Sized>(items: &[usize], k: usize, rng: &mut R) -> Vec<usize> {
    crate::seed::sample_distinct(items.to_vec(), k, rng)
}

#[cfg(test)]
mod tests {
    use super::testkit::rng;
    use super::*;

    #[test]
    fn projection_drops_last_component_for_both_domains() {
        let (cs, ct) = (Catcher::new(World::Source), Catcher::new(World::Target));
        let table = projection_table(&cs, &ct);
        assert_eq!(table.len(), 1350);
        for (t, &s) in table.iter().enumerate() {
            assert_eq!(ct.state(t)[..3], *cs.state(s));
        }
        // Every source state is hit, right-half ones twice (good and bad).
        let mut hits = vec![0; 900];
        for &s in &table {
            hits[s] += 1;
        }
        for (s, &h) in hits.iter().enumerate() {
            let expect = if cs.state(s)[1] >= 250 { 2 } else { 1 };
            assert_eq!(h, expect, "source state {:?}", cs.state(s));
        }
        let (fs, ft) = (Flappy::new(World::Source), Flappy::new(World::Target));
        let table = projection_table(&fs, &ft);
        assert_eq!(table.len(), 630);
        for (t, &s) in table.iter().enumerate() {
            assert_eq!(ft.state(t)[..5], *fs.state(s));
        }
    }

    #[test]
    fn state_ids_round_trip() {
        let c = Catcher::new(World::Target);
        for id in 0..c.n_states() {
            assert_eq!(c.state_id(c.state(id)), Some(id));
        }
        let f = Flappy::new(World::Target);
        for id in 0..f.n_states() {
            assert_eq!(f.state_id(f.state(id)), Some(id));
        }
        assert_eq!(c.state_id(&[0, 0, 450, 1]), None, "terminal row");
        assert_eq!(c.state_id(&[0, 0, 0, 0]), None, "bad fruit on the left");
        assert_eq!(c.state_id(&[0, 0, 0]), None, "wrong arity");
        assert_eq!(f.state_id(&[125, 0, 150, 0, 0]), None, "gap != 100");
    }

    #[test]
    fn sample_distinct_is_distinct_and_seeded() {
        let items: Vec<usize> = (0..5).collect();
        let a = sample_distinct(&items, 4, &mut rng(7));
        let b = sample_distinct(&items, 4, &mut rng(7));
        assert_eq!(a, b);
        let mut s = a.clone();
        s.sort();
        s.dedup();
        assert_eq!(s.len(), 4);
    }
}
