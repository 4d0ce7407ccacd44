"""Connected components of an undirected graph given as index pairs (numpy only)."""

from __future__ import annotations

import numpy as np

__all__ = ["connected_components"]


def connected_components(n_nodes: int, pairs) -> np.ndarray:
    """Label the connected components of an undirected graph.

    Vectorised hooking and pointer jumping (Shiloach-Vishkin style): every round hooks each root to
    the smallest root it is linked to, then compresses paths until every node points at its root.

    Parameters
    ----------
    n_nodes : int
        Number of nodes (particles, cells); nodes without edges form singleton components.
    pairs : array (M, 2) of int
        Edges as node indices in [0, n_nodes); self-loops and duplicates are allowed.

    Returns
    -------
    array (n_nodes,) of int64
        Component label of each node, numbered 0, 1, ... in order of each component's smallest node.
    """
    n = int(n_nodes)
    if n < 0:
        raise ValueError(f"n_nodes must be >= 0, got {n_nodes!r}")
    e = np.asarray(pairs)
    if e.size == 0:
        return np.arange(n, dtype=np.int64)
    if e.ndim != 2 or e.shape[1] != 2 or not np.issubdtype(e.dtype, np.integer):
        raise ValueError(f"pairs must be an integer array of shape (M, 2), got shape {e.shape}, dtype {e.dtype}")
    if e.min() < 0 or e.max() >= n:
        raise ValueError(f"pairs holds a node index outside [0, {n}): range {e.min()}..{e.max()}")
    i = e[:, 0].astype(np.int64)
    j = e[:, 1].astype(np.int64)
    parent = np.arange(n, dtype=np.int64)
    while True:
        pi = parent[i]
        pj = parent[j]
        differ = pi != pj
        if not np.any(differ):
            break
        lo = np.minimum(pi[differ], pj[differ])
        hi = np.maximum(pi[differ], pj[differ])
        # hi is a root (the tree is a star after the jumping below); hooking it to a smaller
        # index keeps parent[k] <= k, so no cycle can form
        np.minimum.at(parent, hi, lo)
        while True:
            grand = parent[parent]
            if np.array_equal(grand, parent):
                break
            parent = grand
        keep = differ.copy()
        i = i[keep]
        j = j[keep]
    _, labels = np.unique(parent, return_inverse=True)
    return labels.astype(np.int64).reshape(n)
