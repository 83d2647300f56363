//! Random feedback (R-A, R-AM; docs/METHOD.md §4.1–4.2): independent draws of real
//! states under which every simulator state is equally likely, capped at
//! `Split::max_sim_states` distinct simulator states per cell. Labelling is
//! `OracleView::compare`; this file only decides which states are asked
//! about. It runs no episodes and ignores start options.

use super::{Observation, OracleView, Split};
use rand::Rng;

/// Append exactly `budget` random observations to `out`.
///
/// A draw picks a simulator state uniformly among the drawable ones, then
/// one of its real preimages uniformly, so a simulator state with two real
/// states gives each half its mass (docs/METHOD.md §4.2). Drawing the real state
/// uniformly instead would weight simulator states by their preimage count.
///
/// The cap: while fewer than `max_sim_states` distinct simulator states have
/// come up, draws are free; after that docs/METHOD.md §4.1 redraws until an already
/// seen state comes up. We draw uniformly from the seen set instead, which is
/// the same distribution: conditioning the uniform simulator draw on landing
/// in the seen set `S` gives each member mass `(1/n) / (|S|/n) = 1/|S|`, and
/// the preimage is drawn after the simulator state in both schemes, with the
/// same conditional law. Only the number of RNG calls differs (rejection
/// would need `n/|S|` tries per draw on average), not what comes out.
pub(super) fn collect<R: Rng + ?Sized>(
    view: &OracleView,
    am_noise: bool,
    budget: usize,
    split: &Split,
    rng: &mut R,
    out: &mut Vec<Observation>,
) {
    if budget == 0 {
        return;
    }
    let pre = view.preimages;
    let drawable = pre.drawable();
    assert!(!drawable.is_empty(), "no simulator state has a real preimage");
    let cap = split.max_sim_states;
    assert!(cap >= 1, "a split that caps random feedback at 0 states");
    out.reserve(budget);

    let draw_real = |sim: usize, rng: &mut R| -> usize {
        let reals = pre.of(sim);
        // A single preimage needs no draw; skipping it saves an RNG call on
        // most states of both benchmark domains.
        let k = if reals.len() == 1 {
            0
        } else {
            rng.random_range(0..reals.len())
        };
        reals[k] as usize
    };

    if cap >= drawable.len() {
        // The cap can never bind: skip the bookkeeping.
        for i in 0..budget {
            let sim = drawable[rng.random_range(0..drawable.len())] as usize;
            let real = draw_real(sim, rng);
            out.push(view.compare(real, am_noise, -1, i as i32));
        }
        return;
    }

    let mut is_seen = vec![false; pre.n_sim()];
    let mut seen: Vec<u32> = Vec::with_capacity(cap);
    for i in 0..budget {
        let sim = if seen.len() < cap {
            let s = drawable[rng.random_range(0..drawable.len())];
            if !std::mem::replace(&mut is_seen[s as usize], true) {
                seen.push(s);
            }
            s
        } else {
            seen[rng.random_range(0..seen.len())]
        } as usize;
        let real = draw_real(sim, rng);
        out.push(view.compare(real, am_noise, -1, i as i32));
    }
}
