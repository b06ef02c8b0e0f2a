"""Copy a trained policy (zip + manifest entry) from a training output folder into policies/,
then export it to the pickle-free format the nodes run (``<name>.npz`` + ``<name>.policy.json``,
listed with their sha256 in the manifest).

    .venv/bin/python tools/ship_policy.py runs/policies_v2 ppo
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from cdpr_ros.paths import policies_dir
from cdpr_ros.policy.export import export_policy
from cdpr_ros.rl.manifest import read_manifest, sha256_mismatch, write_manifest


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    source, name = Path(argv[0]), argv[1]
    entry = read_manifest(source)["policies"].get(name)
    if entry is None:
        print(f"no policy {name!r} in {source / 'manifest.json'}", file=sys.stderr)
        return 1
    mismatch = sha256_mismatch(source / entry["file"], entry)
    if mismatch is not None:
        print(f"policy {name!r} in {source} is not intact: {mismatch}", file=sys.stderr)
        return 1
    target = policies_dir()
    shutil.copy2(source / entry["file"], target / entry["file"])
    data = read_manifest(target)
    data["policies"][name] = {k: v for k, v in entry.items() if k != "export"}
    write_manifest(target, data)
    export = export_policy(name, target)
    print(f"shipped {name} -> {target / entry['file']}, exported {export['spec']} + "
          f"{export['weights']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
