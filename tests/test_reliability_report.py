"""results/reliability.md is written by ``python -m tools.reliability_report`` from the JSON the
reliability tests write (issue #23): the page equals the render of the shipped JSONs byte for
byte, each figure names a test that exists, and a figure the page needs but the JSON lacks is an
error naming it."""

from __future__ import annotations

import ast
import copy
import json
from pathlib import Path

import _figures
import pytest

from tools import reliability_report as report

ROOT = report.ROOT


def shipped() -> tuple[dict, dict, dict]:
    return tuple(json.loads(p.read_text()) for p in (report.FIGURES, report.SOAK,  # type: ignore
                                                     report.NORMAL))


def test_the_page_is_the_render_of_the_json() -> None:
    assert report.REPORT.read_text() == report.render(*shipped()), (
        "results/reliability.md: run python -m tools.reliability_report")


def test_each_figure_names_a_test_that_exists() -> None:
    figures, _, _ = shipped()
    assert figures["figures"], "no figures"
    for entry in list(figures["figures"]) + [{"test": t} for t in figures["tests"]]:
        file, _, name = entry["test"].partition("::")
        assert file in report.TEST_FILES, entry
        tree = ast.parse((ROOT / file).read_text())
        defined = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
        assert name.split("[")[0] in defined, entry
    for f in figures["figures"]:
        assert f["test"] in figures["tests"], f  # its outcome is in the same JSON


def test_a_changed_figure_changes_the_page() -> None:
    figures, soak, normal = shipped()
    planted = copy.deepcopy(figures)
    entry = next(f for f in planted["figures"] if f["name"] == "hold_after_last_command")
    entry["value"] = 0.999
    page = report.render(planted, soak, normal)
    assert page != report.REPORT.read_text() and "0.999 s after the last command" in page


def test_a_missing_figure_is_an_error_naming_it() -> None:
    figures, soak, normal = shipped()
    planted = copy.deepcopy(figures)
    planted["figures"] = [f for f in planted["figures"] if f["name"] != "failover_after_kill"]
    with pytest.raises(report.ReportError, match="failover_after_kill.*test_failover_graph"):
        report.render(planted, soak, normal)


def test_a_test_that_did_not_pass_is_named(tmp_path: Path) -> None:
    figures, soak, normal = shipped()
    planted = copy.deepcopy(figures)
    test = next(t for t in planted["tests"] if t.startswith("tests/test_arbiter.py::"))
    planted["tests"][test]["outcome"] = "failed"
    assert f"not passed: `::{test.split('::')[1]}`" in report.render(planted, soak, normal)


def test_figures_are_kept_only_when_asked(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(_figures, "_figures", [])
    monkeypatch.setattr(_figures, "_outcomes", {})
    monkeypatch.delenv(_figures.ENV, raising=False)
    monkeypatch.delenv("PYTEST_XDIST_WORKER", raising=False)  # make test's workers: one here
    _figures.record("x", 1.0, "s")
    assert _figures._figures == [] and _figures.write([]) is None
    out = tmp_path / "figures.json"
    out.write_text(json.dumps({"tests": {"tests/old.py::test_kept": {"outcome": "passed"}},
                               "figures": [{"test": "tests/old.py::test_kept", "name": "y",
                                            "value": 2, "unit": "", "bound": None}]}))
    monkeypatch.setenv(_figures.ENV, str(out))
    _figures.record("x", 1.25, "s", "<= 2")
    me = _figures.current_test()
    _figures.outcome(me, "call", "passed")
    assert _figures.write(["tests/x.py"]) == out
    data = json.loads(out.read_text())
    assert data["tests"][me]["outcome"] == "passed" and "tests/old.py::test_kept" in data["tests"]
    assert {"test": me, "name": "x", "value": 1.25, "unit": "s", "bound": "<= 2"} in \
        data["figures"]
    assert "python -m pytest tests/x.py" in data["tests"][me]["command"]
