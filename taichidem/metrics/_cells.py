"""Cell bookkeeping shared by the grid metrics (private): cell ranges, pair expansion, periodic images."""

from __future__ import annotations

import numpy as np


def first_last_cell(edges: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the first and last cell [e_k, e_k+1) whose open interval overlaps (lo, hi).

    Results are clipped to the grid; ``last < first`` means no overlap.
    """
    first = np.searchsorted(edges, lo, side="right") - 1
    last = np.searchsorted(edges, hi, side="left") - 1
    return np.maximum(first, 0), np.minimum(last, edges.size - 2)


def expand_ranges(firsts: list[np.ndarray], counts: list[np.ndarray], items: np.ndarray
                  ) -> tuple[np.ndarray, list[np.ndarray]]:
    """Enumerate every (item, cell) pair of a box of cells per item.

    ``firsts[a][i]`` and ``counts[a][i]`` give the first cell and the number of cells along axis a
    for item i; ``items`` selects the items to expand. Returns the item index of each pair and the
    cell index along each axis.
    """
    if items.size == 0:
        return items.astype(np.int64), [np.zeros(0, dtype=np.int64) for _ in firsts]
    cnt = np.ones(items.size, dtype=np.int64)
    for c in counts:
        cnt = cnt * c[items]
    owner = np.repeat(items, cnt)
    local = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    idx = []
    stride = np.ones(owner.size, dtype=np.int64)
    for f, c in zip(firsts, counts):
        n = c[owner]
        idx.append(f[owner] + (local // stride) % n)
        stride = stride * n
    return owner, idx


def periodic_images(c: np.ndarray, r: np.ndarray, y_edges: np.ndarray, period: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wrap y into [y_edges[0], y_edges[0] + period) and add the +-period images that touch the grid.

    Returns centres, radii and the index of the original particle of every copy.
    """
    span = y_edges[-1] - y_edges[0]
    if span > period * (1.0 + 1e-12):
        raise ValueError(f"the grid spans {span:g} m in y, more than periodic_y={period:g} m: cells would "
                         "count a particle twice")
    c = c.copy()
    c[:, 1] = y_edges[0] + np.mod(c[:, 1] - y_edges[0], period)
    ids = np.arange(c.shape[0])
    parts_c, parts_r, parts_i = [c], [r], [ids]
    for shift in (-period, period):
        img = c.copy()
        img[:, 1] += shift
        touch = (img[:, 1] + r > y_edges[0]) & (img[:, 1] - r < y_edges[-1])
        parts_c.append(img[touch])
        parts_r.append(r[touch])
        parts_i.append(ids[touch])
    return np.concatenate(parts_c), np.concatenate(parts_r), np.concatenate(parts_i)
