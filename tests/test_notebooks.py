"""The notebooks: each runs top to bottom at its small (CI) size, and the committed copy is executed, small,
free of errors and machine paths, and linked from the README with its figure.

The quick runs of 01–03 are here and those of 04–05 in ``test_notebooks_balance.py``, so that the two halves
can run on different xdist workers (``--dist loadfile`` keeps each file on one worker).
"""

import base64
import json
import pathlib
import sys
import tempfile

import nbformat
import pytest
from _notebooks import EXPECTED, ROOT, execute, paths, run_quick

ALL = paths(("0",))
# Paths of whatever machine runs the test (never hard-coded), and the usual giveaway of an installed package.
FORBIDDEN = tuple(
    p for p in {str(pathlib.Path.home()), tempfile.gettempdir(), sys.prefix, str(ROOT), "site-packages"} if len(p) > 1
)


def _id(p):
    return p.stem


def test_every_expected_notebook_exists():
    assert [p.stem for p in ALL] == list(EXPECTED)


@pytest.mark.slow
@pytest.mark.parametrize("path", paths(("01", "02", "03")), ids=_id)
def test_runs_top_to_bottom_quick(path):
    run_quick(path)


@pytest.mark.parametrize("path", ALL, ids=_id)
def test_committed_notebook_is_executed_in_order_without_errors(path):
    nb = nbformat.read(path, as_version=4)
    counts = [c.get("execution_count") for c in nb.cells if c.cell_type == "code"]
    assert counts and counts == list(range(1, len(counts) + 1)), f"not executed top to bottom: {counts}"
    for c in nb.cells:
        for out in c.get("outputs", []):
            assert out.get("output_type") != "error", f"{path.name}: committed with an error output"
    first_code = next(c for c in nb.cells if c.cell_type == "code")
    assert execute.QUICK_ENV in first_code.source, "the first code cell must read the quick-size parameter"
    assert nb.metadata.get("kernelspec", {}).get("name") == "python3"


def _text_data(out):
    """An output's text representations (images are base64, where any short string can occur by chance)."""
    return {k: v for k, v in out.get("data", {}).items() if not k.startswith("image/")}


@pytest.mark.parametrize("path", ALL, ids=_id)
def test_committed_notebook_is_small_and_has_no_machine_paths(path):
    assert path.stat().st_size < execute.MAX_BYTES, f"{path.name}: {path.stat().st_size / 1e6:.2f} MB"
    nb = nbformat.read(path, as_version=4)
    for c in nb.cells:
        outputs = [
            {k: v for k, v in out.items() if k != "data"} | {"data": _text_data(out)} for out in c.get("outputs", [])
        ]
        text = json.dumps(outputs, ensure_ascii=False) + c.source
        for bad in FORBIDDEN:
            assert bad not in text, f"{path.name}: a machine path ({bad!r}) in a cell"


@pytest.mark.parametrize("path", ALL, ids=_id)
def test_readme_links_notebook_and_its_figure(path):
    nb = nbformat.read(path, as_version=4)
    png = execute.readme_figure(nb)
    assert png is not None and png[:8] == b"\x89PNG\r\n\x1a\n", "no PNG output in the cell tagged readme-figure"
    fig = ROOT / "docs" / "notebooks" / f"{path.stem}.png"
    assert fig.is_file(), f"{fig.name} missing: run `python notebooks/execute.py {path.stem[:2]}`"
    assert fig.read_bytes() == png, f"{fig.name} differs from the notebook's figure: re-run execute.py"
    readme = (ROOT / "README.md").read_text()
    assert f"notebooks/{path.name}" in readme
    assert f"docs/notebooks/{path.stem}.png" in readme


def test_readme_figure_extraction_reads_the_tagged_cell():
    png = b"\x89PNG\r\n\x1a\nfake"
    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_code_cell("a", outputs=[nbformat.v4.new_output("display_data", {"image/png": "AAAA"})]),
        nbformat.v4.new_code_cell("b", metadata={"tags": ["readme-figure"]}, outputs=[
            nbformat.v4.new_output("display_data", {"image/png": base64.b64encode(png).decode()})]),
    ]  # fmt: skip
    assert execute.readme_figure(nb) == png
    nb.cells[1].metadata["tags"] = []
    assert execute.readme_figure(nb) is None
