"""Every file of results/ was written by the code as committed, by the command it names.

For each JSON of results/ (cdpr_ros.provenance.REGISTRY lists them): its provenance names the
command that regenerates it, the code version and the package versions; its top-level keys are
the ones its writer writes today; and its .md is ``markdown(json)`` of the writer's Markdown
function, byte for byte (cdpr_ros.provenance.render). A stale JSON, a hand-edited cell or a
writer changed without regenerating its file fails here; the message names the command.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from cdpr_ros.provenance import KEY, PACKAGES, REGISTRY, entry_for, render

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "results"
FILES = sorted(p.relative_to(RESULTS).as_posix() for p in RESULTS.rglob("*.json"))
LEGACY = {
    "paper_exact_table.json": "needs the authors' models ($CDPR_AUTHORS_MODELS), not shipped",
    "reproduction/ppo_residual.json": "retraining ppo_residual takes hours",
    "reproduction/ppo_track.json": "retraining ppo_track takes hours",
    "reproduction/trpo.json": "retraining trpo takes hours",
}
"""Files written before the provenance record by a command that cannot run here; their schema
and Markdown are still checked. Strict: once regenerated (with provenance) they must leave
this list."""
OTHER_MARKDOWN = {"reliability.md"}
"""Rendered from several JSONs (python -m tools.reliability_report), not markdown(one JSON)."""


def load(relative: str) -> dict[str, Any]:
    data = json.loads((RESULTS / relative).read_text())
    assert isinstance(data, dict), f"results/{relative}: a JSON object expected"
    return data


def schema_problems(relative: str, data: dict[str, Any]) -> list[str]:
    """What is wrong with the top-level keys of ``data`` against its writer's."""
    entry = entry_for(relative)
    keys = entry.keys if KEY in data or relative not in LEGACY else entry.keys - {KEY}
    missing, extra = sorted(keys - data.keys()), sorted(data.keys() - keys)
    if not missing and not extra:
        return []
    return [f"results/{relative}: keys missing {missing}, not written today {extra}: not what "
            f"its writer writes; regenerate with `{entry.command_for(relative)[0]}`"]


def provenance_problems(relative: str, data: dict[str, Any]) -> list[str]:
    entry = entry_for(relative)
    commands = entry.command_for(relative)
    prov = data.get(KEY)
    if not isinstance(prov, dict):
        return [f"results/{relative}: no {KEY!r} record: regenerate with `{commands[0]}`"]
    problems = []
    command = prov.get("command", "")
    if not entry.names(relative, command):
        problems.append(f"results/{relative}: written by `{command}`, not by its command "
                        f"(one of {', '.join(f'`{c}`' for c in commands)})")
    if not isinstance(prov.get("code_version"), str) or not prov["code_version"]:
        problems.append(f"results/{relative}: no code version")
    versions = prov.get("packages", {})
    if not {"python", *PACKAGES} <= versions.keys():
        problems.append(f"results/{relative}: package versions missing: "
                        f"{sorted({'python', *PACKAGES} - versions.keys())}")
    return problems


def markdown_problems(relative: str, data: dict[str, Any], text: str | None) -> list[str]:
    entry = entry_for(relative)
    markdown = entry.markdown_function()
    md = (RESULTS / relative).with_suffix(".md")
    if md.name in OTHER_MARKDOWN:
        return []
    if markdown is None:
        return [f"results/{md.name}: no writer writes it"] if text is not None else []
    if text is None:
        return [f"results/{md.relative_to(RESULTS)}: missing"]
    try:
        expected = render(markdown, data)
    except (KeyError, TypeError, IndexError) as exc:
        return [f"results/{relative}: {entry.markdown}(json) fails ({type(exc).__name__}: "
                f"{exc}): the JSON is not what its writer writes; regenerate with "
                f"`{entry.command_for(relative)[0]}`"]
    if text == expected:
        return []
    pairs = zip(text.splitlines(), expected.splitlines(), strict=False)
    lines = [(i + 1, a, b) for i, (a, b) in enumerate(pairs) if a != b]
    where = (f"line {lines[0][0]}: {lines[0][1]!r}, markdown(json) writes {lines[0][2]!r}"
             if lines else "the line count differs")
    return [f"results/{md.relative_to(RESULTS)} is not markdown(json) ({where}); regenerate "
            f"with `{entry.command_for(relative)[0]}`"]


def md_text(relative: str) -> str | None:
    md = (RESULTS / relative).with_suffix(".md")
    return md.read_text() if md.is_file() else None


def legacy(relative: str) -> Any:
    if relative in LEGACY:
        return pytest.param(relative, marks=pytest.mark.xfail(strict=True,
                                                               reason=LEGACY[relative]))
    return relative


def test_every_results_file_is_registered():
    unlisted = []
    for relative in FILES:
        try:
            entry_for(relative)
        except KeyError as exc:
            unlisted.append(str(exc))
    assert not unlisted, unlisted
    assert all(any(e.matches(f) for f in FILES) for e in REGISTRY), \
        [e.path for e in REGISTRY if not any(e.matches(f) for f in FILES)]
    orphans = [p.name for p in RESULTS.rglob("*.md")
               if p.name not in OTHER_MARKDOWN and not p.with_suffix(".json").is_file()]
    assert not orphans, f"results/: Markdown with no JSON to write it from: {orphans}"


@pytest.mark.parametrize("relative", [legacy(f) for f in FILES])
def test_provenance_names_its_command(relative):
    problems = provenance_problems(relative, load(relative))
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("relative", FILES)
def test_keys_are_what_the_writer_writes(relative):
    problems = schema_problems(relative, load(relative))
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("relative", FILES)
def test_markdown_is_the_json_rendered(relative):
    problems = markdown_problems(relative, load(relative), md_text(relative))
    assert not problems, "\n".join(problems)


def test_sweep_plot_carries_the_record_of_its_json():
    from PIL import Image

    with Image.open(RESULTS / "dt_sweep.png") as image:
        text = getattr(image, "text", {})
    assert "Description" in text, "results/dt_sweep.png: no provenance; `cdpr-eval all`"
    assert json.loads(text["Description"]) == load("dt_sweep.json")[KEY], \
        "results/dt_sweep.png and dt_sweep.json are not from the same run"


def test_planted_drift_is_caught():
    """The checks above on files that pass, each with one drift planted: a hand-edited cell, a
    JSON from an older writer (today's loop.md reads ``repeat``; once, loop.json had none), a
    key no writer writes, another command."""
    relative = "servo_bus_timing.json"
    data, text = load(relative), md_text(relative)
    assert text is not None
    assert not (schema_problems(relative, data) + provenance_problems(relative, data)
                + markdown_problems(relative, data, text))
    edited = text.replace("| 1280 |", "| 1281 |", 1)
    assert edited != text and markdown_problems(relative, data, edited)
    assert schema_problems(relative, {**data, "note": "by hand"})
    assert provenance_problems(relative, {**data, KEY: {**data[KEY], "command": "vim"}})
    assert provenance_problems(relative, {k: v for k, v in data.items() if k != KEY})
    stale_loop = {KEY: data[KEY], "machine": {"cpu": "x", "cores": 2}, "duration_s": 8.0,
                  "rates": [{"rate_hz": 100.0,
                             "bare": {"p50_ms": 1.0, "p99_ms": 2.0, "achieved_rate_hz": 99.0,
                                      "states_without_command": 0, "sent": 800},
                             "product": {"pid/timer/events": {
                                 "p50_ms": 1.0, "p99_ms": 2.0, "state_arrival_p50_ms": 0.5,
                                 "state_arrival_p99_ms": 1.0, "achieved_rate_hz": 99.0,
                                 "states_without_command": 0, "states": 800}}}]}
    assert schema_problems("loop.json", stale_loop)  # no "repeat"
    assert markdown_problems("loop.json", stale_loop, "")  # no over_bare_p50: KeyError
