"""Parameter files as the car's nodes read them: which keys are for which node, and no key lost.

Pure (PyYAML and the standard library). Two layouts are read:

* the ROS 2 form, ``{node: {ros__parameters: {...}}}``: a node takes every section whose name
  matches its fully qualified name (``/bb1/controller``; ``*`` matches one name token, ``**``
  any number, as rcl does; a bare ``controller`` matches that node in any namespace, as the
  port always accepted), nested mappings flattened with dots (``pixy: {port: ...}`` is
  ``pixy.port``), later sections and later files winning;
* a flat mapping (the original ``sats_car_ros`` layout: ``params.yaml``, ``bbN_motor.yaml``).

Every key a node is given must be one of its parameters: an unknown key is a
``ParamFileError`` naming the key and the file (and, for the original's keys that belong to
another node or changed meaning, what to do instead). A flat file's ``lookahead`` counted path
points in the original, so it is refused too: ``sats-migrate`` converts it to metres.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import yaml  # type: ignore[import-untyped]

ROS_PARAMETERS = "ros__parameters"
QOS_OVERRIDES = "qos_overrides."  # rclpy's QosOverridingOptions parameters

# Keys of the original's files that this node does not take, and why: the error says so.
ORIGINAL_KEY_HINTS: dict[str, str] = {
    "performance_car": "a sensor hub parameter now (/bbN/sensor_hub)",
    "pixy_ofs": "a camera parameter now (/bbN/camera applies the calibration)",
    "pixy_gain": "a camera parameter now (/bbN/camera applies the calibration)",
    "sensor_rate": "the sensor hub publishes every frame it decodes (no polling rate)",
    "curv_kp": "no code of the original read it",
    "magnet_ofs": "no code of the original read it",
    "R33": "no code of the original read it",
    "min_r": "no code of the original read it",
    "max_r": "no code of the original read it",
    "max_th": "no code of the original read it",
}
MIGRATE_HINT = "convert the original's files with sats-migrate"


class ParamFileError(ValueError):
    """A parameter file a node cannot use; the message is one line naming the file and key."""


@dataclass(frozen=True)
class ParamFile:
    """One parsed file: its sections (``{section name: flat values}``), or one flat mapping."""

    source: str
    sections: tuple[tuple[str, dict[str, Any]], ...]
    flat: bool  # the original's layout: no ros__parameters anywhere

    def values_for(self, node_fqn: str) -> dict[str, Any]:
        """The keys this file gives the node ``node_fqn`` (``/bb1/controller``)."""
        out: dict[str, Any] = {}
        for name, values in self.sections:
            if self.flat or section_matches(name, node_fqn):
                out.update(values)
        return out

    def sections_with(self, key: str, node_fqn: str) -> list[str]:
        """The names of the sections for ``node_fqn`` that hold ``key``."""
        return [
            name
            for name, values in self.sections
            if key in values and (self.flat or section_matches(name, node_fqn))
        ]


def split_files(value: str | Sequence[str]) -> list[str]:
    """``params_file``: one path, several separated by commas, or a list of paths."""
    items = [value] if isinstance(value, str) else list(value)
    return [p.strip() for item in items for p in str(item).split(",") if p.strip()]


def section_matches(section: str, node_fqn: str) -> bool:
    """Whether a ROS 2 parameter-file section name applies to the node ``node_fqn``."""
    target = [t for t in node_fqn.split("/") if t]
    name = section.strip()
    if not name.startswith("/") and "/" not in name and "*" not in name:
        # A bare node name: that node in any namespace (the port's long-standing leniency).
        return bool(target) and target[-1] == name
    pattern = [t for t in name.split("/") if t]
    return _match(pattern, target)


def _match(pattern: list[str], target: list[str]) -> bool:
    if not pattern:
        return not target
    head = pattern[0]
    if head == "**":
        return any(_match(pattern[1:], target[i:]) for i in range(len(target) + 1))
    if not target:
        return False
    if head == "*" or re.fullmatch(re.escape(head).replace(r"\*", "[^/]*"), target[0]):
        return _match(pattern[1:], target[1:])
    return False


def _flatten(values: Mapping[Any, Any], prefix: str, where: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in values.items():
        if not isinstance(key, str):
            raise ParamFileError(f"{where}: key {key!r} is not a name")
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{name}.", where))
        else:
            out[name] = value
    return out


class _UniqueKeyLoader(yaml.SafeLoader):  # type: ignore[misc]
    """A safe loader that refuses duplicate mapping keys (YAML itself keeps the last one)."""


def _mapping_without_duplicates(
    loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False
) -> dict[Any, Any]:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise ParamFileError(
                f"line {key_node.start_mark.line + 1}: duplicate key {key!r} "
                f"(first on line {seen[key] + 1})"
            )
        seen[key] = key_node.start_mark.line
    mapping: dict[Any, Any] = loader.construct_mapping(node, deep=deep)
    return mapping


_UniqueKeyLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_without_duplicates
)


def load_unique_yaml(text: str, source: str) -> Any:
    """Parse YAML, refusing duplicate keys; every problem is one ParamFileError line that
    starts with ``source`` (and the line number where YAML knows it)."""
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader subclass
    except ParamFileError as err:
        raise ParamFileError(f"{source}: {err}") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = " ".join(str(getattr(err, "problem", None) or err).split())
        raise ParamFileError(f"{source}: {where}not valid YAML: {problem}") from None


def parse_param_file(text: str, source: str) -> ParamFile:
    """Parse a file's text; raise ParamFileError (one line) when it is neither layout."""
    data = load_unique_yaml(text, source)
    if data is None:
        return ParamFile(source, (), flat=True)
    if not isinstance(data, Mapping):
        raise ParamFileError(f"{source}: expected a mapping, got {type(data).__name__}")
    nodes = {k: v for k, v in data.items() if isinstance(v, Mapping) and ROS_PARAMETERS in v}
    if not nodes:
        nested = [str(k) for k, v in data.items() if isinstance(v, Mapping)]
        if nested:
            raise ParamFileError(
                f"{source}: {nested[0]!r} is a mapping without {ROS_PARAMETERS} (a ROS 2 "
                f"parameter file has {{node: {{{ROS_PARAMETERS}: {{...}}}}}})"
            )
        return ParamFile(source, (("", _flatten(data, "", source)),), flat=True)
    others = [str(k) for k in data if k not in nodes]
    if others:
        raise ParamFileError(f"{source}: {others[0]!r} is not a node section with {ROS_PARAMETERS}")
    sections = []
    for name, body in nodes.items():
        extra = [str(k) for k in body if k != ROS_PARAMETERS]
        if extra:
            raise ParamFileError(
                f"{source}: {name}: unknown key {extra[0]!r} beside {ROS_PARAMETERS}"
            )
        params = body[ROS_PARAMETERS] or {}
        if not isinstance(params, Mapping):
            raise ParamFileError(f"{source}: {name}: {ROS_PARAMETERS} is not a mapping")
        sections.append((str(name), _flatten(params, "", f"{source}: {name}")))
    return ParamFile(source, tuple(sections), flat=False)


def read_text(path: str | Path, error: Callable[[str], Exception] | None = None) -> str:
    """A configuration file's text (UTF-8); one that cannot be read raises ``error`` (default
    ``ParamFileError``) with a one-line ``<path>: cannot read: <why>``."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        why = f"{path}: cannot read: {getattr(err, 'strerror', None) or err}"
        raise (error or ParamFileError)(why) from None


def read_param_file(path: str | Path) -> ParamFile:
    return parse_param_file(read_text(path), str(path))


def unknown_key_error(key: str, source: str, node_fqn: str) -> ParamFileError:
    hint = ORIGINAL_KEY_HINTS.get(key)
    why = f": {hint}; {MIGRATE_HINT}" if hint else ""
    return ParamFileError(f"{source}: unknown key {key!r}: not a parameter of {node_fqn}{why}")


def node_values(files: Iterable[ParamFile], node_fqn: str, known: Iterable[str]) -> dict[str, Any]:
    """Merge what ``files`` give ``node_fqn`` (later files win); every key must be ``known``."""
    names = set(known)
    out: dict[str, Any] = {}
    for f in files:
        values = f.values_for(node_fqn)
        for key in values:
            if key not in names:
                raise unknown_key_error(key, f.source, node_fqn)
        if f.flat and "lookahead" in values:
            raise ParamFileError(
                f"{f.source}: key 'lookahead' in the original's flat layout counts path points "
                f"(20 = 8.06 m at 0.403 m); this port's is in metres: {MIGRATE_HINT}"
            )
        out.update(values)
    return out


def load_node_params(paths: Sequence[str], node_fqn: str, known: Iterable[str]) -> dict[str, Any]:
    """Read every file of ``paths`` and merge what it gives ``node_fqn`` (see ``node_values``)."""
    return node_values([read_param_file(p) for p in paths], node_fqn, known)


def params_files_in_args(argv: Sequence[str]) -> list[str]:
    """The ``--params-file FILE`` arguments of a command line (ROS's and sats-launch's)."""
    out = []
    for i, arg in enumerate(argv):
        if arg == "--params-file" and i + 1 < len(argv):
            out.append(argv[i + 1])
        elif arg.startswith("--params-file="):
            out.append(arg.split("=", 1)[1])
    return out


def check_overrides(
    declared: Iterable[str], overrides: Iterable[str], node_fqn: str, argv: Sequence[str]
) -> None:
    """Every key a ``--params-file`` gives this node by name must be one of its parameters.

    ROS itself ignores an override nobody declares: a mistyped or misplaced key in a car's file
    would be lost without a word. Only keys of a section naming this node are judged: a
    wildcard section (``/**``) is meant for every node, and a ``-p`` on a command line reaches
    every node of the process (``sats-launch car`` runs three in one), so a key there may be
    another node's. A QoS override (``qos_overrides./topic.publisher.depth``, sats_car_ros.qos)
    is declared only when its publisher or subscription is created, after this check: rclpy
    validates it then. Raises ParamFileError naming the key, the file and the section.
    """
    names = set(declared)
    unknown = sorted(k for k in overrides if k not in names and not k.startswith(QOS_OVERRIDES))
    if not unknown:
        return
    files = []
    for path in params_files_in_args(argv):
        try:
            files.append(read_param_file(path))
        except ParamFileError:
            continue  # ROS read it already; only the key's whereabouts are wanted here
    for key in unknown:
        for f in files:
            named = [s for s in f.sections_with(key, node_fqn) if f.flat or "*" not in s]
            if named:
                where = f"{f.source} (section {named[0]})" if named[0] else f.source
                raise unknown_key_error(key, where, node_fqn)


class _Node(Protocol):
    """What ``check_node_overrides`` needs of an rclpy node (this module imports no rclpy)."""

    def list_parameters(self, prefixes: list[str], depth: int) -> Any: ...

    def get_fully_qualified_name(self) -> str: ...


def check_node_overrides(node: _Node, argv: Sequence[str]) -> None:
    """``check_overrides`` for a node whose parameters are all declared: its start-up
    overrides (rclpy keeps them in ``_parameter_overrides`` and silently ignores the
    undeclared ones) against its declared parameters. Raises ParamFileError."""
    overrides = getattr(node, "_parameter_overrides", {})
    declared = node.list_parameters([], 0).names
    check_overrides(declared, overrides, node.get_fully_qualified_name(), argv)
