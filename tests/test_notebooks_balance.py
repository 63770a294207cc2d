"""Quick (CI-sized) runs of the balance notebooks 04–05; see ``test_notebooks.py`` for the static checks."""

import pytest
from _notebooks import execute, paths


@pytest.mark.slow
@pytest.mark.parametrize("path", paths(("04", "05")), ids=lambda p: p.stem)
def test_runs_top_to_bottom_quick(path):
    nb = execute.execute(path, quick=True)  # raises CellExecutionError on the first failing cell
    assert all(c.get("execution_count") for c in nb.cells if c.cell_type == "code")
