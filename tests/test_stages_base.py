"""Base frames per sample (cobot_calib.stages.base, METHOD.md §2 eq. 3.1–3.8): exact on
noise-free markers, per-sample sway, the joint-1 correction and the auxiliary frame."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cobot_calib.geometry import invert_transform, make_transform, matrix_to_quat, transform_points
from cobot_calib.identify.geometric import base_correction
from cobot_calib.kinematics import joint_axes
from cobot_calib.io.models import load_model
from cobot_calib.stages.base import (BASE_MARKERS, apply_correction, auxiliary_base_in_body, auxiliary_frames,
                                  base_frames, body_poses, frame_errors, learn_layout, plate_frames,
                                  rigid_frames, smooth_frames, to_base)

B = 0.10
# M1..M6 in the base frame (the simulator's plate): M3, M4 at (−b, ∓0.15, 0)
LAYOUT = np.array([[0.26, 0.21, 0.0], [0.24, -0.19, 0.0], [-B, -0.15, 0.0], [-B, 0.15, 0.0],
                   [-0.31, -0.23, 0.0], [-0.28, 0.25, 0.0]])


def assert_identity(T, atol=1e-12):
    np.testing.assert_allclose(T, np.broadcast_to(np.eye(4), np.shape(T)), atol=atol)


def pose(rotvec, t):
    return make_transform(Rotation.from_rotvec(rotvec).as_matrix(), np.asarray(t, float))


def markers_of(T_world_base, layout=LAYOUT):
    """World marker positions M1..M6 for base poses ``(N, 4, 4)``."""
    p = transform_points(T_world_base[:, None], layout[None])
    return {m: p[:, i] for i, m in enumerate(BASE_MARKERS)}


def swaying(n=2400, amp_deg=0.05, rate=240.0):
    """A base on a tilted floor, yawed, swaying ±amp about a pivot 0.4 m below the origin."""
    t = np.arange(n) / rate
    phi = np.deg2rad(amp_deg) * np.column_stack([np.sin(2 * np.pi * 1.3 * t), np.cos(2 * np.pi * 0.7 * t), 0 * t])
    R = Rotation.from_rotvec(phi).as_matrix()
    pivot = np.array([0.0, 0.0, -0.4])
    sway = make_transform(R, pivot - R @ pivot)
    return t, pose([0.003, -0.002, 0.6], [1.6, -0.9, 0.42]) @ sway


# --------------------------------------------------------------------------- [3.1–3.3]
@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_noise_free_markers_give_the_exact_frame(seed):
    rng = np.random.default_rng(seed)
    rv = np.concatenate([rng.uniform(-0.3, 0.3, 2), rng.uniform(-np.pi, np.pi, 1)])   # tilt < 90°
    T_wb = pose(rv, rng.uniform(-3, 3, 3))[None]
    for frames in (plate_frames(markers_of(T_wb), b=B), base_frames(markers_of(T_wb), b=B, smooth_hz=None)):
        assert_identity(frames.T_base_world @ T_wb)
    fr = plate_frames(markers_of(T_wb), b=B)
    assert fr.counts["plate"] == 1 and fr.plane_rms[0] < 1e-12
    assert fr.T_world_base[0, 2, 2] > 0                     # z0 away from the floor (up = +z)


def test_z0_points_up_whatever_the_marker_order():
    """The SVD normal's sign is arbitrary; z0 is turned to the ``up`` side — also for a base
    mounted upside down (then z0 follows ``up``, not the plate's nominal normal)."""
    T_wb = pose([0.02, 0.01, 2.0], [0, 0, 1])[None]
    m = markers_of(T_wb)
    m_perm = {**m, "M1": m["M6"], "M6": m["M1"], "M2": m["M5"], "M5": m["M2"]}   # plane markers reordered
    for mk in (m, m_perm):
        z0 = plate_frames(mk, b=B).T_world_base[0, :3, 2]
        assert z0 @ [0, 0, 1] > 0.99
    down = plate_frames(m, b=B, up=[0, 0, -1]).T_world_base[0]
    assert down[:3, 2] @ [0, 0, 1] < -0.99
    np.testing.assert_allclose(np.linalg.det(down[:3, :3]), 1.0, atol=1e-12)   # still right-handed


def test_b_offset_applied_along_x0():
    T_wb = pose([0.01, -0.02, 0.8], [1.0, 2.0, 0.5])[None]
    m = markers_of(T_wb)
    T0 = plate_frames(m, b=0.0).T_world_base[0]
    T1 = plate_frames(m, b=0.037).T_world_base[0]
    np.testing.assert_allclose(T1[:3, 3] - T0[:3, 3], 0.037 * T0[:3, 0], atol=1e-13)
    np.testing.assert_allclose(T1[:3, :3], T0[:3, :3], atol=1e-14)
    np.testing.assert_allclose(T0[:3, 3], T_wb[0, :3, 3] - B * T_wb[0, :3, 0], atol=1e-12)   # hole midpoint


def test_swaying_base_recovered_sample_by_sample():
    _, T_wb = swaying()
    fr = base_frames(markers_of(T_wb), b=B, smooth_hz=None)
    dp, da = frame_errors(fr.T_base_world, T_wb)
    assert dp.max() < 1e-12 and da.max() < 1e-12
    # the sway itself is far above that: 0.05° about a pivot 0.4 m down ≈ 0.35 mm at the origin
    dp_static, da_static = frame_errors(np.broadcast_to(fr.T_base_world[0], T_wb.shape), T_wb)
    assert dp_static.max() > 3e-4 and np.degrees(da_static.max()) > 0.05


def test_tool_points_mapped_with_their_own_sample():
    t, T_wb = swaying()
    p_base = np.column_stack([0.5 + 0.1 * np.sin(t), 0.2 * np.cos(t), 0.6 + 0 * t])   # true tool path
    p_world = transform_points(T_wb, p_base)
    fr = base_frames(markers_of(T_wb), b=B, smooth_hz=None)
    np.testing.assert_allclose(to_base(fr.T_base_world, p_world), p_base, atol=1e-12)
    # (N, k, 3): several points per sample
    pk = np.stack([p_world, p_world + 0.01], axis=1)
    np.testing.assert_allclose(to_base(fr.T_base_world, pk)[:, 0], p_base, atol=1e-12)
    # one mean transform for the whole take is wrong by more than the sway
    T_mean = fr.T_base_world[len(t) // 2]
    err = np.linalg.norm(transform_points(T_mean, p_world) - p_base, axis=1)
    assert err.max() > 5e-4


def test_missing_markers_fallbacks_counted():
    _, T_wb = swaying(n=100)
    m = markers_of(T_wb)
    m = {k: v.copy() for k, v in m.items()}
    m["M5"][10:20] = np.nan          # 3 plane markers left → plane through them
    m["M3"][30:40] = np.nan          # a hole marker gone → rigid layout fallback
    m["M4"][50:55] = np.nan
    for k in ("M1", "M2", "M3", "M4"):
        m[k][60:62] = np.nan         # two markers left → no frame
    fr = plate_frames(m, b=B)
    assert fr.counts == {"plate": 100 - 10 - 15 - 2, "plate3": 10, "rigid": 15, "none": 2}
    assert (fr.method[30:40] == "rigid").all() and (fr.method[60:62] == "none").all()
    ok = fr.valid
    assert ok.sum() == 98 and not ok[60:62].any()
    dp, da = frame_errors(fr.T_base_world[ok], T_wb[ok])
    assert dp.max() < 1e-12 and da.max() < 1e-12
    no_fb = plate_frames(m, b=B, fallback="none")
    assert no_fb.counts["none"] == 17 and np.isnan(no_fb.T_base_world[30:40]).all()
    np.testing.assert_allclose(fr.layout, LAYOUT, atol=1e-12)
    with pytest.raises(ValueError, match="not given"):
        plate_frames({k: v for k, v in m.items() if k != "M6"})


def test_rigid_refit_halves_the_noise():
    rng = np.random.default_rng(0)
    _, T_wb = swaying(n=4800)
    m = {k: v + rng.normal(0, 1e-4, v.shape) for k, v in markers_of(T_wb).items()}
    rms = {}
    for label, kw in {"plate": dict(refine="none", smooth_hz=None), "rigid": dict(smooth_hz=None),
                      "rigid+4Hz": dict(rate=240.0)}.items():
        dp, da = frame_errors(base_frames(m, b=B, **kw).T_base_world, T_wb)
        rms[label] = (np.sqrt(np.mean(dp ** 2)), np.degrees(np.sqrt(np.mean(da ** 2))))
    assert rms["rigid"][0] < 0.75 * rms["plate"][0] and rms["rigid"][1] < 0.75 * rms["plate"][1]
    assert rms["rigid+4Hz"][0] < 0.02e-3 and rms["rigid+4Hz"][1] < 0.005    # target 0.05 mm / 0.01°
    with pytest.raises(ValueError, match="frame rate"):
        base_frames(m, b=B, smooth_hz=4.0)


def test_smooth_frames_keeps_slow_sway_and_nan():
    t, T_wb = swaying(n=2400, amp_deg=0.05)               # 0.7 and 1.3 Hz
    T = invert_transform(T_wb)
    T[1000:1005] = np.nan
    S = smooth_frames(T, 240.0, 8.0)
    assert np.isnan(S[1000:1005]).all()
    dp, da = frame_errors(S, T_wb)
    sway = frame_errors(np.broadcast_to(T[0], T.shape), T_wb)[0].max()      # ≈ 0.8 mm
    edge = np.zeros(len(t), bool)
    edge[:60], edge[-60:], edge[940:1065] = True, True, True                # ¼ s at run ends
    assert np.nanmax(dp[~edge]) < 1e-3 * sway and np.degrees(np.nanmax(da[~edge])) < 1e-4
    assert np.nanmax(dp) < 0.05 * sway                          # a sloped end passes (odd padding)


# --------------------------------------------------------------------------- [3.4–3.5]
def test_joint1_correction_composition():
    """The plate frame F0 is tilted by 0.05° against the true base F0' and its origin is off
    by 0.3 mm; the measured joint-1 axis (the true z in F0 coordinates) gives T_base'_base
    (base_correction), and the composition yields the true frame for every sample."""
    _, T_wb_true = swaying(n=50)
    T_base0_base = pose(np.deg2rad([0.05, -0.03, 0.0]), [3e-4, -2e-4, 0.0])     # F0' in F0
    T_w_plate = T_wb_true @ invert_transform(T_base0_base)                     # plate frame F0
    fr = plate_frames(markers_of(T_w_plate), b=B)
    assert_identity(fr.T_base_world @ T_w_plate)
    a1_point, a1_dir = T_base0_base[:3, 3], T_base0_base[:3, 2]                # joint-1 axis in F0
    T_corr = base_correction(a1_point, a1_dir)
    T_c = apply_correction(fr.T_base_world, T_corr)
    # z of the corrected frame is a1, its origin on a1 in the plate plane
    T_w_c = invert_transform(T_c)
    np.testing.assert_allclose(T_w_c[:, :3, 2], T_w_plate[:, :3, :3] @ a1_dir, atol=1e-12)
    np.testing.assert_allclose(T_w_c[:, :3, 3], transform_points(T_w_plate, a1_point), atol=1e-12)
    # the axis went through the plate plane at the true origin: the correction restores F0' up
    # to a rotation about z (eq. 3.5 fixes the tilt, not the yaw about a1)
    E = T_c @ T_wb_true
    np.testing.assert_allclose(E[:, :3, 3], 0.0, atol=1e-12)
    np.testing.assert_allclose(E[:, :3, 2], [[0, 0, 1]] * 50, atol=1e-12)
    # composition order matters: the other order is not the corrected frame
    assert np.abs(fr.T_base_world @ T_corr @ T_wb_true - E).max() > 1e-6


# --------------------------------------------------------------------------- [3.6–3.8]
@pytest.mark.parametrize("q1", [0.0, 0.7])
def test_auxiliary_frame_reproduces_the_plate_frame(q1):
    panda = load_model("panda")
    _, T_wb = swaying(n=40)
    T_base_A = pose([0.3, -0.2, 1.1], [0.05, -0.02, 0.01])     # Motive's base body on the plate
    q = np.array([q1, 0.3, 0.0, -1.5, 0.0, 1.2, 0.0])
    pts, dirs = joint_axes(panda.replace(T_world_base=np.eye(4)), q)       # axes in the base frame
    T_A_base = invert_transform(T_base_A)
    a1p, a2p = transform_points(T_A_base, pts[0, :2])
    a1d, a2d = T_A_base[:3, :3] @ dirs[0, 0], T_A_base[:3, :3] @ dirs[0, 1]
    est = auxiliary_base_in_body(a1p, a1d, a2p, a2d, d1=panda.d[0], theta1=panda.theta[0], q1=q1,
                                 alpha1=panda.alpha[0])
    np.testing.assert_allclose(est, T_A_base, atol=1e-12)
    T_w_A = T_wb @ T_base_A
    quat, pos = matrix_to_quat(T_w_A[:, :3, :3]), T_w_A[:, :3, 3]      # what Motive exports
    aux = auxiliary_frames(body_poses(quat, pos), est)
    plate = plate_frames(markers_of(T_wb), b=B).T_base_world
    np.testing.assert_allclose(aux, plate, atol=1e-12)


def test_auxiliary_frame_rejects_parallel_axes_and_untracked_body():
    with pytest.raises(ValueError, match="parallel"):
        auxiliary_base_in_body([0, 0, 0], [0, 0, 1], [1, 0, 0], [0, 0, 1], d1=0.333)
    T = body_poses(np.array([[0, 0, 0, 1.0], [np.nan] * 4]), np.array([[0, 0, 0], [np.nan] * 3]))
    assert np.isfinite(T[0]).all() and np.isnan(T[1]).all()


def test_learn_layout_and_rigid_frames():
    _, T_wb = swaying(n=30)
    allm = np.stack([markers_of(T_wb)[k] for k in BASE_MARKERS], axis=1)
    lay = learn_layout(invert_transform(T_wb), allm)
    np.testing.assert_allclose(lay, LAYOUT, atol=1e-12)
    allm[5, :4] = np.nan                                   # two markers left: no rigid fit
    T = rigid_frames(lay, allm)
    assert np.isnan(T[5]).all()
    assert_identity(T[:5] @ T_wb[:5])
