"""foxglove_bridge: the scene and parameter core, and the node on a live graph with a WebSocket
client of its own (tests/_foxglove_client.py, on ``websockets``) speaking the Foxglove protocol:
channels and their schemas, the CDR bytes equal to what the graph published, the 3D scene
decoded through its advertised protobuf schema, ``active_controller`` switched through the
parameters capability (and a refusal reported), start/stop through the services capability."""

from __future__ import annotations

import base64
import re
import time

import numpy as np
import pytest

from cdpr_ros.model.robot import load_robot
from cdpr_ros.visualization.remote_parameters import coerce, parameter_name, split_name
from cdpr_ros.visualization.scene import OUT_OF_LIMITS, SceneState, frame_edges, tension_color

ROBOT = load_robot()


# -- core ------------------------------------------------------------------------------------

def test_tension_colours_run_blue_to_red_and_flag_the_limits():
    low, high = ROBOT.tension_min, ROBOT.tension_max
    assert tension_color(low, low, high) == (0.0, 0.0, 1.0, 1.0)
    assert tension_color((low + high) / 2, low, high) == (0.0, 1.0, 0.0, 1.0)
    assert tension_color(high, low, high) == (1.0, 0.0, 0.0, 1.0)
    for bad in (low - 0.1, high + 0.1, float("nan")):
        assert tension_color(bad, low, high) == OUT_OF_LIMITS


def test_scene_draws_what_arrived_and_forgets_old_trail():
    scene = SceneState(ROBOT, trail_duration=1.0, reference_duration=2.0)
    assert [e.id for e in scene.entities()] == ["frame", "exit_points"]  # nothing yet
    for i in range(30):  # 3.625 s at 8 Hz (times exact in binary)
        scene.on_state(0.125 * i, [0.5, 0.01 * i, 1.0])
        scene.on_setpoint(0.125 * i, [0.5, 0.01 * i, 1.1])
    scene.on_tensions([ROBOT.tension_min, 5.0, 10.0, ROBOT.tension_max + 1.0])
    entities = {e.id: e for e in scene.entities()}
    assert set(entities) == {"frame", "exit_points", "reference", "cables", "end_effector",
                             "trail"}
    cables = entities["cables"].lines[0]
    assert cables.points.shape == (8, 3)  # anchor -> effector, per cable
    np.testing.assert_array_equal(cables.points[0::2], ROBOT.anchors)
    np.testing.assert_array_equal(cables.points[1::2], np.tile([0.5, 0.29, 1.0], (4, 1)))
    assert cables.colors[0] == (0.0, 0.0, 1.0, 1.0) and cables.colors[7] == OUT_OF_LIMITS
    assert len(entities["trail"].lines[0].points) == 9  # the last 1 s: t = 2.625 .. 3.625
    assert len(entities["reference"].lines[0].points) == 17  # the last 2 s
    assert len(frame_edges(ROBOT)) == 16  # 4 posts + 4 top edges


def test_scene_refuses_a_wrong_number_of_tensions():
    with pytest.raises(ValueError, match="3 cable forces for a robot with 4 cables"):
        SceneState(ROBOT).on_tensions([1.0, 2.0, 3.0])


def test_scene_update_decodes_through_its_own_protobuf_schema():
    """What the app gets: the SceneUpdate's advertised FileDescriptorSet decodes it."""
    from foxglove.messages import SceneUpdate

    from cdpr_ros.visualization.foxglove_scene import scene_update

    scene = SceneState(ROBOT)
    scene.on_state(0.0, [0.5, 0.0, 1.0])
    scene.on_tensions([1.0, 2.0, 3.0, 4.0])
    data = scene_update(scene.entities(), 1_500_000_000, "world").encode()
    decoded = decode_protobuf(SceneUpdate.get_schema().data, "foxglove.SceneUpdate", data)
    by_id = {e.id: e for e in decoded.entities}
    assert set(by_id) == {"frame", "exit_points", "cables", "end_effector"}
    assert by_id["cables"].frame_id == "world"
    assert by_id["cables"].timestamp.seconds == 1 and by_id["cables"].timestamp.nanos == 5e8
    points = by_id["cables"].lines[0].points
    assert len(points) == 8 and (points[1].x, points[1].y, points[1].z) == (0.5, 0.0, 1.0)
    assert len(by_id["exit_points"].spheres) == 4


def test_parameter_names_and_values_from_a_client():
    assert parameter_name("command_arbiter", "active_controller") == \
        "/command_arbiter.active_controller"
    assert split_name("/ns/ppo_residual.policy") == ("/ns/ppo_residual", "policy")
    for bad in ("active_controller", "/node.", ".x", "node.x"):
        with pytest.raises(ValueError, match="expected '/<node>.<parameter>'"):
            split_name(bad)
    assert coerce("p", 2, 1.5) == 2.0 and isinstance(coerce("p", 2, 1.5), float)
    assert coerce("p", 3.0, 1) == 3 and isinstance(coerce("p", 3.0, 1), int)
    assert coerce("p", [1, 2], [0.5]) == [1.0, 2.0]
    assert coerce("p", "x", "y") == "x"
    for value, current, why in ((1, True, "is a bool; got int"), (2.5, 1, "is a int"),
                                ("1", 1.0, "is a float; got str"), (True, 1.0, "got bool"),
                                (1.0, [1.0], "is a list"), (None, None, "is not set"),
                                (float("inf"), 1.0, "must be finite")):
        with pytest.raises(ValueError, match=re.escape(why)):
            coerce("p", value, current)


def decode_protobuf(descriptor_set: bytes, name: str, data: bytes):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(name))
    return cls.FromString(data)


# -- the node on a live graph ----------------------------------------------------------------

@pytest.mark.ros
def test_bridge_serves_the_live_graph_parameters_and_services(graph, client):
    from _foxglove_client import FoxgloveClient
    from cdpr_msgs.msg import CableForces, EndEffectorState
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from std_srvs.srv import Trigger

    from cdpr_ros.orchestration.graph import NodeProcess, wait_until
    from cdpr_ros.ros.conversions import stamp_to_ns, xyz

    deep = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
    states = client.collect(EndEffectorState, "cdpr/state", deep)
    commands = client.collect(CableForces, "cdpr/cable_forces", deep)

    def start(name: str, **kwargs) -> NodeProcess:
        return graph.add(NodeProcess(name, env=graph.env, log_dir=graph.log_dir, **kwargs))

    start("sim_node", params={"initial_position": [0.5, 0.0, 1.0], "marker_rate": 0.0,
                              "expected_command_period": 0.1})
    start("trajectory_publisher", params={"trajectory": "circle", "running": True})
    start("pid_controller", params={"output_topic": "cdpr/pid/cable_forces"})
    start("model_based_controller", params={"output_topic": "cdpr/model_based/cable_forces"})
    start("command_arbiter", params={"controllers": ["pid", "model_based"],
                                     "active_controller": "pid"})
    bridge = start("foxglove_bridge", params={
        "port": 0, "discovery_period": 0.2,
        "services": ["/trajectory_publisher/stop", "/trajectory_publisher/start",
                     "/nobody/stop"]})
    url_line = re.compile(r"Foxglove WebSocket on (ws://127\.0\.0\.1:\d+)")

    def url() -> str | None:
        found = url_line.search(bridge.log_path.read_text(errors="replace"))
        return found.group(1) if found else None

    wait_until(lambda: url() is not None, 60, "the bridge's URL in its log", graph)
    wait_until(lambda: sum(m.controller == "pid" for _, m in list(commands)) > 5, 60,
               "pid's commands forwarded", graph)
    fox = FoxgloveClient(url())
    try:
        info = fox.wait(lambda: fox.server_info, 10, "serverInfo")
        assert {"parameters", "services"} <= set(info["capabilities"])
        fox.subscribe("/cdpr/state")
        fox.subscribe("/cdpr/scene")
        fox.subscribe("/cdpr/cable_forces")
        state_channel = fox.channels["/cdpr/state"]
        assert (state_channel["encoding"], state_channel["schemaName"],
                state_channel["schemaEncoding"]) == ("cdr", "cdpr_msgs/msg/EndEffectorState",
                                                     "ros2msg")
        assert "geometry_msgs/Point position" in state_channel["schema"]
        assert "MSG: geometry_msgs/Point" in state_channel["schema"]  # the nested definitions
        fox.wait(lambda: len(fox.messages.get("/cdpr/state", [])) >= 30, 20, "30 states")

        # the bytes are what the graph published: decoded, each is a state the client saw
        with fox.lock:
            received = [deserialize_message(p, EndEffectorState)
                        for _, p in fox.messages["/cdpr/state"]]
        published = {stamp_to_ns(m.header.stamp): m for _, m in list(states)}
        for msg in received:
            ours = published[stamp_to_ns(msg.header.stamp)]
            np.testing.assert_array_equal(xyz(msg.position), xyz(ours.position))
            np.testing.assert_array_equal(msg.tensions, ours.tensions)

        # the scene, decoded with the schema the bridge advertised
        scene_channel = fox.channels["/cdpr/scene"]
        assert scene_channel["schemaName"] == "foxglove.SceneUpdate"
        fox.wait(lambda: fox.messages.get("/cdpr/scene"), 10, "a scene")
        with fox.lock:
            last_scene = fox.messages["/cdpr/scene"][-1][1]
        scene = decode_protobuf(base64.b64decode(scene_channel["schema"]),
                                "foxglove.SceneUpdate", last_scene)
        ids = {e.id: e for e in scene.entities}
        assert {"frame", "exit_points", "cables", "end_effector", "trail", "reference"} <= \
            set(ids)
        effector = ids["end_effector"].spheres[0].pose.position
        near = min(np.linalg.norm(xyz(m.position) - [effector.x, effector.y, effector.z])
                   for _, m in list(states)[-200:])
        assert near < 1e-9  # drawn where a recent state put it

        # parameters: read, switch the controller, see the switch take effect
        name = "/command_arbiter.active_controller"
        assert fox.get_parameters([name]) == {name: "pid"}
        everything = fox.get_parameters([])
        assert everything[name] == "pid" and "/trajectory_publisher.trajectory" in everything
        # the bridge's own ROS parameter services stay rclpy's: for a name it lacks, rclpy
        # answers with the node's get_parameters([]), which the bridge must not override
        assert client.get_parameters("foxglove_bridge", ["nobody"]) == []
        assert client.get_parameters("foxglove_bridge", ["port"]) == [0]
        switched_at = time.monotonic()
        assert fox.set_parameters({name: "model_based"}) == {name: "model_based"}
        assert client.get_parameters("command_arbiter", ["active_controller"]) == \
            ["model_based"]
        wait_until(lambda: any(t > switched_at and m.controller == "model_based"
                               for t, m in list(commands)), 10,
                   "model_based's commands reaching the robot", graph)
        fox.wait(lambda: any(deserialize_message(p, CableForces).controller == "model_based"
                             for _, p in fox.messages["/cdpr/cable_forces"]), 10,
                 "the switch on the bridged cable forces")

        # a refusal: the value stays, the node's reason comes back as an error status
        assert fox.set_parameters({name: "nobody"}) == {name: "model_based"}
        error = fox.wait(lambda: [s for s in fox.statuses if s["level"] == 2], 10,
                         "an error status")[-1]["message"]
        assert "/command_arbiter.active_controller refused by /command_arbiter" in error
        assert "nobody" in error
        assert fox.set_parameters({"/command_arbiter.max_command_age": "soon"}) == {
            "/command_arbiter.max_command_age": 0.5}
        fox.wait(lambda: any("is a float; got str" in s["message"] for s in fox.statuses),
                 10, "the type error")

        # services: stop the trajectory, and a service that is not in the graph
        kind, payload = fox.call_service("/trajectory_publisher/stop")
        assert kind == "ok", payload
        response = deserialize_message(payload, Trigger.Response)
        assert response.success
        assert client.get_parameters("trajectory_publisher", ["running"]) == [False]
        kind, message = fox.call_service("/nobody/stop")
        assert kind == "error" and "/nobody/stop" in message and "not available" in message
    finally:
        fox.close()
    graph.check_running()


@pytest.mark.ros
def test_bridge_draws_the_box_turned_by_the_odometry_and_its_slack_cable(graph, client,
                                                                        tmp_path):
    """A box robot: the state and odometry published by hand; the scene's cube carries the
    odometry's orientation, the cables end at the turned corners, the slack one is dashed."""
    import yaml
    from _foxglove_client import FoxgloveClient
    from cdpr_msgs.msg import EndEffectorState
    from nav_msgs.msg import Odometry

    from cdpr_ros.orchestration.graph import NodeProcess, wait_until
    from cdpr_ros.ros.contract import ODOMETRY_QOS, ODOMETRY_TOPIC, STATE_QOS, STATE_TOPIC
    from cdpr_ros.visualization.scene import SLACK_COLOR, attachment_points_world

    corners = [[-0.05, -0.05, 0.05], [0.05, -0.05, 0.05], [0.05, 0.05, 0.05],
               [-0.05, 0.05, 0.05]]
    data = {**ROBOT.to_dict(), "end_effector": {"size": [0.1, 0.1, 0.1],
                                                "attachments": corners}}
    path = tmp_path / "box.yaml"
    path.write_text(yaml.safe_dump(data))
    p, q = np.array([0.5, 0.1, 1.0]), np.array([0.9, 0.3, -0.2, 0.4]) / np.sqrt(1.1)
    state, odom = EndEffectorState(), Odometry()
    state.position.x, state.position.y, state.position.z = p
    state.tensions = [0.0, 5.0, 5.0, 5.0]
    odom.pose.pose.position.x, odom.pose.pose.position.y, odom.pose.pose.position.z = p
    o = odom.pose.pose.orientation
    o.w, o.x, o.y, o.z = q
    states = client.publisher(EndEffectorState, STATE_TOPIC, STATE_QOS)
    odometry = client.publisher(Odometry, ODOMETRY_TOPIC, ODOMETRY_QOS)
    bridge = graph.add(NodeProcess("foxglove_bridge", env=graph.env, log_dir=graph.log_dir,
                                   params={"port": 0, "discovery_period": 0.2,
                                           "robot": str(path)}))
    url_line = re.compile(r"Foxglove WebSocket on (ws://127\.0\.0\.1:\d+)")

    def url() -> str | None:
        found = url_line.search(bridge.log_path.read_text(errors="replace"))
        return found.group(1) if found else None

    wait_until(lambda: url() is not None, 60, "the bridge's URL in its log", graph)
    fox = FoxgloveClient(url())
    try:
        fox.subscribe("/cdpr/scene")
        scene_channel = fox.channels["/cdpr/scene"]

        def turned_scene():
            states.publish(state)
            odometry.publish(odom)
            for _, payload in fox.messages.get("/cdpr/scene", [])[-3:]:
                decoded = decode_protobuf(base64.b64decode(scene_channel["schema"]),
                                          "foxglove.SceneUpdate", payload)
                ids = {e.id: e for e in decoded.entities}
                if "end_effector" in ids and ids["end_effector"].cubes and abs(
                        ids["end_effector"].cubes[0].pose.orientation.w - q[0]) < 1e-9:
                    return ids
            return None

        ids = fox.wait(turned_scene, 30, "a scene with the box turned by the odometry")
        (cube,) = ids["end_effector"].cubes
        turned = cube.pose.orientation
        np.testing.assert_allclose([turned.w, turned.x, turned.y, turned.z], q, atol=1e-12)
        assert (cube.size.x, cube.size.y, cube.size.z) == (0.1, 0.1, 0.1)
        taut, loose = ids["cables"].lines
        ends = attachment_points_world(p, q, np.array(corners))
        np.testing.assert_allclose([[v.x, v.y, v.z] for v in taut.points[1::2]], ends[1:],
                                   atol=1e-12)
        assert {(c.r, c.g, c.b, c.a) for c in loose.colors} == {SLACK_COLOR}
        last = loose.points[-1]
        np.testing.assert_allclose([last.x, last.y, last.z], ends[0], atol=1e-12)
    finally:
        fox.close()
    graph.check_running()


@pytest.mark.ros
def test_a_port_in_use_is_one_line_and_exit_1(ros_env):
    import socket
    import subprocess

    from cdpr_ros.orchestration.graph import executable

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        run = subprocess.run([str(executable("foxglove_bridge")), "--ros-args", "-p",
                              f"port:={port}"], env=ros_env, capture_output=True, text=True,
                             timeout=60)
    out = (run.stdout + run.stderr).strip()
    assert run.returncode == 1, out
    assert out.splitlines() == [f"[foxglove_bridge] error: cannot serve on 127.0.0.1:{port}: "
                                "FoxgloveError: Failed to bind port: Address already in use "
                                "(os error 98)"], out


def test_the_demo_leaves_the_live_view_off_when_its_port_is_taken():
    """make demo checks its port first: a taken one turns the live view off with a line, not
    the whole demo (the bridge would exit and take the graph down)."""
    import socket

    from cdpr_ros.orchestration.demo import port_free

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        assert not port_free(taken.getsockname()[1])
    assert port_free(0)
