//! Tests of the project's forest ([`super::rf`]): the semantics of docs/METHOD.md §6
//! on hand-made data, the cut-back equivalence the search relies on, and the
//! linfa estimator interface.

use linfa::prelude::{Fit, Predict};
use linfa::{Dataset, ParamGuard};
use ndarray::{Array1, Array2};

use super::forest::{Criterion, TreeParams, fit_linfa_tree};
use super::rf::*;
use super::{Rows, Tree};

fn rows(x: Vec<f64>, n_features: usize, y: Vec<bool>) -> Rows {
    let n = y.len();
    Rows {
        x,
        n_features,
        y,
        w: vec![1.0; n],
        state: (0..n as u32).collect(),
    }
}

/// A tree without bootstrap on every row once.
fn tree_all(r: &Rows, p: &TreeParams, mf: MaxFeatures, seed: u64) -> Tree {
    let data = Binned::from_rows(r).unwrap();
    let f = fit(&data, &vec![1; r.len()], p, mf, false, seed);
    f.trees[0].clone()
}

fn one_tree(p: TreeParams) -> TreeParams {
    TreeParams { n_estimators: 1, ..p }
}

#[test]
fn a_state_at_a_split_midpoint_goes_left_in_the_tree_and_in_cross_validation() {
    // Training values 0, 2 (safe) and 4, 6 (blind): the root splits at 3,
    // the midpoint of 2 and 4. States 1 to 5 are not trained on; 3 sits on
    // the threshold and goes left (`x <= 3`), as in scikit-learn, so it is
    // predicted safe by the stored tree and by the search's routing alike.
    let r = rows(
        vec![0.0, 2.0, 4.0, 6.0, 1.0, 3.0, 5.0],
        1,
        vec![false, false, true, true, false, false, true],
    );
    let p = one_tree(TreeParams {
        max_depth: Some(1),
        ..TreeParams::DEFAULT
    });
    let data = Binned::from_rows(&r).unwrap();
    let train = [1, 1, 1, 1, 0, 0, 0];
    let tree = fit(&data, &train, &p, MaxFeatures::All, false, 0).trees[0].clone();
    assert_eq!((tree.nodes[0].feature, tree.nodes[0].threshold), (0, 3.0));
    let stored: Vec<f64> = [1.0, 3.0, 5.0].iter().map(|&x| tree.predict(&[x])).collect();
    assert_eq!(stored, vec![0.0, 0.0, 1.0]);
    // The search routes held-out points down trees as they grow: the same
    // leaves (over a bootstrap, so the values are the bags' fractions; the
    // state at 3 shares the leaf of the state at 1).
    let cv = cv_probabilities(&data, &train, &[4, 5, 6], &[p], MaxFeatures::All, 7);
    assert_eq!(cv[0][0], cv[0][1], "{cv:?}");
    assert_ne!(cv[0][1], cv[0][2], "{cv:?}");
}

#[test]
fn a_side_without_blind_spot_weight_has_none_and_is_a_leaf() {
    // Dawid-Skene-like weights (fractions) on the diagonal lattice, with
    // every 7th label flipped. A side's sums are its own rows' (as
    // scikit-learn's), so a side with no blind-spot row holds exactly 0 of
    // that weight: its value is 0, it is pure, and it is not split on. (The
    // node's sum less the other side's would leave a trace, 1e-17 or so,
    // and split the side on zero-gain splits.)
    let mut r = noisy_diagonal(7);
    r.w = (0..r.len())
        .map(|i| 0.55 + 0.0137 * ((i * 37) % 31) as f64)
        .collect();
    let data = Binned::from_rows(&r).unwrap();
    let mult = vec![1; r.len()];
    for (criterion, seed) in [(Criterion::Gini, 1), (Criterion::Entropy, 2)] {
        let p = TreeParams {
            criterion,
            n_estimators: 50,
            ..TreeParams::DEFAULT
        };
        let forest = fit(&data, &mult, &p, MaxFeatures::Sqrt, true, seed);
        for tree in &forest.trees {
            for (i, n) in tree.nodes.iter().enumerate() {
                assert!((0.0..=1.0).contains(&n.value), "node {i}: {n:?}");
                let traced = n.value > 0.0 && n.value < 1e-9 || n.value < 1.0 && n.value > 1.0 - 1e-9;
                assert!(!traced, "node {i} holds a trace of one class: {n:?}");
                if n.value == 0.0 || n.value == 1.0 {
                    assert!(n.is_leaf(), "a pure node is split: {i} {n:?}");
                }
            }
        }
    }
}

/// The 10 × 10 lattice, blind iff `x == y` (a diagonal: the first split of
/// any tree keeps the class ratio of one side close to the parent's).
/// [`diagonal`] with every `k`th label flipped (so trees grow deep).
fn noisy_diagonal(k: usize) -> Rows {
    let mut r = diagonal();
    for i in (0..r.len()).step_by(k) {
        r.y[i] = !r.y[i];
    }
    r
}

fn diagonal() -> Rows {
    let mut x = Vec::new();
    let mut y = Vec::new();
    for a in 0..10 {
        for b in 0..10 {
            x.extend([f64::from(a), f64::from(b)]);
            y.push(a == b);
        }
    }
    rows(x, 2, y)
}

#[test]
fn zero_gain_splits_are_taken_and_xor_is_learned() {
    // XOR on {0,1}²: every first split has zero impurity decrease. linfa
    // (which needs a positive decrease) stops at the root; scikit-learn and
    // our forest split anyway and then separate the classes exactly.
    let r = rows(
        vec![0., 0., 0., 1., 1., 0., 1., 1.],
        2,
        vec![false, true, true, false],
    );
    let t = tree_all(&r, &one_tree(TreeParams::DEFAULT), MaxFeatures::All, 1);
    assert_eq!(t.n_leaves(), 4);
    for i in 0..4 {
        assert_eq!(t.predict(r.row(i)), f64::from(u8::from(r.y[i])));
    }
    let bag: Vec<(usize, f64)> = (0..4).map(|i| (i, 1.0)).collect();
    let (linfa, _) = fit_linfa_tree(&r, &bag, &TreeParams::DEFAULT);
    assert_eq!(linfa.n_leaves(), 1, "linfa-trees refuses the zero-gain split");
}

#[test]
fn the_diagonal_is_fitted_exactly_with_every_feature_count() {
    let r = diagonal();
    for mf in [MaxFeatures::All, MaxFeatures::Sqrt] {
        for seed in 0..5 {
            let t = tree_all(&r, &one_tree(TreeParams::DEFAULT), mf, seed);
            let wrong = (0..r.len())
                .filter(|&i| (t.predict(r.row(i)) >= 0.5) != r.y[i])
                .count();
            assert_eq!(wrong, 0, "{mf:?} seed {seed}");
        }
    }
}

#[test]
fn thresholds_are_midpoints_of_the_nodes_values() {
    // Feature values 0, 4 and 10; blind iff x >= 10 → the split lies
    // between 4 and 10 (the node's consecutive values), at 7.
    let r = rows(
        vec![0., 4., 10., 0., 4., 10.],
        1,
        vec![false, false, true, false, false, true],
    );
    let t = tree_all(&r, &one_tree(TreeParams::DEFAULT), MaxFeatures::All, 0);
    assert_eq!(t.nodes[0].feature, 0);
    assert_eq!(t.nodes[0].threshold, 7.0);
    // Values 3 (unseen) and 7 go left, 7.5 goes right.
    assert_eq!(t.predict(&[3.0]), 0.0);
    assert_eq!(t.predict(&[7.5]), 1.0);
    // Near f64::MAX the midpoint is still between the values (`lo + hi`
    // would be infinite, and every row would go left).
    let (lo, hi) = (1e308, 1.5e308);
    let r = rows(vec![lo, hi, lo, hi], 1, vec![false, true, false, true]);
    let t = tree_all(&r, &one_tree(TreeParams::DEFAULT), MaxFeatures::All, 0);
    assert_eq!(t.nodes[0].threshold, 1.25e308);
    assert_eq!((t.predict(&[lo]), t.predict(&[hi])), (0.0, 1.0));
}

#[test]
fn the_best_split_is_scikit_learns_by_hand() {
    // Values 0, 1, 2, 3, 5, 5 with labels 0 0 1 0 1 1. Gini costs
    // w_l·g_l + w_r·g_r of each threshold (midpoints of the node's values):
    //   0.5: 0 + 5·(1 - (3/5)² - (2/5)²) = 2.4
    //   1.5: 0 + 4·(1 - (3/4)² - (1/4)²) = 1.5
    //   2.5: 3·(4/9) + 3·(4/9)          = 2.667
    //   4.0: 4·(1 - (1/4)² - (3/4)²) + 0 = 1.5
    // 1.5 and 4.0 tie exactly; the lower threshold wins, as in scikit-learn.
    let r = rows(
        vec![0., 1., 2., 3., 5., 5.],
        1,
        vec![false, false, true, false, true, true],
    );
    let t = tree_all(
        &r,
        &one_tree(TreeParams {
            max_depth: Some(1),
            ..TreeParams::DEFAULT
        }),
        MaxFeatures::All,
        0,
    );
    assert_eq!(t.nodes[0].threshold, 1.5);
    assert_eq!(t.nodes[t.nodes[0].right as usize].value, 0.75);
}

#[test]
fn min_samples_leaf_counts_rows_not_weight() {
    // Rows at 0 (safe, weight 10) and 1, 2 (blind, weight 1 each): with
    // min_samples_leaf = 2 the only split leaving 2 rows a side does not
    // exist (1 | 2 or 2 | 1), so the root stays a leaf however heavy the
    // single row is; with 1 it splits.
    let mut r = rows(vec![0., 1., 2.], 1, vec![false, true, true]);
    r.w = vec![10.0, 1.0, 1.0];
    let leafy = |msl| {
        tree_all(
            &r,
            &one_tree(TreeParams {
                min_samples_leaf: msl,
                ..TreeParams::DEFAULT
            }),
            MaxFeatures::All,
            0,
        )
    };
    assert_eq!(leafy(1).n_leaves(), 2);
    let t = leafy(2);
    assert_eq!(t.n_leaves(), 1);
    assert_eq!(t.nodes[0].value, 2.0 / 12.0, "the weighted blind-spot fraction");
    // min_samples_split = 4 > 3 rows: a leaf, whatever the weights.
    let t = tree_all(
        &r,
        &one_tree(TreeParams {
            min_samples_split: 4,
            ..TreeParams::DEFAULT
        }),
        MaxFeatures::All,
        0,
    );
    assert_eq!(t.n_leaves(), 1);
}

#[test]
fn copies_count_as_rows_and_pooling_changes_nothing() {
    // Copies given as multiplicities or as repeated rows give the same
    // forest bit for bit (the pooled draw is over copies either way).
    let r = diagonal();
    let mut mult = vec![1u32; r.len()];
    for (i, m) in mult.iter_mut().enumerate() {
        if r.y[i] {
            *m = 9;
        }
    }
    let data = Binned::from_rows(&r).unwrap();
    let p = TreeParams {
        n_estimators: 7,
        ..TreeParams::DEFAULT
    };
    let a = fit(&data, &mult, &p, MaxFeatures::Sqrt, true, 42);
    let expanded = r.subset(|_| true);
    let mut big = Rows {
        n_features: 2,
        ..Rows::default()
    };
    for (i, &m) in mult.iter().enumerate().take(expanded.len()) {
        for _ in 0..m {
            big.x.extend_from_slice(expanded.row(i));
            big.y.push(expanded.y[i]);
            big.w.push(1.0);
            big.state.push(i as u32);
        }
    }
    let big_data = Binned::from_rows(&big).unwrap();
    assert_eq!((big_data.n_pooled(), big_data.n_points()), (100, 100));
    let b = fit(&big_data, &vec![1; big.len()], &p, MaxFeatures::Sqrt, true, 42);
    assert_eq!(a, b);
}

#[test]
fn grown_loose_and_cut_equals_grown_tight() {
    // The sharing the search relies on: a tree grown without depth or
    // split-count limits and cut to a configuration is, node for node, the
    // tree grown with that configuration's limits; max_leaf_nodes by the
    // same best-first cut.
    let mut r = diagonal();
    for (i, w) in r.w.iter_mut().enumerate() {
        *w = 0.5 + (i % 7) as f64 / 10.0;
    }
    let data = Binned::from_rows(&r).unwrap();
    let mult: Vec<u32> = r.y.iter().map(|&b| if b { 9 } else { 1 }).collect();
    let (mut configs, mut forests) = (Vec::new(), Vec::new());
    for criterion in [Criterion::Gini, Criterion::Entropy] {
        for msl in [1, 5] {
            // Best-first first: in the search below, they grow the group's
            // tree out of pre-order before the unlimited one completes it.
            for (depth, mss, leaves) in [
                (None, 20, Some(10)),
                (Some(5), 10, Some(5)),
                (Some(2), 2, None),
                (None, 2, None),
            ] {
                let p = TreeParams {
                    criterion,
                    min_samples_split: mss,
                    max_depth: depth,
                    min_samples_leaf: msl,
                    max_leaf_nodes: leaves,
                    n_estimators: 4,
                };
                let tight = fit(&data, &mult, &p, MaxFeatures::Sqrt, true, 9);
                // The loose trees, cut: as cv_probabilities does.
                let loose = TreeParams {
                    min_samples_split: 2,
                    max_depth: None,
                    max_leaf_nodes: None,
                    ..p
                };
                let mut boot = Bootstrap::new(&data, &data.pool_multiplicity(&mult));
                let (mut bag, mut ws) = (Bag::default(), Workspace::default());
                let (mut expanded, mut frontier) = (Vec::new(), Vec::new());
                for (t, tight_tree) in tight.trees.iter().enumerate() {
                    let ts = derive(9, t as u64);
                    boot.draw(derive(ts, 0), &mut bag);
                    let gp = GrowParams {
                        criterion,
                        min_samples_leaf: msl as u32,
                        max_features: 1,
                    };
                    // Grown all the way first, then cut: no node is
                    // searched by the tight cut.
                    let mut bagged = Bagged::new(&data, &bag, &mut ws);
                    let mut growing = bagged.tree(&gp, derive(ts, 1));
                    growing.cut_into(&cut_of(&loose), &mut expanded, &mut frontier);
                    let n_loose = growing.tree().n_nodes();
                    growing.cut_into(&cut_of(&p), &mut expanded, &mut frontier);
                    assert_eq!(growing.tree().n_nodes(), n_loose);
                    let cut = growing.tree().to_tree(&expanded);
                    assert_eq!(&cut, tight_tree, "{p:?} tree {t}");
                    if let Some(l) = leaves {
                        assert!(cut.n_leaves() <= l);
                    }
                }
                configs.push(p);
                forests.push(tight);
            }
        }
    }
    // And the search's probabilities are the forests': all configurations
    // at once, so that each group's tree is grown by one member's cut
    // (best-first ones included) and read by the others.
    // Scoring every row, or a few (then the depth-first cuts grow only
    // the nodes those rows reach, which must not change their values).
    for step in [1, 7] {
        let scored: Vec<usize> = (0..r.len()).step_by(step).collect();
        let probs = cv_probabilities(&data, &mult, &scored, &configs, MaxFeatures::Sqrt, 9);
        for (c, forest) in forests.iter().enumerate() {
            for (k, &i) in scored.iter().enumerate() {
                assert!(
                    (probs[c][k] - forest.predict_proba(r.row(i))).abs() < 1e-12,
                    "{:?}, every {step}th row",
                    configs[c]
                );
            }
        }
    }
}

#[test]
fn a_tree_grown_for_one_point_searches_only_its_path() {
    // Unlimited depth on a noisy diagonal: grown in full, the tree has
    // many nodes; grown to route one point, only that point's path is
    // split (two children per split), and the point lands where it does
    // in the full tree.
    let r = noisy_diagonal(5);
    let data = Binned::from_rows(&r).unwrap();
    let mult = vec![1u32; r.len()];
    let mut boot = Bootstrap::new(&data, &data.pool_multiplicity(&mult));
    let (mut bag, mut ws) = (Bag::default(), Workspace::default());
    boot.draw(3, &mut bag);
    let gp = GrowParams {
        criterion: Criterion::Gini,
        min_samples_leaf: 1,
        max_features: 1,
    };
    let cut = cut_of(&TreeParams::DEFAULT);
    let (mut expanded, mut frontier) = (Vec::new(), Vec::new());
    let full = {
        let mut bagged = Bagged::new(&data, &bag, &mut ws);
        let mut growing = bagged.tree(&gp, 11);
        growing.cut_into(&cut, &mut expanded, &mut frontier);
        growing.tree().to_tree(&expanded)
    };
    let point = data.point_of(17);
    let routed: Vec<u32> = (0..r.n_features).map(|f| data.code(f, point)).collect();
    let mut bagged = Bagged::routing(&data, &bag, &mut ws, &routed, &[]);
    let mut growing = bagged.tree(&gp, 11);
    growing.cut_into(&cut, &mut expanded, &mut frontier);
    let splits = expanded.iter().filter(|&&e| e).count();
    assert!(splits > 2, "the point's path has {splits} splits");
    assert_eq!(growing.tree().n_nodes(), 1 + 2 * splits);
    assert!(
        full.nodes.len() > 4 * growing.tree().n_nodes(),
        "{} nodes in full",
        full.nodes.len()
    );
    let leaves: Vec<(usize, Vec<u32>)> = growing.routed_leaves().collect();
    assert_eq!(leaves.len(), 1);
    let path = growing.tree().to_tree(&expanded);
    assert_eq!(path.predict(r.row(17)), full.predict(r.row(17)));
}

#[test]
fn routing_through_the_bag_ends_every_point_where_routing_alone_does() {
    // All-labels cells read the routed points drawn into the bag off the
    // bag's own row sets and route only the others. Every point, drawn or
    // not, must get the value it gets when all are routed alone, under
    // depth-first and best-first cuts, and that value is the fitted tree's.
    let r = noisy_diagonal(4);
    let data = Binned::from_rows(&r).unwrap();
    // Some points never trained on, the others with copies.
    let mult: Vec<u32> = (0..r.len()).map(|i| [0, 1, 3][i % 3]).collect();
    let mut boot = Bootstrap::new(&data, &data.pool_multiplicity(&mult));
    let (mut bag, mut ws) = (Bag::default(), Workspace::default());
    let points: Vec<u32> = (0..data.n_points() as u32).collect();
    let mut routed = Vec::new();
    for f in 0..r.n_features {
        routed.extend(points.iter().map(|&p| data.code(f, p as usize)));
    }
    let values_of = |growing: &Growing, expanded: &[bool]| {
        let mut values = Vec::new();
        growing.tree().cut_values(expanded, &mut values);
        let mut of_point = vec![f64::NAN; points.len()];
        for (node, ks) in growing.routed_leaves() {
            for k in ks {
                assert!(of_point[k as usize].is_nan(), "point {k} in two leaves");
                of_point[k as usize] = values[node];
            }
        }
        of_point
    };
    let (mut expanded, mut frontier) = (Vec::new(), Vec::new());
    for seed in 0..6 {
        boot.draw(seed, &mut bag);
        for (depth, leaves) in [(None, None), (Some(3), None), (None, Some(6))] {
            let p = TreeParams {
                max_depth: depth,
                max_leaf_nodes: leaves,
                ..TreeParams::DEFAULT
            };
            let gp = grow_params(&p, 1);
            let alone = {
                let mut bagged = Bagged::routing(&data, &bag, &mut ws, &routed, &[]);
                let mut growing = bagged.tree(&gp, seed + 100);
                growing.cut_into(&cut_of(&p), &mut expanded, &mut frontier);
                values_of(&growing, &expanded)
            };
            let mut bagged = Bagged::routing(&data, &bag, &mut ws, &routed, &points);
            let mut growing = bagged.tree(&gp, seed + 100);
            growing.cut_into(&cut_of(&p), &mut expanded, &mut frontier);
            let via_bag = values_of(&growing, &expanded);
            let tree = growing.tree().to_tree(&expanded);
            for (k, (&a, &b)) in alone.iter().zip(&via_bag).enumerate() {
                assert_eq!(a.to_bits(), b.to_bits(), "point {k}, {p:?}, seed {seed}");
                let row = (0..r.len()).find(|&i| data.point_of(i) == k).unwrap();
                assert_eq!(a, tree.predict(r.row(row)), "point {k}, {p:?}, seed {seed}");
            }
        }
    }
}

#[test]
fn best_first_keeps_the_largest_gains() {
    // A noisy diagonal grown fully, then cut to L leaves: L leaves exactly
    // (the full tree has more), the root split kept, and every kept split's
    // gain at least that of every split left on the frontier.
    let r = noisy_diagonal(7);
    let data = Binned::from_rows(&r).unwrap();
    let full = tree_all(&r, &one_tree(TreeParams::DEFAULT), MaxFeatures::All, 3);
    assert!(full.n_leaves() > 20);
    for cap in [2, 5, 10, 20] {
        let p = one_tree(TreeParams {
            max_leaf_nodes: Some(cap),
            ..TreeParams::DEFAULT
        });
        let t = fit(&data, &vec![1; r.len()], &p, MaxFeatures::All, false, 3).trees[0].clone();
        assert_eq!(t.n_leaves(), cap);
        assert_eq!(t.nodes[0].feature, full.nodes[0].feature);
        assert_eq!(t.nodes[0].threshold, full.nodes[0].threshold);
    }
}

#[test]
fn sqrt_draws_keep_going_past_features_without_a_split() {
    // Feature 0 is constant, feature 1 separates: with max_features = 1 of
    // 2, a node that draws feature 0 first must go on to feature 1, so every
    // seed gives the perfect stump.
    let r = rows(
        vec![5., 0., 5., 0., 5., 1., 5., 1.],
        2,
        vec![false, false, true, true],
    );
    for seed in 0..20 {
        let t = tree_all(&r, &one_tree(TreeParams::DEFAULT), MaxFeatures::Sqrt, seed);
        assert_eq!(t.nodes[0].feature, 1, "seed {seed}");
        assert_eq!(t.n_leaves(), 2);
    }
    assert_eq!(MaxFeatures::Sqrt.count(3), 1);
    assert_eq!(MaxFeatures::Sqrt.count(5), 2);
    assert_eq!(MaxFeatures::All.count(5), 5);
}

#[test]
fn sqrt_sampling_changes_which_feature_splits() {
    // Two informative features of unequal strength: with all features the
    // root always takes the stronger one; with sqrt (1 of 2) the weaker one
    // is the root in about half of the trees.
    let mut x = Vec::new();
    let mut y = Vec::new();
    for a in 0..10 {
        for b in 0..10 {
            x.extend([f64::from(a), f64::from(b)]);
            y.push(a >= 5 && (b >= 3 || a >= 8));
        }
    }
    let r = rows(x, 2, y);
    let data = Binned::from_rows(&r).unwrap();
    let p = TreeParams {
        n_estimators: 200,
        ..TreeParams::DEFAULT
    };
    let root_feature_1 = |mf| {
        fit(&data, &vec![1; 100], &p, mf, false, 5)
            .trees
            .iter()
            .filter(|t| t.nodes[0].feature == 1)
            .count()
    };
    assert_eq!(root_feature_1(MaxFeatures::All), 0);
    let n = root_feature_1(MaxFeatures::Sqrt);
    // Binomial(200, 1/2): 100 ± 7 (sd); ±30 is more than 4 sd.
    assert!((70..=130).contains(&n), "{n}");
}

#[test]
fn bootstrap_draws_n_copies_with_replacement() {
    // Over many trees, a copy is drawn at least once with probability
    // 1 - (1 - 1/N)^N; with N = 200 that is 0.6330.
    let r = diagonal();
    let mult: Vec<u32> = (0..100).map(|i| if i % 2 == 0 { 3 } else { 1 }).collect();
    let data = Binned::from_rows(&r).unwrap();
    let mut boot = Bootstrap::new(&data, &data.pool_multiplicity(&mult));
    let mut bag = Bag::default();
    let n: f64 = 200.0;
    let mut drawn_total = 0u64;
    let mut distinct_total = 0u64;
    let trees = 2000;
    for t in 0..trees {
        boot.draw(derive(1, t), &mut bag);
        let (w, c) = bag_totals(&bag);
        drawn_total += w;
        distinct_total += c;
    }
    // Every tree draws exactly N copies.
    assert_eq!(drawn_total, 200 * trees);
    let p = 1.0 - (1.0 - 1.0 / n).powf(n);
    let mean = distinct_total as f64 / trees as f64 / n;
    // sd of the mean share over 2000 trees is below 0.001.
    assert!((mean - p).abs() < 0.004, "{mean} vs {p}");
}

fn bag_totals(bag: &Bag) -> (u64, u64) {
    let (w, c) = bag.totals();
    (w.round() as u64, c)
}

#[test]
fn bad_data_gets_a_constant_or_an_error_never_a_panic() {
    let p = TreeParams::DEFAULT;
    // NaN in a feature: an error naming the row and feature.
    let mut r = diagonal();
    r.x[2 * 13 + 1] = f64::NAN;
    let e = Binned::from_rows(&r).unwrap_err().to_string();
    assert!(e.contains("row 13, feature 1"), "{e}");
    // One row; all rows equal with both labels; zero weights: a forest of
    // single-leaf trees (or none), predicting the weighted fraction.
    let one = rows(vec![1.0, 2.0], 2, vec![true]);
    let f = fit(
        &Binned::from_rows(&one).unwrap(),
        &[1],
        &p,
        MaxFeatures::Sqrt,
        true,
        0,
    );
    assert!(f.trees.iter().all(|t| t.n_leaves() == 1));
    assert_eq!(f.predict_proba(&[0.0, 0.0]), 1.0);
    let same = rows(vec![3.0; 8], 2, vec![true, false, false, false]);
    let f = fit(
        &Binned::from_rows(&same).unwrap(),
        &[1; 4],
        &p,
        MaxFeatures::Sqrt,
        false,
        0,
    );
    assert!(f.trees.iter().all(|t| t.n_leaves() == 1));
    assert_eq!(f.predict_proba(&[3.0, 3.0]), 0.25);
    let mut zero = diagonal();
    zero.w = vec![0.0; 100];
    let f = fit(
        &Binned::from_rows(&zero).unwrap(),
        &[1; 100],
        &p,
        MaxFeatures::Sqrt,
        true,
        0,
    );
    assert!(f.trees.is_empty());
    assert_eq!(f.predict_proba(&[1.0, 1.0]), 0.0);
    // Nothing to train on.
    let f = fit(
        &Binned::from_rows(&diagonal()).unwrap(),
        &[0; 100],
        &p,
        MaxFeatures::Sqrt,
        true,
        0,
    );
    assert!(f.trees.is_empty());
}

#[test]
fn it_is_a_linfa_estimator() {
    let r = diagonal();
    let x = Array2::from_shape_vec((100, 2), r.x.clone()).unwrap();
    let y = Array1::from(r.y.clone());
    let ds = Dataset::new(x.clone(), y).with_weights(Array1::from_elem(100, 1.0f32));
    let params = RandomForestParams::new().n_estimators(20).seed(3);
    let model: RandomForest = params.fit(&ds).unwrap();
    let p: Array1<f64> = model.predict(&x);
    let c: Array1<bool> = model.predict(&x);
    for i in 0..100 {
        assert_eq!(c[i], p[i] >= 0.5);
        assert!((0.0..=1.0).contains(&p[i]));
    }
    let wrong = (0..100).filter(|&i| c[i] != r.y[i]).count();
    assert!(wrong <= 5, "{wrong} of 100 training rows misclassified");
    // Same seed, same forest; parameters are checked.
    let again: RandomForest = params.fit(&ds).unwrap();
    assert_eq!(model, again);
    let bad = RandomForestParams::new().min_samples_split(1);
    assert!(bad.check_ref().is_err());
    let e = Fit::<_, _, ForestError>::fit(&RandomForestParams::new().n_estimators(0), &ds);
    assert!(matches!(e, Err(ForestError::Param(_))));
    assert!(RandomForestParams::new().max_leaf_nodes(Some(1)).check().is_err());
}

#[test]
fn it_agrees_with_linfa_trees_on_the_root_split() {
    // Same weighted rows, every feature, no bootstrap: where the best split
    // is unique and has a positive gain, linfa-trees and our forest choose
    // the same root split.
    let mut x = Vec::new();
    let mut y = Vec::new();
    for a in 0..10 {
        for b in 0..10 {
            for c in 0..3 {
                x.extend([f64::from(a), f64::from(b), f64::from(c)]);
                y.push(a >= 6 && b >= 2);
            }
        }
    }
    let r = rows(x, 3, y);
    let ours = tree_all(&r, &one_tree(TreeParams::DEFAULT), MaxFeatures::All, 0);
    let bag: Vec<(usize, f64)> = (0..r.len()).map(|i| (i, 1.0)).collect();
    let (theirs, _) = fit_linfa_tree(&r, &bag, &TreeParams::DEFAULT);
    assert_eq!(ours.nodes[0].feature, theirs.nodes[0].feature);
    assert_eq!(ours.nodes[0].threshold, theirs.nodes[0].threshold);
    assert_eq!((ours.nodes[0].feature, ours.nodes[0].threshold), (0, 5.5));
}

#[test]
fn paired_draws_are_uniform_and_independent() {
    // Both halves of one output: over n = 3 the nine (a, b) pairs are
    // equally likely. Chi-square with 8 degrees of freedom: 26.1 is its
    // 0.999 quantile. And n = 2^32 - 1 (the largest, where rejection is
    // likeliest) stays in range.
    let mut s = Stream::new(7);
    let mut counts = [0u64; 9];
    let trials = 90_000;
    for _ in 0..trials {
        let (a, b) = s.below_pair(3);
        counts[(a * 3 + b) as usize] += 1;
    }
    let expected = trials as f64 / 9.0;
    let chi2: f64 = counts
        .iter()
        .map(|&c| (c as f64 - expected).powi(2) / expected)
        .sum();
    assert!(chi2 < 26.1, "chi2 = {chi2}, counts {counts:?}");
    for _ in 0..1000 {
        let (a, b) = s.below_pair(u32::MAX);
        assert!(a < u32::MAX && b < u32::MAX);
    }
}

#[test]
fn lane_draws_are_uniform_and_independent() {
    // The lanes of one output: over n = 3 the 81 quadruples (four 16-bit
    // lanes) and the 27 triples (three 21-bit lanes) are equally likely.
    // Chi-square 0.999 quantiles: 124.8 with 80 degrees of freedom, 54.1
    // with 26. Rejected lanes are redrawn: with n = 2^15 + 1 nearly half
    // the 16-bit lanes are (so four lanes are not worth it there, three
    // are), and every draw stays in range.
    fn chi2<const K: usize>(s: &mut Stream, trials: usize) -> f64 {
        let cells = 3usize.pow(K as u32);
        let mut counts = vec![0u64; cells];
        for _ in 0..trials {
            let q = s.below_lanes::<K>(3);
            counts[q.iter().fold(0, |a, &c| a * 3 + c as usize)] += 1;
        }
        let expected = trials as f64 / cells as f64;
        counts
            .iter()
            .map(|&c| (c as f64 - expected).powi(2) / expected)
            .sum()
    }
    let mut s = Stream::new(11);
    let c4 = chi2::<4>(&mut s, 243_000);
    assert!(c4 < 124.8, "chi2 = {c4}");
    let c3 = chi2::<3>(&mut s, 81_000);
    assert!(c3 < 54.1, "chi2 = {c3}");
    assert!(Stream::lanes_worthwhile::<4>(3) && Stream::lanes_worthwhile::<4>((1 << 16) - 1));
    assert!(!Stream::lanes_worthwhile::<4>((1 << 15) + 1) && !Stream::lanes_worthwhile::<4>((1 << 16) + 1));
    assert!((1..=1 << 16).all(Stream::lanes_worthwhile::<3>));
    for n in [(1 << 15) + 1, 1 << 16] {
        for _ in 0..1000 {
            assert!(s.below_lanes::<4>(n).iter().all(|&c| c < n));
            assert!(s.below_lanes::<3>(n).iter().all(|&c| c < n));
        }
    }
}

#[test]
fn a_partition_is_stable_and_appends_both_sides() {
    // Rows 10..16 of `idx` hold bag positions; bins by position in `col`.
    // Left = bin <= 1. A spill buffer left larger by an earlier call must
    // not leak into a later, smaller one.
    let col = [0u32, 2, 1, 3, 1, 0, 2, 2];
    let mut idx: Vec<u32> = (0..10).chain([7, 0, 3, 2, 5, 1]).collect();
    let mut spill = vec![99; 20];
    let (a, b, c) = partition(&mut idx, &mut spill, &col, 1, 10..16);
    assert_eq!((a, b, c), (16, 19, 22));
    assert_eq!(&idx[16..19], [0, 2, 5], "left side, in its old order");
    assert_eq!(&idx[19..22], [7, 3, 1], "right side, in its old order");
    // The right side of that split, split again (nothing goes left).
    let (a, b, c) = partition(&mut idx, &mut spill, &col, 1, 19..22);
    assert_eq!((a, b, c), (22, 22, 25));
    assert_eq!(&idx[22..25], [7, 3, 1]);
    assert_eq!(
        &idx[..16],
        (0..10).chain([7, 0, 3, 2, 5, 1]).collect::<Vec<u32>>(),
        "the parent rows untouched"
    );
}
