"""Clean stops (issue #22): every executable of setup.py exits 0 within 5 s of SIGINT and of
SIGTERM, with no traceback, its bag or bus closed.

Each executable runs twice, once per signal, and is signalled only once it is really up: a node
once it answered a parameter call (the servo driver once active, torque on, over the Dynamixel
emulator), a CLI once it is doing its real work. The 5 s are from the signal to the exit.

They run from the venv's console scripts: the same setup.py entry points a colcon install
makes (tests/test_colcon.py builds that install once for its own module and checks its nodes
start from it and exit 0 on SIGINT); building it again here would take longer than the whole
of this test.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import yaml
from _dynamixel_emulator import DynamixelEmulator
from _install_helpers import console_scripts
from test_servo_driver import START, transition

from cdpr_ros.bags import BagReader, BagWriter, MessageDefinitions, TopicSpec
from cdpr_ros.hardware.dynamixel_table import ADDR_TORQUE_ENABLE
from cdpr_ros.orchestration.graph import GraphClient, NodeProcess, executable

pytestmark = pytest.mark.ros

STOP_S = 5.0  # the bound, from the signal to the exit
UP_S = 120.0  # every node at once on a loaded 2-core machine
SIGNALS = (signal.SIGINT, signal.SIGTERM)
STACKS = ("Traceback", "Error occurred at:")  # Python's; rclpy's executors' (with a FATAL)
IDS = (1, 2, 3, 4)
CLIS = ("cdpr-eval", "cdpr-train", "cdpr-bag")
COMPOSED = ("sim_node", "pid_controller", "trajectory_publisher", "bag_recorder")
PLAYED = "/clean_stop/text"
SLOW_SIM = {"physics_rate": 200.0, "state_rate": 20.0, "marker_rate": 0.0}


@dataclass
class Run:
    """One executable under one signal."""

    exe: str
    sig: signal.Signals
    proc: Any  # NodeProcess or subprocess.Popen
    namespace: str = ""
    nodes: tuple[str, ...] = ()
    log: Path | None = None
    stderr: Path | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    sent: float | None = None
    took: float | None = None
    returncode: int | None = None

    @property
    def popen(self) -> subprocess.Popen:
        return self.proc.proc if isinstance(self.proc, NodeProcess) else self.proc

    def output(self) -> str:
        paths = [p for p in (self.log, self.stderr) if p is not None and p.is_file()]
        return "\n".join(p.read_text(errors="replace") for p in paths)

    def signal(self) -> None:
        assert self.popen.poll() is None, f"{self} ended before its signal:\n{self.output()}"
        self.sent = time.monotonic()
        self.popen.send_signal(self.sig)

    def stop(self, then: Callable[[], object] = lambda: None) -> None:
        """Signal, call ``then``, wait for the exit."""
        self.signal()
        then()
        wait_for_exits([self])

    def __str__(self) -> str:
        return f"{self.exe} ({self.sig.name})"


def wait_for_exits(runs: list[Run], poll: float = 0.01) -> None:
    """Watch the signalled ``runs`` together until each exits or is STOP_S past its signal;
    each exit's time from its signal is recorded (not asserted)."""
    waiting = list(runs)
    while waiting:
        now = time.monotonic()
        for run in list(waiting):
            assert run.sent is not None
            if (code := run.popen.poll()) is not None:
                run.returncode, run.took = code, now - run.sent
                waiting.remove(run)
            elif now - run.sent > STOP_S:
                waiting.remove(run)
        time.sleep(poll)


def clean_exit_errors(run: Run) -> list[str]:
    out = run.output()
    errors = []
    if run.took is None:
        errors.append(f"{run}: still running {STOP_S} s after the signal")
    elif run.returncode != 0:
        errors.append(f"{run}: exit code {run.returncode} after {run.took:.2f} s")
    if any(stack in out for stack in STACKS):
        errors.append(f"{run}: a traceback in its output")
    return errors + ([f"--- {run}\n{out[-3000:]}"] if errors else [])


def kill(runs: list[Run]) -> None:
    for run in runs:
        if run.popen.poll() is None:
            run.popen.kill()
            run.popen.wait()


# --------------------------------------------------------------------------------- the nodes

def write_bag(path: Path) -> None:
    """A small bag for the player: 20 strings over 1 s."""
    defs = MessageDefinitions()
    text, rihs01 = defs.get("std_msgs/msg/String")
    store = defs.typestore
    writer = BagWriter(path)
    writer.add_topic(TopicSpec(PLAYED, "std_msgs/msg/String", text, rihs01))
    for i in range(20):
        raw = bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](f"m{i}"),
                                        "std_msgs/msg/String"))
        writer.write(PLAYED, 1_000_000_000 + i * 50_000_000, raw)
    writer.close()


def node_kwargs(exe: str, tag: str, tmp: Path, emulator: DynamixelEmulator) -> dict[str, Any]:
    if exe == "sim_node":
        return {"params": SLOW_SIM}
    if exe == "bag_recorder":  # the player's topic and the sim's (of its signal)
        return {"params": {"output": str(tmp / f"bag_{tag}"), "topics": [PLAYED],
                           "regex": f"/clean_sim_node_{tag}/.*"}}
    if exe == "bag_player":
        return {"params": {"bag": str(tmp / "play"), "loop": True}}
    if exe == "foxglove_bridge":
        return {"params": {"port": 0}}
    if exe == "servo_driver":
        config = tmp / f"servo_bus_{tag}.yaml"
        config.write_text(yaml.safe_dump({"port": emulator.port, "ids": list(IDS),
                                          "current_limit": 1.0, "latency_timer_ms": 100.0}))
        return {"params": {"bus": "dynamixel", "bus_config": str(config),
                           "initial_position": START, "state_rate": 20.0,
                           "command_timeout": 5.0}}
    return {}


def start_nodes(tmp: Path, env: dict[str, str],
                emulators: dict[signal.Signals, DynamixelEmulator]) -> list[Run]:
    nodes = sorted(set(console_scripts()) - set(CLIS) - {"compose"})
    runs = []
    for sig in SIGNALS:
        tag = sig.name.lower()
        for exe in [*nodes, "compose"]:
            ns = f"/clean_{exe}_{tag}"
            common = {"env": env, "log_dir": tmp / tag, "remaps": {"__ns": ns}}
            if exe == "compose":
                params: dict[str, Any] = {"sim_node": SLOW_SIM, "bag_recorder": {
                    "output": str(tmp / f"bag_composed_{tag}"), "regex": f"{ns}/.*"}}
                params_file = tmp / f"compose_{tag}.yaml"  # sections by namespaced name
                params_file.write_text(yaml.safe_dump(
                    {f"{ns}/{name}": {"ros__parameters": values}
                     for name, values in params.items()}))
                proc = NodeProcess(exe, arguments=COMPOSED, params_file=params_file, **common)
            else:
                proc = NodeProcess(exe, **common, **node_kwargs(exe, tag, tmp, emulators[sig]))
            runs.append(Run(exe, sig, proc.start(), ns, COMPOSED if exe == "compose" else (exe,),
                            log=proc.log_path))
    return runs


def wait_up(client: GraphClient, runs: list[Run]) -> None:
    """Every node answers a parameter call; the servo drivers are then made active."""
    end = time.monotonic() + UP_S
    for run in runs:
        for node in run.nodes:
            while True:
                assert run.popen.poll() is None, f"{run} exited:\n{run.output()}"
                left = end - time.monotonic()
                assert left > 0, f"{run}: {node} not up within {UP_S} s:\n{run.output()}"
                try:
                    client.get_parameters(f"{run.namespace}/{node}", ["use_sim_time"],
                                          timeout=min(left, 5.0))
                    break
                except TimeoutError:
                    continue
    for run in runs:
        if run.exe == "servo_driver":
            node = f"{run.namespace[1:]}/servo_driver"
            assert transition(client, "configure", node), run.output()
            assert transition(client, "activate", node), run.output()


def torque(emulator: DynamixelEmulator) -> list[int]:
    return [emulator.get(i, ADDR_TORQUE_ENABLE, 1) for i in IDS]


def bag_errors(run: Run, bag: Path) -> list[str]:
    """The recorder's bag is complete: metadata.yaml lists the splits, all of it readable."""
    meta_file = bag / "metadata.yaml"
    if not meta_file.is_file():
        return [f"{run}: no {meta_file}"]
    meta = yaml.safe_load(meta_file.read_text())["rosbag2_bagfile_information"]
    listed = [f["path"] for f in meta["files"]]
    on_disk = sorted(p.name for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
    if not listed or sorted(listed) != on_disk:
        return [f"{run}: metadata.yaml lists {listed}, the folder holds {on_disk}"]
    with BagReader(bag) as reader:
        read = sum(1 for _ in reader.messages())
    if read != meta["message_count"] or read == 0:
        return [f"{run}: {read} messages read, metadata.yaml says {meta['message_count']}"]
    if (bag / ".active").exists():
        return [f"{run}: {bag / '.active'} left behind"]
    return []


@pytest.mark.slow
def test_every_node_stops_cleanly_on_sigint_and_sigterm(tmp_path, ros_env):
    write_bag(tmp_path / "play")
    with (DynamixelEmulator(IDS) as emu_int, DynamixelEmulator(IDS) as emu_term,
          GraphClient("clean_stop_client") as client):
        emulators = {signal.SIGINT: emu_int, signal.SIGTERM: emu_term}
        runs = start_nodes(tmp_path, ros_env, emulators)
        try:
            wait_up(client, runs)
            for emu in emulators.values():
                assert torque(emu) == [1] * len(IDS)  # active: torque on, drums held
            time.sleep(1.0)  # the recorders subscribed, the player looping: real traffic
            # Pairs (the SIGINT and the SIGTERM run of one executable) at a time: the bound is
            # for one stop, not for the whole graph stopping on two cores.
            for exe in sorted({run.exe for run in runs}):
                pair = [r for r in runs if r.exe == exe]
                for run in pair:
                    run.signal()
                wait_for_exits(pair)
        finally:
            kill(runs)
        errors = [e for run in runs for e in clean_exit_errors(run)]
        for run in runs:
            tag = run.sig.name.lower()
            if run.exe == "bag_recorder":
                errors += bag_errors(run, tmp_path / f"bag_{tag}")
            elif run.exe == "compose":
                errors += bag_errors(run, tmp_path / f"bag_composed_{tag}")
            elif run.exe == "servo_driver" and torque(emulators[run.sig]) != [0] * len(IDS):
                errors.append(f"{run}: torque still on after the exit "
                              f"{torque(emulators[run.sig])}:\n{run.output()[-2000:]}")
    assert not errors, "\n".join(errors)


# The signal at a given moment of a real runner, held there until the signal is sent (the
# file argv[2] appears): while the node is being made (a policy loading, a kernel compiling),
# or while one of its callbacks runs, which then publishes. rclpy's own handlers shut the
# context down under both: the node's making fails ("rclpy.init() has not been called"), the
# publish fails (the EventsExecutor logs it FATAL with its stack), SIGINT raises
# KeyboardInterrupt in the callback.
AT_A_MOMENT = textwrap.dedent("""
    import os, sys, time
    from rclpy.node import Node
    from std_msgs.msg import String
    from cdpr_ros.ros.runner import run_node

    def hold(what):
        print(what, flush=True)
        while not os.path.exists(sys.argv[2]):
            time.sleep(0.01)

    def factory():
        if sys.argv[1] == "starting":
            hold("making the node")
        node = Node("at_a_moment")
        pub = node.create_publisher(String, "at_a_moment", 10)

        def tick():
            hold("in a callback")
            pub.publish(String(data="tick"))

        if sys.argv[1] == "callback":
            node.create_timer(0.01, tick)
        return node

    sys.exit(run_node(factory, ["at_a_moment"]))
""")


@pytest.mark.parametrize("sig", SIGNALS, ids=[s.name for s in SIGNALS])
@pytest.mark.parametrize("when, line", [("starting", "making the node"),
                                        ("callback", "in a callback")])
def test_a_node_stopped_at_any_moment_exits_cleanly(when, line, sig, tmp_path, ros_env):
    log, go = tmp_path / "node.log", tmp_path / "go"
    with log.open("wb") as out:
        proc = subprocess.Popen([sys.executable, "-c", AT_A_MOMENT, when, str(go)],
                                env=ros_env, stdout=out, stderr=subprocess.STDOUT)
    run = Run(f"node {when}", sig, proc, log=log)
    try:
        end = time.monotonic() + UP_S
        while line not in log.read_text():
            assert proc.poll() is None and time.monotonic() < end, run.output()
            time.sleep(0.02)
        time.sleep(0.1)  # the signal lands where the line was printed, not in the print
        run.stop(then=go.touch)
    finally:
        kill([run])
    errors = clean_exit_errors(run)
    assert not errors, "\n".join(errors)


# A GraphClient (foxglove_bridge's parameter and service calls) in a process that keeps
# rclpy's signal handlers: they shut every context down, the client's private one too, while
# its spin thread waits in the executor (the traceback, ExternalShutdownException).
CLIENT = textwrap.dedent("""
    import time
    import rclpy
    from cdpr_ros.orchestration.graph import GraphClient

    rclpy.init()
    client = GraphClient("clean_stop_client_process")
    print("client up", flush=True)
    try:
        while rclpy.ok():
            time.sleep(0.01)
    except KeyboardInterrupt:  # SIGINT: rclpy's handler calls Python's too
        pass
    client.close()
""")


@pytest.mark.parametrize("sig", SIGNALS, ids=[s.name for s in SIGNALS])
def test_a_graph_client_stopped_by_rclpy_signal_handlers_is_quiet(sig, tmp_path, ros_env):
    log = tmp_path / "client.log"
    with log.open("wb") as out:
        proc = subprocess.Popen([sys.executable, "-c", CLIENT], env=ros_env, stdout=out,
                                stderr=subprocess.STDOUT)
    run = Run("graph client", sig, proc, log=log)
    try:
        end = time.monotonic() + UP_S
        while "client up" not in log.read_text():
            assert proc.poll() is None and time.monotonic() < end, run.output()
            time.sleep(0.02)
        time.sleep(0.2)  # its spin thread in the executor's wait
        run.stop()
    finally:
        kill([run])
    errors = clean_exit_errors(run)
    assert not errors, "\n".join(errors)


# ---------------------------------------------------------------------------------- the CLIs

def bag_folder(path: Path, copies: int) -> None:
    """A bag of ``copies`` identical splits (hard links of one): reindex reads every one."""
    defs = MessageDefinitions()
    text, rihs01 = defs.get("std_msgs/msg/String")
    store = defs.typestore
    writer = BagWriter(path)
    writer.add_topic(TopicSpec("/t", "std_msgs/msg/String", text, rihs01))
    raw = bytes(store.serialize_cdr(store.types["std_msgs/msg/String"]("x"),
                                    "std_msgs/msg/String"))
    for i in range(20_000):
        writer.write("/t", i, raw)
    writer.close()
    first = path / f"{path.name}_0.mcap"
    for k in range(1, copies):
        os.link(first, path / f"{path.name}_{k}.mcap")


def open_files(pid: int) -> set[str]:
    try:
        return {os.readlink(fd) for fd in Path(f"/proc/{pid}/fd").iterdir()}
    except OSError:
        return set()


def start_cli(exe: str, sig: signal.Signals, tmp: Path, env: dict[str, str]) -> Run:
    tag = f"{exe}_{sig.name.lower()}"
    if exe == "cdpr-bag":
        bag = tmp / f"bag_{tag}"
        bag_folder(bag, copies=400)
        args = ["reindex", str(bag)]
    elif exe == "cdpr-eval":
        args = ["sweep", "--controllers", "pid", "--out", str(tmp / tag)]
        # its progress bar drawn into the log as on a terminal, where the runs done show
        env = dict(env, TTY_COMPATIBLE="1", COLUMNS="200")
    else:
        args = ["--algo", "ppo", "--n-envs", "128", "--steps", "100000000", "--no-finetune",
                "--no-progress", "--out", str(tmp / f"{tag}_policies"),
                "--log-dir", str(tmp / f"{tag}_log")]
    log, stderr = tmp / f"{tag}.out", tmp / f"{tag}.err"
    with log.open("wb") as out, stderr.open("wb") as err:
        proc = subprocess.Popen([str(executable(exe)), *args], env=env, stdout=out, stderr=err,
                                cwd=tmp, start_new_session=True)
    run = Run(exe, sig, proc, log=log, stderr=stderr)
    if exe == "cdpr-bag":
        run.extra["bag"] = tmp / f"bag_{tag}"
        run.extra["before"] = sorted(p.name for p in (tmp / f"bag_{tag}").iterdir())
        run.extra["metadata"] = (tmp / f"bag_{tag}" / "metadata.yaml").read_bytes()
    return run


def working(run: Run, tmp: Path) -> bool:
    """The CLI is doing its real work (not importing): reading the bag's splits, sweeping,
    training (its first episodes logged)."""
    tag = f"{run.exe}_{run.sig.name.lower()}"
    if run.exe == "cdpr-bag":
        return any(name.endswith(".mcap") for name in open_files(run.popen.pid))
    if run.exe == "cdpr-eval":  # a run of the sweep done: its stage bar's count above 0
        return bool(run.log and re.search(r" [1-9]\d*/\d+ runs", run.log.read_text()))
    monitor = tmp / f"{tag}_log" / "monitor_main.monitor.csv"
    return monitor.is_file() and len(monitor.read_text().splitlines()) > 2


@pytest.mark.slow
def test_every_cli_stops_cleanly_on_sigint_and_sigterm(tmp_path, ros_env):
    """Interrupted, a CLI says so in one line and exits 0 (cdpr_ros/cli: the convention)."""
    runs = [start_cli(exe, sig, tmp_path, ros_env) for exe in CLIS for sig in SIGNALS]
    try:
        pending = list(runs)
        end = time.monotonic() + UP_S
        while pending:  # in turn, each signalled as soon as it is at work
            for run in list(pending):
                assert run.popen.poll() is None, f"{run} ended before its signal:\n{run.output()}"
                if working(run, tmp_path):
                    run.stop()
                    pending.remove(run)
            assert time.monotonic() < end, f"not at work within {UP_S} s: {pending}"
            time.sleep(0.05)
    finally:
        kill(runs)
    errors = [e for run in runs for e in clean_exit_errors(run)]
    for run in runs:
        err = run.stderr.read_text(errors="replace").strip() if run.stderr else ""
        if run.took is not None and err.splitlines()[-1:] != [
                f"{run.exe}: interrupted by {run.sig.name}"]:
            errors.append(f"{run}: stderr does not end with the one interrupted line: {err!r}")
        if run.exe == "cdpr-bag":  # interrupted before it wrote: the bag as it was
            bag = run.extra["bag"]
            if sorted(p.name for p in bag.iterdir()) != run.extra["before"] or (
                    (bag / "metadata.yaml").read_bytes() != run.extra["metadata"]):
                errors.append(f"{run}: the bag folder changed")
    assert not errors, "\n".join(errors)
