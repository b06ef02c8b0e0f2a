"""The research results (``cdpr-eval paper | tracking | sweep | robustness | all``).

Every controller gets the same plant (fine physics unless ``--mode paper``), the same 0-15 N
limits and the same budget; PID gains come from the tuned table (``cdpr-eval tune``), tuned
on trajectories that are not evaluated here.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from cdpr_ros.evaluation.reporting import write_table
from cdpr_ros.evaluation.runs import evaluate
from cdpr_ros.model.dynamics import Realism
from cdpr_ros.model.robot import load_robot
from cdpr_ros.plotting import pyplot
from cdpr_ros.reference.trajectories import PAPER_TRAJECTORIES
from cdpr_ros.rl.manifest import read_manifest

CONTROLLER_ORDER = ("ddpg", "td3", "ppo", "ppo_discrete", "trpo", "trpo_track", "ppo_track",
                    "ppo_track_slow", "pid")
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
             "ppo_track": "ppo", "ppo_track_slow": "ppo", "trpo": "trpo", "trpo_track": "trpo",
             "pid": "pid"}
SWEEP_DTS = (0.02, 0.05, 0.1, 0.2, 0.3, 0.5)
CONDITIONS = {
    "nominal": Realism(),
    "mass +20 %": Realism(mass_error=0.2),
    "mass -20 %": Realism(mass_error=-0.2),
    "sensor noise 1 mm": Realism(sensor_noise=0.001),
    "one-period delay": Realism(delay_steps=1),
}


def available_controllers(requested: list[str] | None = None) -> list[str]:
    shipped = set(read_manifest()["policies"])
    names = requested or [c for c in CONTROLLER_ORDER if c == "pid" or c in shipped]
    return names


def paper_table(out: Path, controllers: list[str], mode: str) -> dict:
    robot = load_robot()
    table, _ = evaluate(controllers, list(PAPER_TRAJECTORIES), "waypoint", 0.1, mode, robot)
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
    ]
    write_table(out / "paper_table", table,
                [("controller", "controller"), ("trajectory", "trajectory"),
                 ("rms_m", "RMS (m)"), ("paper_rms_m", "paper RMS (m)"), ("max_m", "max (m)"),
                 ("sim_time_s", "sim time (s)"), ("reached", "reached")],
                "Table 1: waypoint protocol, dt = 0.1 s", table["notes"])
    return table


def tracking_table(out: Path, controllers: list[str], mode: str) -> dict:
    table, runs = evaluate(controllers, list(PAPER_TRAJECTORIES), "timed", 0.1, mode, load_robot())
    table["notes"] = [
        "Timed tracking at 10 Hz: the reference moves in time (circle once in 10 s, each "
        "spiral in 30 s, 2 s smooth start and stop), error |p(t) - p_ref(t)| at every control "
        "instant over the trajectory plus 2 s; same budget for every controller.",
        "ppo, ppo_discrete and trpo were trained to reach fixed targets (the paper's task) and "
        "see the moving reference only as a target: they lag it. td3, ddpg, trpo_track, "
        "ppo_track and ppo_track_slow (at dt = 0.3 s) were trained to track moving references "
        "(cdpr_ros.rl.tracking_task) and see the reference velocity.",
    ]
    write_table(out / "tracking_table", table,
                [("controller", "controller"), ("trajectory", "trajectory"),
                 ("period_s", "period (s)"), ("rms_m", "RMS (m)"), ("max_m", "max (m)"),
                 ("saturation_share", "saturated share")],
                "Timed tracking, 10 Hz", table["notes"])
    return table


def dt_sweep(out: Path, controllers: list[str], mode: str,
             dts: tuple[float, ...] = SWEEP_DTS) -> dict:
    """Fig. 2 done right: a fixed time budget per waypoint (3.2 s) at every dt."""
    robot = load_robot()
    rows = []
    for dt in dts:
        for protocol in ("waypoint", "timed"):
            table, _ = evaluate(controllers, ["circle"], protocol, dt, mode, robot,
                                 budget_s=3.2)
            for row in table["rows"]:
                rows.append({"dt": dt, "protocol": protocol, **row})
    result = {"protocol": "waypoint and timed, circle", "budget_per_waypoint_s": 3.2,
              "rows": rows}
    (out / "dt_sweep.json").write_text(json.dumps(result, indent=2) + "\n")
    _plot_sweep(out / "dt_sweep.png", rows, controllers)
    return result


def _plot_sweep(path: Path, rows: list[dict], controllers: list[str]) -> None:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, protocol in zip(axes, ("waypoint", "timed"), strict=True):
        for name in controllers:
            pts = sorted((r["dt"], r["rms_m"]) for r in rows
                         if r["controller"] == name and r["protocol"] == protocol)
            ax.plot([p[0] for p in pts], [p[1] * 1000 for p in pts], "o-", label=name)
        ax.axhline(20, color="grey", lw=0.8, ls="--")
        ax.set_xlabel("control period dt (s)")
        ax.set_ylabel("RMS error (mm)")
        ax.set_yscale("log")
        ax.set_title(f"circle, {protocol} protocol (3.2 s per waypoint)"
                     if protocol == "waypoint" else "circle, timed tracking")
        ax.grid(True, which="both", alpha=0.4)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def robustness(out: Path, controllers: list[str], mode: str) -> dict:
    robot = load_robot()
    rows = []
    for label, realism in CONDITIONS.items():
        table, _ = evaluate(controllers, list(PAPER_TRAJECTORIES), "waypoint", 0.1, mode, robot,
                             realism=realism)
        rows += [{"condition": label, **row} for row in table["rows"]]
    result = {"protocol": "waypoint", "dt": 0.1, "rows": rows}
    write_table(out / "robustness", result,
                [("condition", "condition"), ("controller", "controller"),
                 ("trajectory", "trajectory"), ("rms_m", "RMS (m)"), ("max_m", "max (m)"),
                 ("reached", "reached")],
                "Robustness: waypoint protocol, dt = 0.1 s, under model errors")
    return result


def measure_metrics(policy: str, mode: str = "fine") -> dict[str, float]:
    """The manifest's metrics of one policy (name or zip path): waypoint RMS on the three
    trajectories and timed RMS on the circle, at dt = 0.1 s (m, rounded to 1 um)."""
    robot = load_robot()
    waypoint, _ = evaluate([policy], list(PAPER_TRAJECTORIES), "waypoint", 0.1, mode, robot)
    timed, _ = evaluate([policy], ["circle"], "timed", 0.1, mode, robot)
    metrics = {f"waypoint_{r['trajectory']}_rms_m": round(r["rms_m"], 6)
               for r in waypoint["rows"]}
    metrics["timed_circle_rms_m"] = round(timed["rows"][0]["rms_m"], 6)
    return metrics


def policy_metrics(out: Path, controllers: list[str], mode: str) -> dict:
    """Write each shipped policy's metrics into the manifest, with test thresholds (5 % and
    0.5 mm over what was measured) that ``tests/test_policies.py`` holds the zips to."""
    from cdpr_ros.paths import policies_dir
    from cdpr_ros.rl.manifest import write_manifest

    data = read_manifest()
    names = [c for c in controllers if c in data["policies"]]
    for name in names:
        metrics = measure_metrics(name, mode)
        entry = data["policies"][name]
        entry["metrics"] = metrics
        entry["thresholds"] = {k: round(v * 1.05 + 0.0005, 6) for k, v in metrics.items()}
        print(f"{name}: {metrics}")
    write_manifest(policies_dir(), data)
    return data


Experiment = Callable[[Path, list[str], str], dict]
# name -> experiment(out folder, controllers, physics mode), in the order `all` runs them
EXPERIMENTS: dict[str, Experiment] = {
    "paper": paper_table, "tracking": tracking_table, "sweep": dt_sweep,
    "robustness": robustness, "metrics": policy_metrics}
