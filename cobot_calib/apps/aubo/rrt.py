"""OMPL's RRTConnect in joint space (METHOD.md §8), seeded so that the same seed gives the
same path, with a vectorised edge validator."""
from __future__ import annotations

import gc
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np


_VALIDATOR_CLASS = None


def _edge_validator_class():
    """A Python ``ompl.base.MotionValidator`` that checks a whole edge in one vectorised call."""
    global _VALIDATOR_CLASS
    if _VALIDATOR_CLASS is None:
        from ompl import base as ob

        class EdgeValidator(ob.MotionValidator):
            def __init__(self, si, collides, n, step):
                super().__init__(si)
                self.collides, self.n, self.step = collides, n, step

            def checkMotion(self, s1, s2):
                a, b = _state_array(s1, self.n), _state_array(s2, self.n)
                m = max(1, int(math.ceil(np.abs(b - a).max() / self.step)))
                qs = a + (b - a) * (np.arange(1, m + 1) / m)[:, None]
                return not bool(self.collides(qs).any())

        _VALIDATOR_CLASS = EdgeValidator
    return _VALIDATOR_CLASS


def _state_array(state, n: int) -> np.ndarray:
    return np.array([state[i] for i in range(n)])


@dataclass
class RRTResult:
    q: np.ndarray | None      # (K, n) waypoints, None when no exact solution
    status: str
    seconds: float


def rrt_connect(q_start: np.ndarray, q_goal: np.ndarray, collides: Callable[[np.ndarray], np.ndarray],
                q_min: np.ndarray, q_max: np.ndarray, *, seed: int, timeout: float,
                step: float, range_: float | None = None) -> RRTResult:
    """Plan ``q_start → q_goal`` with OMPL's RRTConnect in joint space (bounds = joint limits).

    ``collides(q (N, n)) -> (N,) bool``; edges are checked every ``step`` rad (max joint
    change). ``seed`` seeds OMPL's global RNG before the planner and its samplers are created:
    with the same seed the same path comes back (checked by :func:`run_plan`); OMPL's warning
    that "random number generation already started" is silenced — the reseeding works."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    n = len(q_start)
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(int(seed))
        space = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for j in range(n):
            bounds.setLow(j, float(q_min[j]))
            bounds.setHigh(j, float(q_max[j]))
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        ss.setStateValidityChecker(lambda s: not bool(collides(_state_array(s, n)[None])[0]))
        si = ss.getSpaceInformation()
        validator = _edge_validator_class()(si, collides, n, step)
        si.setMotionValidator(validator)
        planner = og.RRTConnect(si)
        if range_ is not None:
            planner.setRange(float(range_))
        ss.setPlanner(planner)
        start, goal = space.allocState(), space.allocState()
        for j in range(n):
            start[j], goal[j] = float(q_start[j]), float(q_goal[j])
        ss.setStartAndGoalStates(start, goal)
        t0 = time.perf_counter()
        status = str(ss.solve(float(timeout)))
        seconds = time.perf_counter() - t0
        q = None
        if ss.haveExactSolutionPath():
            q = np.array([_state_array(s, n) for s in ss.getSolutionPath().getStates()])
        del ss, si, validator, planner, space, bounds, start, goal
        gc.collect()      # break the Python ↔ C++ reference cycles (nanobind leak warnings)
    finally:
        ou.setLogLevel(level)
    return RRTResult(q, status, seconds)
