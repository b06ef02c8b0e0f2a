"""``trajectory_publisher``: reference setpoints from the core's trajectories.

``mode: timed`` publishes ``sample(t - t0)`` at ``rate``; ``mode: waypoint`` publishes the
current waypoint of the paper's list and advances when the robot is within ``tolerance`` of it
on every axis or after ``waypoint_budget`` seconds (the paper's protocol in time, by
:class:`~cdpr_ros.reference.waypoints.WaypointSequencer`). ``sync_to_state`` (lockstep): one
setpoint per new state stamp, stamped with it, so the controllers can pair them exactly.
Start / stop / restart with the services ``~/start``, ``~/stop``, ``~/restart`` or the
``running`` parameter; changing ``trajectory`` or ``mode`` (or the shape) restarts.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from cdpr_msgs.msg import EndEffectorState, TrajectorySetpoint
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from cdpr_ros.model.robot import DEFAULT_ROBOT, RobotDescription, load_robot
from cdpr_ros.reference.path_check import reference_error
from cdpr_ros.reference.trajectories import (
    DEFAULT_CENTRE,
    TRAJECTORIES,
    TimedTrajectory,
    make_timed,
)
from cdpr_ros.reference.waypoints import WaypointSequencer, waypoint_list
from cdpr_ros.ros.contract import SETPOINT_QOS, SETPOINT_TOPIC, STATE_QOS, STATE_TOPIC
from cdpr_ros.ros.conversions import ns_to_stamp, set_xyz, stamp_to_ns, xyz
from cdpr_ros.ros.introspection import INTROSPECTION
from cdpr_ros.ros.params import Param, ParameterTable, finite_vector
from cdpr_ros.ros.runner import run_node
from cdpr_ros.ros.scheduling import SCHEDULING

PARAMETERS = ParameterTable(
    Param("trajectory", "circle", "the reference to publish", choices=TRAJECTORIES),
    Param("mode", "timed", "timed (moves with time) or waypoint (advances on arrival or budget)",
          choices=("timed", "waypoint")),
    Param("period", 0.0,
          "time for one traversal (0 = default: circle 10, spirals 30, point/hold 5)",
          unit="s", low=0.0, high=3600.0),
    Param("ramp", 2.0, "smooth start duration", unit="s", low=0.0, high=60.0),
    Param("centre", list(DEFAULT_CENTRE), "shape centre", unit="m"),
    Param("radius", 0.0, "shape radius (0 = the paper's)", unit="m", low=0.0, high=2.0),
    Param("points", 0, "waypoints (circle) or points per spiral segment (0 = the paper's)",
          low=0, high=10000),
    Param("goal", [0.3, 0.3, 1.2], "point/hold target", unit="m"),
    Param("rate", 50.0, "timed publication rate", unit="Hz", low=0.1, high=1000.0),
    Param("tolerance", 0.01, "waypoint reached within this on every axis", unit="m",
          low=1e-4, high=1.0),
    Param("waypoint_budget", 3.2, "time allowed per waypoint (the paper: 32 steps of 0.1 s)",
          unit="s", low=0.01, high=600.0),
    Param("running", True, "publish (start on launch)"),
    Param("sync_to_state", False, "lockstep: one setpoint per new state stamp", read_only=True),
    Param("frame_id", "world", "frame of the setpoints"),
    Param("robot", DEFAULT_ROBOT, "robot description name or YAML path (its workspace bounds "
          "every reference)", read_only=True),
) + SCHEDULING + INTROSPECTION
RESTART_ON = {"trajectory", "mode", "period", "ramp", "centre", "radius", "points", "goal"}


def reference_of(values: dict[str, Any], start: np.ndarray,
                 robot: RobotDescription | None = None,
                 ) -> tuple[TimedTrajectory, np.ndarray | None]:
    """The timed reference and, in waypoint mode, the waypoints for these parameter values
    (``start``: where a point-to-point begins); raises ValueError if they are invalid or, with
    ``robot``, if any point of the published path leaves its workspace."""
    name = str(values["trajectory"])
    centre = tuple(finite_vector(values["centre"], 3, "centre"))
    goal = finite_vector(values["goal"], 3, "goal")
    radius = float(values["radius"]) or None
    timed = make_timed(name, period=float(values["period"]) or None,
                       ramp=float(values["ramp"]), centre=centre, radius=radius, start=start,
                       goal=goal)
    points = None
    if values["mode"] == "waypoint":
        points = waypoint_list(name, timed, int(values["points"]) or None, centre, radius)
    if robot is not None:
        reason = reference_error(timed, points, robot.workspace,
                                 _path_description(values, start, robot))
        if reason:
            raise ValueError(reason)
    return timed, points


def _path_description(values: dict[str, Any], start: np.ndarray,
                      robot: RobotDescription) -> str:
    """What shapes the path, by parameter name, for the reason of a refusal."""
    name, mode = values["trajectory"], values["mode"]
    if name == "point":
        shaped = f"goal {list(values['goal'])}, from the position {np.round(start, 4).tolist()}"
    elif name == "hold":
        shaped = f"goal {list(values['goal'])}"
    else:
        radius = float(values["radius"]) or "the paper's"
        shaped = f"centre {list(values['centre'])}, radius {radius}"
    return f"trajectory {name!r} ({mode}; parameters {shaped}; robot {robot.name!r})"


class TrajectoryPublisher(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("trajectory_publisher", **kwargs)
        self.state: EndEffectorState | None = None
        self._robots: dict[str, RobotDescription] = {}
        self.values = PARAMETERS.declare(self, validate=lambda _, v: self._reference_error(v))
        self.sync = bool(self.values["sync_to_state"])
        self.running = bool(self.values["running"])
        self.pub = self.create_publisher(TrajectorySetpoint, SETPOINT_TOPIC, SETPOINT_QOS)
        self.create_subscription(EndEffectorState, STATE_TOPIC, self._on_state, STATE_QOS)
        self.create_service(Trigger, "~/start", self._srv(lambda: self._set_running(True)))
        self.create_service(Trigger, "~/stop", self._srv(lambda: self._set_running(False)))
        self.create_service(Trigger, "~/restart", self._srv(self.restart))
        self.segment = 0
        self.last_state_ns = -1
        self._build()
        self._restart_clock()
        self.timer = self.create_timer(1.0 / self.values["rate"], self._on_timer)
        PARAMETERS.bind(self, validate=self._validate, apply=self._apply)

    # -------------------------------------------------------------------- building
    def _start_position(self) -> np.ndarray:
        if self.state is None:
            return np.asarray(DEFAULT_CENTRE, dtype=np.float64)
        return xyz(self.state.position)

    def _robot(self, values: dict[str, Any]) -> RobotDescription:
        """The robot description of ``values['robot']`` (read-only: loaded once)."""
        key = str(values["robot"])
        if key not in self._robots:
            self._robots[key] = load_robot(key)
        return self._robots[key]

    def _reference_error(self, values: dict[str, Any]) -> str | None:
        try:
            reference_of(values, self._start_position(), self._robot(values))
        except (TypeError, ValueError, FileNotFoundError) as exc:
            return str(exc)
        return None

    def _build(self) -> None:
        """The reference of the current parameters (checked before they were committed)."""
        self.timed, points = reference_of(self.values, self._start_position())
        self.sequencer = None if points is None else WaypointSequencer(
            points, self.values["tolerance"], self._budget_ns())

    def _budget_ns(self) -> int:
        return int(round(self.values["waypoint_budget"] * 1e9))

    # ------------------------------------------------------------------ parameters
    def _validate(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        return self._reference_error(values) if RESTART_ON & set(changes) else None

    def _apply(self, changes: dict[str, Any]) -> None:
        self.values = PARAMETERS.values(self)
        if RESTART_ON & set(changes):
            self._build()
            self._restart_clock()
        if self.sequencer is not None:
            self.sequencer.tolerance = self.values["tolerance"]
            self.sequencer.budget = self._budget_ns()
        if "rate" in changes:
            self.timer.timer_period_ns = int(round(1e9 / float(self.values["rate"])))
            self.timer.reset()
        if "running" in changes:
            was, self.running = self.running, bool(self.values["running"])
            if self.running and not was:
                self._restart_clock()
                if self.sync and self.state is not None:  # lockstep: answer the waiting state
                    self._on_state(self.state, force=True)

    def _srv(self, action: Callable[[], None]) -> Callable[[Any, Any], Any]:
        """A Trigger service handler: run ``action``, answer with the publisher's status."""

        def handler(request: Any, response: Any) -> Any:
            action()
            response.success = True
            status = "running" if self.running else "stopped"
            response.message = f"{self.values['trajectory']} ({self.values['mode']}) {status}"
            return response
        return handler

    def _set_running(self, running: bool) -> None:
        self.set_parameters([Parameter("running", value=running)])

    def restart(self) -> None:
        """From the start again, running (the ``running`` parameter follows)."""
        self._build()
        if self.running:
            self._restart_clock()
        else:
            self._set_running(True)

    def _restart_clock(self) -> None:
        """A new segment: timed from its first publication, waypoints from waypoint 1."""
        self.t0: int | None = None
        if self.sequencer is not None:
            self.sequencer.restart()
        self.segment += 1

    # --------------------------------------------------------------------- running
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_state(self, msg: EndEffectorState, force: bool = False) -> None:
        self.state = msg
        if not self.sync:
            if self.sequencer is not None and self.running:
                self.sequencer.update(self._now_ns(), position=xyz(msg.position))
            return
        stamp = stamp_to_ns(msg.header.stamp)
        if stamp <= self.last_state_ns and not force:
            return
        self.last_state_ns = stamp
        if self.running:
            if self.sequencer is not None:
                self.sequencer.update(stamp, position=xyz(msg.position))
            self.publish(stamp)

    def _on_timer(self) -> None:
        if self.running and not self.sync:
            self.publish(self._now_ns())

    def publish(self, now: int) -> None:
        if self.t0 is None:
            self.t0 = now
        msg = TrajectorySetpoint(trajectory=self.values["trajectory"], segment=self.segment)
        msg.header.stamp = ns_to_stamp(now, Time)
        msg.header.frame_id = self.values["frame_id"]
        if self.sequencer is not None:
            set_xyz(msg.position, self.sequencer.target)
            msg.index = self.sequencer.index
            msg.final = self.sequencer.final
        else:
            sample = self.timed.sample((now - self.t0) * 1e-9)
            set_xyz(msg.position, sample.position)
            set_xyz(msg.velocity, sample.velocity)
            set_xyz(msg.acceleration, sample.acceleration)
            msg.index = int(round((now - self.t0) * 1e-9 * self.values["rate"]))
            msg.final = sample.final
        self.pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    return run_node(TrajectoryPublisher, args)


if __name__ == "__main__":
    raise SystemExit(main())
