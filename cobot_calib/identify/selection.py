"""Model selection by grouped K-fold cross-validation on the training data (METHOD.md §5
"Model selection"): how many parameters the data support is an empirical question on real
robots, so each candidate model (registration only, joint offsets, full geometry, + joint
compliance, prior strengths — any set of :func:`identify` options) is fitted on K−1 folds and
scored on the held-out fold, the folds grouped so that one posture / static window / socket /
placement never sits on both sides. The lowest CV error wins and is refitted on all the data.
Held-out files are never read: only the training measurements given here.

Scores: mocap — RMS distance of the predicted tool points from the measured ones on the
held-out fold, with the fold model's own base and tools (no re-registration); closed chain —
RMS spread of the held-out samples about each held-out socket's predicted centre (the
pipeline's closed-chain validation error). Pure numpy/scipy.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cobot_calib.identify.least_squares import Identification, Measurements, identify
from cobot_calib.kinematics import tool_points
from cobot_calib.kinematics.gravity import effective_joints


@dataclass
class Selection:
    best: str                                   # the winning candidate
    model: Identification                       # the winner refitted on all the data
    table: list[dict] = field(default_factory=list)   # per candidate: cv_rms (m), per-fold RMS, failures
    folds: int = 0
    groups: int = 0

    def summary_lines(self) -> list[str]:
        lines = [f"{self.folds}-fold cross-validation over {self.groups} groups (training data only); "
                 "lowest CV RMS wins"]
        for r in sorted(self.table, key=lambda r: r["cv_rms"]):
            mark = "← selected" if r["candidate"] == self.best else ""
            lines.append(f"{r['candidate']}: CV RMS {r['cv_rms'] * 1e3:.3f} mm "
                         f"(folds {', '.join(f'{v * 1e3:.2f}' for v in r['fold_rms'])}) {mark}".rstrip())
        return lines


def grouped_folds(groups, k: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """``k`` (train, test) index pairs; every group (posture, window, socket…) lies wholly on
    one side. Groups are shuffled with ``seed`` and dealt round-robin, so fold sizes (in groups)
    differ by at most one."""
    groups = np.asarray(groups)
    labels = np.unique(groups)
    if k < 2 or k > len(labels):
        raise ValueError(f"grouped_folds: need 2 ≤ k ≤ {len(labels)} groups, got k={k}")
    order = np.random.default_rng(seed).permutation(len(labels))
    fold_of = {labels[g]: i % k for i, g in enumerate(order)}
    f = np.array([fold_of[g] for g in groups])
    return [(np.flatnonzero(f != i), np.flatnonzero(f == i)) for i in range(k)]


def _predict(res: Identification, q: np.ndarray) -> np.ndarray:
    """Tool points of the fitted model (its compliance, if any, applied)."""
    return tool_points(res.model, effective_joints(res.model, q)).reshape(len(q), -1, 3)


def held_out_errors(res: Identification, meas: Measurements) -> np.ndarray:
    """Per held-out point, the error of ``res`` on ``meas`` (m; NaN where missing)."""
    if meas.kind == "mocap":
        return np.linalg.norm(_predict(res, meas.q) - meas.points, axis=-1).ravel()
    p = _predict(res, meas.q)[:, 0]
    _, s = np.unique(meas.socket, return_inverse=True)
    centres = np.array([p[s == i].mean(axis=0) for i in range(s.max() + 1)])
    return np.linalg.norm(p - centres[s], axis=1)


def _fold_measurements(meas: Measurements, idx: np.ndarray) -> Measurements:
    """A fold's measurements; for a closed chain the sockets renumbered and only the known
    distances between sockets present in the fold kept."""
    sub = meas.subset(idx)
    if meas.kind == "mocap":
        return sub
    present, s = np.unique(sub.socket, return_inverse=True)
    new = {int(o): i for i, o in enumerate(present)}
    dist = tuple((new[a], new[b], D) for a, b, D in meas.distances if a in new and b in new)
    names = tuple(meas.socket_names[o] for o in present) if meas.socket_names else ()
    return Measurements(sub.q, socket=s, socket_names=names, distances=dist)


def cross_validate(start, meas: Measurements, candidates: dict[str, dict], groups, k: int = 5,
                   seed: int = 0, common: dict | None = None) -> Selection:
    """Grouped K-fold CV of every candidate (name → keyword arguments of :func:`identify`,
    merged over ``common``); the winner (lowest RMS over all held-out points) refitted on all
    of ``meas``. A candidate whose fit fails on a fold scores infinity there."""
    common = dict(common or {})
    folds = grouped_folds(groups, k, seed)
    table = []
    for name, kw in candidates.items():
        opts = {**common, **kw}
        sq, n, fold_rms, failed = 0.0, 0, [], 0
        for train, test in folds:
            try:
                res = identify(start, _fold_measurements(meas, train), **opts)
                e = held_out_errors(res, _fold_measurements(meas, test))
                e = e[np.isfinite(e)]
            except (ValueError, np.linalg.LinAlgError):
                failed += 1
                e = np.array([np.inf])
            sq += float(np.sum(e ** 2))
            n += len(e)
            fold_rms.append(float(np.sqrt(np.mean(e ** 2))))
        table.append({"candidate": name, "cv_rms": float(np.sqrt(sq / max(n, 1))), "fold_rms": fold_rms,
                      "failed_folds": failed})
    best = min(table, key=lambda r: r["cv_rms"])["candidate"]
    refit = identify(start, meas, **{**common, **candidates[best]})
    return Selection(best, refit, table, k, len(np.unique(np.asarray(groups))))
