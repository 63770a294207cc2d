"""Execute the notebooks top to bottom: in place with their outputs (for the repository), or quick (for CI).

Usage (from the repository root)::

    python notebooks/execute.py                  # all notebooks, full size, outputs written in place
    python notebooks/execute.py 02 03            # those whose names start with 02 or 03
    python notebooks/execute.py --quick          # small sizes (REACH_JAX_NOTEBOOK_QUICK=1), nothing written

Each notebook reads ``REACH_JAX_NOTEBOOK_QUICK`` in its first code cell and picks its problem sizes from
it, so the quick run takes the same code path as the committed one. In full mode the first image of the
cell tagged ``readme-figure`` is also saved as ``docs/notebooks/<name>.png`` for the README.
"""

from __future__ import annotations

import argparse
import base64
import os
import pathlib
import sys
import time

import nbformat
from nbclient import NotebookClient

HERE = pathlib.Path(__file__).resolve().parent
FIGURES = HERE.parent / "docs" / "notebooks"
QUICK_ENV = "REACH_JAX_NOTEBOOK_QUICK"
MAX_BYTES = 2_000_000  # the committed notebook, outputs included


def notebooks(prefixes=()) -> list[pathlib.Path]:
    """The notebooks in this folder (sorted), optionally only those whose names start with a prefix."""
    paths = sorted(HERE.glob("[0-9][0-9]_*.ipynb"))
    return [p for p in paths if not prefixes or any(p.name.startswith(x) for x in prefixes)]


def execute(path: pathlib.Path, quick: bool, timeout: int = 900) -> nbformat.NotebookNode:
    """Run ``path`` in a fresh ``python3`` kernel (working directory: this folder); raise on a failing cell."""
    nb = nbformat.read(path, as_version=4)
    old = os.environ.get(QUICK_ENV)
    os.environ[QUICK_ENV] = "1" if quick else "0"  # the kernel inherits this process's environment
    try:
        client = NotebookClient(nb, timeout=timeout, kernel_name="python3", resources={"metadata": {"path": str(HERE)}})
        client.execute()
    finally:
        if old is None:
            os.environ.pop(QUICK_ENV, None)
        else:
            os.environ[QUICK_ENV] = old
    return nb


def readme_figure(nb: nbformat.NotebookNode) -> bytes | None:
    """The first PNG output of the cell tagged ``readme-figure``, or None."""
    for cell in nb.cells:
        if "readme-figure" in cell.get("metadata", {}).get("tags", []):
            for out in cell.get("outputs", []):
                png = out.get("data", {}).get("image/png")
                if png:
                    return base64.b64decode(png)
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("prefixes", nargs="*", help="run only notebooks whose names start with these")
    ap.add_argument("--quick", action="store_true", help="small problem sizes; write nothing")
    args = ap.parse_args(argv)
    for path in notebooks(args.prefixes):
        t0 = time.perf_counter()
        nb = execute(path, args.quick)
        msg = f"{path.name}: {time.perf_counter() - t0:.0f} s"
        if not args.quick:
            nbformat.write(nb, path)
            msg += f", {path.stat().st_size / 1e6:.2f} MB"
            png = readme_figure(nb)
            if png is not None:
                FIGURES.mkdir(parents=True, exist_ok=True)
                (FIGURES / (path.stem + ".png")).write_bytes(png)
                msg += f", figure docs/notebooks/{path.stem}.png"
        print(msg, file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
