"""From the cilium's outline to its centreline: the outline's runs and the pairing of its two
edges (DESIGN.md §8)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree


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
    """
    # An unbalanced tree builds faster and answers as fast for a few hundred ordered points.
    _, nearest = cKDTree(other, balanced_tree=False).query(edge)
    last = other.shape[0] - 1
    # The nearest point lies on one of the two polyline segments at the nearest vertex.
    start = other[np.stack([np.maximum(nearest - 1, 0), nearest], axis=1)]
    stop_index = np.stack([nearest, np.minimum(nearest + 1, last)], axis=1)
    stop = other[stop_index]
    step = stop - start
    step2 = np.einsum("nkd,nkd->nk", step, step)
    offset = edge[:, None, :] - start
    t = np.clip(np.einsum("nkd,nkd->nk", offset, step) / np.where(step2 > 0, step2, 1.0), 0, 1)
    gap = offset - t[..., None] * step
    distance2 = np.einsum("nkd,nkd->nk", gap, gap)
    k = np.argmin(distance2, axis=1)
    rows = np.arange(edge.shape[0])
    point = start[rows, k] + t[rows, k, None] * step[rows, k]
    start_length = other_length[np.where(k == 0, np.maximum(nearest - 1, 0), nearest)]
    stop_length = other_length[stop_index[rows, k]]
    length = start_length + t[rows, k] * (stop_length - start_length)
    return 0.5 * (edge + point), 0.5 * (edge_length + length), np.sqrt(distance2[rows, k])
