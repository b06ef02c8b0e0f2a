"""Import boundaries: the core imports without ROS, and no cdpr_ros / sim_node modules import
each other in a cycle, imports inside functions included. They read the packages that are
imported, so they hold for an install too."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import cdpr_ros
import sim_node

PACKAGE = Path(cdpr_ros.__file__).parent
# The product's packages, whose modules must not import each other in a cycle.
PACKAGES = (PACKAGE, Path(sim_node.__file__).parent)
# The packages that talk to ROS or start processes; every other module of cdpr_ros is core.
ROS_SIDE = ("cdpr_ros.ros", "cdpr_ros.nodes", "cdpr_ros.cli", "cdpr_ros.orchestration",
            "sim_node")
# What the core must not need: the ROS client library, message packages, ROS tooling.
ROS_PACKAGES = ("rclpy", "rcl_interfaces", "builtin_interfaces", "std_msgs", "std_srvs",
                "geometry_msgs", "sensor_msgs", "visualization_msgs", "cdpr_msgs",
                "rosidl_runtime_py", "rosbag2_py", "launch", "launch_ros")
# Asked for share/cdpr_ros where it is installed (cdpr_ros.paths); the core imports without it.
OPTIONAL = ("ament_index_python",)

CHILD = r"""
import importlib, importlib.abc, json, pkgutil, sys

blocked = tuple(json.loads(sys.argv[1]))
ros_side = tuple(json.loads(sys.argv[2]))


class Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if any(name == b or name.startswith(b + ".") for b in blocked):
            raise ModuleNotFoundError(f"{name} is blocked: the core must import without it",
                                      name=name)
        return None


sys.meta_path.insert(0, Blocker())
try:
    import rclpy  # noqa: F401
except ModuleNotFoundError:
    pass
else:
    sys.exit("the blocker let rclpy through")
import cdpr_ros

names = []
for top in pkgutil.iter_modules(cdpr_ros.__path__, "cdpr_ros."):
    if top.name in ros_side:
        continue
    names.append(top.name)
    if top.ispkg:
        package = importlib.import_module(top.name)
        names += [m.name for m in pkgutil.walk_packages(package.__path__, top.name + ".")]
for name in names:
    importlib.import_module(name)
leaked = sorted(m for m in sys.modules if any(m == b or m.startswith(b + ".") for b in blocked))
print(json.dumps({"imported": names, "leaked": leaked}))
"""


def test_core_imports_without_ros():
    """Every core module imports with the ROS packages and the ROS-side subpackages blocked."""
    run = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps(ROS_PACKAGES + OPTIONAL + ROS_SIDE),
         json.dumps(ROS_SIDE)],
        capture_output=True, text=True, timeout=300, check=False)
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads(run.stdout.splitlines()[-1])
    assert result["leaked"] == []
    imported = set(result["imported"])
    for layer in ("model", "reference", "control", "rl", "policy", "evaluation", "bags",
                  "estimation", "hardware"):
        assert any(name.startswith(f"cdpr_ros.{layer}.") for name in imported), layer
    assert {"cdpr_ros.paths", "cdpr_ros.rl.env", "cdpr_ros.policy.controller"} <= imported
    assert not any(name.startswith(ROS_SIDE) for name in imported)


def _module_name(path: Path, package: Path = PACKAGE) -> str:
    parts = path.relative_to(package.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_core_imports_no_ros_in_functions_either():
    """An import inside a function only fails when it runs: the core has none of ROS."""
    blocked = ROS_PACKAGES + ROS_SIDE
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        name = _module_name(path)
        if name.startswith(ROS_SIDE):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                modules = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                modules = [node.module]
            else:
                continue
            found += [f"{name}:{node.lineno} imports {m}" for m in modules
                      if any(m == b or m.startswith(b + ".") for b in blocked)]
    assert found == []


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING"
            or isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.Module, name: str, is_package: bool) -> list[tuple[str, list[str]]]:
    """Everything the module can import, as (module, names from it) pairs: module level and
    inside functions and classes alike (an import in a function runs when it is called, and
    the cycle it closes is as real), ``if TYPE_CHECKING:`` blocks left out, relative imports
    resolved."""
    found: list[tuple[str, list[str]]] = []

    class Visitor(ast.NodeVisitor):
        def visit_If(self, node: ast.If) -> None:
            if not _is_type_checking(node.test):
                for statement in node.body:
                    self.visit(statement)
            for statement in node.orelse:
                self.visit(statement)

        def visit_Import(self, node: ast.Import) -> None:
            found.extend((alias.name, []) for alias in node.names)

        def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
            base = node.module or ""
            if node.level:
                package = name.split(".") if is_package else name.split(".")[:-1]
                package = package[:len(package) - node.level + 1]
                base = ".".join(package + ([base] if base else []))
            found.append((base, [alias.name for alias in node.names]))

    Visitor().visit(tree)
    return found


def import_graph(packages: tuple[Path, ...] = PACKAGES) -> dict[str, set[str]]:
    """Module of ``packages`` -> the modules of ``packages`` it imports, anywhere in its code
    (``from a import b`` counts as ``a.b`` where that is a module, else as ``a``)."""
    files = {_module_name(path, package): path
             for package in packages for path in sorted(package.rglob("*.py"))}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        targets = set()
        for module, names in _imports(ast.parse(path.read_text()), name,
                                      path.name == "__init__.py"):
            submodules = {f"{module}.{n}" for n in names} & files.keys()
            targets |= submodules
            if len(submodules) < len(names) or not names:
                targets.add(module)
        graph[name] = {t for t in targets if t in files and t != name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle ``[a, b, ..., a]``, or None (depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (cycle := visit(nxt)) is not None:
                return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)) is not None:
            return cycle
    return None


def test_find_cycle_finds_one_and_only_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]


def test_import_graph_sees_imports_inside_functions(tmp_path):
    """A cycle closed by an import in a method (a factory importing its subclass) is found;
    one under ``if TYPE_CHECKING:`` is not a cycle at run time and is left out."""
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "base.py").write_text(
        "class Base:\n"
        "    @staticmethod\n"
        "    def create():\n"
        "        from pkg.sub import Sub\n"
        "        return Sub()\n")
    (package / "sub.py").write_text("from pkg.base import Base\n\n\nclass Sub(Base):\n"
                                    "    pass\n")
    (package / "typed.py").write_text("from typing import TYPE_CHECKING\n"
                                      "if TYPE_CHECKING:\n    from pkg.sub import Sub\n")
    graph = import_graph((package,))
    assert graph["pkg.base"] == {"pkg.sub"}
    assert graph["pkg.typed"] == set()
    assert find_cycle(graph) == ["pkg.base", "pkg.sub", "pkg.base"]


def test_no_import_cycles_among_product_modules():
    graph = import_graph()
    assert "cdpr_ros.rl.task" in graph["cdpr_ros.rl.env"]  # the graph sees real imports
    assert "cdpr_ros.model.robot" in graph["cdpr_ros.rl.task"]
    assert "cdpr_ros.simulation.steppers" in graph["sim_node.sim_node"]
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def layer_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The module graph collapsed to cdpr_ros's subpackages (``cdpr_ros.model``, ...), its
    top-level modules (``cdpr_ros.paths``) and the other packages (``sim_node``)."""

    def layer(module: str) -> str:
        parts = module.split(".")
        return ".".join(parts[:2]) if parts[0] == "cdpr_ros" else parts[0]

    layers: dict[str, set[str]] = {}
    for module, targets in graph.items():
        layers.setdefault(layer(module), set()).update(
            layer(t) for t in targets if layer(t) != layer(module))
    return layers


def test_no_import_cycles_among_layers():
    """The layers stack: model <- reference <- control/rl <- evaluation <- cli, never back."""
    layers = layer_graph(import_graph())
    assert "cdpr_ros.model" in layers["cdpr_ros.rl"]
    assert "cdpr_ros.model" in layers["sim_node"]
    assert layers["cdpr_ros.estimation"] <= {"cdpr_ros.model"}  # the estimator: model only
    # the servo bus: model (and safety), the package's data paths, its YAML files' reader and
    # the results files' provenance record (hardware.timing writes one), nothing ROS
    assert layers["cdpr_ros.hardware"] <= {"cdpr_ros.model", "cdpr_ros.safety", "cdpr_ros.paths",
                                           "cdpr_ros.config_file", "cdpr_ros.provenance"}
    cycle = find_cycle(layers)
    assert cycle is None, "layer cycle: " + " -> ".join(cycle or [])


def test_mypy_checks_every_product_module():
    """``make lint``'s mypy (pyproject.toml ``[tool.mypy] files``) covers every module of
    cdpr_ros and sim_node, a new one included, and excludes none."""
    root = Path(__file__).resolve().parents[1]
    config = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["mypy"]
    assert "exclude" not in config
    listed = [root / entry for entry in config["files"]]
    missing = [str(path.relative_to(root))
               for package in ("cdpr_ros", "sim_node")
               for path in sorted((root / package).rglob("*.py"))
               if not any(path == entry or entry in path.parents for entry in listed)]
    assert missing == [], f"not type-checked by make lint: {missing}"
