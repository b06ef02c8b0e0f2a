"""Record the curated bags in ``bags/``: each controller on the circle, in lockstep.

    .venv/bin/python tools/record_bags.py                  # pid and every shipped policy
    .venv/bin/python tools/record_bags.py --controllers pid

For each controller a graph of installed executables runs on a private DDS domain: sim_node in
lockstep (0.1 s), the controller (``trigger:=state use_sim_time:=true``), trajectory_publisher
(timed circle, ``sync_to_state:=true use_sim_time:=true``) and bag_recorder
(``use_sim_time:=true``, /cdpr/state, /cdpr/cable_forces, /cdpr/setpoint). It runs to sim time
14 s (one circle, 12 s, then 2 s of settling) and the recording is curated into
``bags/circle_<controller>/`` (rosbag2, one MCAP file): the messages stamped 0 to 14 s, each once
(the lockstep sim repeats its first state until the trajectory starts; the run goes on a little
while the graph stops), each stored at its header stamp, i.e. at its sim time (the recorder
stores its own sim clock on receipt, a few steps late when it is busy). Lockstep is
deterministic, so a re-run writes the same messages. ``bags/README.md`` lists the bags.
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
STEP = 100_000_000  # control period, ns
END = 140 * STEP  # sim time recorded: the circle (12 s) and 2 s of settling
CIRCLE_START = [0.5, 0.0, 1.0]
TOPICS = ("/cdpr/state", "/cdpr/setpoint", "/cdpr/cable_forces")  # in causal order per step
COMMAND = ".venv/bin/python tools/record_bags.py"


def isolate_dds() -> None:
    """This host only, a private domain, logs in a temp dir (as the tests and the demo)."""
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 100))
    os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="cdpr-record-bags-log-"))


def shipped_policies() -> dict[str, str]:
    """Manifest name -> sha256 of every policy whose zip is here and matches the manifest."""
    from cdpr_ros.paths import policies_dir
    from cdpr_ros.rl.manifest import read_manifest, sha256_mismatch

    found = {}
    for name, entry in sorted(read_manifest()["policies"].items()):
        path = policies_dir() / entry["file"]
        if sha256_mismatch(path, entry) is None:
            found[name] = entry["sha256"]
        else:
            print(f"skipping policy {name}: {path} missing or not the manifest's", file=sys.stderr)
    return found


def record(controller: str, raw: Path, logs: Path) -> None:
    """Run the lockstep circle with ``controller`` and record it into ``raw``."""
    from cdpr_msgs.msg import EndEffectorState
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from cdpr_ros.orchestration.graph import Graph, GraphClient, NodeProcess, wait_until
    from cdpr_ros.ros.conversions import stamp_to_ns

    deep = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
    loop = {"control_rate": 1e9 / STEP, "trigger": "state", "use_sim_time": True}
    with GraphClient("record_bags") as client, Graph() as graph:
        states = client.collect(EndEffectorState, "/cdpr/state", deep)
        recorder = graph.add(NodeProcess("bag_recorder", log_dir=logs, params={
            "topics": list(TOPICS), "output": str(raw), "storage": "mcap",
            "max_bag_duration": 0.0, "use_sim_time": True}))
        graph.add(NodeProcess("sim_node", log_dir=logs, params={
            "initial_position": CIRCLE_START, "lockstep": True, "control_period": STEP * 1e-9,
            "lockstep_timeout": 30.0, "marker_rate": 0.0}))
        if controller == "pid":
            graph.add(NodeProcess("pid_controller", log_dir=logs, params=loop))
        else:
            graph.add(NodeProcess("policy_controller", node_name=controller, log_dir=logs,
                                  params={**loop, "policy": controller,
                                          "controller_name": controller}))
        graph.add(NodeProcess("trajectory_publisher", log_dir=logs, params={
            "trajectory": "circle", "mode": "timed", "running": False, "sync_to_state": True,
            "use_sim_time": True}))

        def recorder_ready() -> bool:  # subscribed to each topic (so its publisher is up)
            return bool(states) and all(
                "bag_recorder" in {i.node_name for i in
                                   client.node.get_subscriptions_info_by_topic(t)}
                for t in TOPICS)

        wait_until(recorder_ready, 60, "the graph and the recorder", graph)
        # until it starts, the sim says its first state again every 0.5 s: the second one from
        # now reaches the recorder too (its subscriptions matched at the sim meanwhile)
        seen = len(states)
        wait_until(lambda: len(states) >= seen + 2, 10, "the first state, twice", graph)
        result = client.set_parameters("trajectory_publisher", {"running": True})
        if result != [(True, "")]:
            raise RuntimeError(f"trajectory_publisher refused to start: {result}")
        wait_until(lambda: max((stamp_to_ns(m.header.stamp) for _, m in states[-5:]),
                               default=-1) >= END, 120, "14 s of lockstep", graph)
        # stop the flow first (the lockstep sim then waits for good), and the nodes only once
        # what they sent has arrived; the recorder last
        client.set_parameters("trajectory_publisher", {"running": False})
        time.sleep(1.0)
        for node in reversed(graph.nodes[1:]):
            node.stop()
        time.sleep(0.3)
        graph.stop()
    if recorder.proc is None or recorder.proc.returncode != 0:
        raise RuntimeError(f"bag_recorder failed:\n{recorder.log()[-2000:]}")


def curate(raw: Path, dest: Path, custom: dict[str, str]) -> dict[str, Any]:
    """Write the messages of ``raw`` stamped 0..END into ``dest``, once each, at their stamp;
    returns the counts and the RMS of the states against the setpoints."""
    import numpy as np
    from rclpy.serialization import deserialize_message

    from cdpr_ros.bags import BagReader, BagWriter, TopicSpec, import_message_class
    from cdpr_ros.ros.conversions import stamp_to_ns, xyz

    picked: dict[tuple[int, int], bytes] = {}  # (stamp, topic rank) -> bytes
    decoded: dict[tuple[int, int], Any] = {}
    with BagReader(raw) as bag:
        conns = {c.topic: c for c in bag.connections}
        if set(conns) != set(TOPICS):
            raise RuntimeError(f"{raw} records {sorted(conns)}, not {list(TOPICS)}")
        classes = {t: import_message_class(c.msgtype) for t, c in conns.items()}
        for conn, _, data in bag.messages():
            msg = deserialize_message(data, classes[conn.topic])
            key = (stamp_to_ns(msg.header.stamp), TOPICS.index(conn.topic))
            if not 0 <= key[0] <= END:
                continue
            if key in picked:
                if picked[key] != data:
                    raise RuntimeError(f"two different {conn.topic} messages stamped {key[0]}")
                continue
            picked[key], decoded[key] = data, msg
    stamps = list(range(0, END + 1, STEP))
    for rank, topic in enumerate(TOPICS):
        have = sorted(s for s, r in picked if r == rank)
        if have != stamps:
            raise RuntimeError(f"{topic}: {len(have)} of {len(stamps)} stamps recorded")
    errors = [xyz(decoded[(s, 0)].position) - xyz(decoded[(s, 1)].position) for s in stamps]
    rms = float(np.sqrt(np.mean(np.sum(np.square(errors), axis=1))))
    writer = BagWriter(dest, storage="mcap", custom_data={**custom, "rms_m": f"{rms:.6g}"})
    try:
        for topic in TOPICS:
            c = conns[topic]
            writer.add_topic(TopicSpec(topic, c.msgtype, c.msgdef.data, c.digest,
                                       tuple(c.ext.offered_qos_profiles)))
        for (stamp, rank), data in sorted(picked.items()):
            writer.write(TOPICS[rank], stamp, data)
    finally:
        writer.close()
    return {"messages": len(picked), "rms_m": rms}


def write_readme(out: Path) -> None:
    """bags/README.md: one line per bag made by this tool, and the command."""
    import yaml

    lines = ["# Curated bags", "",
             "Each controller on the circle in a lockstep graph (deterministic): sim_node "
             "`lockstep:=true` at 0.1 s, the controller `trigger:=state use_sim_time:=true`, "
             "trajectory_publisher (timed circle, 10 s + 2 s of ramps) "
             "`sync_to_state:=true use_sim_time:=true`, recorded by bag_recorder "
             "`use_sim_time:=true`. Sim time 0 to 14 s (the circle and 2 s of settling), "
             "/cdpr/state, /cdpr/setpoint and /cdpr/cable_forces at 10 Hz, each message once, "
             "stored at its header stamp (sim time). rosbag2 folders, one MCAP file each. "
             "Made (and re-made, with the same messages) by", "",
             f"    {COMMAND}", "",
             "Replay the setpoints into a fresh lockstep graph to run it again (README, "
             "\"Recording and replaying bags\"); `cdpr-bag info bags/<name>` shows a bag.", ""]
    for bag in sorted(p for p in out.iterdir() if (p / "metadata.yaml").is_file()):
        info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        custom = info.get("custom_data") or {}
        if custom.get("made_by") != COMMAND:
            continue
        counts = {t["topic_metadata"]["name"]: t["message_count"]
                  for t in info["topics_with_message_count"]}
        size = sum(f.stat().st_size for f in bag.iterdir() if f.is_file())
        policy = custom.get("policy_sha256", "")
        lines.append(
            f"- `{bag.name}/`: {custom['controller']}"
            f"{f' (policy sha256 {policy[:12]})' if policy else ''} on the circle; "
            + ", ".join(f"{counts[t]} {t}" for t in TOPICS)
            + f"; RMS {float(custom['rms_m']) * 1000:.2f} mm (states vs setpoints); "
            f"{size / 1000:.0f} kB")
    (out / "README.md").write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--controllers", nargs="+", default=None,
                        help="pid and/or policy names (default: pid and every shipped policy)")
    parser.add_argument("--out", type=Path, default=REPO / "bags", help="bags folder")
    args = parser.parse_args(argv)
    isolate_dds()
    policies = shipped_policies()
    controllers = args.controllers or ["pid", *policies]
    unknown = [c for c in controllers if c != "pid" and c not in policies]
    if unknown:
        parser.error(f"not a shipped policy: {', '.join(unknown)}")
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cdpr-record-bags-") as tmp:
        for controller in controllers:
            started = time.monotonic()
            work = Path(tmp) / controller
            record(controller, work / "raw", work / "logs")
            custom = {"made_by": COMMAND, "controller": controller, "trajectory": "circle",
                      "graph": "lockstep 0.1 s, sim time 0-14 s"}
            if controller in policies:
                custom["policy_sha256"] = policies[controller]
            curated = work / f"circle_{controller}"
            result = curate(work / "raw", curated, custom)
            dest = args.out / f"circle_{controller}"
            if dest.exists():
                shutil.rmtree(dest)
            shutil.move(str(curated), dest)
            print(f"{dest}: {result['messages']} messages, RMS {result['rms_m'] * 1000:.2f} mm "
                  f"({time.monotonic() - started:.1f} s)")
    write_readme(args.out)
    print(f"wrote {args.out / 'README.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
