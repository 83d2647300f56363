"""The feedback study as its users meet it: the shipped icy-gridworld
example run through the binary, its tables read with Polars (and the user's
own files written by Polars), and our Dawid-Skene beside crowd-kit's on the
same labels.

crowd-kit's DawidSkene starts from majority-vote fractions, as ours does,
and runs the same EM, so the two are compared iteration for iteration: ours
capped at 50 iterations (it stops earlier at tol 1e-13 when it converges),
crowd-kit run for exactly as many (its tolerance off: it stops when its
evidence bound drops, which on the small budgets happens long before EM
has converged). crowd-kit's `probas_` are the posteriors of its last
E-step, and its `errors_` and `priors_` the M-step after it, one step ahead
of ours, so those come from a run one iteration shorter. It also floors
posteriors at 1e-10. Measured: every posterior within 1e-10, every
confusion entry and prior within 3e-16; the tolerances are 1e-9 and 1e-12.
"""

import os
import subprocess
import warnings
from pathlib import Path

import polars as pl
import pytest

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("BLINDSPOTS_BIN", REPO / "target" / "debug" / "blindspots"))
EXAMPLE = REPO / "examples" / "icy-gridworld"
CONFIG = EXAMPLE / "study.toml"
BUDGETS = [250, 500, 1000, 2000, 3000]


def blindspots(data, *args, config=CONFIG):
    return subprocess.run(
        [str(BIN), "--config", str(config), "--data", str(data), *args],
        check=True,
        capture_output=True,
        text=True,
    )


@pytest.fixture(scope="module")
def ds_data(tmp_path_factory):
    """DS of the example, at most 50 EM iterations per cell."""
    data = tmp_path_factory.mktemp("ds")
    blindspots(
        data,
        "-q",
        "--set", "aggregate.tol=1e-13",
        "--set", "aggregate.max_iter=50",
        "--set", 'aggregate.methods=["ds"]',
        "aggregate",
    )
    return data


def test_the_example_data_is_what_its_script_writes(tmp_path):
    subprocess.run(["python3", str(EXAMPLE / "generate.py"), str(tmp_path)], check=True)
    for name in ["states.csv", "feedback.csv", "feedback_crowdkit.csv", "observers.csv"]:
        assert (tmp_path / name).read_bytes() == (EXAMPLE / name).read_bytes(), name


def test_dawid_skene_agrees_with_crowd_kit(ds_data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import pandas as pd
        from crowdkit.aggregation import DawidSkene

    def crowd_kit(answers, n_iter):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return DawidSkene(n_iter=n_iter, tol=float("-inf")).fit(answers)

    states = pl.read_parquet(ds_data / "states" / "part-0.parquet").select("sim_state_id", "key")
    labels = pl.read_parquet(ds_data / "labels" / "method=ds" / "part-0.parquet").join(states, on="sim_state_id")
    params = pl.read_parquet(ds_data / "ds_params" / "method=ds" / "part-0.parquet")
    answers = pd.read_csv(EXAMPLE / "feedback_crowdkit.csv")
    for budget in BUDGETS:
        # order = "time": a cell holds the first `budget` labels, the
        # crowd-kit file's first rows.
        given = answers.head(budget)
        cell = params.filter((pl.col("budget") == budget) & (pl.col("run") == 0))
        assert sorted(cell["observer"]) == sorted(given["worker"].unique())
        iterations = int(cell["iterations"][0])
        assert 1 < iterations <= 50
        posterior = crowd_kit(given, iterations)
        ours = labels.filter((pl.col("budget") == budget) & (pl.col("run") == 0))
        theirs = pl.DataFrame({"key": [str(k) for k in posterior.probas_.index], "p_ck": posterior.probas_[1].to_numpy()})
        joined = ours.join(theirs, on="key", how="full", coalesce=True)
        assert joined.height == ours.height == theirs.height, budget
        dp = (joined["p_blind"] - joined["p_ck"]).abs().max()
        assert dp < 1e-9, (budget, dp)
        estimate = crowd_kit(given, iterations - 1)
        for row in cell.iter_rows(named=True):
            o = row["observer"]
            for true, label in [(0, 0), (0, 1), (1, 0), (1, 1)]:
                e = estimate.errors_
                theirs_pi = e.loc[(o, label), true] if (o, label) in e.index else 0.0
                ours_pi = row[f"pi_{true}_{label}"]
                assert abs(theirs_pi - ours_pi) < 1e-12, (budget, o, true, label, theirs_pi, ours_pi)
        assert abs(estimate.priors_[1] - cell["prior_blind"][0]) < 1e-12, budget


def test_the_example_tables_read_with_polars(tmp_path):
    data = tmp_path / "data"
    blindspots(data, "-q", "run")
    scan = lambda t: pl.scan_parquet(str(data / t / "**" / "*.parquet"), hive_partitioning=True).collect()
    states = pl.read_parquet(data / "states" / "part-0.parquet")
    assert states.columns == ["sim_state_id", "key", "x", "y", "speed", "weight"]
    assert abs(states["weight"].sum() - 1.0) < 1e-12
    feedback = pl.read_parquet(data / "feedback" / "part-0.parquet")
    assert feedback.height == 3000
    assert feedback["time"].is_sorted()
    evaluation = scan("evaluation")
    assert sorted(evaluation["method"].unique()) == ["al", "ds", "mv"]
    assert evaluation.height == 3 * 5 * 5
    top = evaluation.filter(pl.col("budget") == 3000).group_by("method").agg(pl.col("f1").mean())
    f1 = dict(zip(top["method"], top["f1"]))
    assert f1["ds"] > 0.85 and f1["ds"] > f1["al"], f1
    # The report's tables are Parquet too.
    observers = pl.read_parquet(data / "report" / "observers.parquet")
    assert sorted(observers["observer"]) == ["expert", "guesser", "tired", "trainee"]
    assert (observers["sensitivity"] - observers["true_sensitivity"]).abs().max() < 0.05
    top_states = pl.read_parquet(data / "report" / "top_states.parquet")
    assert top_states.height == 15 and top_states["blind"].is_in([0, 1]).all()


@pytest.mark.parametrize("compression", ["zstd", "snappy", "gzip", "lz4", "brotli", "uncompressed"])
def test_user_files_written_by_polars_are_read(tmp_path, compression):
    """The states and feedback as Parquet written by Polars (string views,
    unsigned and 32-bit columns, booleans), without weights or truth, give
    the same labels as the CSV files, whichever of Parquet's codecs wrote
    them."""
    states = pl.read_csv(EXAMPLE / "states.csv").select(
        pl.col("key"),
        pl.col("x").cast(pl.UInt8),
        pl.col("y").cast(pl.Int16),
        pl.col("speed").cast(pl.Float32),
        pl.col("weight"),
    )
    feedback = pl.read_csv(EXAMPLE / "feedback.csv").select(
        pl.col("time"), pl.col("key"), pl.col("observer").cast(pl.Categorical), pl.col("label").cast(pl.Boolean)
    )
    states.write_parquet(tmp_path / "states.parquet", compression=compression)
    feedback.write_parquet(tmp_path / "feedback.parquet", compression=compression)
    config = tmp_path / "study.toml"
    config.write_text(
        CONFIG.read_text()
        .replace('states = "states.csv"', 'states = "states.parquet"')
        .replace('feedback = "feedback.csv"', 'feedback = "feedback.parquet"')
    )
    ours, theirs = tmp_path / "parquet", tmp_path / "csv"
    blindspots(ours, "-q", "aggregate", config=config)
    blindspots(theirs, "-q", "aggregate")
    for m in ["ds", "mv", "al"]:
        part = Path("labels") / f"method={m}" / "part-0.parquet"
        assert (ours / part).read_bytes() == (theirs / part).read_bytes(), m
    # Without a `blind` column the truth table is empty, and the CSV's is not.
    assert pl.read_parquet(ours / "truth" / "part-0.parquet").height == 0
    assert pl.read_parquet(theirs / "truth" / "part-0.parquet").height == 432


def test_times_as_datetimes_and_iso_text_order_the_labels_as_numbers_do(tmp_path):
    """A feedback log's `time` as a Parquet Datetime column (Polars' and
    pandas' timestamps), or as ISO 8601 text in a CSV file, with offsets of
    several time zones, orders the labels as the example's float seconds do:
    the labels come out byte for byte the same."""
    feedback = pl.read_csv(EXAMPLE / "feedback.csv")
    stamp = pl.from_epoch((pl.col("time") * 1e6).round().cast(pl.Int64), time_unit="us")
    parquet = feedback.with_columns(stamp.dt.replace_time_zone("UTC").alias("time"))
    parquet.write_parquet(tmp_path / "feedback.parquet")
    # Every other label written in Kolkata's time (+05:30), as text.
    local = stamp.dt.replace_time_zone("UTC").dt.convert_time_zone("Asia/Kolkata")
    text = feedback.with_row_index().with_columns(
        pl.when(pl.col("index") % 2 == 0)
        .then(stamp.dt.replace_time_zone("UTC").dt.strftime("%Y-%m-%dT%H:%M:%S%.6fZ"))
        .otherwise(local.dt.strftime("%Y-%m-%d %H:%M:%S%.6f%:z"))
        .alias("time")
    ).drop("index")
    assert text["time"].str.contains(r"\+05:30$").any()
    text.write_csv(tmp_path / "feedback_iso.csv")
    ours = {}
    for name in ["feedback.parquet", "feedback_iso.csv"]:
        config = tmp_path / f"{name}.toml"
        config.write_text(
            CONFIG.read_text()
            .replace('states = "states.csv"', f'states = "{EXAMPLE / "states.csv"}"')
            .replace('feedback = "feedback.csv"', f'feedback = "{name}"')
        )
        ours[name] = tmp_path / name.replace(".", "-")
        blindspots(ours[name], "-q", "aggregate", config=config)
    theirs = tmp_path / "csv"
    blindspots(theirs, "-q", "aggregate")
    for m in ["ds", "mv", "al"]:
        part = Path("labels") / f"method={m}" / "part-0.parquet"
        for data in ours.values():
            assert (data / part).read_bytes() == (theirs / part).read_bytes(), (data, m)
