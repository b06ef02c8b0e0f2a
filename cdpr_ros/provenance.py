"""Where a results file came from, and which command writes each file of ``results/``.

Every JSON of ``results/`` carries, under :data:`KEY`, the command line that regenerates it
(as a user types it: ``cdpr-eval all``, ``python -m bench.loop``), the code version
(``git describe --always --dirty``, ``unknown`` outside a git checkout) and the versions of
the packages that matter (:data:`PACKAGES`). Its ``.md`` is ``markdown(json)`` of the
writer's Markdown function followed by a line naming the command (:func:`render`), written
by :func:`write_results` from the JSON as a reader loads it, so the two cannot part.

:data:`REGISTRY` lists every file: its command, its Markdown function and the top-level keys
its writer writes; ``tests/test_results_files.py`` holds the shipped files to it.
"""

from __future__ import annotations

import fnmatch
import importlib
import json
import platform
import shlex
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

KEY = "provenance"
REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("numpy", "scipy", "torch", "stable-baselines3", "sb3-contrib", "gymnasium",
            "numba", "rosbags", "ros-jazzy-rclpy", "onnxruntime", "matplotlib")
"""Distributions whose versions a results file records (``ros-jazzy-rclpy``: the rclpy wheel)."""

Markdown = Callable[[dict[str, Any]], str]
_COMMANDS: list[str] = []


def code_version(root: Path = REPO) -> str:
    """``git describe --always --dirty`` of ``root``'s checkout, or ``unknown`` (no git, or
    ``root`` is not the top of a checkout: an installed package)."""
    if not (root / ".git").exists():
        return "unknown"
    try:
        out = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty"],
                             capture_output=True, text=True, timeout=30, check=True)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def package_versions(names: tuple[str, ...] = PACKAGES) -> dict[str, str | None]:
    """Installed version of each distribution (None: not installed), and Python's."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def command_line(prog: str, argv: list[str] | tuple[str, ...]) -> str:
    """``prog`` and its arguments as a user types them (shell-quoted where needed)."""
    return " ".join([prog, shlex.join(argv)]) if argv else prog


def process_command() -> str:
    """This process's command line as typed: ``python -m <module> ...`` when run with ``-m``,
    a console script by its name, ``python <script> ...`` otherwise."""
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    args = sys.argv[1:]
    if spec is not None and spec.name:
        module = spec.name.removesuffix(".__main__")
        return command_line(f"python -m {module}", args)
    script = Path(sys.argv[0]) if sys.argv and sys.argv[0] else Path("python")
    if script.suffix == ".py":
        try:
            shown = script.resolve().relative_to(Path.cwd()).as_posix()
        except ValueError:
            shown = str(script)
        return command_line(f"python {shown}", args)
    return command_line(script.name, args)


@contextmanager
def invoked_as(command: str) -> Iterator[None]:
    """Within: :func:`current_command` is ``command`` (a CLI's ``main`` sets its own)."""
    _COMMANDS.append(command)
    try:
        yield
    finally:
        _COMMANDS.pop()


def current_command() -> str:
    """The innermost :func:`invoked_as` command, else :func:`process_command`."""
    return _COMMANDS[-1] if _COMMANDS else process_command()


def record(command: str | None = None) -> dict[str, Any]:
    """The provenance record: command (default :func:`current_command`), code version,
    package versions."""
    return {"command": command or current_command(), "code_version": code_version(),
            "packages": package_versions()}


def stamp(data: dict[str, Any], command: str | None = None) -> dict[str, Any]:
    """``data`` with its provenance record first (under :data:`KEY`, replacing any)."""
    return {KEY: record(command), **{k: v for k, v in data.items() if k != KEY}}


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serializable: {type(value)}")


def footer(data: dict[str, Any]) -> str:
    """The ``.md``'s last line: the command and code version of ``data``'s provenance ("" when
    it has none)."""
    prov = data.get(KEY)
    if not prov:
        return ""
    return (f"\n_Written by `{prov['command']}` (code {prov['code_version']}); the package "
            f"versions are in the JSON's `{KEY}`._\n")


def render(markdown: Markdown, data: dict[str, Any]) -> str:
    """The ``.md`` of ``data``: ``markdown(data)`` and its :func:`footer`."""
    return markdown(data) + footer(data)


def write_results(path: Path, data: dict[str, Any], markdown: Markdown | None = None,
                  command: str | None = None) -> dict[str, Any]:
    """Write ``path`` (JSON: ``data`` stamped with its provenance) and, with ``markdown``, the
    ``.md`` beside it rendered from the JSON as read back; returns what was written."""
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(stamp(data, command), indent=2, default=_jsonable) + "\n"
    path.write_text(text)
    written: dict[str, Any] = json.loads(text)
    if markdown is not None:
        path.with_suffix(".md").write_text(render(markdown, written))
    return written


# ------------------------------------------------------------------------ the registry
@dataclass(frozen=True)
class ResultsFile:
    """One file (or glob) of ``results/``: the commands that write it as shipped (the first
    regenerates it), its Markdown function (``module:function``, None: no ``.md``), the
    top-level keys its writer writes, and what rerunning it takes (``deterministic``: the
    evaluation, minutes; ``timing``: a benchmark or graph tests, on a quiet machine;
    ``authors``: the authors' models; ``training``: retraining a policy, hours)."""

    path: str
    commands: tuple[str, ...]
    markdown: str | None
    keys: frozenset[str]
    kind: str

    def matches(self, relative: str) -> bool:
        return fnmatch.fnmatchcase(relative, self.path)

    def command_for(self, relative: str) -> tuple[str, ...]:
        """The commands for one file (a glob's ``{stem}``: the file's name without suffix)."""
        return tuple(c.format(stem=Path(relative).stem) for c in self.commands)

    def names(self, relative: str, command: str) -> bool:
        """Whether ``command`` is one of the file's commands (one ending in `` ...``: any
        arguments after it)."""
        for known in self.command_for(relative):
            prefix = known.removesuffix(" ...")
            if command == known or (prefix != known and command.startswith(prefix + " ")):
                return True
        return False

    def markdown_function(self) -> Markdown | None:
        if self.markdown is None:
            return None
        module, name = self.markdown.split(":")
        fn: Markdown = getattr(importlib.import_module(module), name)
        return fn


def _keys(*names: str) -> frozenset[str]:
    return frozenset((KEY, *names))


_EXP = "cdpr_ros.evaluation.experiments"
_TABLE_KEYS = _keys("protocol", "dt", "mode", "steps_per_waypoint", "rows", "notes")
_SOAK_KEYS = _keys("command", "duration_s", "warmup_s", "nominal_rate_hz", "graph", "commands",
                   "state_stream", "command_stream", "sim_window", "tracking", "rss",
                   "rss_samples", "cpu_cores", "machine", "diagnostics_at_end", "exit_codes",
                   "targets", "pass")
RELIABILITY_TESTS = ("tests/test_safety_graph.py", "tests/test_sim_restart.py",
                     "tests/test_failover_graph.py", "tests/test_shutdown.py",
                     "tests/test_policy_files.py", "tests/test_config_errors.py",
                     "tests/test_safety.py", "tests/test_trajectories.py", "tests/test_arbiter.py",
                     "tests/test_soak.py")
"""The tests that write results/reliability.json (``tools.reliability_report`` renders
results/reliability.md from it, soak.json and soak_normal_scheduler.json)."""
LOOP_100HZ = ("python -m bench.loop --rates 100 --variants pid/timer/events "
              "pid/timer/events+composed --repeat 3 --duration 10 --out results/loop_100hz")
REGISTRY: tuple[ResultsFile, ...] = (
    ResultsFile("paper_table.json", ("cdpr-eval all", "cdpr-eval paper"),
                f"{_EXP}:paper_table_markdown", _TABLE_KEYS, "deterministic"),
    ResultsFile("tracking_table.json", ("cdpr-eval all", "cdpr-eval tracking"),
                f"{_EXP}:tracking_table_markdown", _TABLE_KEYS, "deterministic"),
    ResultsFile("dt_sweep.json", ("cdpr-eval all", "cdpr-eval sweep"), None,
                _keys("protocol", "budget_per_waypoint_s", "plants", "rows", "notes"),
                "deterministic"),
    ResultsFile("robustness.json", ("cdpr-eval all", "cdpr-eval robustness"),
                f"{_EXP}:robustness_markdown", _keys("protocol", "dt", "plants", "rows"),
                "deterministic"),
    ResultsFile("physical_limit.json", ("cdpr-eval all", "cdpr-eval physical-limit"),
                "cdpr_ros.evaluation.physical_limit:physical_limit_markdown",
                _keys("protocol", "dt", "rows"), "deterministic"),
    ResultsFile("robust_targets.json", ("cdpr-eval all", "cdpr-eval robust-targets"),
                "cdpr_ros.evaluation.robust_targets:robust_targets_markdown",
                _keys("protocol", "rows", "notes"), "deterministic"),
    ResultsFile("mujoco_table.json", ("cdpr-eval all", "cdpr-eval mujoco-table"),
                "cdpr_ros.evaluation.mujoco_table:mujoco_table_markdown",
                _keys("protocol", "dt", "plants", "rows", "notes"), "deterministic"),
    ResultsFile("box_statics.json", ("cdpr-eval box-statics",),
                "cdpr_ros.evaluation.box_statics_table:box_statics_markdown",
                _keys("robot", "box", "grid", "rules", "rows", "notes"), "deterministic"),
    ResultsFile("paper_exact_table.json", ("cdpr-eval all", "cdpr-eval paper-table ..."),
                f"{_EXP}:paper_exact_markdown",
                _keys("command", "protocol", "plant", "dt", "steps_per_waypoint", "models",
                      "gains", "rows", "notes"), "authors"),
    ResultsFile("servo_bus_timing.json", ("python -m cdpr_ros.hardware.timing",),
                "cdpr_ros.hardware.timing:markdown_file", _keys("drives", "rows"),
                "deterministic"),
    ResultsFile("forward_kinematics.json", ("python -m bench.fk_accuracy",), None,
                _keys("command", "robot", "encoder", "length_noise_m", "accuracy",
                      "accuracy_cdpr8_noise_free", "timing", "velocity_filter"), "timing"),
    ResultsFile("bench.json", ("python -m bench",), "bench.__main__:markdown_file",
                _keys("machine", "controllers", "policies", "env"), "timing"),
    ResultsFile("loop.json", ("python -m bench.loop",), "bench.loop:markdown_file",
                _keys("machine", "duration_s", "repeat", "rates"), "timing"),
    ResultsFile("loop_100hz.json", (LOOP_100HZ,), "bench.loop:markdown_file",
                _keys("machine", "duration_s", "repeat", "rates"), "timing"),
    ResultsFile("training_speed.json", ("python -m bench.training",),
                "bench.training:markdown_file", _keys("machine", "algos"), "timing"),
    ResultsFile("recorder.json", ("python -m bench.recorder",), "bench.recorder:markdown_file",
                _keys("machine", "variant", "publishers", "duration_s", "loop_alone", "rates",
                      "alone"), "timing"),
    ResultsFile("servo_round_trip.json", ("python -m bench.servo_round_trip",),
                "bench.round_trip_figures:markdown",
                _keys("command", "what", "emulator", "stages", "wire_time_us", "machine",
                      "rates"), "timing"),
    ResultsFile("soak.json", ("python -m bench.soak",), None, _SOAK_KEYS, "timing"),
    ResultsFile("soak_normal_scheduler.json",
                ("python -m bench.soak --no-realtime --duration 120 --out "
                 "results/soak_normal_scheduler.json --report ''",), None, _SOAK_KEYS,
                "timing"),
    ResultsFile("reliability.json", (f"CDPR_FIGURES_OUT=results/reliability.json python -m "
                                     f"pytest -s {' '.join(RELIABILITY_TESTS)} -q",), None,
                _keys("what", "tests", "figures"), "timing"),
    ResultsFile("reproduction/*.json", ("python tools/reproduce.py {stem}",), None,
                _keys("name", "tolerance_m", "shipped", "retrained", "abs_diff_m",
                      "max_weight_diff", "planned_steps", "steps", "shipped_steps",
                      "wall_time_s", "reproduced"), "training"),
)
"""Every JSON of results/ (``results/`` relative paths); the dt sweep's plot, dt_sweep.png,
comes with dt_sweep.json and carries the same record in its PNG text (``Description``)."""


def entry_for(relative: str) -> ResultsFile:
    """The registry entry of ``results/<relative>`` (a clear error if none lists it)."""
    for entry in REGISTRY:
        if entry.matches(relative):
            return entry
    raise KeyError(f"results/{relative}: no entry in cdpr_ros.provenance.REGISTRY "
                   "(which command writes it?)")


def png_metadata(command: str | None = None) -> dict[str, str]:
    """PNG text of a plot in results/: its provenance as one JSON line."""
    return {"Description": json.dumps(record(command), sort_keys=True)}
