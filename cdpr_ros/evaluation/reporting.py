"""Tables (JSON, Markdown) and plots of evaluation results."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_ros.plotting import pyplot
from cdpr_ros.provenance import write_results


def write_table(path_stem: Path, table: dict[str, Any],
                markdown: Callable[[dict[str, Any]], str],
                command: str | None = None) -> dict[str, Any]:
    """``<stem>.json`` holding ``table`` with its provenance and ``<stem>.md``, ``markdown`` of
    that JSON (:func:`cdpr_ros.provenance.write_results`); returns the JSON's data."""
    return write_results(path_stem.with_suffix(".json"), table, markdown, command)


def markdown_table(rows: list[dict[str, Any]], columns: list[tuple[str, str]], title: str,
                   notes: list[str] | None = None,
                   formats: Mapping[str, Callable[[Any], str]] | None = None) -> str:
    """``rows`` as a Markdown table of ``columns`` (key, header) under ``title``, then
    ``notes``; ``formats`` (column key -> function) writes a column's cells its own way
    (default: 4 decimals)."""
    fmt = formats or {}
    lines = [f"# {title}", ""]
    lines.append("| " + " | ".join(label for _, label in columns) + " |")
    lines.append("|" + "---|" * len(columns))
    for row in rows:
        lines.append("| " + " | ".join(fmt.get(key, _fmt)(row.get(key)) for key, _ in columns)
                     + " |")
    if notes:
        lines += [""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


def millimetres(value: Any) -> str:
    """A length in metres written in mm (4 decimals), for :func:`markdown_table`'s formats."""
    return "–" if value is None else f"{value * 1000:.4f}"


def _fmt(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.4f}" if abs(value) < 100 else f"{value:.1f}"
    return str(value)


def plot_runs(path: Path, runs: list[dict[str, Any]], title: str) -> None:
    """Path (x-y, reference vs actual) and error vs time for a list of runs.

    Each run: ``label``, ``reference`` (K, 3), ``actual`` (M, 3), ``times`` (M,), ``errors``.
    """
    plt = pyplot()
    fig, (ax_xy, ax_err) = plt.subplots(1, 2, figsize=(11, 4.5))
    ref_drawn = False
    for run in runs:
        if not ref_drawn:
            ref = np.asarray(run["reference"])
            ax_xy.plot(ref[:, 0], ref[:, 1], "k--", lw=1, label="reference")
            ref_drawn = True
        act = np.asarray(run["actual"])
        ax_xy.plot(act[:, 0], act[:, 1], lw=1, label=run["label"])
        ax_err.plot(run["times"], np.asarray(run["errors"]) * 1000, lw=1, label=run["label"])
    ax_xy.set_xlabel("x (m)")
    ax_xy.set_ylabel("y (m)")
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.grid(True)
    ax_xy.legend(fontsize=8)
    ax_err.set_xlabel("time (s)")
    ax_err.set_ylabel("position error (mm)")
    ax_err.grid(True)
    ax_err.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
