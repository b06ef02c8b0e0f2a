"""Where the package's data (config, policies) lives, in a checkout or an installed share/."""

from __future__ import annotations

from pathlib import Path

_REPO = Path(__file__).resolve().parents[1]


def _share_dir() -> Path | None:
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )
    except ImportError:
        return None
    try:
        return Path(get_package_share_directory("cdpr_ros"))
    except PackageNotFoundError:
        return None


def data_dir(name: str) -> Path:
    """``<repo>/<name>`` in a checkout, else ``share/cdpr_ros/<name>`` of an install."""
    local = _REPO / name
    if local.is_dir():
        return local
    share = _share_dir()
    if share is not None and (share / name).is_dir():
        return share / name
    return local


def config_dir() -> Path:
    return data_dir("config")


def policies_dir() -> Path:
    return data_dir("policies")
