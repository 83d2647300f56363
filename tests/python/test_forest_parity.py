"""The project's forest against scikit-learn's RandomForestClassifier, the
learner the authors used, on the same weighted data sets.

- Deterministic: with every feature at every split and no bootstrap, one
  tree of each makes the same predictions on every lattice point (the
  weights are continuous, so no two candidate splits tie and neither
  learner's tie-breaking matters), also on points between the training
  values, which sit exactly on thresholds.
- Statistical: with the defaults (sqrt features, bootstrap, 100 trees),
  out-of-sample accuracy and the mean of P agree within a tolerance over
  many seeds.

The forest runs through `examples/forest.rs` (its linfa interface).
"""

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from sklearn.ensemble import RandomForestClassifier

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = Path(os.environ.get("BLINDSPOTS_FOREST_BIN", REPO / "target" / "debug" / "examples" / "forest"))


def lattice(rule, n=10, depth=3, flip=0.0, seed=0):
    """All points of an n × n × depth lattice, labelled by `rule`, a share
    `flip` of the labels flipped, continuous weights in [0.5, 1.5)."""
    rng = np.random.default_rng(seed)
    pts = np.array([(a, b, c) for a in range(n) for b in range(n) for c in range(depth)], float)
    y = np.array([rule(*p) for p in pts], int)
    if flip:
        y = np.where(rng.random(len(y)) < flip, 1 - y, y)
    w = rng.uniform(0.5, 1.5, len(y))
    return pts, y, w


DATASETS = {
    "diagonal": lambda a, b, c: int(a == b and a >= 3),
    "xor": lambda a, b, c: int((a < 5) != (b < 5)),
    "noisy-box": lambda a, b, c: int(a >= 6 and b >= 2),
}


def ours(tmp_path, x, y, w, x_test, **params):
    train = tmp_path / "train.csv"
    test = tmp_path / "test.csv"
    d = x.shape[1]
    header = ",".join(f"f{j}" for j in range(d))
    np.savetxt(train, np.column_stack([x, y, w]), delimiter=",", header=header + ",y,w", comments="", fmt="%.17g")
    np.savetxt(test, x_test, delimiter=",", header=header, comments="", fmt="%.17g")
    args = [f"{k}={v}" for k, v in params.items()]
    out = subprocess.run([str(EXAMPLE), str(train), str(test), *args], check=True, capture_output=True, text=True)
    return np.array([float(v) for v in out.stdout.split()])


@pytest.mark.parametrize("name", DATASETS)
@pytest.mark.parametrize("criterion", ["gini", "entropy"])
def test_one_tree_on_all_features_without_bootstrap_is_scikit_learns(tmp_path, name, criterion):
    flip = 0.1 if name == "noisy-box" else 0.0
    x, y, w = lattice(DATASETS[name], flip=flip, seed=1)
    for min_samples_leaf, max_depth, max_leaf_nodes in [(1, None, None), (5, None, None), (1, 4, None), (1, None, 8)]:
        sk = RandomForestClassifier(
            n_estimators=1,
            criterion=criterion,
            max_features=None,
            bootstrap=False,
            min_samples_leaf=min_samples_leaf,
            max_depth=max_depth,
            max_leaf_nodes=max_leaf_nodes,
            random_state=0,
        ).fit(x, y, sample_weight=w)
        p_sk = sk.predict_proba(x)[:, 1]
        p_ours = ours(
            tmp_path,
            x,
            y,
            w,
            x,
            n_estimators=1,
            criterion=criterion,
            max_features="all",
            bootstrap="false",
            min_samples_leaf=min_samples_leaf,
            max_depth=max_depth or "none",
            max_leaf_nodes=max_leaf_nodes or "none",
        )
        assert np.allclose(p_ours, p_sk, atol=1e-9), (name, criterion, min_samples_leaf, max_depth, max_leaf_nodes)


@pytest.mark.parametrize("name", DATASETS)
def test_states_between_the_training_values_go_the_same_way(tmp_path, name):
    # Trained on the even coordinates only, each threshold between two
    # neighbours is an odd value: a state there sits exactly on it, and
    # goes left in both (`x <= threshold`).
    x, y, w = lattice(DATASETS[name], flip=0.1, seed=3)
    even = (x[:, 0] % 2 == 0) & (x[:, 1] % 2 == 0)
    sk = RandomForestClassifier(n_estimators=1, max_features=None, bootstrap=False, random_state=0)
    sk.fit(x[even], y[even], sample_weight=w[even])
    odd = ~even
    assert np.isin(sk.estimators_[0].tree_.threshold, np.arange(1, 10, 2)).any()
    p_sk = sk.predict_proba(x[odd])[:, 1]
    p_ours = ours(tmp_path, x[even], y[even], w[even], x[odd], n_estimators=1, max_features="all", bootstrap="false")
    assert np.allclose(p_ours, p_sk, atol=1e-9), name


@pytest.mark.parametrize("name", DATASETS)
def test_default_forests_agree_over_seeds(tmp_path, name):
    # 20 seeds; each draws its own noisy labels and a 70/30 split, and both
    # learners fit 100 trees with the defaults (sqrt features, bootstrap).
    acc = {"ours": [], "sk": []}
    mean_p = {"ours": [], "sk": []}
    for seed in range(20):
        x, y, w = lattice(DATASETS[name], flip=0.1, seed=100 + seed)
        rng = np.random.default_rng(seed)
        test = rng.random(len(y)) < 0.3
        sk = RandomForestClassifier(n_estimators=100, max_features="sqrt", random_state=seed)
        sk.fit(x[~test], y[~test], sample_weight=w[~test])
        p_sk = sk.predict_proba(x[test])[:, 1]
        p_ours = ours(tmp_path, x[~test], y[~test], w[~test], x[test], n_estimators=100, seed=seed)
        for key, p in [("ours", p_ours), ("sk", p_sk)]:
            acc[key].append(np.mean((p >= 0.5) == (y[test] == 1)))
            mean_p[key].append(np.mean(p))
    for metric in [acc, mean_p]:
        diff = np.array(metric["ours"]) - np.array(metric["sk"])
        # The difference of the two learners' means over 20 paired seeds:
        # within 0.02 or 4 standard errors of the paired difference.
        se = diff.std(ddof=1) / np.sqrt(len(diff))
        assert abs(diff.mean()) < max(0.02, 4 * se), (name, diff.mean(), se)
