//! Oracle feedback collection (docs/METHOD.md §4): the per-run train/test split of the
//! world (§4.1) and the five feedback types R-A, R-AM, D-A, D-AM and C
//! (§4.2), each turning a budget into a list of `Observation`s about real
//! states as the agent sees them (its simulator state), with a label
//! ("unacceptable") and whether that label is a verified `A(s, a)` answer.
//!
//! Everything here is pure: no IO, no clock, and every random draw comes from
//! the caller's `rng`, so a seeded caller gets identical observations. This
//! module does not compute the oracle (`crate::oracle` does), aggregate
//! labels (`crate::aggregate`) or choose seeds (the pipeline does); it only
//! reads the policies and the acceptable table through an `OracleView`.

mod random;
mod trajectory;

use crate::domain::Domain;
use rand::Rng;

/// The five feedback types of docs/METHOD.md §4.2, named in pipeline.toml
/// and in partitions as the paper names them ("R-A", ...).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
pub enum FeedbackType {
    /// Random states; mismatches are checked with `A(s, pi_sim)`.
    #[serde(rename = "R-A")]
    RA,
    /// Random states; mismatches are labelled 1 unreviewed.
    #[serde(rename = "R-AM")]
    RAM,
    /// The oracle demonstrates (`pi_real`); mismatches checked with `A`.
    #[serde(rename = "D-A")]
    DA,
    /// The oracle demonstrates; mismatches labelled 1 unreviewed.
    #[serde(rename = "D-AM")]
    DAM,
    /// The agent acts (`pi_sim`) and the oracle corrects unacceptable actions.
    #[serde(rename = "C")]
    C,
}

// In the order of the paper's tables.
crate::named!(FeedbackType, "feedback type", [RA => "R-A", RAM => "R-AM", DA => "D-A", DAM => "D-AM", C => "C"]);

impl FeedbackType {
    /// States drawn independently rather than along episodes.
    pub fn is_random(self) -> bool {
        matches!(self, FeedbackType::RA | FeedbackType::RAM)
    }

    /// Mismatches become unreviewed 1s (docs/METHOD.md §4.2's "AM noise" column).
    pub fn has_am_noise(self) -> bool {
        matches!(self, FeedbackType::RAM | FeedbackType::DAM)
    }

    /// States come from episodes (the "biased sampling" column).
    pub fn is_trajectory(self) -> bool {
        !self.is_random()
    }
}

/// What of the world one run may use during data collection (docs/METHOD.md §4.1).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Split {
    /// Start options feedback episodes may start from, sorted ascending.
    pub open_starts: Vec<usize>,
    /// At most this many distinct simulator states in random feedback.
    pub max_sim_states: usize,
}

/// Draw the split of one run: the domain's own start-option split and the
/// cap `floor(percent_data * n_sim)` on distinct simulator states.
///
/// The cap is kept at 1 or more: with 0 no random observation could ever be
/// drawn, and a budget could never be met.
pub fn split<D: Domain, R: Rng + ?Sized>(source: &D, percent_data: f64, rng: &mut R) -> Split {
    assert!(
        (0.0..=1.0).contains(&percent_data),
        "percent_data {percent_data} outside [0, 1]"
    );
    let open_starts = source.split_starts(percent_data, rng);
    let n_sim = source.n_states();
    // The epsilon keeps products like 0.6 * 5 = 2.9999999999999996 from
    // flooring one short, as `Catcher::split_starts` does.
    let max_sim_states = ((percent_data * n_sim as f64 + 1e-9).floor() as usize).clamp(1, n_sim);
    Split {
        open_starts,
        max_sim_states,
    }
}

/// For every simulator state, the real states that project onto it, stored
/// flat (one allocation, built once per domain) so random feedback can draw
/// "a simulator state, then one of its preimages" in constant time.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Preimages {
    /// `reals[offsets[s]..offsets[s + 1]]` are the preimages of `s`, ascending.
    offsets: Vec<u32>,
    reals: Vec<u32>,
    /// Simulator states with at least one preimage, ascending. In both
    /// benchmark domains that is every state; a domain whose simulator has
    /// states no real state maps to cannot draw those, so random feedback is
    /// uniform over the drawable ones.
    drawable: Vec<u32>,
}

impl Preimages {
    /// `projection` maps real ids to simulator ids in `0..n_sim`.
    pub fn new(projection: &[usize], n_sim: usize) -> Self {
        assert!(
            projection.len() <= u32::MAX as usize && n_sim <= u32::MAX as usize,
            "state ids must fit in u32"
        );
        let mut offsets = vec![0u32; n_sim + 1];
        for &s in projection {
            assert!(s < n_sim, "projection maps to {s}, outside 0..{n_sim}");
            offsets[s + 1] += 1;
        }
        for s in 0..n_sim {
            offsets[s + 1] += offsets[s];
        }
        let mut fill = offsets.clone();
        let mut reals = vec![0u32; projection.len()];
        // Real ids visited in ascending order keep every list ascending.
        for (r, &s) in projection.iter().enumerate() {
            reals[fill[s] as usize] = r as u32;
            fill[s] += 1;
        }
        let drawable = (0..n_sim as u32)
            .filter(|&s| offsets[s as usize + 1] > offsets[s as usize])
            .collect();
        Preimages {
            offsets,
            reals,
            drawable,
        }
    }

    pub fn n_sim(&self) -> usize {
        self.offsets.len() - 1
    }

    pub fn n_real(&self) -> usize {
        self.reals.len()
    }

    /// The real states projecting onto simulator state `sim`, ascending.
    pub fn of(&self, sim: usize) -> &[u32] {
        &self.reals[self.offsets[sim] as usize..self.offsets[sim + 1] as usize]
    }

    /// Simulator states that have at least one preimage, ascending.
    pub fn drawable(&self) -> &[u32] {
        &self.drawable
    }
}

/// Everything feedback needs to know about the agent and the oracle, as
/// borrowed tables (built once per domain and oracle by the caller).
#[derive(Clone, Copy, Debug)]
pub struct OracleView<'a> {
    pub n_actions: usize,
    /// Real id -> simulator id.
    pub projection: &'a [usize],
    /// The agent's action per simulator state.
    pub pi_sim: &'a [usize],
    /// The oracle's action per real state.
    pub pi_real: &'a [usize],
    /// `A(s, a)` at `real * n_actions + a`.
    pub acceptable: &'a [bool],
    /// Preimages of `projection`, for random feedback.
    pub preimages: &'a Preimages,
}

impl OracleView<'_> {
    /// Panics unless the tables agree in size with each other; cheap enough
    /// to run on every `collect`.
    fn check(&self) {
        let n_real = self.projection.len();
        assert!(
            (1..=usize::from(u8::MAX) + 1).contains(&self.n_actions),
            "{} actions do not fit the u8 action fields",
            self.n_actions
        );
        assert_eq!(self.pi_real.len(), n_real, "pi_real is per real state");
        assert_eq!(
            self.acceptable.len(),
            n_real * self.n_actions,
            "acceptable is per real state and action"
        );
        assert_eq!(self.preimages.n_real(), n_real, "preimages of another projection");
        assert_eq!(
            self.preimages.n_sim(),
            self.pi_sim.len(),
            "pi_sim is per simulator state"
        );
    }

    /// The observation of real state `real` when `oracle_action` is what
    /// the oracle does there, for the comparison types (R-A, R-AM, D-A,
    /// D-AM): agreement is a reviewed 0; disagreement is `A`'s verdict on the
    /// agent's action (reviewed) or, with AM noise, an unreviewed 1.
    #[inline]
    fn compare(&self, real: usize, am_noise: bool, episode: i32, step: i32) -> Observation {
        let sim = self.projection[real];
        let agent = self.pi_sim[sim];
        let oracle = self.pi_real[real];
        let (label, reviewed) = if agent == oracle {
            (false, true)
        } else if am_noise {
            (true, false)
        } else {
            (!self.acceptable[real * self.n_actions + agent], true)
        };
        Observation {
            episode,
            step,
            real_state: real as u32,
            sim_state: sim as u32,
            label,
            reviewed,
            oracle_action: oracle as u8,
            agent_action: agent as u8,
        }
    }
}

/// One piece of feedback.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Observation {
    /// Episode index within one `collect` call; -1 for random feedback.
    pub episode: i32,
    /// Step within the episode, or the draw index for random feedback.
    pub step: i32,
    pub real_state: u32,
    /// `projection[real_state]`: what the agent (and the model) sees.
    pub sim_state: u32,
    /// True means "unacceptable" (blind spot evidence).
    pub label: bool,
    /// The label is a verified `A(s, a)` answer, not an action mismatch.
    pub reviewed: bool,
    /// `pi_real(real_state)`; in demonstrations also the executed action.
    pub oracle_action: u8,
    /// `pi_sim(sim_state)`.
    pub agent_action: u8,
}

/// Collect one cell's feedback of type `kind` with budget `budget` into `out`
/// (appended, so one buffer can serve many cells).
///
/// Random types give exactly `budget` observations; trajectory types play
/// whole episodes in `target` from `split.open_starts`, at most `max_steps`
/// steps each, until at least `budget` states have been observed. See
/// `random` and `trajectory` for the details of each.
#[allow(clippy::too_many_arguments)] // the pipeline's fixed call shape
pub fn collect<D: Domain, R: Rng + ?Sized>(
    target: &D,
    view: &OracleView,
    kind: FeedbackType,
    budget: usize,
    split: &Split,
    max_steps: usize,
    rng: &mut R,
    out: &mut Vec<Observation>,
) {
    view.check();
    assert!(budget <= i32::MAX as usize, "budget {budget} too large");
    if kind.is_random() {
        random::collect(view, kind.has_am_noise(), budget, split, rng, out);
    } else {
        assert_eq!(
            target.n_states(),
            view.projection.len(),
            "view built for another target"
        );
        trajectory::collect(target, view, kind, budget, split, max_steps, rng, out);
    }
}

/// Counts of observations by `[true sim label][observed label][reviewed]`,
/// where the true label is `sim_truth[sim_state]` (the simulator-level
/// ground truth).
pub fn confusion(obs: &[Observation], sim_truth: &[bool]) -> [[[u64; 2]; 2]; 2] {
    let mut c = [[[0u64; 2]; 2]; 2];
    for o in obs {
        let truth = sim_truth[o.sim_state as usize];
        c[usize::from(truth)][usize::from(o.label)][usize::from(o.reviewed)] += 1;
    }
    c
}

#[cfg(test)]
mod tests;
