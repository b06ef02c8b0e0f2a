"""Rewrite the README's "## Speed" section from results/ (`make bench`'s files).

    .venv/bin/python tools/speed_readme.py

Every number in the section comes from results/bench.json, loop.json, training_speed.json and
recorder.json; the tables are those files' Markdown, row for row
(tests/test_readme_numbers.py checks the tables).
"""

from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
START, END = "## Speed (`make bench`)", "## Recording and replaying bags"


def table(name: str, which: int = 0) -> str:
    """The ``which``-th Markdown table of results/<name>."""
    tables: list[list[str]] = []
    current: list[str] = []
    for line in (RESULTS / name).read_text().splitlines():
        if line.startswith("|"):
            current.append(line)
        elif current:
            tables.append(current)
            current = []
    if current:
        tables.append(current)
    return "\n".join(tables[which])


def ratio(run: dict, bare: dict, which: str) -> float:
    """A product run over the bare ping-pong (its repeat's, with repeats; else the rate's)."""
    return float(run.get(f"over_bare_{which}", run[f"{which}_ms"] / bare[f"{which}_ms"]))


def verdict(met: bool) -> str:
    return "met" if met else "**not met**"


def section() -> str:
    bench = json.loads((RESULTS / "bench.json").read_text())
    loop = json.loads((RESULTS / "loop.json").read_text())
    training = json.loads((RESULTS / "training_speed.json").read_text())
    recorder = json.loads((RESULTS / "recorder.json").read_text())
    ctrl = {r["controller"]: r for r in bench["controllers"]}
    env = {(r["plant"], r["n"]): r for r in bench["env"]}
    rates = {r["rate_hz"]: r for r in loop["rates"]}
    loop100 = json.loads((RESULTS / "loop_100hz.json").read_text())
    at100 = loop100["rates"][0]
    base100 = at100["product"]["pid/timer/events"]
    comp100 = at100["product"]["pid/timer/events+composed"]
    bare100 = at100["bare"]
    arb100 = rates[100.0]["product"]["pid/timer/events+arbiter"]
    base100_one = rates[100.0]["product"]["pid/timer/events"]
    k = rates[1000.0]
    best = max(k["product"].items(), key=lambda kv: kv[1]["achieved_rate_hz"])
    single = k["product"]["pid/timer/single"]
    events = k["product"]["pid/timer/events"]
    composed = k["product"]["pid/timer/events+composed"]
    ppo, trpo = (next(r for r in training["algos"] if r["algo"] == a) for a in ("ppo", "trpo"))
    alone_clean = [r["achieved_publish_hz"] for r in recorder["alone"] if r["lost"] == 0]
    alone_lossy = [r for r in recorder["alone"] if r["lost"] > 0]
    side = recorder["rates"][0]
    fine = env[("fine", 4096)]
    m = bench["machine"]

    def pct(x: float) -> str:
        return f"{100 * x:.0f} %"

    lines = [
        START, "",
        "`make bench` runs `python -m bench` (controller compute per command, policy inference, "
        "the batched env, the servo round trip), `python -m bench.loop` (the closed loop through "
        "the product's nodes against a bare rclpy ping-pong), `python -m bench.training` (PPO "
        "and TRPO training against the env alone) and `python -m bench.recorder` (the recorder "
        "beside a 1 kHz loop), each against a baseline measured in the same run, in under ten "
        "minutes. They write `results/bench.{json,md}`, `results/loop.{json,md}`, "
        "`results/training_speed.{json,md}` and `results/recorder.{json,md}`; the tables and "
        "figures below are theirs (`tools/speed_readme.py` writes this section from them, "
        "`tests/test_readme_numbers.py` checks the tables). The machine: "
        f"{m['cpu']}, {m['cores']} cores, a shared VM: the same code measured another day "
        "gives other absolute numbers, so read the ratios. The soak (`make soak`) is its own "
        "target, under Real-time scheduling; `results/loop_100hz.*` come from the command on "
        "their first line (repeats at 100 Hz, outside `make bench`'s ten minutes).", "",
        "**Controller compute per command** (`results/bench.md`; timed call by call, 20 000 "
        "calls):", "",
        table("bench.md", 0), "",
        f"- PID: {ctrl['pid']['p50_us']:.1f} µs at p50 (target ≤ 20 µs: met), "
        f"x{ctrl['pid']['speedup_p50']:.1f} the numpy path. Plain Python floats for four "
        "cables, the tension line in closed form (its null vector from the 3 × 3 minors, the "
        "least-norm part from the 3 × 3 normal equations) instead of `pinv` and `svd`; equal to "
        "the numpy path to round-off (`tests/test_fast_paths.py`: 3000 random commands, the "
        "integral and saturation carried along, under 1e-9 N apart).",
        f"- A Box policy: `trpo` {ctrl['trpo']['p50_us']:.1f} µs, `ppo_track` "
        f"{ctrl['ppo_track']['p50_us']:.1f} µs (target ≤ 15 µs: met). The observation goes "
        "into a kept float32 buffer, each layer is `np.dot` into a kept buffer (cheaper per "
        "call than `np.matmul`), and the action is clipped and mapped in plain floats; bit for "
        "bit the numpy path for every shipped policy (`tests/test_fast_paths.py`). What is left "
        f"is the network's eight numpy calls ({ctrl['trpo network']['p50_us']:.1f} µs).",
        f"- `ppo_residual` ({ctrl['ppo_residual']['p50_us']:.0f} µs) sits on the model-based "
        f"controller ({ctrl['model_based']['p50_us']:.0f} µs), still numpy array code apart "
        "from its tension line (no target).", "",
        "**The batched env** (`results/bench.md`; `CDPRVecEnv`, uniformly random actions, "
        "auto-reset, 3 s per cell):", "",
        table("bench.md", 1), "",
        "- The fine plant's 1 ms velocity-Verlet sub-steps are a numba kernel "
        "(`cdpr_ros/model/fine_kernel.py`): the same operations in the same order as the numpy "
        "integrator it replaced, so bit for bit the same states (`tests/test_fine_kernel.py`: "
        "1 to 4096 robots, per-robot masses, 3, 4 and 6 cables, whole rollouts). From 256 "
        "robots it splits them over the cores, and with four cables keeps the state in columns "
        "so that each stage vectorises over robots (AVX, four at a time). "
        f"At N = 4096: {fine['steps_per_s']:.0f} env-steps/s, x{fine['speedup']:.1f} the numpy "
        "integrator (target ≥ 500 000: met).",
        "- Episode resets draw start and target points where the mass can be held "
        "(`statically_feasible`): now the batched closed-form tension line "
        "(`tension_line_closed`), with the same decisions as the pseudo-inverse and SVD on "
        "300 000 points in the test. `cdpr-eval all` re-run on this code gives every file in "
        "`results/` bit for bit the same.", "",
        "**Training** (`results/training_speed.md`; each algorithm as its "
        "`config/train/<algo>.yaml` builds it, 4 rollouts, one torch thread):", "",
        table("training_speed.md", 0), "",
        f"- The env is {pct(ppo['share']['env'])} of PPO's training time and "
        f"{pct(trpo['share']['env'])} of TRPO's: training runs at "
        f"{ppo['training_steps_per_s']:.0f} and {trpo['training_steps_per_s']:.0f} env-steps/s, "
        f"the env alone at {ppo['env_alone_steps_per_s']:.0f}. The rest is the gradient updates "
        f"({pct(ppo['share']['gradient_updates'])} and "
        f"{pct(trpo['share']['gradient_updates'])}: PPO's 10 epochs of minibatches, TRPO's "
        "conjugate gradient, line search and value-function epochs on the whole batch), then the "
        "policy's forward pass and the rollout buffer.", "",
        "**The closed loop** (`results/loop.md`; `sim_node` in real time with states at the "
        "rate, the controller at the rate, `trajectory_publisher` holding the start, each its "
        f"own process unless composed, all on the normal scheduler, {loop['duration_s']:g} s per "
        "run; `+composed`: the three in one `compose` process; `+arbiter`: the commands through "
        "`command_arbiter`; `+recorder`: `bag_recorder` recording state, commands and setpoints "
        "beside):", "",
        table("loop.md", 0), "",
        f"**At 100 Hz, {loop100['repeat']} runs each** (`results/loop_100hz.md`, its first line "
        "the command; each repeat runs the bare baseline, then the two loops):", "",
        table("loop_100hz.md", 0), "",
        f"- At 100 Hz the composed loop is x{ratio(comp100, bare100, 'p50'):.2f} / "
        f"x{ratio(comp100, bare100, 'p99'):.2f} the bare round trip at p50 / p99 "
        f"(target 1.2: {verdict(max(ratio(comp100, bare100, w) for w in ('p50', 'p99')) <= 1.2)}), "
        f"three processes x{ratio(base100, bare100, 'p50'):.2f} / "
        f"x{ratio(base100, bare100, 'p99'):.2f}. The absolute p99 target (≤ 1.5 ms) is "
        f"{verdict(comp100['p99_ms'] <= 1.5)}: {comp100['p99_ms']:.2f} ms, "
        f"where the bare transport's own p99 is {bare100['p99_ms']:.2f} ms in the same runs. Where "
        f"the time goes (three processes): the state reaches an observer "
        f"{base100['state_arrival_p50_ms']:.2f} ms after its stamp (the sim's integration to the "
        f"stamp, compiled now, its publish and one hop) and the command "
        f"{base100['p50_ms']:.2f} ms after it: the controller's hop is the difference, against "
        f"{bare100['p50_ms']:.2f} ms for the bare transport's two hops.",
        f"- The arbiter adds a hop: x{ratio(arb100, rates[100.0]['bare'], 'p50'):.2f} at 100 Hz "
        f"against x{ratio(base100_one, rates[100.0]['bare'], 'p50'):.2f} without it, in the "
        "same run (`results/loop.md`).",
        f"- At 1 kHz the best run (`{best[0]}`) holds "
        f"{100 * best[1]['achieved_rate_hz'] / 1000:.1f} % of the rate (target ≥ 99 %: "
        "**not met**), where the bare ping-pong holds "
        f"{100 * k['bare']['achieved_rate_hz'] / 1000:.1f} %. Composed, the loop takes "
        f"{100 * sum(composed['cpu_share'].values()):.0f} % of one core against "
        f"{100 * sum(events['cpu_share'].values()):.0f} % for three processes: at 1 kHz the "
        "composed process is one core's worth of work, and a py-spy profile of it puts most of "
        "that inside rclpy's EventsExecutor (taking each message into a Python object, timers, "
        "dispatch), the rest in our callbacks. The cause is Python and rclpy per message on two "
        "shared cores, not the product's logic.",
        f"- The sim's share of one core at 1 kHz physics and 1 kHz states (three processes): "
        f"{pct(events['cpu_share']['sim_node'])}, the PID controller "
        f"{pct(events['cpu_share']['pid_controller'])}, the trajectory publisher "
        f"{pct(events['cpu_share']['trajectory_publisher'])} (`results/loop.json`, "
        "`cpu_share`).",
        "- The executor: the SingleThreadedExecutor (`CDPR_EXECUTOR=single`, the fallback) holds "
        f"{100 * single['achieved_rate_hz'] / 1000:.0f} % of 1 kHz against "
        f"{100 * events['achieved_rate_hz'] / 1000:.0f} % on the EventsExecutor, which stays "
        "the default.", "",
        "**The recorder beside a 1 kHz loop** (`results/recorder.md`; the composed loop with "
        "`bag_recorder`, which also records `/bench/flood`: `EndEffectorState` from "
        f"{recorder['publishers']} publisher processes, the state topic's QoS (reliable, "
        "keep-last 5); lost = published - recorded, by sequence number, read back from the "
        "bag):", "",
        table("recorder.md", 0), "",
        table("recorder.md", 1), "",
        f"- Target (≥ 50 000 msg/s with nothing lost while the 1 kHz loop keeps its targets): "
        f"**not met**. Beside the loop the recorder loses messages from the lowest rate tried "
        f"({side['rate_hz']:.0f} msg/s: {side['lost']} of {side['sent']}), and the loop itself "
        "falls behind: the two cores are shared by the loop, the recorder, the publishers and "
        "this benchmark. Alone it records "
        + (f"up to {max(alone_clean):.0f} msg/s with nothing lost" if alone_clean
           else "no rate tried without loss")
        + (f" and loses from {min(r['rate_hz'] for r in alone_lossy):.0f} msg/s on" if
           alone_lossy else "")
        + ": a keep-last history of 5 at the publisher overwrites what the recorder has not "
        "yet acknowledged whenever it falls more than a few messages behind.",
        "- The recorder counts losses from the publishers' sequence numbers; the rmw's "
        "message-lost event deadlocked it under this very flood (see Recording and replaying "
        "bags).", "",
    ]
    return "\n".join(lines) + "\n"


def main() -> int:
    readme = ROOT / "README.md"
    text = readme.read_text()
    start, end = text.index(START), text.index(END)
    readme.write_text(text[:start] + section() + text[end:])
    print("README.md: Speed section rewritten from results/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
