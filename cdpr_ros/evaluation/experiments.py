"""The research results (``cdpr-eval paper | tracking | sweep | robustness | all``, and
``cdpr-eval paper-table``).

Every controller gets the same plant (fine physics unless ``--mode paper``; the sweep and
the robustness table run both plants, :data:`BOTH_PLANTS`), the same 0-15 N limits and the
same budget; PID and model-based gains come from their tuned tables (``cdpr-eval tune``),
tuned on trajectories that are not evaluated here. :func:`paper_exact_table` runs the authors'
published models (not shipped: a folder the user gives) in the ``paper_exact`` plant, in the
authors' order, with the paper's point counts, and our controllers beside them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cdpr_ros import progress
from cdpr_ros.control.base import Controller
from cdpr_ros.evaluation.foreign import (
    OBSERVATION_LAYOUTS,
    ForeignSpaces,
    load_foreign_controller,
    weights_sha256,
)
from cdpr_ros.evaluation.policy_metrics import policy_metrics
from cdpr_ros.evaluation.protocols import run_in_authors_order, run_timed
from cdpr_ros.evaluation.reporting import markdown_table, millimetres, write_table
from cdpr_ros.evaluation.runs import evaluate, make_controller
from cdpr_ros.model.dynamics import Realism
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.plotting import pyplot
from cdpr_ros.provenance import png_metadata, write_results
from cdpr_ros.reference.trajectories import (
    DEFAULT_PERIODS,
    PAPER_TRAJECTORIES,
    make_timed,
    waypoints,
)
from cdpr_ros.rl.manifest import read_manifest
from cdpr_ros.rl.task import TaskConfig

CONTROLLER_ORDER = ("ddpg", "td3", "ppo", "ppo_discrete", "trpo", "trpo_track", "ppo_track",
                    "ppo_track_slow", "ppo_residual", "pid", "model_based")
# controllers built from a tuned gains table (config/<name>_gains.yaml), not a policy file
TUNED_CONTROLLERS = ("pid", "model_based")
# the plants the dt sweep and the robustness table run in: the one our policies were trained
# in, then the authors' explicit Euler at dt (sim-to-sim transfer)
BOTH_PLANTS = ("fine", "paper")
# Table 1 of the paper (RMS, m). Their PID row came from another set-up (REFERENCE.md).
PAPER_TABLE = {
    "ddpg": {"circle": 0.0098, "spiral1": 0.0235, "spiral2": 0.0114},
    "ppo": {"circle": 0.0113, "spiral1": 0.0125, "spiral2": 0.0133},
    "trpo": {"circle": 0.0075, "spiral1": 0.0079, "spiral2": 0.0084},
    "pid": {"circle": 0.0489, "spiral1": 0.0149, "spiral2": 0.0167},
}
# Which paper row each of our controllers is compared with: its algorithm's. The paper's "DDPG"
# was TD3 (REFERENCE.md), so td3 and real DDPG are both set beside it.
PAPER_ROW = {"ddpg": "ddpg", "td3": "ddpg", "ppo": "ppo", "ppo_discrete": "ppo",
             "ppo_track": "ppo", "ppo_track_slow": "ppo", "ppo_residual": "ppo", "trpo": "trpo",
             "trpo_track": "trpo",
             "pid": "pid"}
SWEEP_DTS = (0.02, 0.05, 0.1, 0.2, 0.3, 0.5)


@dataclass(frozen=True)
class AuthorsModel:
    """One of the authors' published models (their repository, ``notebooks/models/<file>``),
    as their notebook 11 evaluated it, and the RMS (m) it printed (Table 1 rounds it)."""

    file: str
    algo: str
    spaces: ForeignSpaces
    spiral_points: int
    paper_row: str
    notebook_rms_m: dict[str, float]


_PAPER_EXACT = ForeignSpaces(obs_dim=9, action="continuous", dt=0.1, plant="paper_exact")
AUTHORS_MODELS: dict[str, AuthorsModel] = {
    "authors_trpo": AuthorsModel(
        "trpo_cdpr4_model.zip", "trpo", _PAPER_EXACT, 120, "trpo",
        {"circle": 0.007487804371173503, "spiral1": 0.007870396181250988,
         "spiral2": 0.008414436239584494}),
    "authors_ppo": AuthorsModel(
        "ppo_cdpr4_model_3m_timesteps.zip", "ppo",
        ForeignSpaces(obs_dim=9, action="discrete", levels=11, dt=0.1, plant="paper_exact"),
        60, "ppo",
        {"circle": 0.011269100794532498, "spiral1": 0.012525665302180671,
         "spiral2": 0.013252281175755368}),
    # the paper's "DDPG" (SB3's TD3); its file is not in the public repository's history
    "authors_td3": AuthorsModel(
        "mi93o31c/ddpg_cdpr4_model.zip", "td3", _PAPER_EXACT, 60, "ddpg",
        {"circle": 0.00980724650068434, "spiral1": 0.023572285235552465,
         "spiral2": 0.011420806107047344}),
}
# the paper's point counts: the circle's waypoints; spiral points per segment for our controllers
PAPER_CIRCLE_POINTS = 20
PAPER_SPIRAL_POINTS = (60, 120)
CONDITIONS = {
    "nominal": Realism(),
    "mass +20 %": Realism(mass_error=0.2),
    "mass -20 %": Realism(mass_error=-0.2),
    "sensor noise 1 mm": Realism(sensor_noise=0.001),
    "one-period delay": Realism(delay_steps=1),
}


def available_controllers(requested: list[str] | None = None) -> list[str]:
    """``requested``, or by default (in :data:`CONTROLLER_ORDER`) the tuned controllers
    (:data:`TUNED_CONTROLLERS`) and every shipped policy."""
    if requested:
        return requested
    shipped = set(read_manifest()["policies"])
    return [c for c in CONTROLLER_ORDER if c in TUNED_CONTROLLERS or c in shipped]


TUNED_NOTE = ("pid and model_based: the gains of their tuned tables (config/pid_gains.yaml, "
              "config/model_based_gains.yaml, tuned in the fine plant) for the nearest dt.")


def paper_table(out: Path, controllers: list[str], mode: str,
                robot: RobotDescription | None = None, mjcf: Path | None = None) -> dict:
    table, _ = evaluate(controllers, list(PAPER_TRAJECTORIES), "waypoint", 0.1, mode,
                        robot or load_robot(), mjcf=mjcf)
    for row in table["rows"]:
        paper_row = PAPER_TABLE.get(PAPER_ROW.get(row["controller"], ""), {})
        row["paper_rms_m"] = paper_row.get(row["trajectory"])
    table["notes"] = [
        "Waypoint protocol of the paper: up to 32 steps of 0.1 s per waypoint, or until within "
        "1 cm on every axis; error |p - w_k| at that moment; RMS over [0, e_1, ..., e_K].",
        "Same for every controller here: fine physics (1 ms velocity-Verlet), 0-15 N, spirals "
        "of 60 points per segment (the paper used 120 for TRPO), circle of 20 points.",
        "The paper's PID row came from another set-up (dt 1/60 s, unlimited forces, 100 steps "
        "per waypoint, 600-point spirals, RMS over every step): not comparable.",
        "Each row's paper RMS is its algorithm's row in the paper. The paper's DDPG is SB3's "
        "TD3 without action noise, so td3 and our real ddpg are both set beside it.",
        TUNED_NOTE,
    ]
    write_table(out / "paper_table", table, paper_table_markdown)
    return table


def paper_table_markdown(table: dict[str, Any]) -> str:
    """results/paper_table.md from its JSON."""
    return markdown_table(table["rows"],
                          [("controller", "controller"), ("trajectory", "trajectory"),
                           ("rms_m", "RMS (m)"), ("paper_rms_m", "paper RMS (m)"),
                           ("max_m", "max (m)"), ("sim_time_s", "sim time (s)"),
                           ("reached", "reached")],
                          "Table 1: waypoint protocol, dt = 0.1 s", table["notes"])


def tracking_table(out: Path, controllers: list[str], mode: str,
                   robot: RobotDescription | None = None, mjcf: Path | None = None) -> dict:
    table, _ = evaluate(controllers, list(PAPER_TRAJECTORIES), "timed", 0.1, mode,
                        robot or load_robot(), mjcf=mjcf)
    table["notes"] = [
        "Timed tracking at 10 Hz: the reference moves in time (circle once in 10 s, each "
        "spiral in 30 s, 2 s smooth start and stop), error |p(t) - p_ref(t)| at every control "
        "instant over the trajectory plus 2 s; same budget for every controller.",
        "ppo, ppo_discrete and trpo were trained to reach fixed targets (the paper's task) and "
        "see the moving reference only as a target: they lag it. td3, ddpg, trpo_track, "
        "ppo_track and ppo_track_slow (at dt = 0.3 s) were trained to track moving references "
        "(cdpr_ros.rl.tracking_task) and see the reference velocity. ppo_residual corrects "
        "model_based (on the gains recorded with it) by a learned acceleration "
        "(cdpr_ros.rl.residual_task).",
        TUNED_NOTE,
    ]
    write_table(out / "tracking_table", table, tracking_table_markdown)
    return table


def tracking_table_markdown(table: dict[str, Any]) -> str:
    """results/tracking_table.md from its JSON."""
    return markdown_table(table["rows"],
                          [("controller", "controller"), ("trajectory", "trajectory"),
                           ("period_s", "period (s)"), ("rms_m", "RMS (m)"),
                           ("max_m", "max (m)"), ("saturation_share", "saturated share")],
                          "Timed tracking, 10 Hz", table["notes"])


def dt_sweep(out: Path, controllers: list[str], mode: str,
             dts: tuple[float, ...] = SWEEP_DTS,
             plants: tuple[str, ...] = BOTH_PLANTS,
             robot: RobotDescription | None = None, mjcf: Path | None = None) -> dict:
    """Fig. 2 done right: a fixed time budget per waypoint (3.2 s) at every dt, in each of
    ``plants`` (rows carry ``plant``; ``mode`` is not used: both plants are run; ``mjcf``:
    the mujoco plant's user model)."""
    robot = robot or load_robot()
    rows = []
    for plant in plants:
        for dt in dts:
            for protocol in ("waypoint", "timed"):
                table, _ = evaluate(controllers, ["circle"], protocol, dt, plant, robot,
                                    budget_s=3.2, mjcf=mjcf if plant == "mujoco" else None)
                for row in table["rows"]:
                    rows.append({"plant": plant, "dt": dt, "protocol": protocol, **row})
    result = {"protocol": "waypoint and timed, circle", "budget_per_waypoint_s": 3.2,
              "plants": list(plants), "rows": rows,
              "notes": ["Each policy runs unchanged at every dt (it was trained at one dt, in "
                        "the fine plant); in the paper plant it is a sim-to-sim transfer.",
                        TUNED_NOTE]}
    write_results(out / "dt_sweep.json", result)
    _plot_sweep(out / "dt_sweep.png", rows, controllers, plants)
    return result


def _plot_sweep(path: Path, rows: list[dict], controllers: list[str],
                plants: tuple[str, ...]) -> None:
    """One row of subplots per plant: waypoint protocol left, timed tracking right."""
    plt = pyplot()
    fig, axes = plt.subplots(len(plants), 2, figsize=(10, 4 * len(plants)), squeeze=False)
    for plant, line in zip(plants, axes, strict=True):
        for ax, protocol in zip(line, ("waypoint", "timed"), strict=True):
            for name in controllers:
                pts = sorted((r["dt"], r["rms_m"]) for r in rows
                             if r["controller"] == name and r["protocol"] == protocol
                             and r["plant"] == plant)
                ax.plot([p[0] for p in pts], [p[1] * 1000 for p in pts], "o-", label=name)
            ax.axhline(20, color="grey", lw=0.8, ls="--")
            ax.set_xlabel("control period dt (s)")
            ax.set_ylabel("RMS error (mm)")
            ax.set_yscale("log")
            ax.set_title(f"{plant} plant: circle, "
                         + ("waypoint protocol (3.2 s per waypoint)" if protocol == "waypoint"
                            else "timed tracking"))
            ax.grid(True, which="both", alpha=0.4)
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90, metadata=png_metadata())
    plt.close(fig)


def robustness(out: Path, controllers: list[str], mode: str,
               plants: tuple[str, ...] = BOTH_PLANTS,
               trajectories: tuple[str, ...] = PAPER_TRAJECTORIES,
               conditions: dict[str, Realism] | None = None,
               robot: RobotDescription | None = None, mjcf: Path | None = None) -> dict:
    """Table 1 (waypoint protocol, dt = 0.1 s) under each of ``conditions`` (default
    :data:`CONDITIONS`) in each of ``plants`` (rows carry ``plant``; ``mode`` is not used;
    ``mjcf``: the mujoco plant's user model)."""
    robot = robot or load_robot()
    rows = []
    for plant in plants:
        for label, realism in (conditions or CONDITIONS).items():
            table, _ = evaluate(controllers, list(trajectories), "waypoint", 0.1, plant, robot,
                                realism=realism, mjcf=mjcf if plant == "mujoco" else None)
            rows += [{"plant": plant, "condition": label, **row} for row in table["rows"]]
    result = {"protocol": "waypoint", "dt": 0.1, "plants": list(plants), "rows": rows}
    write_table(out / "robustness", result, robustness_markdown)
    return result


def robustness_markdown(result: dict[str, Any]) -> str:
    """results/robustness.md from its JSON."""
    return markdown_table(result["rows"],
                          [("plant", "plant"), ("condition", "condition"),
                           ("controller", "controller"), ("trajectory", "trajectory"),
                           ("rms_m", "RMS (m)"), ("max_m", "max (m)"), ("reached", "reached")],
                          f"Robustness: waypoint protocol, dt = 0.1 s, under model errors "
                          f"(plants: {', '.join(result['plants'])})",
                          ["Each policy as trained (in the fine plant); in the paper plant it "
                           "is a sim-to-sim transfer.", TUNED_NOTE])


def _authors_order_rows(label: str, controller: Controller, robot: RobotDescription,
                        config: TaskConfig, spiral_points: int) -> list[dict[str, Any]]:
    """Rows of one run in the authors' order; the circle's has no spiral points."""
    trajectories = {"circle": waypoints("circle", PAPER_CIRCLE_POINTS),
                    "spiral1": waypoints("spiral1", spiral_points),
                    "spiral2": waypoints("spiral2", spiral_points)}
    results = run_in_authors_order(controller, robot, trajectories, config)
    progress.advance(len(results))
    return [{"controller": label, "trajectory": name,
             "spiral_points": None if name == "circle" else spiral_points, **res.summary()}
            for name, res in results.items()]


# Rows of our tuned controllers on gains re-tuned for the paper plant: label -> controller kind.
# Their tables: config/<kind>_gains_paper.yaml (:func:`paper_gains_file`).
RETUNED = {"pid_retuned": "pid", "model_based_retuned": "model_based"}
PAPER_PLANTS = ("paper", "paper_exact")  # a table tuned in either is tuned for this plant
OBJECTIVE_WORDS = {"both": "waypoint protocol and timed tracking",
                   "waypoint": "waypoint protocol only"}


def paper_gains_file(kind: str) -> Path:
    """The tuned table of ``kind`` (pid, model_based) re-tuned for the paper plant:
    ``config/<kind>_gains_paper.yaml``."""
    from cdpr_ros.control.gains import default_gains_file

    return default_gains_file(kind).with_name(f"{kind}_gains_paper.yaml")


def _gains_source(path: Path) -> dict[str, Any]:
    """What a (valid) tuned table says of itself: its file (``config/...`` for the package's),
    the plant it was tuned in, the tuner's objective (absent: both protocols) and its
    periods."""
    import yaml

    from cdpr_ros.paths import config_dir

    data = yaml.safe_load(path.read_text())
    try:
        shown = f"config/{path.resolve().relative_to(config_dir().resolve()).as_posix()}"
    except ValueError:
        shown = str(path)
    return {"file": shown, "tuned_in": data.get("mode"),
            "objective": data.get("objective", "both"),
            "periods_s": sorted(float(dt) for dt in data["gains"])}


def table_1_controller(name: str, robot: RobotDescription, gains: Path | None = None,
                       retuned_gains: dict[str, Path] | None = None,
                       ) -> tuple[Controller, dict[str, Any] | None]:
    """One of ours for :func:`paper_exact_table` (dt = 0.1 s) and, for a tuned controller,
    the source of its gains (None for a policy). ``pid`` and ``model_based`` read their
    package tables, as every command and node does (``gains``: another PID table);
    ``pid_retuned`` and ``model_based_retuned`` read the kind's table re-tuned for the paper
    plant (``retuned_gains[kind]``, default :func:`paper_gains_file`), which must hold
    dt = 0.1 s and say it was tuned in that plant."""
    from cdpr_ros.control.gains import default_gains_file

    kind = RETUNED.get(name)
    if kind is None:
        controller = make_controller(name, robot, 0.1, gains)
        if name not in RETUNED.values():
            return controller, None
        return controller, _gains_source(gains if gains and name == "pid"
                                         else default_gains_file(name))
    path = Path((retuned_gains or {}).get(kind) or paper_gains_file(kind))
    controller = make_controller(kind, robot, 0.1, {kind: path})  # validates the file
    source = _gains_source(path)
    if source["tuned_in"] not in PAPER_PLANTS:
        raise ValueError(f"{path}: tuned in the {source['tuned_in']} plant, but {name} is "
                         f"re-tuned for the paper plant (`cdpr-eval tune --controller {kind} "
                         f"--mode paper --dt 0.1 --out {path}`)")
    if not any(abs(dt - 0.1) < 1e-9 for dt in source["periods_s"]):
        raise ValueError(f"{path}: no gains for dt = 0.1 s (it holds {source['periods_s']})")
    return controller, source


def paper_exact_table(out: Path, authors_dir: Path, controllers: list[str],
                      gains: Path | None = None,
                      retuned_gains: dict[str, Path] | None = None) -> dict:
    """Table 1 in the ``paper_exact`` plant, waypoint protocol in the authors' order (hover
    test, circle, spiral 1, spiral 2 on one plant): the authors' models found in
    ``authors_dir`` (:data:`AUTHORS_MODELS`; a zip or its unzipped folder) with their point
    counts, beside the RMS their notebook printed and the paper's; then each of
    ``controllers`` (names, as ``cdpr-eval table`` takes them, or a :data:`RETUNED` label:
    :func:`table_1_controller`) with spirals of 60 and of 120 points per segment. Writes
    ``<out>/paper_exact_table.{json,md}``; the table's ``gains`` says where each tuned
    controller's gains came from (checked before any run)."""
    if not authors_dir.is_dir():
        raise FileNotFoundError(f"authors' models folder not found: {authors_dir}")
    robot = load_robot()
    sources: dict[str, dict[str, Any]] = {}  # the tuned rows' gains, checked before any run
    for name in controllers:
        source = table_1_controller(name, robot, gains, retuned_gains)[1]
        if source is not None:
            sources[name] = source
    rows: list[dict[str, Any]] = []
    models: dict[str, dict[str, Any]] = {}
    for label, model in AUTHORS_MODELS.items():
        path = authors_dir / model.file
        if not path.exists() and path.with_suffix("").is_dir():  # the zip, unzipped
            path = path.with_suffix("")
        if not path.exists():
            models[label] = {"file": model.file, "found": False}
            progress.advance(len(PAPER_TRAJECTORIES))  # planned, not run
            continue
        models[label] = {"file": path.relative_to(authors_dir).as_posix(), "found": True,
                         "algo": model.algo, "weights_sha256": weights_sha256(path)}
        controller = load_foreign_controller(path, model.algo, robot, model.spaces, label)
        for row in _authors_order_rows(label, controller, robot, model.spaces.task_config(),
                                       model.spiral_points):
            row["notebook_rms_m"] = model.notebook_rms_m[row["trajectory"]]
            row["paper_rms_m"] = PAPER_TABLE[model.paper_row][row["trajectory"]]
            rows.append(row)
    if not rows:
        raise FileNotFoundError(
            f"none of the authors' models is in {authors_dir}: looked for "
            f"{', '.join(m.file for m in AUTHORS_MODELS.values())}")
    config = TaskConfig(dt=0.1, mode="paper_exact")
    for name in controllers:
        for i, points in enumerate(PAPER_SPIRAL_POINTS):
            ours = table_1_controller(name, robot, gains, retuned_gains)[0]
            session = _authors_order_rows(name, ours, robot, config, points)
            rows += session if i == 0 else session[1:]  # the circle run is the same each time
    notes = [
        "Plant paper_exact: the authors' explicit Euler at dt = 0.1 s, the Jacobian of each "
        "trajectory's first step at the position the run before ended, the state stored as "
        "float32 after every step, a step that reaches the target and leaves the bounds "
        "counted as reached.",
        "Waypoint protocol as the authors ran it (their notebook 11): per controller one "
        "plant, a 499-step hover test from (0, 0, 1) towards (0, 0, 2), then the circle "
        f"({PAPER_CIRCLE_POINTS} points), spiral 1 and spiral 2 in that order; up to 32 steps "
        "per waypoint or until within 1 cm on every axis; RMS over [0, e_1, ..., e_K].",
        "Spiral points per segment: 120 for the authors' TRPO, 60 for their PPO and TD3, as "
        "in the paper; both for ours. notebook_rms_m: what the authors' notebook printed for "
        "the same model; paper_rms_m: Table 1 of the paper (rounded to 0.1 mm).",
        "Authors' models not found in the folder are left out (see models); the paper's PID "
        "row came from another set-up and is not reproduced here.",
    ]
    for name, source in sources.items():
        retuned = "re-tuned for this plant: " if name in RETUNED else ""
        notes.append(f"{name}: the gains of {source['file']} at dt = 0.1 s ({retuned}tuned "
                     f"in the {source['tuned_in']} plant on the tuning set of "
                     f"cdpr_ros/evaluation/tuning.py, objective: "
                     f"{OBJECTIVE_WORDS.get(source['objective'], source['objective'])}).")
    command = ("cdpr-eval paper-table --authors-models <folder>"
               + (f" --controllers {' '.join(controllers)}" if controllers else "")
               + (f" --gains {gains}" if gains else "")
               + (" --retuned-gains " + " ".join(f"{k}={v}" for k, v in retuned_gains.items())
                  if retuned_gains else ""))
    table = {"command": command, "protocol": "waypoint, authors' order",
             "plant": "paper_exact", "dt": 0.1, "steps_per_waypoint": 32, "models": models,
             "gains": sources, "rows": rows, "notes": notes}
    write_table(out / "paper_exact_table", table, paper_exact_markdown)
    return table


def paper_exact_markdown(table: dict[str, Any]) -> str:
    """results/paper_exact_table.md from its JSON."""
    return markdown_table(
        table["rows"],
        [("controller", "controller"), ("trajectory", "trajectory"),
         ("spiral_points", "spiral points"), ("rms_m", "RMS (mm)"),
         ("notebook_rms_m", "authors' notebook (mm)"), ("paper_rms_m", "paper (mm)"),
         ("max_m", "max (mm)"), ("sim_time_s", "sim time (s)"), ("reached", "reached")],
        "Table 1 in the paper-exact plant, the authors' order", table["notes"],
        formats=dict.fromkeys(("rms_m", "notebook_rms_m", "paper_rms_m", "max_m"), millimetres))


FOREIGN_COLUMNS = [("controller", "controller"), ("protocol", "protocol"),
                   ("trajectory", "trajectory"), ("rms_m", "RMS (mm)"), ("max_m", "max (mm)"),
                   ("sim_time_s", "sim time (s)"), ("reached", "reached")]


def evaluate_foreign(path: Path, algo: str, spaces: ForeignSpaces,
                     trajectories: list[str], spiral_points: int | None = None,
                     protocols: tuple[str, ...] = ("waypoint",),
                     out_stem: Path | None = None) -> tuple[dict, str]:
    """A foreign SB3 zip (:mod:`cdpr_ros.evaluation.foreign`) in ``spaces.plant`` at
    ``spaces.dt``: the waypoint protocol on ``trajectories`` in that order on one plant (in
    the paper_exact plant after the authors' hover test, as they ran it), and / or timed
    tracking. Returns the table and its Markdown; writes ``<out_stem>.{json,md}`` if given."""
    robot = load_robot()
    controller = load_foreign_controller(path, algo, robot, spaces)
    config = spaces.task_config()
    rows: list[dict[str, Any]] = []
    if "waypoint" in protocols:
        points = {name: waypoints(name, None if name == "circle" else spiral_points)
                  for name in trajectories}
        results = run_in_authors_order(controller, robot, points, config,
                                       hover_test=spaces.plant == "paper_exact")
        rows += [{"controller": controller.name, "protocol": "waypoint", "trajectory": name,
                  **res.summary()} for name, res in results.items()]
    if "timed" in protocols:
        for name in trajectories:
            timed = run_timed(controller, robot, make_timed(name, period=DEFAULT_PERIODS[name]),
                              spaces.dt, spaces.plant)
            rows.append({"controller": controller.name, "protocol": "timed", "trajectory": name,
                         **timed.summary()})
    table = {"file": str(path), "algo": algo, "plant": spaces.plant, "dt": spaces.dt,
             "observation": f"{spaces.obs_dim}-D ({OBSERVATION_LAYOUTS[spaces.obs_dim]})",
             "action": spaces.action, "levels": spaces.levels,
             "spiral_points": spiral_points or 60, "rows": rows}
    if out_stem is not None:
        write_table(out_stem, table, foreign_markdown)
    return table, foreign_markdown(table)


def foreign_markdown(table: dict[str, Any]) -> str:
    """The Markdown of :func:`evaluate_foreign`'s table."""
    title = f"{Path(table['file']).name}: {table['algo']}, {table['plant']} plant, " \
            f"dt = {table['dt']:g} s"
    return markdown_table(table["rows"], FOREIGN_COLUMNS, title,
                          formats=dict.fromkeys(("rms_m", "max_m"), millimetres))


Experiment = Callable[..., dict]
# name -> experiment(out folder, controllers, physics mode, **options), in the order `all` runs
# them; every one but metrics takes robot= and mjcf= (the sweep and robustness also plants=)
EXPERIMENTS: dict[str, Experiment] = {
    "paper": paper_table, "tracking": tracking_table, "sweep": dt_sweep,
    "robustness": robustness, "metrics": policy_metrics}
