"""Shared by the notebook tests: load ``notebooks/execute.py`` (not a package) and list the notebooks."""

import importlib.util
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]

_spec = importlib.util.spec_from_file_location("_nb_execute", ROOT / "notebooks" / "execute.py")
execute = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(execute)

EXPECTED = ("01_manipulability", "02_posture_selection", "03_energy_and_motion", "04_balance", "05_gain_tuning")


def paths(prefixes):
    """The notebooks whose names start with one of ``prefixes``; fails loudly if one is missing."""
    found = {p.stem: p for p in execute.notebooks()}
    missing = [s for s in EXPECTED if s.startswith(tuple(prefixes)) and s not in found]
    assert not missing, f"notebooks missing: {missing}"
    return [found[s] for s in EXPECTED if s.startswith(tuple(prefixes))]


def run_quick(path):
    """Run ``path`` top to bottom at its CI size; raises CellExecutionError on the first failing cell."""
    nb = execute.execute(path, quick=True)
    assert all(c.get("execution_count") for c in nb.cells if c.cell_type == "code")
