//! Property tests of `crate::feedback` on both benchmark domains with the
//! authors' Q tables (docs/METHOD.md §9) and both oracles: labels against the ground
//! truth, the states each type may visit (computed independently of
//! `collect`), the random sampler's distribution and cap, budgets, start
//! columns and determinism. (Collection speed is measured by `make bench`,
//! whose `collect` row covers every type on both domains.)

use super::*;
use crate::domain::catcher::CatcherEpisode;
use crate::domain::testkit::reference_dir;
use crate::domain::{Catcher, Flappy, World, projection_table};
use crate::oracle::{GroundTruth, acceptable, delta_cutoff, ground_truth};
use crate::rl::{greedy, parse_reference_q};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use std::collections::{HashMap, HashSet};
use std::sync::OnceLock;

/// Step cap of the study's episodes (docs/METHOD.md §3's 100).
const MAX_STEPS: usize = 100;

fn rng(seed: u64) -> Pcg64 {
    Pcg64::seed_from_u64(seed)
}

fn reference_q<D: Domain>(d: &D, dom: &str, world: &str) -> Vec<f64> {
    let path = reference_dir().join(dom).join(world).join("Q.csv");
    let text =
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    parse_reference_q(d, &text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

struct Oracle {
    name: &'static str,
    acc: Vec<bool>,
    gt: GroundTruth,
}

/// One domain's worlds, policies and both oracles, built once per process.
struct Fix<D> {
    source: D,
    target: D,
    proj: Vec<usize>,
    pre: Preimages,
    pi_sim: Vec<usize>,
    pi_real: Vec<usize>,
    oracles: [Oracle; 2],
}

impl<D: Domain> Fix<D> {
    fn new(source: D, target: D, lenient_p: f64) -> Self {
        let dom = source.name();
        let n = target.n_actions();
        let q_sim = reference_q(&source, dom, "source");
        let q_real = reference_q(&target, dom, "target");
        let pi_sim = greedy(&q_sim, n);
        let pi_real = greedy(&q_real, n);
        let proj = projection_table(&source, &target);
        let n_sim = source.n_states();
        let oracle = |name, percentile: Option<f64>| {
            let delta = delta_cutoff(&q_real, n, percentile);
            let acc = acceptable(&q_real, n, delta, percentile.is_none());
            let gt = ground_truth(&acc, n, &pi_sim, &proj, n_sim);
            Oracle { name, acc, gt }
        };
        let oracles = [oracle("strict", None), oracle("lenient", Some(lenient_p))];
        Fix {
            pre: Preimages::new(&proj, n_sim),
            source,
            target,
            proj,
            pi_sim,
            pi_real,
            oracles,
        }
    }

    fn view<'a>(&'a self, o: &'a Oracle) -> OracleView<'a> {
        OracleView {
            n_actions: self.target.n_actions(),
            projection: &self.proj,
            pi_sim: &self.pi_sim,
            pi_real: &self.pi_real,
            acceptable: &o.acc,
            preimages: &self.pre,
        }
    }

    fn run(&self, o: &Oracle, kind: FeedbackType, budget: usize, sp: &Split, seed: u64) -> Vec<Observation> {
        let mut out = Vec::new();
        collect(
            &self.target,
            &self.view(o),
            kind,
            budget,
            sp,
            MAX_STEPS,
            &mut rng(seed),
            &mut out,
        );
        out
    }

    /// The run's split drawn from `seed` at the study's 0.8.
    fn split(&self, seed: u64) -> Split {
        split(&self.source, 0.8, &mut rng(seed))
    }

    /// A split that opens everything and never caps.
    fn open(&self) -> Split {
        Split {
            open_starts: self.source.all_starts(),
            max_sim_states: self.source.n_states(),
        }
    }

    /// The policy of corrections: the agent's action unless the oracle
    /// finds it unacceptable, then the oracle's.
    fn corrected(&self, o: &Oracle, real: usize) -> usize {
        let agent = self.pi_sim[self.proj[real]];
        if o.acc[real * self.target.n_actions() + agent] {
            agent
        } else {
            self.pi_real[real]
        }
    }
}

fn catcher() -> &'static Fix<Catcher> {
    static F: OnceLock<Fix<Catcher>> = OnceLock::new();
    F.get_or_init(|| Fix::new(Catcher::new(World::Source), Catcher::new(World::Target), 0.95))
}

fn flappy() -> &'static Fix<Flappy> {
    static F: OnceLock<Fix<Flappy>> = OnceLock::new();
    F.get_or_init(|| Fix::new(Flappy::new(World::Source), Flappy::new(World::Target), 0.7))
}

/// Run `check` on both domains.
macro_rules! both_domains {
    ($check:ident) => {
        $check(catcher());
        $check(flappy());
    };
}

/// Fields every observation of every type must satisfy, whatever its label.
fn assert_consistent<D: Domain>(f: &Fix<D>, obs: &[Observation]) {
    for o in obs {
        let real = o.real_state as usize;
        assert_eq!(o.sim_state as usize, f.proj[real], "{o:?}");
        assert_eq!(usize::from(o.oracle_action), f.pi_real[real], "{o:?}");
        assert_eq!(usize::from(o.agent_action), f.pi_sim[f.proj[real]], "{o:?}");
    }
}

/// `(start, len)` of each episode, checking that episodes are numbered
/// 0, 1, ... and steps 0, 1, ... within each.
fn episodes(obs: &[Observation]) -> Vec<(usize, usize)> {
    let mut eps: Vec<(usize, usize)> = Vec::new();
    for (i, o) in obs.iter().enumerate() {
        if o.step == 0 {
            assert_eq!(o.episode as usize, eps.len(), "episodes numbered in order");
            eps.push((i, 1));
        } else {
            assert_eq!(o.episode as usize + 1, eps.len(), "one episode at a time");
            let last = eps.last_mut().expect("first observation has step 0");
            assert_eq!(o.step as usize, last.1, "steps numbered in order");
            last.1 += 1;
        }
    }
    eps
}

/// The real-state sequence `policy` plays from each of `starts`, keyed by
/// its first state (both domains are deterministic once the episode has
/// started, and the first state identifies the start configuration).
fn rollouts<D: Domain>(
    t: &D,
    starts: &[D::Episode],
    policy: impl Fn(usize) -> usize,
    max_steps: usize,
) -> HashMap<usize, Vec<usize>> {
    let mut r = rng(0);
    let mut all = HashMap::new();
    for start in starts {
        let mut ep = start.clone();
        let mut states = Vec::new();
        for _ in 0..max_steps {
            let s = t.observe(&ep);
            states.push(s);
            if t.step(&mut ep, policy(s), &mut r).done {
                break;
            }
        }
        let first = states[0];
        assert!(
            all.insert(first, states).is_none(),
            "two start configurations share a first state"
        );
    }
    all
}

/// Every real state some episode of `policy` from `starts` observes.
fn rollout_states<D: Domain>(
    t: &D,
    starts: &[D::Episode],
    policy: impl Fn(usize) -> usize,
    max_steps: usize,
) -> HashSet<usize> {
    rollouts(t, starts, policy, max_steps)
        .into_values()
        .flatten()
        .collect()
}

/// Every Catcher start configuration from the open columns: each player
/// column, each fruit type the column can carry.
fn catcher_starts(open: &[usize]) -> Vec<CatcherEpisode> {
    let mut v = Vec::new();
    for &col in open {
        for px in 0..10 {
            for bad in [false, true] {
                if bad && col < 5 {
                    continue;
                }
                v.push(CatcherEpisode {
                    player_x: px * 50,
                    fruit_x: col as i32 * 50,
                    fruit_y: 0,
                    bad,
                });
            }
        }
    }
    v
}

/// FlappyBird's three pipes: high gap (steel), low gap steel, low gap copper.
fn flappy_starts(t: &Flappy) -> Vec<<Flappy as Domain>::Episode> {
    vec![
        t.start_episode(25.0, false),
        t.start_episode(150.0, false),
        t.start_episode(150.0, true),
    ]
}

/// Pearson's statistic of `counts` against `expected`.
fn chi_square(counts: &[u64], expected: &[f64]) -> f64 {
    counts
        .iter()
        .zip(expected)
        .map(|(&c, &e)| (c as f64 - e).powi(2) / e)
        .sum()
}

/// The chi-square quantile at `z` standard normal deviations above the mean
/// (Wilson-Hilferty), accurate to well under a percent at these df.
fn chi_square_quantile(df: usize, z: f64) -> f64 {
    let k = df as f64;
    let h = 2.0 / (9.0 * k);
    k * (1.0 - h + z * h.sqrt()).powi(3)
}

// ---------------------------------------------------------------- types

#[test]
fn type_names_flags_and_parse() {
    let names: Vec<&str> = FeedbackType::ALL.iter().map(|t| t.name()).collect();
    assert_eq!(names, ["R-A", "R-AM", "D-A", "D-AM", "C"]);
    for t in FeedbackType::ALL.iter().copied() {
        assert_eq!(t.name().parse::<FeedbackType>().ok(), Some(t));
        assert_eq!(t.to_string(), t.name());
        assert_ne!(t.is_random(), t.is_trajectory());
    }
    assert_eq!("r-a".parse::<FeedbackType>().ok(), None);
    assert_eq!("RA".parse::<FeedbackType>().ok(), None);
    assert_eq!("".parse::<FeedbackType>().ok(), None);
    use FeedbackType::*;
    let flags: Vec<(bool, bool)> = FeedbackType::ALL
        .iter()
        .map(|t| (t.is_random(), t.has_am_noise()))
        .collect();
    assert_eq!(
        flags,
        [
            (true, false),
            (true, true),
            (false, false),
            (false, true),
            (false, false)
        ]
    );
    assert!(C.is_trajectory() && DA.is_trajectory() && !RAM.is_trajectory());
}

#[test]
fn confusion_counts_by_truth_label_and_review() {
    let o = |sim: u32, label: bool, reviewed: bool| Observation {
        episode: -1,
        step: 0,
        real_state: sim,
        sim_state: sim,
        label,
        reviewed,
        oracle_action: 0,
        agent_action: 0,
    };
    let truth = [false, true];
    let obs = [
        o(0, false, true),
        o(0, false, true),
        o(0, true, false),
        o(1, true, true),
        o(1, false, true),
        o(1, true, false),
        o(1, true, false),
    ];
    let c = confusion(&obs, &truth);
    assert_eq!(c[0], [[0, 2], [1, 0]]);
    assert_eq!(c[1], [[0, 1], [2, 1]]);
    assert_eq!(confusion(&[], &truth), [[[0; 2]; 2]; 2]);
}

// ---------------------------------------------------------------- split

#[test]
fn catcher_split_opens_four_of_each_half_and_caps_720() {
    let f = catcher();
    let mut different = false;
    let first = f.split(0);
    for seed in 0..30 {
        let sp = f.split(seed);
        assert_eq!(sp.max_sim_states, 720);
        assert_eq!(sp.open_starts.len(), 8);
        assert!(sp.open_starts.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(sp.open_starts.iter().filter(|&&c| c < 5).count(), 4);
        assert_eq!(
            sp.open_starts.iter().filter(|&&c| (5..10).contains(&c)).count(),
            4
        );
        assert_eq!(sp, f.split(seed), "seeded");
        different |= sp != first;
    }
    assert!(different, "the split varies with the seed");
}

#[test]
fn flappy_split_opens_its_one_option_and_caps_336() {
    let f = flappy();
    for seed in 0..5 {
        assert_eq!(
            f.split(seed),
            Split {
                open_starts: vec![0],
                max_sim_states: 336
            }
        );
    }
}

#[test]
fn split_cap_floors_and_stays_positive() {
    let f = catcher();
    assert_eq!(split(&f.source, 1.0, &mut rng(0)).max_sim_states, 900);
    assert_eq!(split(&f.source, 0.5, &mut rng(0)).max_sim_states, 450);
    assert_eq!(
        split(&f.source, 0.001, &mut rng(0)).max_sim_states,
        1,
        "floor 0.9 kept at 1"
    );
    assert_eq!(split(&flappy().source, 0.7, &mut rng(0)).max_sim_states, 294);
}

#[test]
fn preimages_invert_the_projection() {
    fn check<D: Domain>(f: &Fix<D>) {
        let n_sim = f.source.n_states();
        assert_eq!(f.pre.n_sim(), n_sim);
        assert_eq!(f.pre.n_real(), f.target.n_states());
        assert_eq!(f.pre.drawable().len(), n_sim, "every sim state has a preimage");
        let mut total = 0;
        for s in 0..n_sim {
            let reals = f.pre.of(s);
            assert!(reals.windows(2).all(|w| w[0] < w[1]));
            assert!(reals.iter().all(|&r| f.proj[r as usize] == s));
            let expect = (0..f.proj.len()).filter(|&r| f.proj[r] == s).count();
            assert_eq!(reals.len(), expect);
            total += reals.len();
        }
        assert_eq!(total, f.proj.len());
    }
    both_domains!(check);
    // A simulator state without preimage is not drawable.
    let p = Preimages::new(&[0, 2, 2], 3);
    assert_eq!(p.drawable(), &[0, 2]);
    assert!(p.of(1).is_empty());
    assert_eq!(p.of(2), &[1, 2]);
}

// ---------------------------------------------------------------- labels

/// R-A, D-A and C: every label is reviewed, and is exactly the ground truth
/// of the real state, so every 1 falls on a real and a simulator blind spot.
#[test]
fn verified_types_label_exactly_the_real_blind_spots() {
    fn check<D: Domain>(f: &Fix<D>) {
        for o in &f.oracles {
            for kind in [FeedbackType::RA, FeedbackType::DA, FeedbackType::C] {
                let obs = f.run(o, kind, 3000, &f.split(1), 7);
                assert_consistent(f, &obs);
                let ctx = format!("{} {} {}", f.source.name(), o.name, kind);
                let mut ones = 0;
                for ob in &obs {
                    let real = ob.real_state as usize;
                    assert!(ob.reviewed, "{ctx}: {ob:?} unreviewed");
                    if ob.label {
                        ones += 1;
                        assert!(o.gt.real_blind[real], "{ctx}: 1 on a safe real state {ob:?}");
                        assert!(
                            o.gt.sim_blind[ob.sim_state as usize],
                            "{ctx}: 1 on a safe sim state"
                        );
                    }
                    assert_eq!(ob.label, o.gt.real_blind[real], "{ctx}: {ob:?}");
                }
                // Non-vacuous: both labels occur in every combination.
                assert!(
                    ones > 0 && ones < obs.len(),
                    "{ctx}: {ones} ones of {}",
                    obs.len()
                );
            }
        }
    }
    both_domains!(check);
}

/// R-AM and D-AM: a 1 exactly on a mismatch, never reviewed; every match a
/// reviewed 0. The same seed visits the same states as the verified twin,
/// whose 1s are a subset of the mismatch 1s.
#[test]
fn mismatch_types_label_every_mismatch_unreviewed() {
    fn check<D: Domain>(f: &Fix<D>) {
        let sp = f.split(2);
        for o in &f.oracles {
            for (am, verified) in [
                (FeedbackType::RAM, FeedbackType::RA),
                (FeedbackType::DAM, FeedbackType::DA),
            ] {
                let obs = f.run(o, am, 3000, &sp, 9);
                let twin = f.run(o, verified, 3000, &sp, 9);
                assert_consistent(f, &obs);
                let ctx = format!("{} {} {}", f.source.name(), o.name, am);
                let mismatches = obs
                    .iter()
                    .filter(|ob| ob.oracle_action != ob.agent_action)
                    .count();
                assert!(mismatches > 0 && mismatches < obs.len(), "{ctx}: {mismatches}");
                for ob in &obs {
                    let mismatch = ob.oracle_action != ob.agent_action;
                    assert_eq!(ob.label, mismatch, "{ctx}: {ob:?}");
                    assert_eq!(ob.reviewed, !mismatch, "{ctx}: {ob:?}");
                }
                assert_eq!(obs.len(), twin.len(), "{ctx}");
                for (a, v) in obs.iter().zip(&twin) {
                    assert_eq!(
                        (a.episode, a.step, a.real_state),
                        (v.episode, v.step, v.real_state)
                    );
                    assert!(a.label || !v.label, "{ctx}: a verified 1 the mismatch missed");
                }
            }
        }
    }
    both_domains!(check);
}

// ---------------------------------------------------------------- visits

/// Demonstrations visit exactly the states `pi_real` reaches from the open
/// starts, and corrections exactly those the corrected policy reaches, the
/// reachable sets found by playing every start configuration by hand.
#[test]
fn trajectories_visit_exactly_what_their_policy_reaches() {
    fn check<D: Domain>(f: &Fix<D>, starts: &[D::Episode], sp: &Split) {
        for o in &f.oracles {
            let ctx = format!("{} {}", f.source.name(), o.name);
            let demo = rollout_states(&f.target, starts, |s| f.pi_real[s], MAX_STEPS);
            let corr = rollout_states(&f.target, starts, |s| f.corrected(o, s), MAX_STEPS);
            let agent = rollout_states(&f.target, starts, |s| f.pi_sim[f.proj[s]], MAX_STEPS);
            // The test has teeth: running the wrong policy visits other states.
            assert_ne!(demo, agent, "{ctx}");
            assert_ne!(corr, agent, "{ctx}");
            // With the strict oracle only `a* = pi_real(s)` is acceptable, so
            // corrections execute exactly the demonstrator's actions; only
            // the lenient oracle lets an acceptable agent action through.
            if o.name == "strict" {
                assert_eq!(corr, demo, "{ctx}");
            } else {
                assert_ne!(corr, demo, "{ctx}");
            }
            for (kind, expect) in [
                (FeedbackType::DA, &demo),
                (FeedbackType::DAM, &demo),
                (FeedbackType::C, &corr),
            ] {
                // Enough episodes to hit all start configurations.
                let obs = f.run(o, kind, 30_000, sp, 3);
                let visited: HashSet<usize> = obs.iter().map(|ob| ob.real_state as usize).collect();
                assert!(
                    visited.is_subset(expect),
                    "{ctx} {kind}: a state the policy cannot reach"
                );
                assert_eq!(&visited, expect, "{ctx} {kind}: a reachable state never visited");
            }
        }
    }
    let c = catcher();
    let sp = c.split(4);
    check(c, &catcher_starts(&sp.open_starts), &sp);
    let fl = flappy();
    check(fl, &flappy_starts(&fl.target), &fl.split(4));
}

/// Catcher's exact model: each observed state follows from the previous one
/// by the action the type executes, and each episode ends on a terminal step.
#[test]
fn catcher_transitions_follow_the_executed_action() {
    let f = catcher();
    let m = f.target.model().expect("catcher has a model");
    for o in &f.oracles {
        for kind in [FeedbackType::DA, FeedbackType::DAM, FeedbackType::C] {
            let obs = f.run(o, kind, 2000, &f.split(5), 11);
            let executed = |ob: &Observation| match kind {
                FeedbackType::C if !ob.label => usize::from(ob.agent_action),
                _ => usize::from(ob.oracle_action),
            };
            for (start, len) in episodes(&obs) {
                assert_eq!(len, 9, "catcher episodes last 9 steps");
                let ep = &obs[start..start + len];
                for (i, ob) in ep.iter().enumerate() {
                    let next = m.outcomes(ob.real_state as usize, executed(ob))[0].next;
                    assert_eq!(
                        next,
                        ep.get(i + 1).map(|n| n.real_state as usize),
                        "{} {kind}",
                        o.name
                    );
                }
            }
        }
    }
}

#[test]
fn catcher_episodes_start_only_in_open_columns() {
    let f = catcher();
    for seed in 0..6 {
        let sp = f.split(seed);
        for kind in [FeedbackType::DA, FeedbackType::DAM, FeedbackType::C] {
            let obs = f.run(&f.oracles[0], kind, 4000, &sp, 100 + seed);
            let mut cols = HashSet::new();
            for (start, _) in episodes(&obs) {
                let c = f.target.state(obs[start].real_state as usize);
                assert_eq!(c[2], 0, "episode starts at the top");
                assert_eq!(c[1] % 50, 0);
                let col = (c[1] / 50) as usize;
                assert!(
                    sp.open_starts.contains(&col),
                    "column {col} not in {:?}",
                    sp.open_starts
                );
                cols.insert(col);
            }
            assert_eq!(cols.len(), 8, "every open column is used");
        }
    }
}

// ---------------------------------------------------------------- budgets

/// Each episode is the whole state sequence its policy plays from its start
/// (found by replaying every start configuration), so the last episode is
/// completed, not cut at the budget; and the count lands in
/// `[B, B + last episode)`.
#[test]
fn trajectory_counts_complete_the_last_episode_only() {
    fn check<D: Domain>(f: &Fix<D>, starts: &[D::Episode], sp: &Split) {
        for o in &f.oracles {
            for kind in [FeedbackType::DA, FeedbackType::DAM, FeedbackType::C] {
                let play = |s: usize| {
                    if kind == FeedbackType::C {
                        f.corrected(o, s)
                    } else {
                        f.pi_real[s]
                    }
                };
                let whole = rollouts(&f.target, starts, play, MAX_STEPS);
                let ctx = format!("{} {} {kind}", f.source.name(), o.name);
                for budget in [1, 8, 9, 10, 250, 1001, 7500] {
                    let obs = f.run(o, kind, budget, sp, budget as u64);
                    let eps = episodes(&obs);
                    for &(start, len) in &eps {
                        let states: Vec<usize> = obs[start..start + len]
                            .iter()
                            .map(|ob| ob.real_state as usize)
                            .collect();
                        assert_eq!(
                            Some(&states),
                            whole.get(&states[0]),
                            "{ctx} {budget}: not a whole episode of the policy"
                        );
                    }
                    let (_, last) = *eps.last().unwrap();
                    assert!(obs.len() >= budget, "{ctx} {budget}: {}", obs.len());
                    assert!(obs.len() - last < budget, "{ctx} {budget}: a whole extra episode");
                }
                assert!(f.run(o, kind, 0, sp, 0).is_empty());
            }
        }
    }
    let c = catcher();
    let sp = c.split(6);
    check(c, &catcher_starts(&sp.open_starts), &sp);
    let fl = flappy();
    check(fl, &flappy_starts(&fl.target), &fl.split(6));
}

#[test]
fn step_cap_cuts_episodes() {
    fn check<D: Domain>(f: &Fix<D>, cap: usize) {
        let view = f.view(&f.oracles[0]);
        for kind in [FeedbackType::DA, FeedbackType::C] {
            let mut out = Vec::new();
            collect(&f.target, &view, kind, 100, &f.open(), cap, &mut rng(1), &mut out);
            // Neither domain can end an episode this early.
            assert!(episodes(&out).iter().all(|&(_, len)| len == cap), "{kind}");
            assert_eq!(out.len(), 100usize.div_ceil(cap) * cap);
        }
    }
    check(catcher(), 4);
    check(flappy(), 10);
}

#[test]
fn random_types_give_exactly_the_budget_numbered_by_draw() {
    fn check<D: Domain>(f: &Fix<D>) {
        for kind in [FeedbackType::RA, FeedbackType::RAM] {
            for budget in [0, 1, 250, 7500] {
                let obs = f.run(&f.oracles[1], kind, budget, &f.split(8), 8);
                assert_eq!(obs.len(), budget);
                assert_consistent(f, &obs);
                for (i, ob) in obs.iter().enumerate() {
                    assert_eq!((ob.episode, ob.step), (-1, i as i32));
                }
            }
        }
    }
    both_domains!(check);
}

#[test]
fn collect_appends_to_the_buffer() {
    let f = catcher();
    let view = f.view(&f.oracles[0]);
    let sp = f.split(0);
    for kind in FeedbackType::ALL.iter().copied() {
        let fresh = f.run(&f.oracles[0], kind, 300, &sp, 5);
        let mut out = fresh[..3].to_vec();
        collect(&f.target, &view, kind, 300, &sp, MAX_STEPS, &mut rng(5), &mut out);
        assert_eq!(out[..3], fresh[..3]);
        assert_eq!(out[3..], fresh[..]);
    }
}

// ---------------------------------------------------------------- random draws

/// Once `max_sim_states` distinct simulator states are seen, no new one
/// comes up; with a budget this large the cap is reached exactly.
#[test]
fn random_feedback_respects_the_distinct_state_cap() {
    fn check<D: Domain>(f: &Fix<D>, cap: usize) {
        for kind in [FeedbackType::RA, FeedbackType::RAM] {
            for seed in 0..3 {
                let sp = f.split(seed);
                assert_eq!(sp.max_sim_states, cap);
                let obs = f.run(&f.oracles[0], kind, 7500, &sp, seed);
                let distinct: HashSet<u32> = obs.iter().map(|o| o.sim_state).collect();
                assert_eq!(distinct.len(), cap, "{kind}: the cap binds exactly");
            }
            let small = Split {
                open_starts: vec![0],
                max_sim_states: 5,
            };
            let obs = f.run(&f.oracles[0], kind, 1000, &small, 1);
            let distinct: HashSet<u32> = obs.iter().map(|o| o.sim_state).collect();
            assert_eq!(distinct.len(), 5);
        }
    }
    check(catcher(), 720);
    check(flappy(), 336);
}

/// Without a cap, every simulator state is equally likely, and each real
/// preimage gets an equal share of its simulator state's mass. The
/// threshold sits six standard deviations above the mean of the statistic
/// (a chance failure near 1e-9), and the sampler a careless implementation
/// would write, uniform over real states, lands far above it.
#[test]
fn random_draws_make_every_simulator_state_equally_likely() {
    fn check<D: Domain>(f: &Fix<D>) {
        const N: usize = 100_000;
        let n_sim = f.source.n_states();
        let n_real = f.target.n_states();
        let obs = f.run(&f.oracles[0], FeedbackType::RA, N, &f.open(), 42);
        let mut sim = vec![0u64; n_sim];
        let mut real = vec![0u64; n_real];
        for o in &obs {
            sim[o.sim_state as usize] += 1;
            real[o.real_state as usize] += 1;
        }
        let sim_expect = vec![N as f64 / n_sim as f64; n_sim];
        let real_expect: Vec<f64> = (0..n_real)
            .map(|r| sim_expect[0] / f.pre.of(f.proj[r]).len() as f64)
            .collect();
        let sim_limit = chi_square_quantile(n_sim - 1, 6.0);
        let real_limit = chi_square_quantile(n_real - 1, 6.0);
        let sim_stat = chi_square(&sim, &sim_expect);
        let real_stat = chi_square(&real, &real_expect);
        let dom = f.source.name();
        assert!(sim_stat < sim_limit, "{dom}: sim chi2 {sim_stat} >= {sim_limit}");
        assert!(
            real_stat < real_limit,
            "{dom}: real chi2 {real_stat} >= {real_limit}"
        );

        // The wrong sampler: a real state uniformly.
        let mut r = rng(42);
        let mut wrong_sim = vec![0u64; n_sim];
        let mut wrong_real = vec![0u64; n_real];
        for _ in 0..N {
            let s = r.random_range(0..n_real);
            wrong_sim[f.proj[s]] += 1;
            wrong_real[s] += 1;
        }
        let wrong_sim_stat = chi_square(&wrong_sim, &sim_expect);
        let wrong_real_stat = chi_square(&wrong_real, &real_expect);
        assert!(
            wrong_sim_stat > sim_limit,
            "{dom}: wrong sampler {wrong_sim_stat}"
        );
        assert!(
            wrong_real_stat > real_limit,
            "{dom}: wrong sampler {wrong_real_stat}"
        );
    }
    both_domains!(check);
}

/// With the cap reached, the draws that follow are uniform over the seen
/// simulator states (docs/METHOD.md §4.1: draws are repeated until a seen state comes up).
#[test]
fn capped_draws_are_uniform_over_the_seen_states() {
    let f = catcher();
    const N: usize = 150_000;
    let sp = f.split(3);
    let obs = f.run(&f.oracles[0], FeedbackType::RAM, N, &sp, 13);
    let mut first = vec![usize::MAX; 900];
    for (i, o) in obs.iter().enumerate() {
        let s = o.sim_state as usize;
        first[s] = first[s].min(i);
    }
    let filled = first.iter().filter(|&&i| i != usize::MAX).max().copied().unwrap();
    let seen: Vec<usize> = (0..900).filter(|&s| first[s] != usize::MAX).collect();
    assert_eq!(seen.len(), 720);
    let after = &obs[filled + 1..];
    assert!(after.len() > N - 5000);
    let mut counts = vec![0u64; 900];
    for o in after {
        counts[o.sim_state as usize] += 1;
    }
    let counts: Vec<u64> = seen.iter().map(|&s| counts[s]).collect();
    let expect = vec![after.len() as f64 / 720.0; 720];
    let stat = chi_square(&counts, &expect);
    let limit = chi_square_quantile(719, 6.0);
    assert!(stat < limit, "chi2 {stat} >= {limit}");
}

// ---------------------------------------------------------------- determinism

#[test]
fn same_seed_same_observations() {
    fn check<D: Domain>(f: &Fix<D>) {
        let sp = f.split(9);
        for o in &f.oracles {
            for kind in FeedbackType::ALL.iter().copied() {
                let a = f.run(o, kind, 500, &sp, 77);
                assert_eq!(a, f.run(o, kind, 500, &sp, 77), "{kind}");
                assert_ne!(a, f.run(o, kind, 500, &sp, 78), "{kind}: seed ignored");
            }
        }
    }
    both_domains!(check);
}
