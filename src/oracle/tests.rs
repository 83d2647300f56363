//! Unit tests of `crate::oracle`: the cutoff and tie rules on small tables,
//! and the blind-spot counts on the authors' tables (docs/METHOD.md §9) and on this
//! crate's own learned tables.

use super::*;
use crate::domain::testkit::read_reference;
use crate::domain::{Catcher, Domain, Flappy, World, projection_table};
use crate::rl::{greedy, parse_reference_q};

#[test]
fn cutoff_takes_the_percentile_of_positive_gaps() {
    // Gaps per state: [0, 1, 3], [0, 0, 2] (a tie), [0, 0] only zeros; rows of 3.
    let q = [5.0, 4.0, 2.0, 7.0, 7.0, 5.0, 1.0, 1.0, 1.0];
    // Positive gaps sorted: [1, 2, 3].
    assert_eq!(delta_cutoff(&q, 3, None), 0.0);
    assert_eq!(delta_cutoff(&q, 3, Some(0.0)), 1.0);
    assert_eq!(delta_cutoff(&q, 3, Some(0.5)), 2.0);
    assert_eq!(delta_cutoff(&q, 3, Some(0.7)), 3.0);
    assert_eq!(delta_cutoff(&q, 3, Some(1.0)), 3.0, "clamped to the last");
    assert_eq!(delta_cutoff(&[1.0, 1.0], 2, Some(0.5)), 0.0, "no positive gap");
}

#[test]
fn strict_accepts_only_the_tie_broken_best_action() {
    let q = [5.0, 4.0, 2.0, 7.0, 7.0, 5.0];
    assert_eq!(
        acceptable(&q, 3, 0.0, true),
        vec![true, false, false, false, true, false],
        "the tie at 7 goes to action 1 only"
    );
    assert_eq!(
        acceptable(&q, 3, 0.0, false),
        vec![true, false, false, true, true, false],
        "lenient with delta 0 accepts exact ties"
    );
    assert_eq!(
        acceptable(&q, 3, 2.0, false),
        vec![true, true, false, true, true, true]
    );
}

#[test]
fn ground_truth_marks_a_sim_state_blind_if_any_real_state_is() {
    // Two sim states; real 0,1 -> sim 0; real 2 -> sim 1. Two actions.
    let acc = [true, false, false, true, true, true];
    let gt = ground_truth(&acc, 2, &[0, 1], &[0, 0, 1], 2);
    assert_eq!(gt.real_blind, vec![false, true, false]);
    assert_eq!(gt.sim_blind, vec![true, false]);
    assert_eq!(gt.n_sim_blind(), 1);
}

/// (strict, lenient) simulator blind-spot counts from two Q tables.
fn counts<D: Domain>(s: &D, t: &D, q_sim: &[f64], q_real: &[f64], p: f64) -> (usize, usize) {
    let n = t.n_actions();
    let pi_sim = greedy(q_sim, n);
    let proj = projection_table(s, t);
    let strict = ground_truth(&acceptable(q_real, n, 0.0, true), n, &pi_sim, &proj, s.n_states());
    let delta = delta_cutoff(q_real, n, Some(p));
    let lenient = ground_truth(
        &acceptable(q_real, n, delta, false),
        n,
        &pi_sim,
        &proj,
        s.n_states(),
    );
    (strict.n_sim_blind(), lenient.n_sim_blind())
}

fn reference_pair<D: Domain>(s: &D, t: &D) -> (Vec<f64>, Vec<f64>) {
    let dom = s.name();
    let qs = parse_reference_q(s, &read_reference(&format!("{dom}/source/Q.csv"))).unwrap();
    let qt = parse_reference_q(t, &read_reference(&format!("{dom}/target/Q.csv"))).unwrap();
    (qs, qt)
}

#[test]
fn authors_tables_give_spec_blind_spot_counts() {
    let (cs, ct) = (Catcher::new(World::Source), Catcher::new(World::Target));
    let (qs, qt) = reference_pair(&cs, &ct);
    assert_eq!(counts(&cs, &ct, &qs, &qt, 0.95), (450, 121));
    let (fs, ft) = (Flappy::new(World::Source), Flappy::new(World::Target));
    let (qs, qt) = reference_pair(&fs, &ft);
    let (strict, lenient) = counts(&fs, &ft, &qs, &qt, 0.7);
    println!("flappy, authors' tables: {strict} strict and {lenient} lenient blind spots of 420");
    assert!(lenient <= strict && strict > 0);
}

#[test]
fn own_learned_tables_blind_spot_counts() {
    let (cs, ct) = (Catcher::new(World::Source), Catcher::new(World::Target));
    let tr = crate::rl::tests::catcher_trained();
    let c = counts(&cs, &ct, &tr.source.q, &tr.target.q, 0.95);
    println!("catcher, own tables: {} strict, {} lenient of 900", c.0, c.1);
    // Q-learning converged to the exact Q, so the counts are the authors'.
    assert_eq!(c, (450, 121));
    let (fs, ft) = (Flappy::new(World::Source), Flappy::new(World::Target));
    let tr = crate::rl::tests::flappy_trained();
    let f = counts(&fs, &ft, &tr.source.q, &tr.target.q, 0.7);
    println!("flappy, own tables: {} strict, {} lenient of 420", f.0, f.1);
    assert!(f.1 <= f.0 && f.0 > 0);
}
