"""A user's own MJCF as the MuJoCo plant (issue #24 item 2): models of the authors' structure
(a box on a free joint, per cable two pulley cylinders and a slider with a motor) and a simple
one (tendon actuators), built here with ``mujoco.MjSpec``, loaded through a mapping YAML, held
at static tensions against the model built from the robot description, and every load error."""

from __future__ import annotations

import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

from cdpr_ros.model.kinematics import static_tensions
from cdpr_ros.model.mujoco_plant import tendon_arms
from cdpr_ros.model.plants import make_plant
from cdpr_ros.model.robot import RobotDescription, load_robot

ROOT = Path(__file__).resolve().parents[1]
CORNERS = [[-0.05, -0.05, 0.05], [0.05, -0.05, 0.05], [0.05, 0.05, 0.05], [-0.05, 0.05, 0.05]]
STIFFNESS = 2e4
DRUM_INERTIA = 1e-4
BOX = load_robot().to_dict() | {"end_effector": {"size": [0.1] * 3, "attachments": CORNERS}}
FULL = BOX | {"transmission": {"pulleys": True, "drum_inertia": DRUM_INERTIA,
                              "cable_stiffness": STIFFNESS}}


def _box_body(spec: mujoco.MjSpec, robot: RobotDescription, mass: float, free: bool,
              size: float) -> mujoco.MjsBody:
    centre = (robot.workspace.low + robot.workspace.high) / 2
    body = spec.worldbody.add_body(name="box", pos=centre)
    if free:
        body.add_freejoint(name="box_free")
    body.explicitinertial = True
    body.ipos = [0.0, 0.0, 0.0]  # without it to_xml() writes no <inertial>
    body.mass = mass
    body.inertia = [mass * 2 * size**2 / 12] * 3  # a solid cube
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[size / 2] * 3)
    return body


def _spec(robot: RobotDescription, gravity: float) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.option.gravity = [0.0, 0.0, -gravity]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    return spec


def authors_spec(robot: RobotDescription, anchors: np.ndarray | None = None,
                 gravity: float = 9.81, mass: float = 1.0, free: bool = True,
                 stiffness: float = STIFFNESS) -> mujoco.MjSpec:
    """The authors' shape: spatial tendon ``cable<i>`` from box corner ``corner<i>`` over
    cylinders ``pulley<i>a`` (at the exit point) and ``pulley<i>b`` down to slider ``slider<i>``
    (slide joint pointing up, so that winding is a negative slide), motor ``motor<i>``."""
    spec = _spec(robot, gravity)
    box = _box_body(spec, robot, mass, free, 0.1)
    centre = (robot.workspace.low + robot.workspace.high) / 2
    r = robot.pulley_radius
    drum_mass = DRUM_INERTIA / robot.drum_radius**2
    for i, anchor in enumerate(robot.anchors if anchors is None else anchors):
        box.add_site(name=f"corner{i}", pos=CORNERS[i])
        out = np.array([anchor[0] - centre[0], anchor[1] - centre[1], 0.0])
        out /= np.linalg.norm(out)
        quat = np.zeros(4)
        mujoco.mju_quatZ2Vec(quat, np.cross(out, [0.0, 0.0, 1.0]))
        second = anchor + 0.2 * out
        for name, pos in ((f"pulley{i}a", anchor), (f"pulley{i}b", second)):
            spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=pos,
                                    quat=quat, size=[r, 0.005, 0])
        spec.worldbody.add_site(name=f"over{i}a", pos=anchor + [0.0, 0.0, 2 * r])
        spec.worldbody.add_site(name=f"between{i}", pos=anchor + 0.1 * out + [0.0, 0.0, r])
        spec.worldbody.add_site(name=f"over{i}b", pos=second + r * (out + [0.0, 0.0, 1.0]))
        slider = spec.worldbody.add_body(name=f"slider{i}", pos=second + r * out - [0, 0, 1.5],
                                         gravcomp=1.0)
        slider.explicitinertial = True
        slider.ipos = [0.0, 0.0, 0.0]
        slider.mass = drum_mass
        slider.inertia = [1e-6] * 3
        slider.add_joint(name=f"slide{i}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1])
        slider.add_site(name=f"hook{i}")
        tendon = spec.add_tendon(name=f"cable{i}", stiffness=[stiffness, 0, 0])
        tendon.wrap_site(f"corner{i}")
        tendon.wrap_geom(f"pulley{i}a", f"over{i}a")
        tendon.wrap_site(f"between{i}")
        tendon.wrap_geom(f"pulley{i}b", f"over{i}b")
        tendon.wrap_site(f"hook{i}")
        motor = spec.add_actuator(name=f"motor{i}", target=f"slide{i}",
                                  trntype=mujoco.mjtTrn.mjTRN_JOINT, ctrllimited=True,
                                  ctrlrange=[-robot.tension_max, -robot.tension_min])
        motor.gear[0] = 1.0  # pushes the slider down against the cable: tension = -ctrl
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for i, length in enumerate(data.ten_length):  # slack below the length at qpos0
        spec.tendon(f"cable{i}").springlength = [0.0, length]
    return spec


def simple_spec(robot: RobotDescription, gear: float = -2.0, stiffness: float = 0.0,
                target: str = "cable{i}") -> mujoco.MjSpec:
    """A point end effector: tendon ``cable<i>`` from site ``exit<i>`` to the box's centre,
    pulled by ``motor<i>`` (``gear`` -2: 2 N per unit of control)."""
    spec = _spec(robot, robot.gravity)
    box = _box_body(spec, robot, robot.mass, True, 0.02)
    box.add_site(name="centre")
    for i, anchor in enumerate(robot.anchors):
        spec.worldbody.add_site(name=f"exit{i}", pos=anchor)
        tendon = spec.add_tendon(name=f"cable{i}", stiffness=[stiffness, 0, 0])
        tendon.wrap_site(f"exit{i}")
        tendon.wrap_site("centre")
    for i in range(robot.n_cables):
        motor = spec.add_actuator(name=f"motor{i}", target=target.format(i=i),
                                  trntype=mujoco.mjtTrn.mjTRN_TENDON, ctrllimited=True,
                                  ctrlrange=[robot.tension_min / 2, robot.tension_max / 2])
        motor.gear[0] = gear
    return spec


def mapping_for(tmp_path: Path, spec: mujoco.MjSpec | None, **mapping) -> Path:
    """Write ``spec`` as ``tmp_path/model/cdpr.xml`` and a mapping beside ``tmp_path``."""
    if spec is not None:
        (tmp_path / "model").mkdir(exist_ok=True)
        (tmp_path / "model" / "cdpr.xml").write_text(spec.to_xml())
    content = {"model": "model/cdpr.xml", "end_effector": "box",
               "cables": [{"tendon": f"cable{i}", "actuator": f"motor{i}"} for i in range(4)]}
    content.update(mapping)
    path = tmp_path / "mapping.yaml"
    path.write_text(yaml.safe_dump({k: v for k, v in content.items() if v is not None}))
    return path


def held(plant, start: np.ndarray, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions (steps, 3) and real tensions (steps, 4) under the static point-mass tensions."""
    plant.reset(start[None])
    t = static_tensions(plant.robot, start[None])
    path, tensions = [], []
    for _ in range(int(seconds / 0.01)):
        plant.step(t, 0.01)
        path.append(plant.position[0].copy())
        tensions.append(plant.cable_tensions[0].copy())
    return np.array(path), np.array(tensions)


def test_the_authors_shape_holds_the_box_as_the_built_model_does(tmp_path):
    """Two pulleys and a slider per cable, sliders that wind the other way (moment arm -1): at
    the frame's centre the box moves as the robot-description model of the same geometry moves
    it (under open-loop static tensions the elastic cables and force-driven drums let it bob
    some cm, in both) and the tensions at the box read the same, on average the command's.
    What differs: MuJoCo spreads a cable's offset along a pulley's axle over both sides of the
    wrap (a helix), and the other side is 0.1 m to the second pulley here, metres to the drum
    in the built model: some 1e-5 m over 3 s."""
    robot = RobotDescription.from_dict(FULL)
    mapping = mapping_for(tmp_path, authors_spec(robot), tension_per_ctrl=-1.0)
    user = make_plant(robot, 1, "mujoco", mjcf=mapping)
    built = make_plant(robot, 1, "mujoco")
    assert user.cable.drum_qpos is not None and user.cable.free_length is not None
    assert user.cable.source == str(tmp_path / "model" / "cdpr.xml")
    start = (robot.workspace.low + robot.workspace.high) / 2
    user.reset(start[None])
    lengths = user.data[0].ten_length[user.cable.tendons]
    assert np.allclose(lengths, user.cable.free_length, rtol=0, atol=1e-12)  # wound just taut
    path, tensions = held(user, start, 3.0)
    ref_path, ref_tensions = held(built, start, 3.0)
    assert np.max(np.abs(path - ref_path)) < 1e-4
    assert np.max(np.abs(tensions - ref_tensions)) < 2e-3
    assert np.max(np.degrees(user.tilt)) < 1e-3
    t = static_tensions(robot, start[None])[0]
    assert np.allclose(tensions[-50:].mean(axis=0), t, rtol=0.01)


def _force_on_the_box(plant) -> np.ndarray:
    """The generalized force (linear, world; moment, body frame) of the read tensions on the
    box's free joint: each pulls its tendon shorter, along the tendon's Jacobian."""
    c, model, data = plant.cable, plant.models[0], plant.data[0]
    arms = np.stack([tendon_arms(model, data, c.tendons, np.full(c.n_cables, c.qvel + k))
                     for k in range(6)], axis=1)  # (cables, 6): d(length)/d(box dof)
    return -plant.cable_tensions[0] @ arms


@pytest.mark.parametrize("shape", ["authors", "simple"])
def test_the_tensions_read_are_what_moves_the_box(tmp_path, shape):
    """Off the centre, the box tilting, tensions varying: the read tensions along the cables
    are the force and moment MuJoCo applies to the box (the tendons' spring forces, or their
    actuators'), at every step."""
    robot = RobotDescription.from_dict(FULL) if shape == "authors" else load_robot()
    if shape == "authors":
        plant = make_plant(robot, 1, "mujoco", mjcf=mapping_for(tmp_path, authors_spec(robot),
                                                                tension_per_ctrl=[-1.0] * 4))
    else:
        plant = make_plant(robot, 1, "mujoco", mjcf=mapping_for(tmp_path, simple_spec(robot),
                                                                tension_per_ctrl=2.0))
    start = np.array([[0.3, -0.2, 1.4]])
    plant.reset(start)
    rng = np.random.default_rng(3)
    c, data = plant.cable, plant.data[0]
    for k in range(50):
        plant.step(static_tensions(robot, start) * rng.uniform(0.8, 1.2, (1, 4)), 0.02)
        applied = (data.qfrc_passive if shape == "authors" else data.qfrc_actuator)
        assert np.allclose(applied[c.qvel:c.qvel + 6], _force_on_the_box(plant), atol=1e-9), k
    assert np.all(plant.cable_tensions > 0.5)
    if shape == "authors":
        assert np.degrees(plant.tilt[0]) > 1.0  # the corners' moments turn it


def test_the_example_mapping_loads_a_model_of_the_authors_shape(tmp_path):
    robot = RobotDescription.from_dict(FULL)
    example = ROOT / "config" / "mujoco_mapping_example.yaml"
    shutil.copy(example, tmp_path / "mapping.yaml")
    (tmp_path / yaml.safe_load(example.read_text())["model"]).write_text(
        authors_spec(robot).to_xml())
    plant = make_plant(robot, 1, "mujoco", mjcf=tmp_path / "mapping.yaml")
    assert plant.cable.n_cables == 4


def damped(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    for i in range(4):
        spec.tendon(f"cable{i}").damping = [5.0, 0.0, 0.0]
        spec.tendon(f"cable{i}").frictionloss = 0.1
    return spec


def mixed(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    """Cable 3 a rigid tendon pulled by its own actuator, the others on sliders."""
    spec.tendon("cable3").stiffness = [0.0, 0.0, 0.0]
    motor = spec.actuator("motor3")
    motor.target, motor.trntype, motor.ctrlrange = "cable3", mujoco.mjtTrn.mjTRN_TENDON, [0, 15]
    motor.gear[0] = -1.0
    return spec


def _robot(**changes) -> RobotDescription:
    return RobotDescription.from_dict(FULL | changes)


ROBOT = _robot()
FAR = np.array(ROBOT.anchors) + np.array([[0.0, 0.0, 0.0]] * 2 + [[0.3, 0.0, 0.0], [0.0, 0.0, 0.0]])
BAD = [  # (spec, mapping changes, robot, error, message)
    (None, {}, ROBOT, FileNotFoundError, r"MJCF model not found: .*model/cdpr\.xml"),
    ("garbage", {}, ROBOT, ValueError, r"MuJoCo refuses .*cdpr\.xml: XML Error: .*"),
    (authors_spec(ROBOT), {"gear": 2}, ROBOT, ValueError,
     r"unknown keys in MuJoCo mapping .*: \['gear'\]"),
    (authors_spec(ROBOT), {"end_effector": "boxx"}, ROBOT, ValueError,
     r"no body 'boxx'; it has \['world', 'box', 'slider0'"),
    (authors_spec(ROBOT), {"cables": [{"tendon": "rope0", "actuator": "motor0"}] * 4}, ROBOT,
     ValueError, r"no tendon 'rope0'; it has \['cable0', 'cable1', 'cable2', 'cable3'\]"),
    (authors_spec(ROBOT), {"cables": [{"tendon": "cable0", "actuator": "m0"}] * 4}, ROBOT,
     ValueError, r"no actuator 'm0'; it has \['motor0', 'motor1', 'motor2', 'motor3'\]"),
    (authors_spec(ROBOT), {"cables": [{"tendon": "cable0", "actuator": "motor0"}] * 3}, ROBOT,
     ValueError, r"names 3 cables, the robot description has 4"),
    (authors_spec(ROBOT, free=False), {}, ROBOT, ValueError,
     r"end effector body 'box' has no free joint"),
    (authors_spec(ROBOT), {"cables": [{"tendon": "cable0", "actuator": "motor1"}] * 4}, ROBOT,
     ValueError, r"actuator 'motor1' \(cable 0\) drives joint 'slide1', neither tendon "
                 r"'cable0' nor a slide joint that tendon passes through a site on"),
    (simple_spec(ROBOT, target="cable0"), {"tension_per_ctrl": 2},
     ROBOT, ValueError, r"actuator 'motor1' \(cable 1\) drives tendon 'cable0', neither"),
    (authors_spec(ROBOT, anchors=FAR), {"tension_per_ctrl": -1}, ROBOT, ValueError,
     r"tendon 'cable2' \(cable 2\) passes no site or wrap geom within 0.05 m of exit point "
     r"\[1.154, 1.404, 3.22\]: the nearest is geom 'pulley2a' at 0.2789 m"),
    (authors_spec(ROBOT), {}, _robot(gravity=9.8), ValueError,
     r"the MJCF's gravity \[0.0, 0.0, -9.81\] is not the robot description's "
     r"\[0.0, 0.0, -9.8\]"),
    (authors_spec(ROBOT, mass=1.02), {}, ROBOT, ValueError,
     r"body 'box' weighs 1.02 kg \(with its child bodies\), the robot description says 1 kg"),
    (authors_spec(ROBOT), {"tension_per_ctrl": 1.0}, ROBOT, ValueError,
     r"cable 0: tension_per_ctrl is 1, but actuator 'motor0' gives -1 N per unit control "
     r"\(gear x gain / moment arm -1\)"),
    (simple_spec(ROBOT), {"tension_per_ctrl": 2}, _robot(tension_max=20.0), ValueError,
     r"actuator 'motor0' \(cable 0\): ctrlrange \[0, 7.5\] does not hold the tensions "
     r"\[0, 20\] N"),
    (simple_spec(ROBOT, stiffness=100.0), {"tension_per_ctrl": 2}, ROBOT, ValueError,
     r"tendon 'cable0' has stiffness: the plant reads the cable's tension as its actuator's "
     r"force and would miss that force"),
    (damped(authors_spec(ROBOT)), {"tension_per_ctrl": -1}, ROBOT, ValueError,
     r"tendon 'cable0' has damping, frictionloss: the plant reads the cable's tension as "
     r"stiffness x stretch"),
    (authors_spec(ROBOT, stiffness=0.0), {"tension_per_ctrl": -1}, ROBOT, ValueError,
     r"tendon 'cable0' needs stiffness > 0 to carry the force of actuator 'motor0' on slide "
     r"joint 'slide0'"),
    (mixed(authors_spec(ROBOT)), {"tension_per_ctrl": [-1, -1, -1, 1]}, ROBOT, ValueError,
     r"the cables mix actuators on tendons and on slide joints"),
    (authors_spec(ROBOT), {"tension_per_ctrl": [-1, -1]}, ROBOT, ValueError,
     r"'tension_per_ctrl' in .* needs one value per cable \(4\), got 2"),
    (authors_spec(ROBOT), {"tension_per_ctrl": 0}, ROBOT, ValueError,
     r"'tension_per_ctrl' in .* must be a finite non-zero number, got 0"),
    (authors_spec(ROBOT), {"cables": [{"tendon": "cable0"}] * 4}, ROBOT, ValueError,
     r"'cables' in .* must be a list of \{tendon: name, actuator: name\}"),
    (authors_spec(ROBOT), {"model": None}, ROBOT, ValueError, r"lacks \['model'\]"),
    (authors_spec(ROBOT), {"exit_tolerance": -0.1}, ROBOT, ValueError,
     r"'exit_tolerance' in .* must be a finite number >= 0, got -0.1"),
]


@pytest.mark.parametrize("spec, changes, robot, error, message", BAD)
def test_a_model_that_disagrees_is_refused_naming_what(tmp_path, spec, changes, robot, error,
                                                       message):
    if spec == "garbage":
        (tmp_path / "model").mkdir()
        (tmp_path / "model" / "cdpr.xml").write_text("<mujoco><worldbody><body><joint "
                                                     "type='bad'/></body></worldbody></mujoco>")
        spec = None
    with pytest.raises(error, match=message) as raised:
        make_plant(robot, 1, "mujoco", mjcf=mapping_for(tmp_path, spec, **changes))
    assert "\n" not in str(raised.value)


def test_a_missing_mapping_and_a_mapping_for_another_plant_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"MuJoCo mapping not found: .*nowhere\.yaml"):
        make_plant(ROBOT, 1, "mujoco", mjcf=tmp_path / "nowhere.yaml")
    with pytest.raises(ValueError, match=r"a MuJoCo model \(mjcf='.*m\.yaml'\) needs plant "
                                         r"'mujoco', not 'fine'"):
        make_plant(ROBOT, 1, "fine", mjcf=tmp_path / "m.yaml")
