//! Property tests of the model-learning module on small synthetic cells
//! shaped like the study's data (Catcher grid states with integer features).

use super::forest::{fit_linfa_tree, fit_tree, grow_per_node};
use super::*;
use linfa::prelude::Predict;
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

fn rng(seed: u64) -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(seed)
}

/// All 900 Catcher simulator states `(player_x, fruit_x, fruit_y)`, labelled
/// by `blind`, weight 1.
fn catcher_rows(blind: impl Fn(f64, f64, f64) -> bool) -> Rows {
    let mut rows = Rows {
        n_features: 3,
        ..Rows::default()
    };
    let mut id = 0;
    for px in (0..10).map(|v| f64::from(v * 50)) {
        for fx in (0..10).map(|v| f64::from(v * 50)) {
            for fy in (0..9).map(|v| f64::from(v * 50)) {
                rows.x.extend([px, fx, fy]);
                rows.y.push(blind(px, fx, fy));
                rows.w.push(1.0);
                rows.state.push(id);
                id += 1;
            }
        }
    }
    rows
}

fn planted(px: f64, fx: f64, _fy: f64) -> bool {
    fx >= 250.0 && px == fx
}

/// Labels of `rows`, with a fraction of them picked at random and flipped,
/// and random confidences, to make trees with mixed leaves.
fn noisy(mut rows: Rows, flip: f64, seed: u64) -> Rows {
    let mut r = rng(seed);
    for i in 0..rows.len() {
        if r.random_bool(flip) {
            rows.y[i] = !rows.y[i];
        }
        rows.w[i] = r.random_range(0.5..=1.0);
    }
    rows
}

fn linfa_predict(tree: &linfa_trees::DecisionTree<f64, bool>, rows: &Rows) -> Vec<bool> {
    let x = Array2::from_shape_vec((rows.len(), rows.n_features), rows.x.clone()).unwrap();
    tree.predict(&x).to_vec()
}

/// A leaf value decides the same class as linfa's majority unless it is
/// within the tie-break margin of 0.5.
fn agrees(value: f64, linfa: bool) -> bool {
    if value > 0.5 + 1e-3 {
        linfa
    } else if value < 0.5 - 1e-3 {
        !linfa
    } else {
        true
    }
}

#[test]
fn planted_box_region_is_learned_perfectly() {
    // Blind iff player and fruit are both in the three right columns: 81
    // states, learnable by every configuration of the grid. The forest
    // ranks every blind spot above every safe state. The stratified
    // hold-out gets 24 of 270 = 8.9% blind spots against 57 of 630 = 9.0%
    // in training, so the calibration flags exactly the held-out blind
    // spots (a training blind spot may fall below the threshold, which is
    // the lowest held-out blind spot's P).
    let rows = catcher_rows(|px, fx, _| px >= 350.0 && fx >= 350.0);
    let visit = vec![1.0 / 900.0; rows.len()];
    for seed in [7, 8] {
        let (model, log) = learn(&rows, &visit, 10, OversampleMode::Ours, &mut rng(seed)).unwrap();
        assert_eq!(model.kind, ModelKind::Forest);
        let p = |i: usize| model.predict_proba(rows.row(i));
        let lowest_blind = (0..rows.len()).filter(|&i| rows.y[i]).map(p).fold(1.0, f64::min);
        let highest_safe = (0..rows.len()).filter(|&i| !rows.y[i]).map(p).fold(0.0, f64::max);
        assert!(lowest_blind > highest_safe, "{lowest_blind} <= {highest_safe}");
        let held_out = log.roles.as_ref().unwrap().calibration.clone();
        let wrong = (0..rows.len())
            .filter(|&i| held_out[i] && model.is_blind_spot(rows.row(i)) != rows.y[i])
            .count();
        assert_eq!(wrong, 0, "{:?} {:?}", model.params, log.calibration);
        assert_eq!(log.calibration.n_holdout, 270);
        let search = log.search.unwrap();
        assert_eq!(search.configs.len(), 10);
        assert_eq!(search.fold_scores[search.best].len(), 3);
        assert_eq!(search.mean_scores[search.best], Some(1.0));
    }
}

#[test]
fn planted_diagonal_region_calibration() {
    // Blind iff the player is under a right-half fruit: 45 states on a
    // diagonal. The hold-out gets 14 of 271 = 5.2% blind spots against 31 of
    // 629 = 4.9% in training, so the not-exceeding rule must leave at least
    // one held-out blind spot unflagged; it never exceeds the prior.
    let rows = catcher_rows(planted);
    let visit = vec![1.0 / 900.0; rows.len()];
    let settings = LearnSettings {
        calibration: CalibrationRule::NotExceeding,
        learner: LearnerSettings {
            learner: Learner::Forest,
            max_features: MaxFeatures::All,
        },
        ..LearnSettings::default()
    };
    let (model, log) = learn_with(&rows, &visit, &settings, &mut rng(1)).unwrap();
    let c = log.calibration;
    assert_eq!((c.n_holdout, c.prior), (271, 31.0 / 629.0));
    // floor(31 / 629 × 271) = 13 held-out rows may be flagged. Independently
    // of the rule's code: the largest count of held-out rows with P >= v,
    // over the held-out probabilities v, that is at most 13.
    let roles = log.roles.as_ref().unwrap();
    let held: Vec<f64> = (0..rows.len())
        .filter(|&i| roles.calibration[i])
        .map(|i| model.predict_proba(rows.row(i)))
        .collect();
    let best = held
        .iter()
        .map(|&v| held.iter().filter(|&&p| p >= v).count())
        .filter(|&k| k <= 13)
        .max()
        .unwrap_or(0);
    let flagged = held.iter().filter(|&&p| p >= c.threshold).count();
    assert_eq!(flagged, best);
    assert!(c.predicted_rate <= c.prior);
    // A diagonal generalises to held-out fruit heights only when a split
    // can pick the player or fruit column: with every feature searched
    // (scikit-learn's max_features=None scores 0.73 here over 5 seeds of
    // 3-fold CV; with "sqrt", 1 of 3 features per split, 0.41) the search
    // finds a configuration well above chance.
    let search = log.search.unwrap();
    assert!(search.mean_scores[search.best].unwrap() > 0.6, "{search:?}");
}

#[test]
fn node_table_matches_linfa_single_trees() {
    let rows = noisy(catcher_rows(planted), 0.15, 3);
    let mut r = rng(11);
    for params in sample_configs(12, &mut r) {
        let params = TreeParams {
            max_leaf_nodes: None,
            ..params
        };
        // A bag of random rows with random integer × confidence weights.
        let mut bag = Vec::new();
        for i in 0..rows.len() {
            if r.random_bool(0.6) {
                bag.push((i, f64::from(r.random_range(1..4u32)) * rows.w[i]));
            }
        }
        let (tree, linfa) = fit_linfa_tree(&rows, &bag, &params);
        let expected = linfa_predict(&linfa, &rows);
        #[allow(clippy::needless_range_loop)]
        for i in 0..rows.len() {
            let v = tree.predict(rows.row(i));
            assert!(
                agrees(v, expected[i]),
                "row {i}: value {v}, linfa {}",
                expected[i]
            );
        }
        assert_eq!(tree.n_leaves(), linfa.num_leaves());
    }
}

#[test]
fn a_state_at_a_linfa_threshold_goes_left_as_in_scikit_learn() {
    // One feature, values 0 and 1: linfa splits at 0.5. The node table's
    // rule is scikit-learn's, `x <= t` goes left, which is also how linfa
    // partitions its training rows; linfa's own `predict` sends 0.5 right.
    let rows = Rows {
        x: vec![0.0, 0.0, 1.0, 1.0],
        n_features: 1,
        y: vec![false, false, true, true],
        w: vec![1.0; 4],
        state: vec![0, 1, 2, 3],
    };
    let bag: Vec<(usize, f64)> = (0..4).map(|i| (i, 1.0)).collect();
    let (tree, linfa) = fit_linfa_tree(&rows, &bag, &TreeParams::DEFAULT);
    assert_eq!(tree.nodes[0].threshold, 0.5);
    assert_eq!(grow_per_node(&rows, &bag, &TreeParams::DEFAULT), tree);
    let probe = Rows {
        x: vec![0.5, 0.4999, 0.5001],
        y: vec![false; 3],
        w: vec![1.0; 3],
        state: vec![0; 3],
        n_features: 1,
    };
    assert_eq!(linfa_predict(&linfa, &probe), vec![true, false, true]);
    let ours: Vec<bool> = (0..probe.len())
        .map(|i| tree.predict(probe.row(i)) > 0.5)
        .collect();
    assert_eq!(ours, vec![false, false, true]);
}

#[test]
fn forest_prediction_matches_linfa_trees() {
    // A forest of linfa-recursion trees on random bags: the fraction of
    // trees voting "blind spot" is the same read from linfa or from the
    // node tables, and predict_proba is the mean of the leaf values.
    let rows = noisy(catcher_rows(planted), 0.1, 5);
    let mut r = rng(2);
    let params = TreeParams {
        max_depth: Some(10),
        ..TreeParams::DEFAULT
    };
    let mut forest = Forest::default();
    let mut linfa = Vec::new();
    for _ in 0..15 {
        let mut bag = Vec::new();
        for i in 0..rows.len() {
            let c = r.random_range(0..3u32);
            if c > 0 {
                bag.push((i, f64::from(c) * rows.w[i]));
            }
        }
        let (tree, l) = fit_linfa_tree(&rows, &bag, &params);
        forest.trees.push(tree);
        linfa.push(linfa_predict(&l, &rows));
    }
    let all = forest.predict_many(&rows.x, 3);
    for i in 0..rows.len() {
        let values: Vec<f64> = forest.trees.iter().map(|t| t.predict(rows.row(i))).collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        assert!((forest.predict_proba(rows.row(i)) - mean).abs() < 1e-12);
        assert_eq!(all[i], forest.predict_proba(rows.row(i)));
        let clear: Vec<usize> = (0..15).filter(|&t| (values[t] - 0.5).abs() > 1e-3).collect();
        let node_votes = clear.iter().filter(|&&t| values[t] > 0.5).count();
        let linfa_votes = clear.iter().filter(|&&t| linfa[t][i]).count();
        assert_eq!(node_votes, linfa_votes, "row {i}");
    }
}

#[test]
fn per_node_splits_are_linfas_root_splits() {
    // The per-node grower's root split is linfa's root split on the same
    // rows, and its trees fit separable training data exactly.
    let rows = catcher_rows(planted);
    let bag: Vec<(usize, f64)> = (0..rows.len())
        .map(|i| (i, if rows.y[i] { 19.0 } else { 1.0 }))
        .collect();
    let ours = grow_per_node(&rows, &bag, &TreeParams::DEFAULT);
    let (theirs, _) = fit_linfa_tree(&rows, &bag, &TreeParams::DEFAULT);
    assert_eq!(ours.nodes[0].feature, theirs.nodes[0].feature);
    assert_eq!(ours.nodes[0].threshold, theirs.nodes[0].threshold);
    // linfa's recursion stops at 3 leaves on this diagonal (module docs).
    assert_eq!(theirs.n_leaves(), 3);
    let m = oversample_weights(&rows.y, &rows.w, &[true; 900], OversampleMode::Ours, &mut rng(1));
    let forest = fit_forest(&rows, &m, &TreeParams::DEFAULT, &mut rng(2));
    let wrong = (0..900)
        .filter(|&i| (forest.predict_proba(rows.row(i)) > 0.5) != rows.y[i])
        .count();
    assert_eq!(wrong, 0);
}

#[test]
fn max_leaf_nodes_caps_leaves_and_keeps_the_best_split_first() {
    let rows = noisy(catcher_rows(planted), 0.05, 9);
    let bag: Vec<(usize, f64)> = (0..rows.len()).map(|i| (i, rows.w[i])).collect();
    let full = fit_tree(&rows, &bag, &TreeParams::DEFAULT, Grower::PerNode);
    assert!(full.n_leaves() > 20);
    for cap in [1, 2, 5, 10, 20] {
        let params = TreeParams {
            max_leaf_nodes: Some(cap),
            ..TreeParams::DEFAULT
        };
        let tree = fit_tree(&rows, &bag, &params, Grower::PerNode);
        assert_eq!(tree.n_leaves(), cap, "cap {cap}");
        // The kept splits are a top part of the full tree: same root split.
        if cap >= 2 {
            assert_eq!(tree.nodes[0].feature, full.nodes[0].feature);
            assert_eq!(tree.nodes[0].threshold, full.nodes[0].threshold);
        }
        // Leaf values stay fractions of the weight that reaches them.
        assert!(tree.nodes.iter().all(|n| (0.0..=1.0).contains(&n.value)));
    }
    let root_only = fit_tree(
        &rows,
        &bag,
        &TreeParams {
            max_leaf_nodes: Some(1),
            ..TreeParams::DEFAULT
        },
        Grower::PerNode,
    );
    let positive: f64 = bag.iter().filter(|(i, _)| rows.y[*i]).map(|(_, w)| w).sum();
    let total: f64 = bag.iter().map(|(_, w)| w).sum();
    assert!((root_only.nodes[0].value - positive / total).abs() < 1e-12);
}

#[test]
fn threshold_rules_on_hand_made_probabilities() {
    use CalibrationRule::{Authors, Nearest, NotExceeding};
    let t = |p: &[f64], prior: f64, rule| calibrate_with(p, prior, rule);
    // Held out, sorted: 0.9 | 0.8 0.8 | 0.3 | 0.1 (n = 5). Flagging P >= t
    // can flag 0, 1, 3, 4 or 5 rows, with t = inf, 0.9, 0.8, 0.3, 0.1.
    let p = [0.8, 0.1, 0.9, 0.3, 0.8];
    // Authors: walk 0.9 (1/5), 0.8 (3/5), 0.3 (4/5), 0.1 (5/5) down and keep
    // the lowest whose share is <= the prior; the top group when none is.
    assert_eq!(t(&p, 0.2, Authors), 0.9); // 1/5 <= 0.2 < 3/5
    assert_eq!(t(&p, 0.4, Authors), 0.9); // 3/5 would exceed 0.4
    assert_eq!(t(&p, 0.6, Authors), 0.8); // 3/5 <= 0.6 < 4/5
    assert_eq!(t(&p, 1.0, Authors), 0.1); // everything
    assert_eq!(t(&p, 0.1, Authors), 0.9); // 1/5 > 0.1 already: the top group
    assert_eq!(t(&p, 0.0, Authors), 0.9);
    // Not exceeding: the same, except that it flags nothing (inf) when the
    // top group already exceeds the prior.
    assert_eq!(t(&p, 0.2, NotExceeding), 0.9);
    assert_eq!(t(&p, 0.6, NotExceeding), 0.8);
    assert_eq!(t(&p, 0.1, NotExceeding), f64::INFINITY);
    assert_eq!(t(&p, 0.0, NotExceeding), f64::INFINITY);
    // Nearest: prior 0.5 → 2.5 rows; 1 and 3 are 1.5 and 0.5 away → 3.
    assert_eq!(t(&p, 0.5, Nearest), 0.8);
    // 0.4 → 2 rows: 1 and 3 are equally far, ties to the smaller count.
    assert_eq!(t(&p, 0.4, Nearest), 0.9);
    assert_eq!(t(&p, 0.05, Nearest), f64::INFINITY); // 0.25 rows: 0 is nearest
    // The case the authors' rule exists for: a confident forest ties 3 of
    // 10 held-out rows at P = 1 with a prior of 0.29. Not-exceeding flags
    // nothing; the authors' rule and nearest flag the tie group.
    let tied = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(t(&tied, 0.29, NotExceeding), f64::INFINITY);
    assert_eq!(t(&tied, 0.29, Authors), 1.0);
    assert_eq!(t(&tied, 0.29, Nearest), 1.0);
    // P = 0 can be flagged (P >= 0) when the prior allows everything.
    assert_eq!(t(&[0.5, 0.0], 1.0, Authors), 0.0);
    assert_eq!(t(&[], 0.3, Authors), 0.5);
    // prior * n just below an integer through rounding still allows k = 3.
    let ten: Vec<f64> = (0..10).map(|i| f64::from(i) / 10.0).collect();
    assert_eq!(predicted_rate(&ten, t(&ten, 0.1 + 0.2, Authors)), 0.3);
    // On random tie-heavy hold-outs: not-exceeding never exceeds the prior
    // and reaches the largest share that does not; the authors' rule equals
    // it whenever that share is positive, and flags the top group otherwise.
    let mut r = rng(4);
    for _ in 0..200 {
        let n = r.random_range(1..30);
        let p: Vec<f64> = (0..n).map(|_| f64::from(r.random_range(0..6u32)) / 5.0).collect();
        let prior = r.random_range(0.0..1.0);
        let ne = t(&p, prior, NotExceeding);
        let rate = predicted_rate(&p, ne);
        assert!(rate <= prior + 1e-12);
        let best = p
            .iter()
            .map(|&c| predicted_rate(&p, c))
            .filter(|&q| q <= prior + 1e-12)
            .fold(0.0, f64::max);
        assert_eq!(rate, best, "p {p:?} prior {prior}");
        let top = p.iter().copied().fold(f64::MIN, f64::max);
        let au = t(&p, prior, Authors);
        assert_eq!(au, if rate > 0.0 { ne } else { top }, "p {p:?} prior {prior}");
    }
}

#[test]
fn degenerate_cells() {
    let visit = vec![1.0; 900];
    for b in [false, true] {
        let rows = catcher_rows(|_, _, _| b);
        let (model, log) = learn(&rows, &visit, 10, OversampleMode::Ours, &mut rng(1)).unwrap();
        assert_eq!(model.kind, ModelKind::Constant(b));
        assert!(model.forest.trees.is_empty() && log.search.is_none());
        assert!((0..900).all(|i| model.is_blind_spot(rows.row(i)) == b));
    }
    // Exactly one blind spot: default forest on all rows, t = 0.5.
    let rows = catcher_rows(|px, fx, fy| px == 100.0 && fx == 300.0 && fy == 150.0);
    let (model, log) = learn(&rows, &visit, 10, OversampleMode::Ours, &mut rng(1)).unwrap();
    assert_eq!(model.kind, ModelKind::SingleBlindSpot);
    assert_eq!(model.threshold, 0.5);
    assert_eq!(model.params, Some(TreeParams::DEFAULT));
    assert_eq!(model.forest.trees.len(), TreeParams::DEFAULT.n_estimators);
    assert!(log.search.is_none());
    let flagged: Vec<usize> = (0..900).filter(|&i| model.is_blind_spot(rows.row(i))).collect();
    let blind = rows.y.iter().position(|&b| b).unwrap();
    assert!(flagged.contains(&blind), "the single blind spot is learned");
    // Zero-weight rows are ignored: a one-class cell plus a zero-weight
    // positive is still constant.
    let mut rows = catcher_rows(|_, _, _| false);
    rows.y[0] = true;
    rows.w[0] = 0.0;
    let (model, _) = learn(&rows, &visit, 10, OversampleMode::Ours, &mut rng(1)).unwrap();
    assert_eq!(model.kind, ModelKind::Constant(false));
}

#[test]
fn oversampling_balances_counts_and_respects_membership() {
    let y = [true, false, false, false, false, true, false, false];
    let w = [1.0, 1.0, 0.5, 1.0, 0.0, 0.7, 1.0, 1.0];
    let member = [true, true, true, true, true, false, true, false];
    let m = oversample_weights(&y, &w, &member, OversampleMode::Ours, &mut rng(3));
    // Pool: rows 0..=4 and 6 with w > 0 → 1 positive, 4 negatives.
    assert_eq!(m, vec![4, 1, 1, 1, 0, 0, 1, 0]);
    let a = oversample_weights(&y, &w, &member, OversampleMode::Authors, &mut rng(3));
    // Authors: members ignored, 2 positives vs 5 negatives → 3 extra draws.
    assert_eq!(a[0] + a[5], 5);
    assert!(a[0] >= 1 && a[5] >= 1);
    assert_eq!([a[1], a[2], a[3], a[4], a[6], a[7]], [1, 1, 1, 0, 1, 1]);
}

#[test]
fn scored_folds_are_never_oversampled_in_our_mode() {
    let rows = noisy(catcher_rows(planted), 0.05, 2);
    let roles = assign_roles(&rows.y, &mut rng(5));
    assert_eq!(roles.n_folds, 3);
    let ours = fold_weights(&rows, &roles, OversampleMode::Ours, &mut rng(6));
    for (f, fw) in ours.iter().enumerate() {
        let (mut pos, mut neg) = (0u32, 0u32);
        for i in 0..rows.len() {
            let in_fold = usize::from(roles.fold[i]) == f;
            if in_fold {
                assert_eq!(fw.train[i], 0, "a scored row is trained on");
                assert_eq!(fw.score[i], 1, "a scored row is reweighted");
            } else {
                assert_eq!(fw.score[i], 0);
                assert!(fw.train[i] >= 1);
                if rows.y[i] {
                    pos += fw.train[i]
                } else {
                    neg += fw.train[i]
                }
            }
        }
        assert_eq!(pos, neg, "training part of fold {f} is 50/50 by count");
    }
    let authors = fold_weights(&rows, &roles, OversampleMode::Authors, &mut rng(6));
    let inflated = authors.iter().any(|fw| (0..rows.len()).any(|i| fw.score[i] > 1));
    assert!(inflated, "Authors mode oversamples the scored fold");
    for (f, fw) in authors.iter().enumerate() {
        for i in 0..rows.len() {
            if usize::from(roles.fold[i]) == f {
                assert_eq!(fw.train[i], 0);
            }
        }
    }
}

#[test]
fn roles_are_stratified() {
    let mut r = rng(8);
    for n_pos in [0usize, 1, 2, 3, 4, 7, 45, 121, 450] {
        let n = 900;
        let mut y = vec![false; n];
        for i in 0..n_pos {
            y[i * (n / n_pos.max(1))] = true;
        }
        let roles = assign_roles(&y, &mut r);
        let k = n_pos.clamp(1, 3);
        assert_eq!(roles.n_folds, k);
        let n_neg = n - n_pos;
        for f in 0..k {
            let in_fold = |i: &usize| usize::from(roles.fold[*i]) == f;
            let pos = (0..n).filter(|i| y[*i] && in_fold(i)).count() as f64;
            let neg = (0..n).filter(|i| !y[*i] && in_fold(i)).count() as f64;
            assert!(
                (pos - n_pos as f64 / k as f64).abs() < 1.0,
                "n_pos {n_pos} fold {f}"
            );
            assert!((neg - n_neg as f64 / k as f64).abs() < 1.0);
        }
        let frac = if n_pos < 3 { 0.5 } else { 0.3 };
        let held = |class: bool| (0..n).filter(|&i| y[i] == class && roles.calibration[i]).count();
        let expect = |c: usize| ((frac * c as f64).round() as usize).min(c.saturating_sub(1));
        assert_eq!(held(true), expect(n_pos), "n_pos {n_pos}");
        assert_eq!(held(false), expect(n_neg));
    }
}

#[test]
fn weighted_f1_by_hand() {
    let pred = [true, true, false, false];
    let truth = [true, false, true, false];
    let w = [1.0, 2.0, 3.0, 4.0];
    // TP 1, FP 2, FN 3: 2 / (2 + 2 + 3).
    assert!((weighted_f1(&pred, &truth, &w).unwrap() - 2.0 / 7.0).abs() < 1e-15);
    assert_eq!(weighted_f1(&truth, &truth, &w), Some(1.0));
    assert_eq!(weighted_f1(&[false; 4], &[false; 4], &w), None);
    // Zero visit weight makes a row irrelevant, even a true positive.
    assert_eq!(weighted_f1(&[true, false], &[true, false], &[0.0, 1.0]), None);
    assert_eq!(
        weighted_f1(&[false, true], &[true, true], &[1.0, 3.0]),
        Some(6.0 / 7.0)
    );
}

#[test]
fn search_space_and_sampling() {
    let space = search_space();
    assert_eq!(space.len(), 576);
    let configs = sample_configs(10, &mut rng(1));
    assert_eq!(configs.len(), 10);
    for (i, c) in configs.iter().enumerate() {
        assert!(space.contains(c));
        assert!(!configs[..i].contains(c), "draws are distinct");
    }
    assert_eq!(sample_configs(1000, &mut rng(1)).len(), 576);
}

#[test]
fn same_seed_same_model() {
    let rows = noisy(catcher_rows(planted), 0.1, 12);
    let visit: Vec<f64> = (0..rows.len()).map(|i| 1.0 + (i % 7) as f64).collect();
    for mode in [OversampleMode::Ours, OversampleMode::Authors] {
        let a = learn(&rows, &visit, 4, mode, &mut rng(99)).unwrap();
        let b = learn(&rows, &visit, 4, mode, &mut rng(99)).unwrap();
        assert_eq!(a, b);
        let c = learn(&rows, &visit, 4, mode, &mut rng(100)).unwrap();
        assert_ne!(a.0.forest, c.0.forest);
    }
}

/// Rows (x0, x1) → y: the root splits on x0; inside x0 = 0 the label is x1,
/// but the globally last row with x1 = 0 (row 5) has x0 = 1.
fn masked_split_rows() -> Rows {
    let pts = [
        (0, 0, false),
        (0, 0, false),
        (0, 1, true),
        (1, 0, true),
        (1, 1, true),
        (1, 0, true),
    ];
    Rows {
        x: pts
            .iter()
            .flat_map(|&(a, b, _)| [f64::from(a), f64::from(b)])
            .collect(),
        n_features: 2,
        y: pts.iter().map(|p| p.2).collect(),
        w: vec![1.0; pts.len()],
        state: (0..pts.len() as u32).collect(),
    }
}

#[test]
fn linfa_recursion_misses_splits_that_the_per_node_grower_finds() {
    let rows = masked_split_rows();
    let bag: Vec<(usize, f64)> = (0..rows.len()).map(|i| (i, 1.0)).collect();
    // linfa 0.8.1 compares each row with its successor in the *global*
    // sorted order, so the x1 split inside x0 = 0 is never evaluated and
    // the training row (0, 1) → blind is misclassified. If this starts
    // failing, linfa has fixed the bug and `Grower::Linfa` becomes usable.
    let (_, linfa) = fit_linfa_tree(&rows, &bag, &TreeParams::DEFAULT);
    assert_eq!(linfa.num_leaves(), 2);
    assert!(!linfa_predict(&linfa, &rows)[2]);
    let tree = grow_per_node(&rows, &bag, &TreeParams::DEFAULT);
    for i in 0..rows.len() {
        assert_eq!(tree.predict(rows.row(i)) > 0.5, rows.y[i], "row {i}");
    }
    assert_eq!(tree.n_leaves(), 3);
}

#[test]
fn a_node_table_is_checked_when_it_becomes_a_tree() {
    let leaf = |value: f64| Node {
        feature: -1,
        threshold: 0.0,
        left: -1,
        right: -1,
        value,
    };
    let split = |feature: i32, left: i32, right: i32| Node {
        feature,
        threshold: 1.5,
        left,
        right,
        value: 0.5,
    };
    let ok = Tree::from_nodes(vec![split(1, 1, 2), leaf(0.0), leaf(1.0)], 2).unwrap();
    assert_eq!(ok.nodes[ok.leaf_of(&[0.0, 2.0])].value, 1.0);
    assert_eq!(Tree::from_nodes(vec![], 2), Err(TreeError::Empty));
    assert!(matches!(
        Tree::from_nodes(vec![split(2, 1, 2), leaf(0.0), leaf(1.0)], 2),
        Err(TreeError::Feature {
            node: 0,
            feature: 2,
            ..
        })
    ));
    // A value that is no fraction (NaN would call every state safe), and a
    // NaN threshold (every state would go right).
    for v in [f64::NAN, -0.5, 1.5] {
        assert!(matches!(
            Tree::from_nodes(vec![split(0, 1, 2), leaf(0.0), leaf(v)], 2),
            Err(TreeError::Value { node: 2, .. })
        ));
    }
    let mut nan_split = split(0, 1, 2);
    nan_split.threshold = f64::NAN;
    assert!(matches!(
        Tree::from_nodes(vec![nan_split, leaf(0.0), leaf(1.0)], 2),
        Err(TreeError::Threshold { node: 0, .. })
    ));
    // A child before its parent (here a cycle back to the root), and one
    // past the end.
    for (left, right) in [(0, 2), (1, 3)] {
        assert!(matches!(
            Tree::from_nodes(vec![split(0, left, right), leaf(0.0), leaf(1.0)], 2),
            Err(TreeError::Children { node: 0, .. })
        ));
    }
}

#[test]
fn predicting_many_rows_at_once_gives_each_rows_value_bit_for_bit() {
    // Random trees over 2 features, with thresholds on the rows' own values
    // (so rows sit at a threshold and go left), and rows with NaN (right).
    let mut rng = Pcg64Mcg::seed_from_u64(7);
    let mut random_tree = |depth: u32| {
        let mut nodes = Vec::new();
        let mut stack = vec![(0usize, 0u32)];
        nodes.push(forest::leaf(0.0));
        while let Some((i, d)) = stack.pop() {
            if d < depth && rng.random::<f64>() < 0.8 {
                nodes[i].feature = rng.random_range(0..2);
                nodes[i].threshold = f64::from(rng.random_range(0..6)) / 2.0;
                for side in 0..2 {
                    let c = nodes.len();
                    nodes.push(forest::leaf(0.0));
                    if side == 0 {
                        nodes[i].left = c as i32;
                    } else {
                        nodes[i].right = c as i32;
                    }
                    stack.push((c, d + 1));
                }
            } else {
                nodes[i].value = rng.random::<f64>();
            }
        }
        Tree { nodes }
    };
    let forest = Forest {
        trees: (0..25).map(|t| random_tree(1 + t % 6)).collect(),
    };
    let mut x: Vec<f64> = (0..400).map(|k| f64::from(k % 7) / 2.0).collect();
    x[5] = f64::NAN;
    x[8] = f64::NAN;
    x[9] = f64::NAN;
    let many = forest.predict_many(&x, 2);
    assert_eq!(many.len(), 200);
    for (i, row) in x.chunks_exact(2).enumerate() {
        assert_eq!(many[i].to_bits(), forest.predict_proba(row).to_bits(), "row {i}");
    }
    // An empty forest says 0, as one row at a time.
    assert_eq!(Forest::default().predict_many(&x, 2), vec![0.0; 200]);
}
