"""From the cilium's outline to its centreline: the outline's runs and the pairing of its two
edges (DESIGN.md §8)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cilia import _cilia


def longest_run(
    outline: NDArray[np.float64], keep: NDArray[np.bool_]
) -> NDArray[np.float64] | None:
    """The longest circular run of kept outline points, in outline order."""
    if keep.all():
        return outline
    if not keep.any():
        return None
    # Rotate so that the outline starts at a removed point; runs are then not wrapped.
    start = int(np.flatnonzero(~keep)[0])
    keep = np.roll(keep, -start)
    rolled = np.roll(outline, -start, axis=0)
    edges = np.diff(np.concatenate([[0], keep.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    longest = int(np.argmax(stops - starts))
    return rolled[starts[longest] : stops[longest]]


def longest_run_indices(keep: NDArray[np.bool_]) -> NDArray[np.intp] | None:
    """The indices of :func:`longest_run` of the points ``keep`` marks, in outline order (the
    same run, without copying the points)."""
    n = keep.size
    if keep.all():
        return np.arange(n)
    removed = np.flatnonzero(~keep)
    if removed.size == n:
        return None
    # Runs between consecutive removed points, circularly: from removed[i] + 1 to removed[i+1].
    ends = np.append(removed[1:], removed[0] + n)
    lengths = ends - removed - 1
    # The first longest in the rotated order (starting after the first removed point), as
    # longest_run picks it.
    longest = int(np.argmax(lengths))
    start = int(removed[longest]) + 1
    return np.arange(start, start + int(lengths[longest])) % n


def cumulative_length(points: NDArray[np.float64]) -> NDArray[np.float64]:
    steps = np.hypot(*np.diff(points, axis=0).T)
    return np.concatenate([[0.0], np.cumsum(steps)])


def pair_edges(
    edge: NDArray[np.float64],
    edge_length: NDArray[np.float64],
    other: NDArray[np.float64],
    other_length: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Pair every point of ``edge`` with its nearest point on the polyline ``other``.

    Returns midpoints, centerline arclengths ``(s_edge + s_other) / 2`` and pair distances.

    The nearest vertex of ``other`` (an exact search, as a k-d tree answers it), then the
    nearest point on the polyline segment before or after it, its arclength interpolated along
    that segment; computed in the extension (``cilia._cilia.vision_pair_edges``,
    ``rust/vision_kernels.rs``; ``tests/python/test_vision_kernels.py`` keeps the NumPy and
    ``cKDTree`` version as the reference).
    """
    return _cilia.vision_pair_edges(
        np.ascontiguousarray(edge, dtype=np.float64),
        np.ascontiguousarray(edge_length, dtype=np.float64),
        np.ascontiguousarray(other, dtype=np.float64),
        np.ascontiguousarray(other_length, dtype=np.float64),
    )
