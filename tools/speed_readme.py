"""Rewrite the "Speed" section of the docs from results/ (`make bench`'s files).

    .venv/bin/python -m tools.speed_readme

Every number in the section comes from results/bench.json, loop.json, loop_100hz.json,
training_speed.json and recorder.json; the tables are those files' Markdown, row for row. Every
"met / not met" and every comparison word is computed from those files, the targets from
:data:`bench.targets.TARGETS` (defined there once). A file without a key the section needs is an
error naming file and key (:class:`bench.targets.ResultsKeyError`); nothing falls back.
tests/test_speed_verdicts.py checks that the page holds what :func:`section` writes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script (tools/speed_readme.py): bench/ beside it
    sys.path.insert(0, str(ROOT))

from bench.targets import LOOP_1KHZ, TARGETS, ResultsKeyError, load, lookup, measure, met, pick  # noqa: E402

RESULTS = ROOT / "results"
TARGET = ROOT / "docs" / "speed.md"
START, END = "## Speed (`make bench`)", "<!-- end speed -->"
FILES = ("bench.json", "loop.json", "loop_100hz.json", "training_speed.json", "recorder.json")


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
    if which >= len(tables):
        raise ResultsKeyError(f"results/{name}: no table {which + 1} (it has {len(tables)})")
    return "\n".join(tables[which])


def verdict(ok: bool) -> str:
    return "met" if ok else "**not met**"


def than(a: float, b: float, more: str, less: str, same: str) -> str:
    """The comparison word for ``a`` against ``b`` (as printed: equal within 1e-12)."""
    return same if abs(a - b) <= 1e-12 * max(abs(a), abs(b), 1.0) else more if a > b else less


class Data:
    """The results files, read once; :meth:`get` a value by a path of keys."""

    def __init__(self, results: Path = RESULTS) -> None:
        self.json = {name: load(name, results) for name in FILES}

    def get(self, file: str, *path: Any) -> Any:
        return lookup(self.json[file], tuple(path), file)

    def value(self, target: str) -> float | None:
        t = TARGETS[target]
        return measure(t, self.json[t.file])

    def met(self, *targets: str) -> str:
        """"met" if every target is met, else "**not met**"."""
        return verdict(all(met(TARGETS[t], self.value(t)) for t in targets))


def section(results: Path = RESULTS) -> str:
    """The Speed section from the files in ``results``."""
    d = Data(results)
    bench, loop, l100 = "bench.json", "loop.json", "loop_100hz.json"
    training, recorder = "training_speed.json", "recorder.json"

    def ctrl(name: str, key: str = "p50_us") -> float:
        return float(d.get(bench, "controllers", pick(controller=name), key))

    def pct(x: float) -> str:
        return f"{100 * x:.0f} %"

    def run(file: str, rate: float, variant: str, *key: str) -> Any:
        return d.get(file, "rates", pick(rate_hz=rate), "product", variant, *key)

    def bare(file: str, rate: float, key: str) -> float:
        return float(d.get(file, "rates", pick(rate_hz=rate), "bare", key))

    composed, events = "pid/timer/events+composed", "pid/timer/events"
    algo = {a: d.get(training, "algos", pick(algo=a)) for a in ("ppo", "trpo")}
    share = {a: d.get(training, "algos", pick(algo=a), "share") for a in algo}
    fine = d.get(bench, "env", pick(plant="fine", n=4096))
    m = d.get(bench, "machine")
    k_variants = d.get(loop, "rates", pick(rate_hz=1000.0), "product")
    best = max(k_variants, key=lambda v: float(d.get(
        loop, "rates", pick(rate_hz=1000.0), "product", v, "achieved_rate_hz")))
    best_rate = float(d.get(loop, "rates", pick(rate_hz=1000.0), "product", best,
                            "achieved_rate_hz"))
    k_bare = bare(loop, 1000.0, "achieved_rate_hz")
    cpu = {v: run(loop, 1000.0, v, "cpu_share") for v in (events, composed)}
    single = float(run(loop, 1000.0, "pid/timer/single", "achieved_rate_hz"))
    k_events = float(run(loop, 1000.0, events, "achieved_rate_hz"))
    arb = float(run(loop, 100.0, "pid/timer/events+arbiter", "over_bare_p50"))
    no_arb = float(run(loop, 100.0, events, "over_bare_p50"))
    c100 = {w: float(run(l100, 100.0, composed, f"over_bare_{w}")) for w in ("p50", "p99")}
    b100 = {w: float(run(l100, 100.0, events, f"over_bare_{w}")) for w in ("p50", "p99")}
    rows, alone = d.get(recorder, "rates"), d.get(recorder, "alone")

    def rec(r: dict[str, Any], *key: str) -> Any:
        return lookup(r, key, recorder)

    lossy = [r for r in rows if rec(r, "lost") > 0]
    alone_clean = [float(rec(r, "achieved_publish_hz")) for r in alone if rec(r, "lost") == 0]
    alone_lossy = [float(rec(r, "rate_hz")) for r in alone if rec(r, "lost") > 0]
    loop_alone = float(d.get(recorder, "loop_alone", "achieved_rate_hz"))
    lossless = d.value("recorder_lossless_rate")
    t = TARGETS

    if lossy:
        first = lossy[0]
        beside = (f"Beside the loop the recorder first loses messages at a flood of "
                  f"{rec(first, 'rate_hz'):.0f} msg/s ({rec(first, 'lost')} of "
                  f"{rec(first, 'sent')}"
                  f"{', the lowest rate tried' if first is rows[0] else ''})")
        side_loop = float(rec(first, "loop", "achieved_rate_hz"))
        beside += (f", and the loop there holds {side_loop:.0f} commands/s, "
                   + than(side_loop, loop_alone, "more than", "less than", "as many as")
                   + f" the {loop_alone:.0f} it holds with the recorder and no flood")
    else:
        beside = "Beside the loop the recorder lost nothing at any rate tried"
    lines = [
        START, "",
        "`make bench` runs `python -m bench` (controller compute per command, policy inference, "
        "the batched env, the servo round trip), `python -m bench.loop` (the closed loop through "
        "the product's nodes against a bare rclpy ping-pong), `python -m bench.training` (PPO "
        "and TRPO training against the env alone) and `python -m bench.recorder` (the recorder "
        "beside a 1 kHz loop), each against a baseline measured in the same run. They write "
        "`results/bench.{json,md}`, `results/loop.{json,md}`, "
        "`results/training_speed.{json,md}` and `results/recorder.{json,md}`; the tables and "
        "figures below are theirs (`python -m tools.speed_readme` writes this section from them, "
        "every verdict computed against the targets of `bench/targets.py`; "
        "`tests/test_speed_verdicts.py` checks it). The machine: "
        f"{m['cpu']}, {m['cores']} cores, a shared VM: the same code measured another day "
        "gives other absolute numbers, so read the ratios. The soak (`make soak`) is its own "
        "target, under Real-time scheduling; `results/loop_100hz.*` come from the command on "
        "their first line (repeats at 100 Hz, outside `make bench`).", "",
        "**Controller compute per command** (`results/bench.md`; timed call by call, 20 000 "
        "calls):", "",
        table("bench.md", 0), "",
        f"- PID: {ctrl('pid'):.1f} µs at p50 (target {t['pid_p50'].text()}: "
        f"{d.met('pid_p50')}), x{ctrl('pid', 'speedup_p50'):.1f} the numpy path. Plain Python "
        "floats for four cables, the tension line in closed form (its null vector from the "
        "3 × 3 minors, the least-norm part from the 3 × 3 normal equations) instead of `pinv` "
        "and `svd`; equal to the numpy path to round-off (`tests/test_fast_paths.py`: 3000 "
        "random commands, the integral and saturation carried along, under 1e-9 N apart).",
        f"- A Box policy: `trpo` {ctrl('trpo'):.1f} µs, `ppo_track` {ctrl('ppo_track'):.1f} µs "
        f"(target {t['trpo_p50'].text()}: {d.met('trpo_p50', 'ppo_track_p50')}). The "
        "observation goes into a kept float32 buffer, each layer is `np.dot` into a kept buffer "
        "(cheaper per call than `np.matmul`), and the action is clipped and mapped in plain "
        "floats; bit for bit the numpy path for every shipped policy "
        "(`tests/test_fast_paths.py`). What is left is the network's eight numpy calls "
        f"({ctrl('trpo network'):.1f} µs).",
        f"- `ppo_residual` ({ctrl('ppo_residual'):.0f} µs) sits on the model-based controller "
        f"({ctrl('model_based'):.0f} µs), still numpy array code apart from its tension line "
        "(no target).", "",
        "**The batched env** (`results/bench.md`; `CDPRVecEnv`, uniformly random actions, "
        "auto-reset, 3 s per cell):", "",
        table("bench.md", 1), "",
        "- The fine plant's 1 ms velocity-Verlet sub-steps are a numba kernel "
        "(`cdpr_ros/model/fine_kernel.py`): the same operations in the same order as the numpy "
        "integrator it replaced, so bit for bit the same states (`tests/test_fine_kernel.py`: "
        "1 to 4096 robots, per-robot masses, 3, 4 and 6 cables, whole rollouts). From 256 "
        "robots it splits them over the cores, and with four cables keeps the state in columns "
        "so that each stage vectorises over robots. "
        f"At N = 4096: {fine['steps_per_s']:.0f} env-steps/s, x{fine['speedup']:.1f} the numpy "
        f"integrator (target {t['env_fine_4096'].text(fmt='.0f')}: {d.met('env_fine_4096')}).",
        "- Episode resets draw start and target points where the mass can be held "
        "(`statically_feasible`): now the batched closed-form tension line "
        "(`tension_line_closed`), with the same decisions as the pseudo-inverse and SVD on "
        "300 000 points (`tests/test_fine_kernel.py`).", "",
        "**Training** (`results/training_speed.md`; each algorithm as its "
        "`config/train/<algo>.yaml` builds it, 4 rollouts, one torch thread):", "",
        table("training_speed.md", 0), "",
        f"- The env is {pct(share['ppo']['env'])} of PPO's training time and "
        f"{pct(share['trpo']['env'])} of TRPO's: training runs at "
        f"{algo['ppo']['training_steps_per_s']:.0f} and "
        f"{algo['trpo']['training_steps_per_s']:.0f} env-steps/s, the env alone at "
        f"{algo['ppo']['env_alone_steps_per_s']:.0f}. The rest is the gradient updates "
        f"({pct(share['ppo']['gradient_updates'])} and "
        f"{pct(share['trpo']['gradient_updates'])}: PPO's epochs of minibatches, TRPO's "
        "conjugate gradient, line search and value-function epochs on the whole batch), then the "
        "policy's forward pass and the rollout buffer.", "",
        "**The closed loop** (`results/loop.md`; `sim_node` in real time with states at the "
        "rate, the controller at the rate, `trajectory_publisher` holding the start, each its "
        "own process unless composed, all on the normal scheduler, "
        f"{d.get(loop, 'duration_s'):g} s per run; `+composed`: the three in one `compose` "
        "process; `+arbiter`: the commands through `command_arbiter`; `+recorder`: "
        "`bag_recorder` recording state, commands and setpoints beside):", "",
        table("loop.md", 0), "",
        f"**At 100 Hz, {d.get(l100, 'repeat')} runs each** (`results/loop_100hz.md`, its first "
        "line the command; each repeat runs the bare baseline, then the two loops):", "",
        table("loop_100hz.md", 0), "",
        f"- At 100 Hz the composed loop is x{c100['p50']:.2f} / x{c100['p99']:.2f} the bare "
        f"round trip at p50 / p99 (target {t['loop_100hz_composed_over_bare_p50'].text()} at "
        "both: "
        f"{d.met('loop_100hz_composed_over_bare_p50', 'loop_100hz_composed_over_bare_p99')}), "
        f"three processes x{b100['p50']:.2f} / x{b100['p99']:.2f}. The absolute p99 target "
        f"({t['loop_100hz_composed_p99'].text()}) is {d.met('loop_100hz_composed_p99')}: "
        f"{run(l100, 100.0, composed, 'p99_ms'):.2f} ms, where the bare transport's own p99 is "
        f"{bare(l100, 100.0, 'p99_ms'):.2f} ms in the same runs. Where the time goes (three "
        "processes): the state reaches an observer "
        f"{run(l100, 100.0, events, 'state_arrival_p50_ms'):.2f} ms after its stamp (the "
        "sim's integration to the stamp, its publish and one hop) and the command "
        f"{run(l100, 100.0, events, 'p50_ms'):.2f} ms after it: the controller's hop is the "
        f"difference, against {bare(l100, 100.0, 'p50_ms'):.2f} ms for the bare transport's "
        "two hops.",
        f"- The arbiter's hop: x{arb:.2f} at 100 Hz, "
        + than(arb, no_arb, "above", "below", "equal to")
        + f" x{no_arb:.2f} without it, in the same run (`results/loop.md`).",
        f"- At 1 kHz the best run (`{best}`) holds {100 * best_rate / 1000:.1f} % of the rate "
        f"(target {LOOP_1KHZ.text(scale=0.1, unit='%')}: {d.met(LOOP_1KHZ.name)}), where the "
        f"bare ping-pong holds {100 * k_bare / 1000:.1f} %. Composed, the loop takes "
        f"{100 * sum(cpu[composed].values()):.0f} % of one core against "
        f"{100 * sum(cpu[events].values()):.0f} % for three processes.",
        "- The sim's share of one core at 1 kHz physics and 1 kHz states (three processes): "
        f"{pct(cpu[events]['sim_node'])}, the PID controller "
        f"{pct(cpu[events]['pid_controller'])}, the trajectory publisher "
        f"{pct(cpu[events]['trajectory_publisher'])} (`results/loop.json`, `cpu_share`).",
        "- The executor: the SingleThreadedExecutor (`CDPR_EXECUTOR=single`, the fallback) holds "
        f"{100 * single / 1000:.0f} % of 1 kHz, "
        + than(single, k_events, "more than", "less than", "as much as")
        + f" the {100 * k_events / 1000:.0f} % of the EventsExecutor, the default.", "",
        "**The recorder beside a 1 kHz loop** (`results/recorder.md`; the composed loop with "
        "`bag_recorder`, which also records `/bench/flood`: `EndEffectorState` from "
        f"{d.get(recorder, 'publishers')} publisher processes, the state topic's QoS (reliable, "
        "keep-last 5); lost = published - recorded, by sequence number, read back from the "
        "bag):", "",
        table("recorder.md", 0), "",
        table("recorder.md", 1), "",
        f"- Target ({t['recorder_lossless_rate'].text(fmt=',.0f').replace(',', ' ')} with "
        "nothing lost while the 1 kHz loop keeps its rate target): "
        f"{d.met('recorder_lossless_rate')}"
        + (f" (up to {lossless:.0f} msg/s)" if lossless is not None else "")
        + f". {beside}. Alone it records "
        + (f"up to {max(alone_clean):.0f} msg/s with nothing lost" if alone_clean
           else "no rate tried without loss")
        + (f" and loses from {min(alone_lossy):.0f} msg/s on" if alone_lossy else "")
        + ": a keep-last history of 5 at the publisher overwrites what the recorder has not "
        "yet acknowledged whenever it falls more than a few messages behind.", "",
    ]
    return "\n".join(lines) + "\n"


def replace_section(text: str, new: str, where: str = str(TARGET)) -> str:
    """``text`` with its part from START up to END replaced by ``new``."""
    if START not in text or END not in text:
        raise ValueError(f"{where}: no {START!r} ... {END!r} section to rewrite")
    start, end = text.index(START), text.index(END)
    return text[:start] + new + text[end:]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true",
                        help=f"only check that {TARGET.relative_to(ROOT)} holds the section "
                        "(exit 1 if not), write nothing")
    args = parser.parse_args(argv)
    try:
        new = section()
    except ResultsKeyError as exc:
        print(f"speed_readme: {exc}", file=sys.stderr)
        return 1
    text = replace_section(TARGET.read_text(), new)
    if args.check:
        same = text == TARGET.read_text()
        print(f"{TARGET.relative_to(ROOT)}: Speed section "
              f"{'up to date' if same else 'stale: run python -m tools.speed_readme'}")
        return 0 if same else 1
    TARGET.write_text(text)
    print(f"{TARGET.relative_to(ROOT)}: Speed section rewritten from results/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
