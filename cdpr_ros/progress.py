"""Progress of the long commands (``cdpr-eval all | tune | table``, ``cdpr-train tune``, the
benches and the soak): what runs, how far it is and an ETA, with rich.

A command plans its work as stages (:class:`Stage`) and runs them inside one
:class:`Progress`. On a terminal, a live display holds two bars, the whole command and the
stage that runs, each with its ETA; anywhere else (a pipe, a file, a CI log: rich's
``Console.is_terminal``, so ``TTY_COMPATIBLE=0`` forces plain lines) nothing is drawn. Either
way, one line is printed as each stage ends (the stage, how far the whole is, the ETA of the
rest) and one as the command ends. Elapsed times, rates and ETAs are rich's (its tasks'
``elapsed`` and ``time_remaining``), the rate taken over the whole run.

Code deep in a stage (an evaluation loop, an optimizer's cost) reports through the module's
functions :func:`advance`, :func:`update` and :func:`stage`, which do nothing while no
:class:`Progress` is open: library calls and tests stay silent.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import timedelta
from typing import TextIO

from rich.console import Console
from rich.progress import (
    BarColumn,
    Task,
    TaskID,
    TaskProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.progress import Progress as RichProgress

RATE_WINDOW_S = 24 * 3600.0
"""Rich's speed window: the whole run (the stages' paces differ, a 30 s window jumps)."""
REFRESH_HZ = 1.0
"""Redraws per second of the live display (its thread takes the GIL from timed code)."""


@dataclass(frozen=True)
class Stage:
    """One planned stage: ``total`` steps of ``unit``; ``weight``: its share of the whole
    command (default ``total``; give expected seconds where the stages' units differ)."""

    name: str
    total: float
    unit: str = "runs"
    weight: float | None = None

    def __post_init__(self) -> None:
        if self.total < 0 or (self.weight is not None and self.weight < 0):
            raise ValueError(f"stage {self.name!r}: total and weight must be >= 0")


def duration(seconds: float | None) -> str:
    """``H:MM:SS`` (what rich's time columns show), ``?`` when unknown."""
    return "?" if seconds is None else str(timedelta(seconds=int(round(seconds))))


_active: Progress | None = None


class Progress:
    """The progress of one command over its planned ``stages`` (names unique, run in any
    order, each at most once): ``with Progress("cdpr-eval all", stages) as p:`` then
    ``with p.stage(name):`` around each. ``live``: None for rich's terminal detection on
    ``file`` (default stdout). A Progress opened while another one is open shows nothing."""

    def __init__(self, title: str, stages: Sequence[Stage], *, file: TextIO | None = None,
                 live: bool | None = None) -> None:
        names = [s.name for s in stages]
        if len(set(names)) != len(names):
            raise ValueError(f"{title}: stage names repeat: {names}")
        self.title = title
        self.stages = {s.name: s for s in stages}
        self.file = file or sys.stdout
        console = Console(file=self.file)
        self.live = (console.is_terminal and not console.is_dumb_terminal) if live is None \
            else live
        self._rich = RichProgress(
            TextColumn("{task.description}"), BarColumn(), TaskProgressColumn(),
            TextColumn("{task.fields[count]}"), TimeElapsedColumn(), TextColumn("ETA"),
            TimeRemainingColumn(), console=console, disable=not self.live,
            refresh_per_second=REFRESH_HZ, speed_estimate_period=RATE_WINDOW_S)
        self._weights = {s.name: float(s.total if s.weight is None else s.weight)
                         for s in stages}
        self._whole: TaskID | None = None
        self._task: TaskID | None = None
        self._current: Stage | None = None
        self._done_weight = 0.0
        self._done = 0
        self._note = ""
        self._position = ""
        self._inert = False

    # ------------------------------------------------------------------ the command
    def __enter__(self) -> Progress:
        global _active
        if _active is not None:
            self._inert = True
            return self
        _active = self
        self._rich.start()
        self._whole = self._rich.add_task(self.title, total=sum(self._weights.values()) or 1.0,
                                          count=f"0/{len(self.stages)} stages")
        self._rich.advance(self._whole, 0)  # the first sample: the rate's start
        return self

    def __exit__(self, exc_type: object, *_: object) -> None:
        global _active
        if self._inert:
            return
        try:
            if self._task is not None and self._current is not None:  # a switch()ed stage
                stopped = "" if exc_type is None else \
                    f"; stopped: {getattr(exc_type, '__name__', exc_type)}"
                if exc_type is None:
                    self.update(completed=self._get(self._task).total)
                self._end(self._current.name, self._position, stopped)
            if exc_type is None and self._whole is not None:
                elapsed = self._get(self._whole).elapsed
                self._print(f"{self.title}: {self._done} of {len(self.stages)} stages done in "
                            f"{duration(elapsed)}")
        finally:
            self._rich.stop()
            _active = None

    @contextmanager
    def stage(self, name: str) -> Iterator[Progress]:
        """Run planned stage ``name``; its line is printed when the block ends (with what
        stopped it, if an exception did: it propagates)."""
        if self._inert:
            yield self
            return
        self._begin(name)
        position = self._position
        stopped = ""
        try:
            yield self
        except BaseException as exc:  # its line says why, then it propagates
            text = str(exc).strip().splitlines()
            stopped = f"; stopped: {type(exc).__name__}" + (f" ({text[0]})" if text else "")
            raise
        finally:
            self._end(name, position, stopped)

    def switch(self, name: str) -> None:
        """End the current stage, if any, as complete and start planned stage ``name`` (for
        a flow whose stages follow one another in one block); the last one ends with the
        Progress."""
        if self._inert:
            return
        if self._task is not None and self._current is not None:
            self.update(completed=self._get(self._task).total)
            self._end(self._current.name, self._position, "")
        self._begin(name)

    def _begin(self, name: str) -> None:
        if name not in self.stages:
            raise ValueError(f"{self.title}: no planned stage {name!r} "
                             f"(planned: {', '.join(self.stages)})")
        if self._current is not None:
            raise RuntimeError(f"{self.title}: stage {name!r} started inside "
                               f"{self._current.name!r}")
        if self._whole is None:
            raise RuntimeError(f"{self.title}: stage {name!r} outside `with Progress(...)`")
        spec = self.stages[name]
        self._current, self._note = spec, ""
        self._position = f"{self._done + 1}/{len(self.stages)}"
        self._rich.update(self._whole, count=f"stage {self._position}")
        self._task = self._rich.add_task(name, total=spec.total,
                                         count=f"0/{spec.total:g} {spec.unit}")
        self._rich.advance(self._task, 0)

    def _end(self, name: str, position: str, stopped: str) -> None:
        if self._task is None or self._whole is None:
            return
        task = self._get(self._task)
        self._rich.remove_task(self._task)
        self._task, self._current = None, None
        self._done += 1
        self._done_weight += self._weights[name]
        self._rich.update(self._whole, completed=self._done_weight)
        whole = self._get(self._whole)
        eta = 0.0 if self._done == len(self.stages) else whole.time_remaining
        note = f"; {self._note}" if self._note else ""
        unit = self.stages[name].unit
        self._print(f"[{position}] {name}: {task.completed:g}/{task.total:g} {unit} in "
                    f"{duration(task.elapsed)}{note}{stopped}; all {whole.percentage:.0f} % in "
                    f"{duration(whole.elapsed)}, ETA {duration(eta)}")

    # ------------------------------------------------------------------ the stage
    def advance(self, steps: float = 1.0, doing: str | None = None) -> None:
        """``steps`` more of the current stage done; ``doing``: what runs now."""
        self.update(None if self._task is None
                    else self._get(self._task).completed + steps, doing=doing)

    def update(self, completed: float | None = None, total: float | None = None,
               doing: str | None = None) -> None:
        """Set the current stage's steps done, its total (work found to be more or less
        than planned) or what runs now; nothing outside a stage."""
        if self._task is None or self._current is None or self._whole is None:
            return
        task = self._get(self._task)
        if completed is not None and completed != task.completed:
            self._rich.advance(self._task, completed - task.completed)
        if total is not None:
            self._rich.update(self._task, total=total)
        if doing is not None:
            self._rich.update(self._task, description=f"{self._current.name}: {doing}")
        task = self._get(self._task)
        self._rich.update(self._task, count=f"{task.completed:g}/{task.total:g} "
                                            f"{self._current.unit}")
        share = min(task.completed / task.total, 1.0) if task.total else 1.0
        self._rich.update(self._whole, completed=self._done_weight
                          + share * self._weights[self._current.name])

    def finish(self) -> None:
        """The current stage ended before its planned total (an optimizer that converged):
        its total becomes what was done."""
        if self._task is not None:
            self.update(total=self._get(self._task).completed)

    def note(self, text: str) -> None:
        """What the current stage found, put on its line (e.g. the tuned gains)."""
        self._note = text

    def _get(self, task: TaskID) -> Task:
        return next(t for t in self._rich.tasks if t.id == task)

    def _print(self, line: str) -> None:
        if self.live:
            self._rich.console.print(line, markup=False, highlight=False, soft_wrap=True)
        else:
            print(line, file=self.file, flush=True)


# ---------------------------------------------------------------------- for code in a stage
def is_open() -> bool:
    """Whether a :class:`Progress` is open (its lines stand for a library's own)."""
    return _active is not None


def advance(steps: float = 1.0, doing: str | None = None) -> None:
    """:meth:`Progress.advance` of the open Progress (none open: nothing)."""
    if _active is not None:
        _active.advance(steps, doing)


def update(completed: float | None = None, total: float | None = None,
           doing: str | None = None) -> None:
    """:meth:`Progress.update` of the open Progress (none open: nothing)."""
    if _active is not None:
        _active.update(completed, total, doing)


def note(text: str) -> None:
    """:meth:`Progress.note` of the open Progress (none open: nothing)."""
    if _active is not None:
        _active.note(text)


def switch(name: str) -> None:
    """:meth:`Progress.switch` of the open Progress if it planned ``name``, else nothing."""
    if _active is not None and name in _active.stages:
        _active.switch(name)


@contextmanager
def stage(name: str) -> Iterator[None]:
    """:meth:`Progress.stage` of the open Progress if it planned ``name``, else nothing."""
    if _active is None or name not in _active.stages:
        yield
        return
    with _active.stage(name):
        yield
