"""A step of an experiment, declared once: its stage, its unit of work, the config sections it
reads, and the action that computes it.

Both executors (:mod:`fragtrack.steps.execute` in this process, ``tasks/`` on Prefect) run
:class:`WorkUnit` objects and nothing else, through :func:`fragtrack.steps.execute.execute_unit`:
the same cache check, the same manifest entry, the same outputs in the same store.

An action has the signature ``action(context, *, <unit arguments>, <sections>) -> Outputs``:
``context`` gives the experiment folder and its :class:`~fragtrack.io.experiment_store.
ExperimentStore`, the unit arguments name what it works on (a camera and a chunk, a fragment),
and each config section it declared arrives typed under its own name. The sections are exactly
the configuration in the unit's cache key: a step cannot read a setting its key does not know.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from fragtrack.config import PipelineConfig
from fragtrack.errors import ConfigError
from fragtrack.io.experiment_store import ExperimentStore, Outputs
from fragtrack.io.manifest import cache_key, stage_code_version

Unit = Literal["experiment", "camera", "chunk", "fragment"]
Action = Callable[..., Outputs]


@dataclass(frozen=True)
class StepContext:
    """What every action gets: where the experiment is and where its outputs go."""

    experiment_dir: str
    outputs: ExperimentStore

    def experiment(self) -> Any:
        """The experiment folder opened (once per thread while it is unchanged)."""
        from fragtrack.steps.opened import open_for_step

        return open_for_step(self.experiment_dir)


@dataclass(frozen=True)
class Step:
    """One step of an experiment run.

    Parameters
    ----------
    name : str
        The stage name (manifest entries, task names): letters, digits, ``_`` and ``-``.
    unit : {"experiment", "camera", "chunk", "fragment"}
        What one run of the step works on.
    sections : tuple of str
        The :class:`~fragtrack.config.PipelineConfig` sections the action reads.
    action : callable
        The stage action (module-level, so that it pickles by name for worker processes).
    """

    name: str
    unit: Unit
    sections: tuple[str, ...]
    action: Action

    def __post_init__(self) -> None:
        fields = set(PipelineConfig.__dataclass_fields__)
        unknown = [s for s in self.sections if s not in fields]
        if unknown:
            raise ConfigError(
                f"step {self.name!r} reads unknown config sections {unknown}",
                expected=f"sections of PipelineConfig: {sorted(fields)}",
            )

    def config(self, settings: PipelineConfig) -> dict[str, Any]:
        """The sections this step reads, typed, by name (the action's keyword arguments)."""
        return {name: getattr(settings, name) for name in self.sections}

    def work(
        self,
        experiment_id: str,
        experiment_dir: str,
        input_digests: Mapping[str, str],
        **arguments: Any,
    ) -> WorkUnit:
        """The unit of this step on ``arguments`` (a camera, a chunk, a fragment...)."""
        return WorkUnit(self, experiment_id, experiment_dir, dict(arguments), dict(input_digests))


def stage_part(text: str) -> str:
    """``text`` as part of a stage name (letters, digits, ``_`` and ``-`` only)."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", text)


@dataclass(frozen=True)
class WorkUnit:
    """One run of a step on one unit of work, with the digests of what it reads."""

    step: Step
    experiment_id: str
    experiment_dir: str
    arguments: dict[str, Any] = field(default_factory=dict)
    input_digests: dict[str, str] = field(default_factory=dict)
    runtime: dict[str, Any] = field(default_factory=dict)
    """Arguments about how the unit runs, not what it computes (processes): not in its key."""

    def running_with(self, **runtime: Any) -> WorkUnit:
        """This unit with runtime arguments (kept out of the cache key)."""
        return replace(self, runtime={**self.runtime, **runtime})

    @property
    def fragment_id(self) -> int | None:
        """The fragment of a per-fragment step (its manifest entry is filed under it)."""
        return int(self.arguments["fragment_id"]) if self.step.unit == "fragment" else None

    @property
    def stage(self) -> str:
        """The manifest stage: the step's name, with the camera (and chunk) of its unit."""
        if self.step.unit == "camera":
            return f"{self.step.name}-{stage_part(self.arguments['camera_id'])}"
        if self.step.unit == "chunk":
            camera = stage_part(self.arguments["camera_id"])
            return f"{self.step.name}-{camera}-{int(self.arguments['index']):05d}"
        return self.step.name

    @property
    def name(self) -> str:
        """A readable name of the run (task run names, progress lines)."""
        suffix = "" if self.fragment_id is None else f"-f{self.fragment_id}"
        return f"{self.stage}-{self.experiment_id}{suffix}"

    def cache_key(self, settings: PipelineConfig) -> str:
        """Stage, code version of the action's module, config sections, input digests and the
        unit itself: two units never share a key."""
        return cache_key(
            self.stage,
            stage_code_version(self.step.action),
            self.step.config(settings),
            self.input_digests,
            unit={"step": self.step.name, **self.arguments},
        )
