"""The README's result tables are the ones `experiments/plot.py` wrote from the result files."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TABLES = ["table1", "ensemble", "no_target_actor", "images", "controllers"]


def _rows(text: str) -> list[str]:
    return [ln.strip() for ln in text.splitlines() if ln.startswith("|")]


@pytest.mark.parametrize("experiment", TABLES)
def test_readme_shows_each_experiment_table_as_written(experiment):
    table = _rows((ROOT / "results" / experiment / "table.md").read_text())
    assert len(table) >= 3  # a header and some rows
    readme = (ROOT / "README.md").read_text().splitlines()
    # the README holds the whole table, header first, as one block of consecutive lines
    start = [i for i, ln in enumerate(readme) if ln.strip() == table[0]]
    assert start, f"README lacks the header of results/{experiment}/table.md"
    shown = [ln.strip() for ln in readme[start[0]:start[0] + len(table)]]
    assert shown == table, f"README's copy of results/{experiment}/table.md is stale"
