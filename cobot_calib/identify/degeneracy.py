"""Degenerate data are never trusted (DESIGN.md §9, METHOD.md §5 "identifiable subset").

The rank the identification reached is compared with the rank the *method* reaches on this
robot: the same identification (same kind of measurement, same number of tool points, sockets
and known distances, same fixed parameters) on well-spread configurations — uniform samples
inside the joint limits, exact predictions of the start model. Parameters that random motion
determines but the data do not are held at nominal by the rank analysis; a model that fixes
most of them (e.g. a sphere session whose joints never move: rank 3 against 22) is only the
nominal model in disguise, and a condition number beyond :data:`MAX_CONDITION` means the kept
parameters are not determined either.
"""
from __future__ import annotations

import numpy as np

from cobot_calib.identify.least_squares import Identification, Measurements, prepare
from cobot_calib.kinematics.fk import tool_points
from cobot_calib.kinematics.model import RobotModel

MAX_CONDITION = 1e8          # column-scaled Jacobian of the kept parameters (+ sockets)
MIN_RANK_FRACTION = 0.5      # of the method's reference rank, below which a model is untrusted
REFERENCE_SAMPLES = 60       # per socket (closed chain) or in all (mocap)


def reference_measurements(start: RobotModel, meas: Measurements, rng: int = 0) -> Measurements:
    """Well-spread measurements of the same kind as ``meas`` (exact predictions of ``start``)."""
    if meas.kind == "closed_chain":
        sockets = np.unique(meas.socket)
        q = start.random_configurations(REFERENCE_SAMPLES * len(sockets), rng=rng, margin=0.05)
        socket = np.repeat(np.arange(len(sockets)), REFERENCE_SAMPLES)
        return Measurements(q, socket=socket, socket_names=meas.socket_names, distances=meas.distances)
    q = start.random_configurations(REFERENCE_SAMPLES, rng=rng, margin=0.05)
    k = meas.points.shape[1]
    pts = np.asarray(tool_points(start, q), float).reshape(len(q), -1, 3)[:, :k]
    return Measurements(q, points=pts)


def reference_rank(start: RobotModel, meas: Measurements, *, fix=(), identify_base: bool = False,
                   rtol: float | None = None) -> int:
    """The rank the identification reaches on well-spread configurations of this robot."""
    kw = {} if rtol is None else {"rtol": rtol}
    _, _, ident = prepare(start, reference_measurements(start, meas), fix=fix, identify_base=identify_base, **kw)
    return int(ident.rank)


def degeneracy_warnings(res: Identification, meas: Measurements, *, fix=(), identify_base: bool = False,
                        rtol: float | None = None) -> list[str]:
    """Warnings for rank deficiency against the method's reference rank and for a condition
    number beyond the bound; those starting with ``untrusted`` make the model untrusted."""
    out = []
    ident = res.identifiability
    ref = reference_rank(res.start, meas, fix=fix, identify_base=identify_base, rtol=rtol)
    if ident.rank < ref:
        missing = ref - ident.rank
        what = (f"the data determine {ident.rank} of the {ref} parameters that well-spread configurations "
                f"determine ({missing} held at nominal: see the fixed parameters)")
        if ident.rank < MIN_RANK_FRACTION * ref:
            out.append(f"untrusted: degenerate data: {what}; record motion over the joint ranges")
        else:
            out.append(f"rank deficient: {what}")
    if not np.isfinite(ident.condition_number) or ident.condition_number > MAX_CONDITION:
        out.append(f"untrusted: ill-conditioned: condition number {ident.condition_number:.2g} "
                   f"> {MAX_CONDITION:.0e} (the kept parameters are not determined)")
    return out
