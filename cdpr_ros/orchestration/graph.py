"""Start and stop node processes and talk to a running graph (used by the demo and tests).

No ``launch`` here: each node is a separate process of its installed executable, given
``--ros-args`` (``-p``, ``--params-file``, ``-r``) exactly as ``ros2 run`` would. The client
side is an rclpy node in its own context, spun in a background thread.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import IO, Any

import yaml


def executable(name: str) -> Path:
    """Path of an installed cdpr_ros executable: beside this Python, else on PATH."""
    local = Path(sys.executable).parent / name
    if local.is_file():
        return local
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f"executable {name!r} not found (is cdpr_ros installed?)")
    return Path(found)


def param_arg(value: Any) -> str:
    """A value in the YAML form ``-p name:=value`` expects."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(param_arg(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return str(value)


class NodeProcess:
    """One node process. ``stop()`` sends SIGINT, then SIGTERM, then SIGKILL.

    ``prefix`` goes before the executable, e.g. ``["ip", "netns", "exec", "robot"]`` to run the
    node in a network namespace (a prefix that execs the command keeps the signals working);
    ``arguments`` between it and ``--ros-args`` (``compose``: the node names).
    """

    def __init__(self, name: str, *, params_file: Path | None = None,
                 params: dict[str, Any] | None = None, remaps: dict[str, str] | None = None,
                 node_name: str | None = None, env: dict[str, str] | None = None,
                 log_dir: Path | None = None, prefix: Sequence[str] = (),
                 arguments: Sequence[str] = ()) -> None:
        self.name = name
        args = [*prefix, str(executable(name)), *arguments, "--ros-args"]
        if node_name:
            args += ["-r", f"__node:={node_name}"]
        if params_file is not None:
            args += ["--params-file", str(params_file)]
        for key, value in (params or {}).items():
            args += ["-p", f"{key}:={param_arg(value)}"]
        for src, dst in (remaps or {}).items():
            args += ["-r", f"{src}:={dst}"]
        self.args = args
        self.env = dict(os.environ if env is None else env)
        self.log_path = None if log_dir is None else log_dir / f"{node_name or name}.log"
        self.proc: subprocess.Popen | None = None

    def start(self) -> NodeProcess:
        out: int | IO[bytes] = subprocess.DEVNULL
        if self.log_path is not None:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            out = self.log_path.open("wb")
        self.proc = subprocess.Popen(self.args, env=self.env, stdout=out,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        return self

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout: float = 5.0) -> int | None:
        if self.proc is None:
            return None
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.proc.poll() is not None:
                break
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                continue
        return self.proc.poll()

    def log(self) -> str:
        if self.log_path is None or not self.log_path.is_file():
            return ""
        return self.log_path.read_text(errors="replace")


class _NoAliases(yaml.SafeDumper):
    """rcl's params parser refuses YAML aliases: a value given twice is written twice."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def composed(params: dict[str, dict[str, Any]], params_file: Path, **kwargs: Any
             ) -> NodeProcess:
    """One ``compose`` process running the nodes named in ``params`` (node -> its parameters,
    in that order), the parameters written to ``params_file`` as one section per node."""
    sections = {name: {"ros__parameters": values} for name, values in params.items()}
    params_file.parent.mkdir(parents=True, exist_ok=True)
    params_file.write_text(yaml.dump(sections, Dumper=_NoAliases, sort_keys=False))
    return NodeProcess("compose", arguments=list(params), params_file=params_file, **kwargs)


class Graph:
    """A set of node processes, stopped together (reverse order) on exit."""

    def __init__(self) -> None:
        self.nodes: list[NodeProcess] = []

    def add(self, node: NodeProcess) -> NodeProcess:
        self.nodes.append(node.start())
        return node

    def check_running(self) -> None:
        dead = [n for n in self.nodes if not n.running]
        if dead:
            details = "\n".join(f"--- {n.name} (rc={n.proc.poll() if n.proc else None})\n"
                                f"{n.log()[-2000:]}" for n in dead)
            raise RuntimeError(f"node process(es) exited: {[n.name for n in dead]}\n{details}")

    def stop(self) -> dict[str, int | None]:
        return {n.name: n.stop() for n in reversed(self.nodes)}

    def __enter__(self) -> Graph:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


RESEND_S = 2.0
"""An unanswered idempotent request (the parameter services) is sent again this often."""


class GraphClient:
    """An rclpy node in a private context for observing and steering a running graph."""

    def __init__(self, name: str = "cdpr_graph_client", use_sim_time: bool = False) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from rclpy.signals import SignalHandlerOptions

        self.context = rclpy.Context()
        # No rclpy signal handlers: Ctrl-C must reach the caller as KeyboardInterrupt so that
        # it can stop the graph's processes.
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        if use_sim_time:
            self.node.set_parameters([Parameter("use_sim_time", value=True)])
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self._clients: dict[tuple[Any, str], Any] = {}
        self._between_spins: list[Callable[[], None]] = []
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException, ShutdownException

        while not self._stop and self.context.ok():
            with self.lock:
                actions, self._between_spins = self._between_spins, []
            for action in actions:
                action()
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except (ExternalShutdownException, ShutdownException):
                # The context went down while the executor waited: in a node process
                # (foxglove_bridge) rclpy's SIGINT / SIGTERM handler shuts every context
                # down, this private one too. The thread ends; the process is stopping.
                return

    def destroy_publisher(self, publisher: Any, timeout: float = 5.0) -> None:
        """Destroy ``publisher`` on the spin thread, between two spins. Destroyed from another
        thread while the executor waits on it, rclpy raises InvalidHandle in the spin thread
        (seen in CI: it ended the thread, and no service answer came back after that)."""
        done = threading.Event()

        def destroy() -> None:
            self.node.destroy_publisher(publisher)
            done.set()

        with self.lock:
            self._between_spins.append(destroy)
        if not done.wait(timeout):
            raise TimeoutError(f"publisher not destroyed within {timeout} s (spin thread gone?)")

    def collect(self, msg_type: Any, topic: str, qos: Any,
                stamp: bool = True) -> list[tuple[float, Any]]:
        """Subscribe; returns a list that fills with (monotonic receive time, msg)."""
        bucket: list[tuple[float, Any]] = []

        def on_msg(msg: Any) -> None:
            with self.lock:
                bucket.append((time.monotonic(), msg))

        with self.lock:
            self.node.create_subscription(msg_type, topic, on_msg, qos)
        return bucket

    def collect_sent(self, msg_type: Any, topic: str, qos: Any) -> list[tuple[float, Any, int]]:
        """Subscribe; returns a list that fills with (monotonic receive time, msg, the time
        its publisher sent it: the rmw's source timestamp, system clock ns). What a node did
        when, by its own clock, apart from how late this process took the message."""
        from cdpr_ros.ros.message_info import with_message_info

        bucket: list[tuple[float, Any, int]] = []

        def on_msg(msg: Any, info: Any) -> None:
            with self.lock:
                bucket.append((time.monotonic(), msg, int(info["source_timestamp"])))

        with self.lock:
            self.node.create_subscription(msg_type, topic, with_message_info(on_msg), qos)
        return bucket

    def publisher(self, msg_type: Any, topic: str, qos: Any) -> Any:
        with self.lock:
            return self.node.create_publisher(msg_type, topic, qos)

    def set_parameters(self, node: str, values: dict[str, Any],
                       timeout: float = 10.0) -> list[tuple[bool, str]]:
        """Set parameters of ``node`` through its SetParameters service: (ok, reason) each."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self._client(SetParameters, f"{node}/set_parameters", timeout)
        request = SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        result = self._call(client, request, timeout, resend=True)
        return [(r.successful, r.reason) for r in result.results]

    def get_parameters(self, node: str, names: Iterable[str], timeout: float = 10.0) -> list:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        client = self._client(GetParameters, f"{node}/get_parameters", timeout)
        result = self._call(client, GetParameters.Request(names=list(names)), timeout,
                            resend=True)
        return [parameter_value_to_python(v) for v in result.values]

    def list_parameters(self, node: str, timeout: float = 10.0) -> list[str]:
        """The names of every parameter ``node`` has (its ListParameters service)."""
        from rcl_interfaces.srv import ListParameters

        client = self._client(ListParameters, f"{node}/list_parameters", timeout)
        result = self._call(client, ListParameters.Request(), timeout, resend=True)
        return list(result.result.names)

    def trigger(self, service: str, timeout: float = 10.0) -> tuple[bool, str]:
        from std_srvs.srv import Trigger

        client = self._client(Trigger, service, timeout)
        result = self._call(client, Trigger.Request(), timeout)
        return result.success, result.message

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 10.0) -> Any:
        """Call service ``name`` of type ``srv_type`` with ``request``; the response."""
        return self._call(self._client(srv_type, name, timeout), request, timeout)

    def wait_for_service(self, srv_type: Any, name: str, timeout: float = 10.0) -> None:
        """Wait until service ``name`` is there. Its client is kept, so a later call to it
        (:meth:`set_parameters`, :meth:`get_parameters`, :meth:`trigger`) goes out at once:
        for a request that must be sent at a given moment."""
        self._client(srv_type, name, timeout)

    def _client(self, srv_type: Any, name: str, timeout: float) -> Any:
        """The kept client of ``name`` (created on first use), once the service is there."""
        with self.lock:
            client = self._clients.get((srv_type, name))
            if client is None:
                client = self._clients[(srv_type, name)] = self.node.create_client(
                    srv_type, name)
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {name} not available within {timeout} s")
        return client

    def _call(self, client: Any, request: Any, timeout: float, resend: bool = False) -> Any:
        """The answer to ``request`` within ``timeout`` s. ``resend`` (idempotent requests
        only: the parameter services): sent again every RESEND_S while unanswered, since a
        server that has not matched this client's reply reader yet answers into the void
        (rmw_fastrtps logs "failed to send response (timeout)" and the request is gone). On a
        timeout the error says what the graph shows of the server."""
        start = time.monotonic()
        futures = [client.call_async(request)]
        while not any(f.done() for f in futures):
            now = time.monotonic()
            if now - start > timeout:
                raise TimeoutError(f"no answer from {client.srv_name} within {timeout} s "
                                   f"({len(futures)} request(s) sent): "
                                   f"{self._server_state(client)}")
            if resend and now - start >= len(futures) * RESEND_S:
                futures.append(client.call_async(request))
            time.sleep(0.005)
        return next(f for f in futures if f.done()).result()

    def _server_state(self, client: Any) -> str:
        """What the graph shows of ``client``'s server: the service, its node."""
        node = client.srv_name.rsplit("/", 1)[0].lstrip("/")
        with self.lock:
            names = {n.lstrip("/") for n in self.node.get_fully_qualified_node_names()}
        return (f"the service is {'still' if client.service_is_ready() else 'no longer'} "
                f"listed, node /{node} {'is' if node in names else 'is not'} in the graph")

    def close(self) -> None:
        self._stop = True
        self.thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()

    def __enter__(self) -> GraphClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def wait_until(predicate: Callable[[], bool], timeout: float, what: str,
               graph: Graph | None = None, poll: float = 0.02,
               describe: Callable[[], str] | None = None) -> None:
    """Wait for ``predicate``; raise TimeoutError naming ``what`` (and dead nodes) if it fails,
    with ``describe()`` (what is still missing) appended."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        if graph is not None:
            graph.check_running()
        time.sleep(poll)
    detail = f": {describe()}" if describe is not None else ""
    raise TimeoutError(f"timed out after {timeout} s waiting for {what}{detail}")
