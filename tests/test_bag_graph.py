"""Bags of a live graph: recorded by bag_recorder, read back by three readers, and replayed.

Real processes of the installed executables over real DDS (isolated domain: conftest.py). The
graph runs in lockstep (deterministic, faster than real time): PID on the circle, one circle and
2 s of settling. Two recorders (MCAP and sqlite3, ``use_sim_time``) record it while this process
subscribes too; the bags must hold exactly what this process received. Then the recorded
setpoints, replayed by bag_player into a fresh lockstep graph without a trajectory_publisher,
must reproduce the recorded run.
"""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from _bag_helpers import embedded_typestore
from cdpr_msgs.msg import CableForces, EndEffectorState, TrajectorySetpoint
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader

from cdpr_ros.orchestration.graph import Graph, GraphClient, NodeProcess, wait_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]

STEP = 100_000_000  # control period, ns
END = 140 * STEP  # sim time: the circle (12 s) and 2 s of settling
CIRCLE_START = [0.5, 0.0, 1.0]
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)  # the test drops nothing
TYPES = {"/cdpr/state": EndEffectorState, "/cdpr/cable_forces": CableForces,
         "/cdpr/setpoint": TrajectorySetpoint}
RECORDERS = {"bag_recorder_mcap": "mcap", "bag_recorder_db3": "sqlite3"}


# ---- helpers ---------------------------------------------------------------------------------

def ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def floats(values: Any) -> tuple[float, ...]:
    return tuple(float(v) for v in values)


def vec(v: Any) -> tuple[float, float, float]:
    return float(v.x), float(v.y), float(v.z)


def values(topic: str, msg: Any) -> tuple:
    """The fields of a message as plain Python values, for an rclpy message, a rosbags-decoded
    one or an mcap_ros2-decoded one alike."""
    head = (ns(msg.header.stamp), msg.header.frame_id)
    if topic == "/cdpr/state":
        return head + (vec(msg.position), vec(msg.velocity), floats(msg.cable_lengths),
                       floats(msg.tensions))
    if topic == "/cdpr/cable_forces":
        return head + (floats(msg.tensions), msg.controller)
    return head + (vec(msg.position), vec(msg.velocity), vec(msg.acceleration), msg.trajectory,
                   int(msg.index), int(msg.segment), bool(msg.final))


def after_start(topic: str, rows: list[tuple]) -> list[tuple]:
    """Everything from the start on. Before it the lockstep sim repeats its first state every
    0.5 s (to whoever has subscribed by then), so stamp-0 states are compared separately."""
    return [r for r in rows if topic != "/cdpr/state" or r[0] > 0]


def check_against_received(got: dict[str, list[tuple]], received: dict[str, list[tuple]],
                           reader: str) -> None:
    for topic in TYPES:
        want = after_start(topic, received[topic])
        have = after_start(topic, got[topic])
        missing = sorted({r[0] for r in want} - {r[0] for r in have})
        extra = sorted({r[0] for r in have} - {r[0] for r in want})
        assert len(have) == len(want), (reader, topic, len(have), len(want), missing, extra)
        assert have == want, (reader, topic)  # order and every value
    first = [r for r in got["/cdpr/state"] if r[0] == 0]
    assert first and set(first) == {r for r in received["/cdpr/state"] if r[0] == 0}, reader


def read_rosbags(path: Path) -> tuple[dict[str, list[tuple]], dict[str, list[int]]]:
    """(values per topic, bag time stamps per topic), decoded by rosbags."""
    got: dict[str, list[tuple]] = {t: [] for t in TYPES}
    times: dict[str, list[int]] = {t: [] for t in TYPES}
    with Reader(path) as reader:
        store = embedded_typestore(reader)
        for conn, stamp, raw in reader.messages():
            got[conn.topic].append(values(conn.topic, store.deserialize_cdr(raw, conn.msgtype)))
            times[conn.topic].append(stamp)
    return got, times


def split_paths(bag: Path) -> list[Path]:
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return [bag / p for p in info["relative_file_paths"]]


def lockstep_pid(graph: Graph, log_dir: Path, trajectory: bool = True) -> None:
    """sim_node in lockstep (it waits as long as it takes for each command), PID, and the
    circle from the trajectory publisher, not yet running."""
    common = {"log_dir": log_dir}
    graph.add(NodeProcess("sim_node", params={
        "initial_position": CIRCLE_START, "lockstep": True, "control_period": STEP * 1e-9,
        "lockstep_timeout": 30.0, "marker_rate": 0.0}, **common))
    graph.add(NodeProcess("pid_controller", params={
        "control_rate": 1e9 / STEP, "trigger": "state", "use_sim_time": True}, **common))
    if trajectory:
        graph.add(NodeProcess("trajectory_publisher", params={
            "trajectory": "circle", "mode": "timed", "running": False, "sync_to_state": True,
            "use_sim_time": True}, **common))


def stop_quietly(client: GraphClient, graph: Graph, buckets: dict[str, list],
                 recorders: int) -> None:
    """Stop the flow first, then the nodes: with no more setpoints the lockstep sim waits for
    good, and every publisher lives until what it sent has arrived (a node stopped right after
    a publish may take that message with it); the recorders (first in) go last."""
    assert client.set_parameters("trajectory_publisher", {"running": False}) == [(True, "")]

    def total() -> int:
        return sum(len(b) for b in buckets.values())

    count, still_since = total(), time.monotonic()
    while time.monotonic() - still_since < 0.5:
        time.sleep(0.05)
        if total() != count:
            count, still_since = total(), time.monotonic()
    for node in reversed(graph.nodes[recorders:]):
        node.stop()
    time.sleep(0.3)
    graph.stop()


def last_stamp(bucket: list[tuple[float, Any]]) -> int:
    return max((ns(m.header.stamp) for _, m in bucket[-5:]), default=-1)


# ---- the live run ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """A lockstep PID circle, recorded as MCAP and sqlite3 while this process subscribes."""
    tmp = tmp_path_factory.mktemp("live")
    bags = {name: tmp / name for name in RECORDERS}
    with GraphClient("bag_graph_test") as client, Graph() as graph:
        buckets = {t: client.collect(cls, t, DEEP) for t, cls in TYPES.items()}
        for name, storage in RECORDERS.items():  # first in, last out: stopped after the rest
            graph.add(NodeProcess("bag_recorder", node_name=name, log_dir=tmp, params={
                "topics": list(TYPES), "output": str(bags[name]), "storage": storage,
                "use_sim_time": True}))
        lockstep_pid(graph, tmp)

        def recorders_subscribed() -> bool:
            return all(set(RECORDERS) <= {i.node_name for i in
                                          client.node.get_subscriptions_info_by_topic(t)}
                       for t in TYPES)

        first = buckets["/cdpr/state"]
        wait_until(recorders_subscribed, 30, "the recorders to subscribe", graph)
        # until it starts, the sim says its first state again every 0.5 s; a recorder's reader
        # may match the sim's writer a while after its subscription shows up (seen slow on a
        # cold first DDS test), so give it 2 s of repeats
        seen = len(first)
        wait_until(lambda: len(first) >= seen + 4, 15, "the first state, four times", graph)
        assert client.set_parameters("trajectory_publisher", {"running": True}) == [(True, "")]
        started = time.monotonic()
        wait_until(lambda: last_stamp(buckets["/cdpr/state"]) >= END, 60, "14 s of lockstep",
                   graph)
        wall = time.monotonic() - started
        stop_quietly(client, graph, buckets, len(RECORDERS))
        recorders = graph.nodes[:len(RECORDERS)]
    logs = {n.log_path.stem: n.log() for n in recorders if n.log_path is not None}
    assert all(n.proc is not None and n.proc.returncode == 0 for n in recorders), logs
    assert all("wrote" in log for log in logs.values()), logs
    received = {t: [values(t, m) for _, m in bucket] for t, bucket in buckets.items()}
    print(f"lockstep run: {END / 1e9:.0f} s of sim time in {wall:.1f} s")
    return bags, received


def test_mcap_bag_holds_what_was_received(live_run):
    bags, received = live_run
    bag = bags["bag_recorder_mcap"]
    got, times = read_rosbags(bag)
    check_against_received(got, received, "rosbags")
    # bag time is sim time (the recorder's use_sim_time): the recorder's clock when it stored
    # the message, from the stamp on (a busy recorder may lag a few steps behind the sim)
    last = max(r[0] for r in got["/cdpr/state"])
    for topic in TYPES:
        stamps = [r[0] for r in got[topic]]
        assert times[topic] == sorted(times[topic])
        assert all(s - STEP <= b <= last for b, s in zip(times[topic], stamps, strict=True))
    assert max(times["/cdpr/state"]) >= END

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    files = split_paths(bag)
    assert len(files) == 2  # max_bag_duration 10 s of sim time: a split at 10 s
    independent: dict[str, list[tuple]] = {t: [] for t in TYPES}
    for path in files:
        with path.open("rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            schemas = {s.name: s for s in reader.get_summary().schemas.values()}
            for name in ("EndEffectorState", "CableForces", "TrajectorySetpoint"):
                schema = schemas[f"cdpr_msgs/msg/{name}"]
                assert schema.encoding == "ros2msg" and b"std_msgs/Header header" in schema.data
            for _, channel, _, msg in reader.iter_decoded_messages():
                independent[channel.topic].append(values(channel.topic, msg))
    check_against_received(independent, received, "mcap_ros2")


def test_sqlite3_bag_holds_what_was_received(live_run):
    bags, received = live_run
    bag = bags["bag_recorder_db3"]
    got, _ = read_rosbags(bag)
    check_against_received(got, received, "rosbags")
    plain: dict[str, list[tuple]] = {t: [] for t in TYPES}
    definitions: dict[str, tuple[str, str]] = {}
    for path in split_paths(bag):
        db = sqlite3.connect(f"file:{path}?immutable=1", uri=True)
        try:
            rows = db.execute("SELECT topics.name, messages.data FROM messages JOIN topics ON "
                              "messages.topic_id = topics.id ORDER BY messages.timestamp, "
                              "messages.id").fetchall()
            definitions.update((t, (e, d)) for t, e, d in db.execute(
                "SELECT topic_type, encoding, encoded_message_definition "
                "FROM message_definitions"))
        finally:
            db.close()
        for topic, data in rows:
            plain[topic].append(values(topic, deserialize_message(bytes(data), TYPES[topic])))
    check_against_received(plain, received, "sqlite3")
    encoding, text = definitions["cdpr_msgs/msg/EndEffectorState"]
    assert encoding == "ros2msg" and "float64[] cable_lengths" in text


def test_replayed_setpoints_reproduce_the_run(live_run, tmp_path):
    """bag_player replays only /cdpr/setpoint (at 20x) into a fresh lockstep graph without a
    trajectory_publisher: the controller pairs each state with the setpoint of its stamp, so
    the run is the recorded one again, state for state."""
    bags, _ = live_run
    bag = bags["bag_recorder_mcap"]
    recorded, _ = read_rosbags(bag)
    last = max(r[0] for r in recorded["/cdpr/setpoint"])  # the run went on a bit past END
    with GraphClient("bag_replay_test") as client, Graph() as graph, Graph() as player:
        states = client.collect(EndEffectorState, "/cdpr/state", DEEP)
        lockstep_pid(graph, tmp_path, trajectory=False)
        wait_until(lambda: len(states) > 0, 30, "the first state", graph)
        player.add(NodeProcess("bag_player", log_dir=tmp_path, params={
            "bag": str(bag), "topics": ["/cdpr/setpoint"], "rate": 20.0,
            "wait_for_subscribers": 1}))
        started = time.monotonic()
        # every setpoint used: the sim steps past the last one and waits there for good
        wait_until(lambda: last_stamp(states) >= last + STEP, 60, "the replayed run", graph)
        wall = time.monotonic() - started
        time.sleep(0.3)
    print(f"replay: {(last + STEP) / 1e9:.1f} s of sim time in {wall:.1f} s")
    assert last_stamp(states) == last + STEP, player.nodes[0].log()

    def positions(rows: list[tuple]) -> dict[int, np.ndarray]:
        return {r[0]: np.array(r[2]) for r in rows}

    original = positions(recorded["/cdpr/state"])
    replayed = positions([values("/cdpr/state", m) for _, m in states])
    reference = positions(recorded["/cdpr/setpoint"])
    stamps = [k * STEP for k in range(END // STEP + 1)]
    np.testing.assert_allclose([replayed[s] for s in stamps], [original[s] for s in stamps],
                               rtol=0, atol=1e-9)

    def rms(run: dict[int, np.ndarray]) -> float:
        return float(np.sqrt(np.mean([np.sum((run[s] - reference[s]) ** 2) for s in stamps])))

    assert 0 < rms(original) < 0.01
    assert rms(replayed) == pytest.approx(rms(original), rel=1e-9, abs=0)
