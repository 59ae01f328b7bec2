"""The motor keys of a car YAML, written in place (``update_car_yaml``): what
``sats-characterize --write-yaml`` does with a fit. Pure (PyYAML), no ROS."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml  # type: ignore[import-untyped]

from sats_car_ros.motor_fit import CharacterisationError


def _sections_with(node: object, keys: Sequence[str]) -> Iterator[dict[str, Any]]:
    if isinstance(node, dict):
        if any(k in node for k in keys):
            yield node
        for value in node.values():
            yield from _sections_with(value, keys)


def _first_ros_parameters(node: object) -> dict[str, Any] | None:
    if isinstance(node, dict):
        params = node.get("ros__parameters")
        if isinstance(params, dict):
            return params
        for value in node.values():
            found = _first_ros_parameters(value)
            if found is not None:
                return found
    return None


def update_car_yaml(path: str | os.PathLike[str], values: Mapping[str, float]) -> Path:
    """Write ``values`` (the motor keys) into a car YAML file, keeping every other key.

    The keys are replaced where they already are (anywhere in the document, e.g. under
    ``motor_gains`` or a node's ``ros__parameters``); if none is present they go into the first
    ``ros__parameters`` mapping, or at the top level. A missing file is created. The file's
    leading comment block is kept (PyYAML drops other comments). Written atomically.
    """
    target = Path(path)
    text = ""
    if target.exists():
        try:
            text = target.read_text()
            doc = yaml.safe_load(text)
        except (OSError, yaml.YAMLError) as err:
            reason = str(err).splitlines()[0] if str(err) else type(err).__name__
            raise CharacterisationError(f"cannot read {target}: {reason}") from err
    elif not target.parent.is_dir():
        raise CharacterisationError(f"cannot write {target}: folder {target.parent} is missing")
    else:
        doc = None
    if doc is None:
        doc = {}
    if not isinstance(doc, dict):
        raise CharacterisationError(f"{target} is not a YAML mapping; not overwriting it")
    sections = list(_sections_with(doc, list(values))) or [_first_ros_parameters(doc) or doc]
    for section in sections:
        for key, value in values.items():
            section[key] = float(value)
    leading = []
    for line in text.splitlines():
        if not line.startswith("#"):
            break
        leading.append(line)
    body = yaml.safe_dump(doc, sort_keys=False, default_flow_style=False)
    out = "\n".join(leading) + ("\n" if leading else "") + body
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.")
    try:
        with os.fdopen(fd, "w") as handle:
            handle.write(out)
        if target.exists():
            os.chmod(tmp, target.stat().st_mode & 0o777)
        os.replace(tmp, target)
    except OSError as err:
        Path(tmp).unlink(missing_ok=True)
        raise CharacterisationError(f"cannot write {target}: {err.strerror or err}") from err
    return target
