"""Running work units: the cache check and manifest record of one unit, and the in-process
executor.

:func:`execute_unit` is what every executor calls for every unit: it skips a unit whose
manifest entry is fresh (same key, every output stored with its digest), else runs the
action, records the entry (``completed`` with its outputs and problems, or ``failed`` with
the traceback) and returns a :class:`StepReference`. The manifest entries in the store are
the only cache: they are JSON data, readable on any machine that sees the store.
"""

from __future__ import annotations

import logging
import sys
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Protocol

from tqdm import tqdm

from fragtrack.config import PipelineConfig
from fragtrack.io.experiment_store import ExperimentStore
from fragtrack.io.manifest import ManifestEntry, fresh_entry, read_entry, record_stage
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.declared import StepContext, WorkUnit

PROBLEM_LOGGER = "fragtrack"
"""Warnings of this logger (and below) while a unit runs are that unit's problems."""


@dataclass(frozen=True)
class StepReference:
    """What a unit's run leaves: where its outputs are, not the outputs."""

    experiment_id: str
    stage: str
    fragment_id: int | None
    cached: bool
    outputs: dict[str, str] = field(default_factory=dict)
    problems: tuple[str, ...] = ()


@dataclass(frozen=True)
class Outcome:
    """A unit's result for the run logic: its reference, or why it failed."""

    unit: WorkUnit
    reference: StepReference | None = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.reference is not None


class _ThreadProblems(logging.Handler):
    """Collects the warnings that the calling thread logs while a unit runs."""

    def __init__(self) -> None:
        super().__init__(level=logging.WARNING)
        self.thread = threading.get_ident()
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        if record.thread == self.thread:
            self.lines.append(record.getMessage())


def execute_unit(unit: WorkUnit, store: ArtifactStore, settings: PipelineConfig) -> StepReference:
    """Run ``unit`` unless its manifest entry is fresh; record it; return its reference.

    Raises
    ------
    Exception
        The action's error, after its entry was recorded ``failed`` with the traceback.
    """
    key = unit.cache_key(settings)
    fresh = fresh_entry(store, unit.experiment_id, unit.stage, unit.fragment_id, key)
    if fresh is not None:
        return _reference(fresh, cached=True)
    context = StepContext(unit.experiment_dir, ExperimentStore(store, unit.experiment_id))
    problems = _ThreadProblems()
    logger = logging.getLogger(PROBLEM_LOGGER)
    logger.addHandler(problems)
    try:
        with record_stage(
            store,
            unit.experiment_id,
            unit.stage,
            fragment_id=unit.fragment_id,
            config=unit.step.config(settings),
            input_digests=unit.input_digests,
            cache_key=key,
            source=unit.experiment_dir,
        ) as recorder:
            try:
                outputs = unit.step.action(
                    context, **unit.arguments, **unit.runtime, **unit.step.config(settings)
                )
                recorder.outputs_from(outputs)
            finally:
                recorder.problems.extend(problems.lines)
    finally:
        logger.removeHandler(problems)
    entry = read_entry(store, unit.experiment_id, unit.stage, unit.fragment_id)
    assert entry is not None  # record_stage has just written it
    return _reference(entry, cached=False)


def _reference(entry: ManifestEntry, *, cached: bool) -> StepReference:
    return StepReference(
        entry.experiment_id,
        entry.stage,
        entry.fragment_id,
        cached=cached,
        outputs=dict(entry.outputs),
        problems=entry.problems,
    )


class Executor(Protocol):
    """Runs a batch of units of one step and says how each one ended (never raises for a
    failed unit: the run logic decides what a failure means)."""

    def run(self, units: Sequence[WorkUnit], *, label: str) -> list[Outcome]: ...


def error_text(exc: BaseException) -> str:
    """``Type: message``, as manifest entries record errors."""
    return f"{type(exc).__name__}: {exc}"


class InProcessExecutor:
    """Runs units in this process: chunks in ``threads`` threads (their segmentation in the
    shared process pool, :mod:`fragtrack.steps.segment`), everything else one after the other,
    with a progress bar per batch.

    Parameters
    ----------
    store : ArtifactStore
    settings : PipelineConfig
    threads : int
        Units of a batch at once (the chunk pool's size).
    quiet : bool
        No progress bars.
    """

    def __init__(
        self,
        store: ArtifactStore,
        settings: PipelineConfig,
        *,
        threads: int = 1,
        quiet: bool = False,
    ) -> None:
        self.store = store
        self.settings = settings
        self.threads = max(1, threads)
        self.quiet = quiet

    def _one(self, unit: WorkUnit) -> Outcome:
        try:
            return Outcome(unit, reference=execute_unit(unit, self.store, self.settings))
        except Exception as exc:  # recorded in the manifest; the run logic decides
            logging.getLogger(__name__).debug("%s failed", unit.name, exc_info=True)
            return Outcome(unit, error=error_text(exc))

    def run(self, units: Sequence[WorkUnit], *, label: str) -> list[Outcome]:
        show = not self.quiet and len(units) > 1
        with tqdm(
            total=len(units), desc=label, unit="unit", file=sys.stderr, disable=not show
        ) as bar:
            parallel = self.threads > 1 and len(units) > 1 and units[0].step.unit == "chunk"
            if not parallel:
                outcomes = []
                for unit in units:
                    outcomes.append(self._one(unit))
                    bar.update(1)
                return outcomes
            with ThreadPoolExecutor(self.threads, thread_name_prefix="unit") as pool:
                return list(_tick(pool.map(self._one, units), bar.update))


def _tick(items: Any, advance: Callable[[int], Any]) -> Any:
    for item in items:
        advance(1)
        yield item
