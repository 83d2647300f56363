"""README's `load_model` (the block "```python model") against `blindspots
predict`: the same P(blind spot), bit for bit, on every state and every
model of the small paper study's Catcher and FlappyBird cells and of the
feedback example at two budgets, so an agent that asks state by state in
Python decides as `predict` does.
"""

import re
import subprocess

import polars as pl

from test_feedback import CONFIG as FEEDBACK_CONFIG
from test_feedback import EXAMPLE
from test_tables import BIN, CATCHER, FLAPPY, REPO, data  # noqa: F401  (the data fixture)


def readme_block():
    """The README block: its definition of `load_model`, and its example."""
    code = re.search(r"```python model\n(.*?)```", (REPO / "README.md").read_text(), re.S).group(1)
    definition, example = code.split("\np_blind, threshold = load_model(")
    return definition, "p_blind, threshold = load_model(" + example


def load_model_from_readme():
    scope = {}
    exec(readme_block()[0], scope)
    return scope["load_model"]


def predicted(config, sets, data_dir, model, run, budget, states, out):
    subprocess.run(
        [str(BIN), "--config", str(config), "--data", str(data_dir), "-q", *sets, "predict",
         "--model", model, "--run", str(run), "--budget", str(budget),
         "--states", str(states), "--out", str(out)],
        check=True,
    )
    return pl.read_parquet(out)


def agree(load_model, config, sets, data_dir, model, run, budget, states, features, tmp_path):
    """Every state's p_blind and decision, ours against predict's; the
    model's kind."""
    p_blind, threshold = load_model(data_dir, model, run, budget)
    out = predicted(config, sets, data_dir, model, run, budget, states, tmp_path / "p.parquet")
    rows = out.select(features).rows()
    ours = [p_blind(list(r)) for r in rows]
    theirs = out["p_blind"].to_list()
    # Bit for bit: the same float, and so the same decisions.
    assert [x.hex() for x in ours] == [x.hex() for x in theirs], model
    assert [p >= threshold for p in ours] == out["blind_spot"].to_list(), model
    kind = pl.read_parquet(f"{data_dir}/models/{model}/*.parquet").filter(
        (pl.col("run") == run) & (pl.col("budget") == budget)
    )["kind"][0]
    return kind, sum(ours) / len(ours)


def test_the_readme_model_answers_as_predict_does_in_the_paper_study(data, tmp_path):  # noqa: F811
    load_model = load_model_from_readme()
    # The block's own example, on the small study's budget.
    example = readme_block()[1]
    assert '"data"' in example and "budget=7500" in example
    scope = {"load_model": load_model}
    exec(example.replace('"data"', repr(str(data))).replace("budget=7500", "budget=1000"), scope)
    assert isinstance(scope["ask_for_help"], bool)
    config = REPO / "tests" / "fixtures" / "small.toml"
    kinds, means = set(), set()
    for domain, features in [("catcher", CATCHER), ("flappy", FLAPPY)]:
        states = tmp_path / f"{domain}.parquet"
        truth = pl.read_parquet(f"{data}/truth_sim/domain={domain}/oracle=strict/*.parquet")
        truth.select(features).write_parquet(states)
        for kind in ["R-AM", "D-A", "C"]:
            for method in ["ds", "al"]:
                model = f"domain={domain}/oracle=strict/type={kind}/method={method}"
                for run in [0, 1]:
                    for budget in [250, 1000]:
                        k, m = agree(load_model, config, [], data, model, run, budget, states, features, tmp_path)
                        kinds.add(k)
                        means.add(m)
    # Real forests, not one constant answer everywhere.
    assert "forest" in kinds and len(means) > 10


def test_the_readme_model_answers_as_predict_does_in_a_feedback_study(tmp_path):
    data_dir = tmp_path / "data"
    sets = ["--set", "sample.budgets=[250, 1000]", "--set", "sample.runs=2"]
    subprocess.run(
        [str(BIN), "--config", str(FEEDBACK_CONFIG), "--data", str(data_dir), "-q", *sets, "run"],
        check=True,
    )
    load_model = load_model_from_readme()
    for method in ["ds", "mv", "al"]:
        for run in [0, 1]:
            for budget in [250, 1000]:
                kind, _ = agree(load_model, FEEDBACK_CONFIG, sets, data_dir, f"method={method}", run, budget,
                                EXAMPLE / "states.csv", ["x", "y", "speed"], tmp_path)
                assert kind == "forest"
    # predict keeps an integer key an integer, so its output joins back onto
    # the states table on it (a text key would not join an Int64 one).
    mine = (
        pl.read_csv(EXAMPLE / "states.csv")
        .drop("key")
        .with_columns((pl.int_range(pl.len(), dtype=pl.Int64) * 7).alias("key"))
    )
    mine.write_parquet(tmp_path / "mine.parquet")
    out = predicted(FEEDBACK_CONFIG, sets, data_dir, "method=ds", 0, 1000, tmp_path / "mine.parquet",
                    tmp_path / "mine-p.parquet")
    assert out.schema["key"] == pl.Int64
    joined = mine.join(out.select("key", "p_blind", "blind_spot"), on="key")
    assert joined.height == mine.height == out.height
    assert joined.sort("key")["p_blind"].to_list() == out.sort("key")["p_blind"].to_list()
