"""Progress display for long steps (rich), silent when not on a terminal."""

from __future__ import annotations

import sys
from contextlib import contextmanager

from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn


@contextmanager
def step_progress(label: str, enabled: bool = True):
    """Yield a ``callback(fraction, text)`` that drives a rich progress bar on stderr."""
    if not enabled or not sys.stderr.isatty():
        yield lambda f, t="": None
        return
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"), TimeElapsedColumn(), transient=True) as prog:
        task = prog.add_task(label, total=1.0, info="")

        def cb(fraction: float, text: str = "") -> None:
            prog.update(task, completed=max(0.0, min(1.0, fraction)), info=text)

        yield cb
