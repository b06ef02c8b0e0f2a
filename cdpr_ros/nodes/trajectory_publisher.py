"""``trajectory_publisher``: reference setpoints from the core's trajectories.

``mode: timed`` publishes ``sample(t - t0)`` at ``rate``; ``mode: waypoint`` publishes the
current waypoint of the paper's list and advances when the robot is within ``tolerance`` of it
on every axis or after ``waypoint_budget`` seconds (the paper's protocol in time).
``sync_to_state`` (lockstep): one setpoint per new state stamp, stamped with it, so the
controllers can pair them exactly. Start / stop / restart with the services ``~/start``,
``~/stop``, ``~/restart`` or the ``running`` parameter; changing ``trajectory`` or ``mode``
restarts.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from cdpr_msgs.msg import EndEffectorState, TrajectorySetpoint
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from cdpr_ros.reference.trajectories import (
    DEFAULT_CENTRE,
    TRAJECTORIES,
    TimedTrajectory,
    make_timed,
    waypoints,
)
from cdpr_ros.ros.contract import SETPOINT_QOS, SETPOINT_TOPIC, STATE_QOS, STATE_TOPIC
from cdpr_ros.ros.conversions import ns_to_stamp, set_xyz, stamp_to_ns, xyz
from cdpr_ros.ros.params import accepted, describe, finite_vector, rejected
from cdpr_ros.ros.runner import run_node

RESTART_ON = {"trajectory", "mode", "period", "ramp", "centre", "radius", "points", "goal",
              "duration"}


class TrajectoryPublisher(Node):
    def __init__(self) -> None:
        super().__init__("trajectory_publisher")
        self.declare_parameter("trajectory", "circle", describe(
            "circle, spiral1, spiral2, point or hold", constraints=" | ".join(TRAJECTORIES)))
        self.declare_parameter("mode", "timed", describe(
            "timed (moves with time) or waypoint (advances on arrival or budget)",
            constraints="timed | waypoint"))
        self.declare_parameter("period", 0.0, describe(
            "time for one traversal, s (0 = default: circle 10, spirals 30, point/hold 5)",
            low=0.0, high=3600.0))
        self.declare_parameter("ramp", 2.0, describe("smooth start duration, s",
                                                     low=0.0, high=60.0))
        self.declare_parameter("centre", list(DEFAULT_CENTRE), describe("shape centre, m"))
        self.declare_parameter("radius", 0.0, describe(
            "shape radius, m (0 = the paper's)", low=0.0, high=2.0))
        self.declare_parameter("points", 0, describe(
            "waypoints (circle) or points per spiral segment (0 = the paper's)",
            low=0, high=10000, integer=True))
        self.declare_parameter("goal", [0.3, 0.3, 1.2], describe("point/hold target, m"))
        self.declare_parameter("rate", 50.0, describe("timed publication rate, Hz",
                                                      low=0.1, high=1000.0))
        self.declare_parameter("tolerance", 0.01, describe(
            "waypoint reached within this on every axis, m", low=1e-4, high=1.0))
        self.declare_parameter("waypoint_budget", 3.2, describe(
            "time allowed per waypoint, s (the paper: 32 steps of 0.1 s)", low=0.01, high=600.0))
        self.declare_parameter("running", True, describe("publish (start on launch)"))
        self.declare_parameter("sync_to_state", False, describe(
            "lockstep: one setpoint per new state stamp", read_only=True))
        self.declare_parameter("frame_id", "world", describe("frame of the setpoints"))

        self.pub = self.create_publisher(TrajectorySetpoint, SETPOINT_TOPIC, SETPOINT_QOS)
        self.create_subscription(EndEffectorState, STATE_TOPIC, self._on_state, STATE_QOS)
        self.create_service(Trigger, "~/start", self._srv(lambda: self._set_running(True)))
        self.create_service(Trigger, "~/stop", self._srv(lambda: self._set_running(False)))
        self.create_service(Trigger, "~/restart", self._srv(self.restart))
        self.sync = bool(self.get_parameter("sync_to_state").value)
        self.segment = 0
        self.state: EndEffectorState | None = None
        self.last_state_ns = -1
        self._build({})
        self.running = bool(self.get_parameter("running").value)
        self.timer = self.create_timer(1.0 / self.get_parameter("rate").value, self._on_timer)
        self.add_on_set_parameters_callback(self._on_set_parameters)

    # -------------------------------------------------------------------- building
    def _value(self, name: str, changes: dict[str, object]) -> object:
        return changes[name] if name in changes else self.get_parameter(name).value

    def _build(self, changes: dict[str, object]) -> None:
        """Build the reference from the parameters (+ changes); raises ValueError if invalid."""
        name = str(self._value("trajectory", changes))
        mode = str(self._value("mode", changes))
        if name not in TRAJECTORIES:
            raise ValueError(f"unknown trajectory {name!r}; expected one of {TRAJECTORIES}")
        if mode not in ("timed", "waypoint"):
            raise ValueError(f"mode must be 'timed' or 'waypoint', got {mode!r}")
        centre = tuple(finite_vector(self._value("centre", changes), 3, "centre"))
        goal = finite_vector(self._value("goal", changes), 3, "goal")
        period = float(self._value("period", changes)) or None
        radius = float(self._value("radius", changes)) or None
        points = int(self._value("points", changes)) or None
        timed: TimedTrajectory = make_timed(
            name, period=period, ramp=float(self._value("ramp", changes)), centre=centre,
            radius=radius, start=self.state_position(), goal=goal)
        if mode == "waypoint":
            if name in ("circle", "spiral1", "spiral2"):
                pts = waypoints(name, points, centre, radius)
            else:
                pts = np.stack([timed.sample(0.0).position, timed.sample(timed.duration).position])
        else:
            pts = None
        self.name, self.mode, self.timed, self.points = name, mode, timed, pts
        self._restart_clock()

    def state_position(self) -> np.ndarray:
        if self.state is None:
            return np.asarray(DEFAULT_CENTRE, dtype=np.float64)
        return xyz(self.state.position)

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params: list[Parameter]):
        changes = {p.name: p.value for p in params}
        if RESTART_ON & set(changes):
            try:
                self._build(changes)
            except (TypeError, ValueError) as exc:
                return rejected(str(exc))
            self._restart_clock()
        if "rate" in changes:
            self.timer.timer_period_ns = int(round(1e9 / float(changes["rate"])))
            self.timer.reset()
        if "running" in changes:
            was, self.running = self.running, bool(changes["running"])
            if self.running and not was:
                self._restart_clock()
                if self.sync and self.state is not None:  # lockstep: answer the waiting state
                    self._on_state(self.state, force=True)
        return accepted()

    def _srv(self, action):
        def handler(request: Trigger.Request, response: Trigger.Response):
            action()
            response.success = True
            status = "running" if self.running else "stopped"
            response.message = f"{self.name} ({self.mode}) {status}"
            return response
        return handler

    def _set_running(self, running: bool) -> None:
        self.set_parameters([Parameter("running", value=running)])

    def restart(self) -> None:
        """From the start again, running (the ``running`` parameter follows)."""
        self._build({})
        if self.running:
            self._restart_clock()
        else:
            self._set_running(True)

    def _restart_clock(self) -> None:
        self.t0: int | None = None
        # waypoint 0 is where the robot starts; the first target is waypoint 1
        self.index = 1 if self.points is not None and len(self.points) > 1 else 0
        self.waypoint_since: int | None = None
        self.segment += 1

    # --------------------------------------------------------------------- running
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_state(self, msg: EndEffectorState, force: bool = False) -> None:
        self.state = msg
        if not self.sync:
            if self.mode == "waypoint" and self.running:
                self._advance(self._now_ns())
            return
        stamp = stamp_to_ns(msg.header.stamp)
        if stamp <= self.last_state_ns and not force:
            return
        self.last_state_ns = stamp
        if self.running:
            if self.mode == "waypoint":
                self._advance(stamp)
            self.publish(stamp)

    def _on_timer(self) -> None:
        if self.running and not self.sync:
            self.publish(self._now_ns())

    def _advance(self, now: int) -> None:
        if self.points is None or self.state is None:
            return
        if self.waypoint_since is None:
            self.waypoint_since = now
            return
        if self.index >= len(self.points) - 1:
            return
        target = self.points[self.index]
        reached = np.all(np.abs(xyz(self.state.position) - target)
                         <= self.get_parameter("tolerance").value)
        budget_ns = int(round(self.get_parameter("waypoint_budget").value * 1e9))
        if reached or now - self.waypoint_since >= budget_ns:
            self.index += 1
            self.waypoint_since = now

    def publish(self, now: int) -> None:
        if self.t0 is None:
            self.t0 = now
        msg = TrajectorySetpoint(trajectory=self.name, segment=self.segment)
        msg.header.stamp = ns_to_stamp(now, Time)
        msg.header.frame_id = self.get_parameter("frame_id").value
        if self.mode == "waypoint":
            assert self.points is not None
            set_xyz(msg.position, self.points[self.index])
            msg.index = self.index
            msg.final = self.index == len(self.points) - 1
        else:
            sample = self.timed.sample((now - self.t0) * 1e-9)
            set_xyz(msg.position, sample.position)
            set_xyz(msg.velocity, sample.velocity)
            set_xyz(msg.acceleration, sample.acceleration)
            msg.index = int(round((now - self.t0) * 1e-9 * self.get_parameter("rate").value))
            msg.final = sample.final
        self.pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    return run_node(TrajectoryPublisher, args)


if __name__ == "__main__":
    raise SystemExit(main())
