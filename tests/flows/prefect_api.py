"""Reading runs back through the Prefect API (task run states arrive there asynchronously,
through Prefect's event stream, so reads poll until they are final — with a bound)."""

from __future__ import annotations

import time
from typing import Any

from prefect.client.orchestration import get_client
from prefect.client.schemas.filters import (
    FlowRunFilter,
    FlowRunFilterId,
    FlowRunFilterParentFlowRunId,
)


def task_states(flow_run_ids: list[Any], count: int, timeout_s: float = 30.0) -> dict[str, str]:
    """``{task run name: state name}`` of the flow runs, once ``count`` runs are all final."""
    deadline = time.monotonic() + timeout_s
    while True:
        with get_client(sync_client=True) as client:
            runs = client.read_task_runs(
                flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=list(flow_run_ids)))
            )
        final = [run for run in runs if run.state is not None and run.state.is_final()]
        if len(final) >= count and len(final) == len(runs):
            return {run.name: run.state.name for run in runs}
        if time.monotonic() > deadline:
            states = {run.name: getattr(run.state, "name", None) for run in runs}
            raise AssertionError(f"task runs not final after {timeout_s} s: {states}")
        time.sleep(0.2)


def child_flow_runs(parent_flow_run_id: Any) -> list[Any]:
    """The child flow runs of a flow run (the experiment runs of an archive run)."""
    with get_client(sync_client=True) as client:
        return client.read_flow_runs(
            flow_run_filter=FlowRunFilter(
                parent_flow_run_id=FlowRunFilterParentFlowRunId(any_=[parent_flow_run_id])
            )
        )
