"""Reading YAML documents with errors that name the file."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from fragtrack.errors import InputError
from fragtrack.io.atomic import write_text_atomic


def read_yaml_mapping(
    path: str | os.PathLike[str], error: type[InputError] = InputError
) -> dict[str, Any]:
    """Read a YAML file whose top level is a mapping.

    Raises ``error`` (an :class:`InputError` subclass) naming the file when it is missing,
    unparsable or not a mapping.
    """
    path = Path(path)
    if not path.is_file():
        raise error("file not found", path=path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise error(f"is not valid YAML: {exc}", path=path) from exc
    if not isinstance(data, dict):
        raise error(f"top level is {type(data).__name__}", path=path, expected="a mapping of keys")
    return data


def write_yaml(path: str | os.PathLike[str], data: dict[str, Any]) -> None:
    """Write a mapping as YAML, atomically, keeping the key order."""
    write_text_atomic(path, yaml.safe_dump(data, sort_keys=False, default_flow_style=None))
