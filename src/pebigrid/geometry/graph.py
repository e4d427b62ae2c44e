"""Small graph helpers shared by the builders."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

__all__ = ["lowest_in_component"]


def lowest_in_component(num: int, a: NDArray, b: NDArray) -> NDArray[np.int64]:
    """For every id in ``range(num)``, the smallest id connected to it by the edges
    ``(a[k], b[k])`` (a deterministic representative of its component).

    Examples
    --------
    >>> lowest_in_component(5, np.array([3, 1]), np.array([4, 3])).tolist()
    [0, 1, 2, 1, 1]
    """
    if len(a) == 0:
        return np.arange(num, dtype=np.int64)
    g = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(num, num))
    _, lab = connected_components(g, directed=False)
    first = np.full(lab.max() + 1, num, dtype=np.int64)
    np.minimum.at(first, lab, np.arange(num))
    return first[lab]
