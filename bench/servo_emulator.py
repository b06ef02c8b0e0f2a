"""The emulated servo bus of ``bench.servo_round_trip``: the Protocol 2.0 emulator of
``tests/_dynamixel_emulator.py`` (test code, imported by path) serving the four drives on a pty,
in its own process (it shares no interpreter lock with the benchmark's observer).

``python -m bench.servo_emulator`` (what ``python -m bench.servo_round_trip --serve-emulator``
runs) prints the pty's path and serves until its stdin closes."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]
EMULATOR = ROOT / "tests" / "_dynamixel_emulator.py"
IDS = (1, 2, 3, 4)


def emulator_module() -> ModuleType:
    """``tests/_dynamixel_emulator.py`` (test code, not installed), imported by path."""
    spec = importlib.util.spec_from_file_location("_dynamixel_emulator", EMULATOR)
    if spec is None or spec.loader is None or not EMULATOR.is_file():
        raise FileNotFoundError(f"the Dynamixel emulator is not there: {EMULATOR} "
                                "(run this from a checkout)")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def serve_emulator() -> int:
    """The emulated drives on a pty; prints its path, serves until stdin closes."""
    with emulator_module().DynamixelEmulator(IDS) as emulator:
        print(emulator.port, flush=True)
        sys.stdin.read()
    return 0


class EmulatorProcess:
    """:func:`serve_emulator` as a child process; :attr:`port` is the pty to open."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "bench.servo_emulator"], cwd=ROOT,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None  # stdout=PIPE
        self.port = self.proc.stdout.readline().strip()
        if not self.port:
            self.close()
            raise RuntimeError(f"the emulator process exited (rc={self.proc.poll()}) "
                               "without a port")

    def close(self) -> None:
        if self.proc.stdin is not None and not self.proc.stdin.closed:
            self.proc.stdin.close()
        try:
            self.proc.wait(5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()

    def __enter__(self) -> EmulatorProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


if __name__ == "__main__":
    raise SystemExit(serve_emulator())
