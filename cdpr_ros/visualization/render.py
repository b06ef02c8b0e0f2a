"""Pictures of a run on the MuJoCo plant: MuJoCo's renderer, offscreen, no display needed.

:func:`record` runs a controller on :class:`~cdpr_ros.model.mujoco_plant.MujocoPlant` along a
timed trajectory (the loop of :func:`cdpr_ros.evaluation.protocols.run_timed`, one frame per
control period); :func:`render_run` draws every recorded instant with ``mjr_render`` into an
animated GIF (Pillow) and one PNG frame: beside each other, the whole frame (the robot's exit
points on four posts) and a closer view of the end effector, its cables (MuJoCo's tendons; a
slack one in red), the reference path (green) and the path so far (orange).

The OpenGL context is EGL (Mesa's software rasteriser llvmpipe does without a GPU) or OSMesa,
opened here rather than through ``mujoco.Renderer``, which takes the backend ``MUJOCO_GL``
named when ``mujoco`` was first imported: ``MUJOCO_GL=egl`` or ``osmesa`` picks one, else EGL
is tried first. On Debian 12 EGL is the packages :data:`GL_PACKAGES` (``make setup`` installs
them when missing and it runs as root); without a backend :class:`RenderUnavailableError` says
what could not be loaded.

What the picture shows is the model built from the robot description
(:func:`cdpr_ros.model.mujoco_model.build_spec`) plus a floor, a sky, a light and the posts;
nothing of that is in the model the plant steps.
"""

from __future__ import annotations

import ctypes.util
import importlib
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.model.mujoco_model import build_spec
from cdpr_ros.model.mujoco_plant import MujocoPlant
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.reference.trajectories import make_timed

GL_BACKENDS = ("egl", "osmesa")
GL_PACKAGES = ("libegl1", "libopengl0", "libegl-mesa0", "libgl1-mesa-dri")
"""Debian 12's packages for EGL on Mesa (llvmpipe), as ``make setup`` installs them; OSMesa
is ``libosmesa6``."""
GL_LIBRARIES = {"egl": (("EGL",), ("OpenGL", "GL")), "osmesa": (("OSMesa",),)}
"""The shared libraries (any one of each tuple) PyOpenGL loads for each backend."""
BOX_EDGE = 0.1  # m, the box :func:`with_box` gives a robot described as a point
SLACK_N = 1e-3  # N: a cable below this tension is drawn as slack
TAUT_RGBA = (0.92, 0.92, 0.92, 1.0)
SLACK_RGBA = (0.9, 0.15, 0.1, 1.0)
REFERENCE_RGBA = (0.1, 0.7, 0.2, 1.0)
TRAIL_RGBA = (1.0, 0.55, 0.0, 1.0)
CABLE_WIDTH = 0.006  # m, drawn (the model's tendons are thinner than a pixel in the wide view)
LABEL_MIN_WIDTH = 320  # px: a narrower view is drawn without its label (it would cover it)
POST_GROUP = 2  # geom group of the posts (shown by default): the closer view hides them


class RenderUnavailableError(RuntimeError):
    """No OpenGL backend could be opened for offscreen rendering."""


def with_box(robot: RobotDescription, edge: float = BOX_EDGE) -> RobotDescription:
    """``robot`` with a cube end effector of ``edge`` (m) where its YAML describes none, each
    cable tied at the corner on its exit point's side (for four cables above the workspace:
    the top corners, issue #24's test geometry); a robot with its own box is returned as is."""
    if robot.mechanics.end_effector.size is not None:
        return robot
    centre = (robot.workspace.low + robot.workspace.high) / 2
    corners = np.where(robot.anchors - centre >= 0, edge / 2, -edge / 2)
    data = robot.to_dict()
    data["end_effector"] = {"size": [edge] * 3, "attachments": corners.tolist()}
    return RobotDescription.from_dict(data)


# --------------------------------------------------------------------------- the run
@dataclass
class Recording:
    """One run, an entry per control instant ``times[k]``."""

    robot: RobotDescription
    controller: str
    trajectory: str
    times: np.ndarray  # (K,) s
    positions: np.ndarray  # (K, 3) m
    references: np.ndarray  # (K, 3) m
    qpos: np.ndarray  # (K, nq): the MuJoCo state, enough to draw it again
    tensions: np.ndarray  # (K, n) real tension at the end effector, N
    tilt: np.ndarray  # (K,) rad
    path: np.ndarray  # (M, 3) the reference's whole path, m

    @property
    def errors(self) -> np.ndarray:
        return np.linalg.norm(self.positions - self.references, axis=1)

    def summary(self) -> str:
        """One line: frames, tracking error, tilt, slack."""
        errors = self.errors
        slack = int(np.sum(np.any(self.tensions[1:] < SLACK_N, axis=1)))  # 0: none applied
        return (f"{len(self.times)} frames; error RMS {1000 * np.sqrt(np.mean(errors**2)):.2f} "
                f"mm, max {1000 * errors.max():.2f} mm; tilt max "
                f"{np.degrees(self.tilt.max()):.1f} deg; a slack cable at {slack} of "
                f"{len(self.times) - 1} instants after the first command")


def record(robot: RobotDescription, controller: str = "pid", trajectory: str = "circle",
           dt: float = 0.1, seconds: float | None = None, settle_s: float = 2.0,
           physics_dt: float = 1e-3) -> Recording:
    """Run ``controller`` (:func:`~cdpr_ros.evaluation.runs.make_controller`'s names) on the
    MuJoCo plant along ``trajectory`` for ``seconds`` (default: its duration + ``settle_s``)."""
    from cdpr_ros.evaluation.runs import make_controller

    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    timed = make_timed(trajectory)
    budget = timed.duration + settle_s if seconds is None else seconds
    if not budget > 0:
        raise ValueError(f"seconds must be positive, got {seconds}")
    n_steps = max(1, int(round(budget / dt)))
    ctrl = make_controller(controller, robot, dt)
    plant = MujocoPlant(robot, 1, physics_dt)
    start = timed.sample(0.0)
    plant.reset(start.position[None], start.velocity[None])
    ctrl.reset()
    times = np.arange(n_steps + 1) * dt
    positions, refs, qpos, tensions, tilt = [], [], [], [], []
    for k, t in enumerate(times):
        ref = timed.sample(float(t))
        positions.append(plant.position[0].copy())
        refs.append(ref.position)
        qpos.append(plant.data[0].qpos.copy())
        tensions.append(plant.cable_tensions[0].copy())
        tilt.append(float(plant.tilt[0]))
        if k == n_steps:
            break
        p, v = plant.observe()
        cmd = ctrl.compute(State(p[0], v[0]),
                           Setpoint(ref.position, ref.velocity, ref.acceleration), dt)
        plant.step(np.asarray(cmd)[None], dt)
    path = np.array([timed.sample(float(t)).position
                     for t in np.linspace(0.0, timed.duration, 241)])
    return Recording(robot, controller, trajectory, times, np.array(positions), np.array(refs),
                     np.array(qpos), np.array(tensions), np.array(tilt), path)


# ----------------------------------------------------------------------- the picture
def visual_model(robot: RobotDescription, width: int, height: int) -> mujoco.MjModel:
    """The plant's model (same joints and tendons, so a recorded ``qpos`` draws it) with what
    only the picture has: an offscreen buffer of ``width`` x ``height``, a sky, a floor, a light,
    the frame's posts and cables wide enough to see."""
    spec = build_spec(robot)
    spec.visual.global_.offwidth = width
    spec.visual.global_.offheight = height
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=[0.55, 0.7, 0.85],
                     rgb2=[0.95, 0.96, 0.98], width=256, height=256)
    spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=[0.78, 0.78, 0.76],
                     rgb2=[0.7, 0.7, 0.68], width=256, height=256,
                     mark=mujoco.mjtMark.mjMARK_EDGE, markrgb=[0.55, 0.55, 0.55])
    floor = spec.add_material(name="floor", texrepeat=[4, 4])
    floor.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    low, high = robot.target_box.low, robot.target_box.high
    half = (high - low) / 2 + 0.6
    mid = (high + low) / 2
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE,
                            pos=[mid[0], mid[1], 0.0], size=[half[0], half[1], 0.1],
                            material="floor", contype=0, conaffinity=0)
    spec.worldbody.add_light(name="sun", pos=[mid[0], mid[1], high[2] + 3.0], dir=[0, 0, -1],
                             diffuse=[0.6, 0.6, 0.6], castshadow=False)
    anchors = robot.anchors
    ring = np.argsort(np.arctan2(anchors[:, 1] - mid[1], anchors[:, 0] - mid[0]))
    beams = [([a[0], a[1], 0.0], a) for a in anchors]  # a post under each exit point
    beams += [(anchors[i], anchors[j]) for i, j in zip(ring, np.roll(ring, -1), strict=True)]
    for i, (a, b) in enumerate(beams):
        spec.worldbody.add_geom(name=f"frame{i}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                                fromto=[*a, *b], size=[0.02, 0, 0],
                                rgba=[0.35, 0.35, 0.4, 1.0], contype=0, conaffinity=0,
                                group=POST_GROUP)
    model = spec.compile()
    model.tendon_width[:] = np.maximum(model.tendon_width, CABLE_WIDTH)
    model.site_rgba[:] = [0.2, 0.2, 0.2, 1.0]
    return model


def open_gl_context(width: int, height: int) -> tuple[Any, str]:
    """An offscreen OpenGL context of MuJoCo's (``mujoco.egl`` / ``mujoco.osmesa``), made
    current, and its backend's name; :class:`RenderUnavailableError` naming why none opened."""
    wanted = os.environ.get("MUJOCO_GL", "").strip().lower()
    order = (wanted,) if wanted in GL_BACKENDS else GL_BACKENDS
    reasons = []
    for name in order:
        missing = [" or ".join(f"lib{lib}" for lib in libs) for libs in GL_LIBRARIES[name]
                   if not any(ctypes.util.find_library(lib) for lib in libs)]
        if missing:  # before MuJoCo's context, whose __del__ is noisy after a failed start
            reasons.append(f"{name}: {', '.join(missing)} not found")
            continue
        try:
            context = importlib.import_module(f"mujoco.{name}").GLContext(width, height)
            context.make_current()
        except Exception as exc:  # noqa: BLE001 - any failure to load a backend is reported
            reasons.append(f"{name}: {type(exc).__name__}: {' '.join(str(exc).split())}")
            continue
        return context, name
    raise RenderUnavailableError(
        "no OpenGL backend for offscreen rendering (" + "; ".join(reasons) + "); on Debian 12 "
        f"`apt-get install --no-install-recommends {' '.join(GL_PACKAGES)}` (EGL; `make "
        "setup` does it as root) or libosmesa6 with MUJOCO_GL=osmesa")


def gl_unavailable() -> str | None:
    """Why no offscreen OpenGL can be had here (None if it can)."""
    try:
        context, _ = open_gl_context(16, 16)
    except RenderUnavailableError as exc:
        return str(exc)
    context.free()
    return None


class OffscreenRenderer:
    """``mjr_render`` into an offscreen buffer of ``width`` x ``height`` of ``model``."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int) -> None:
        if width < 16 or height < 16:
            raise ValueError(f"image size must be at least 16 x 16 pixels, got {width} x "
                             f"{height}")
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(f"{width} x {height} does not fit the model's offscreen buffer "
                             f"({model.vis.global_.offwidth} x {model.vis.global_.offheight})")
        self.model, self.width, self.height = model, width, height
        self.gl, self.backend = open_gl_context(width, height)
        self.context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.context)
        self.scene = mujoco.MjvScene(model, maxgeom=model.ngeom + model.ntendon * 64 + 2000)
        self.option = mujoco.MjvOption()
        self.rect = mujoco.MjrRect(0, 0, width, height)

    def render(self, data: mujoco.MjData, camera: mujoco.MjvCamera,
               extra: Callable[[mujoco.MjvScene], None] | None = None,
               text: tuple[str, str] | None = None,
               option: mujoco.MjvOption | None = None) -> np.ndarray:
        """(height, width, 3) uint8 of ``data`` seen by ``camera``; ``extra`` adds geoms to
        the scene, ``text`` is drawn at the top left (two columns), ``option`` is MuJoCo's
        visualisation option (default: its defaults)."""
        self.gl.make_current()
        mujoco.mjv_updateScene(self.model, data, option or self.option, None, camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        if extra is not None:
            extra(self.scene)
        mujoco.mjr_render(self.rect, self.scene, self.context)
        if text is not None:
            mujoco.mjr_overlay(mujoco.mjtFont.mjFONT_NORMAL, mujoco.mjtGridPos.mjGRID_TOPLEFT,
                               self.rect, text[0], text[1], self.context)
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, self.rect, self.context)
        return np.flipud(rgb)

    def close(self) -> None:
        self.gl.make_current()
        self.context.free()
        self.gl.free()

    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _polyline(scene: mujoco.MjvScene, points: np.ndarray, width: float,
              rgba: tuple[float, ...]) -> None:
    """Lines (``width`` pixels) from each point to the next, as many as the scene has room
    for (lines: a capsule per segment costs llvmpipe several times the whole robot)."""
    colour = np.asarray(rgba, dtype=np.float32)
    for a, b in zip(points[:-1], points[1:], strict=True):
        if scene.ngeom >= scene.maxgeom:
            return
        if np.linalg.norm(b - a) < 1e-6:
            continue
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3),
                            np.eye(3).ravel(), colour)
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, width, a, b)
        geom.category = mujoco.mjtCatBit.mjCAT_DECOR
        scene.ngeom += 1


def cameras(recording: Recording) -> tuple[mujoco.MjvCamera, mujoco.MjvCamera]:
    """The whole frame, and a closer view of the reference path (free cameras)."""
    robot = recording.robot
    low, high = robot.target_box.low, robot.target_box.high
    wide = mujoco.MjvCamera()
    wide.lookat[:] = [(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, 0.45 * high[2]]
    wide.distance = 1.25 * float(np.linalg.norm(high - low))
    wide.azimuth, wide.elevation = 125.0, -12.0
    close = mujoco.MjvCamera()
    path = recording.path
    close.lookat[:] = (path.min(axis=0) + path.max(axis=0)) / 2
    close.distance = 1.3 * float(np.max(path.max(axis=0) - path.min(axis=0))) + 0.8
    close.azimuth, close.elevation = 125.0, -28.0
    return wide, close


def frames(recording: Recording, width: int = 480, height: int = 360,
           indices: list[int] | None = None) -> Iterator[np.ndarray]:
    """Each recorded instant (or those of ``indices``) as one (height, 2 width, 3) image: the
    whole frame on the left, the closer view on the right."""
    model = visual_model(recording.robot, width, height)
    data = mujoco.MjData(model)
    wide, close = cameras(recording)
    taut = np.array(TAUT_RGBA, dtype=np.float32)
    slack = np.array(SLACK_RGBA, dtype=np.float32)
    tendons = np.array([model.tendon(f"cable{i}").id for i in range(recording.robot.n_cables)])
    no_posts = mujoco.MjvOption()
    no_posts.geomgroup[POST_GROUP] = 0
    with OffscreenRenderer(model, width, height) as renderer:
        for k in range(len(recording.times)) if indices is None else indices:
            data.qpos[:] = recording.qpos[k]
            mujoco.mj_forward(model, data)
            model.tendon_rgba[tendons] = np.where(
                (recording.tensions[k] < SLACK_N)[:, None], slack, taut)

            def decor(scene: mujoco.MjvScene, k: int = k) -> None:
                _polyline(scene, recording.path, 2.0, REFERENCE_RGBA)
                _polyline(scene, recording.positions[:k + 1], 3.0, TRAIL_RGBA)

            error_mm = 1000 * float(recording.errors[k])
            tilt_deg = float(np.degrees(recording.tilt[k]))
            label = (f"{recording.controller}, {recording.trajectory}\nt\nerror\ntilt",
                     f"MuJoCo\n{recording.times[k]:.1f} s\n{error_mm:.1f} mm\n"
                     f"{tilt_deg:.0f} deg")
            left = renderer.render(data, wide, decor)
            right = renderer.render(data, close, decor, label if width >= LABEL_MIN_WIDTH
                                    else None, no_posts)
            yield np.concatenate([left, right], axis=1)


def write_gif(path: Path, images: Iterable[np.ndarray], fps: float,
              palette_from: list[np.ndarray]) -> int:
    """An animated GIF (Pillow), looping, ``fps`` frames per second, in one palette made from
    ``palette_from`` (frames spread over the run: the trail's colour appears only as it grows):
    no flicker between frames, a smaller file, and each frame kept at a third of its size until
    the file is written. Returns the number of frames."""
    from PIL import Image

    if not palette_from:
        raise ValueError("no frames to take the palette from")
    palette = Image.fromarray(np.concatenate(palette_from)).quantize(colors=255)
    pictures = [Image.fromarray(img).quantize(palette=palette, dither=Image.Dither.NONE)
                for img in images]
    if not pictures:
        raise ValueError("no frames to write")
    pictures[0].save(path, save_all=True, append_images=pictures[1:],
                     duration=max(20, int(round(1000 / fps))), loop=0, optimize=False)
    return len(pictures)


def render_run(recording: Recording, out: Path, width: int = 480, height: int = 360,
               frame_at: float | None = None, fps: float | None = None) -> tuple[Path, Path]:
    """Write ``<out>/<controller>_<trajectory>.gif`` (every recorded instant, real time unless
    ``fps``) and ``.png`` (the instant nearest ``frame_at`` s, default 70 % of the reference's
    duration); returns their paths."""
    from PIL import Image

    times = recording.times
    dt = float(times[1] - times[0]) if len(times) > 1 else 0.1
    if frame_at is None:
        frame_at = 0.7 * make_timed(recording.trajectory).duration
    pick = int(np.argmin(np.abs(times - frame_at)))
    spread = sorted({pick, *np.linspace(0, len(times) - 1, min(len(times), 8)).round().astype(int)})
    sample = list(frames(recording, width, height, indices=[int(i) for i in spread]))
    out.mkdir(parents=True, exist_ok=True)
    name = Path(recording.controller).name.removesuffix(".zip")  # a policy's zip: its name
    stem = out / f"{name}_{recording.trajectory}"
    png, gif = stem.with_suffix(".png"), stem.with_suffix(".gif")
    Image.fromarray(sample[spread.index(pick)]).save(png)
    write_gif(gif, frames(recording, width, height), fps if fps is not None else 1.0 / dt,
              sample)
    return gif, png
