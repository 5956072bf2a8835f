"""Identifiability of the parameters from the column-scaled identification Jacobian
(METHOD.md §5): rank, condition number, which parameters are fixed and why.

Method: columns are scaled to unit norm (so metres and radians compare); nuisance columns
(socket centres) are always kept and projected out first; a pivoted QR of the rest orders the
parameters by how much independent information they add; those whose pivot falls below
``rtol`` × the largest are not identifiable from the data and are fixed at their start value.
Near-null directions (real data): pivots above ``rtol`` but below ``GAP_CEILING`` and separated
from every larger pivot by a relative gap of at least ``GAP`` are fixed too — the data do not
pin them (a fit slides along them by tens of mm without changing a prediction).
For each fixed parameter the combination of kept parameters that mimics it is reported.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import qr, solve_triangular

# A pivot below RTOL × the largest (unit-norm columns) is not identified. Genuinely identified
# Panda parameters have relative pivots ≥ 0.1 in well-excited data; 1e-4 keeps those and drops
# the nearly-dependent directions along which a fit would slide (seen on real socket data at
# 5e-5: tens of mm of compensating length changes with identical predictions).
RTOL = 1e-4
# The gap rule (METHOD.md §5, identifiable subset): below GAP_CEILING × the largest pivot, a
# parameter separated from the next larger pivot by a factor ≥ GAP is a near-null direction.
# Real MUKCa socket data (ball on the flange, 27 placements of 6 units): the genuine parameters'
# pivots are ≥ 0.03, the two directions of the ball about axes 6/7 sit at 0.8–5·10⁻⁴, a gap
# of ×85–500; simulated, well-excited data have no pivot below 10⁻³ to cut.
GAP = 30.0
GAP_CEILING = 1e-3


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


def _r(A: np.ndarray) -> np.ndarray:
    """The small R factor of a tall matrix (unpivoted Householder QR). Every decomposition
    here works on R: its singular values and pivoted QR equal those of A, and it is fast under
    any BLAS (scipy's pivoted QR of the tall matrix is 5–15× slower with OPENBLAS_CORETYPE)."""
    return np.linalg.qr(A, mode="r")


def _svals(A: np.ndarray) -> np.ndarray:
    """Singular values of a tall matrix through its R factor."""
    if A.shape[1] == 0:
        return np.zeros(0)
    return np.linalg.svd(_r(A), compute_uv=False)


def _combinations(Js_kept: np.ndarray, cols: np.ndarray, kept: list[str], top: int = 3) -> list[str]:
    """For each column of ``cols``, the kept parameters whose combination mimics it: the
    least-squares coefficients from one R factor of ``[kept | cols]``."""
    k = Js_kept.shape[1]
    if k == 0 or cols.shape[1] == 0:
        return [""] * cols.shape[1]
    R = _r(np.hstack([Js_kept, cols]))
    C = solve_triangular(R[:k, :k], R[:k, k:])
    out = []
    for c in C.T:
        order = np.argsort(-np.abs(c))[:top]
        parts = [f"{c[i]:+.3g}·{kept[i]}" for i in order if abs(c[i]) > 1e-3]
        out.append(" ≈ " + " ".join(parts) if parts else "")
    return out


def _ranked(R: np.ndarray) -> tuple[list[int], np.ndarray]:
    """Column order and |pivots| of a pivoted QR of the (small, square) factor ``R``."""
    R2, piv = qr(R, mode="r", pivoting=True)
    d = np.abs(np.diag(R2))
    return list(piv[: len(d)]) + list(piv[len(d):]), np.concatenate([d, np.zeros(len(piv) - len(d))])


def _gap_cut(pivots: np.ndarray, rtol: float, gap: float, ceiling: float) -> float:
    """The effective relative threshold of the gap rule: the largest pivot below ``ceiling``
    that sits a factor ``gap`` or more below the next larger one (every pivot up to it is then
    not identified); ``rtol`` when there is no such gap."""
    d = np.sort(pivots[pivots > rtol])[::-1]
    for hi, lo in zip(d[:-1], d[1:]):
        if lo < ceiling and hi >= gap * lo:
            return float(lo)
    return rtol


def analyse(J: np.ndarray, names: list[str], nuisance: np.ndarray | None = None,
            rtol: float = RTOL, forced_fixed: dict[str, str] | None = None,
            preferred: list[str] | tuple[str, ...] = (), gap: float | None = GAP,
            gap_ceiling: float = GAP_CEILING) -> Identifiability:
    """Rank-revealing analysis of ``J`` (rows × candidate parameters).

    Columns are unit-norm, so a pivot is the fraction of a parameter's effect that no parameter
    ranked before it explains; below ``rtol`` it is not identified. ``preferred`` parameters are
    ranked first: where a preferred and another parameter have the same effect (the tool point
    and the last link's DH parameters; the base pose and joint 1's θ, d), the preferred one is
    estimated and the other fixed at its nominal value — the effect is attributed to the tool /
    the base, which change between setups, not to the robot.

    ``gap``: the near-null rule — a pivot below ``gap_ceiling`` that lies a factor ``gap`` or
    more below the next larger pivot marks, with every smaller one, directions the data do not
    pin (fixed, with the gap as the reason); ``None`` disables it.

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
        Jc = Jc - Jn @ np.linalg.solve(Jn.T @ Jn, Jn.T @ Jc)   # remove the nuisance span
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
        pref = set(preferred or ())
        first = [k for k, j in enumerate(live) if names[cand[j]] in pref]
        rest = [k for k, j in enumerate(live) if names[cand[j]] not in pref]

        def rank(tol):
            # block 1: the preferred parameters ranked among themselves
            order_p, diag_p = _ranked(_r(A[:, first])) if first else ([], np.zeros(0))
            keep_p = [first[i] for i, d in zip(order_p, diag_p) if d > tol]
            # block 2: the others, after removing what the kept preferred ones explain — the R22
            # block of R([kept preferred | others]) is the R factor of that projection
            R = _r(np.hstack([A[:, keep_p], A[:, rest]]))
            order_r, diag_r = _ranked(R[len(keep_p):, len(keep_p):]) if rest else ([], np.zeros(0))
            return [(first[i], d) for i, d in zip(order_p, diag_p)] + [(rest[i], d) for i, d in zip(order_r, diag_r)]

        ranking = rank(rtol)
        cut = _gap_cut(np.array([d for _, d in ranking]), rtol, gap, gap_ceiling) if gap else rtol
        if cut > rtol:
            ranking = rank(cut)
        smallest_kept = min((d for _, d in ranking if d > cut), default=np.nan)
        for k, d in ranking:
            pivots[names[cand[live[k]]]] = float(d)
        kept_idx = sorted(live[k] for k, d in ranking if d > cut)
        kept_names = [names[cand[j]] for j in kept_idx]
        Ak = Js[:, kept_idx]
        dropped = [(live[k], d) for k, d in ranking if d <= cut]
        combos = _combinations(Ak, Js[:, [j for j, _ in dropped]], kept_names)
        for (j, d), combo in zip(dropped, combos):
            if d > rtol:
                fixed[names[cand[j]]] = (f"near-null direction: relative pivot {d:.2g}, a ×{smallest_kept / d:.0f} "
                                         f"gap below the smallest identified one ({smallest_kept:.2g}; rule: below "
                                         f"{gap_ceiling:g} and ×{gap:g}); the data do not pin it"
                                         + (f" ({combo.strip()})" if combo else ""))
            else:
                fixed[names[cand[j]]] = ("not identifiable from these data (linearly dependent on the others"
                                         + combo + ")")
        sv = _svals(A)
    kept = [names[cand[j]] for j in kept_idx]
    # condition number of everything that is estimated (kept + nuisance), scaled
    cols = [Js[:, kept_idx]] + ([Jn] if Jn is not None else [])
    Jall = np.hstack(cols) if sum(c.shape[1] for c in cols) else np.zeros((1, 1))
    s_all = _svals(Jall)
    cond = float(s_all[0] / s_all[-1]) if s_all[-1] > 0 else float("inf")
    order = {nm: i for i, nm in enumerate(names)}
    fixed = dict(sorted(fixed.items(), key=lambda kv: order.get(kv[0], 1e9)))
    return Identifiability(list(names), kept, fixed, len(kept), cond, sv, pivots)
