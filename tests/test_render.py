"""Pictures of a run (cdpr_ros.visualization.render, ``cdpr-eval render``): a few small frames of
the box on the MuJoCo plant drawn offscreen into a PNG and an animated GIF; without an OpenGL
backend the rendering tests skip naming what is missing, and the command says it in one line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cdpr_ros.cli import eval as cli
from cdpr_ros.model.robot import load_robot
from cdpr_ros.visualization import render

CORNERS = [[-0.05, -0.05, 0.05], [0.05, -0.05, 0.05], [0.05, 0.05, 0.05], [-0.05, 0.05, 0.05]]
NO_GL = render.gl_unavailable()
needs_gl = pytest.mark.skipif(NO_GL is not None, reason=f"no offscreen OpenGL: {NO_GL}")
W, H = 160, 120


def box_pixels(image: np.ndarray) -> int:
    """Pixels of the box's blue (rgba 0.2 0.5 0.8, shaded): darker and bluer than the sky."""
    r, g, b = (image[..., i].astype(int) for i in range(3))
    return int(np.sum((r < 110) & (b - r > 60) & (g > r)))


def reference_pixels(image: np.ndarray) -> int:
    """Pixels of the reference path's green."""
    r, g, b = (image[..., i].astype(int) for i in range(3))
    return int(np.sum((g - r > 80) & (g - b > 60)))


def red_pixels(image: np.ndarray) -> int:
    """Pixels of the slack cables' red (rgba 0.9 0.15 0.1, shaded), not the trail's orange."""
    r, g = image[..., 0].astype(int), image[..., 1].astype(int)
    return int(np.sum((r - g > 60) & (g < 0.45 * r)))


@pytest.fixture(scope="module")
def recording() -> render.Recording:
    return render.record(render.with_box(load_robot()), "pid", "circle", seconds=0.5)


def test_a_point_robot_gets_the_box_tied_at_its_top_corners():
    robot = render.with_box(load_robot())
    ee = robot.mechanics.end_effector
    assert ee.size is not None and np.allclose(ee.size, 0.1)
    assert np.allclose(ee.attachment_points(4), CORNERS)
    assert render.with_box(robot, edge=0.3) is robot  # its own box is kept


@needs_gl
def test_a_run_renders_to_a_png_frame_and_an_animated_gif(recording, tmp_path: Path):
    assert len(recording.times) == 6 and recording.qpos.shape[0] == 6
    gif, png = render.render_run(recording, tmp_path, W, H)
    assert (gif.name, png.name) == ("pid_circle.gif", "pid_circle.png")
    frame = np.asarray(Image.open(png).convert("RGB"))
    assert frame.shape == (H, 2 * W, 3)  # the whole frame and the closer view, side by side
    assert frame.std() > 20 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 200
    assert frame.mean() > 60  # not black
    close = frame[:, W:]
    assert box_pixels(close) > 20, box_pixels(close)
    assert reference_pixels(close) > 20, reference_pixels(close)
    with Image.open(gif) as animation:
        assert animation.n_frames == len(recording.times) > 1
        animation.seek(0)
        first = np.asarray(animation.convert("RGB"))
        animation.seek(animation.n_frames - 1)
        last = np.asarray(animation.convert("RGB"))
    assert first.shape == frame.shape
    assert np.mean(np.any(first != last, axis=2)) > 0.002  # the box moved, its trail grew


@needs_gl
def test_a_slack_cable_is_drawn_in_its_own_colour(recording):
    slack = render.Recording(**{**recording.__dict__,
                                "tensions": np.zeros_like(recording.tensions)})
    taut = render.Recording(**{**recording.__dict__,
                               "tensions": np.full_like(recording.tensions, 5.0)})
    images = [next(render.frames(r, W, H, indices=[5])) for r in (slack, taut)]
    reds = [red_pixels(img) for img in images]
    assert reds[0] > 20 and reds[1] == 0, reds


@needs_gl
def test_cdpr_eval_render_writes_both_files(tmp_path: Path, capsys):
    out = tmp_path / "render"
    rc = cli.main(["render", "--robot", "cdpr4", "--seconds", "0.3", "--width", "64",
                   "--height", "48", "--frame-at", "0.2", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["pid_circle.gif", "pid_circle.png"]
    printed = capsys.readouterr().out
    assert "4 frames" in printed and "tilt max" in printed, printed


def test_the_robot_can_be_named_before_or_after_render():
    parser = cli.build_parser()
    assert parser.parse_args(["render", "--robot", "a.yaml"]).robot == "a.yaml"
    assert parser.parse_args(["--robot", "b.yaml", "render"]).robot == "b.yaml"
    assert parser.parse_args(["render"]).robot == "cdpr4"


def test_without_a_gl_backend_the_command_names_what_is_missing(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(render, "GL_LIBRARIES", {"egl": (("cdpr-no-such-egl",),),
                                                 "osmesa": (("cdpr-no-such-osmesa",),)})
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    reason = render.gl_unavailable()
    assert reason is not None
    assert "libcdpr-no-such-egl not found" in reason and "libcdpr-no-such-osmesa" in reason
    assert "libegl1" in reason and "libgl1-mesa-dri" in reason  # what to install
    rc = cli.main(["render", "--seconds", "0.2", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith("cdpr-eval render: no OpenGL backend") and not (tmp_path / "r").exists()
