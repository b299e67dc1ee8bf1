"""Compiled loops: numba's ``njit``, with its on-disk cache where one can be written.

Numba keeps compiled code next to the source or in the user's cache folder; in a container
whose package folder and home are read-only it has neither, and ``cache=True`` would fail at
import. There the loops are compiled once per process instead.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import numba

F = TypeVar("F", bound=Callable[..., object])


def compiled(function: F) -> F:
    """``numba.njit(nogil=True)`` of ``function``, cached on disk when that is possible."""
    try:
        return numba.njit(cache=True, nogil=True)(function)  # type: ignore[return-value]
    except RuntimeError:  # no writable cache folder
        return numba.njit(nogil=True)(function)  # type: ignore[return-value]
