"""Which Prefect API a command's flows talk to: the configured one, or one set for a block."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

from prefect.context import refresh_global_settings_context
from prefect.settings import PREFECT_API_URL, temporary_settings


def configured_api_url() -> str | None:
    """``PREFECT_API_URL`` as Prefect's settings give it (environment or profile), or None."""
    return PREFECT_API_URL.value() or None


@contextmanager
def api_url_set(api_url: str) -> Iterator[None]:
    """``PREFECT_API_URL`` is ``api_url`` inside the block: in this context, and in the
    environment and global settings that Prefect's own threads (events, logs) read."""
    before = os.environ.get("PREFECT_API_URL")
    os.environ["PREFECT_API_URL"] = api_url
    refresh_global_settings_context()
    try:
        with temporary_settings({PREFECT_API_URL: api_url}):
            yield
    finally:
        if before is None:
            os.environ.pop("PREFECT_API_URL", None)
        else:
            os.environ["PREFECT_API_URL"] = before
        refresh_global_settings_context()
