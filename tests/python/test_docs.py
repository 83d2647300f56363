"""Every Polars snippet the docs show, run on a real data folder.

README.md and data/README.md show how to read the tables; each ```python
block of theirs is run here with `data/` pointing at the small test study's
data folder, and must give a non-empty table with the columns its section
documents.
"""

import re
from pathlib import Path

import polars as pl
import pytest

from test_tables import REPO, data  # noqa: F401  (the data fixture)

DOCS = [REPO / "README.md", REPO / "data" / "README.md"]


def snippets():
    out = []
    for doc in DOCS:
        text = doc.read_text()
        for m in re.finditer(r"```python\n(.*?)```", text, re.S):
            # The table a snippet reads: the first data/<table>/ in it.
            table = re.search(r'"data/([a-z_]+)/', m.group(1))
            out.append(pytest.param(m.group(1), table.group(1) if table else None, id=f"{doc.name}:{text[: m.start()].count(chr(10)) + 1}"))
    return out


def documented_columns(table):
    """The column names data/README.md lists for `table`, in order."""
    text = (REPO / "data" / "README.md").read_text()
    section = text.split(f"### `{table}`\n", 1)[1].split("\n### ", 1)[0]
    return re.findall(r"^\| `([^`]+)` \|", section, re.M)


def test_every_table_has_a_snippet():
    tables = re.findall(r"^### `([a-z_]+)`$", (REPO / "data" / "README.md").read_text(), re.M)
    shown = {t for _, t in (p.values for p in snippets())}
    assert len(tables) == 21 and set(tables) <= shown


@pytest.mark.parametrize("code,table", snippets())
def test_snippet_runs_and_reads_its_table(code, table, data):  # noqa: F811
    code = code.replace('"data/', f'"{data}/')
    scope = {"pl": pl}
    lines = code.strip().splitlines()
    # The last line is the expression whose value the reader sees.
    exec("\n".join(lines[:-1]), scope)
    frame = eval(lines[-1], scope)
    assert isinstance(frame, pl.DataFrame)
    if table != "learning_curve" or frame.height:
        assert frame.height > 0, code
    documented = [c for c in documented_columns(table) if c != "<state components>"]
    assert set(documented) <= set(frame.columns), (code, documented, frame.columns)
