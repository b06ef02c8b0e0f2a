"""The documentation: docs/ builds with MkDocs with warnings as errors (a broken link fails), the
README's links lead somewhere, and the executables the docs list are setup.py's entry points."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MKDOCS = [sys.executable, "-m", "mkdocs", "build", "--strict"]  # not --quiet: it hides warnings


def build(root: Path, site: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*MKDOCS, "--config-file", str(root / "mkdocs.yml"), "--site-dir",
                           str(site)], capture_output=True, text=True, timeout=120, check=False)


def test_docs_build_strict_and_a_broken_link_fails(tmp_path: Path) -> None:
    done = build(REPO, tmp_path / "site")
    assert done.returncode == 0, done.stdout + done.stderr
    copy = tmp_path / "copy"
    shutil.copytree(REPO / "docs", copy / "docs", symlinks=True)
    shutil.copy(REPO / "mkdocs.yml", copy / "mkdocs.yml")
    (copy / "docs" / "results").unlink()
    (copy / "docs" / "results").symlink_to(REPO / "results")
    page = copy / "docs" / "setup.md"
    page.write_text(page.read_text() + "\nSee [the missing page](missing.md).\n")
    broken = build(copy, tmp_path / "broken")
    assert broken.returncode != 0 and "missing.md" in broken.stdout + broken.stderr


def test_readme_links_lead_to_files() -> None:
    """README.md is not part of the MkDocs build: its relative links are checked here."""
    text = (REPO / "README.md").read_text()
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    local = [t for t in targets if "://" not in t]
    assert len(local) >= 8
    missing = [t for t in local if not (REPO / t).exists()]
    assert not missing, missing


def test_the_listed_executables_are_the_entry_points() -> None:
    """docs/setup.md's "Executables" paragraph names every console script of setup.py, and
    nothing else (no `cdpr-demo`: the demo is `make demo` / `python -m cdpr_ros.cli.demo`)."""
    setup = (REPO / "setup.py").read_text()
    block = setup[setup.index("'console_scripts'"):]
    block = block[:block.index("]")]
    scripts = set(re.findall(r"'([\w-]+) = [\w.]+:\w+'", block))
    assert {"sim_node", "cdpr-eval", "compose"} <= scripts
    paragraph = next(p for p in (REPO / "docs" / "setup.md").read_text().split("\n\n")
                     if p.startswith("Executables"))
    named = set(re.findall(r"`([\w-]+)`", paragraph)) - {"console_scripts"}
    assert named == scripts, (sorted(scripts - named), sorted(named - scripts))
    for page in [REPO / "README.md", *(REPO / "docs").glob("*.md")]:
        assert "cdpr-demo" not in page.read_text(), f"{page}: no cdpr-demo executable exists"
