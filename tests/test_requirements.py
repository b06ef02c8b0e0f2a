"""The pinned toolchain (issue #23): every line of requirements/{base,build,test}.txt pinned with
==, the test tools kept out of the runtime requirements, requirements/lock.txt (``make lock``)
holding every input pin at its version with hashes and no CUDA build, and ``make setup``
installing from the lock, again whenever it changes."""

from __future__ import annotations

import os
import re
import subprocess
from dataclasses import dataclass
from pathlib import Path

from packaging.requirements import InvalidRequirement, Requirement
from packaging.utils import NormalizedName, canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
REQUIREMENTS = ROOT / 'requirements'
INPUTS = ('base.txt', 'build.txt', 'test.txt')
LOCK = REQUIREMENTS / 'lock.txt'
# Test, lint and docs tools: what only `make test` runs. None of them is a runtime requirement.
TEST_TOOLS = re.compile(
    r'(pytest(-.+)?|ruff|mypy|types-.+|colcon(-.+)?|mcap-ros2-support|websockets|mkdocs(-.+)?'
    r'|coverage)')
# What a CUDA build of torch pulls; the lock takes the CPU build (requirements/base.txt).
CUDA = re.compile(r'(nvidia-.+|triton|cuda-.+)')
_COMMENT = re.compile(r'(^|\s)#.*$')  # pip's rule: '#' at the start or after whitespace


@dataclass(frozen=True)
class Pin:
    """One requirement line: where it is, what it asks for, and the hashes the lock gives it."""

    where: str
    req: Requirement
    hashes: tuple[str, ...] = ()

    @property
    def name(self) -> NormalizedName:
        return canonicalize_name(self.req.name)

    @property
    def version(self) -> str | None:
        """The version of a single ``==`` pin (no wildcard), else None."""
        specs = list(self.req.specifier)
        if len(specs) == 1 and specs[0].operator == '==' and '*' not in specs[0].version:
            return specs[0].version
        return None


def read_input(path: Path) -> list[Pin]:
    """The requirement lines of one input file; an option line or a bad requirement is an error
    naming its line (options belong in the Makefile's lock command)."""
    pins = []
    for number, raw in enumerate(path.read_text().splitlines(), 1):
        line = _COMMENT.sub('', raw).strip()
        if not line:
            continue
        where = f'{path.name}:{number}'
        if line.startswith('-'):
            raise ValueError(f'{where}: option line {line!r} in a requirements input')
        try:
            pins.append(Pin(where, Requirement(line)))
        except InvalidRequirement as exc:
            raise ValueError(f'{where}: {exc}') from exc
    return pins


def read_lock(text: str) -> tuple[list[str], list[Pin]]:
    """The option lines and the entries (requirement and hashes) of a pip hash-checking file."""
    options, pins = [], []
    for number, raw in enumerate(re.sub(r'\\\n', ' ', text).splitlines(), 1):
        line = _COMMENT.sub('', raw).strip()
        if not line:
            continue
        if line.startswith('-'):
            options.append(line)
            continue
        spec, *hashes = re.split(r'\s+--hash=', line)
        pins.append(Pin(f'lock.txt entry {number}', Requirement(spec), tuple(hashes)))
    return options, pins


def inputs() -> dict[str, list[Pin]]:
    return {name: read_input(REQUIREMENTS / name) for name in INPUTS}


def test_every_input_line_is_pinned() -> None:
    loose = [f'{pin.where} {pin.req}' for pins in inputs().values() for pin in pins
             if pin.version is None]
    assert not loose, f'requirements not pinned with == (pin them, then `make lock`): {loose}'


def test_test_tools_are_not_runtime_requirements() -> None:
    pins = inputs()
    test_names = {pin.name for pin in pins['test.txt']}
    runtime_tools = [pin.where + ' ' + pin.name for pin in pins['base.txt']
                     if pin.name in test_names or TEST_TOOLS.fullmatch(pin.name)]
    assert not runtime_tools, f'test tools in the runtime requirements: {runtime_tools}'
    seen: dict[str, str] = {}
    twice = []
    for pin in (pin for file_pins in pins.values() for pin in file_pins):
        if pin.name in seen:
            twice.append(f'{pin.name} ({seen[pin.name]}, {pin.where})')
        seen.setdefault(pin.name, pin.where)
    assert not twice, f'pinned in more than one place: {twice}'


def test_lock_holds_every_input_pin_at_its_version() -> None:
    _, entries = read_lock(LOCK.read_text())
    locked = {pin.name: pin for pin in entries}
    stale = []
    for pin in (pin for file_pins in inputs().values() for pin in file_pins):
        entry = locked.get(pin.name)
        if entry is None or entry.version is None or not pin.req.specifier.contains(
                entry.version, prereleases=True):
            stale.append(f'{pin.where} {pin.req} (lock: {entry.req if entry else "absent"})')
    assert not stale, f'requirements/lock.txt is behind its inputs (run `make lock`): {stale}'


def test_lock_entries_are_pinned_and_hashed_and_cpu_only() -> None:
    options, entries = read_lock(LOCK.read_text())
    assert len(entries) > 100, f'only {len(entries)} entries in requirements/lock.txt'
    bad = [f'{pin.req} (hashes: {len(pin.hashes)})' for pin in entries
           if pin.version is None or not pin.hashes
           or not all(re.fullmatch(r'sha256:[0-9a-f]{64}', h) for h in pin.hashes)]
    assert not bad, f'lock entries without an exact pin or a sha256 hash: {bad}'
    # Only where torch's CPU build lies: an index line would tie the lock to one machine's mirror.
    assert all(option.startswith('--find-links ') for option in options), options
    cuda = [pin.name for pin in entries if CUDA.fullmatch(pin.name)]
    assert not cuda, f'the lock pulls CUDA packages: {cuda}'
    torch = next(pin for pin in entries if pin.name == 'torch')
    assert torch.version is not None and torch.version.endswith('+cpu'), torch.req


def test_setup_installs_from_the_lock_when_it_changes() -> None:
    """`make -n` with the lock marked new: the deps step reruns, installing the lock with hashes
    (and only it: an input that changed without `make lock` fails the tests above)."""
    env = {k: v for k, v in os.environ.items() if k not in ('MAKEFLAGS', 'MAKELEVEL', 'MFLAGS')}
    dry = subprocess.run(['make', '-n', '--no-print-directory', '-W', 'requirements/lock.txt',
                          'setup'], cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    installs = [line for line in dry.stdout.splitlines() if ' pip install ' in line]
    assert any('--require-hashes -r requirements/lock.txt' in line for line in installs), dry.stdout
    assert all('--require-hashes' in line or ' -e .' in line for line in installs), installs
