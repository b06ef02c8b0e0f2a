"""Installed as a wheel (issue #10): ``pip install .`` without editable mode gives working
console scripts and finds its data in ``<prefix>/share/cdpr_ros``; cdpr_ros.paths in the
layouts it meets; the LICENSE matches package.xml."""

from __future__ import annotations

import ast
import importlib.util
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from types import ModuleType

import pytest
from _install_helpers import (
    REPO,
    console_scripts,
    import_errors,
    no_checkout_env,
    shipped_data,
    venv_site_packages,
)

PATHS_PY = REPO / 'cdpr_ros' / 'paths.py'
PRINT_PATHS = ('from cdpr_ros import paths; print(paths.__file__); print(paths.config_dir()); '
               'print(paths.policies_dir())')


# ---------------------------------------------------------------------------------------------
# cdpr_ros.paths: the real module copied into each layout, loaded from there
# ---------------------------------------------------------------------------------------------

def _load_paths(pkg_dir: Path) -> ModuleType:
    pkg_dir.mkdir(parents=True, exist_ok=True)
    shutil.copy(PATHS_PY, pkg_dir / 'paths.py')
    spec = importlib.util.spec_from_file_location(f'paths_{abs(hash(pkg_dir))}',
                                                  pkg_dir / 'paths.py')
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _share(prefix: Path, *names: str) -> Path:
    share = prefix / 'share' / 'cdpr_ros'
    for name in names:
        (share / name).mkdir(parents=True)
    return share


@pytest.fixture
def no_ament(monkeypatch):
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)


def test_paths_in_this_checkout():
    from cdpr_ros import paths

    assert (paths.config_dir(), paths.policies_dir()) == (REPO / 'config', REPO / 'policies')


def test_paths_installed_use_own_share_without_ament(tmp_path, no_ament):
    """No AMENT_PREFIX_PATH: ``<prefix>/share/cdpr_ros`` from the module's own location."""
    prefix = tmp_path / 'venv'
    share = _share(prefix, 'config', 'policies')
    paths = _load_paths(prefix / 'lib' / 'python3.11' / 'site-packages' / 'cdpr_ros')
    assert (paths.config_dir(), paths.policies_dir()) == (share / 'config', share / 'policies')


def test_paths_installed_ignore_folders_beside_the_package(tmp_path, no_ament):
    """A ``config/`` beside the installed package (site-packages) is not a checkout's."""
    site = tmp_path / 'usr' / 'lib' / 'python3' / 'dist-packages'
    (site / 'config').mkdir(parents=True)
    share = _share(tmp_path / 'usr', 'config')
    assert _load_paths(site / 'cdpr_ros').config_dir() == share / 'config'


def test_paths_installed_prefer_own_share_to_the_ament_index(tmp_path, monkeypatch):
    """An overlay's package reads its own data, not an underlay's found first on the index."""
    other = tmp_path / 'underlay'
    _share(other, 'config')
    (other / 'share' / 'ament_index' / 'resource_index' / 'packages').mkdir(parents=True)
    (other / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'cdpr_ros').touch()
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(other))
    prefix = tmp_path / 'install' / 'cdpr_ros'
    share = _share(prefix, 'config')
    paths = _load_paths(prefix / 'lib' / 'python3.11' / 'site-packages' / 'cdpr_ros')
    assert paths.config_dir() == share / 'config'


def test_paths_installed_fall_back_to_the_ament_index(tmp_path, monkeypatch):
    prefix = tmp_path / 'ament_prefix'
    share = _share(prefix, 'config')
    (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages').mkdir(parents=True)
    (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'cdpr_ros').touch()
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(prefix))
    paths = _load_paths(tmp_path / 'somewhere' / 'odd' / 'place' / 'cdpr_ros')
    assert paths.config_dir() == share / 'config'


def test_paths_installed_fall_back_to_sys_prefix(tmp_path, monkeypatch, no_ament):
    share = _share(tmp_path / 'prefix', 'policies')
    monkeypatch.setattr(sys, 'prefix', str(tmp_path / 'prefix'))
    paths = _load_paths(tmp_path / 'somewhere' / 'odd' / 'place' / 'cdpr_ros')
    assert paths.policies_dir() == share / 'policies'
    # nothing has config/: the answer still names the install, never a folder beside it
    assert paths.config_dir() == share / 'config'


def test_paths_checkout_is_the_folder_with_our_package_xml(tmp_path, no_ament):
    root = tmp_path / 'src' / 'cdpr_ros'
    (root / 'config').mkdir(parents=True)
    shutil.copy(REPO / 'package.xml', root / 'package.xml')
    assert _load_paths(root / 'cdpr_ros').config_dir() == root / 'config'
    other = tmp_path / 'src' / 'other'
    (other / 'config').mkdir(parents=True)
    (other / 'package.xml').write_text('<package><name>other</name></package>')
    assert _load_paths(other / 'cdpr_ros').config_dir() != other / 'config'


# ---------------------------------------------------------------------------------------------
# The wheel in a fresh venv
# ---------------------------------------------------------------------------------------------

def _source_tree(src: str, names: list[str]) -> set[str]:
    """What a fresh clone holds: no dot folders, build outputs or caches."""
    top = Path(src) == REPO
    return {n for n in names
            if n in ('__pycache__',) or n.endswith('.egg-info')
            or (top and (n.startswith('.') or n in ('build', 'install', 'log', 'runs')))}


@pytest.fixture(scope='module')
def wheel_venv(tmp_path_factory) -> Path:
    """``pip wheel`` of a copy of the source tree, installed into a new venv (no pip, no
    editable finder); the main venv's site-packages give it the dependencies, added after the
    install (so pip never sees the editable cdpr_ros) by a .pth that runs none of its .pth."""
    tmp = tmp_path_factory.mktemp('wheel')
    src = tmp / 'src'
    shutil.copytree(REPO, src, ignore=_source_tree)
    pip = [sys.executable, '-m', 'pip', '--disable-pip-version-check', '-q']
    subprocess.run([*pip, 'wheel', '--no-deps', '--no-build-isolation', '-w', str(tmp / 'dist'),
                    str(src)], cwd=tmp, check=True, timeout=300)
    wheels = sorted((tmp / 'dist').glob('cdpr_ros-*.whl'))
    assert len(wheels) == 1, wheels
    venv = tmp / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', '--without-pip', str(venv)], check=True,
                   timeout=120)
    subprocess.run([*pip, '--python', str(venv / 'bin' / 'python'), 'install', '--no-deps',
                    str(wheels[0])], cwd=tmp, check=True, timeout=300)
    main_site = venv_site_packages(Path(sys.prefix))
    (venv_site_packages(venv) / 'zz_main_venv_deps.pth').write_text(f'{main_site}\n')
    return venv


def test_wheel_installs_every_module_and_the_data(wheel_venv):
    site = venv_site_packages(wheel_venv)
    sources = sorted(str(p.relative_to(REPO)) for pkg in ('cdpr_ros', 'sim_node')
                     for p in (REPO / pkg).rglob('*.py') if '__pycache__' not in p.parts)
    assert [s for s in sources if not (site / s).is_file()] == []
    share = wheel_venv / 'share' / 'cdpr_ros'
    assert [f for f in shipped_data() if not (share / f).is_file()] == []
    dist_info = next(site.glob('cdpr_ros-*.dist-info'))
    assert list(dist_info.rglob('LICENSE')), 'LICENSE not in the wheel metadata'
    for script in console_scripts():
        assert (wheel_venv / 'bin' / script).is_file(), script


@pytest.mark.parametrize('exe', ['cdpr-eval', 'cdpr-train', 'cdpr-bag'])
def test_wheel_console_script_help(wheel_venv, tmp_path, exe):
    imports = tmp_path / 'imports'
    env = no_checkout_env({'PATH': '/usr/bin:/bin', 'HOME': str(tmp_path)}, imports)
    out = subprocess.run([str(wheel_venv / 'bin' / exe), '--help'], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-4000:]
    assert out.stdout.startswith(f'usage: {exe}'), out.stdout[:400]
    module = console_scripts()[exe].split(':')[0]
    assert import_errors(imports, venv_site_packages(wheel_venv), module) == []


def test_wheel_data_dirs_are_the_venv_share(wheel_venv, tmp_path):
    env = no_checkout_env({'PATH': '/usr/bin:/bin', 'HOME': str(tmp_path)})
    out = subprocess.run([str(wheel_venv / 'bin' / 'python'), '-c', PRINT_PATHS], cwd=tmp_path,
                         env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-4000:]
    module, config, policies = (Path(line) for line in out.stdout.split())
    assert module.is_relative_to(venv_site_packages(wheel_venv)), module
    share = wheel_venv / 'share' / 'cdpr_ros'
    assert (config, policies) == (share / 'config', share / 'policies')


# ---------------------------------------------------------------------------------------------
# LICENSE
# ---------------------------------------------------------------------------------------------

def test_license_matches_package_xml():
    declared = ET.parse(REPO / 'package.xml').getroot().findtext('license')
    assert declared == 'Apache-2.0'
    text = (REPO / 'LICENSE').read_text()
    assert 'Apache License' in text and 'Version 2.0, January 2004' in text
    assert 'TERMS AND CONDITIONS FOR USE, REPRODUCTION, AND DISTRIBUTION' in text
    assert "license='Apache-2.0'" in (REPO / 'setup.py').read_text()


def _imported_top_level(*folders: str) -> set[str]:
    names: set[str] = set()
    for folder in folders:
        for path in (REPO / folder).rglob('*.py'):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    names |= {a.name.split('.')[0] for a in node.names}
                elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                    names.add(node.module.split('.')[0])
    return names


def test_package_xml_names_every_ros_package_imported():
    """rosdep installs what package.xml names: every ROS package the code or the launch file
    imports (an ament package in the venv, or launch/launch_ros) is an exec_depend."""
    index = Path(sys.prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages'
    imported = _imported_top_level('cdpr_ros', 'sim_node', 'launch')
    ros = {n for n in imported if (index / n).is_file()} | (imported & {'launch', 'launch_ros'})
    root = ET.parse(REPO / 'package.xml').getroot()
    depends = {e.text for e in root.iter('exec_depend')}
    assert ros - depends == set(), f'imported, not in package.xml: {sorted(ros - depends)}'
