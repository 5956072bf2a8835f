"""Compare with published H matrices that store the axes as rows (METHOD.md §7; the thesis).

The thesis writes ``H_{B}^{G}`` [3.14] with the axes X, Y, Z of {G} as the *rows* of the 3×3
block (so the block is Rᵀ, not R) and with a wrong normalisation: its rows need not be unit
vectors (eq 3.14 divides by the wrong length). The origin O of {G} in {B} stays in the last
column. Ours, ``T_B_G = [X Y Z O; 0 0 0 1]``, holds the axes as unit *columns*
(:func:`cobot_calib.apps.dualbase.frames.frame_from_points`). :func:`from_row_axes` turns a
published matrix into ours: transpose the block, normalise each axis, and check that what is
left is a right-handed orthonormal frame (rounded published digits leave a small skew, which
is projected away and reported). :func:`to_row_axes` is the inverse (to write a matrix the
published way). Pure numpy, metres inside; published translations are usually in millimetres
(``unit``). :func:`published_relative` and :func:`as_published_relative` handle the
robot-to-robot matrix H_{B2}^{B1} [3.12] computed from such matrices, which is not ours.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cobot_calib.apps.dualbase.frames import relative_transform, repeatability
from cobot_calib.apps.dualbase.multilateration import MM
from cobot_calib.geometry import make_transform


@dataclass(frozen=True)
class PublishedFrame:
    """A published row-axes matrix in our convention.

    ``T``: the transform (m), axes as unit columns; ``row_norms`` (3,): the lengths of the
    published axis rows X, Y, Z (1 where the normalisation was right); ``skew``: the largest
    deviation of an angle between two published axes from 90° (rad); ``origin``: where the
    origin was read, ``"column"`` (the last column) or ``"row"`` (the fourth row, a fully
    transposed matrix)."""

    T: np.ndarray
    row_norms: np.ndarray
    skew: float
    origin: str


def from_row_axes(H: np.ndarray, unit: float = MM, origin: str = "auto",
                  max_skew: float = np.deg2rad(1.0)) -> PublishedFrame:
    """Our ``T_B_G`` from a published matrix whose 3×3 block holds the axes as rows.

    ``H``: (3, 4) or (4, 4); its translation in ``unit`` metres (default mm). ``origin``:
    ``"column"`` (O in the last column, as in the thesis), ``"row"`` (O in the fourth row: the
    whole matrix transposed, a row-vector convention) or ``"auto"`` (``"row"`` when the last
    column of a 4×4 matrix is (0, 0, 0, 1) and its fourth row is not, else ``"column"``).
    The axes are the rows divided by their lengths; the block is then transposed and projected
    on the nearest rotation (SVD). Raises ``ValueError`` for a zero row, for axes more than
    ``max_skew`` (rad) from perpendicular (not a normalisation error: a different
    construction), or a left-handed frame.
    """
    H = np.asarray(H, dtype=float)
    if H.shape not in ((3, 4), (4, 4)) or not np.isfinite(H).all():
        raise ValueError(f"from_row_axes: expected a finite (3, 4) or (4, 4) matrix, got "
                         f"shape {H.shape}")
    if origin == "auto":
        row_form = (H.shape == (4, 4) and np.allclose(H[:3, 3], 0.0)
                    and not np.allclose(H[3, :3], 0.0))
        origin = "row" if row_form else "column"
    if origin not in ("column", "row"):
        raise ValueError(f"from_row_axes: origin must be 'auto', 'column' or 'row', got {origin!r}")
    if origin == "row" and H.shape != (4, 4):
        raise ValueError("from_row_axes: origin='row' needs a (4, 4) matrix")
    o = (H[:3, 3] if origin == "column" else H[3, :3]) * unit
    rows = H[:3, :3]
    norms = np.linalg.norm(rows, axis=1)
    if (norms == 0).any():
        raise ValueError(f"from_row_axes: axis row {int(np.argmin(norms)) + 1} is zero")
    axes = rows / norms[:, None]
    cosines = np.abs([axes[0] @ axes[1], axes[1] @ axes[2], axes[0] @ axes[2]])
    skew = float(np.arcsin(min(cosines.max(), 1.0)))
    if skew > max_skew:
        raise ValueError(f"from_row_axes: the published axes are {np.degrees(skew):.3g}° from "
                         f"perpendicular (more than {np.degrees(max_skew):.3g}°): not three "
                         "axes of a frame with a wrong length")
    if np.linalg.det(axes) < 0:
        raise ValueError("from_row_axes: the published axes form a left-handed frame")
    u, _, vt = np.linalg.svd(axes.T)
    return PublishedFrame(make_transform(u @ vt, o), norms, skew, origin)


def to_row_axes(T: np.ndarray, row_norms=(1.0, 1.0, 1.0), unit: float = MM) -> np.ndarray:
    """The published form of our ``T`` (4, 4): the axes as rows, each scaled by ``row_norms``,
    the origin in the last column in ``unit`` metres (the inverse of :func:`from_row_axes`
    with ``origin="column"``)."""
    T = np.asarray(T, dtype=float)
    H = np.eye(4)
    H[:3, :3] = np.asarray(row_norms, dtype=float)[:, None] * T[:3, :3].T
    H[:3, 3] = T[:3, 3] / unit
    return H


def compare_published(T: np.ndarray, H_published: np.ndarray, unit: float = MM,
                      origin: str = "auto") -> tuple[float, float]:
    """Δ_p (m) and Δ_a (rad) [4.7–4.12] between our ``T`` and a published row-axes matrix
    (converted by :func:`from_row_axes`)."""
    return repeatability(np.asarray(T, dtype=float), from_row_axes(H_published, unit, origin).T)


def published_relative(H_B2_G: np.ndarray, H_B1_G: np.ndarray, unit: float = MM) -> np.ndarray:
    """Our ``T_B2_B1`` [3.12] (m) from the two published row-axes matrices H_{B2}^G and
    H_{B1}^G: each converted by :func:`from_row_axes`, then ``T_B2_G · (T_B1_G)⁻¹``."""
    return relative_transform(from_row_axes(H_B2_G, unit).T, from_row_axes(H_B1_G, unit).T)


def as_published_relative(T_B2_G: np.ndarray, T_B1_G: np.ndarray,
                          row_norms=(1.0, 1.0, 1.0), unit: float = MM) -> np.ndarray:
    """What [3.12] gives on row-axes matrices: ``H_{B2}^G · (H_{B1}^G)⁻¹`` with both in the
    published form (:func:`to_row_axes`), in ``unit`` (mm). Compare a published H_{B2}^{B1}
    with this, not with ``T_B2_B1``: its rotation block is ``S R_2ᵀ R_1 S⁻¹`` (S =
    diag(row_norms)) instead of ``R_2 R_1ᵀ``, and its translation ``O_2 − S R_2ᵀ R_1 S⁻¹ O_1``.
    For bases facing each other (``T_B2_B1`` a half-turn about z by π + ε) it reads as a
    half-turn by π − ε, and its translation is off by about 2 ε ‖O_1‖ (docs/dualbase.md)."""
    H2 = to_row_axes(T_B2_G, row_norms, unit)
    H1 = to_row_axes(T_B1_G, row_norms, unit)
    return H2 @ np.linalg.inv(H1)
