"""Wire time of the servo bus's control-cycle transactions (Dynamixel Protocol 2.0).

A byte on the wire is 10 bits (start, 8 data, stop). Per cycle with ``n`` drives:

* Goal Current: one SYNC_WRITE broadcast, ``14 + n * (1 + 2)`` bytes, no reply;
* present current/velocity/position: one SYNC_READ, ``14 + n`` bytes out, then one status
  packet of ``11 + 10`` bytes per drive, each after the drive's Return Delay Time.

USB-serial adapters add their own latency on top (an FTDI chip buffers up to its
``latency_timer``, 16 ms by default: set it to 1 ms). ``python -m cdpr_ros.hardware.timing``
writes ``results/servo_bus_timing.json`` (``rows``: :func:`table`) and ``.md``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cdpr_ros.hardware.dynamixel_table import BAUDRATES, PRESENT_BLOCK
from cdpr_ros.provenance import command_line, write_results

BITS_PER_BYTE = 10
SYNC_HEADER = 14  # header 4, id, length 2, instruction, address 2, data length 2, CRC 2
STATUS_OVERHEAD = 11  # header 4, id, length 2, instruction, error, CRC 2


def sync_write_bytes(n_drives: int, data_length: int) -> int:
    return SYNC_HEADER + n_drives * (1 + data_length)


def sync_read_bytes(n_drives: int, data_length: int) -> tuple[int, int]:
    """(instruction bytes, reply bytes of all drives)."""
    return SYNC_HEADER + n_drives, n_drives * (STATUS_OVERHEAD + data_length)


def cycle_timing(baudrate: int, n_drives: int = 4, return_delay_us: float = 0.0) -> dict:
    """Wire time (us) of one control cycle's write and read at ``baudrate``."""
    us_per_byte = BITS_PER_BYTE / baudrate * 1e6
    write = sync_write_bytes(n_drives, 2)
    read_out, read_back = sync_read_bytes(n_drives, PRESENT_BLOCK[1])
    write_us = write * us_per_byte
    read_us = (read_out + read_back) * us_per_byte + n_drives * return_delay_us
    return {
        "baudrate": baudrate,
        "n_drives": n_drives,
        "return_delay_us": return_delay_us,
        "write_bytes": write,
        "read_bytes": read_out + read_back,
        "write_us": round(write_us, 1),
        "read_us": round(read_us, 1),
        "cycle_us": round(write_us + read_us, 1),
        "max_rate_hz": round(1e6 / (write_us + read_us)),
    }


def table(n_drives: int = 4) -> list[dict]:
    rows = [cycle_timing(b, n_drives) for b in BAUDRATES if b >= 1_000_000]
    rows.append(cycle_timing(1_000_000, n_drives, return_delay_us=500.0))  # factory delay
    return rows


def markdown(rows: list[dict]) -> str:
    lines = ["| baud | return delay (us) | write (bytes, us) | read (bytes, us) | cycle (us) "
             "| max rate (Hz) |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['baudrate']} | {r['return_delay_us']:g} | {r['write_bytes']}, "
                     f"{r['write_us']:g} | {r['read_bytes']}, {r['read_us']:g} | "
                     f"{r['cycle_us']:g} | {r['max_rate_hz']} |")
    return "\n".join(lines) + "\n"


def markdown_file(data: dict) -> str:
    """``results/servo_bus_timing.md`` from its JSON."""
    return (f"Servo bus wire time per control cycle, {data['drives']} drives "
            "(`python -m cdpr_ros.hardware.timing`)\n\n" + markdown(data["rows"]))


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results"), help="output folder")
    parser.add_argument("--drives", type=int, default=4)
    args = parser.parse_args(argv)
    rows = table(args.drives)
    write_results(args.out / "servo_bus_timing.json", {"drives": args.drives, "rows": rows},
                  markdown_file, command_line("python -m cdpr_ros.hardware.timing", argv))
    print(markdown(rows), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
