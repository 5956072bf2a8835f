"""Identifiability of the parameters from the column-scaled identification Jacobian
(METHOD.md §5): rank, condition number, which parameters are fixed and why.

Method: columns are scaled to unit norm (so metres and radians compare); nuisance columns
(socket centres) are always kept and projected out first; a pivoted QR of the rest orders the
parameters by how much independent information they add; those whose pivot falls below
``rtol`` × the largest are not identifiable from the data and are fixed at their start value.
For each fixed parameter the combination of kept parameters that mimics it is reported.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import qr

# A pivot below RTOL × the largest (unit-norm columns) is not identified. Genuinely identified
# Panda parameters have relative pivots ≥ 0.1 in well-excited data; 1e-4 keeps those and drops
# the nearly-dependent directions along which a fit would slide (seen on real socket data at
# 5e-5: tens of mm of compensating length changes with identical predictions).
RTOL = 1e-4


@dataclass(frozen=True)
class Identifiability:
    names: list[str]                     # candidate parameters (no nuisance)
    kept: list[str]                      # identified
    fixed: dict[str, str]                # name -> reason
    rank: int
    condition_number: float              # of the scaled Jacobian of the kept columns (+ nuisance)
    singular_values: np.ndarray          # of the scaled Jacobian of all candidate columns (projected)
    pivots: dict[str, float] = field(default_factory=dict)  # |R_ii| / |R_00| per candidate

    def summary_lines(self) -> list[str]:
        lines = [f"rank {self.rank} of {len(self.names)} candidate parameters; "
                 f"condition number {self.condition_number:.3g} (column-scaled Jacobian)"]
        for name, why in self.fixed.items():
            lines.append(f"fixed {name}: {why}")
        return lines


def _scaled(J: np.ndarray):
    norms = np.linalg.norm(J, axis=0)
    safe = np.where(norms > 0, norms, 1.0)
    return J / safe, norms


def _combination(Js_kept: np.ndarray, col: np.ndarray, kept: list[str], top: int = 3) -> str:
    if Js_kept.shape[1] == 0:
        return ""
    c, *_ = np.linalg.lstsq(Js_kept, col, rcond=None)
    order = np.argsort(-np.abs(c))[:top]
    parts = [f"{c[i]:+.3g}·{kept[i]}" for i in order if abs(c[i]) > 1e-3]
    return " ≈ " + " ".join(parts) if parts else ""


def analyse(J: np.ndarray, names: list[str], nuisance: np.ndarray | None = None,
            rtol: float = RTOL, forced_fixed: dict[str, str] | None = None) -> Identifiability:
    """Rank-revealing analysis of ``J`` (rows × candidate parameters).

    ``nuisance``: extra columns (rows × m) that are always estimated (socket centres); their
    span is removed before ranking the candidates. ``forced_fixed``: parameters fixed by the
    caller (with a reason); they are excluded from the ranking and reported as fixed.
    """
    forced_fixed = dict(forced_fixed or {})
    cand = [i for i, nm in enumerate(names) if nm not in forced_fixed]
    Jc = J[:, cand]
    raw_norms = np.linalg.norm(Jc, axis=0)
    Jn = None
    if nuisance is not None and nuisance.shape[1]:
        Jn, _ = _scaled(nuisance)
        Qn, _ = np.linalg.qr(Jn)
        Jc = Jc - Qn @ (Qn.T @ Jc)
    Js, norms = _scaled(Jc)
    fixed = dict(forced_fixed)
    zero = norms <= 1e-12 * max(norms.max(initial=0.0), 1e-300)
    live = [j for j in range(len(cand)) if not zero[j]]
    for j in range(len(cand)):
        if zero[j]:
            raw_zero = raw_norms[j] <= 1e-12 * max(raw_norms.max(initial=0.0), 1e-300)
            fixed[names[cand[j]]] = ("no effect on the measured points (zero Jacobian column)" if raw_zero
                                     else "indistinguishable from moving the socket centres")
    kept_idx: list[int] = []
    pivots = {}
    sv = np.array([])
    if live:
        A = Js[:, live]
        R, piv = qr(A, mode="r", pivoting=True)
        diag = np.abs(np.diag(R))
        ref = diag[0] if len(diag) else 1.0
        rank = int(np.sum(diag > rtol * ref))
        for r, p in enumerate(piv):
            pivots[names[cand[live[p]]]] = float(diag[r] / ref) if r < len(diag) else 0.0
        kept_idx = sorted(live[p] for p in piv[:rank])
        kept_names = [names[cand[j]] for j in kept_idx]
        Ak = Js[:, kept_idx]
        for p in piv[rank:]:
            j = live[p]
            fixed[names[cand[j]]] = ("not identifiable from these data (linearly dependent on the others"
                                     + _combination(Ak, Js[:, j], kept_names) + ")")
        sv = np.linalg.svd(A, compute_uv=False)
    kept = [names[cand[j]] for j in kept_idx]
    # condition number of everything that is estimated (kept + nuisance), scaled
    cols = [Js[:, kept_idx]] + ([Jn] if Jn is not None else [])
    Jall = np.hstack(cols) if sum(c.shape[1] for c in cols) else np.zeros((1, 1))
    s_all = np.linalg.svd(Jall, compute_uv=False)
    cond = float(s_all[0] / s_all[-1]) if s_all[-1] > 0 else float("inf")
    order = {nm: i for i, nm in enumerate(names)}
    fixed = dict(sorted(fixed.items(), key=lambda kv: order.get(kv[0], 1e9)))
    return Identifiability(list(names), kept, fixed, len(kept), cond, sv, pivots)
