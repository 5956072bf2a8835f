"""Sample selection for long logs (METHOD.md §5, issue #6): keep samples spread in joint space
so a 60 s, 1 kHz sphere session costs little without losing information."""
from __future__ import annotations

import numpy as np


def spread_samples(q: np.ndarray, m: int, scale: np.ndarray | None = None,
                   groups: np.ndarray | None = None, rng: int | None = 0, oversample: int = 4) -> np.ndarray:
    """Indices of ``m`` samples chosen by farthest-point sampling in joint space.

    Joint coordinates are divided by ``scale`` (default: each joint's spread in the data) so
    every joint counts alike. With ``groups`` (e.g. the socket of each sample) the budget is
    split across groups in proportion to their size, each group sampled on its own. Greedy,
    vectorised over samples: O(N·m). Logs longer than ``oversample`` × m are first thinned to
    that many evenly spaced samples (a 1 kHz log of smooth motion repeats itself from one
    millisecond to the next), so the cost is O(oversample·m²). Returns sorted indices (all of
    them when N ≤ m).
    """
    q = np.asarray(q, dtype=float)
    N = len(q)
    if m >= N:
        return np.arange(N)
    if groups is not None:
        groups = np.asarray(groups)
        labels, counts = np.unique(groups, return_counts=True)
        share = np.maximum(1, np.round(m * counts / N).astype(int))
        out = [np.flatnonzero(groups == g)[spread_samples(q[groups == g], int(k), scale, None, rng)]
               for g, k in zip(labels, share)]
        return np.sort(np.concatenate(out))
    if N > oversample * m:
        keep = np.linspace(0, N - 1, oversample * m).round().astype(int)
        return keep[spread_samples(q[keep], m, scale, None, rng, oversample)]
    s = np.ptp(q, axis=0) if scale is None else np.asarray(scale, float)
    x = q / np.where(s > 0, s, 1.0)
    first = int(np.random.default_rng(rng).integers(N))
    chosen = np.empty(m, dtype=int)
    chosen[0] = first
    dist = np.sum((x - x[first]) ** 2, axis=1)
    for i in range(1, m):
        nxt = int(np.argmax(dist))
        chosen[i] = nxt
        np.minimum(dist, np.sum((x - x[nxt]) ** 2, axis=1), out=dist)
    return np.sort(chosen)
