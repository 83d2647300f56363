"""Stage outputs as a user sees them: read with Python Polars.

Runs the `blindspots` binary on the small test study into a temporary data
folder, then checks every file of every table against its declared schema
(the column list, types and nullability that `blindspots tables --json`
prints from the specs data/README.md is generated from), and scans tables
with hive partitioning to check their row counts and contents.
"""

import json
import os
import subprocess
from pathlib import Path

import polars as pl
import pytest

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("BLINDSPOTS_BIN", REPO / "target" / "debug" / "blindspots"))

CATCHER = ["player_x", "fruit_x", "fruit_y"]
FLAPPY = ["next_pipe_bottom_y", "next_pipe_dist_to_player", "next_pipe_top_y", "player_vel", "player_y"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("data")
    subprocess.run(
        [str(BIN), "--config", str(REPO / "tests/fixtures/small.toml"), "--data", str(out), "-q", "run"],
        check=True,
    )
    return out


def scan(data, table, glob="**/*.parquet"):
    return pl.scan_parquet(str(data / table / glob), hive_partitioning=True).collect()


def test_q_tables_have_one_row_per_state_and_action(data):
    for domain, comps, n_source, n_target, n_actions in [
        ("catcher", CATCHER, 900, 1350, 3),
        ("flappy", FLAPPY, 420, 630, 2),
    ]:
        for world, n, names in [("source", n_source, comps), ("target", n_target, comps + ["type"])]:
            q = scan(data, "q", f"domain={domain}/world={world}/*.parquet")
            assert q.columns == ["state_id", *names, "action", "q", "greedy_action", "is_greedy", "domain", "world"]
            assert q.schema["state_id"] == pl.Int32 and q.schema["q"] == pl.Float64
            assert q.schema["is_greedy"] == pl.Boolean
            assert q.height == n * n_actions
            assert q.filter(pl.col("is_greedy")).height == n
            assert q["state_id"].n_unique() == n


def test_summaries_scan_across_partitions(data):
    summary = scan(data, "oracle_summary")
    assert summary.height == 4
    assert set(zip(summary["domain"], summary["oracle"])) == {
        (d, o) for d in ["catcher", "flappy"] for o in ["strict", "lenient"]
    }
    assert summary.schema["percentile"] == pl.Float64
    assert summary.filter(pl.col("oracle") == "strict")["percentile"].null_count() == 2
    # Blind spots are a subset of the states, and lenient never has more.
    wide = summary.pivot(on="oracle", index="domain", values="n_sim_blind")
    assert (wide["lenient"] <= wide["strict"]).all()
    train = scan(data, "train_summary")
    assert train.height == 4 and train.schema["vi_max_abs_diff"] == pl.Float64


def test_ground_truth_tables_agree_with_each_other(data):
    for domain, comps, n_sim, n_real in [("catcher", CATCHER, 900, 1350), ("flappy", FLAPPY, 420, 630)]:
        sim = scan(data, "truth_sim", f"domain={domain}/**/*.parquet")
        real = scan(data, "truth_real", f"domain={domain}/**/*.parquet")
        assert sim.height == 2 * n_sim and real.height == 2 * n_real
        assert sim.columns[: 1 + len(comps)] == ["sim_state_id", *comps]
        # A simulator state is blind exactly when one of its real states is.
        agg = real.group_by("oracle", "sim_state_id").agg(pl.col("blind").any().alias("any_blind"))
        joined = sim.join(agg, on=["oracle", "sim_state_id"])
        assert joined.height == 2 * n_sim
        assert (joined["blind"] == joined["any_blind"]).all()
        acc = scan(data, "acceptable", f"domain={domain}/**/*.parquet")
        assert acc.filter(pl.col("oracle") == "strict")["acceptable"].sum() == n_real


def test_visit_weights_sum_to_one(data):
    for domain, n_sim in [("catcher", 900), ("flappy", 420)]:
        v = scan(data, "visits", f"domain={domain}/*.parquet")
        assert v.height == n_sim and v.schema["count"] == pl.Int64
        assert abs(v["weight"].sum() - 1.0) < 1e-9


def test_observations_scan_across_types(data):
    obs = scan(data, "observations", "domain=catcher/**/*.parquet")
    assert set(obs["type"].unique()) == {"R-A", "R-AM", "D-A", "D-AM", "C"}
    assert obs.schema["label"] == pl.Int32 and obs.schema["reviewed"] == pl.Boolean
    cells = obs.group_by("oracle", "type", "budget", "run").len()
    assert cells.height == 2 * 5 * 2 * 2
    random = cells.filter(pl.col("type").str.starts_with("R"))
    assert (random["len"] == random["budget"]).all()
    # Action-mismatch types label exactly the mismatches, unreviewed.
    am = obs.filter(pl.col("type").str.ends_with("AM"))
    assert (am["label"] == (am["oracle_action"] != am["agent_action"]).cast(pl.Int32)).all()
    assert not am.filter(pl.col("label") == 1)["reviewed"].any()
    splits = scan(data, "splits", "domain=catcher/*.parquet")
    assert splits.height == 2 * 10
    assert (splits.group_by("run").agg(pl.col("open").sum())["open"] == 8).all()


def test_scored_rows_are_never_oversampled(data):
    roles = scan(data, "roles", "domain=catcher/**/*.parquet")
    assert roles.height > 0
    # A row stands for its copies (al labels of one state); each copy is in
    # one fold when the cell has folds.
    searched = roles.filter(pl.col("n_folds") > 0)
    assert (searched["fold0"] + searched["fold1"] + searched["fold2"] == searched["copies"]).all()
    assert (roles.filter(pl.col("n_folds") == 0)["fold0"] == 0).all()
    assert (roles["calibration"] <= roles["copies"]).all()
    for f in range(3):
        # Under oversample = "ours" a scored copy counts once and is not
        # trained on: the fold's copies are scored once each, and a row
        # whose copies are all in the fold is not trained on.
        assert (roles[f"cv{f}_score"] == roles[f"fold{f}"]).all()
        whole = roles.filter((pl.col(f"fold{f}") == pl.col("copies")) & (pl.col("copies") > 0))
        assert whole.height > 0 and (whole[f"cv{f}_train"] == 0).all()
    held_out = roles.filter(pl.col("calibration") == pl.col("copies"))
    assert held_out.height > 0 and (held_out["final_mult"] == 0).all()
    # Training sets are balanced: blind-spot copies match safe copies.
    forest = roles.filter(pl.col("kind") == "forest")
    balance = forest.group_by("oracle", "type", "method", "budget", "run", "label").agg(pl.col("final_mult").sum())
    wide = balance.pivot(on="label", index=["oracle", "type", "method", "budget", "run"], values="final_mult")
    assert (wide["0"] == wide["1"]).all()
    # al rows stand for several copies; ds rows for one each.
    assert roles.filter(pl.col("method") == "al")["copies"].max() > 1
    assert (roles.filter(pl.col("method") == "ds")["copies"] == 1).all()


def test_metrics_and_oil(data):
    m = scan(data, "metrics", "domain=catcher/**/*.parquet")
    assert set(m["subset"].unique()) == {"seen", "unseen", "all"}
    assert m.filter(pl.col("f1").is_not_null())["f1"].is_between(0, 1).all()
    oil = scan(data, "oil", "domain=catcher/**/*.parquet")
    assert set(oil["method"].unique()) == {"ds"}
    always = oil.filter(pl.col("agent") == "always")
    assert (always["query_rate"] == 1.0).all()
    assert (oil.filter(pl.col("agent") == "never")["query_rate"] == 0.0).all()
    report = (data / "report" / "REPORT.md").read_text()
    assert "Table 2" in report and "Table 3" in report and "Claims" in report


def declared_tables(data):
    """Every table's declared columns, from the binary (`tables --json`),
    which prints the same specs data/README.md is generated from."""
    out = subprocess.run(
        [str(BIN), "--config", str(REPO / "tests/fixtures/small.toml"), "--data", str(data), "tables", "--json"],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout)


POLARS = {"Int32": pl.Int32, "Int64": pl.Int64, "Float64": pl.Float64, "Boolean": pl.Boolean, "String": pl.String}
# Tables of target-world states: their components end with `type`.
TARGET = {"acceptable", "truth_real"}


def test_every_file_of_every_table_has_exactly_its_declared_schema(data):
    tables = declared_tables(data)
    assert len(tables) == 21
    for t in tables:
        files = sorted((data / t["table"]).rglob("part-0.parquet"))
        assert len(files) == t["partitions"] == t["written"], t["table"]
        for f in files:
            where = str(f.relative_to(data))
            comps = FLAPPY if "domain=flappy" in where else CATCHER
            if t["table"] in TARGET or "world=target" in where:
                comps = comps + ["type"]
            expected = []
            for c in t["columns"]:
                if c["name"] == "<state components>":
                    expected += [(n, "Int32", False) for n in comps]
                else:
                    expected.append((c["name"], c["type"], c["nullable"]))
            frame = pl.read_parquet(f)
            assert frame.columns == [n for n, _, _ in expected], where
            for name, dtype, nullable in expected:
                assert frame.schema[name] == POLARS[dtype], (where, name)
                if not nullable:
                    assert frame[name].null_count() == 0, (where, name)
            # Empty only where data/README.md says so: Dawid-Skene
            # parameters and oracle-in-the-loop rows exist for ds models only.
            may_be_empty = t["table"] in ("ds_params", "oil") and "method=ds" not in where
            assert frame.height > 0 or may_be_empty, where


def test_every_glob_tables_offers_scans_as_one_table(data):
    """`tables` offers a glob per table that Polars reads as it is; where
    the columns differ by domain (state components), the glob is one
    domain's and says which keys the columns depend on."""
    for t in declared_tables(data):
        frame = pl.scan_parquet(str(data / t["glob"]), hive_partitioning=True).collect()
        assert frame.height > 0 or t["table"] in ("ds_params", "oil"), t["table"]
        has_states = any(c["name"] == "<state components>" for c in t["columns"])
        assert bool(t["schema_keys"]) == has_states, t["table"]
        for k in t["schema_keys"]:
            assert frame[k].n_unique() == 1, (t["table"], k)


def test_claim_verdicts_follow_from_the_numbers_the_report_prints(data):
    """On the real report of the test study: each claim part's verdict is
    what its printed numbers give (every difference above what it needs,
    the query rate's upper bound under its cap), and each claim's verdict
    line counts those parts."""
    import re

    claims = pl.read_parquet(data / "report" / "claims.parquet")
    report = (data / "report" / "REPORT.md").read_text()
    assert claims.height > 0
    checked = 0
    for row in claims.iter_rows(named=True):
        detail = row["detail"]
        pairs = [(float(a), float(b)) for a, b in re.findall(r"(?:diff|drop|gain) ([+-][0-9.]+), needs > ([0-9.]+)", detail)]
        caps = [(float(u), float(c)) for u, c in re.findall(r"\(upper ([0-9.]+)\) vs cap .*?= ([0-9.]+)", detail)]
        if not pairs or any(abs(a - b) < 2e-4 for a, b in pairs) or any(abs(u - c) < 2e-4 for u, c in caps):
            continue  # no numbers, or too close to call at 4 decimals
        holds = all(a > b for a, b in pairs) and all(u < c for u, c in caps)
        assert detail.endswith("holds" if holds else "does not hold"), detail
        if row["counted"]:
            assert row["verdict"] == ("reproduced" if holds else "not reproduced"), row
        checked += 1
    assert checked >= claims.height // 2
    for c in sorted(claims["claim"].unique()):
        # Parts without data, or resting on one run, have no verdict.
        verdicts = ["reproduced", "not reproduced"]
        parts = claims.filter((pl.col("claim") == c) & (pl.col("counted") == 1) & pl.col("verdict").is_in(verdicts))
        held = parts.filter(pl.col("verdict") == "reproduced").height
        word = "reproduced" if held == parts.height else "not reproduced"
        line = re.search(rf"### Claim {c}:.*?\*\*Verdict: (.*?)\*\*", report, re.S).group(1)
        assert line.startswith(f"{word} ({held} of {parts.height} parts hold"), (c, line)
