"""Where the package's data (config, policies) lives, in a checkout or an installed share/.

A checkout (this package beside the ``package.xml`` that names it) uses its own folders. An
installed package uses ``share/cdpr_ros`` of the prefix it is installed in (a colcon install
space, a venv, ``/usr``), found from this file's location, so neither ``AMENT_PREFIX_PATH`` nor
a checkout elsewhere on the machine is consulted first. Then the ament index (when
``AMENT_PREFIX_PATH`` is set), then ``sys.prefix``.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

PACKAGE = "cdpr_ros"
_PKG_DIR = Path(__file__).resolve().parent


def checkout_root(pkg_dir: Path = _PKG_DIR) -> Path | None:
    """The source tree ``pkg_dir`` sits in (its parent holds our ``package.xml``), else None."""
    root = pkg_dir.parent
    manifest = root / "package.xml"
    try:
        text = manifest.read_text(encoding="utf-8")
    except OSError:
        return None
    return root if f"<name>{PACKAGE}</name>" in text else None


def _ament_share() -> Path | None:
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )
    except ImportError:
        return None
    try:
        return Path(get_package_share_directory(PACKAGE, print_warning=False))
    except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH not set
        return None


def share_candidates(pkg_dir: Path = _PKG_DIR) -> Iterator[Path]:
    """``share/cdpr_ros`` folders to try for an installed package, in order.

    ``<prefix>/lib/pythonX.Y/site-packages/cdpr_ros`` (or ``lib/python3/dist-packages``) gives
    ``<prefix>/share/cdpr_ros``; then the ament index (looked up only when reached); then
    ``sys.prefix``.
    """
    for prefix in list(pkg_dir.parent.parents)[:3]:
        yield prefix / "share" / PACKAGE
    ament = _ament_share()
    if ament is not None:
        yield ament
    yield Path(sys.prefix) / "share" / PACKAGE


def data_dir(name: str, pkg_dir: Path = _PKG_DIR) -> Path:
    """``<checkout>/<name>`` in a checkout, else ``<prefix>/share/cdpr_ros/<name>``.

    An installed package never looks at a checkout; where no candidate has ``name`` the
    answer is ``sys.prefix``'s (so an error names a path in the install, not a guess).
    """
    root = checkout_root(pkg_dir)
    if root is not None:
        return root / name
    for share in share_candidates(pkg_dir):
        if (share / name).is_dir():
            return share / name
    return Path(sys.prefix) / "share" / PACKAGE / name


def config_dir() -> Path:
    """Parameter, robot, gains and training YAML files."""
    return data_dir("config")


def policies_dir() -> Path:
    """Shipped policies and their manifest."""
    return data_dir("policies")
