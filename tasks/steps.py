"""A pipeline step as a Prefect task: cache check, manifest entry, retries on transient I/O.

A *step* is a plain function of the library (``fragtrack.pipeline``) or of ``tasks/``::

    step(store: ArtifactStore, **inputs) -> Sequence[str] | Mapping[str, str]

It reads what it needs (archive, store), writes its outputs to the store, and returns the keys
it wrote (or keys with their SHA-256, as returned by :meth:`ArtifactStore.write_bytes`).

Caching works on two levels, both keyed by :func:`fragtrack.io.manifest.cache_key` (stage,
stage code version, configuration, input digests):

1. Prefect: every step task gets that key as its ``cache_key_fn`` and persists its small
   result (``persist_result``); :func:`submit_step` sets ``refresh_cache`` unless the manifest
   confirms the entry is complete with that key and its outputs are stored, so a Prefect
   cache hit is never trusted past what the store holds. A hit shows as *Cached* in the UI and
   runs nothing. For a local store the result records live in ``<store>/.prefect-results``
   (they go away with the store); for remote stores in Prefect's default result storage
   (``PREFECT_RESULTS_DEFAULT_STORAGE_BLOCK``, e.g. an S3 block, on shared workers).
2. The manifest: the task body itself skips the step when the entry is fresh
   (:func:`fragtrack.io.manifest.fresh_entry`), so a run without Prefect's record (another
   machine, the in-process path) does not recompute either.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from prefect import task
from prefect.futures import PrefectFuture
from prefect.tasks import exponential_backoff

from fragtrack.config import OrchestrationConfig
from fragtrack.io.manifest import (
    ManifestEntry,
    cache_key,
    fresh_entry,
    read_entry,
    record_stage,
    stage_code_version,
)
from fragtrack.io.store import ArtifactStore
from tasks.retry import retry_on_transient_io

StepFunction = Callable[..., Sequence[str] | Mapping[str, str]]
RESULTS_FOLDER = ".prefect-results"


def step_reference(entry: ManifestEntry, *, cached: bool) -> dict[str, Any]:
    """The small result a step task returns: where its outputs are, not the outputs."""
    return {
        "experiment_id": entry.experiment_id,
        "stage": entry.stage,
        "fragment_id": entry.fragment_id,
        "status": entry.status,
        "cached": cached,
        "cache_key": entry.cache_key,
        "outputs": dict(entry.outputs),
    }


def step_cache_key(
    func: StepFunction, stage: str, config: Any, input_digests: Mapping[str, str]
) -> str:
    """The cache key of ``func`` run as ``stage`` with this configuration and these inputs."""
    return cache_key(stage, stage_code_version(func), config or {}, input_digests)


def execute_step(
    func: StepFunction,
    *,
    stage: str,
    store: ArtifactStore,
    experiment_id: str,
    fragment_id: int | None = None,
    config: Any = None,
    input_digests: Mapping[str, str] | None = None,
    source: str | None = None,
    inputs: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Run one step unless its manifest entry is fresh; record it; return its reference.

    No Prefect here: this is also the in-process path. The step's exception propagates after
    its entry was recorded ``failed`` with the error and traceback.
    """
    digests = dict(input_digests or {})
    key = step_cache_key(func, stage, config, digests)
    fresh = fresh_entry(store, experiment_id, stage, fragment_id, key)
    if fresh is not None:
        return step_reference(fresh, cached=True)
    with record_stage(
        store,
        experiment_id,
        stage,
        fragment_id=fragment_id,
        config=config or {},
        input_digests=digests,
        cache_key=key,
        source=source,
    ) as recorder:
        recorder.outputs_from(func(store=store, **dict(inputs or {})))
    entry = read_entry(store, experiment_id, stage, fragment_id)
    assert entry is not None  # record_stage has just written it
    return step_reference(entry, cached=False)


@task(name="step", persist_result=True, retry_condition_fn=retry_on_transient_io)
def step_task(
    func: StepFunction,
    stage: str,
    store_spec: dict[str, Any],
    experiment_id: str,
    fragment_id: int | None,
    config: dict[str, Any],
    input_digests: dict[str, str],
    source: str | None,
    inputs: dict[str, Any],
) -> dict[str, Any]:
    """The Prefect task around :func:`execute_step` (the store travels as URL + options)."""
    store = ArtifactStore(store_spec["url"], storage_options=store_spec["storage_options"])
    return execute_step(
        func,
        stage=stage,
        store=store,
        experiment_id=experiment_id,
        fragment_id=fragment_id,
        config=config,
        input_digests=input_digests,
        source=source,
        inputs=inputs,
    )


def result_storage_for(store: ArtifactStore) -> Path | None:
    """Where Prefect keeps step results and cache records for ``store`` (see module doc)."""
    return Path(store.root) / RESULTS_FOLDER if store.local else None


def submit_step(
    func: StepFunction,
    *,
    stage: str,
    store: ArtifactStore,
    experiment_id: str,
    fragment_id: int | None = None,
    config: Any = None,
    input_digests: Mapping[str, str] | None = None,
    source: str | None = None,
    inputs: Mapping[str, Any] | None = None,
    orchestration: OrchestrationConfig | None = None,
    wait_for: Sequence[PrefectFuture[Any]] | None = None,
) -> PrefectFuture[dict[str, Any]]:
    """Submit ``func`` as a step task with its cache key, retries and result storage.

    Must be called inside a flow. Retries (``orchestration.retries``, exponential backoff
    from ``orchestration.retry_backoff_s``) happen only for transient I/O errors
    (:func:`tasks.retry.is_transient`).
    """
    settings = orchestration or OrchestrationConfig()
    plain_config = _plain_config(config)
    digests = dict(input_digests or {})
    key = step_cache_key(func, stage, plain_config, digests)
    fresh = fresh_entry(store, experiment_id, stage, fragment_id, key) is not None
    name = f"{stage}-{experiment_id}" + ("" if fragment_id is None else f"-f{fragment_id}")
    configured = step_task.with_options(
        task_run_name=name,
        cache_key_fn=_constant_key(key),
        refresh_cache=not fresh,
        retries=settings.retries,
        retry_delay_seconds=exponential_backoff(settings.retry_backoff_s)(settings.retries)
        if settings.retries
        else 0,
        result_storage=result_storage_for(store),
    )
    return configured.submit(
        func,
        stage,
        store.spec,
        experiment_id,
        fragment_id,
        plain_config,
        digests,
        source,
        dict(inputs or {}),
        wait_for=list(wait_for or ()),
    )


def _plain_config(config: Any) -> dict[str, Any]:
    if config is None:
        return {}
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return dataclasses.asdict(config)
    return dict(config)


def _constant_key(key: str) -> Callable[[Any, dict[str, Any]], str]:
    def cache_key_fn(context: Any, parameters: dict[str, Any]) -> str:
        return key

    return cache_key_fn


def map_fragments(
    func: StepFunction,
    *,
    stage: str,
    store: ArtifactStore,
    experiment_id: str,
    fragment_ids: Sequence[int],
    config: Any = None,
    input_digests: Mapping[str, str] | Callable[[int], Mapping[str, str]] | None = None,
    inputs: Callable[[int], Mapping[str, Any]] | None = None,
    source: str | None = None,
    orchestration: OrchestrationConfig | None = None,
    wait_for: Sequence[PrefectFuture[Any]] | None = None,
) -> dict[int, PrefectFuture[dict[str, Any]]]:
    """Submit ``func`` once per fragment (``fragment_id`` is passed to it as an input).

    ``input_digests`` and ``inputs`` may be functions of the fragment id, so that each
    fragment's cache key depends on its own inputs only: a changed fragment reruns alone.
    Collect the futures with :func:`gather_fragments`.
    """
    futures = {}
    for fragment_id in fragment_ids:
        digests = input_digests(fragment_id) if callable(input_digests) else input_digests
        extra = dict(inputs(fragment_id)) if inputs is not None else {}
        futures[int(fragment_id)] = submit_step(
            func,
            stage=stage,
            store=store,
            experiment_id=experiment_id,
            fragment_id=int(fragment_id),
            config=config,
            input_digests=digests,
            source=source,
            inputs={**extra, "fragment_id": int(fragment_id)},
            orchestration=orchestration,
            wait_for=wait_for,
        )
    return futures


def gather_fragments(
    futures: Mapping[int, PrefectFuture[dict[str, Any]]],
) -> tuple[dict[int, dict[str, Any]], dict[int, str]]:
    """Wait for per-fragment steps; a failed fragment is a result, not an exception.

    Returns
    -------
    completed : dict
        Fragment id → step reference of every fragment that completed (or was cached).
    failed : dict
        Fragment id → ``"Type: message"`` of every fragment that failed (its manifest entry
        holds the traceback).
    """
    completed: dict[int, dict[str, Any]] = {}
    failed: dict[int, str] = {}
    for fragment_id, future in futures.items():
        future.wait()
        outcome = future.result(raise_on_failure=False)
        if isinstance(outcome, BaseException):
            failed[fragment_id] = f"{type(outcome).__name__}: {outcome}"
        else:
            completed[fragment_id] = outcome
    return completed, failed
