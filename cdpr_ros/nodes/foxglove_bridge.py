"""``foxglove_bridge``: the live graph in the Foxglove app, over a WebSocket (foxglove-sdk).

* **Topics.** Every topic in ``topics`` or matching ``regex`` (and not ``exclude``) becomes a
  channel as it appears in the graph: ``ros2msg`` schema (the full definition the bag code
  builds), the CDR bytes passed through as received (raw subscriptions, QoS adapted to the
  publishers as the bag recorder does), log time = receive time.
* **Scene.** ``/cdpr/scene`` (``foxglove.SceneUpdate``, ``scene_rate``): the frame, the cable
  exit points, each cable from its exit point to its attachment point, coloured by the tension
  the robot reports on ``cdpr/state`` (blue at ``tension_min``, red at ``tension_max``, magenta
  outside; below ``SLACK_TENSION``: slack, dashed, thin and white), the end effector (a box
  turned by the orientation on ``cdpr/odometry``, or a sphere for a point), the reference's
  last ``reference_duration`` s and the end effector's last ``trail_duration`` s.
* **Parameters** (capability): every node's parameters as ``/<node>.<parameter>``, e.g.
  ``/command_arbiter.active_controller``; a set goes to the node's own ``set_parameters``
  service, so a refusal keeps the old value and its reason comes back as an error status.
* **Services** (capability): the ``std_srvs/Trigger`` services named in ``services`` (start,
  stop, e-stop ...), called on the graph; a call to one that is not there is an error naming it.

Only ``host`` is listened on (127.0.0.1 by default: this machine only); the log says the URL.
"""

from __future__ import annotations

import json
import sys
import threading
from functools import partial
from typing import Any

import foxglove
from foxglove.websocket import Capability, ChannelView, Client, StatusLevel
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.subscription import Subscription
from std_srvs.srv import Trigger

from cdpr_ros.bags import (
    BagError,
    MessageDefinitions,
    TopicSelection,
    compile_regex,
    regex_error,
)
from cdpr_ros.model.robot import DEFAULT_ROBOT, load_robot
from cdpr_ros.orchestration.graph import GraphClient
from cdpr_ros.ros.contract import ODOMETRY_TOPIC, SETPOINT_TOPIC, STATE_TOPIC, adapted_qos
from cdpr_ros.ros.conversions import xyz
from cdpr_ros.ros.odometry import pose_of
from cdpr_ros.ros.params import Param, ParameterTable
from cdpr_ros.ros.runner import run_node
from cdpr_ros.ros.scheduling import SCHEDULING
from cdpr_ros.visualization.foxglove_scene import scene_update
from cdpr_ros.visualization.remote_parameters import coerce, parameter_name, split_name
from cdpr_ros.visualization.scene import SceneState

SCENE_TOPIC = "/cdpr/scene"
ODOMETRY_TYPE = "nav_msgs/msg/Odometry"  # the scene takes the orientation only from this type
SUBSCRIPTION_DEPTH = 10  # a viewer wants the newest; a slow client drops in the SDK's backlog
CALL_TIMEOUT = 3.0  # s for one parameter or service call on the graph
TRIGGER_RESPONSE = b"bool success\nstring message\n"
DEFAULT_SERVICES = ["/trajectory_publisher/start", "/trajectory_publisher/stop",
                    "/trajectory_publisher/restart", "/sim_node/estop", "/sim_node/reset_estop",
                    "/sim_node/reset"]

PARAMETERS = ParameterTable(
    Param("host", "127.0.0.1", "address the WebSocket server listens on (0.0.0.0: every "
          "interface)", read_only=True),
    Param("port", 8765, "WebSocket port (0: any free port; the log names it)", low=0,
          high=65535, read_only=True),
    Param("topics", ["/diagnostics"], "bridge these topics (relative names are taken from '/')",
          read_only=True),
    Param("regex", "/cdpr/.*", "also bridge topics whose full name matches this regex "
          "(re.fullmatch)", read_only=True),
    Param("exclude", "", "never bridge topics whose full name matches this regex",
          read_only=True),
    Param("scene_rate", 10.0, "rate of the 3D scene on /cdpr/scene", unit="Hz", low=0.1,
          high=100.0, read_only=True),
    Param("trail_duration", 5.0, "end-effector trail drawn", unit="s", low=0.0, high=600.0,
          read_only=True),
    Param("reference_duration", 60.0, "reference path drawn (recent setpoints)", unit="s",
          low=0.0, high=3600.0, read_only=True),
    Param("robot", DEFAULT_ROBOT, "robot description name or YAML path (the scene's geometry "
          "and tension limits)", read_only=True),
    Param("parameter_nodes", ".*", "nodes whose parameters a client sees and sets (regex on "
          "the fully qualified name)", read_only=True),
    Param("services", DEFAULT_SERVICES, "std_srvs/Trigger services a client can call",
          read_only=True),
    Param("discovery_period", 1.0, "time between polls of the ROS graph for new topics",
          unit="s", low=0.05, high=60.0, read_only=True),
) + SCHEDULING


class FoxgloveBridge(Node):
    """The WebSocket server, one channel per bridged topic, the scene timer."""

    def __init__(self) -> None:
        super().__init__("foxglove_bridge")
        values = PARAMETERS.declare(self, validate=_validate)
        self.selection = TopicSelection.of(values["topics"], values["regex"], False,
                                           values["exclude"])
        self.parameter_nodes = compile_regex(values["parameter_nodes"])
        robot = load_robot(values["robot"])
        self.frame_id = robot.frame_id
        self.lock = threading.Lock()  # the scene: written by callbacks, read by the timer
        self.scene = SceneState(robot, trail_duration=values["trail_duration"],
                                reference_duration=values["reference_duration"])
        self.defs = MessageDefinitions()
        self.channels: dict[str, foxglove.Channel] = {}
        self.subs: dict[str, Subscription] = {}
        self.skipped: set[str] = set()
        self.state_topic = self.resolve_topic_name(STATE_TOPIC)
        self.setpoint_topic = self.resolve_topic_name(SETPOINT_TOPIC)
        self.odometry_topic = self.resolve_topic_name(ODOMETRY_TOPIC)
        self.scene_channel = foxglove.channels.SceneUpdateChannel(SCENE_TOPIC)
        try:
            self.server = foxglove.start_server(
                name="cdpr_ros", host=values["host"], port=values["port"],
                capabilities=[Capability.Parameters, Capability.Services],
                server_listener=_Listener(self), supported_encodings=["cdr", "json"],
                services=[self._service(name) for name in values["services"]])
        except RuntimeError as exc:  # the SDK's FoxgloveError: a port in use, a bad address
            raise ValueError(f"cannot serve on {values['host']}:{values['port']}: "
                             f"{' '.join(str(exc).split())}") from None
        self.graph = GraphClient(f"{self.get_name()}_calls")  # parameter and service calls
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(values["discovery_period"], self._discover, clock=steady)
        self.create_timer(1.0 / values["scene_rate"], self._publish_scene, clock=steady)
        url = f"ws://{values['host']}:{self.server.port}"
        self.get_logger().info(f"Foxglove WebSocket on {url}; open {self.server.app_url()} "
                               f"(or the desktop app: Open connection, Foxglove WebSocket, "
                               f"{url})")
        self._discover()

    # -- topics -----------------------------------------------------------------------------

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or topic in self.skipped or not self.selection.wants(topic):
                continue
            if topic == SCENE_TOPIC:
                continue
            if len(types) != 1:
                self._skip(topic, f"it has {len(types)} types ({', '.join(types)})")
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if publishers:
                self._subscribe(topic, types[0], [p.qos_profile for p in publishers])

    def _subscribe(self, topic: str, msgtype: str, offered: list[Any]) -> None:
        try:
            msg_class, msgdef, _ = self.defs.installed(msgtype)
        except BagError as exc:
            self._skip(topic, str(exc))
            return
        channel = foxglove.Channel(topic, message_encoding="cdr", schema=foxglove.Schema(
            name=msgtype, encoding="ros2msg", data=msgdef.encode()))
        self.channels[topic] = channel
        decode = msg_class if topic in (self.state_topic, self.setpoint_topic) or (
            topic == self.odometry_topic and msgtype == ODOMETRY_TYPE) else None
        self.subs[topic] = self.create_subscription(
            msg_class, topic, partial(self._on_message, topic, decode=decode),
            adapted_qos(offered, SUBSCRIPTION_DEPTH), raw=True)
        self.get_logger().info(f"bridging {topic} [{msgtype}]")

    def _skip(self, topic: str, why: str) -> None:
        self.skipped.add(topic)
        self.get_logger().warning(f"not bridging {topic}: {why}")

    def _on_message(self, topic: str, data: bytes, decode: Any) -> None:
        now = self.get_clock().now().nanoseconds
        self.channels[topic].log(data, log_time=now)
        if decode is None:
            return
        msg = deserialize_message(data, decode)
        with self.lock:
            if topic == self.state_topic:
                self.scene.on_state(now * 1e-9, xyz(msg.position))
                if len(msg.tensions) == len(self.scene.robot.anchors):
                    # the state's tensions are the real ones at the end effector (MuJoCo) or
                    # the applied ones, which a point mass's rigid cables carry: both say slack
                    self.scene.on_tensions(msg.tensions, msg.tensions)
            elif topic == self.setpoint_topic:
                self.scene.on_setpoint(now * 1e-9, xyz(msg.position))
            elif topic == self.odometry_topic:
                try:
                    self.scene.on_orientation(pose_of(msg)[1])
                except ValueError as exc:  # a zero quaternion: keep the last orientation
                    self.get_logger().warning(f"{topic}: {exc}", throttle_duration_sec=10.0)

    def _publish_scene(self) -> None:
        now = self.get_clock().now().nanoseconds
        with self.lock:
            entities = self.scene.entities()
        self.scene_channel.log(scene_update(entities, now, self.frame_id), log_time=now)

    # -- parameters and services (called on the SDK's threads) -------------------------------

    def nodes(self) -> list[str]:
        """Fully qualified names of the nodes whose parameters are offered."""
        own = {self.get_fully_qualified_name(), self.graph.node.get_fully_qualified_name()}
        names = []
        for name, namespace in self.get_node_names_and_namespaces():
            full = f"{namespace.rstrip('/')}/{name}"
            if full in own or name.startswith("_"):
                continue
            if self.parameter_nodes is None or self.parameter_nodes.fullmatch(full):
                names.append(full)
        return sorted(set(names))

    def remote_parameters(self, names: list[str]) -> list[foxglove.Parameter]:
        """The named parameters (all of every offered node for none); unreachable nodes are
        reported as a warning status and left out."""
        wanted: dict[str, list[str]] = {}
        if not names:
            for node in self.nodes():
                try:
                    wanted[node] = self.graph.list_parameters(node, CALL_TIMEOUT)
                except (TimeoutError, RuntimeError) as exc:
                    self.status(StatusLevel.Warning, f"parameters of {node}: {exc}")
        else:
            for name in names:
                try:
                    node, parameter = split_name(name)
                except ValueError as exc:
                    self.status(StatusLevel.Error, str(exc))
                    continue
                wanted.setdefault(node, []).append(parameter)
        out = []
        for node, parameters in wanted.items():
            try:
                values = self._values(node, parameters)
            except (TimeoutError, RuntimeError) as exc:
                self.status(StatusLevel.Warning, f"parameters of {node}: {exc}")
                continue
            out += [foxglove.Parameter(parameter_name(node, p), value=v)
                    for p, v in values.items() if v is not None]
        return out

    def _values(self, node: str, parameters: list[str]) -> dict[str, Any]:
        """``node``'s values of ``parameters``. rclpy answers a request that holds one it
        cannot give (an empty array parameter) with no values at all: then one at a time,
        leaving out those it cannot give."""
        values = self.graph.get_parameters(node, parameters, CALL_TIMEOUT)
        if len(values) == len(parameters):
            return dict(zip(parameters, values, strict=True))
        out = {}
        for parameter in parameters:
            one = self.graph.get_parameters(node, [parameter], CALL_TIMEOUT)
            if one:
                out[parameter] = one[0]
        return out

    def set_remote_parameters(self, parameters: list[foxglove.Parameter]
                              ) -> list[foxglove.Parameter]:
        """Set each on its node; the values the nodes hold afterwards. A refusal (the node's
        reason, a bad name or type) is an error status naming the parameter."""
        for p in parameters:
            try:
                node, parameter = split_name(p.name)
                current = self._values(node, [parameter]).get(parameter)
                value = coerce(p.name, p.get_value(), current)
                ok, reason = self.graph.set_parameters(node, {parameter: value},
                                                       CALL_TIMEOUT)[0]
            except (ValueError, TimeoutError, RuntimeError) as exc:
                self.status(StatusLevel.Error, f"setting {p.name}: {exc}")
                continue
            if not ok:
                self.status(StatusLevel.Error, f"{p.name} refused by {node}: {reason}")
            else:
                self.get_logger().info(f"client set {p.name} = {value!r}")
        return self.remote_parameters([p.name for p in parameters])

    def status(self, level: StatusLevel, text: str) -> None:
        """A status message to every client, and the same line in the log."""
        (self.get_logger().error if level == StatusLevel.Error
         else self.get_logger().warning)(text)
        self.server.publish_status(text, level)

    def _service(self, name: str) -> foxglove.Service:
        schema = foxglove.ServiceSchema(
            name="std_srvs/srv/Trigger",
            request=foxglove.MessageSchema(encoding="cdr", schema=foxglove.Schema(
                name="std_srvs/srv/Trigger_Request", encoding="ros2msg", data=b"")),
            response=foxglove.MessageSchema(encoding="cdr", schema=foxglove.Schema(
                name="std_srvs/srv/Trigger_Response", encoding="ros2msg",
                data=TRIGGER_RESPONSE)))

        def handler(request: foxglove.ServiceRequest) -> bytes:
            try:
                success, message = self.graph.trigger(name, CALL_TIMEOUT)
            except TimeoutError as exc:
                raise RuntimeError(f"{name}: {exc}") from None
            self.get_logger().info(f"client called {name}: success {success}, {message!r}")
            if request.encoding == "json":
                return json.dumps({"success": success, "message": message}).encode()
            return bytes(serialize_message(Trigger.Response(success=success, message=message)))

        return foxglove.Service(name=name, schema=schema, handler=handler)

    def close(self) -> None:
        """Stop the server and the call client (run_node calls this on exit)."""
        self.server.stop()
        self.graph.close()


class _Listener(foxglove.ServerListener):
    def __init__(self, bridge: FoxgloveBridge) -> None:
        self.bridge = bridge

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.bridge.get_logger().info(f"client {client.id} subscribed to {channel.topic}")

    def on_get_parameters(self, client: Client, param_names: list[str],
                          request_id: str | None = None) -> list[foxglove.Parameter]:
        try:
            return self.bridge.remote_parameters(param_names)
        except Exception as exc:  # the client sees why, the SDK's thread goes on
            self.bridge.status(StatusLevel.Error, f"getting parameters: {exc!r}")
            return []

    def on_set_parameters(self, client: Client, parameters: list[foxglove.Parameter],
                          request_id: str | None = None) -> list[foxglove.Parameter]:
        try:
            return self.bridge.set_remote_parameters(parameters)
        except Exception as exc:
            self.bridge.status(StatusLevel.Error, f"setting parameters: {exc!r}")
            return []


def _validate(changes: dict[str, Any], values: dict[str, Any]) -> str | None:
    return regex_error(values, ("regex", "exclude", "parameter_nodes"))


def main() -> int:
    return run_node(lambda: FoxgloveBridge())


if __name__ == "__main__":
    sys.exit(main())
