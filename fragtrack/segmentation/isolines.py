"""Closed iso-lines of a map by marching squares, vectorized.

The result is that of :func:`skimage.measure.find_contours` (default options) for a map whose
iso-lines are all closed: the same vertices, in the same order, from the same first vertex, and
the iso-lines in the same order. skimage joins the cell segments one by one in Python, which
costs more than everything else in the segmentation of a frame; here the segments are found
with array operations and chained by the grid edge each one leaves through.

Why the result is the same: every crossed grid edge holds one iso-line vertex, computed from
that edge's two values alone, so both cells beside an edge give it the same vertex, and the
segment entering an edge is followed by the one leaving it. skimage starts an iso-line with its
first segment in raster order and closes it with its last, so the iso-line starts where its
last segment (in raster order) ends; iso-lines come in the raster order of their first segment.
A map with a value at (or within rounding of) the level, where vertices of different edges can
coincide, or with an open iso-line, is left to skimage itself.

The common case (no value near the level, every iso-line closed) is traced by a compiled loop
(:func:`_trace`, numba) over the crossed cells; the array version handles values at the level.
"""

from __future__ import annotations

import itertools

import cv2
import numpy as np
from skimage import measure

from fragtrack.compiled import compiled

# Cell corners: ul (bit 1), ur (bit 2), ll (bit 4), lr (bit 8) above the level. The edges of a
# cell: 0 top, 1 bottom, 2 left, 3 right. Segments run with the lower values on their left; in
# the saddle cases 6 and 9 the low corners are the connected ones (skimage's default).
_NONE = -1
_FIRST = np.array(
    [
        (_NONE, _NONE),
        (0, 2),
        (3, 0),
        (3, 2),
        (2, 1),
        (0, 1),
        (3, 0),
        (3, 1),
        (1, 3),
        (0, 2),
        (1, 0),
        (1, 2),
        (2, 3),
        (0, 3),
        (2, 0),
        (_NONE, _NONE),
    ]
)
_BLOCK = np.ones((2, 2), np.uint8)
_SECOND = np.full((16, 2), _NONE)
_SECOND[6] = (2, 1)
_SECOND[9] = (1, 3)
# A crossing this close to a grid point (as a fraction of its edge) could meet, or round onto,
# the crossing of another edge; skimage would then join by coordinates, not by edges.
_TOLERANCE = 1e-9
_HASH = 0x9E3779B1  # an odd multiplier that spreads consecutive keys over the table


def _crossings(
    image: np.ndarray, rows: np.ndarray, cols: np.ndarray, edges: np.ndarray, level: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """Where the level crosses edge ``edges`` of cells ``(rows, cols)``: a key and ``(row, col)``.

    The key names the grid edge, or the grid point when the crossing is exactly at one of the
    edge's ends (a value equal to the level: every edge there meets at that point, as in
    skimage, which joins segments by their coordinates). None when a crossing is within rounding
    of a grid point without being on it.
    """
    height, width = image.shape
    horizontal = edges <= 1
    row = rows + (edges == 1)
    col = cols + (edges == 3)
    start = image[row, col].astype(np.float64)
    end = image[row + ~horizontal, col + horizontal].astype(np.float64)
    fraction = (level - start) / (end - start)
    at_start, at_end = fraction == 0.0, fraction == 1.0
    near = (fraction <= _TOLERANCE) | (fraction >= 1.0 - _TOLERANCE)
    if np.any(near & ~at_start & ~at_end):
        return None
    keys = np.where(horizontal, row, row + height) * width + col
    point_row = row + (at_end & ~horizontal)
    point_col = col + (at_end & horizontal)
    keys = np.where(at_start | at_end, (2 * height + point_row) * width + point_col, keys)
    points = np.empty((len(edges), 2))
    points[:, 0] = np.where(horizontal, row, row + fraction)
    points[:, 1] = np.where(horizontal, col + fraction, col)
    return keys, points


def _cycles(successor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For a permutation: each element's cycle minimum, and its steps to the cycle maximum."""
    n = len(successor)
    low = np.arange(n)
    high = np.arange(n)
    jump = successor.copy()
    steps = 1
    while steps < n:
        low = np.minimum(low, low[jump])
        high = np.maximum(high, high[jump])
        jump = jump[jump]
        steps *= 2
    # Steps to the cycle's maximum: cut every cycle after its maximum and rank the lists.
    ahead = np.where(np.arange(n) == high, np.arange(n), successor)
    distance = (ahead != np.arange(n)).astype(np.int64)
    steps = 1
    while steps < n:
        distance = distance + distance[ahead]
        ahead = ahead[ahead]
        steps *= 2
    return low, distance


@compiled
def _crossing(image, row, col, edge, level, width, height):  # type: ignore[no-untyped-def]
    """Key of edge ``edge`` of cell ``(row, col)`` and its crossing ``(r, c)``; key −1 when
    the crossing is within ``_TOLERANCE`` of a grid point (left to the array version)."""
    horizontal = edge <= 1
    if edge == 1:
        row += 1
    if edge == 3:
        col += 1
    start = np.float64(image[row, col])
    end = np.float64(image[row, col + 1]) if horizontal else np.float64(image[row + 1, col])
    fraction = (level - start) / (end - start)
    if not (_TOLERANCE < fraction < 1.0 - _TOLERANCE):
        return -1, 0.0, 0.0
    if horizontal:
        return row * width + col, np.float64(row), col + fraction
    return (row + height) * width + col, row + fraction, np.float64(col)


@compiled
def _trace(image, level, cells, first, second):  # type: ignore[no-untyped-def]
    """Iso-lines through the crossed cells ``cells`` (flat indices, raster order) of a map.

    Returns the vertices of all iso-lines one after the other (each closed by repeating its
    first), the offset of each iso-line's first vertex (and the total), and False where the
    array version must decide (a crossing at the level, a NaN, an open iso-line).
    """
    height, width = image.shape
    n_cells = len(cells)
    start_key = np.empty(2 * n_cells, np.int64)
    end_key = np.empty(2 * n_cells, np.int64)
    points = np.empty((2 * n_cells, 2), np.float64)
    n = 0
    for index in range(n_cells):
        row, col = cells[index] // width, cells[index] % width
        ul, ur = image[row, col], image[row, col + 1]
        ll, lr = image[row + 1, col], image[row + 1, col + 1]
        if np.isnan(ul) or np.isnan(ur) or np.isnan(ll) or np.isnan(lr):
            return points[:0], np.zeros(1, np.int64), False
        case = (ul > level) + 2 * (ur > level) + 4 * (ll > level) + 8 * (lr > level)
        for table in (first, second):
            if table[case, 0] < 0:
                continue
            key0, r0, c0 = _crossing(image, row, col, table[case, 0], level, width, height)
            key1, _, _ = _crossing(image, row, col, table[case, 1], level, width, height)
            if key0 < 0 or key1 < 0:
                return points[:0], np.zeros(1, np.int64), False
            start_key[n], end_key[n] = key0, key1
            points[n, 0], points[n, 1] = r0, c0
            n += 1
    # The segment that starts at each edge: an open-addressing table of the start keys.
    size = 1
    while size < 4 * n:
        size *= 2
    table_key = np.full(size, -1, np.int64)
    table_segment = np.empty(size, np.int64)
    for k in range(n):
        slot = (start_key[k] * _HASH) & (size - 1)
        while table_key[slot] >= 0:
            if table_key[slot] == start_key[k]:
                return points[:0], np.zeros(1, np.int64), False
            slot = (slot + 1) & (size - 1)
        table_key[slot], table_segment[slot] = start_key[k], k
    successor = np.empty(n, np.int64)
    for k in range(n):
        slot = (end_key[k] * _HASH) & (size - 1)
        while table_key[slot] >= 0 and table_key[slot] != end_key[k]:
            slot = (slot + 1) & (size - 1)
        if table_key[slot] < 0:
            return points[:0], np.zeros(1, np.int64), False
        successor[k] = table_segment[slot]
    # Cycles in the raster order of their first segment; each from the segment after its
    # last (in raster order) round to that last one, closed by its first vertex again.
    seen = np.zeros(n, np.bool_)
    out = np.empty((2 * n, 2), np.float64)
    offsets = np.empty(n + 1, np.int64)
    n_lines, n_out = 0, 0
    for k in range(n):
        if seen[k]:
            continue
        last, j = k, k
        while True:
            seen[j] = True
            last = max(last, j)
            j = successor[j]
            if j == k:
                break
        offsets[n_lines] = n_out
        n_lines += 1
        j = successor[last]
        begin = n_out
        while True:
            out[n_out] = points[j]
            n_out += 1
            if j == last:
                break
            j = successor[j]
        out[n_out] = out[begin]
        n_out += 1
    offsets[n_lines] = n_out
    return out[:n_out], offsets[: n_lines + 1], True


def find_closed_contours(image: np.ndarray, level: float) -> list[np.ndarray]:
    """The iso-lines of ``image`` at ``level``, as :func:`skimage.measure.find_contours`.

    Parameters
    ----------
    image : (H, W) ndarray
        The map; iso-lines are found on its float64 values.
    level : float

    Returns
    -------
    list of (M, 2) ndarray
        ``(row, col)`` vertices of each iso-line, the first repeated at the end when closed.
    """
    image = np.asarray(image)
    if image.dtype != np.float32:
        image = image.astype(np.float64, copy=False)
    level = float(level)
    if image.ndim != 2 or min(image.shape) < 2:
        return measure.find_contours(image, level)
    # A float32 map compares in float32 when that is exact (the level is a float32 value).
    if image.dtype == np.float32 and float(np.float32(level)) != level:
        image = image.astype(np.float64)
    above = (image > level).view(np.uint8)
    # The crossed cells: those whose four corners are not all on one side of the level.
    mixed = cv2.morphologyEx(above, cv2.MORPH_GRADIENT, _BLOCK, anchor=(0, 0))
    rows, cols = np.divmod(np.flatnonzero(mixed.view(bool)), image.shape[1])
    valid = (rows < image.shape[0] - 1) & (cols < image.shape[1] - 1)
    rows, cols = rows[valid], cols[valid]
    if len(rows) == 0:
        return []
    traced, offsets, done = _trace(image, level, rows * image.shape[1] + cols, _FIRST, _SECOND)
    if done:
        return [traced[a:b] for a, b in itertools.pairwise(offsets)]
    corners = (
        image[rows, cols],
        image[rows, cols + 1],
        image[rows + 1, cols],
        image[rows + 1, cols + 1],
    )
    if any(np.isnan(values).any() for values in corners):  # skimage skips such cells
        return measure.find_contours(image, level)
    case = sum((values > level).astype(np.intp) << bit for bit, values in enumerate(corners))
    kinds = case
    saddle = _SECOND[kinds, 0] != _NONE
    # Segments in skimage's order: cell by cell in raster order, a saddle's two in turn.
    owner = np.repeat(np.arange(len(kinds)), 1 + saddle)
    second = np.zeros(len(owner), dtype=bool)
    second[1:] = owner[1:] == owner[:-1]
    pairs = np.where(second[:, None], _SECOND[kinds[owner]], _FIRST[kinds[owner]])
    rows, cols = rows[owner], cols[owner]
    starts = _crossings(image, rows, cols, pairs[:, 0], level)
    ends = _crossings(image, rows, cols, pairs[:, 1], level)
    if starts is None or ends is None:
        return measure.find_contours(image, level)
    start_ids, points = starts
    end_ids = ends[0]
    # A segment from a grid point to itself (a corner at the level) is no segment.
    kept = start_ids != end_ids
    start_ids, end_ids, points = start_ids[kept], end_ids[kept], points[kept]
    if len(start_ids) == 0:
        return measure.find_contours(image, level)
    order = np.argsort(start_ids, kind="stable")
    sorted_ids = start_ids[order]
    at = np.searchsorted(sorted_ids, end_ids)
    if (
        np.any(sorted_ids[1:] == sorted_ids[:-1])
        or np.any(at >= len(sorted_ids))
        or np.any(sorted_ids[np.minimum(at, len(sorted_ids) - 1)] != end_ids)
    ):
        return measure.find_contours(image, level)
    successor = order[at]
    low, distance = _cycles(successor)
    # Each iso-line from the segment after its last (in raster order) round to that last one.
    chain = np.lexsort((-distance, low))
    points = points[chain]
    bounds = np.flatnonzero(np.diff(low[chain])) + 1
    return [np.concatenate([piece, piece[:1]]) for piece in np.split(points, bounds)]
