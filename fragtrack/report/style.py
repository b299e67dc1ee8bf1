"""One look for every figure of the reports: a fragment's name and colour, a folder's name."""

from __future__ import annotations

import os

PALETTE = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)


def colour(track_id: int) -> str:
    """The colour of fragment ``track_id`` in every figure."""
    return PALETTE[(int(track_id) - 1) % len(PALETTE)]


def fragment_name(track_id: int) -> str:
    """How figures and tables name fragment ``track_id``."""
    return f"fragment {int(track_id)}"


def path_text(path: str | os.PathLike[str]) -> str:
    """A path as report text: bytes of a file name that are not UTF-8 shown as ``\\xNN``
    (Python keeps them as lone surrogates, which no UTF-8 file can hold).

    Examples
    --------
    >>> import os
    >>> path_text(os.fsdecode(b"/data/bad-\\xe9\\xff"))
    '/data/bad-\\\\xe9\\\\xff'
    """
    return os.fsencode(path).decode("utf-8", errors="backslashreplace")
