"""Frozen, typed, per-stage configuration with defaults, loadable from YAML.

Each stage has a frozen dataclass of its settings; :class:`PipelineConfig` gathers them. A YAML
file needs to give only what differs from the defaults; an unknown key or a value of the wrong
type is a :class:`~fragtrack.errors.ConfigError` naming the file and the dotted key.
"""

from __future__ import annotations

import dataclasses
import os
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar

from fragtrack.errors import ConfigError

T = TypeVar("T")

Scenario = Literal["clean", "overlap", "shadow", "dust", "rotating"]


@dataclass(frozen=True)
class SynthConfig:
    """Settings of the synthetic experiment generator (:mod:`fragtrack.synth`)."""

    experiments: int = 1
    fragments: int = 5
    scenario: Scenario = "clean"
    frames: int = 500
    size_px: int = 1024
    cameras: int = 2
    seed: int = 0
    fps: float = 12_500.0
    pixel_size_mm: float = 0.020
    bit_depth: Literal[8, 12, 16] = 12
    noise_sigma: float = 0.004
    """Sensor noise as a fraction of full scale."""
    background_frames: int = 10
    board_views: int = 16
    """Calibration-board images per camera."""
    sphere_views: int = 1
    """Images of the 12-sphere target per camera."""
    volume_range_mm3: tuple[float, float] = (100.0, 20_000.0)
    density_range_g_cm3: tuple[float, float] = (2.3, 2.8)
    speed_range_m_s: tuple[float, float] = (0.5, 5.0)


@dataclass(frozen=True)
class PipelineConfig:
    """All stage settings of one run. Stages add their sections here as they land."""

    synth: SynthConfig = field(default_factory=SynthConfig)


def _check_value(value: Any, annotation: Any, key: str, source: str) -> Any:
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if dataclasses.is_dataclass(annotation):
        if not isinstance(value, dict):
            raise ConfigError(f"is {value!r}", path=source, field=key, expected="a mapping")
        return _build(annotation, value, source, key)
    if origin is Literal:
        if value not in args:
            raise ConfigError(
                f"is {value!r}", path=source, field=key, expected=f"one of {list(args)}"
            )
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _check_value(value, arg, key, source)
            except ConfigError as exc:
                errors.append(exc)
        raise errors[0]
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"is {value!r}", path=source, field=key, expected="a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_check_value(v, args[0], key, source) for v in value)
        if len(value) != len(args):
            raise ConfigError(
                f"has {len(value)} items", path=source, field=key, expected=f"{len(args)} items"
            )
        return tuple(_check_value(v, a, key, source) for v, a in zip(value, args, strict=True))
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"is {value!r}", path=source, field=key, expected="a number")
        return float(value)
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"is {value!r}", path=source, field=key, expected="an integer")
        return value
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"is {value!r}", path=source, field=key, expected="true or false")
        return value
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"is {value!r}", path=source, field=key, expected="a string")
        return value
    return value


def _build(cls: type[T], data: dict[str, Any], source: str, prefix: str = "") -> T:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names)
    if unknown:
        where = f"{prefix}." if prefix else ""
        raise ConfigError(
            f"unknown keys {[where + k for k in unknown]}",
            path=source,
            field=prefix or None,
            expected=f"keys among {sorted(names)}",
        )
    values = {
        name: _check_value(value, hints[name], f"{prefix}.{name}" if prefix else name, source)
        for name, value in data.items()
    }
    return cls(**values)


def config_from_dict(cls: type[T], data: dict[str, Any], *, source: str = "<config>") -> T:
    """Build the frozen config ``cls`` from a (partial) mapping, checking keys and types."""
    return _build(cls, data, source)


def load_config(path: str | os.PathLike[str]) -> PipelineConfig:
    """Read a :class:`PipelineConfig` from a YAML file (absent keys keep their defaults)."""
    from fragtrack.io.yamlfile import read_yaml_mapping

    return config_from_dict(
        PipelineConfig, read_yaml_mapping(path, ConfigError), source=str(path)
    )


def config_to_dict(config: Any) -> dict[str, Any]:
    """A plain mapping of a config (for manifests and cache keys)."""
    return dataclasses.asdict(config)
