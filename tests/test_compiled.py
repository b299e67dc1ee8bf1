"""``fragtrack.compiled``: numba loops, cached on disk where a cache folder can be written."""

from __future__ import annotations

import numba
import numpy as np

from fragtrack import compiled as compiled_module
from fragtrack.compiled import compiled


def _total(values: np.ndarray) -> float:
    out = 0.0
    for value in values:
        out += value
    return out


def test_a_compiled_loop_gives_the_python_result():
    values = np.arange(10.0)
    assert compiled(_total)(values) == _total(values) == 45.0


def test_without_a_writable_cache_folder_the_loop_is_compiled_without_the_cache(monkeypatch):
    real = numba.njit

    def njit(*args, **kwargs):
        if kwargs.get("cache"):  # what numba raises when no cache locator is writable
            raise RuntimeError("cannot cache function '_total': no locator available")
        return real(*args, **kwargs)

    monkeypatch.setattr(compiled_module.numba, "njit", njit)
    assert compiled(_total)(np.ones(4)) == 4.0
