"""A user's own MJCF as the MuJoCo plant: a model file and a small mapping, checked at load.

The mapping (YAML; see ``config/mujoco_mapping_example.yaml``)::

    model: my_cdpr.xml        # the MJCF; a relative path is from the mapping's folder
    end_effector: box         # its body (with a free joint)
    cables:                   # cable order, as the robot description's anchors
      - {tendon: cable0, actuator: motor0}
    tension_per_ctrl: 1.0     # N of cable tension per unit of control (default 1; or one
                              # per cable); the plant sets ctrl = tension / tension_per_ctrl
    exit_tolerance: 0.05      # m (default): how near each exit point the tendon must pass

Two shapes of cable (:class:`~cdpr_ros.model.mujoco_model.CableModel`):

* the actuator pulls the cable's (spatial, rigid) tendon itself: the tension is its force;
* the actuator is a motor on a slide joint (a drum, reflected to the cable) the tendon passes
  through a site on; the tendon is elastic (``stiffness`` > 0, free length from the upper value
  of its ``springlength`` dead band) and the tension is its spring's force.

The plant reads those forces only: a tendon with damping, friction loss or a nonlinear or
yielding spring is refused (MuJoCo 4.2 also limits tendon damping smoothly near the dead band's
edge, a force the plant could not read as ``damping x velocity``).

Checked against the robot description (one-line errors naming what disagrees): the cable
count, each tendon passing a site or wrap geom near its exit point, each actuator driving
its own cable, the control range covering the tension limits, gravity and the end effector's
mass (with its child bodies, within 1 %).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from cdpr_ros.config_file import read_yaml
from cdpr_ros.model.mujoco_model import CableModel
from cdpr_ros.model.mujoco_plant import tendon_arms
from cdpr_ros.model.robot import RobotDescription

KEYS = ("model", "end_effector", "cables", "tension_per_ctrl", "exit_tolerance")
REQUIRED = ("model", "end_effector", "cables")
_SITE = mujoco.mjtWrap.mjWRAP_SITE
_WRAP_GEOMS = (mujoco.mjtWrap.mjWRAP_SPHERE, mujoco.mjtWrap.mjWRAP_CYLINDER)


def _names(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> list[str]:
    return [mujoco.mj_id2name(model, obj, i) or f"#{i}" for i in range(count)]


def _find(model: mujoco.MjModel, obj: mujoco.mjtObj, name: Any, what: str, count: int) -> int:
    idx = mujoco.mj_name2id(model, obj, str(name)) if isinstance(name, str) else -1
    if idx < 0:
        raise ValueError(f"the MJCF has no {what} {name!r}; it has {_names(model, obj, count)}")
    return int(idx)


def _number(mapping: dict, key: str, default: float, where: Path) -> float:
    value = mapping.get(key, default)
    tolerance = key == "exit_tolerance"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) \
            or (value < 0 if tolerance else value == 0):
        raise ValueError(f"'{key}' in {where} must be a finite "
                         f"{'number >= 0' if tolerance else 'non-zero number'}, got {value!r}")
    return float(value)


def _read_mapping(path: Path, n_cables: int) -> tuple[dict, list[tuple[Any, Any]], np.ndarray]:
    mapping = read_yaml(path, "MuJoCo mapping")
    if not isinstance(mapping, dict):
        raise ValueError(f"MuJoCo mapping {path} must be a mapping of {list(KEYS)}")
    unknown = sorted(set(mapping) - set(KEYS), key=str)
    if unknown:
        raise ValueError(f"unknown keys in MuJoCo mapping {path}: {unknown}; known: {list(KEYS)}")
    missing = [k for k in REQUIRED if k not in mapping]
    if missing:
        raise ValueError(f"MuJoCo mapping {path} lacks {missing}")
    cables = mapping["cables"]
    if not isinstance(cables, list) or not all(
            isinstance(c, dict) and set(c) == {"tendon", "actuator"} for c in cables):
        raise ValueError(f"'cables' in {path} must be a list of {{tendon: name, actuator: name}}")
    if len(cables) != n_cables:
        raise ValueError(f"MuJoCo mapping {path} names {len(cables)} cables, the robot "
                         f"description has {n_cables}")
    per = mapping.get("tension_per_ctrl", 1.0)
    if isinstance(per, list):
        if len(per) != n_cables:
            raise ValueError(f"'tension_per_ctrl' in {path} needs one value per cable "
                             f"({n_cables}), got {len(per)}")
        tpc = np.array([_number({"tension_per_ctrl": v}, "tension_per_ctrl", 1.0, path)
                        for v in per])
    else:
        tpc = np.full(n_cables, _number(mapping, "tension_per_ctrl", 1.0, path))
    return mapping, [(c["tendon"], c["actuator"]) for c in cables], tpc


def _compile(path: Path) -> mujoco.MjModel:
    if not path.is_file():
        raise FileNotFoundError(f"MJCF model not found: {path}")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        why = "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())
        raise ValueError(f"MuJoCo refuses {path}: {why}") from None


def _distance_to_geom(data: mujoco.MjData, model: mujoco.MjModel, geom: int,
                      point: np.ndarray) -> float:
    """Distance (m) from ``point`` to the solid sphere or cylinder ``geom`` (0 inside)."""
    local = data.geom_xmat[geom].reshape(3, 3).T @ (point - data.geom_xpos[geom])
    radius, half = model.geom_size[geom, 0], model.geom_size[geom, 1]
    if model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_SPHERE:
        return float(max(np.linalg.norm(local) - radius, 0.0))
    radial = max(float(np.hypot(local[0], local[1])) - radius, 0.0)
    return float(np.hypot(radial, max(abs(local[2]) - half, 0.0)))


class _Loader:
    """The checks of one model against one robot description (see :func:`load_mjcf`)."""

    def __init__(self, model: mujoco.MjModel, robot: RobotDescription, source: Path) -> None:
        self.model, self.robot, self.source = model, robot, source
        self.data = mujoco.MjData(model)
        mujoco.mj_forward(model, self.data)

    def end_effector(self, name: Any) -> tuple[int, int, int]:
        m = self.model
        body = _find(m, mujoco.mjtObj.mjOBJ_BODY, name, "body", m.nbody)
        joints = range(m.body_jntadr[body], m.body_jntadr[body] + m.body_jntnum[body])
        free = [j for j in joints if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        if not free:
            raise ValueError(f"end effector body {name!r} has no free joint")
        mass = float(m.body_subtreemass[body])
        if abs(mass - self.robot.mass) > 0.01 * self.robot.mass:
            raise ValueError(f"end effector body {name!r} weighs {mass:g} kg (with its child "
                             f"bodies), the robot description says {self.robot.mass:g} kg")
        return body, int(m.jnt_qposadr[free[0]]), int(m.jnt_dofadr[free[0]])

    def path(self, tendon: int, name: str) -> list[tuple[int, int]]:
        """The tendon's (wrap type, object id) list; a cable must be a spatial tendon."""
        m = self.model
        adr, num = m.tendon_adr[tendon], m.tendon_num[tendon]
        path = [(int(t), int(o)) for t, o in zip(m.wrap_type[adr:adr + num],
                                                 m.wrap_objid[adr:adr + num], strict=True)]
        if any(t == mujoco.mjtWrap.mjWRAP_JOINT for t, _ in path):
            raise ValueError(f"tendon {name!r} is a fixed tendon; a cable needs a spatial one")
        return path

    def attachment(self, path: list[tuple[int, int]], body: int, name: str,
                   ee: str) -> int:
        sites = [o for t, o in path if t == _SITE]
        for site in (sites[-1:] + sites[:1]) if sites else []:
            if self.model.site_bodyid[site] == body:
                return site
        raise ValueError(f"tendon {name!r} does not end at a site on end effector {ee!r}")

    def check_exit(self, path: list[tuple[int, int]], body: int, name: str, i: int,
                   tolerance: float) -> None:
        m, d, exit_point = self.model, self.data, self.robot.anchors[i]
        near: list[tuple[float, str]] = []
        for kind, obj in path:
            if kind == _SITE and m.site_bodyid[obj] != body:
                near.append((float(np.linalg.norm(d.site_xpos[obj] - exit_point)),
                             f"site {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, obj)!r}"))
            elif kind in _WRAP_GEOMS and m.geom_bodyid[obj] != body:
                near.append((_distance_to_geom(d, m, obj, exit_point),
                             f"geom {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, obj)!r}"))
        if not near:
            raise ValueError(f"tendon {name!r} (cable {i}) has no site or wrap geom off the "
                             f"end effector to check against exit point {exit_point.tolist()}")
        dist, what = min(near)
        if dist > tolerance:
            raise ValueError(f"tendon {name!r} (cable {i}) passes no site or wrap geom within "
                             f"{tolerance:g} m of exit point {exit_point.tolist()}: the nearest "
                             f"is {what} at {dist:.4g} m")

    def transmission(self, act: int, tendon: int, path: list[tuple[int, int]], i: int,
                     names: tuple[str, str]) -> int | None:
        """The slide joint the actuator drives (None: it pulls the tendon itself)."""
        m, (tname, aname) = self.model, names
        trn, target = m.actuator_trntype[act], int(m.actuator_trnid[act, 0])
        if trn == mujoco.mjtTrn.mjTRN_TENDON and target == tendon:
            return None
        site_bodies = {int(m.site_bodyid[o]) for t, o in path if t == _SITE}
        if trn == mujoco.mjtTrn.mjTRN_JOINT and m.jnt_type[target] == mujoco.mjtJoint.mjJNT_SLIDE \
                and int(m.jnt_bodyid[target]) in site_bodies:
            return target
        if trn == mujoco.mjtTrn.mjTRN_TENDON:
            drives = f"tendon {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_TENDON, target)!r}"
        elif trn == mujoco.mjtTrn.mjTRN_JOINT:
            drives = f"joint {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, target)!r}"
        else:
            drives = f"a {mujoco.mjtTrn(trn).name} transmission"
        raise ValueError(f"actuator {aname!r} (cable {i}) drives {drives}, neither tendon "
                         f"{tname!r} nor a slide joint that tendon passes through a site on")

    def passive(self, tendon: int, name: str, drum: int | None, actuator: str) -> None:
        """What the plant reads as the tension: the actuator's force (a rigid tendon) or the
        tendon's linear spring; any other force on the tendon would go unread."""
        m = self.model
        extra = {"damping": m.tendon_damping[tendon], "frictionloss": m.tendon_frictionloss[
            tendon], "springyield": m.tendon_springyield[tendon], "nonlinear stiffness": np.any(
                m.tendon_stiffnesspoly[tendon]), "nonlinear damping": np.any(
                    m.tendon_dampingpoly[tendon])}
        if drum is None:
            extra["stiffness"] = m.tendon_stiffness[tendon]
        unread = [key for key, value in extra.items() if value]
        if unread:
            reads = "its actuator's force" if drum is None else "stiffness x stretch"
            raise ValueError(f"tendon {name!r} has {', '.join(unread)}: the plant reads the "
                             f"cable's tension as {reads} and would miss that force")
        if drum is not None and not m.tendon_stiffness[tendon] > 0:
            raise ValueError(f"tendon {name!r} needs stiffness > 0 to carry the force of "
                             f"actuator {actuator!r} on slide joint "
                             f"{mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, drum)!r}")

    def control(self, act: int, tpc: float, arm: float | None, i: int, name: str) -> None:
        """The mapping's tension per unit control against the actuator's gain and range."""
        m = self.model
        gear, gain = float(m.actuator_gear[act, 0]), float(m.actuator_gainprm[act, 0])
        if m.actuator_gaintype[act] == mujoco.mjtGain.mjGAIN_FIXED and \
                m.actuator_biastype[act] == mujoco.mjtBias.mjBIAS_NONE and \
                m.actuator_dyntype[act] == mujoco.mjtDyn.mjDYN_NONE:
            model_tpc = -gear * gain if arm is None else gear * gain / arm
            if abs(model_tpc - tpc) > 0.01 * abs(model_tpc):
                how = "-gear x gain" if arm is None else f"gear x gain / moment arm {arm:.4g}"
                raise ValueError(f"cable {i}: tension_per_ctrl is {tpc:g}, but actuator "
                                 f"{name!r} gives {model_tpc:.4g} N per unit control ({how})")
        need = np.sort(np.array([self.robot.tension_min, self.robot.tension_max]) / tpc)
        low, high = m.actuator_ctrlrange[act]
        if m.actuator_ctrllimited[act] and (need[0] < low - 1e-9 or need[1] > high + 1e-9):
            raise ValueError(f"actuator {name!r} (cable {i}): ctrlrange [{low:g}, {high:g}] "
                             f"does not hold the tensions [{self.robot.tension_min:g}, "
                             f"{self.robot.tension_max:g}] N (controls {need.tolist()})")


def load_mjcf(mapping_path: str | Path, robot: RobotDescription) -> CableModel:
    """The model named by the mapping at ``mapping_path``, checked against ``robot``."""
    path = Path(mapping_path)
    mapping, cables, tpc = _read_mapping(path, robot.n_cables)
    tolerance = _number(mapping, "exit_tolerance", 0.05, path)
    if not isinstance(mapping["model"], str):
        raise ValueError(f"'model' in {path} must be a file name, got {mapping['model']!r}")
    source = Path(mapping["model"])
    source = source if source.is_absolute() else path.parent / source
    model = _compile(source)
    gravity = np.array(model.opt.gravity)
    if not np.allclose(gravity, robot.gravity_vector, atol=1e-9):
        raise ValueError(f"the MJCF's gravity {gravity.tolist()} is not the robot "
                         f"description's {robot.gravity_vector.tolist()}")
    load = _Loader(model, robot, source)
    body, qpos, qvel = load.end_effector(mapping["end_effector"])
    tendons, actuators, sites, drums = [], [], [], []
    for i, (tname, aname) in enumerate(cables):
        tendon = _find(model, mujoco.mjtObj.mjOBJ_TENDON, tname, "tendon", model.ntendon)
        act = _find(model, mujoco.mjtObj.mjOBJ_ACTUATOR, aname, "actuator", model.nu)
        path_i = load.path(tendon, tname)
        sites.append(load.attachment(path_i, body, tname, mapping["end_effector"]))
        load.check_exit(path_i, body, tname, i, tolerance)
        drum = load.transmission(act, tendon, path_i, i, (tname, aname))
        load.passive(tendon, tname, drum, aname)
        arm = None if drum is None else float(tendon_arms(
            model, load.data, np.array([tendon]), model.jnt_dofadr[[drum]])[0])
        if arm is not None and abs(arm) < 1e-6:
            raise ValueError(f"slide joint of actuator {aname!r} does not change the length "
                             f"of tendon {tname!r}")
        load.control(act, float(tpc[i]), arm, i, aname)
        tendons.append(tendon)
        actuators.append(act)
        drums.append(drum)
    if len({d is None for d in drums}) > 1:
        raise ValueError("the cables mix actuators on tendons and on slide joints "
                         f"({[c[1] for c in cables]}): all of one kind, please")
    cable = CableModel(model=model, body=body, qpos=qpos, qvel=qvel,
                       tendons=np.array(tendons), actuators=np.array(actuators),
                       tension_per_ctrl=tpc, attach_sites=np.array(sites),
                       exit_points=np.array(robot.anchors), source=str(source))
    if drums[0] is not None:
        joints = np.array(drums)
        cable.drum_qpos = np.array(model.jnt_qposadr[joints])
        cable.drum_qvel = np.array(model.jnt_dofadr[joints])
        cable.free_length = np.array(model.tendon_lengthspring[cable.tendons, 1])
    return cable
