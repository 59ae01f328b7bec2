"""The layers and what may import what (CONTRIBUTING.md, "Layers"): a wrong-way import fails here.

Every module's imports are read with ``ast`` (at the top and inside functions, relative ones
resolved, ``importlib.import_module("...")`` with a literal name too), so a lazy import that
would pull ROS into the core only when some function runs is caught as well. No module is
imported: the test needs neither ROS nor the build.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = {
    "sats_car_ros": ROOT / "sats_car_ros" / "sats_car_ros",
    "sats_sensor_hub": ROOT / "sats_sensor_hub" / "sats_sensor_hub",
    "sats_pixy": ROOT / "sats_pixy" / "sats_pixy",
    "sats_bag": ROOT / "sats_bag" / "sats_bag",
    "sats_web": ROOT / "sats_web" / "sats_web",
    "sats_sim": ROOT / "sim" / "sats_sim",
    "sats_launch": ROOT / "launch_scripts" / "sats_launch",
}
# The car's packages hold the core and its nodes; the tools sit on top of them.
CAR_PACKAGES = ("sats_car_ros", "sats_sensor_hub", "sats_pixy")
TOOL_PACKAGES = ("sats_bag", "sats_web", "sats_sim", "sats_launch")
# The car packages' modules that are not core: the nodes with their ROS glue, and the CLIs.
# Every other module of a car package is core; a new node or ROS client goes in this list.
NODE_MODULES = frozenset(
    {
        "sats_car_ros.controller_node",
        "sats_car_ros.master_node",
        "sats_car_ros.fleet_watch",
        "sats_car_ros.runtime",
        "sats_car_ros.stop_request",
        "sats_car_ros.characterize_car",
        "sats_car_ros.car_client",
        "sats_car_ros.qos",
        "sats_sensor_hub.node",
        "sats_pixy.node",
    }
)
CLI_MODULES = frozenset({"sats_car_ros.characterize", "sats_sensor_hub.cli", "sats_pixy.cli"})
# What the core may use besides the standard library and itself: numpy everywhere; PyYAML for
# parameter files; scipy for the fits; OpenCV for the camera's vision; pyserial at the
# hardware edges (serial port, Pixy source).
CORE_THIRD_PARTY = frozenset({"numpy", "yaml", "scipy", "cv2", "serial"})
ROS_TOP_LEVEL = frozenset(
    {"rclpy", "rosidl_runtime_py", "rosbag2_py", "builtin_interfaces", "launch", "launch_ros"}
)


def top_level(module: str) -> str:
    return module.split(".", maxsplit=1)[0]


def is_ros(module: str) -> bool:
    """rclpy, ROS tooling and every interface package (``*_msgs``, ``*_srvs``, ...)."""
    top = top_level(module)
    return top in ROS_TOP_LEVEL or top.endswith(("_msgs", "_srvs", "_interfaces", "_actions"))


@dataclass(frozen=True)
class Import:
    module: str  # fully qualified; for ``from a import b`` both ``a`` and ``a.b`` are listed
    line: int


@dataclass(frozen=True)
class Module:
    name: str
    path: Path

    def imports(self) -> list[Import]:
        return list(_imports(self))


def _imports(mod: Module) -> Iterator[Import]:
    tree = ast.parse(mod.path.read_text(encoding="utf-8"), filename=str(mod.path))
    parts = mod.name.split(".")
    is_package = mod.path.name == "__init__.py"
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield Import(alias.name, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                keep = len(parts) - node.level + (1 if is_package else 0)
                base = ".".join(parts[:keep] + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            yield Import(base, node.lineno)
            for alias in node.names:
                yield Import(f"{base}.{alias.name}", node.lineno)
        elif (
            isinstance(node, ast.Call)
            and (
                (isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                or (isinstance(node.func, ast.Name) and node.func.id == "__import__")
            )
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            yield Import(node.args[0].value, node.lineno)


def modules(*packages: str) -> list[Module]:
    out = []
    for package in packages:
        root = PACKAGES[package]
        for path in sorted(root.rglob("*.py")):
            rel = path.relative_to(root).with_suffix("").parts
            if rel[-1] == "__init__":
                rel = rel[:-1]
            out.append(Module(".".join((package, *rel)), path))
    return out


def core_modules() -> list[Module]:
    return [m for m in modules(*CAR_PACKAGES) if m.name not in NODE_MODULES | CLI_MODULES]


def node_modules() -> list[Module]:
    return [m for m in modules(*CAR_PACKAGES) if m.name in NODE_MODULES]


def where(mod: Module, imp: Import) -> str:
    return f"{mod.path.relative_to(ROOT)}:{imp.line} imports {imp.module}"


def test_the_lists_name_real_modules() -> None:
    """A renamed node or CLI would otherwise fall silently into the core's rules (or out)."""
    names = {m.name for m in modules(*CAR_PACKAGES)}
    assert names >= NODE_MODULES | CLI_MODULES, sorted((NODE_MODULES | CLI_MODULES) - names)
    assert len(core_modules()) > 20  # the scan found the packages at all


@pytest.mark.parametrize("mod", core_modules(), ids=lambda m: m.name)
def test_core_imports_no_ros_no_node_no_cli_no_tool(mod: Module) -> None:
    wrong = []
    for imp in mod.imports():
        top = top_level(imp.module)
        if is_ros(imp.module):
            wrong.append(f"{where(mod, imp)}: ROS in the core")
        elif imp.module in NODE_MODULES or imp.module in CLI_MODULES:
            wrong.append(f"{where(mod, imp)}: a node or CLI module from the core")
        elif top in TOOL_PACKAGES:
            wrong.append(f"{where(mod, imp)}: a tool package from the core")
        elif not (
            top in sys.stdlib_module_names
            or top in CAR_PACKAGES
            or top in CORE_THIRD_PARTY
            or top == "__future__"
            or not top  # a relative import of the package itself
        ):
            wrong.append(f"{where(mod, imp)}: not numpy/stdlib (or CORE_THIRD_PARTY)")
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("mod", node_modules(), ids=lambda m: m.name)
def test_nodes_import_no_cli_and_no_tool(mod: Module) -> None:
    wrong = [
        where(mod, imp)
        for imp in mod.imports()
        if imp.module in CLI_MODULES or top_level(imp.module) in TOOL_PACKAGES
    ]
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("package", [p for p in PACKAGES if p != "sats_sim"])
def test_nothing_but_the_simulator_needs_the_simulator(package: str) -> None:
    """The bag tools (whose report measures path errors on the core's track), the web server,
    the launchers and the car run on a station or car without the simulator: no module of
    theirs imports ``sats_sim`` (tests and benches may), and no package.xml but the launchers'
    depends on it (``sats-launch sim`` starts the ``sats-sim`` program, it imports nothing)."""
    wrong = [
        where(mod, imp)
        for mod in modules(package)
        for imp in mod.imports()
        if top_level(imp.module) == "sats_sim"
    ]
    manifest = PACKAGES[package].parent / "package.xml"
    depends = "<exec_depend>sats_sim</exec_depend>" in manifest.read_text(encoding="utf-8")
    if depends and package != "sats_launch":
        wrong.append(f"{manifest.relative_to(ROOT)} depends on sats_sim")
    assert not wrong, "\n".join(wrong)
