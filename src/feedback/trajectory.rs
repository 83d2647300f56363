//! Trajectory feedback (D-A, D-AM, C; docs/METHOD.md §4.2): whole episodes in the
//! target world from the run's open start options, observing every state in
//! which an action is taken (terminal states, and the state an episode is
//! cut in, are never observed). Demonstrations execute the oracle's action;
//! corrections execute the agent's unless the oracle finds it unacceptable.
//! This file does not draw random states (see `random`).

use super::{FeedbackType, Observation, OracleView, Split};
use crate::domain::Domain;
use rand::Rng;

/// Play episodes until at least `budget` states have been observed; the
/// episode that crosses the budget is completed (docs/METHOD.md §4), so the count
/// lands in `[budget, budget + one episode)`. Episode and step indices count
/// from 0 within this call.
#[allow(clippy::too_many_arguments)]
pub(super) fn collect<D: Domain, R: Rng + ?Sized>(
    target: &D,
    view: &OracleView,
    kind: FeedbackType,
    budget: usize,
    split: &Split,
    max_steps: usize,
    rng: &mut R,
    out: &mut Vec<Observation>,
) {
    debug_assert!(kind.is_trajectory());
    if budget == 0 {
        return;
    }
    // With no step allowed no episode observes anything and the loop below
    // would never end.
    assert!(max_steps >= 1, "max_steps must be at least 1");
    assert!(max_steps <= i32::MAX as usize, "max_steps {max_steps} too large");
    let am_noise = kind.has_am_noise();
    let corrections = kind == FeedbackType::C;
    let n_actions = view.n_actions;
    let start_len = out.len();
    let mut episode: i32 = 0;
    while out.len() - start_len < budget {
        let mut ep = target.reset(&split.open_starts, rng);
        for step in 0..max_steps {
            let real = target.observe(&ep);
            let (obs, action) = if corrections {
                let sim = view.projection[real];
                let agent = view.pi_sim[sim];
                let oracle = view.pi_real[real];
                // The oracle watches every action the agent takes and steps
                // in only when it is unacceptable: every label is reviewed.
                let ok = view.acceptable[real * n_actions + agent];
                let obs = Observation {
                    episode,
                    step: step as i32,
                    real_state: real as u32,
                    sim_state: sim as u32,
                    label: !ok,
                    reviewed: true,
                    oracle_action: oracle as u8,
                    agent_action: agent as u8,
                };
                (obs, if ok { agent } else { oracle })
            } else {
                let obs = view.compare(real, am_noise, episode, step as i32);
                (obs, view.pi_real[real])
            };
            out.push(obs);
            if target.step(&mut ep, action, rng).done {
                break;
            }
        }
        episode = episode.checked_add(1).expect("more episodes than fit in i32");
    }
}
