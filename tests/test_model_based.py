"""The model-based controller and its tension distribution (issue #13, part 2).

Hand-checkable cases: the static hold gives the equilibrium tensions and the mass stays; a
feasible wrench comes out exactly (4 cables closed form, 8 cables the QP); an infeasible one is
projected to the nearest producible wrench within the limits and counted; the QP's rate limit
holds; the tuned controller tracks the timed 10 Hz circle within 0.1 mm; bad input is refused
by name.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from scipy.optimize import lsq_linear

from cdpr_ros.cli.eval import build_parser
from cdpr_ros.control import model_based
from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.control.gains import default_gains_file, load_table, save_gains
from cdpr_ros.control.model_based import (
    ModelBasedController,
    ModelBasedGains,
    approach_velocity,
    lookahead,
)
from cdpr_ros.evaluation.protocols import run_timed, run_waypoints
from cdpr_ros.evaluation.runs import make_controller
from cdpr_ros.evaluation.tuning import tuning_cost
from cdpr_ros.model.dynamics import Plant
from cdpr_ros.model.kinematics import (
    cable_force,
    distribute_tensions,
    jacobian,
    static_tensions,
    wrench_feasible,
)
from cdpr_ros.model.robot import load_robot
from cdpr_ros.model.tension_qp import distribute
from cdpr_ros.reference.trajectories import make_timed, waypoints
from cdpr_ros.rl.task import TaskConfig

ROBOT4 = load_robot()
ROBOT8 = load_robot("cdpr8")
HOLD = np.array([0.2, -0.3, 1.2])


@pytest.mark.parametrize("robot", [ROBOT4, ROBOT8], ids=["4 cables", "8 cables"])
def test_static_hold_gives_the_equilibrium_tensions_and_the_mass_stays(robot):
    ctrl = ModelBasedController(robot, load_table(ModelBasedGains, None, 0.1))
    at_rest = State(HOLD, np.zeros(3))
    tensions = ctrl.compute(at_rest, Setpoint(HOLD.copy()), 0.1)
    np.testing.assert_allclose(tensions, static_tensions(robot, HOLD), rtol=0, atol=1e-9)
    np.testing.assert_allclose(cable_force(jacobian(robot.anchors, HOLD), tensions),
                               -robot.mass * robot.gravity_vector, rtol=0, atol=1e-9)
    plant = Plant(robot)
    plant.reset(HOLD[None])
    for _ in range(30):  # 3 s in the fine plant, the controller in the loop
        p, v = plant.observe()
        plant.step(ctrl.compute(State(p[0], v[0]), Setpoint(HOLD.copy()), 0.1)[None], 0.1)
    assert np.linalg.norm(plant.position[0] - HOLD) < 1e-9
    assert ctrl.projections == 0 and ctrl.steps == 31


@pytest.mark.parametrize("robot", [ROBOT4, ROBOT8], ids=["4 cables", "8 cables"])
def test_a_feasible_wrench_is_reproduced_exactly(robot):
    rng = np.random.default_rng(3)
    mid = 0.5 * (robot.tension_min + robot.tension_max)
    for position, wrench in [(HOLD, np.array([1.0, -2.0, 12.0])),
                             (np.array([-0.4, 0.5, 0.8]), np.array([-1.0, 0.5, 9.0]))]:
        assert wrench_feasible(robot, position, wrench)  # the LP says some tensions do it
        jac = jacobian(robot.anchors, position)
        result = distribute(jac, wrench, robot.tension_min, robot.tension_max)
        assert result.feasible and result.wrench_error == 0.0
        np.testing.assert_allclose(cable_force(jac, result.tensions), wrench, rtol=0, atol=1e-9)
        assert np.all(result.tensions >= robot.tension_min)
        assert np.all(result.tensions <= robot.tension_max)
        # the nearest mid-range: no feasible step along the null space of J^T comes nearer
        null = np.linalg.svd(-jac.T)[2][3:]
        best = np.linalg.norm(result.tensions - mid)
        for _ in range(200):
            other = result.tensions + 0.05 * rng.normal(size=len(null)) @ null
            if np.all(other >= robot.tension_min) and np.all(other <= robot.tension_max):
                assert np.linalg.norm(other - mid) >= best - 1e-12
        # the batched path the PID uses gives the same exact tensions (it had a 1e4 penalty
        # for more than four cables: off by up to 2e-7 N)
        batched = distribute_tensions(robot, position, wrench)
        np.testing.assert_allclose(cable_force(jac, batched), wrench, rtol=0, atol=1e-9)
        np.testing.assert_allclose(batched, result.tensions, rtol=0, atol=1e-9)


@pytest.mark.parametrize("robot", [ROBOT4, ROBOT8], ids=["4 cables", "8 cables"])
def test_an_infeasible_wrench_is_projected_within_the_limits_and_counted(robot):
    lo, hi = robot.tension_min, robot.tension_max
    jac = jacobian(robot.anchors, HOLD)
    wanted = np.array([30.0, 0.0, 80.0])  # more than the cables can give
    result = distribute(jac, wanted, lo, hi)
    assert not result.feasible
    assert np.all(result.tensions >= lo) and np.all(result.tensions <= hi)
    np.testing.assert_allclose(cable_force(jac, result.tensions), result.wrench, atol=1e-12)
    nearest = lsq_linear(-jac.T, wanted, bounds=(lo, hi), tol=1e-12).x  # bounded least squares
    best = np.linalg.norm(cable_force(jac, nearest) - wanted)
    assert result.wrench_error == pytest.approx(best, abs=1e-4)
    # through the controller: a setpoint 2 m up with no bound on the feedback
    ctrl = ModelBasedController(robot, ModelBasedGains(kp=100.0, kd=15.0, max_accel=1e3))
    tensions = ctrl.compute(State(HOLD, np.zeros(3)), Setpoint(HOLD + [0.0, 0.0, 2.0]), 0.1)
    assert ctrl.projections == 1 and ctrl.last is not None and not ctrl.last.feasible
    assert np.all(tensions >= lo) and np.all(tensions <= hi)
    ctrl.compute(State(HOLD, np.zeros(3)), Setpoint(HOLD.copy()), 0.1)  # feasible again
    assert ctrl.projections == 1 and ctrl.steps == 2


def test_spiral_1_waypoints_along_the_workspace_edge():
    """Spiral 1's outer turn (waypoint protocol, the paper's points) runs along the workspace
    edge, where the cables cannot give the asked accelerations: projected, and every waypoint
    reached. approach_velocity is what makes it: with the PD merely saturated at max_accel
    the mass overshot out of bounds (11 of 59 reached, 1 m RMS), with the continuous-time
    braking curve (no period of lag) it still lost 5 (0.2 m RMS)."""
    config = TaskConfig(dt=0.1, mode="fine", max_steps=32)
    ctrl = make_controller("model_based", ROBOT4, 0.1)
    result = run_waypoints(ctrl, ROBOT4, waypoints("spiral1"), config)
    print(f"spiral 1, waypoints: RMS {result.rms * 1e3:.2f} mm, {result.reached} reached, "
          f"{ctrl.projections} of {ctrl.steps} wrenches projected")
    assert ctrl.projections > 0
    assert result.rms < 0.01 and result.reached == 59


@pytest.mark.parametrize("robot", [ROBOT4, ROBOT8], ids=["4 cables", "8 cables"])
def test_the_tension_rate_limit_holds(robot):
    """A hold, then a 0.3 m step of the setpoint: each cable's tension moves at most
    rate * dt a period (the first command, with none before it, is free)."""
    dt, rate = 0.1, 20.0

    def run(max_rate: float) -> np.ndarray:
        gains = ModelBasedGains(kp=100.0, kd=15.0, max_accel=20.0)
        ctrl = ModelBasedController(robot, gains, max_rate)
        plant = Plant(robot)
        plant.reset(HOLD[None])
        out = []
        for k in range(25):
            p, v = plant.observe()
            goal = HOLD if k < 3 else HOLD + [0.3, 0.0, 0.0]
            out.append(ctrl.compute(State(p[0], v[0]), Setpoint(goal.copy()), dt))
            plant.step(out[-1][None], dt)
        return np.array(out)

    limited, free = run(rate), run(0.0)
    assert np.max(np.abs(np.diff(free, axis=0))) > 3 * rate * dt  # the limit has work to do
    assert np.max(np.abs(np.diff(limited, axis=0))) <= rate * dt + 1e-9
    assert np.all(limited >= robot.tension_min) and np.all(limited <= robot.tension_max)


def test_timed_circle_within_a_tenth_of_a_millimetre():
    """The issue's target: 10 Hz, noise-free fine plant, the tuned table, by the evaluation's
    own timed protocol (PID: 0.49 mm)."""
    result = run_timed(make_controller("model_based", ROBOT4, 0.1), ROBOT4,
                       make_timed("circle"), dt=0.1)
    print(f"model-based timed circle RMS {result.rms * 1e3:.4f} mm, max {result.max * 1e3:.4f}")
    assert result.rms <= 1e-4


def test_the_zero_order_hold_lookahead(monkeypatch):
    """s* = dt/2 - Kd dt^2 / 12 beats the mid-period (s = dt/2) on the circle."""
    gains = ModelBasedGains.deadbeat(0.1)
    assert lookahead(gains, 0.1) == pytest.approx(0.05 - 15.0 * 0.01 / 12)
    assert lookahead(ModelBasedGains(kd=1e3), 0.1) == 0.0  # clipped to [0, dt/2]
    assert lookahead(ModelBasedGains(kd=0.0), 0.1) == pytest.approx(0.05)
    circle = make_timed("circle")
    at_s_star = run_timed(ModelBasedController(ROBOT4, gains), ROBOT4, circle, 0.1).rms
    monkeypatch.setattr(model_based, "lookahead", lambda g, dt: 0.5 * dt)
    at_mid = run_timed(ModelBasedController(ROBOT4, gains), ROBOT4, circle, 0.1).rms
    print(f"timed circle RMS {at_s_star * 1e3:.4f} mm at s*, {at_mid * 1e3:.4f} mm at dt/2")
    assert at_s_star < 0.5 * at_mid, (at_s_star, at_mid)


@pytest.mark.parametrize("pole", [0.0, 0.3, 0.8])
def test_double_pole_gains_place_both_poles_of_the_sampled_loop(pole):
    """e_{k+1} = A e_k for the ZOH double integrator under u = -Kp e - Kd de."""
    h = 0.1
    g = ModelBasedGains.double_pole(pole, h)
    a = np.array([[1 - g.kp * h**2 / 2, h - g.kd * h**2 / 2], [-g.kp * h, 1 - g.kd * h]])
    np.testing.assert_allclose(np.linalg.eigvals(a), [pole, pole], atol=1e-6)
    assert ModelBasedGains.deadbeat(h) == ModelBasedGains.double_pole(0.0, h)
    with pytest.raises(ValueError, match="pole must be in"):
        ModelBasedGains.double_pole(1.0, h)


def test_a_large_error_is_closed_at_max_accel():
    gains = ModelBasedGains(kp=100.0, kd=15.0, max_accel=3.0)
    rate, dt = 100.0 / 15.0, 0.1
    near = np.array([0.001, 0.0, 0.0])  # within d = a_max / rate^2: the PD
    np.testing.assert_allclose(approach_velocity(near, gains, dt), rate * near)
    d = 3.0 / rate**2
    for x in (d, d + 1e-9):  # continuous where the braking curve takes over
        assert np.linalg.norm(approach_velocity(np.array([x, 0, 0]), gains, dt)) == \
            pytest.approx(rate * d, rel=1e-6)
    for x in (0.1, 0.3, 1.2):  # held one period at v, then braking at a_max stops at x - x0
        v = np.linalg.norm(approach_velocity(np.array([0, x, 0]), gains, dt))
        x0 = d - ((rate * d + 0.3) ** 2 - 0.09) / 6.0
        assert v * dt + v**2 / (2 * 3.0) == pytest.approx(x - x0)
    ctrl = ModelBasedController(ROBOT4, gains)
    far = np.array([0.0, 0.6, 0.0])
    accel = ctrl.desired_acceleration(State(HOLD, np.zeros(3)), Setpoint(HOLD + far), dt)
    assert np.linalg.norm(accel) == pytest.approx(3.0) and ctrl.limited


@pytest.mark.parametrize("kwargs, match", [
    ({"kp": -1.0}, "kp must be finite and >= 0"),
    ({"kd": float("nan")}, "kd must be finite"),
    ({"ki": "fast"}, "ki must be finite"),
    ({"max_accel": 0.0}, "max_accel must be > 0"),
    ({"jerk_ff": "yes"}, "jerk_ff must be true or false"),
])
def test_bad_gains_are_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ModelBasedGains(**kwargs)


def test_bad_inputs_are_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="max_tension_rate must be finite and >= 0"):
        ModelBasedController(ROBOT4, max_tension_rate=-1.0)
    with pytest.raises(ValueError, match="control period must be positive"):
        ModelBasedController(ROBOT4).compute(State(HOLD, np.zeros(3)), Setpoint(HOLD), 0.0)
    with pytest.raises(ValueError, match="control period must be positive"):
        ModelBasedGains.deadbeat(-0.1)
    jac = jacobian(ROBOT4.anchors, HOLD)
    with pytest.raises(ValueError, match="tension bounds are empty"):
        distribute(jac, np.zeros(3), 5.0, 1.0)
    with pytest.raises(ValueError, match=r"a \(n, 3\) Jacobian and a 3-D wrench"):
        distribute(jac, np.zeros(2), 0.0, 15.0)
    bad = tmp_path / "model_based_gains.yaml"
    bad.write_text("gains: {0.1: {kp: 10.0, gravity_ff: true}}\n")
    with pytest.raises(ValueError, match="gravity_ff") as info:
        load_table(ModelBasedGains, bad, 0.1)
    assert str(bad) in str(info.value)
    with pytest.raises(FileNotFoundError, match="model_based gains file not found"):
        load_table(ModelBasedGains, tmp_path / "none.yaml", 0.1)


def test_the_tuned_table_round_trips_and_is_the_shipped_one(tmp_path):
    shipped = yaml.safe_load(default_gains_file("model_based").read_text())
    assert shipped["mode"] == "fine" and "cdpr-eval tune" in shipped["note"]
    for dt, entry in shipped["gains"].items():
        gains = load_table(ModelBasedGains, None, dt)
        assert (gains.kp, gains.ki, gains.kd) == (entry["kp"], entry["ki"], entry["kd"])
    path = tmp_path / "gains.yaml"
    save_gains(path, {0.05: (ModelBasedGains(kp=400.123456, kd=30.0, ki=8000.0), 0.001)},
               "fine")
    assert load_table(ModelBasedGains, path, 0.04) == ModelBasedGains(kp=400.1235, kd=30.0,
                                                                      ki=8000.0)


def test_cdpr_eval_tunes_the_model_based_table():
    """`cdpr-eval tune --controller model_based` runs the PID's optimizer on the kind's own
    table; the shipped entry's tuning cost is what the tuning set gives with its gains."""
    args = build_parser().parse_args(["tune", "--controller", "model_based", "--dt", "0.1"])
    assert args.controller == "model_based"
    assert default_gains_file(args.controller).name == "model_based_gains.yaml"
    with pytest.raises(SystemExit):  # argparse: "invalid choice: 'lqr'"
        build_parser().parse_args(["tune", "--controller", "lqr"])
    entry = yaml.safe_load(default_gains_file("model_based").read_text())["gains"][0.1]
    gains = load_table(ModelBasedGains, None, 0.1)
    assert tuning_cost(ROBOT4, gains, 0.1) == pytest.approx(entry["tuning_cost_m"], abs=2e-6)


# ------------------------------------------------------------------------ the node
@pytest.fixture
def ctx():
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.shutdown(context=context)


def _param(name, value):
    from rclpy.parameter import Parameter

    return Parameter(name, value=value)


@pytest.mark.ros
@pytest.mark.parametrize("name, value, match", [
    ("gains_file", "/no/such/gains.yaml", "gains_file.*model_based gains file not found.*"
                                          "/no/such/gains.yaml"),
    ("robot", "no_such_robot", "robot"),
    ("trigger", "clock", "trigger"),
])
def test_node_start_up_errors_name_the_parameter(ctx, name, value, match):
    from cdpr_ros.nodes.model_based_controller import ModelBasedControllerNode

    with pytest.raises(ValueError, match=match):
        ModelBasedControllerNode(context=ctx, parameter_overrides=[_param(name, value)])


@pytest.mark.ros
def test_node_gains_follow_committed_parameters(ctx):
    from cdpr_ros.nodes.model_based_controller import PARAMETERS, ModelBasedControllerNode

    assert tuple(PARAMETERS.params)[:6] == ("robot", "control_rate", "trigger", "output_topic",
                                            "thread_priority", "controller_name")
    assert PARAMETERS["controller_name"].default == "model_based"
    node = ModelBasedControllerNode(context=ctx, parameter_overrides=[_param("robot", "cdpr8")])
    try:
        ctrl = node.model_based
        assert node.robot.n_cables == 8 and ctrl.gains == load_table(ModelBasedGains, None, 0.1)

        def set_(*params, atomic=False):
            if atomic:
                r = node.set_parameters_atomically(list(params))
                return [(r.successful, r.reason)]
            return [(r.successful, r.reason) for r in node.set_parameters(list(params))]

        (ok, reason), = set_(_param("kp", 3.0))
        assert not ok and "use_tuned_gains" in reason
        assert set_(_param("use_tuned_gains", False), _param("kp", 3.0), atomic=True) == [
            (True, "")]
        assert (ctrl.gains.kp, ctrl.gains.kd) == (3.0, ModelBasedGains().kd)  # manual
        assert set_(_param("use_tuned_gains", True), _param("control_rate", 20.0)) == [
            (True, ""), (True, "")]
        assert node.dt == 0.05 and ctrl.gains == load_table(ModelBasedGains, None, 0.05)
        (ok, reason), = set_(_param("max_tension_rate", -1.0))
        assert not ok and ctrl.max_tension_rate == 0.0
        assert set_(_param("max_tension_rate", 30.0)) == [(True, "")]
        assert ctrl.max_tension_rate == 30.0
        (ok, reason), = set_(_param("max_accel", 0.0))
        assert not ok and ctrl.gains.max_accel == ModelBasedGains().max_accel
        assert node.diagnostic_values() == {"projected_wrenches": 0, "computed": 0}
    finally:
        node.destroy_node()


def test_the_physical_limit_table(tmp_path):
    """The entry the experiments call: timed rows per condition and in the other plant."""
    from cdpr_ros.evaluation.physical_limit import CONDITIONS, physical_limit_table

    result = physical_limit_table(tmp_path, ["model_based"], "fine", trajectories=("circle",))
    rows = {(r["plant"], r["condition"]): r for r in result["rows"]}
    assert list(rows) == [("fine", c) for c in CONDITIONS] + [("paper", "nominal")]
    assert rows["fine", "nominal"]["rms_m"] <= 1e-4
    assert (tmp_path / "physical_limit.md").is_file()
