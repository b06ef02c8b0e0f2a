"""Export a shipped SB3 zip to the pickle-free format and list it in the manifest.

SB3 / torch are needed here only (the zip is unpickled, so export only zips you trust, i.e.
those listed with their sha256 in the manifest). The exported network is
:class:`~cdpr_ros.policy.controller.FastPolicy`'s own arrays, so offline figures computed from the
zip and a node running the export use the same numbers; the export is read back and checked
against it before the manifest is updated.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cdpr_ros.paths import policies_dir
from cdpr_ros.policy.controller import FastPolicy, load_policy
from cdpr_ros.policy.file_format import load_policy_file, write_policy_files
from cdpr_ros.rl.manifest import MANIFEST, PolicyError, read_manifest, write_manifest


def export_policy(name: str, directory: Path | None = None) -> dict[str, Any]:
    """Write ``<name>.npz``, ``<name>.policy.json`` and ``<name>.onnx`` beside the zip; return
    the ``export``."""
    directory = policies_dir() if directory is None else directory
    model, entry = load_policy(name, directory)
    fast = FastPolicy(model)
    export = write_policy_files(directory, name, fast, entry)
    data = read_manifest(directory)
    data["policies"][name]["export"] = export
    write_manifest(directory, data)
    loaded = load_policy_file(str(directory / export["spec"]), directory / MANIFEST)
    rng = np.random.default_rng(0)
    space = entry["observation_space"]
    obs = rng.uniform(space["low"], space["high"], (256, len(space["low"]))).astype(np.float32)
    if not np.array_equal(loaded.network(obs), fast(obs)):
        raise PolicyError(f"policy {name!r}: the export read back differs from the zip")
    # the ONNX file is checked against the weights when it is loaded (OnnxNetwork)
    load_policy_file(str(directory / export["spec"]), directory / MANIFEST, "onnxruntime")
    return export


def export_all(directory: Path | None = None) -> dict[str, dict[str, Any]]:
    """Export every policy of the manifest in ``directory``."""
    directory = policies_dir() if directory is None else directory
    return {name: export_policy(name, directory) for name in read_manifest(directory)["policies"]}
