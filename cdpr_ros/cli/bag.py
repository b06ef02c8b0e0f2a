"""cdpr-bag: inspect and repair rosbag2 bags without ROS (`cdpr-bag info|reindex|recover PATH`).

rosbags ships `rosbags-convert` but no `info`; `info` prints what `ros2 bag info` does (topics,
types, counts, time span, storage, compression) plus whether each type's message definition is
stored. `reindex` rewrites metadata.yaml from the split files (`ros2 bag reindex`), e.g. after
a recorder was killed while closing a split. `recover` salvages the unfinished split of a
killed recorder (under <bag>/.active/) into the folder and relists the splits, or a cut .mcap /
.db3 file into a new one (as `mcap recover`: every complete record before the cut). Exit
status 1 with a one-line error for a missing, corrupt or unreadable bag.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from cdpr_ros.bags import BagError, format_summary, reindex, summarize
from cdpr_ros.bags.recover import Salvaged, recover_bag, recover_file
from cdpr_ros.cli import interruptible


@interruptible("cdpr-bag")
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="cdpr-bag", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="summarize a bag folder, .mcap or .db3 file")
    info.add_argument("path", help="bag folder (with metadata.yaml), .mcap or .db3 file")
    info.add_argument("--json", action="store_true", help="machine-readable output")
    fix = sub.add_parser("reindex", help="rewrite metadata.yaml from the bag's split files")
    fix.add_argument("path", help="bag folder")
    rec = sub.add_parser("recover", help="salvage a killed recorder's unfinished split, or a "
                         "cut .mcap/.db3 file")
    rec.add_argument("path", help="bag folder (salvaged in place), or a .mcap/.db3 file")
    rec.add_argument("-o", "--output", help="for a file: where to write the salvaged copy "
                     "(default <stem>_recovered.<suffix> beside it)")
    args = parser.parse_args(argv)

    try:
        if args.command == "recover":
            return _recover(args.path, args.output)
        if args.command == "reindex":
            meta = reindex(args.path)
            print(f"{args.path}: metadata.yaml lists {len(meta['files'])} file(s), "
                  f"{meta['message_count']} messages")
            return 0
        summary = summarize(args.path)
    except BagError as exc:
        print(f"cdpr-bag: error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(dataclasses.asdict(summary), indent=2))
    else:
        print(format_summary(summary))
    return 0


def _recover(path: str, output: str | None) -> int:
    if not Path(path).is_dir():
        _report(recover_file(path, output))
        return 0
    if output is not None:
        raise BagError("--output is for a single file; a bag folder is recovered in place")
    salvaged, meta = recover_bag(path)
    for item in salvaged:
        _report(item)
    if not salvaged:
        print(f"{path}: no unfinished split to salvage")
    print(f"{path}: metadata.yaml lists {len(meta['files'])} file(s), "
          f"{meta['message_count']} messages")
    return 0


def _report(item: Salvaged) -> None:
    into = f"into {item.dest}" if item.dest else "(none kept: no complete message)"
    print(f"{item.source}: {item.messages} messages salvaged {into}"
          + (f"; {item.stopped}" if item.stopped else ""))


if __name__ == "__main__":
    sys.exit(main())
