"""Closed-chain sockets (METHOD.md §5): the centre of each socket estimated from predicted ball
positions. Shared by the least-squares identification (its start values) and the validation (the
spread around each centre), so neither has to import the other for it."""
from __future__ import annotations

import numpy as np

__all__ = ["socket_centres"]


def socket_centres(points: np.ndarray, socket: np.ndarray) -> np.ndarray:
    """``(S, 3)`` each socket's centre: the mean of its predicted ball positions ``points``
    ``(N, 3)``, ``socket`` ``(N,)`` the socket index 0..S−1 of each sample (the least-squares
    centre for fixed robot parameters)."""
    socket = np.asarray(socket)
    return np.array([points[socket == s].mean(axis=0) for s in range(int(socket.max()) + 1)])
