"""Quick (CI-sized) runs of the balance notebooks 04–05; see ``test_notebooks.py`` for the static checks."""

import pytest
from _notebooks import paths, run_quick


@pytest.mark.slow
@pytest.mark.parametrize("path", paths(("04", "05")), ids=lambda p: p.stem)
def test_runs_top_to_bottom_quick(path):
    run_quick(path)
