"""The robot as a MuJoCo model: built from the robot description with ``mujoco.MjSpec``.

What it holds (:class:`CableModel`): the compiled ``MjModel`` and where each cable is in it
(the end effector's free joint, one spatial tendon and one actuator per cable, the drums'
slide joints), so that the plant (:mod:`cdpr_ros.model.mujoco_plant`) can apply tensions and
read the state the same way for a model built here and for a user's own MJCF
(:mod:`cdpr_ros.model.mujoco_mjcf`).

The model built from a robot YAML (:func:`build_model`), per cable ``i``:

* the end effector is a body with a free joint, a box of ``end_effector.size`` (or a point),
  the robot's ``mass`` and principal inertia at its origin; cable ``i`` is tied at site
  ``attach<i>`` (``end_effector.attachments[i]``, body frame);
* ideal transmission: tendon ``cable<i>`` runs from site ``exit<i>`` (the exit point) to the
  attachment; actuator ``motor<i>`` pulls it (``gear = -1``, control = tension in N, limited
  to ``[tension_min, tension_max]``);
* ``transmission.pulleys``: the tendon wraps over ``pulley<i>``, a sphere of ``pulley_radius``
  centred at the exit point, and leaves it on the outer side downwards, towards the drum. On a
  sphere MuJoCo wraps the cable in the plane through the centre and the cable's two ends: the
  pulley turns towards the end effector as a swivelling pulley does (a fixed cylinder would let
  the cable slide along its axle, which no pulley allows);
* ``transmission.drum_inertia``: the drum is slide joint ``drum<i>`` (mass ``drum_inertia /
  drum_radius**2``, no gravity, ``drum_friction`` as friction loss) that winds the cable as it
  moves down; the motor pushes it with the tension command; the cable between drum and end
  effector is a spring of ``cable_stiffness`` with a dead band (``springlength = [0, L0]``): it
  pulls when stretched beyond its free length ``L0`` and carries nothing when slack.
  ``cable_damping`` acts while the cable is taut: actuator ``damper<i>`` on the tendon, whose
  force the plant sets before every MuJoCo step (MuJoCo's own tendon damping would also act on
  a slack cable).

Contacts are off (the end effector touches nothing in the workspace); the integrator is RK4.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from cdpr_ros.model.robot import RobotDescription


def drum_drop(robot: RobotDescription) -> float:
    """How far below its exit point a cable's drum sits (m): only where the drum's slide joint
    starts, so far that winding over the whole workspace never brings it up to the exit."""
    return 1.0 + robot.workspace.diagonal


@dataclass
class CableModel:
    """A compiled model and the indices of what the plant drives and reads."""

    model: mujoco.MjModel
    body: int  # the end effector's body id
    qpos: int  # address of its free joint in qpos (position 3, quaternion 4)
    qvel: int  # ... and in qvel (linear 3, world frame; angular 3, body frame)
    tendons: np.ndarray  # (n,) tendon id of each cable
    actuators: np.ndarray  # (n,) actuator id of each cable
    tension_per_ctrl: np.ndarray  # (n,) N of tension per unit of the actuator's control
    attach_sites: np.ndarray  # (n,) site id where each cable is tied to the end effector
    exit_points: np.ndarray  # (n, 3) world, m
    drum_qpos: np.ndarray | None = None  # (n,) slide joint addresses (drums with inertia)
    drum_qvel: np.ndarray | None = None
    dampers: np.ndarray | None = None  # (n,) actuator ids of the cables' damping forces
    free_length: np.ndarray | None = None  # (n,) L0 of the elastic cables, m
    cable_damping: float = 0.0  # N s/m while taut (applied by the plant)
    source: str = "robot description"

    @property
    def n_cables(self) -> int:
        return len(self.tendons)


def _outward(anchor: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Horizontal unit vector from the frame's centre to ``anchor`` (x if they coincide)."""
    d = np.array([anchor[0] - centre[0], anchor[1] - centre[1], 0.0])
    norm = np.linalg.norm(d)
    return d / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])


def _quat_z_to(axis: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) turning +z onto the unit vector ``axis``."""
    quat = np.zeros(4)
    mujoco.mju_quatZ2Vec(quat, np.asarray(axis, dtype=np.float64))
    return quat


def build_spec(robot: RobotDescription, physics_dt: float = 1e-3) -> mujoco.MjSpec:
    """The robot as an ``MjSpec`` (see the module's docstring for its structure)."""
    ee = robot.mechanics.end_effector
    tr = robot.mechanics.transmission
    spec = mujoco.MjSpec()
    spec.modelname = robot.name
    spec.option.timestep = physics_dt
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.gravity = robot.gravity_vector
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE

    centre = (robot.workspace.low + robot.workspace.high) / 2
    body = spec.worldbody.add_body(name="end_effector", pos=centre)
    body.add_freejoint(name="end_effector")
    body.explicitinertial = True
    body.ipos = [0.0, 0.0, 0.0]  # the centre of mass at the body's origin
    body.iquat = [1.0, 0.0, 0.0, 0.0]
    body.mass = robot.mass
    body.inertia = ee.principal_inertia(robot.mass)
    if ee.size is not None:
        body.add_geom(name="box", type=mujoco.mjtGeom.mjGEOM_BOX, size=ee.size / 2,
                      rgba=[0.2, 0.5, 0.8, 1.0], contype=0, conaffinity=0)
    else:
        body.add_geom(name="point", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02, 0, 0],
                      rgba=[0.2, 0.5, 0.8, 1.0], contype=0, conaffinity=0)
    attachments = ee.attachment_points(robot.n_cables)
    for i, (anchor, attach) in enumerate(zip(robot.anchors, attachments, strict=True)):
        body.add_site(name=f"attach{i}", pos=attach, size=[0.005, 0, 0])
        spec.worldbody.add_site(name=f"exit{i}", pos=anchor, size=[0.01, 0, 0])
        outward = _outward(anchor, centre)
        tendon = spec.add_tendon(name=f"cable{i}", width=0.003, rgba=[0.9, 0.9, 0.9, 1.0])
        if tr.pulleys:
            r = robot.pulley_radius
            spec.worldbody.add_geom(name=f"pulley{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                                    pos=anchor, size=[r, 0, 0], contype=0, conaffinity=0,
                                    rgba=[0.6, 0.6, 0.6, 1.0])
            spec.worldbody.add_site(name=f"over{i}", pos=anchor + [0.0, 0.0, 2 * r],
                                    size=[0.002, 0, 0])
        drum_side = anchor + outward * (robot.pulley_radius if tr.pulleys else 0.0) \
            - [0.0, 0.0, drum_drop(robot)]
        if tr.has_drums:
            drum = spec.worldbody.add_body(name=f"drum{i}", pos=drum_side, gravcomp=1.0)
            drum.explicitinertial = True
            drum.ipos = [0.0, 0.0, 0.0]
            drum.mass = tr.drum_inertia / robot.drum_radius**2
            drum.inertia = [1e-6, 1e-6, 1e-6]
            drum.add_joint(name=f"drum{i}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, -1],
                           frictionloss=tr.drum_friction)
            drum.add_site(name=f"spool{i}", size=[0.005, 0, 0])
            tendon.wrap_site(f"spool{i}")
        else:
            spec.worldbody.add_site(name=f"spool{i}", pos=drum_side, size=[0.005, 0, 0])
            if tr.pulleys:
                tendon.wrap_site(f"spool{i}")
        if tr.pulleys:
            tendon.wrap_geom(f"pulley{i}", f"over{i}")
        else:
            tendon.wrap_site(f"exit{i}")
        tendon.wrap_site(f"attach{i}")
        if tr.has_drums:
            assert tr.cable_stiffness is not None  # Transmission's rule
            tendon.stiffness = [tr.cable_stiffness, 0.0, 0.0]  # linear: k (L - L0)
            act = spec.add_actuator(name=f"motor{i}", target=f"drum{i}",
                                    trntype=mujoco.mjtTrn.mjTRN_JOINT)
            act.gear[0] = 1.0
        else:
            act = spec.add_actuator(name=f"motor{i}", target=f"cable{i}",
                                    trntype=mujoco.mjtTrn.mjTRN_TENDON)
            act.gear[0] = -1.0
        act.ctrllimited = True
        act.ctrlrange = [robot.tension_min, robot.tension_max]
        if tr.cable_damping > 0:  # its force is set by the plant each step, while taut
            damper = spec.add_actuator(name=f"damper{i}", target=f"cable{i}",
                                       trntype=mujoco.mjtTrn.mjTRN_TENDON)
            damper.gear[0] = -1.0
    return spec


def build_model(robot: RobotDescription, physics_dt: float = 1e-3) -> CableModel:
    """Compile :func:`build_spec` and index it. The elastic cables' free lengths are those
    with the end effector at the workspace's centre and every drum at 0; the plant's
    ``reset`` winds the drums so that each cable is just taut wherever it starts."""
    model = build_spec(robot, physics_dt).compile()
    n = robot.n_cables
    tr = robot.mechanics.transmission
    cable = CableModel(
        model=model,
        body=model.body("end_effector").id,
        qpos=int(model.joint("end_effector").qposadr[0]),
        qvel=int(model.joint("end_effector").dofadr[0]),
        tendons=np.array([model.tendon(f"cable{i}").id for i in range(n)]),
        actuators=np.array([model.actuator(f"motor{i}").id for i in range(n)]),
        tension_per_ctrl=np.ones(n),
        attach_sites=np.array([model.site(f"attach{i}").id for i in range(n)]),
        exit_points=np.array(robot.anchors),
        cable_damping=tr.cable_damping,
    )
    if tr.has_drums:
        cable.drum_qpos = np.array([model.joint(f"drum{i}").qposadr[0] for i in range(n)])
        cable.drum_qvel = np.array([model.joint(f"drum{i}").dofadr[0] for i in range(n)])
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        cable.free_length = np.array(data.ten_length[cable.tendons])
        if tr.cable_damping > 0:
            cable.dampers = np.array([model.actuator(f"damper{i}").id for i in range(n)])
        for i, tendon in enumerate(cable.tendons):
            model.tendon_lengthspring[tendon] = [0.0, cable.free_length[i]]
    return cable
