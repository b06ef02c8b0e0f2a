"""The demo run (``make demo``, ``python -m cdpr_ros.cli.demo``): the whole simulated graph as
separate processes, one run, one report.

Starts the robot side (``sim_node`` on the point-mass plant or, with ``plant="mujoco"``, on
MuJoCo; or with ``robot="servo"`` ``servo_driver`` and
``state_estimator``: :mod:`cdpr_ros.orchestration.robot_side`), pid_controller,
policy_controller, trajectory_publisher and command_arbiter
(installed executables, ``config/demo.yaml``), then drives segments through ROS parameters:
PID on the circle, a runtime swap to the RL policy on the circle, then PID on a spiral.
A bag_recorder, started first and stopped last, records the run into ``<out>/bag`` (MCAP).
Prints a per-segment table and writes ``<out>/summary.json`` and ``<out>/tracking.png``.
A KeyboardInterrupt (Ctrl-C; the CLI turns SIGTERM into one) stops every node; nothing is
left running.
"""

from __future__ import annotations

import json
import re
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_ros.orchestration.graph import Graph, GraphClient, NodeProcess, wait_until
from cdpr_ros.orchestration.robot_side import STATUS_NAMES, robot_side_nodes
from cdpr_ros.paths import config_dir
from cdpr_ros.plotting import pyplot
from cdpr_ros.reference.trajectories import DEFAULT_PERIODS, make_timed

SIM_PLANTS = ("point", "mujoco")
"""The plants the demo's sim_node can run (its ``plant`` parameter)."""


@dataclass
class Segment:
    """One scored run: ``controller`` on ``trajectory`` with that ``period`` (s)."""

    controller: str
    trajectory: str
    period: float


def default_segments(policy: str, duration: float) -> list[Segment]:
    """PID circle, policy circle, PID spiral 2, with periods scaled to ``duration`` seconds."""
    base = [Segment("pid", "circle", DEFAULT_PERIODS["circle"]),
            Segment(policy, "circle", DEFAULT_PERIODS["circle"]),
            Segment("pid", "spiral2", DEFAULT_PERIODS["spiral2"])]
    overhead = 4.0  # per segment: 2 s of ramps + 2 s of settling
    scale = max(0.2, (duration - overhead * len(base)) / sum(s.period for s in base))
    return [Segment(s.controller, s.trajectory, round(s.period * scale, 2)) for s in base]


def gap_count(diagnostics: list[tuple[float, Any]], before: float,
              status_name: str = STATUS_NAMES["sim"]) -> int:
    """The robot's gap counter as last reported before ``before`` (monotonic s). The robot
    reports at once on every gap, so the counter is exact at segment boundaries."""
    count = 0
    for t, msg in diagnostics:
        if t >= before:
            break
        for status in msg.status:
            if status.name == status_name:
                count = int({kv.key: kv.value for kv in status.values}["gaps"])
    return count


def segment_metrics(seg: Segment, t0: int, end: float, states: dict[int, np.ndarray],
                    commands: list[tuple[float, Any]], diagnostics: list[tuple[float, Any]],
                    rate: float, status_name: str = STATUS_NAMES["sim"]) -> dict:
    """Over the commands computed from states stamped from ``t0`` (ROS time, ns) on and
    received before ``end`` (monotonic s, the next request): timed RMS / max at those control
    instants, their count, and the gaps the sim counted meanwhile (control periods the robot
    went without a fresh command: commands more than 1.5 periods apart at the robot)."""
    from cdpr_ros.ros.conversions import stamp_to_ns

    traj = make_timed(seg.trajectory, period=seg.period)
    inside = [(t, m) for t, m in commands if stamp_to_ns(m.header.stamp) >= t0 and t < end]
    errors, actual, refs, times = [], [], [], []
    for _, m in inside:
        stamp = stamp_to_ns(m.header.stamp)
        if stamp in states:
            ref = traj.sample((stamp - t0) * 1e-9).position
            errors.append(float(np.linalg.norm(states[stamp] - ref)))
            actual.append(states[stamp])
            refs.append(ref)
            times.append((stamp - t0) * 1e-9)
    start = inside[0][0] if inside else end
    gaps = (int(gap_count(diagnostics, end, status_name))
            - int(gap_count(diagnostics, start, status_name)))
    sources = sorted({m.controller for _, m in inside})
    return {
        "controller": seg.controller, "trajectory": seg.trajectory, "period_s": seg.period,
        "control_rate_hz": rate,
        "rms_m": float(np.sqrt(np.mean(np.square(errors)))) if errors else None,
        "max_m": float(np.max(errors)) if errors else None,
        "commands": len(inside), "gaps": gaps, "sources": sources,
        "_plot": {"times": times, "errors": errors, "actual": actual, "refs": refs},
    }


def sim_counters(diagnostics: list[tuple[float, Any]],
                 status_name: str = STATUS_NAMES["sim"]) -> dict[str, str]:
    """The robot's own last report: commands, rejected, clipped, gaps (whole run)."""
    for _, msg in reversed(diagnostics):
        for status in msg.status:
            if status.name == status_name:
                return {kv.key: kv.value for kv in status.values}
    return {}


ODOMETRY = "/cdpr/odometry"
"""sim_node's pose and twist beside each state (the box's orientation on MuJoCo); the servo
robot side has no orientation to publish, so its bag has none."""


def recorded_topics(policy: str) -> list[str]:
    """What the demo's bag holds: the robot's loop (with the end effector's odometry), the
    setpoints, the switch and every controller's own output behind the arbiter."""
    return ["/cdpr/state", ODOMETRY, "/cdpr/cable_forces", "/cdpr/setpoint",
            "/cdpr/active_controller", "/cdpr/pid/cable_forces", f"/cdpr/{policy}/cable_forces"]


def expected_topics(policy: str, robot: str) -> list[str]:
    """The recorded topics some node of the ``robot`` side's graph publishes."""
    return [t for t in recorded_topics(policy) if robot == "sim" or t != ODOMETRY]


def fresh_bag_path(out: Path) -> Path:
    """``<out>/bag``, with the bag of an earlier run removed (the demo owns its out folder)."""
    bag = out / "bag"
    if bag.is_symlink() or bag.is_file():
        bag.unlink()
    elif bag.is_dir():
        shutil.rmtree(bag)
    return bag


def latest_values(diagnostics: list[tuple[float, Any]], name: str) -> dict[str, str] | None:
    """The key/values of the newest ``/diagnostics`` status called ``name``, or None."""
    for _, msg in reversed(diagnostics):
        for status in msg.status:
            if status.name == name:
                return {kv.key: kv.value for kv in status.values}
    return None


def recorder_topics(client: Any, topics: list[str], node: str = "bag_recorder") -> set[str]:
    """Which of ``topics`` the recorder node has subscribed to (as this client sees it)."""
    return {t for t in topics
            if any(info.node_name == node
                   for info in client.node.get_subscriptions_info_by_topic(t))}


def unready(diagnostics: list[tuple[float, Any]], controllers: list[str], recording: set[str],
            recorded: list[str]) -> list[str]:
    """What keeps the graph from starting a segment, one line each (empty: ready): a controller
    that has not reported, or whose own view lacks a state or setpoint publisher, and any of
    ``recorded`` the recorder has not subscribed to yet."""
    missing = []
    for node in controllers:
        values = latest_values(diagnostics, f"cdpr/{node}")
        if values is None:
            missing.append(f"{node}: no diagnostics yet")
            continue
        for key in ("state_publishers", "setpoint_publishers"):
            if int(values.get(key, "0")) < 1:
                missing.append(f"{node}: {key} {values.get(key, 'not reported')}")
    missing += [f"bag_recorder: not subscribed to {t}" for t in recorded if t not in recording]
    return missing


def plot(path: Path, rows: list[dict]) -> None:
    """Per segment the path against the reference (top) and the error over time (bottom)."""
    plt = pyplot()
    fig, axes = plt.subplots(2, len(rows), figsize=(4.2 * len(rows), 7.5), squeeze=False)
    for i, row in enumerate(rows):
        data = row["_plot"]
        if not data["errors"]:
            continue
        ref, act = np.array(data["refs"]), np.array(data["actual"])
        ax = axes[0, i]
        ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1, label="reference")
        ax.plot(act[:, 0], act[:, 1], lw=1, label="robot")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{row['controller']} / {row['trajectory']}")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.legend(fontsize=8)
        ax.grid(True)
        ax = axes[1, i]
        ax.plot(data["times"], np.array(data["errors"]) * 1000)
        ax.set_xlabel("time in segment (s)")
        ax.set_ylabel("|p - p_ref| (mm)")
        ax.grid(True)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def port_free(port: int) -> bool:
    """Whether a TCP server could listen on 127.0.0.1:``port`` now (0: always)."""
    import socket

    with socket.socket() as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def bridge_url(log: Path | None) -> str | None:
    """The WebSocket URL foxglove_bridge logged on start, once it has."""
    if log is None or not log.is_file():
        return None
    found = re.search(r"Foxglove WebSocket on (ws://\S+);", log.read_text(errors="replace"))
    return found.group(1) if found else None


@dataclass
class Streams:
    """What the demo's client collects, each a list of (monotonic receive time, message) that
    fills while the graph runs."""

    states: list[tuple[float, Any]]
    commands: list[tuple[float, Any]]
    setpoints: list[tuple[float, Any]]
    diagnostics: list[tuple[float, Any]]

    @classmethod
    def subscribe(cls, client: GraphClient) -> Streams:
        """Subscribe ``client`` to the robot's state, the commands it applies, the setpoints
        and /diagnostics (deep reliable queues: nothing of the run is dropped)."""
        from cdpr_msgs.msg import CableForces, EndEffectorState, TrajectorySetpoint
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        deep = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
        return cls(states=client.collect(EndEffectorState, "cdpr/state", deep),
                   commands=client.collect(CableForces, "cdpr/cable_forces", deep),
                   setpoints=client.collect(TrajectorySetpoint, "cdpr/setpoint", deep),
                   diagnostics=client.collect(DiagnosticArray, "/diagnostics", deep))


def sim_plant_params(robot: str, plant: str, mujoco_model: str) -> dict[str, str]:
    """The sim_node parameters that pick its plant (none for the point mass, the default);
    a plant is the simulated robot's: refused with the servo side."""
    if plant not in SIM_PLANTS:
        raise ValueError(f"plant {plant!r}: expected one of {', '.join(SIM_PLANTS)}")
    if mujoco_model and plant != "mujoco":
        raise ValueError(f"a MuJoCo model ({mujoco_model}) needs plant mujoco, not {plant}")
    if plant == "point":
        return {}
    if robot != "sim":
        raise ValueError(f"plant {plant} is sim_node's: the {robot} robot side has its own")
    return {"plant": plant, **({"mujoco_model": mujoco_model} if mujoco_model else {})}


def start_nodes(graph: Graph, out: Path, bag: Path, policy: str, rate: float, robot: str,
                foxglove_port: int, sim_params: dict[str, str] | None = None
                ) -> tuple[NodeProcess, NodeProcess | None]:
    """Start the recorder (into ``bag``), the robot side (sim_node with ``sim_params`` over
    the params file), both controllers at ``rate`` Hz, the trajectory publisher, the arbiter
    and, if its port is free, foxglove_bridge: (recorder, bridge or None)."""
    logs = out / "logs"
    common: dict[str, Any] = {"params_file": config_dir() / "demo.yaml", "log_dir": logs}
    # first in, last out: Graph stops in reverse order (SIGINT first), so the recorder
    # closes its bag once every other node has stopped
    recorder = graph.add(NodeProcess("bag_recorder", log_dir=logs, params={
        "topics": recorded_topics(policy), "output": str(bag), "storage": "mcap",
        "repeat_transient_local": True}))
    plant: dict[str, Any] = {"params": sim_params} if sim_params else {}  # sim only
    for node in robot_side_nodes(robot, **common, **plant):
        graph.add(node)
    graph.add(NodeProcess("pid_controller", params={"control_rate": rate}, **common))
    graph.add(NodeProcess("policy_controller", node_name=policy,
                          params={"policy": policy, "controller_name": policy,
                                  "output_topic": f"cdpr/{policy}/cable_forces",
                                  "control_rate": rate}, **common))
    graph.add(NodeProcess("trajectory_publisher", **common))
    graph.add(NodeProcess("command_arbiter", params={"controllers": ["pid", policy]}, **common))
    if foxglove_port < 0:
        return recorder, None
    if not port_free(foxglove_port):
        print(f"live view off: port {foxglove_port} on 127.0.0.1 is in use "
              "(--foxglove-port 0 takes a free one)", file=sys.stderr)
        return recorder, None
    return recorder, graph.add(NodeProcess("foxglove_bridge", log_dir=logs,
                                           params={"port": foxglove_port}))


def wait_for_inputs(client: GraphClient, graph: Graph, streams: Streams, policy: str,
                    robot: str) -> None:
    """Wait until the robot and the controllers run, then until every controller has
    discovered the trajectory_publisher and the robot itself (its own view, in its
    diagnostics: what this client or the graph sees says nothing about it) and the recorder has
    subscribed to every recorded topic. Started earlier, a controller that has not yet found
    cdpr/setpoint holds still: PID held 0.8 to 3 s of the first circle in 2 of 3 runs (29 and
    88 mm RMS)."""
    wait_until(lambda: len(streams.commands) > 5 and len(streams.states) > 5, 60,
               "the graph to come up", graph)
    topics = expected_topics(policy, robot)

    def missing() -> list[str]:
        return unready(streams.diagnostics, ["pid_controller", policy],
                       recorder_topics(client, topics), topics)

    wait_until(lambda: not missing(), 60, "every node to discover its inputs", graph,
               describe=lambda: "; ".join(missing()))


def announce_live_view(bridge: NodeProcess, graph: Graph) -> None:
    """Wait for foxglove_bridge's URL in its log and print how to open the live view."""
    wait_until(lambda: bridge_url(bridge.log_path) is not None, 30,
               "foxglove_bridge's URL in its log", graph)
    url = bridge_url(bridge.log_path)
    print(f"live view: open https://app.foxglove.dev/?ds=foxglove-websocket&ds.url={url}"
          f" (or Foxglove desktop: Open connection, Foxglove WebSocket, {url}); "
          f"3D panel topic /cdpr/scene")


def move_to_start(client: GraphClient, streams: Streams, seg: Segment) -> None:
    """Bring the robot to where ``seg`` starts (with PID, not scored) unless it is within
    2 cm of it."""
    from cdpr_ros.ros.conversions import xyz

    start = make_timed(seg.trajectory, period=seg.period).start
    if np.linalg.norm(xyz(streams.states[-1][1].position) - start) <= 0.02:
        return
    client.set_parameters("command_arbiter", {"active_controller": "pid"})
    client.set_parameters("trajectory_publisher", {
        "trajectory": "point", "goal": start.tolist(), "period": 3.0, "running": True})
    print(f"  {'pid':>12} to the start of {seg.trajectory} (3.0 s, not scored)")
    time.sleep(3.5)


def start_segment(client: GraphClient, graph: Graph, streams: Streams, seg: Segment) -> int:
    """Switch the arbiter to ``seg``'s controller and start its trajectory: the stamp (ROS
    time, ns) of the trajectory's first setpoint."""
    from cdpr_ros.ros.conversions import stamp_to_ns

    result = client.set_parameters("command_arbiter", {"active_controller": seg.controller})
    if not result[0][0]:
        raise RuntimeError(f"switch to {seg.controller} refused: {result[0][1]}")
    setpoints = streams.setpoints
    before = setpoints[-1][1].segment if setpoints else -1
    result = client.set_parameters("trajectory_publisher", {
        "trajectory": seg.trajectory, "period": seg.period, "running": True})
    if not all(ok for ok, _ in result):
        raise RuntimeError(f"trajectory {seg.trajectory} refused: {result}")

    def first_new() -> Any:
        return next((m for _, m in reversed(setpoints)
                     if m.segment > before and m.trajectory == seg.trajectory and m.index == 0),
                    None)

    wait_until(lambda: first_new() is not None, 10, "the new setpoints", graph)
    return int(stamp_to_ns(first_new().header.stamp))


def drive_segments(client: GraphClient, graph: Graph, streams: Streams,
                   segments: list[Segment], settle: float = 2.0) -> list[tuple[int, float]]:
    """Run each segment in turn, its trajectory and ``settle`` s more: per segment the stamp of
    its first setpoint (ns) and when it ended (monotonic s, before the next request: what
    follows belongs to the next one)."""
    bounds = []
    for seg in segments:
        move_to_start(client, streams, seg)
        t0 = start_segment(client, graph, streams, seg)
        length = make_timed(seg.trajectory, period=seg.period).duration + settle
        print(f"  {seg.controller:>12} on {seg.trajectory:<8} ({length:.1f} s)", flush=True)
        end = time.monotonic() + length
        while time.monotonic() < end:
            graph.check_running()
            time.sleep(0.1)
        bounds.append((t0, time.monotonic()))
    return bounds


def print_table(rows: list[dict]) -> None:
    """The per-segment table: rate, timed RMS / max (mm), commands and gaps."""
    print()
    print(f"| {'controller':<12} | {'trajectory':<10} | rate (Hz) | RMS (mm) | max (mm) | "
          f"commands | gaps |")
    print("|" + "---|" * 7)
    for r in rows:
        rms = "-" if r["rms_m"] is None else f"{r['rms_m'] * 1000:.2f}"
        mx = "-" if r["max_m"] is None else f"{r['max_m'] * 1000:.2f}"
        print(f"| {r['controller']:<12} | {r['trajectory']:<10} | {r['control_rate_hz']:9.1f} | "
              f"{rms:>8} | {mx:>8} | {r['commands']:8d} | {r['gaps']:4d} |")


def report(out: Path, rows: list[dict], robot: str, diagnostics: list[tuple[float, Any]],
           bag: Path | None) -> None:
    """Print the table, write ``<out>/tracking.png`` and ``<out>/summary.json`` (``bag``:
    the recording, None if there is none) and print the robot's counters of the run."""
    print_table(rows)
    plot(out / "tracking.png", rows)
    counters = sim_counters(diagnostics, STATUS_NAMES[robot])
    summary = {"segments": [{k: v for k, v in r.items() if not k.startswith("_")}
                            for r in rows],
               "robot_side": robot, "robot": counters, "bag": None if bag is None else str(bag)}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"\n{STATUS_NAMES[robot]} over the whole run: {counters.get('commands')} commands, "
          f"{counters.get('gaps')} gaps, {counters.get('rejected')} rejected, "
          f"{counters.get('clipped')} clipped")
    print(f"wrote {out / 'summary.json'} and {out / 'tracking.png'}")
    if bag is not None:
        print(f"bag: {bag}  (.venv/bin/cdpr-bag info {bag})")


def run(out: Path, policy: str = "ppo_residual", duration: float = 60.0,
        rate: float = 10.0, robot: str = "sim", foxglove_port: int = 8765,
        plant: str = "point", mujoco_model: str = "") -> int:
    """One demo run into ``out``: about ``duration`` s of segments (``policy`` for the swap,
    controllers at ``rate`` Hz, the robot side ``robot``: sim or servo, foxglove_bridge on
    ``foxglove_port``: 0 any free port, -1 none; the sim's ``plant``: point or mujoco, with
    ``mujoco_model`` a user's MJCF mapping); prints the report and returns 0."""
    from cdpr_ros.ros.conversions import stamp_to_ns, xyz

    if robot not in STATUS_NAMES:
        raise ValueError(f"robot side {robot!r}: expected one of {', '.join(STATUS_NAMES)}")
    sim_params = sim_plant_params(robot, plant, mujoco_model)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    bag = fresh_bag_path(out)
    segments = default_segments(policy, duration)
    print(f"cdpr_ros demo: {len(segments)} segments, about {duration:.0f} s; logs in {out}")
    with GraphClient("cdpr_demo") as client, Graph() as graph:
        streams = Streams.subscribe(client)
        recorder, bridge = start_nodes(graph, out, bag, policy, rate, robot, foxglove_port,
                                       sim_params)
        wait_for_inputs(client, graph, streams, policy, robot)
        side = (f"sim_node ({plant} plant)" if robot == "sim"
                else "servo_driver + state_estimator")
        print(f"graph up: {side}, pid_controller, policy_controller "
              f"({policy}), trajectory_publisher, command_arbiter; recording {bag}")
        if bridge is not None:
            announce_live_view(bridge, graph)
        bounds = drive_segments(client, graph, streams, segments)
        time.sleep(0.3)
        graph.stop()
    recorded = bool(recorder.proc and recorder.proc.returncode == 0
                    and (bag / "metadata.yaml").is_file())
    if not recorded:
        print(f"warning: bag_recorder failed, no bag (see {recorder.log_path})", file=sys.stderr)
    states = {stamp_to_ns(m.header.stamp): xyz(m.position) for _, m in streams.states}
    rows = [segment_metrics(seg, t0, t1, states, streams.commands, streams.diagnostics, rate,
                            STATUS_NAMES[robot])
            for seg, (t0, t1) in zip(segments, bounds, strict=True)]
    report(out, rows, robot, streams.diagnostics, bag if recorded else None)
    return 0
