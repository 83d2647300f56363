//! Tests of the aggregators on hand-made and seeded random data: EM's
//! monotone log-likelihood, recovery of known parameters, the constrained
//! variant's guarantees, MV/AL rules, absence of NaN on degenerate input,
//! and agreement with a brute-force reference EM. The 1979 reproduction
//! lives in `tests_1979.rs`. Test-only code: randomness is allowed here.

use super::*;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

// ---------- helpers ----------

fn draw(rng: &mut Pcg64, probs: &[f64]) -> usize {
    let u: f64 = rng.random();
    let mut acc = 0.0;
    for (i, &p) in probs.iter().enumerate() {
        acc += p;
        if u < acc {
            return i;
        }
    }
    probs.len() - 1
}

/// A random distribution over `k` outcomes, sometimes with exact zeros so
/// that `log 0` paths are exercised.
fn random_dist(rng: &mut Pcg64, k: usize) -> Vec<f64> {
    let mut v: Vec<f64> = (0..k)
        .map(|_| {
            if rng.random_bool(0.2) {
                0.0
            } else {
                rng.random::<f64>()
            }
        })
        .collect();
    if v.iter().sum::<f64>() == 0.0 {
        v[0] = 1.0;
    }
    let s: f64 = v.iter().sum();
    v.iter().map(|x| x / s).collect()
}

/// Random counts: either pure noise or drawn from a random DS model.
fn random_counts(rng: &mut Pcg64, k: usize, n_obs: usize, n_items: usize) -> Counts {
    let model = rng.random_bool(0.5);
    let prior = random_dist(rng, k);
    let conf: Vec<Vec<f64>> = (0..n_obs * k).map(|_| random_dist(rng, k)).collect();
    let mut dense = vec![0u32; n_items * n_obs * k];
    for i in 0..n_items {
        let class = draw(rng, &prior);
        for o in 0..n_obs {
            let n_labels = rng.random_range(0..=4);
            for _ in 0..n_labels {
                let l = if model {
                    draw(rng, &conf[o * k + class])
                } else {
                    rng.random_range(0..k)
                };
                dense[(i * n_obs + o) * k + l] += 1;
            }
        }
    }
    Counts::from_dense(k, n_obs, &dense)
}

/// Samples `n_items` items, each with `labels_per_item` labels from
/// uniformly chosen observers, from a known DS model. Returns counts and
/// the true classes.
fn synthetic(
    rng: &mut Pcg64,
    prior: &[f64],
    conf: &[Vec<Vec<f64>>],
    n_items: usize,
    labels_per_item: usize,
) -> (Counts, Vec<usize>) {
    let k = prior.len();
    let n_obs = conf.len();
    let mut dense = vec![0u32; n_items * n_obs * k];
    let mut truth = Vec::with_capacity(n_items);
    for i in 0..n_items {
        let class = draw(rng, prior);
        truth.push(class);
        for _ in 0..labels_per_item {
            let o = rng.random_range(0..n_obs);
            let l = draw(rng, &conf[o][class]);
            dense[(i * n_obs + o) * k + l] += 1;
        }
    }
    (Counts::from_dense(k, n_obs, &dense), truth)
}

/// Direct observed-data log-likelihood from parameters, with plain
/// products and `powi` (fine for the small counts used here).
fn brute_log_likelihood(c: &Counts, prior: &[f64], conf: &[f64]) -> f64 {
    let k = c.k();
    (0..c.n_items())
        .map(|i| {
            let z: f64 = (0..k)
                .map(|j| {
                    let mut p = prior[j];
                    for (o, l, n) in c.item_cells(i) {
                        p *= conf[(o * k + j) * k + l].powi(n as i32);
                    }
                    p
                })
                .sum();
            z.ln()
        })
        .sum()
}

/// A second, deliberately naive classic DS: dense loops, probabilities in
/// linear space, same initialisation and stopping rule. Only valid for
/// small counts (no underflow).
fn brute_ds(c: &Counts, max_iter: usize, tol: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>, usize) {
    let (n, k, m) = (c.n_items(), c.k(), c.n_observers());
    let cnt = |i: usize, o: usize, l: usize| f64::from(c.count(i, o, l));
    let mut t = vec![vec![0.0; k]; n];
    for (i, row) in t.iter_mut().enumerate() {
        let tot: f64 = (0..m)
            .flat_map(|o| (0..k).map(move |l| (o, l)))
            .map(|(o, l)| cnt(i, o, l))
            .sum();
        for (j, x) in row.iter_mut().enumerate() {
            *x = if tot > 0.0 {
                (0..m).map(|o| cnt(i, o, j)).sum::<f64>() / tot
            } else {
                1.0 / k as f64
            };
        }
    }
    let mut old: Option<(Vec<f64>, Vec<f64>)> = None;
    let mut it = 0;
    loop {
        it += 1;
        let p: Vec<f64> = (0..k)
            .map(|j| t.iter().map(|r| r[j]).sum::<f64>() / n as f64)
            .collect();
        let mut pi = vec![0.0; m * k * k];
        for o in 0..m {
            for j in 0..k {
                for l in 0..k {
                    pi[(o * k + j) * k + l] = (0..n).map(|i| t[i][j] * cnt(i, o, l)).sum();
                }
                let s: f64 = (0..k).map(|l| pi[(o * k + j) * k + l]).sum();
                for l in 0..k {
                    let x = &mut pi[(o * k + j) * k + l];
                    *x = if s > 0.0 { *x / s } else { 1.0 / k as f64 };
                }
            }
        }
        for (i, row) in t.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = p[j];
                for o in 0..m {
                    for l in 0..k {
                        *x *= pi[(o * k + j) * k + l].powi(c.count(i, o, l) as i32);
                    }
                }
            }
            let s: f64 = row.iter().sum();
            for x in row.iter_mut() {
                *x /= s;
            }
        }
        let done = match &old {
            Some((po, pio)) => {
                let dp: f64 = p.iter().zip(po).map(|(a, b)| (a - b).abs()).sum();
                let dpi: f64 = pi.iter().zip(pio).map(|(a, b)| (a - b).abs()).sum();
                dp < tol && dpi < tol
            }
            None => false,
        };
        if done || it >= max_iter {
            return (t.concat(), p, pi, it);
        }
        old = Some((p, pi));
    }
}

fn assert_all_finite(r: &DsResult, what: &str) {
    for (name, v) in [
        ("posterior", &r.posterior),
        ("prior", &r.prior),
        ("confusion", &r.confusion),
        ("trace", &r.log_likelihood_trace),
    ] {
        assert!(
            v.iter().all(|x| x.is_finite()),
            "{what}: non-finite {name}: {v:?}"
        );
    }
    assert!(r.log_likelihood.is_finite(), "{what}: log-likelihood");
    let k = r.k();
    for row in r.posterior.chunks_exact(k).chain(r.confusion.chunks_exact(k)) {
        let s: f64 = row.iter().sum();
        assert!((s - 1.0).abs() < 1e-9, "{what}: row sums to {s}");
    }
    assert!(
        (r.prior.iter().sum::<f64>() - 1.0).abs() < 1e-9,
        "{what}: prior sum"
    );
}

fn assert_monotone(trace: &[f64], what: &str) {
    for w in trace.windows(2) {
        let slack = 1e-9 * w[0].abs().max(1.0);
        assert!(
            w[1] >= w[0] - slack,
            "{what}: log-likelihood fell {} -> {}",
            w[0],
            w[1]
        );
    }
}

// ---------- 1. EM never decreases the log-likelihood ----------

#[test]
fn classic_log_likelihood_never_decreases_on_random_inputs() {
    let mut rng = Pcg64::seed_from_u64(0x5eed_0001);
    // tol 0 forces all 60 iterations, so late, tiny steps are checked too.
    let opts = DsOptions {
        max_iter: 60,
        tol: 0.0,
        ..DsOptions::default()
    };
    for case in 0..300 {
        let k = rng.random_range(2..=4);
        let n_obs = rng.random_range(1..=4);
        let n_items = rng.random_range(1..=60);
        let c = random_counts(&mut rng, k, n_obs, n_items);
        let r = dawid_skene(&c, &[], &opts);
        let what = format!("case {case} (k={k}, obs={n_obs}, items={n_items})");
        assert_eq!(r.log_likelihood_trace.len(), 60, "{what}");
        assert_monotone(&r.log_likelihood_trace, &what);
        assert_all_finite(&r, &what);
        // The reported log-likelihood is that of the returned parameters.
        let direct = brute_log_likelihood(&c, &r.prior, &r.confusion);
        assert!(
            (direct - r.log_likelihood).abs() < 1e-8 * direct.abs().max(1.0),
            "{what}"
        );
    }
}

#[test]
fn clamped_and_constrained_log_likelihood_never_decreases() {
    // What is true: both variants are EM for a model whose parameter space
    // is restricted (constrained) or whose clamped items have an observed
    // class, so the monotonicity holds from the first iteration on.
    let mut rng = Pcg64::seed_from_u64(0x5eed_0002);
    for case in 0..300 {
        let constrained = case % 2 == 0;
        let k = if constrained { 2 } else { rng.random_range(2..=4) };
        let n_obs = rng.random_range(1..=4);
        let n_items = rng.random_range(1..=60);
        let c = random_counts(&mut rng, k, n_obs, n_items);
        // Flags may disagree with the counts (an item flagged without any
        // label 1), which exercises the clamp on its own.
        let reviewed: Vec<bool> = (0..n_items).map(|_| rng.random_bool(0.2)).collect();
        let opts = DsOptions {
            max_iter: 60,
            tol: 0.0,
            constrained,
            clamp_reviewed: !constrained,
        };
        let r = dawid_skene(&c, &reviewed, &opts);
        let what = format!("case {case} constrained={constrained}");
        assert_monotone(&r.log_likelihood_trace, &what);
        assert_all_finite(&r, &what);
    }
}

// ---------- 2. recovery of known parameters; DS beats MV ----------

#[test]
fn recovers_known_prior_and_confusion() {
    let mut rng = Pcg64::seed_from_u64(0x5eed_0003);
    let prior = [0.5, 0.3, 0.2];
    let conf = vec![
        vec![vec![0.8, 0.15, 0.05], vec![0.1, 0.8, 0.1], vec![0.05, 0.15, 0.8]],
        vec![vec![0.9, 0.1, 0.0], vec![0.3, 0.6, 0.1], vec![0.1, 0.2, 0.7]],
        vec![vec![0.7, 0.2, 0.1], vec![0.05, 0.9, 0.05], vec![0.0, 0.3, 0.7]],
    ];
    let (c, truth) = synthetic(&mut rng, &prior, &conf, 3000, 6);
    let r = dawid_skene(&c, &[], &DsOptions::default());
    assert!(r.converged);
    // Tolerance: each confusion row is estimated from about
    // 3000 * 6 / 3 * prior_j >= 1200 labels, so its sampling s.d. is at most
    // sqrt(0.25 / 1200) = 0.014; 0.04 is about 3 s.d. The prior has s.d.
    // <= sqrt(0.25 / 3000) = 0.009, so 0.03 is over 3 s.d.
    for (got, want) in r.prior.iter().zip(prior) {
        assert!((got - want).abs() < 0.03, "prior {:?}", r.prior);
    }
    for (o, m) in conf.iter().enumerate() {
        for (j, row) in m.iter().enumerate() {
            for (l, &want) in row.iter().enumerate() {
                let got = r.pi(o, j, l);
                assert!(
                    (got - want).abs() < 0.04,
                    "pi[{o}][{j}][{l}] = {got}, want {want}"
                );
            }
        }
    }
    let correct = r
        .hard_labels()
        .iter()
        .zip(&truth)
        .filter(|&(&(l, _), &t)| l as usize == t)
        .count();
    assert!(
        correct as f64 / 3000.0 > 0.9,
        "accuracy {}",
        correct as f64 / 3000.0
    );
}

#[test]
fn ds_beats_majority_vote_under_asymmetric_noise() {
    // Observers who miss blind spots often (1 -> 0 with 0.35-0.4) but raise
    // false alarms rarely (0 -> 1 with 0.05-0.1): two "1"s among five labels
    // is strong evidence, which MV ignores and DS learns.
    let mut rng = Pcg64::seed_from_u64(0x5eed_0004);
    let prior = [0.7, 0.3];
    let conf = vec![
        vec![vec![0.95, 0.05], vec![0.4, 0.6]],
        vec![vec![0.9, 0.1], vec![0.35, 0.65]],
    ];
    let (c, truth) = synthetic(&mut rng, &prior, &conf, 2000, 5);
    let truth: Vec<bool> = truth.iter().map(|&t| t == 1).collect();

    let r = dawid_skene(&c, &[], &DsOptions::default());
    let ds_labels: Vec<u16> = r.hard_labels().iter().map(|&(l, _)| l).collect();
    let q_ds = quality(&r.p_blind(), &ds_labels, &truth);

    let mv = majority_vote(&c, &[]);
    let mv_labels: Vec<u16> = mv.iter().map(|&(l, _)| l).collect();
    let mv_p: Vec<f64> = mv_labels.iter().map(|&l| f64::from(l)).collect();
    let q_mv = quality(&mv_p, &mv_labels, &truth);

    // Expected from the model: DS ~0.95, MV ~0.90.
    assert!(q_ds.accuracy > q_mv.accuracy + 0.02, "DS {q_ds:?} vs MV {q_mv:?}");
    assert!(q_ds.recall.unwrap() > q_mv.recall.unwrap() + 0.1);
    assert!(q_ds.mse < q_mv.mse);
    for (o, m) in conf.iter().enumerate() {
        for (j, row) in m.iter().enumerate() {
            for (l, &want) in row.iter().enumerate() {
                assert!((r.pi(o, j, l) - want).abs() < 0.05, "pi[{o}][{j}][{l}]");
            }
        }
    }
}

#[test]
fn matches_brute_force_reference_ds_on_random_data() {
    let mut rng = Pcg64::seed_from_u64(0x5eed_0005);
    for case in 0..100 {
        let k = rng.random_range(2..=4);
        let n_obs = rng.random_range(1..=3);
        let n_items = rng.random_range(1..=30);
        let c = random_counts(&mut rng, k, n_obs, n_items);
        let opts = DsOptions {
            max_iter: 40,
            ..DsOptions::default()
        };
        let r = dawid_skene(&c, &[], &opts);
        let (post, prior, conf, iters) = brute_ds(&c, 40, opts.tol);
        assert_eq!(r.iterations, iters, "case {case}");
        let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9);
        assert!(close(&r.posterior, &post), "case {case} posterior");
        assert!(close(&r.prior, &prior), "case {case} prior");
        assert!(close(&r.confusion, &conf), "case {case} confusion");
    }
}

// ---------- 3. constrained variant ----------

#[test]
fn constrained_never_calls_a_reviewed_positive_safe_and_keeps_safe_row() {
    let mut rng = Pcg64::seed_from_u64(0x5eed_0006);
    for case in 0..100 {
        let n_obs = rng.random_range(1..=3);
        let n_items = rng.random_range(1..=80);
        let p_blind = rng.random::<f64>();
        let p_detect = rng.random::<f64>();
        let mut obs = Vec::new();
        for i in 0..n_items as u32 {
            let blind = rng.random_bool(p_blind);
            for _ in 0..rng.random_range(1..=6) {
                let observer = rng.random_range(0..n_obs) as u16;
                // Feedback without mismatch noise: a 1 is always reviewed
                // and only blind spots produce it.
                let one = blind && rng.random_bool(p_detect);
                obs.push(Obs {
                    item: i,
                    observer,
                    label: u16::from(one),
                    reviewed: true,
                });
            }
        }
        let (c, mut reviewed) = Counts::from_observations(n_items, 2, n_obs, obs);
        // A few flags without a matching label 1 in the counts.
        for r in reviewed.iter_mut() {
            *r |= rng.random_bool(0.05);
        }
        let opts = DsOptions {
            constrained: true,
            ..DsOptions::default()
        };
        let r = dawid_skene(&c, &reviewed, &opts);
        for o in 0..n_obs {
            assert_eq!((r.pi(o, 0, 0), r.pi(o, 0, 1)), (1.0, 0.0), "case {case}");
        }
        for (i, &rev) in reviewed.iter().enumerate() {
            if rev {
                assert_eq!((r.p(i, 0), r.p(i, 1)), (0.0, 1.0), "case {case} item {i}");
            }
            // Under the constraint any label 1 rules out "safe".
            if c.pooled(i)[1] > 0 {
                assert_eq!(r.p(i, 1), 1.0, "case {case} item {i}");
            }
        }
        assert_all_finite(&r, &format!("case {case}"));
    }
}

#[test]
fn classic_ds_may_call_a_reviewed_positive_safe_constrained_does_not() {
    // One reviewed 1 drowned by 0s from a reliable-looking observer: plain
    // DS calls the item safe, which is what the constraint exists to stop.
    let mut dense = Vec::new();
    for _ in 0..30 {
        dense.extend([5, 0]); // clearly safe items
    }
    for _ in 0..30 {
        dense.extend([0, 5]); // clearly blind items
    }
    dense.extend([4, 1]); // item 60: one reviewed 1 among five labels
    dense.extend([5, 0]); // item 61: flagged, but its 1 is not in the counts
    let c = Counts::from_dense(2, 1, &dense);
    let mut reviewed = vec![false; 62];
    reviewed[60] = true;
    reviewed[61] = true;
    let classic = dawid_skene(&c, &reviewed, &DsOptions::default());
    assert!(classic.p(60, 1) < 0.5);
    assert!(classic.p(61, 1) < 0.5);
    let constrained = dawid_skene(
        &c,
        &reviewed,
        &DsOptions {
            constrained: true,
            ..DsOptions::default()
        },
    );
    assert_eq!(constrained.p(60, 1), 1.0);
    assert_eq!(constrained.p(61, 1), 1.0);
    let clamped = dawid_skene(
        &c,
        &reviewed,
        &DsOptions {
            clamp_reviewed: true,
            ..DsOptions::default()
        },
    );
    assert_eq!(clamped.p(60, 1), 1.0);
    assert_eq!(clamped.p(61, 1), 1.0);
}

// ---------- 5. MV and AL ----------

#[test]
fn majority_vote_rules() {
    // Items: tie 1-1; majority 1; reviewed 1 in a minority; no labels;
    // K=2 pooled over two observers (1 from each -> tie).
    let dense = [
        1, 1, 0, 0, // item 0: obs0 one 0 and one 1
        0, 2, 1, 0, // item 1: two 1s vs one 0
        3, 1, 0, 0, // item 2: three 0s, one (reviewed) 1
        0, 0, 0, 0, // item 3: nothing
        1, 0, 0, 1, // item 4: obs0 says 0, obs1 says 1
    ];
    let c = Counts::from_dense(2, 2, &dense);
    let reviewed = [false, false, true, false, false];
    let mv = majority_vote(&c, &reviewed);
    assert_eq!(mv, vec![(0, 1.0), (1, 1.0), (1, 1.0), (0, 1.0), (0, 1.0)]);
    // Without the flag item 2 is safe.
    assert_eq!(majority_vote(&c, &[])[2], (0, 1.0));
    // K = 3 tie between labels 1 and 2 goes to the lower one.
    let c3 = Counts::from_dense(3, 1, &[0, 2, 2, 1, 0, 1]);
    assert_eq!(majority_vote(&c3, &[]), vec![(1, 1.0), (0, 1.0)]);
}

#[test]
fn all_labels_rows() {
    let dense = [
        2, 1, 0, 1, // item 0: obs0 gave 0, 0, 1; obs1 gave 1
        0, 0, 0, 0, // item 1: nothing
        1, 1, 1, 0, // item 2: obs0 gave 0, 1; obs1 gave 0
    ];
    let c = Counts::from_dense(2, 2, &dense);
    let rows = all_labels(&c, &[false, false, true]);
    assert_eq!(
        rows,
        vec![(0, 0, 1.0), (0, 0, 1.0), (0, 1, 1.0), (0, 1, 1.0), (2, 1, 1.0)]
    );
    // Unflagged, item 2 expands into its three labels.
    let rows = all_labels(&c, &[]);
    assert_eq!(rows.len(), 7);
    assert_eq!(&rows[4..], &[(2, 0, 1.0), (2, 0, 1.0), (2, 1, 1.0)]);
}

#[test]
fn counts_from_observations() {
    let o = |item, observer, label, reviewed| Obs {
        item,
        observer,
        label,
        reviewed,
    };
    let obs = [
        o(2, 1, 1, false), // unreviewed 1: not a reviewed positive
        o(0, 0, 0, true),  // reviewed 0: not a reviewed positive
        o(1, 0, 1, true),  // reviewed 1
        o(2, 1, 1, false),
        o(2, 0, 0, false),
    ];
    let (c, rev) = Counts::from_observations(4, 2, 2, obs.iter().copied());
    assert_eq!(rev, vec![false, true, false, false]);
    assert_eq!(c.n_items(), 4);
    assert_eq!(c.n_labels(), 5);
    assert_eq!(c.count(2, 1, 1), 2);
    assert_eq!(c.count(2, 0, 0), 1);
    assert_eq!(c.count(3, 0, 0), 0);
    assert_eq!(c.item_cells(2).collect::<Vec<_>>(), vec![(0, 0, 1), (1, 1, 2)]);
    assert_eq!(c.n_patterns(), 4);
    // Equal rows share one pattern.
    let d = Counts::from_dense(2, 1, &[1, 0, 0, 2, 1, 0, 0, 0, 0, 2]);
    assert_eq!(d.n_patterns(), 3);
    assert_eq!((d.item_pattern(2), d.item_pattern(4)), (0, 1));
    assert_eq!(
        (d.pattern_items(0), d.pattern_items(1), d.pattern_items(2)),
        (2, 2, 1)
    );
    assert_eq!(d.n_labels(), 6);
    assert_eq!(d.pooled(4), vec![0, 2]);
    // Order of observations does not matter.
    let (c2, rev2) = Counts::from_observations(4, 2, 2, obs.iter().rev().copied());
    assert_eq!((c, rev), (c2, rev2));
}

#[test]
fn quality_values() {
    let q = quality(&[0.9, 0.2, 0.6, 0.0], &[1, 0, 1, 0], &[true, true, false, false]);
    assert_eq!(q.accuracy, 0.5);
    assert!((q.mse - (0.01 + 0.64 + 0.36 + 0.0) / 4.0).abs() < 1e-12);
    assert_eq!(q.recall, Some(0.5));
    let q = quality(&[0.1], &[0], &[false]);
    assert_eq!((q.accuracy, q.recall), (1.0, None));
    let q = quality(&[], &[], &[]);
    assert_eq!((q.accuracy, q.mse, q.recall), (1.0, 0.0, None));
}

// ---------- 6. no NaN on degenerate input ----------

#[test]
fn no_nan_on_degenerate_inputs() {
    let cases: Vec<(&str, Counts, Vec<bool>)> = vec![
        (
            "one item one label",
            Counts::from_dense(2, 1, &[0, 1]),
            vec![false],
        ),
        (
            "one item, label 0",
            Counts::from_dense(2, 1, &[1, 0]),
            vec![false],
        ),
        (
            "all labels one class (class 1 gets no mass)",
            Counts::from_dense(2, 1, &[3, 0, 1, 0, 7, 0]),
            vec![false; 3],
        ),
        (
            "all labels 1, reviewed",
            Counts::from_dense(2, 1, &[0, 2, 0, 1]),
            vec![true, true],
        ),
        (
            "item without labels",
            Counts::from_dense(2, 1, &[0, 0, 2, 1, 0, 3]),
            vec![false; 3],
        ),
        (
            "only unlabelled items",
            Counts::from_dense(2, 1, &[0, 0, 0, 0]),
            vec![false; 2],
        ),
        (
            "observer silent on some items, K=3",
            Counts::from_dense(3, 2, &[2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 4]),
            vec![false; 2],
        ),
        (
            "huge counts (underflow in linear space)",
            Counts::from_dense(2, 1, &[5000, 2500, 0, 7000, 7000, 0]),
            vec![false, true, false],
        ),
    ];
    for (name, c, rev) in &cases {
        for opts in [
            DsOptions::default(),
            DsOptions {
                clamp_reviewed: true,
                ..DsOptions::default()
            },
            DsOptions {
                constrained: true,
                ..DsOptions::default()
            },
            DsOptions {
                max_iter: 0,
                ..DsOptions::default()
            },
        ] {
            let r = dawid_skene(c, rev, &opts);
            assert_all_finite(&r, &format!("{name} {opts:?}"));
            assert!(r.iterations >= 1);
            assert!(r.hard_labels().iter().all(|&(_, p)| p.is_finite()));
        }
        assert_eq!(majority_vote(c, rev).len(), c.n_items());
    }
    // Zero items.
    let r = dawid_skene(&Counts::from_dense(2, 1, &[]), &[], &DsOptions::default());
    assert!(r.posterior.is_empty() && r.prior.iter().all(|p| p.is_finite()));
    // All labels one class: the estimate is "all class 0", confidently.
    let r = dawid_skene(&cases[2].1, &[], &DsOptions::default());
    assert_eq!(r.prior, vec![1.0, 0.0]);
    assert!(r.p_blind().iter().all(|&p| p == 0.0));
    // The empty class's rows are uniform, not 0/0.
    assert_eq!((r.pi(0, 1, 0), r.pi(0, 1, 1)), (0.5, 0.5));
}
