"""Figures the reliability tests measure, kept for results/reliability.md (issue #23).

A test calls :func:`record` with what it measured; nothing happens unless the run was asked to
keep them (``CDPR_FIGURES_OUT=results/reliability.json``). Then tests/conftest.py's hooks note
each test's outcome (:func:`outcome`) and at the end of the session merge this run into that
JSON (:func:`write`): the tests that ran replace their old entries, the others stay.
``python -m tools.reliability_report`` writes results/reliability.md from it.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from cdpr_ros import provenance

ENV = "CDPR_FIGURES_OUT"
ROOT = Path(__file__).resolve().parents[1]
_figures: list[dict[str, Any]] = []
_outcomes: dict[str, str] = {}


def enabled() -> bool:
    if not os.environ.get(ENV):
        return False
    if os.environ.get("PYTEST_XDIST_WORKER"):
        raise RuntimeError(f"{ENV}: run the tests in one process (no pytest -n)")
    return True


def current_test() -> str:
    """The running test's node id (``tests/test_x.py::test_y[param]``)."""
    current = os.environ.get("PYTEST_CURRENT_TEST")
    if not current:
        raise RuntimeError("record() called outside a running pytest test")
    return current.rsplit(" (", 1)[0]


def record(name: str, value: float | int | str, unit: str = "", bound: str | None = None) -> None:
    """Keep figure ``name`` (``value`` in ``unit``; ``bound``: what the test asserts of it)."""
    if not enabled():
        return
    if isinstance(value, float):
        value = round(value, 6)
    _figures.append({"test": current_test(), "name": name, "value": value, "unit": unit,
                     "bound": bound})


def outcome(nodeid: str, when: str, result: str) -> None:
    """Note a test's outcome from its reports (a failed setup or call is a failure)."""
    if not enabled():
        return
    if result != "passed":
        _outcomes[nodeid] = "failed" if result == "failed" else result
    elif when == "call":
        _outcomes.setdefault(nodeid, "passed")


def write(argv: list[str] | None = None) -> Path | None:
    """Merge this session's outcomes and figures into the JSON named by CDPR_FIGURES_OUT."""
    if not enabled() or not _outcomes:
        return None
    args = sys.argv[1:] if argv is None else argv
    if any(a == "-n" or a.startswith(("-n", "--numprocesses")) for a in args):
        raise RuntimeError(f"{ENV}: run the tests in one process (no pytest -n)")
    path = Path(os.environ[ENV])
    old = json.loads(path.read_text()) if path.is_file() else {"tests": {}, "figures": []}
    command = f"{ENV}={os.environ[ENV]} " + provenance.command_line("python -m pytest", args)
    run = {"command": command, "date": time.strftime("%Y-%m-%d"),
           "code_version": provenance.code_version()}
    tests = {k: v for k, v in old["tests"].items() if k not in _outcomes}
    tests.update({k: dict(run, outcome=v) for k, v in _outcomes.items()})
    figures = [f for f in old["figures"] if f["test"] not in _outcomes] + _figures
    out = {"what": "figures of the reliability tests, for results/reliability.md",
           "tests": dict(sorted(tests.items())),
           "figures": sorted(figures, key=lambda f: (f["test"], f["name"]))}
    path.write_text(json.dumps(provenance.stamp(out, command), indent=1, ensure_ascii=False)
                    + "\n")
    return path
