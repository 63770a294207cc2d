"""A progress bar for long eager loops (rich), silent when disabled or not a terminal."""

from __future__ import annotations

import contextlib
import sys


class _NullBar:
    def advance(self, n: int = 1) -> None:
        pass


@contextlib.contextmanager
def progress_bar(total: int, description: str, enabled: bool = True):
    """Yield an object with ``advance(n)``; draws a rich bar on stderr when enabled and interactive."""
    if not enabled or not sys.stderr.isatty():
        yield _NullBar()
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn, TimeRemainingColumn

    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        transient=True,
    ) as prog:
        task = prog.add_task(description, total=total)

        class _Bar:
            def advance(self, n: int = 1) -> None:
                prog.advance(task, n)

        yield _Bar()
