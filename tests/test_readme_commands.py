"""Every command that README.md and docs/*.md tell a user to run exists (issue #23).

Commands are read from the pages' code blocks and inline code: console scripts (``cdpr-*``,
``.venv/bin/X``, ``ros2 run cdpr_ros X``: setup.py's console_scripts, installed in the venv;
a dependency's own ``.venv/bin`` tool only has to be there),
``python -m M`` modules, ``tools/`` scripts, ``make`` targets and ``ros2 launch cdpr_ros F``
launch files. The argparse ones answer ``--help`` (their subcommand's too), in one interpreter
(this file run as a script), and the options the page gives are theirs; the ROS executables
(rclpy arguments only, no --help) import their entry point. ``ros2`` itself is not installable
here. Every console script is named on some page and in the pages' list of executables.
"""

from __future__ import annotations

import ast
import contextlib
import functools
import io
import json
import os
import re
import runpy
import shlex
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from importlib.util import find_spec
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PAGES = (ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md')))
VENV_BIN = Path(sys.executable).parent
CDPR_TOOL = re.compile(r'cdpr-[a-z]+(-[a-z]+)*')
SEPARATORS = {'&&', '||', ';', '|'}


@dataclass(frozen=True)
class Command:
    """One command a page gives: where, what kind (executable, ros2 run, module, file, make,
    launch), the name it runs and the words after it."""

    where: str
    kind: str
    name: str
    args: tuple[str, ...]


def console_scripts() -> dict[str, str]:
    """setup.py's console_scripts, name -> 'module:function' (read, not run)."""
    for node in ast.walk(ast.parse((ROOT / 'setup.py').read_text())):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values, strict=True):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    entries = ast.literal_eval(value)
                    return dict(e.replace(' ', '').split('=', 1) for e in entries)
    raise AssertionError('setup.py has no console_scripts')


def _classify(where: str, words: list[str], block: bool, scripts: dict[str, str]) -> Command | None:
    while words and (words[0] == '$' or re.fullmatch(r'\w+=.*', words[0])):
        words = words[1:]  # a prompt, VAR=value
    if not words:
        return None
    first, rest = words[0], tuple(words[1:])
    exe = first.removeprefix('.venv/bin/')
    if exe in ('python', 'python3'):
        if rest[:1] == ('-m',) and len(rest) > 1:
            return Command(where, 'module', rest[1], rest[2:])
        if rest and rest[0].endswith('.py'):
            return Command(where, 'file', rest[0], rest[1:])
        return None
    if first == 'ros2' and rest[:1] in (('run',), ('launch',)) and len(rest) > 2:
        package, name = rest[1], rest[2]
        name = name if package == 'cdpr_ros' else f'{package}/{name}'
        return Command(where, 'ros2 run' if rest[0] == 'run' else 'launch', name, rest[3:])
    if first == 'make':
        targets = [w for w in rest if not w.startswith('-') and '=' not in w]
        return Command(where, 'make', targets[0] if targets else 'help', rest)
    if exe in scripts or CDPR_TOOL.fullmatch(exe) or (block and first != exe):
        return Command(where, 'executable', exe, rest)
    if block and first.startswith('tools/'):
        return Command(where, 'file', first, rest)
    return None


def _commands(where: str, text: str, block: bool, scripts: dict[str, str]) -> Iterator[Command]:
    try:
        words = shlex.split(text, comments=True)
    except ValueError:  # prose in backticks, not a command line
        return
    segment: list[str] = []
    for word in [*words, ';']:
        if word in SEPARATORS:
            command = _classify(where, segment, block, scripts)
            if command is not None:
                yield command
            segment = []
        else:
            segment.append(word)


def _logical_lines(block: str) -> Iterator[tuple[int, str]]:
    """A code block's lines with backslash continuations joined, each with its first line's
    offset in the block."""
    start, parts = 0, list[str]()
    for offset, text in enumerate(block.splitlines()):
        if not parts:
            start = offset
        parts.append(text.removesuffix('\\'))
        if not text.endswith('\\'):
            yield start, ' '.join(parts)
            parts = []
    if parts:
        yield start, ' '.join(parts)


@functools.cache
def page_commands() -> tuple[Command, ...]:
    """The commands of every page, from code blocks (line by line, continuations joined) and
    inline code spans."""
    from markdown_it import MarkdownIt

    scripts, parser = console_scripts(), MarkdownIt('commonmark')
    found: list[Command] = []
    for page in PAGES:
        for token in parser.parse(page.read_text()):
            line = (token.map[0] + 1) if token.map else 0
            where = f'{page.relative_to(ROOT)}:{line}'
            if token.type in ('code_block', 'fence'):
                first = line + (token.type == 'fence')
                for offset, text in _logical_lines(token.content):
                    found += _commands(f'{page.relative_to(ROOT)}:{first + offset}', text, True,
                                       scripts)
            elif token.type == 'inline':
                for child in token.children or []:
                    if child.type == 'code_inline':
                        found += _commands(where, child.content, False, scripts)
    return tuple(found)


def make_targets() -> set[str]:
    text = (ROOT / 'Makefile').read_text()
    return set(re.findall(r'^([A-Za-z][\w.-]*)\s*:(?!=)', text, re.M))


def _missing(command: Command, scripts: dict[str, str], targets: set[str]) -> str | None:
    """Why the command does not exist here, or None."""
    name = command.name
    if command.kind in ('executable', 'ros2 run'):
        if name not in scripts and (command.kind == 'ros2 run' or CDPR_TOOL.fullmatch(name)
                                    or not (VENV_BIN / name).is_file()):
            return 'no console_scripts entry in setup.py defines it'
        if not (VENV_BIN / name).is_file():
            return f'not installed in {VENV_BIN} (make setup)'
    elif command.kind == 'launch':
        if not (ROOT / 'launch' / name).is_file():
            return 'no such launch file in launch/'
    elif command.kind == 'make':
        if name not in targets:
            return 'no such Makefile target'
    elif command.kind == 'module':
        if find_spec(name) is None:
            return 'no such module'
    elif command.kind == 'file':
        path = ROOT / name
        if not path.is_file():
            return 'no such file'
        if path.suffix != '.py' and not os.access(path, os.X_OK):
            return 'not executable'
    return None


def _source(command: Command, scripts: dict[str, str]) -> Path | None:
    """The file whose parser answers --help: the script, the module (a package's __main__), the
    console script's module; None for what runs no argparse."""
    if command.kind == 'file':
        return ROOT / command.name if command.name.endswith('.py') else None
    module = command.name if command.kind == 'module' else scripts[command.name].split(':')[0]
    spec = find_spec(module)
    if spec is None or spec.origin is None:
        return None
    if command.kind == 'module' and spec.submodule_search_locations is not None:
        return Path(spec.origin).with_name('__main__.py')  # python -m PACKAGE
    return Path(spec.origin)


def _help_job(command: Command, scripts: dict[str, str]) -> dict[str, Any]:
    """What the runner runs for a command: its --help, and the subcommand the page gives."""
    args = list(command.args[:command.args.index('--ros-args')] if '--ros-args' in command.args
                else command.args)
    positional = [w for i, w in enumerate(args)
                  if not w.startswith('-') and (i == 0 or not args[i - 1].startswith('-'))]
    target = scripts.get(command.name, command.name)
    return {'kind': command.kind, 'target': target, 'name': command.name,
            'positional': positional[:1]}


def test_page_commands_exist() -> None:
    scripts, targets = console_scripts(), make_targets()
    commands = page_commands()
    assert len({c.name for c in commands}) > 10, [c.name for c in commands]
    missing = sorted({f'{c.where} {c.name}: {why}' for c in commands
                      if (why := _missing(c, scripts, targets)) is not None})
    assert not missing, 'commands the pages give that do not exist:\n' + '\n'.join(missing)


def executables_lists() -> dict[str, set[str]]:
    """The pages' lists of executables (a paragraph that starts 'Executables'): where, and the
    names it gives in inline code."""
    from markdown_it import MarkdownIt

    lists = {}
    for page in PAGES:
        for token in MarkdownIt('commonmark').parse(page.read_text()):
            if token.type == 'inline' and token.content.startswith('Executables'):
                where = f'{page.relative_to(ROOT)}:{token.map[0] + 1 if token.map else 0}'
                lists[where] = {c.content for c in token.children or [] if c.type == 'code_inline'}
    return lists


def test_every_console_script_is_named_on_a_page_and_in_the_executables_list() -> None:
    scripts = set(console_scripts())
    named = {c.name for c in page_commands() if c.kind in ('executable', 'ros2 run')}
    assert not scripts - named, f'installed executables that no page names: {scripts - named}'
    lists = executables_lists()
    assert lists, 'no page lists the executables (a paragraph that starts "Executables")'
    short = {where: sorted(scripts - names) for where, names in lists.items() if scripts - names}
    assert not short, f'executables lists that leave out installed executables: {short}'


def test_page_commands_answer_help_with_their_subcommands_and_options() -> None:
    scripts, targets = console_scripts(), make_targets()
    commands = [c for c in page_commands() if c.kind in ('executable', 'ros2 run', 'module', 'file')
                and _missing(c, scripts, targets) is None
                and (c.kind in ('module', 'file') or c.name in scripts)]  # not a dependency's tool
    jobs: dict[str, dict[str, Any]] = {}
    options: dict[str, list[Command]] = {}
    wheres: dict[str, str] = {}
    problems = []
    for command in commands:
        source = _source(command, scripts)
        if source is None or 'ArgumentParser' not in source.read_text():
            if command.kind != 'module' and command.name in scripts \
                    and not CDPR_TOOL.fullmatch(command.name):
                job = {'kind': 'import', 'target': scripts[command.name], 'name': command.name}
                jobs.setdefault(f'import {command.name}', job)  # a ROS executable
                wheres.setdefault(f'import {command.name}', command.where)
            elif command.name.endswith('.py') or command.kind != 'file':
                problems.append(f'{command.where} {command.name}: no --help (no argparse)')
            continue
        job = _help_job(command, scripts)
        key = f"{command.name} {' '.join(job['positional'])}"
        jobs.setdefault(key, job)
        wheres.setdefault(key, command.where)
        options.setdefault(key, []).append(command)
    runner = subprocess.run([sys.executable, __file__], input=json.dumps(list(jobs.values())),
                            cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert runner.returncode == 0, runner.stdout[-2000:] + runner.stderr[-4000:]
    results = dict(zip(jobs, json.loads(runner.stdout.splitlines()[-1]), strict=True))
    for key, result in results.items():
        if result['error']:
            problems.append(f'{wheres[key]} {key.strip()}: {result["error"]}')
            continue
        for command in options.get(key, []):
            words = command.args[:command.args.index('--ros-args')] \
                if '--ros-args' in command.args else command.args
            given = {w.split('=', 1)[0] for w in words if w.startswith('--')}
            unknown = sorted(given - set(result['options']))
            if unknown:
                problems.append(f'{command.where} {key.strip()}: no option {unknown}')
    assert not problems, 'commands that do not answer as the pages say:\n' + '\n'.join(problems)


# --- the runner: this file as a script, jobs on stdin, one JSON line of results on stdout ------


def _capture_parsers() -> list[Any]:
    """Patch argparse so that every parser that parses is recorded, and a --help that does not
    exit stops the command before it runs anything."""
    import argparse

    seen: list[Any] = []
    original = argparse.ArgumentParser.parse_known_args

    def parse_known_args(self: argparse.ArgumentParser, *a: Any, **k: Any) -> Any:
        seen.append(self)
        result = original(self, *a, **k)
        raise RuntimeError(f'{self.prog}: --help did not exit')
        return result  # pragma: no cover

    argparse.ArgumentParser.parse_known_args = parse_known_args  # type: ignore[method-assign]
    return seen


def _call(job: dict[str, Any], argv: list[str]) -> tuple[int, str]:
    """Run one job's main with ``argv`` in this interpreter: exit code and what it printed."""
    out = io.StringIO()
    sys.argv = [job['name'], *argv]
    code: Any = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            if job['kind'] == 'module':
                runpy.run_module(job['target'], run_name='__main__', alter_sys=True)
            elif job['kind'] == 'file':
                sys.path.insert(0, str(ROOT / Path(job['target']).parent))
                runpy.run_path(str(ROOT / job['target']), run_name='__main__')
            else:
                module, function = job['target'].split(':')
                __import__(module)
                code = getattr(sys.modules[module], function)()
        except SystemExit as exc:
            code = exc.code
        except Exception as exc:  # noqa: BLE001 - reported as the job's failure
            print(f'{type(exc).__name__}: {exc}', file=out)
            code = 1
    return (code if isinstance(code, int) else 1), out.getvalue()


def _run_job(job: dict[str, Any], seen: list[Any]) -> dict[str, Any]:
    import argparse

    if job['kind'] == 'import':
        module, function = job['target'].split(':')
        try:
            __import__(module)
            ok = callable(getattr(sys.modules[module], function, None))
        except Exception as exc:  # noqa: BLE001
            return {'error': f'entry point {job["target"]}: {type(exc).__name__}: {exc}'}
        return {'error': None if ok else f'no {function} in {module}', 'options': []}
    del seen[:]
    code, text = _call(job, ['--help'])
    if code != 0 or not seen:
        return {'error': f'--help exit {code}: {text[-300:]}'}
    parser = seen[0]
    subparsers = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    choices = subparsers[0].choices if subparsers else {}
    options = set(parser._option_string_actions)
    for word in job['positional']:  # a subcommand (argparse's or dispatched by hand) or an argument
        if choices and word not in choices:
            return {'error': f'no subcommand {word!r} (has {sorted(choices)})'}
        del seen[:]
        code, text = _call(job, [word, '--help'])
        if code != 0:
            return {'error': f'{word} --help exit {code}: {text[-300:]}'}
        options.update(*(set(p._option_string_actions) for p in seen))
    return {'error': None, 'options': sorted(options)}


def _runner() -> None:
    jobs = json.loads(sys.stdin.read())
    sys.path.insert(0, str(ROOT))
    seen = _capture_parsers()
    results = [_run_job(job, seen) for job in jobs]
    sys.stdout = sys.__stdout__
    print(json.dumps(results))


if __name__ == '__main__':
    _runner()
