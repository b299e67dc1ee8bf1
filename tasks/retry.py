"""Which failures are worth a retry: transient I/O of the store or the Prefect API, never
bad input."""

from __future__ import annotations

import errno
from typing import Any

import httpx

from fragtrack.errors import InputError, StoreError
from fragtrack.io.store import ArtifactNotFoundError

PERMANENT_ERRNOS = frozenset(
    {errno.EISDIR, errno.ENOTDIR, errno.EACCES, errno.EPERM, errno.EROFS, errno.ENAMETOOLONG}
)
"""A store error caused by one of these fails at once: a second try meets it again."""
TRANSIENT_ERRNOS = frozenset(
    {errno.EIO, errno.EAGAIN, errno.EBUSY, errno.ETIMEDOUT, errno.ECONNRESET, errno.ECONNREFUSED}
)


def is_transient(exc: BaseException | None) -> bool:
    """True for errors that a second try may not meet: the store's backend failing, a
    connection or time-out, a server error of the Prefect API (a 503 from its busy database).
    A missing artifact, bad input or a bug are not transient."""
    if exc is None or isinstance(exc, ArtifactNotFoundError | InputError):
        return False
    if isinstance(exc, StoreError):
        return not _permanent_cause(exc)
    if isinstance(exc, ConnectionError | TimeoutError):
        return True
    if isinstance(exc, httpx.HTTPStatusError):  # the Prefect API overloaded (503) or down
        return exc.response.status_code >= 500
    if isinstance(exc, httpx.TransportError):
        return True
    return isinstance(exc, OSError) and exc.errno in TRANSIENT_ERRNOS


def _permanent_cause(exc: BaseException) -> bool:
    cause = exc.__cause__
    while cause is not None:
        if isinstance(cause, OSError) and cause.errno in PERMANENT_ERRNOS:
            return True
        cause = cause.__cause__
    return False


def _exception_of(state: Any) -> BaseException | None:
    data = getattr(state, "data", None)
    if isinstance(data, BaseException):
        return data
    try:
        value = state.result(raise_on_failure=False)
    except Exception as exc:  # the result itself may be the raised error
        return exc
    return value if isinstance(value, BaseException) else None


def retry_on_transient_io(task: Any, task_run: Any, state: Any) -> bool:
    """A Prefect ``retry_condition_fn``: retry only when the failure is transient."""
    return is_transient(_exception_of(state))
