"""The README's result tables say what the results files say: every number in them is the
file's value, rounded as printed, for that controller and trajectory (so prose tables cannot
drift from the files that `cdpr-eval` regenerates)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()


def table_after(marker: str) -> list[list[str]]:
    """The cells of the first Markdown table after ``marker`` (header and rule left out)."""
    start = README.index(marker)
    lines = README[start:].splitlines()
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
        assert names, f"README row without a controller name: {row}"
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


def test_table_1_in_the_fine_plant():
    values = {(r["controller"], r["trajectory"]): r["rms_m"] for r in rows_of("paper_table.json")}
    rows = table_after("**Table 1 in the fine plant**")
    assert "model_based" in {n for row in rows for n in controller_names(row[0])}
    assert check(rows, values, ["circle", "spiral1", "spiral2"]) == 33


def test_table_1_in_the_paper_plant():
    values = {}
    for r in rows_of("paper_exact_table.json"):
        column = r["trajectory"] if r["spiral_points"] is None else (
            f"{r['trajectory']}/{r['spiral_points']}")
        values[(r["controller"], column)] = r["rms_m"]
    rows = table_after("**Table 1 in the paper's plant**")
    columns = ["circle", "spiral1/60", "spiral2/60", "spiral1/120", "spiral2/120"]
    assert check(rows, values, columns) >= 45


def test_timed_tracking_table():
    values = {(r["controller"], r["trajectory"]): r["rms_m"]
              for r in rows_of("tracking_table.json")}
    rows = table_after("**Timed tracking**")
    model_based = [row for row in rows if controller_names(row[0]) == ["model_based"]]
    assert len(model_based) == 1 and check(model_based, values,
                                           ["circle", "spiral1", "spiral2"]) == 3
    assert check(rows, values, ["circle", "spiral1", "spiral2"]) >= 18


@pytest.mark.parametrize("marker", ["**Table 1 in the fine plant**",
                                    "**Table 1 in the paper's plant**", "**Timed tracking**"])
def test_each_result_table_names_its_plant(marker):
    heading = README[README.index(marker):].split("\n\n", 1)[0]
    assert "plant" in heading, heading


def test_physical_limit_table():
    """Cells ``circle / spiral 1 / spiral 2`` per controller, one row per plant and condition."""
    values = {(r["plant"], r["condition"], r["controller"], r["trajectory"]): r["rms_m"]
              for r in rows_of("physical_limit.json")}
    marker = "**The physical-limit row**"
    start = README.index(marker)
    lines = README[start:].splitlines()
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


def test_table_1_in_the_paper_plant_retuned_rows_and_bold():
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
GROUP = re.compile(rf"(?<![\w.=≤≥<>~+−-])((?:{NUMBER})(?:\s*(?:–|/|,|and|against|or)\s*"
                   rf"{NUMBER})*)\s*(mm|m)\b(?!/s|\s*sensor|\s*of\s*(?:sensor|latency))")
NOT_RESULTS = {  # stated lengths that are not measurements, by the words around them
    "at most 17.3 mm": "a reached waypoint's largest error, sqrt(3) x 1 cm: arithmetic",
    "0.5 mm per metric": "the reproduction check's tolerance, a setting",
}
BOUND_MARKS = ("≤", "≥", "<", ">", "~")  # a target or a bound, not a result


def values_in(data: object, out: set[float]) -> set[float]:
    """Every float stored under a key ending in ``_m`` (metres) anywhere in ``data``."""
    if isinstance(data, dict):
        for key, value in data.items():
            if isinstance(value, float | int) and not isinstance(value, bool) and \
                    str(key).endswith("_m"):
                out.add(float(value))
            else:
                values_in(value, out)
    elif isinstance(data, list):
        for item in data:
            values_in(item, out)
    return out


def results_paragraphs() -> list[tuple[str, list[str]]]:
    """The Results section's prose paragraphs (tables left out) with the results files each
    cites (or, citing none, the last one cited before it)."""
    section = README[README.index("## Results"):README.index("## Recording and replaying")]
    cited: list[str] = []
    found = []
    for paragraph in section.split("\n\n"):
        if paragraph.lstrip().startswith(("|", "!", "#")):
            continue
        names = re.findall(r"results/([a-z_]+)\.", paragraph)
        if names:
            cited = [n for n in names if (REPO / "results" / f"{n}.json").is_file()]
        found.append((" ".join(paragraph.split()), list(cited)))
    return found


def test_every_number_in_the_results_prose_is_in_the_files_it_cites():
    """Each length the Results prose states (``X mm``, ``X–Y mm``, ``X / Y / Z mm``,
    ``X against Y mm``, in m too) is a value of a results JSON that paragraph cites, rounded as
    printed: prose cannot drift from the files either."""
    checked, wrong = 0, []
    for paragraph, cited in results_paragraphs():
        text = re.sub(r"`[^`]*`", "``", paragraph)  # code spans: names and commands
        values = set()
        for name in cited:
            values_in(json.loads((REPO / "results" / f"{name}.json").read_text()), values)
        for match in GROUP.finditer(text):
            around = text[max(0, match.start() - 12):match.end() + 12]
            if text[:match.start()].rstrip().endswith(BOUND_MARKS) or any(
                    phrase in around for phrase in NOT_RESULTS):
                continue
            scale = 1000.0 if match.group(2) == "mm" else 1.0
            for number in re.findall(NUMBER, match.group(1)):
                checked += 1
                if not any(printed(v * scale / 1000.0, number) == number for v in values):
                    wrong.append(f"{number} {match.group(2)} (cites {cited}): "
                                 f"...{text[max(0, match.start() - 60):match.end() + 10]}...")
    assert not wrong, "\n".join(wrong)
    assert checked >= 100


@pytest.mark.parametrize("name", ["bench.md", "loop.md", "loop_100hz.md", "training_speed.md",
                                  "recorder.md"])
def test_speed_tables_are_the_bench_files(name):
    """The README's speed tables are the `make bench` files' (results/bench.md, loop.md,
    training_speed.md, recorder.md), table by table and row for row (`make bench` rewrites them;
    their numbers change with the machine and the run; tools/speed_readme.py copies them)."""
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
        assert "\n" + "\n".join(rows) + "\n" in README, (
            f"README's table differs from results/{name}'s (first row {rows[2]!r}): rerun "
            "`make bench` and tools/speed_readme.py")
