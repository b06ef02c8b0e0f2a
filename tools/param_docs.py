"""Write (or check) the docs' parameter tables from the nodes' ParameterTables.

    .venv/bin/python tools/param_docs.py           # rewrite the tables in docs/*.md
    .venv/bin/python tools/param_docs.py --check   # exit 1 if a page is out of date

Each node's table sits in one page of docs/ (contract.md, demo.md, bags.md) between
``<!-- parameters: NODE -->`` and ``<!-- end parameters -->``; tests/test_parameters.py runs the
check, and that every node has exactly one table.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from pathlib import Path

from cdpr_ros.ros.params import ParameterTable

DOCS = Path(__file__).resolve().parents[1] / "docs"
NODE_MODULES = {
    "sim_node": "sim_node.sim_node",
    "pid_controller": "cdpr_ros.nodes.pid_controller",
    "model_based_controller": "cdpr_ros.nodes.model_based_controller",
    "box_model_based_controller": "cdpr_ros.nodes.box_model_based_controller",
    "policy_controller": "cdpr_ros.nodes.policy_controller",
    "trajectory_publisher": "cdpr_ros.nodes.trajectory_publisher",
    "command_arbiter": "cdpr_ros.nodes.command_arbiter",
    "bag_recorder": "cdpr_ros.nodes.bag_recorder",
    "bag_player": "cdpr_ros.nodes.bag_player",
    "state_estimator": "cdpr_ros.nodes.state_estimator",
    "servo_driver": "cdpr_ros.nodes.servo_driver",
    "foxglove_bridge": "cdpr_ros.nodes.foxglove_bridge",
}
BLOCK = re.compile(r"(<!-- parameters: (\w+) -->\n).*?(<!-- end parameters -->)", re.S)


def parameter_table(node: str) -> ParameterTable:
    """The ParameterTable of ``node`` (imports its module)."""
    table: ParameterTable = importlib.import_module(NODE_MODULES[node]).PARAMETERS
    return table


def render(text: str) -> str:
    """``text`` with every parameter block regenerated."""

    def block(m: re.Match[str]) -> str:
        node = m.group(2)
        if node not in NODE_MODULES:
            raise KeyError(f"docs parameter block for unknown node {node!r}")
        return f"{m.group(1)}{parameter_table(node).markdown()}\n{m.group(3)}"

    return BLOCK.sub(block, text)


def documented_nodes(text: str) -> list[str]:
    return [m.group(2) for m in BLOCK.finditer(text)]


def pages() -> list[Path]:
    """The docs pages that hold parameter tables."""
    return [p for p in sorted(DOCS.glob("*.md")) if BLOCK.search(p.read_text())]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check, exit 1 if stale")
    args = parser.parse_args(argv)
    stale = []
    for page in pages():
        text = page.read_text()
        new = render(text)
        if new != text:
            stale.append(page)
            if not args.check:
                page.write_text(new)
    if args.check and stale:
        names = ", ".join(str(p.relative_to(DOCS.parent)) for p in stale)
        print(f"{names}: parameter tables are stale: run tools/param_docs.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
