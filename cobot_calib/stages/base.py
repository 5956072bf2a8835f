"""Robot base frame per mocap sample (issue 4, deliverable 4; METHOD.md §2, eq. 3.1–3.8).

Pure functions, vectorised over samples; world = the Z-up mocap world the readers return.
Frame names follow DESIGN.md §3: ``T_base_world`` maps world points to base coordinates
(``^0T_W``), ``T_world_base`` is its inverse (the base pose in the world).

- :func:`base_frames` — the stage: :func:`plate_frames`, then (defaults) a rigid refit of
  every sample with the learned layout and a 4 Hz zero-phase low-pass over time.
- :func:`plate_frames` — F0 from the plate markers [3.1–3.3] for every sample: a batched SVD
  plane fit of M1, M2, M5, M6 (normal z0 turned to the ``up`` side), y0 along M3→M4
  re-orthogonalised against z0, x0 = y0 × z0, origin = projection of (M3 + M4)/2 onto P0
  plus ``b``·x0. Missing markers: with 3 of the 4 plane markers the plane goes through the
  three; without M3/M4 or with fewer than 3 plane markers the sample has no plate frame. With
  ``fallback="rigid"`` (default) such samples — and only those — are solved by a rigid fit
  of the base-frame marker layout (learned from the complete samples) to the markers that are
  seen (≥ 3); with ``fallback="none"`` they stay NaN. Every case is counted.
- :func:`rigid_frames` — F0 from a batched Kabsch fit of a marker layout given in F0 (all
  seen markers weigh in, so it is less noisy than [3.1–3.3] per sample); with a layout
  learned by :func:`learn_layout` it is the same frame as :func:`plate_frames`.
- :func:`apply_correction` — the joint-1 correction [3.4–3.5]: compose a given
  ``T_base'_base`` (from :func:`cobot_calib.identify.geometric.base_correction`).
- :func:`auxiliary_base_in_body` / :func:`auxiliary_frames` — the fallback [3.6–3.8] from
  the base rigid body F_A and the joint-1/2 axes; :func:`learn_body_in_base` — ``T_A_base``
  from the samples whose plate frame is complete instead of from the axes. :func:`base_frames`
  uses the auxiliary frame (``body=``) for every sample where not all of M1–M6 are seen.
- :func:`to_base` — points mapped with their own sample's transform [3.2];
  :func:`tool_orientations` — the tool body's orientation likewise (``R_base_world ·
  R_world_tool``), :func:`average_orientations` — its mean per static window.
- :func:`smooth_frames` — optional zero-phase low-pass of the frames over time (the sway is
  slow next to the 240 Hz marker noise).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from cobot_calib.geometry import (closest_points_of_lines, fit_planes, fit_rigid_transforms, invert_transform, make_transform,
                               quat_to_matrix, rodrigues, rotation_angle, rotation_log, transform_points, unit)
from cobot_calib.stages.clean import lowpass

__all__ = ["PLANE_MARKERS", "HOLE_MARKERS", "BASE_MARKERS", "BaseFrames", "base_frames", "plate_frames",
           "rigid_frames", "learn_layout", "apply_correction", "auxiliary_base_in_body",
           "auxiliary_frames", "learn_body_in_base", "body_poses", "to_base", "smooth_frames", "frame_errors",
           "tool_orientations", "average_orientations"]

PLANE_MARKERS = ("M1", "M2", "M5", "M6")
HOLE_MARKERS = ("M3", "M4")
BASE_MARKERS = ("M1", "M2", "M3", "M4", "M5", "M6")
Z_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class BaseFrames:
    """Base frames of a take: ``T_base_world`` ``(N, 4, 4)`` (NaN where undefined), the
    ``method`` per sample of the plate step (``plate``, ``plate3`` = plane through three
    markers, ``rigid`` = rigid-layout fallback, ``none``; ``auxiliary`` = the base rigid body
    [3.6] where not all six markers were seen), ``plane_rms`` (m, plate samples),
    ``counts`` of the methods (plus ``refined``/``smoothed`` sample counts from
    :func:`base_frames`) and the learned marker ``layout`` in the base frame."""

    T_base_world: np.ndarray
    method: np.ndarray
    plane_rms: np.ndarray
    counts: dict[str, int] = field(default_factory=dict)
    layout: np.ndarray | None = None       # (6, 3) M1..M6 in the base frame, when learned

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.T_base_world).all(axis=(1, 2))

    @property
    def T_world_base(self) -> np.ndarray:
        return _invert(self.T_base_world)


def _invert(T: np.ndarray) -> np.ndarray:
    """:func:`invert_transform` that keeps undefined (non-finite) frames entirely NaN."""
    out = invert_transform(T)
    out[~np.isfinite(T).all(axis=(-2, -1))] = np.nan
    return out


def _stack(markers: Mapping[str, np.ndarray], names) -> np.ndarray:
    missing = [n for n in names if n not in markers]
    if missing:
        raise ValueError(f"base markers {missing} not given (need {', '.join(names)})")
    return np.stack([np.asarray(markers[n], float) for n in names], axis=1)


def _plate(plane: np.ndarray, holes: np.ndarray, b: float, up: np.ndarray):
    """[3.1–3.3] on stacks: ``plane`` ``(N, 4, 3)`` (NaN rows = missing), ``holes``
    ``(N, 2, 3)``. Returns ``T_world_base`` ``(N, 4, 4)``, plane rms, number of plane markers."""
    centroid, z0, s, n_seen = fit_planes(plane)                # batched SVD planes [2.6–2.12]
    z0 = np.where((z0 @ up)[:, None] < 0, -z0, z0)             # away from the floor
    y = holes[:, 1] - holes[:, 0]                              # M3 → M4
    y0 = y - np.einsum("nj,nj->n", y, z0)[:, None] * z0
    with np.errstate(invalid="ignore", divide="ignore"):
        y0 = y0 / np.linalg.norm(y0, axis=1, keepdims=True)
    x0 = np.cross(y0, z0)
    mid = 0.5 * (holes[:, 0] + holes[:, 1])
    p0 = mid - np.einsum("nj,nj->n", mid - centroid, z0)[:, None] * z0 + b * x0
    T = make_transform(np.stack([x0, y0, z0], axis=2), p0)
    ok = (n_seen >= 3) & np.isfinite(holes).all(axis=(1, 2)) & (s[:, 1] > 1e-9)
    T[~ok] = np.nan
    rms = np.where(n_seen >= 4, s[:, 2] / 2.0, 0.0)
    rms[~ok] = np.nan
    return T, rms, n_seen


def learn_layout(T_base_world: np.ndarray, markers: np.ndarray) -> np.ndarray:
    """``(k, 3)`` marker layout in the base frame: per marker, the median over the samples
    with a frame of ``T_base_world · p_world`` (``markers`` ``(N, k, 3)``)."""
    p = to_base(T_base_world, markers)
    ok = np.isfinite(p).all(axis=2)
    return np.array([np.median(p[ok[:, i], i], axis=0) if ok[:, i].any() else np.full(3, np.nan)
                     for i in range(p.shape[1])])                    # loop over markers


def rigid_frames(layout_base: np.ndarray, markers: np.ndarray) -> np.ndarray:
    """``T_base_world`` ``(N, 4, 4)`` per sample from a batched rigid (Kabsch) fit of the marker
    layout in the base frame ``(k, 3)`` to the world markers ``(N, k, 3)`` (NaN = unseen; a
    sample needs ≥ 3 non-collinear seen markers, else NaN)."""
    layout_base = np.asarray(layout_base, float)
    markers = np.asarray(markers, float)
    known = np.isfinite(layout_base).all(axis=1)
    seen = np.isfinite(markers).all(axis=2) & known[None]
    R, t, valid = fit_rigid_transforms(np.where(known[:, None], layout_base, 0.0), markers, seen)  # batched Kabsch
    T_world_base = make_transform(R, t)
    T_world_base[~valid] = np.nan
    return _invert(T_world_base)


def plate_frames(markers: Mapping[str, np.ndarray], b: float = 0.0, up: np.ndarray = Z_UP,
                 fallback: str = "rigid") -> BaseFrames:
    """Base frame F0 per sample from the plate markers [3.1–3.3] (module docstring).

    ``markers``: ``M1`` … ``M6`` → ``(N, 3)`` world positions (m, NaN = missing); ``b``: the
    base-origin offset from the holes' midpoint along x0 (m); ``up``: the world's up vector
    (z0 points to its side); ``fallback``: ``"rigid"`` or ``"none"`` for samples without a
    plate frame. ``T_base_world = [x0 y0 z0 p0; 0 1]^{-1}`` [3.2].
    """
    if fallback not in ("rigid", "none"):
        raise ValueError(f"fallback must be 'rigid' or 'none', got {fallback!r}")
    plane = _stack(markers, PLANE_MARKERS)
    holes = _stack(markers, HOLE_MARKERS)
    T_wb, rms, n_seen = _plate(plane, holes, float(b), unit(np.asarray(up, float)))
    ok = np.isfinite(T_wb).all(axis=(1, 2))
    T = _invert(T_wb)
    method = np.where(ok, np.where(n_seen >= 4, "plate", "plate3"), "none").astype(object)
    allm = _stack(markers, BASE_MARKERS)
    full = ok & np.isfinite(allm).all(axis=(1, 2))
    layout = learn_layout(T[full], allm[full]) if full.any() else None
    if fallback == "rigid" and (~ok).any() and layout is not None:
        Tr = rigid_frames(layout, allm[~ok])
        got = np.isfinite(Tr).all(axis=(1, 2))
        idx = np.flatnonzero(~ok)[got]
        T[idx] = Tr[got]
        method[idx] = "rigid"
    counts = {m: int((method == m).sum()) for m in ("plate", "plate3", "rigid", "none")}
    return BaseFrames(T, method.astype(str), rms, counts, layout)


def base_frames(markers: Mapping[str, np.ndarray], b: float = 0.0, up: np.ndarray = Z_UP, *,
                rate: float | None = None, refine: str = "rigid", smooth_hz: float | None = 4.0,
                fallback: str = "rigid", body: np.ndarray | None = None,
                body_in_base: np.ndarray | None = None) -> BaseFrames:
    """The base stage's frames: :func:`plate_frames` [3.1–3.3], then optionally

    - ``refine="rigid"`` (default): every sample re-solved by :func:`rigid_frames` with the
      layout learned from the complete plate samples (same frame definition; all seen markers
      average the noise — about half the per-sample error of [3.1–3.3]); ``"none"`` keeps
      the per-sample plate frames;
    - ``smooth_hz`` (default 4 Hz, needs ``rate``): :func:`smooth_frames`, a zero-phase
      low-pass over time — the platform sways slowly (suspension resonance of a few Hz), the
      marker noise is white up to the frame rate. ``None`` switches it off.

    - ``body`` ``(N, 4, 4)``: ``T_world_A``, the pose of the base rigid body F_A per sample
      (Motive's solve of the plate markers, :func:`body_poses`; NaN = untracked): every
      sample where not all of M1–M6 are seen gets the auxiliary frame [3.6]
      ``^0T_W = (^AT_0)^{-1} · ^AT_W`` instead (``method`` ``auxiliary``, counted), with
      ``^AT_0`` = ``body_in_base`` (e.g. from the joint axes, :func:`auxiliary_base_in_body`
      [3.7–3.8]) or learned from the complete samples (:func:`learn_body_in_base`).
      Samples the body does not track keep the marker frame.

    On the simulated sessions (0.1 mm marker noise, 240 Hz) refine + 4 Hz gives ≈ 0.012 mm /
    0.003° RMS (≤ 0.04 mm / 0.01° on every sample) against ≈ 0.12 mm / 0.03° RMS for
    [3.1–3.3] alone (``benchmarks/base_frames.py``).
    """
    if refine not in ("rigid", "none"):
        raise ValueError(f"refine must be 'rigid' or 'none', got {refine!r}")
    frames = plate_frames(markers, b, up, fallback)
    T = frames.T_base_world
    counts = dict(frames.counts)
    method = frames.method
    allm = _stack(markers, BASE_MARKERS)
    if refine == "rigid" and frames.layout is not None:
        Tr = rigid_frames(frames.layout, allm)
        got = np.isfinite(Tr).all(axis=(1, 2))
        T = np.where(got[:, None, None], Tr, T)
        counts["refined"] = int(got.sum())
    if body is not None:
        body = np.asarray(body, float)
        if body.shape != T.shape:
            raise ValueError(f"base_frames: body poses {body.shape} do not match the {len(T)} samples")
        full = np.isfinite(allm).all(axis=(1, 2)) & np.isfinite(T).all(axis=(1, 2))
        T_A_base = learn_body_in_base(T[full], body[full]) if body_in_base is None else np.asarray(body_in_base, float)
        aux = ~full & np.isfinite(body).all(axis=(1, 2))
        if aux.any() and np.isfinite(T_A_base).all():
            T = T.copy()
            T[aux] = auxiliary_frames(body[aux], T_A_base)
            method = np.where(aux, "auxiliary", method)
        counts["auxiliary"] = int((method == "auxiliary").sum())
    if smooth_hz:
        if rate is None:
            raise ValueError("base_frames: smooth_hz needs the frame rate")
        T = smooth_frames(T, rate, smooth_hz)
        counts["smoothed"] = int(np.isfinite(T).all(axis=(1, 2)).sum())
    return BaseFrames(T, method, frames.plane_rms, counts, frames.layout)


# --------------------------------------------------------------------------- [3.4–3.5]
def apply_correction(T_base_world: np.ndarray, T_corr_base: np.ndarray) -> np.ndarray:
    """Joint-1 axis correction [3.4–3.5]: ``T_base'_world = T_base'_base @ T_base_world``.

    ``T_corr_base`` = ``T_base'_base`` (4×4): maps F0 coordinates to the corrected frame F0'
    (z along the measured joint-1 axis a1, origin where a1 crosses P0), as returned by
    :func:`cobot_calib.identify.geometric.base_correction`. Eq. 3.4 writes the same
    composition as ``^0T'_W = [^0R'_0 ^0p'_0; 0 1]^{-1} · ^0T_W`` with
    ``[^0R'_0 ^0p'_0; 0 1] = T_base_base'`` = the inverse of ``T_corr_base``. The correction
    is constant (the plate and the robot are one body), so it applies to every sample.
    """
    return np.asarray(T_corr_base, float) @ np.asarray(T_base_world, float)


# --------------------------------------------------------------------------- [3.6–3.8]
def auxiliary_base_in_body(a1_point: np.ndarray, a1_dir: np.ndarray, a2_point: np.ndarray,
                           a2_dir: np.ndarray, d1: float, theta1: float = 0.0, q1: float = 0.0,
                           alpha1: float = -np.pi / 2) -> np.ndarray:
    """``T_A_base`` (= ``[^AR_0 ^Ap_0; 0 1]``): the robot base frame in the base rigid body's
    frame F_A from the joint-1 and joint-2 axes expressed in F_A [3.6–3.8].

    ``c1`` is the point of axis 1 closest to axis 2 (:func:`closest_points_of_lines`), and
    ``^Ap_0 = c1 − d1 · a1`` (``d1`` the nominal DH offset of joint 1). The common normal of a1
    and a2 is frame 1's x axis, ``x1 = sign(−sin α1) · (a2 × a1)/‖·‖`` (= ``a2 × a1`` for the
    Panda's α1 = −π/2, as in [3.8]); x0 is x1 turned back about a1 by the joint-1 angle
    ``theta1 + q1`` (nominal offset plus the reading at which a2 was measured):
    ``^AR_0 = [x0, a1 × x0, a1]`` — for ``theta1 + q1 = 0`` and a1 ⟂ a2 exactly
    ``[a2 × a1, a1 × (a2 × a1), a1]``. Standard-DH semantics (frame 0 = the base, joint 1 about
    z0).
    """
    a1 = unit(a1_dir)
    c1, _, parallel = closest_points_of_lines(a1_point, a1, a2_point, a2_dir)
    if parallel:
        raise ValueError("auxiliary frame: the joint-1 and joint-2 axes are parallel")
    if abs(np.sin(alpha1)) < 1e-6:
        raise ValueError("auxiliary frame: alpha1 = 0, joints 1 and 2 share a direction")
    x1 = np.sign(-np.sin(alpha1)) * unit(np.cross(unit(a2_dir), a1))
    x0 = rodrigues(a1, -(theta1 + q1)) @ x1
    x0 = unit(x0 - (x0 @ a1) * a1)
    R = np.column_stack([x0, np.cross(a1, x0), a1])
    return make_transform(R, np.asarray(c1, float) - d1 * a1)


def auxiliary_frames(T_world_A: np.ndarray, T_A_base: np.ndarray) -> np.ndarray:
    """``T_base_world`` ``(N, 4, 4)`` per sample from the base rigid body's pose ``T_world_A``
    ``(N, 4, 4)`` (Motive's solve of the plate markers; NaN = untracked) and ``T_A_base`` from
    :func:`auxiliary_base_in_body`: ``^0T_W = [^AR_0 ^Ap_0; 0 1]^{-1} · ^AT_W`` [3.6]."""
    T = invert_transform(np.asarray(T_A_base, float)) @ _invert(np.asarray(T_world_A, float))
    T[~np.isfinite(T).all(axis=(1, 2))] = np.nan
    return T


def learn_body_in_base(T_base_world: np.ndarray, T_world_A: np.ndarray) -> np.ndarray:
    """``T_A_base`` (= ``[^AR_0 ^Ap_0; 0 1]`` of [3.6]) learned from samples that have both a
    marker base frame ``T_base_world`` and a body pose ``T_world_A`` (each ``(N, 4, 4)``): per
    sample ``(T_base_world · T_world_A)^{-1}``, averaged — the rotations by their chordal mean
    (:meth:`scipy.spatial.transform.Rotation.mean`), the translations by the median. The
    plate and the body are one rigid object, so this is a constant; it replaces the joint-axis
    construction [3.7–3.8] when the take has complete plate samples. All NaN when no sample
    has both."""
    E = np.asarray(T_base_world, float) @ np.asarray(T_world_A, float)
    E = E[np.isfinite(E).all(axis=(1, 2))]
    if not len(E):
        return np.full((4, 4), np.nan)
    inv = invert_transform(E)
    return make_transform(Rotation.from_matrix(inv[:, :3, :3]).mean().as_matrix(), np.median(inv[:, :3, 3], axis=0))


def tool_orientations(T_base_world: np.ndarray, quat_world_tool: np.ndarray) -> np.ndarray:
    """``(N, 4)`` quaternions (x, y, z, w) of the tool rigid body in the robot base per sample,
    ``R_base_tool = R_base_world · R_world_tool`` — the orientation counterpart of
    :func:`to_base` (each sample with its own base frame, [3.2]); NaN where either is
    undefined."""
    T = np.asarray(T_base_world, float)
    qw = np.asarray(quat_world_tool, float)
    out = np.full((len(T), 4), np.nan)
    ok = np.isfinite(T[:, :3, :3]).all(axis=(1, 2)) & np.isfinite(qw).all(axis=1) & (np.linalg.norm(qw, axis=1) > 0)
    if ok.any():
        out[ok] = Rotation.from_matrix(T[ok, :3, :3] @ quat_to_matrix(qw[ok])).as_quat()
    return out


def average_orientations(t: np.ndarray, windows, quat_xyzw: np.ndarray, trim: float = 0.1
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Mean orientation per static window: ``(W, 4)`` quaternions (x, y, z, w) — the chordal
    L2 mean of the window's rotations (:meth:`scipy.spatial.transform.Rotation.mean`, the
    rotation closest to the arithmetic mean of the matrices; sign-free, unlike averaging
    quaternion components) — and ``(W,)`` the RMS angle (rad) of the samples from it. The
    samples are those :func:`cobot_calib.stages.clean.average_windows` averages (``trim`` s left
    out at both ends, else the middle sample); NaN rows are left out, a window without any
    orientation is NaN."""
    t = np.asarray(t, float)
    quat = np.asarray(quat_xyzw, float)
    mean = np.full((len(windows), 4), np.nan)
    spread = np.full(len(windows), np.nan)
    for k, w in enumerate(windows):                 # loop over windows (tens), not samples
        seg_t = t[w.start_index:w.end_index]
        use = (seg_t >= seg_t[0] + trim) & (seg_t <= seg_t[-1] - trim)
        if not use.any():
            use = np.zeros(len(seg_t), bool)
            use[len(seg_t) // 2] = True
        seg = quat[w.start_index:w.end_index][use]
        seg = seg[np.isfinite(seg).all(axis=1) & (np.linalg.norm(np.nan_to_num(seg), axis=1) > 0)]
        if not len(seg):
            continue
        rots = Rotation.from_quat(seg)
        m = rots.mean()
        mean[k] = m.as_quat()
        spread[k] = np.sqrt(np.mean((rots * m.inv()).magnitude() ** 2))
    return mean, spread


def body_poses(quat_xyzw: np.ndarray, position: np.ndarray) -> np.ndarray:
    """``(N, 4, 4)`` ``T_world_body`` from a Motive rigid body (quaternions x, y, z, w and
    positions, NaN rows = untracked → NaN transforms)."""
    quat_xyzw = np.asarray(quat_xyzw, float)
    position = np.asarray(position, float)
    ok = np.isfinite(quat_xyzw).all(axis=1) & np.isfinite(position).all(axis=1)
    T = np.full((len(position), 4, 4), np.nan)
    if ok.any():
        T[ok] = make_transform(quat_to_matrix(quat_xyzw[ok]), position[ok])
    return T


# --------------------------------------------------------------------------- mapping, smoothing
def to_base(T_base_world: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    """Points in the base frame, each with its own sample's transform [3.2]:
    ``p_world`` ``(N, 3)`` or ``(N, k, 3)`` and ``T_base_world`` ``(N, 4, 4)``."""
    T = np.asarray(T_base_world, float)
    p = np.asarray(p_world, float)
    return transform_points(T[:, None] if p.ndim == 3 else T, p)


def smooth_frames(T_base_world: np.ndarray, rate: float, cutoff_hz: float, order: int = 2) -> np.ndarray:
    """Zero-phase low-pass of frames over time: translations and rotation vectors relative
    to the first valid rotation (the base turns by far less than π in a take) are filtered by
    :func:`cobot_calib.stages.clean.lowpass` (Butterworth, filtfilt, each run of valid samples
    on its own) and turned back into transforms. NaN frames stay NaN."""
    T = np.array(T_base_world, dtype=float)
    ok = np.isfinite(T).all(axis=(1, 2))
    if not ok.any():
        return T
    R_ref = T[np.flatnonzero(ok)[0], :3, :3]
    x = np.full((len(T), 6), np.nan)
    x[ok, :3] = rotation_log(T[ok, :3, :3] @ R_ref.T)
    x[ok, 3:] = T[ok, :3, 3]
    x = lowpass(x, rate, cutoff_hz, order)
    T[ok] = make_transform(Rotation.from_rotvec(x[ok, :3]).as_matrix() @ R_ref, x[ok, 3:])
    return T


def frame_errors(T_est_base_world: np.ndarray, T_true_world_base: np.ndarray,
                 point: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample error of estimated base frames against true ones: position error (m) of the
    base origin (or of ``point``, base coordinates) and rotation angle (rad) of
    ``T_base_world_est · T_world_base_true`` (identity when exact; :func:`rotation_angle`, NaN
    for undefined frames)."""
    E = np.asarray(T_est_base_world, float) @ np.asarray(T_true_world_base, float)
    p = np.zeros(3) if point is None else np.asarray(point, float)
    dp = np.linalg.norm(transform_points(E, p) - p, axis=-1)
    return dp, rotation_angle(E[..., :3, :3])
