"""No product module over 500 lines: one that grows past it is split where its concerns part."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PRODUCT = ("cdpr_ros", "sim_node", "bench", "tools")
MAX_LINES = 500


def module_lines(root: Path = REPO) -> dict[str, int]:
    """Lines of every Python module of the product folders, by path from ``root``."""
    return {str(path.relative_to(root)): len(path.read_text().splitlines())
            for folder in PRODUCT for path in sorted((root / folder).rglob("*.py"))}


def test_the_product_folders_hold_modules():
    lines = module_lines()
    for folder in PRODUCT:  # a moved folder would leave nothing to check
        assert any(name.startswith(f"{folder}/") for name in lines), folder


def test_no_module_over_500_lines():
    over = {name: n for name, n in module_lines().items() if n > MAX_LINES}
    assert not over, f"modules over {MAX_LINES} lines (split them): {over}"
