"""Progress for the fitter: a rich bar per key and stage on a terminal, plain lines elsewhere (CI)."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator
from typing import Any

Progress = Callable[[dict[str, Any]], None]


@contextlib.contextmanager
def make_progress(quiet: bool = False, stream=None) -> Iterator[Progress | None]:
    """Yield a progress callback for ``fit_rig``'s events, or ``None`` when ``quiet``.

    On a terminal: one rich progress bar per key, advancing by stage, and one
    per leave-one-key-out refit. Not on a terminal (CI, pipes): one plain line
    per key and per stage (a refit's prefixed ``[without K]``), and one when
    each refit starts and ends.
    """
    if quiet:
        yield None
        return
    stream = stream or sys.stderr
    from shadingrig.fit import progress_line

    if not stream.isatty():
        def plain(ev: dict[str, Any]) -> None:
            if ev["event"] == "warning":
                print(f"warning: {ev['message']}", file=stream, flush=True)
            else:
                line = progress_line(ev)
                if line is not None:
                    print(line, file=stream, flush=True)

        yield plain
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress as RichProgress, TextColumn, TimeElapsedColumn

    console = Console(file=stream)
    with RichProgress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
                      TimeElapsedColumn(), console=console, transient=False) as bar:
        tasks: dict[str, Any] = {}

        def rich_cb(ev: dict[str, Any]) -> None:
            left_out = ev.get("loo")
            if ev["event"] == "warning":
                bar.console.print(f"[yellow]warning[/yellow]: {ev['message']}", highlight=False)
            elif ev["event"] == "loo":
                tasks[("loo", ev["key"])] = bar.add_task(
                    f"leave-one-key-out {ev['index'] + 1}/{ev['of']}: without {ev['key']}", total=None, info="")
            elif ev["event"] == "loo_result":
                t = tasks.get(("loo", ev["key"]))
                if t is not None:
                    bar.update(t, total=1, completed=1, info=f"IoU {ev['iou']:.3f} at {ev['key']}")
            elif left_out is not None:  # a refit's own events advance its one bar
                t = tasks.get(("loo", left_out))
                if t is not None and ev["event"] == "stage":
                    bar.update(t, advance=1, info=f"key {ev['key']} · level {ev['level']} · cost {ev['cost']:.3g}")
            elif ev["event"] == "key":
                tasks[ev["key"]] = bar.add_task(f"key {ev['key']}", total=None, info="")
            elif ev["event"] == "stage":
                t = tasks.get(ev["key"])
                if t is not None:
                    bar.update(t, advance=1, info=f"level {ev['level']} · {ev['edits']} edits · cost {ev['cost']:.3g}")

        yield rich_cb
