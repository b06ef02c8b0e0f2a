"""The result numbers in README.md and docs/ are the results files': the tables in
docs/results.md cell for cell, and every number of the prose on the row it names.

A prose number names its row in an HTML comment right after it (invisible on the page):

    0.54<!-- tracking_table.json controller=ppo_residual trajectory=circle rms_m --> mm
    1.7–8.9<!-- dt_sweep.json plant=fine protocol=waypoint controller=model_based rms_m --> mm

that is: the file (under results/; ``a.json|b.json`` for several), ``key=value`` filters on its
rows (``a|b`` any of, ``lo..hi`` a numeric range, ``none`` null; a file without ``rows`` is one
row), the field (``a.b`` for a nested one) and, where the text does not print one, the unit. The
unit printed after the number (or its group: ``X / Y / Z mm``, ``X against Y mm``) scales the
field (``_m`` to mm, cm or m, ``_s`` to s or min, ``_share`` to %; no unit: a count). The number
must be what every selected row prints, rounded as printed; a range ``X–Y`` their minimum and
maximum. Every other number in the prose of README.md and docs/results.md fails, unless it is a
setting or a name of NOT_RESULTS (periods, conditions, counts of points, targets and bounds).
"""

from __future__ import annotations

import json
import re
import shlex
from functools import cache
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
RESULTS_PAGE = REPO / "docs" / "results.md"
SPEED_PAGE = REPO / "docs" / "speed.md"
PROSE_PAGES = [REPO / "README.md", RESULTS_PAGE]  # every number of their prose is checked
REF_PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]  # every reference
DOC = RESULTS_PAGE.read_text()


def table_after(marker: str) -> list[list[str]]:
    """The cells of the first Markdown table after ``marker`` (header and rule left out)."""
    start = DOC.index(marker)
    lines = DOC[start:].splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("|"))
    rows = []
    for line in lines[first + 2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def controller_names(cell: str) -> list[str]:
    """``\\`trpo\\`, \\`ppo\\``` -> [trpo, ppo]; the authors' rows by their results name."""
    if cell.startswith("authors' TRPO"):
        return ["authors_trpo"]
    if cell.startswith("authors' PPO"):
        return ["authors_ppo"]
    return re.findall(r"`([a-z_0-9]+)`", cell)


def mm(cell: str) -> tuple[float, float] | None:
    """A printed value (or range) in mm as (low, high), None for '–' or words."""
    cell = cell.strip("*")
    numbers = re.findall(r"\d+(?:\.\d+)?", cell)
    if not numbers or not re.fullmatch(r"[\d.]+(?:–[\d.]+)?", cell):
        return None
    return float(numbers[0]), float(numbers[-1])


def printed(value_m: float, text: str) -> str:
    decimals = len(text.split(".")[1]) if "." in text else 0
    return f"{value_m * 1000:.{decimals}f}"


def check(rows: list[list[str]], values: dict[tuple[str, str], float],
          columns: list[str]) -> int:
    """Every numeric cell equals the file's values (a range: their min and max); returns the
    number of cells checked."""
    checked = 0
    for row in rows:
        names = controller_names(row[0])
        assert names, f"docs/results.md row without a controller name: {row}"
        for cell, column in zip(row[1:], columns, strict=True):
            shown = mm(cell)
            if shown is None:
                continue
            found = [values[(n, column)] for n in names if (n, column) in values]
            assert len(found) == len(names), f"{names} {column}: not in the results file"
            text = cell.strip("*")
            low, high = (text.split("–") + [text])[:2] if "–" in text else (text, text)
            assert printed(min(found), low) == low, (names, column, min(found), cell)
            assert printed(max(found), high) == high, (names, column, max(found), cell)
            checked += 1
    return checked


def rows_of(name: str) -> list[dict]:
    return json.loads((REPO / "results" / name).read_text())["rows"]


def test_table_1_in_the_fine_plant() -> None:
    values = {(r["controller"], r["trajectory"]): r["rms_m"] for r in rows_of("paper_table.json")}
    rows = table_after("**Table 1 in the fine plant**")
    assert "model_based" in {n for row in rows for n in controller_names(row[0])}
    assert check(rows, values, ["circle", "spiral1", "spiral2"]) == 33


def test_table_1_in_the_paper_plant() -> None:
    values = {}
    for r in rows_of("paper_exact_table.json"):
        column = r["trajectory"] if r["spiral_points"] is None else (
            f"{r['trajectory']}/{r['spiral_points']}")
        values[(r["controller"], column)] = r["rms_m"]
    rows = table_after("**Table 1 in the paper's plant**")
    columns = ["circle", "spiral1/60", "spiral2/60", "spiral1/120", "spiral2/120"]
    assert check(rows, values, columns) >= 45


def test_timed_tracking_table() -> None:
    values = {(r["controller"], r["trajectory"]): r["rms_m"]
              for r in rows_of("tracking_table.json")}
    rows = table_after("**Timed tracking**")
    model_based = [row for row in rows if controller_names(row[0]) == ["model_based"]]
    assert len(model_based) == 1 and check(model_based, values,
                                           ["circle", "spiral1", "spiral2"]) == 3
    assert check(rows, values, ["circle", "spiral1", "spiral2"]) >= 18


def test_shipped_policies_table_is_the_manifest() -> None:
    """Steps (M) and wall time (min) of each shipped policy are policies/manifest.json's, and
    the bound the heading states (each in <= N min wall) holds."""
    manifest = json.loads((REPO / "policies" / "manifest.json").read_text())["policies"]
    rows = table_after("Shipped policies")
    assert sorted(controller_names(row[0])[0] for row in rows) == sorted(manifest)
    for row in rows:
        entry = manifest[controller_names(row[0])[0]]
        steps, wall = row[4].removesuffix(" M"), row[5].removesuffix(" min")
        assert shown(entry["steps"] / 1e6, steps) == steps, (row[0], entry["steps"], row[4])
        assert shown(entry["wall_time_s"] / 60, wall) == wall, (row[0], entry["wall_time_s"])
    bound = re.search(r"each in ≤ (\d+) min\s+wall", DOC)
    assert bound and max(e["wall_time_s"] for e in manifest.values()) <= 60 * int(bound[1])


@pytest.mark.parametrize("marker", ["**Table 1 in the fine plant**",
                                    "**Table 1 in the paper's plant**", "**Timed tracking**"])
def test_each_result_table_names_its_plant(marker: str) -> None:
    heading = DOC[DOC.index(marker):].split("\n\n", 1)[0]
    assert "plant" in heading, heading


def test_physical_limit_table() -> None:
    """Cells ``circle / spiral 1 / spiral 2`` per controller, one row per plant and condition."""
    values = {(r["plant"], r["condition"], r["controller"], r["trajectory"]): r["rms_m"]
              for r in rows_of("physical_limit.json")}
    marker = "**The physical-limit row**"
    start = DOC.index(marker)
    lines = DOC[start:].splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("|"))
    header = [c.strip().strip("`") for c in lines[first].strip("|").split("|")]
    checked = 0
    for line in lines[first + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        plant, condition = (x.strip() for x in cells[0].split(",", 1))
        for controller, cell in zip(header[1:], cells[1:], strict=True):
            for trajectory, text in zip(("circle", "spiral1", "spiral2"), cell.split(" / "),
                                        strict=True):
                value = values[(plant, condition, controller, trajectory)]
                assert printed(value, text) == text, (plant, condition, controller, trajectory)
                checked += 1
    assert checked == 72


def test_table_1_in_the_paper_plant_retuned_rows_and_bold() -> None:
    """The paper-plant table has the rows re-tuned for that plant (pid_retuned,
    model_based_retuned), labelled so, with the file's values; a cell is bold exactly when its
    value is at or below the authors' TRPO in the same column (none in the 60-point columns,
    where their TRPO has no value)."""
    values = {}
    for r in rows_of("paper_exact_table.json"):
        column = r["trajectory"] if r["spiral_points"] is None else (
            f"{r['trajectory']}/{r['spiral_points']}")
        values[(r["controller"], column)] = r["rms_m"]
    columns = ["circle", "spiral1/60", "spiral2/60", "spiral1/120", "spiral2/120"]
    rows = table_after("**Table 1 in the paper's plant**")
    retuned = [row for row in rows if controller_names(row[0])[0].endswith("_retuned")]
    assert [controller_names(row[0]) for row in retuned] == [["pid_retuned"],
                                                             ["model_based_retuned"]]
    assert all("re-tuned for this plant" in row[0] for row in retuned)
    assert check(retuned, values, columns) == 10
    bold = 0
    for row in rows:
        (name,) = controller_names(row[0])
        if name.startswith("authors_"):
            continue
        for cell, column in zip(row[1:], columns, strict=True):
            best = values.get(("authors_trpo", column))
            expected = best is not None and (name, column) in values and (
                values[(name, column)] <= best)
            assert cell.startswith("**") == expected, (name, column, cell)
            bold += expected
    assert bold >= 10


# ------------------------------------------------------------------------ prose numbers
NUMBER = r"\d+(?:\.\d+)?"
# A number or range with its reference; not part of a word, a name or a compound adjective.
REF = re.compile(rf"(?<![\w.#+−-])(?P<low>{NUMBER})(?:–(?P<high>{NUMBER}))?<!--(?P<ref>.*?)-->")
BARE = re.compile(rf"(?<![\w.#+−-]){NUMBER}(?![\d]|-\w)")
UNIT_AFTER = re.compile(rf"(?:\s*(?:/|–|,|and|against|or|to)\s*{NUMBER}(?:<!--.*?-->)?)*"
                        rf"\s*(mm|cm|m|s|min|%)(?![\w/²])")
SCALES = {"_m": {"mm": 1e3, "cm": 1e2, "m": 1.0}, "_s": {"s": 1.0, "min": 1 / 60},
          "_share": {"%": 100.0}, "": {"": 1.0}}
NOT_RESULTS = {  # settings, names and bounds, not measurements: (pattern, why)
    r"Table 1|[Ss]piral [12]|ROS 2|Python 3\.11|x = 1 m": "names, a version, a coordinate",
    r"\b0\.(?:02|05|1|2|3|5)(?:\s*(?:and|to|,)\s*0\.(?:02|05|1|2|3|5))* s\b|1/60 s":
        "control periods Δt: the rows' keys (dt), settings",
    r"[±+−-]20 %": "the ±20 % mass-error conditions (row keys)",
    r"\b1 mm (?=sensor|position)|0\.2 N|U\(0, 30 ms\)|at 10 ms|at 20 ms|~10 ms":
        "noise and latency conditions (settings)",
    r"\d+ Hz|once in 10 s|in 30 s|2 s smooth|1 ms\b|3\.2 s per waypoint|32 steps":
        "control rates, reference timing, sub-steps and budgets (settings)",
    r"\b(?:60|120|600)\b(?= points| for TRPO|\)|\s*\(for TRPO\))|of 120\b|\(60\)|\(120\)":
        "the spirals' point counts (settings)",
    r"1 cm (?:termination )?tolerance|0–15 N|\+10000": "the paper's task: tolerance, limits, "
        "reward",
    r"below 1 cm": "a bound, in words",
    r"at most 17\.3 mm": "a reached waypoint's largest error, sqrt(3) x 1 cm: arithmetic",
    r"[≤≥<>]\s*" + NUMBER: "a target or a bound, not a result",
}


@cache
def results_file(name: str) -> Any:
    path = REPO / "results" / name
    assert path.is_file(), f"no results/{name}"
    return json.loads(path.read_text())


def field_of(row: dict, field: str) -> Any:
    for part in field.split("."):
        assert isinstance(row, dict) and part in row, f"no field {field!r}"
        row = row[part]
    return row


def matches(value: Any, wanted: str) -> bool:
    for alternative in wanted.split("|"):
        if alternative == "none":
            if value is None:
                return True
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            low, _, high = alternative.partition("..")
            if float(low) <= value <= float(high or low):
                return True
        elif str(value) == alternative:
            return True
    return False


def referenced_values(ref: str) -> tuple[list[float], str, str | None]:
    """The values of the rows ``ref`` selects (``a; b``: both selections), its field and its
    unit (None: as printed)."""
    parts = [selection(part) for part in ref.split(";")]
    fields = {field for _, field, _ in parts}
    assert len(fields) == 1, f"one field per reference: {ref!r}"
    return [v for values, _, _ in parts for v in values], parts[0][1], parts[-1][2]


def selection(ref: str) -> tuple[list[float], str, str | None]:
    words = shlex.split(ref)
    assert words and words[0].endswith(".json"), f"reference without a results file: {ref!r}"
    rows: list[dict] = []
    for name in words[0].split("|"):
        data = results_file(name)
        rows += data["rows"] if isinstance(data, dict) and "rows" in data else [data]
    filters = [w.split("=", 1) for w in words[1:] if "=" in w]
    rest = [w for w in words[1:] if "=" not in w]
    assert 1 <= len(rest) <= 2, f"reference needs one field (and an optional unit): {ref!r}"
    for key, _ in filters:
        assert any(key in row for row in rows), f"{words[0]} has no key {key!r}: {ref!r}"
    selected = [row for row in rows
                if all(key in row and matches(row[key], wanted) for key, wanted in filters)]
    assert selected, f"selects no row: {ref!r}"
    return [float(field_of(row, rest[0])) for row in selected], rest[0], (
        rest[1] if len(rest) == 2 else None)


def scale_for(field: str, unit: str) -> float:
    suffix = next((s for s in ("_share", "_m", "_s") if field.endswith(s)), "")
    assert unit in SCALES[suffix], f"{field} is not printed in {unit or 'no unit'!r}"
    return SCALES[suffix][unit]


def shown(value: float, text: str) -> str:
    decimals = len(text.split(".")[1]) if "." in text else 0
    return f"{value:.{decimals}f}"


def reference_errors(text: str) -> tuple[int, list[str]]:
    """The number of referenced numbers in ``text`` and what is wrong with them."""
    checked, wrong = 0, []
    for match in REF.finditer(text):
        ref, low, high = match["ref"].strip(), match["low"], match["high"]
        where = " ".join(text[max(0, match.start() - 60):match.start()].split())
        try:
            values, field, unit = referenced_values(ref)
            if unit is None:
                after = UNIT_AFTER.match(text, match.end())
                unit = after.group(1) if after else ""
            values = [v * scale_for(field, unit) for v in values]
        except AssertionError as error:
            wrong.append(f"...{where} {match[0]}: {error}")
            continue
        expected = (shown(min(values), low), shown(max(values), high)) if high else (
            sorted({shown(v, low) for v in values}))
        if (expected != (low, high)) if high else (expected != [low]):
            printed_as = "–".join(expected) if high else " / ".join(expected)
            wrong.append(f"...{where} {low}{'–' + high if high else ''} {unit}: the row says "
                         f"{printed_as} ({ref})")
        checked += 1
    return checked, wrong


def prose(page: Path) -> list[str]:
    """A page's paragraphs of prose: tables, headings, images and code blocks left out."""
    found = []
    for paragraph in page.read_text().split("\n\n"):
        lines = [line for line in paragraph.splitlines() if not line.startswith("    ")]
        text = "\n".join(lines).strip()
        if text and not text.startswith(("|", "!", "#")):
            found.append(text)
    return found


def unreferenced(paragraph: str) -> list[str]:
    """The numbers of ``paragraph`` that name no row and are no setting or name."""
    text = re.sub(r"`[^`]*`", "``", " ".join(paragraph.split()))  # code spans: names, commands
    text = REF.sub("#", text)
    assert "<!--" not in text, f"a comment not right after a number: {paragraph[:80]}..."
    for pattern in NOT_RESULTS:
        text = re.sub(pattern, "#", text)
    return [" ".join(text[max(0, m.start() - 50):m.end() + 10].split())
            for m in BARE.finditer(text)]


def test_every_prose_number_is_the_row_it_names() -> None:
    """Each referenced number in README.md and docs/ is its row's value, rounded as printed."""
    checked, wrong = 0, []
    for page in REF_PAGES:
        count, errors = reference_errors(page.read_text())
        checked += count
        wrong += [f"{page.relative_to(REPO)}: {e}" for e in errors]
    assert not wrong, "\n".join(wrong)
    assert checked >= 150


@pytest.mark.parametrize("page", PROSE_PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_every_result_number_in_the_prose_names_its_row(page: Path) -> None:
    """No number of the prose is a result without a reference: lengths, seconds, percentages
    and counts alike (the settings and names in NOT_RESULTS aside)."""
    bare = [number for paragraph in prose(page) for number in unreferenced(paragraph)]
    assert not bare, "numbers that name no row (add <!-- file keys field -->):\n" + "\n".join(
        bare)


@pytest.mark.parametrize("name", ["bench.md", "loop.md", "loop_100hz.md", "training_speed.md",
                                  "recorder.md"])
def test_speed_tables_are_the_bench_files(name: str) -> None:
    """The Speed page's tables are the `make bench` files' (results/bench.md, loop.md,
    training_speed.md, recorder.md), table by table and row for row (`make bench` rewrites them;
    their numbers change with the machine and the run; tools/speed_readme.py copies them)."""
    speed = SPEED_PAGE.read_text()
    text = (REPO / "results" / name).read_text()
    tables: list[list[str]] = [[]]
    for line in text.splitlines():
        if line.startswith("|"):
            tables[-1].append(line)
        elif tables[-1]:
            tables.append([])
    tables = [t for t in tables if t]
    assert tables and all(len(t) > 2 for t in tables), name
    for rows in tables:
        assert "\n" + "\n".join(rows) + "\n" in speed, (
            f"docs/speed.md's table differs from results/{name}'s (first row {rows[2]!r}): "
            "rerun `make bench` and tools/speed_readme.py")
