"""``cdpr-eval box-statics``: which attachment geometries hold a box at rest over the workspace.

For each geometry (:data:`GEOMETRIES`, a 10 cm 1 kg box on ``config/robot_cdpr4.yaml``'s
frame) and each point of a grid over the workspace and over the tracking plane (z = 1 m, where
the circle and spirals run), the rest of :func:`cdpr_ros.model.box_statics.equilibrium` by the
rules ``upright`` (least tilt the tension limits allow) and ``mid`` (mid-range tensions, what
the point-mass controllers distribute to): whether it exists with tensions inside the limits,
whether it is stable under those tensions held, its tilt (max over the points), the least
tension margin and the orientation's natural frequencies (what a 10 Hz loop has to damp).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cdpr_ros.model.box_statics import equilibrium
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.provenance import write_results

HALF = 0.05  # m, half the box's edge
GEOMETRIES: dict[str, tuple[str, list[list[float]]]] = {
    "corners_top": ("the four top corners (the issue's)",
                    [[-HALF, -HALF, HALF], [HALF, -HALF, HALF], [HALF, HALF, HALF],
                     [-HALF, HALF, HALF]]),
    "point_com": ("all four at the centre of mass (the point mass)", [[0.0, 0.0, 0.0]] * 4),
    "eye_bolt": ("all four at one point 5 cm above the centre of mass (top face centre)",
                 [[0.0, 0.0, HALF]] * 4),
    "square_2cm_top": ("corners of a 2 cm square on the top face",
                       [[-0.01, -0.01, HALF], [0.01, -0.01, HALF], [0.01, 0.01, HALF],
                        [-0.01, 0.01, HALF]]),
    "corners_mid": ("four corners of the mid-height square (level with the centre of mass)",
                    [[-HALF, -HALF, 0.0], [HALF, -HALF, 0.0], [HALF, HALF, 0.0],
                     [-HALF, HALF, 0.0]]),
    "corners_bottom": ("the four bottom corners",
                       [[-HALF, -HALF, -HALF], [HALF, -HALF, -HALF], [HALF, HALF, -HALF],
                        [-HALF, HALF, -HALF]]),
}
RULES = ("upright", "mid")


def box_robot(attachments: list[list[float]], base: RobotDescription | None = None
              ) -> RobotDescription:
    """``base`` (default cdpr4) with a 10 cm box tied at ``attachments``."""
    data = (base or load_robot()).to_dict()
    data["end_effector"] = {"size": [2 * HALF] * 3, "attachments": attachments}
    return RobotDescription.from_dict(data)


def grids(robot: RobotDescription, n_space: int = 5, n_plane: int = 9
          ) -> dict[str, np.ndarray]:
    """Points (m): ``workspace`` (n_space^3 over the workspace box) and ``plane`` (n_plane^2
    at z = 1 m over |x|, |y| <= 0.95 m: the circle's and spirals' region)."""
    lo, hi = robot.workspace.low, robot.workspace.high
    axes = [np.linspace(lo[i], hi[i], n_space) for i in range(3)]
    space = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    side = np.linspace(-0.95, 0.95, n_plane)
    xx, yy = np.meshgrid(side, side, indexing="ij")
    plane = np.stack([xx.ravel(), yy.ravel(), np.ones(xx.size)], axis=-1)
    return {"workspace": space, "plane": plane}


def _summary(robot: RobotDescription, points: np.ndarray, rule: str) -> dict[str, Any]:
    found, stable, tilts, margins, freqs, residuals = 0, 0, [], [], [], []
    worst: list[float] | None = None
    for p in points:
        eq = equilibrium(robot, p, rule=rule)
        if eq is None:
            continue
        found += 1
        stable += int(eq.stable)
        tilts.append(np.degrees(eq.tilt))
        if worst is None or tilts[-1] >= max(tilts):
            worst = p.tolist()
        margins.append(eq.margin)
        residuals.append(eq.residual)
        moving = eq.frequencies_hz[eq.frequencies_hz > 0]
        if moving.size:
            freqs.append([float(moving.min()), float(moving.max())])
    return {
        "points": len(points), "with_rest": found, "stable": stable,
        "max_tilt_deg": float(max(tilts)) if tilts else None, "at": worst,
        "mean_tilt_deg": float(np.mean(tilts)) if tilts else None,
        "min_margin_n": float(min(margins)) if margins else None,
        "max_residual": float(max(residuals)) if residuals else None,
        "orientation_hz": ([float(min(f[0] for f in freqs)), float(max(f[1] for f in freqs))]
                           if freqs else None),
    }


def box_statics(n_space: int = 5, n_plane: int = 9,
                geometries: list[str] | None = None) -> dict[str, Any]:
    """The table's data (see the module docstring)."""
    names = geometries or list(GEOMETRIES)
    unknown = sorted(set(names) - set(GEOMETRIES))
    if unknown:
        raise ValueError(f"unknown geometries {unknown}; known: {sorted(GEOMETRIES)}")
    point_robot = load_robot()
    rows = []
    for name in names:
        text, attachments = GEOMETRIES[name]
        robot = box_robot(attachments, point_robot)
        row: dict[str, Any] = {"geometry": name, "what": text, "attachments": attachments}
        for region, points in grids(robot, n_space, n_plane).items():
            for rule in RULES:
                row[f"{region}_{rule}"] = _summary(robot, points, rule)
        rows.append(row)
    return {"robot": point_robot.name, "box": {"size_m": 2 * HALF, "mass_kg": point_robot.mass},
            "grid": {"workspace": n_space, "plane": n_plane}, "rules": list(RULES),
            "rows": rows, "notes": NOTES}


NOTES = [
    "A rest: force and moment balance (residual below 1e-6) with tensions inside the limits; "
    "stable: the Hessian of V = m g z + sum t_i L_i (tensions held) has no negative "
    "eigenvalue; a zero one is a neutral direction (yaw about a single tie point; every "
    "rotation for the point mass).",
    "Tilt: the angle between the box's z axis and the vertical at the stable rest; 180 deg is "
    "upside down (bottom corners: the box turns over to hang below them).",
    "Orientation frequencies: the rotational modes of the body alone under held tensions (drum "
    "inertia adds to the inertia and lowers them); a 10 Hz loop has its Nyquist frequency at "
    "5 Hz.",
    "Where the point mass cannot be held (tension limits) no geometry has a rest: 'with_rest' "
    "counts the points of the grid that have one (the solve is refined within 0.3 rad of the "
    "frozen-direction rest; a point it does not converge at counts as none).",
    "Straight cables from the exit points. Over the MuJoCo model's pulleys (spheres of "
    "pulley_radius: the cable wraps in the plane of its two ends, as a swivelling pulley's "
    "does) a cable leaves at its tangent point, up to pulley_radius from the exit point, so "
    "the rests there differ a little.",
]


def _cell(s: dict[str, Any]) -> str:
    if not s["with_rest"]:
        return "none"
    hz = s["orientation_hz"]
    freq = f"{hz[0]:.1f}-{hz[1]:.1f} Hz" if hz else "neutral"
    return (f"{s['with_rest']}/{s['points']}, stable {s['stable']}, tilt max "
            f"{s['max_tilt_deg']:.1f} deg, margin {s['min_margin_n']:.2f} N, {freq}")


def box_statics_markdown(data: dict[str, Any]) -> str:
    lines = ["# Box statics: rests of a 10 cm, 1 kg box on cdpr4's cables", "",
             f"Grid: {data['grid']['workspace']}^3 points over the workspace, "
             f"{data['grid']['plane']}^2 on the tracking plane z = 1 m (|x|, |y| <= 0.95 m). "
             "Cells: points with a rest / points, stable ones, max tilt, least tension margin, "
             "orientation modes.", "",
             "| geometry | workspace, least tilt | workspace, mid-range tensions | "
             "plane, least tilt | plane, mid-range tensions |",
             "|---|---|---|---|---|"]
    for row in data["rows"]:
        cells = [_cell(row[f"{region}_{rule}"]) for region in ("workspace", "plane")
                 for rule in data["rules"]]
        lines.append(f"| {row['geometry']}: {row['what']} | " + " | ".join(cells) + " |")
    lines += [""] + [f"- {note}" for note in data["notes"]]
    return "\n".join(lines) + "\n"


def box_statics_table(out: Path, n_space: int = 5, n_plane: int = 9) -> dict[str, Any]:
    """Write ``out/box_statics.{json,md}`` (with provenance); returns what was written."""
    return write_results(out / "box_statics.json", box_statics(n_space, n_plane),
                         box_statics_markdown)
