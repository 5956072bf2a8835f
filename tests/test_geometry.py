"""Geometry core against analytic truth (property-based)."""
import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cobot_calib import geometry as g

finite = st.floats(-1.0, 1.0, allow_nan=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)
unit3 = vec3.filter(lambda v: np.linalg.norm(v) > 0.1).map(lambda v: v / np.linalg.norm(v))
seeds = st.integers(0, 2**32 - 1)


def random_rotation(seed):
    return Rotation.random(random_state=seed).as_matrix()


@given(n=unit3, c=vec3, seed=seeds)
def test_plane_fit_recovers_normal(n, c, seed):
    rng = np.random.default_rng(seed)
    u, w = g.orthonormal_basis(n)
    pts = c + rng.uniform(-1, 1, (30, 1)) * u + rng.uniform(-1, 1, (30, 1)) * w
    plane = g.fit_plane(pts, towards=n)
    assert np.allclose(plane.normal, n, atol=1e-9)
    assert plane.rms < 1e-12
    assert abs(plane.distance(c)) < 1e-9


def test_plane_normal_is_smallest_singular_vector():
    # a long thin cloud: the normal must be the direction of least spread, not the largest
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-1, 1, 200), rng.uniform(-0.3, 0.3, 200), 1e-4 * rng.standard_normal(200)])
    plane = g.fit_plane(pts, towards=[0, 0, 1])
    assert np.allclose(plane.normal, [0, 0, 1], atol=1e-3)
    assert plane.rms == pytest.approx(1e-4, rel=0.2)


@given(seed=seeds, n=unit3)
def test_batched_planes_with_missing_points(seed, n):
    """fit_planes on stacks with unseen (NaN) points: per sample the plane of the seen points
    (the known normal ±, their centroid); fewer than 3 or collinear points show in n_seen / the
    singular values."""
    rng = np.random.default_rng(seed)
    u, w = g.orthonormal_basis(n)
    c = rng.uniform(-1, 1, (6, 3))
    pts = c[:, None] + rng.uniform(-1, 1, (6, 5, 1)) * u + rng.uniform(-1, 1, (6, 5, 1)) * w
    seen = rng.random((6, 5)) > 0.3
    seen[0] = True
    seen[1] = [True, True, False, False, False]
    pts[~seen] = np.nan
    pts[2] = c[2] + np.linspace(-1, 1, 5)[:, None] * u      # collinear
    seen[2] = True
    centroid, normal, sv, n_seen = g.fit_planes(pts)
    assert np.array_equal(n_seen, seen.sum(axis=1))
    ok = (n_seen >= 3) & (sv[:, 1] > 1e-9 * sv[:, 0])
    assert not ok[1] and not ok[2] and ok[0]
    for i in np.flatnonzero(ok):
        assert abs(normal[i] @ n) == pytest.approx(1.0, abs=1e-9)
        np.testing.assert_allclose(centroid[i], pts[i, seen[i]].mean(axis=0), atol=1e-12)
        assert sv[i, 2] < 1e-9


def test_plane_fit_rejects_collinear():
    with pytest.raises(ValueError, match="collinear"):
        g.fit_plane(np.outer(np.linspace(0, 1, 10), [1, 2, 3]))


@settings(max_examples=60, deadline=None)
@given(n=unit3, c=vec3, r=st.floats(0.03, 1.0), start=st.floats(-np.pi, np.pi),
       arc=st.floats(np.radians(30), 2 * np.pi), seed=seeds)
def test_circle_fit_exact_on_noise_free_arcs(n, c, r, start, arc, seed):
    u, w = g.orthonormal_basis(n)
    t = start + np.linspace(0, arc, 50, endpoint=arc < 2 * np.pi - 1e-6)
    pts = c + r * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * w)
    circ = g.fit_circle(pts, towards=n)
    assert np.allclose(circ.centre, c, atol=1e-8)
    assert circ.radius == pytest.approx(r, abs=1e-8)
    assert np.allclose(circ.normal, n, atol=1e-8)
    assert circ.residual_rms < 1e-8
    assert circ.arc_angle == pytest.approx(min(arc, 2 * np.pi), abs=2 * arc / 49 + 1e-9)


def test_circle_fit_with_noise_statistics():
    rng = np.random.default_rng(1)
    n = g.unit(np.array([0.2, -0.4, 1.0]))
    u, w = g.orthonormal_basis(n)
    c, r, sigma = np.array([0.3, 0.1, 0.5]), 0.25, 1e-4
    t = np.linspace(0, np.radians(270), 2000)
    pts = c + r * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * w) + sigma * rng.standard_normal((2000, 3))
    circ = g.fit_circle(pts, towards=n)
    # 3 noise components: residual 3-D distance rms ~ sigma*sqrt(2) (radial + normal)
    assert circ.residual_rms == pytest.approx(sigma * np.sqrt(2), rel=0.1)
    err_c = np.linalg.norm(circ.centre - c)
    assert err_c < 5 * np.linalg.norm(circ.centre_std) + 1e-6
    assert np.degrees(np.arccos(min(1, circ.normal @ n))) < 0.01
    # the covariance is honest: the error is of the order of the reported 1-sigma
    assert 1e-7 < np.linalg.norm(circ.centre_std) < 1e-4


def test_circle_fit_needs_points():
    with pytest.raises(ValueError, match="at least 4"):
        g.fit_circle(np.zeros((3, 3)))


@given(p1=vec3, d1=unit3, p2=vec3, d2=unit3)
def test_closest_points_are_mutually_perpendicular(p1, d1, p2, d2):
    assume(np.linalg.norm(np.cross(d1, d2)) > 1e-3)
    c1, c2, parallel = g.closest_points_of_lines(p1, d1, p2, d2)
    assert not parallel
    v = c2 - c1
    assert abs(v @ d1) < 1e-9 and abs(v @ d2) < 1e-9
    # c1 on line 1, c2 on line 2
    assert np.linalg.norm(np.cross(c1 - p1, d1)) < 1e-9
    assert np.linalg.norm(np.cross(c2 - p2, d2)) < 1e-9
    # nothing closer: perturbing along either line increases the distance
    for s in (-1e-3, 1e-3):
        assert np.linalg.norm(c2 - (c1 + s * d1)) >= np.linalg.norm(v) - 1e-12


def test_parallel_and_intersecting_lines():
    c1, c2, par = g.closest_points_of_lines([0, 0, 0], [0, 0, 1], [1, 0, 5], [0, 0, -1])
    assert par and np.allclose(c1, 0) and np.allclose(c2, [1, 0, 0])
    *_, kind = g.common_normal([0, 0, 0], [0, 0, 1], [1, 0, 5], [0, 0, 1])
    assert kind == "parallel"
    f1, f2, direction, dist, kind = g.common_normal([0, 0, 1], [0, 0, 1], [1, 0, 0.5], [-1, 0, 0])
    assert kind == "intersecting" and dist == 0 and np.allclose(f1, [0, 0, 0.5])
    assert np.allclose(np.abs(direction), [0, 1, 0])
    f1, f2, direction, dist, kind = g.common_normal([0, 0, 0], [0, 0, 1], [0, 2, 3], [1, 0, 0])
    assert kind == "skew" and dist == pytest.approx(2) and np.allclose(direction, [0, 1, 0])


@given(a=unit3, b=unit3)
def test_rotation_aligning(a, b):
    R = g.rotation_aligning(a, b)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert np.allclose(R @ a, b, atol=1e-9)


@pytest.mark.parametrize("eps", [0.0, 1e-12, 1e-8])
def test_rotation_aligning_safe_near_zero_and_pi(eps):
    a = np.array([0.0, 0.0, 1.0])
    for b in (g.unit(np.array([eps, 0, 1.0])), g.unit(np.array([eps, 0, -1.0]))):
        R = g.rotation_aligning(a, b)
        assert np.all(np.isfinite(R))
        assert np.allclose(R @ a, b, atol=1e-9)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)


@given(axis=unit3, angle=st.floats(-np.pi, np.pi))
def test_rodrigues_matches_scipy(axis, angle):
    assert np.allclose(g.rodrigues(axis, angle), Rotation.from_rotvec(axis * angle).as_matrix(), atol=1e-12)


@given(seed=seeds, t=vec3)
def test_rigid_fit_recovers_transform(seed, t):
    R = random_rotation(seed)
    rng = np.random.default_rng(seed)
    src = rng.uniform(-1, 1, (10, 3))
    dst = src @ R.T + t
    T, rms = g.fit_rigid_transform(src, dst)
    assert np.allclose(T[:3, :3], R, atol=1e-9) and np.allclose(T[:3, 3], t, atol=1e-9)
    assert rms < 1e-9
    T2, _, s = g.fit_rigid_transform(src, 1.7 * dst, with_scale=True)
    assert s == pytest.approx(1.7) and np.allclose(T2[:3, :3] / s, R, atol=1e-9)


def test_rigid_fit_never_returns_a_reflection():
    rng = np.random.default_rng(3)
    src = rng.uniform(-1, 1, (8, 3))
    dst = src * np.array([1, 1, -1])  # a mirror image: best proper rotation, det +1
    T, _ = g.fit_rigid_transform(src, dst)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


@given(seed=seeds)
def test_quaternion_round_trip_and_order(seed):
    R = random_rotation(seed)
    q = g.matrix_to_quat(R)
    assert q[3] >= 0 and np.allclose(g.quat_to_matrix(q), R, atol=1e-12)
    th = 0.7
    assert np.allclose(g.quat_to_matrix([0, 0, np.sin(th / 2), np.cos(th / 2)]),
                       g.rodrigues([0, 0, 1], th), atol=1e-12)


@given(seed=seeds, t=vec3)
def test_transform_inverse_and_points(seed, t):
    T = g.make_transform(random_rotation(seed), t)
    assert np.allclose(g.invert_transform(T) @ T, np.eye(4), atol=1e-12)
    p = np.random.default_rng(seed).normal(size=(5, 3))
    assert np.allclose(g.transform_points(g.invert_transform(T), g.transform_points(T, p)), p, atol=1e-12)


@given(seed=seeds)
def test_batched_rigid_fit_matches_the_single_fit(seed):
    rng = np.random.default_rng(seed)
    layout = rng.uniform(-0.1, 0.1, (5, 3))
    R = Rotation.random(6, random_state=seed).as_matrix()
    t = rng.uniform(-1, 1, (6, 3))
    meas = np.einsum("nij,kj->nki", R, layout) + t[:, None] + rng.normal(0, 1e-4, (6, 5, 3))
    seen = rng.random((6, 5)) > 0.2
    seen[0] = True
    seen[1, 2:] = False   # two markers only: not valid
    Rb, tb, valid = g.fit_rigid_transforms(layout, meas, seen)
    assert not valid[1] and valid[0]
    for n in np.flatnonzero(valid):
        T, _ = g.fit_rigid_transform(layout[seen[n]], meas[n, seen[n]])
        assert np.allclose(Rb[n], T[:3, :3], atol=1e-9) and np.allclose(tb[n], T[:3, 3], atol=1e-9)


@given(seed=seeds, k=st.integers(3, 8))
def test_weighted_rigid_fit_equals_repeating_points(seed, k):
    """Integer weights are the same as repeating points (an independent truth for the weights);
    with scale, the Umeyama scale of an exactly scaled copy is recovered."""
    rng = np.random.default_rng(seed)
    src = rng.uniform(-1, 1, (k, 3))
    dst = src @ random_rotation(seed).T + rng.uniform(-1, 1, 3) + rng.normal(0, 0.05, (k, 3))
    w = rng.integers(1, 4, k)
    Tw, rms_w = g.fit_rigid_transform(src, dst, weights=w.astype(float))
    Tr, rms_r = g.fit_rigid_transform(np.repeat(src, w, axis=0), np.repeat(dst, w, axis=0))
    assert np.allclose(Tw, Tr, atol=1e-9) and rms_w == pytest.approx(rms_r, rel=1e-9, abs=1e-12)
    R2 = random_rotation(seed ^ 1)
    Ts, _, s = g.fit_rigid_transform(src, 0.4 * (src @ R2.T) + 2.0, weights=w, with_scale=True)
    assert s == pytest.approx(0.4, rel=1e-9) and np.allclose(Ts[:3, :3], 0.4 * R2, atol=1e-9)


def test_batched_rigid_fit_per_sample_layouts_weights_and_unknown_markers():
    rng = np.random.default_rng(5)
    R = Rotation.random(4, random_state=5).as_matrix()
    t = rng.uniform(-1, 1, (4, 3))
    layouts = rng.uniform(-0.1, 0.1, (4, 6, 3))             # one layout per sample
    meas = np.einsum("nij,nkj->nki", R, layouts) + t[:, None]
    w = rng.uniform(0.2, 2.0, (4, 6))
    w[2, 4:] = 0.0
    layouts[2, 4:] = np.nan                                 # unknown where unweighted: ignored
    meas[2, 4:] = np.nan
    Rb, tb, valid = g.fit_rigid_transforms(layouts, meas, w)
    assert valid.all()
    assert np.allclose(Rb, R, atol=1e-12) and np.allclose(tb, t, atol=1e-12)
    Rb, tb, valid = g.fit_rigid_transforms(layouts[:, :3], meas[:, :3], np.ones((4, 3)) * [1, 1, 0])
    assert not valid.any() and np.allclose(Rb, np.eye(3))   # two markers do not fix a rotation


# --------------------------------------------------------------------------- angles, rotations
angles = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(x=angles)
@example(x=np.pi)
@example(x=-np.pi)
@example(x=np.nextafter(-np.pi, -4.0))          # float mod returns 2π here: the guarded case
@example(x=np.nextafter(np.pi, 4.0))
@example(x=3 * np.pi)
@example(x=-3 * np.pi)
@example(x=0.0)
@example(x=-0.0)
def test_wrap_angle_interval_and_same_angle(x):
    w = float(g.wrap_angle(x))
    assert -np.pi <= w < np.pi
    # the same angle: the difference is a whole number of turns (up to the rounding of x)
    turns = (x - w) / (2 * np.pi)
    assert abs(turns - round(turns)) < 1e-15 * (1 + abs(x))


def test_wrap_angle_values_and_shapes():
    x = np.array([np.pi, -np.pi, 3 * np.pi, 0.5 - 2 * np.pi, 2 * np.pi, -0.25])
    np.testing.assert_allclose(g.wrap_angle(x), [-np.pi, -np.pi, -np.pi, 0.5, 0.0, -0.25], atol=1e-15)
    assert g.wrap_angle(x.reshape(2, 3)).shape == (2, 3)
    assert np.ndim(g.wrap_angle(1.0)) == 0
    # the formula the three old copies used returns +π just below −π; wrap_angle does not
    xb = np.nextafter(-np.pi, -4.0)
    assert (xb + np.pi) % (2 * np.pi) - np.pi == np.pi and g.wrap_angle(xb) == -np.pi


def test_wrap_angle_in_the_geometric_angle_residuals():
    """Caller: the tangential residuals r·wrap(φ − q − φ̄) of a joint-axis fit. A point half a
    turn off gives |residual| = r·π whichever end of the interval wrap picks; the others 0."""
    from cobot_calib.identify.geometric import _orient
    n = g.unit(np.array([0.1, -0.2, 1.0]))
    u, w = g.orthonormal_basis(n)
    q = np.linspace(0.0, 2.0, 41)
    phi = q.copy()
    phi[20] += np.pi                                        # that point sits opposite
    c, r = np.array([0.1, 0.2, 0.3]), 0.2
    p = c + r * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * w)
    circle = g.fit_circle(np.delete(p, 20, axis=0), towards=n)
    _, tangential = _orient(circle, p, q)
    z = np.mean(np.exp(1j * (phi - q)))                     # the mean the residuals are taken about
    expected = r * np.angle(np.exp(1j * (phi - q - np.angle(z))))
    np.testing.assert_allclose(np.abs(tangential), np.abs(expected), atol=1e-9)
    assert abs(tangential[20]) == pytest.approx(r * (np.pi - abs(np.angle(z))), abs=1e-9)


def explicit_zyx(a, b, c):
    """Rz(α) Ry(β) Rx(γ) as a product of elementary rotations written out here."""
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    Rz = np.array([[ca, -sa, 0], [sa, ca, 0], [0, 0, 1.0]])
    Ry = np.array([[cb, 0, sb], [0, 1.0, 0], [-sb, 0, cb]])
    Rx = np.array([[1.0, 0, 0], [0, cc, -sc], [0, sc, cc]])
    return Rz @ Ry @ Rx


@settings(max_examples=100, deadline=None)
@given(a=st.floats(-np.pi, np.pi), b=st.floats(-1.5, 1.5), c=st.floats(-np.pi, np.pi))
def test_zyx_euler_against_the_explicit_product_and_eqs_4_8_to_4_10(a, b, c):
    R = explicit_zyx(a, b, c)
    assert np.allclose(g.rotation_zyx([a, b, c]), R, atol=1e-14)
    e = g.euler_zyx(R)
    # [4.8–4.10]: α = atan2(n21, n11), β = asin(−n31), γ = atan2(n32, n33)
    thesis = [np.arctan2(R[1, 0], R[0, 0]), np.arcsin(-R[2, 0]), np.arctan2(R[2, 1], R[2, 2])]
    assert np.abs(g.wrap_angle(e - thesis)).max() < 1e-12       # ±π may come out as ∓π
    assert np.abs(g.wrap_angle(e - [a, b, c])).max() < 1e-9      # the same angles (mod 2π)


def test_zyx_euler_stacks_gimbal_lock_and_nan():
    ang = np.array([[0.3, -0.2, 1.1], [-2.0, 0.7, 0.4]])
    R = g.rotation_zyx(ang[None])                          # (1, 2, 3, 3)
    assert R.shape == (1, 2, 3, 3)
    np.testing.assert_allclose(g.euler_zyx(R)[0], ang, atol=1e-12)
    lock = explicit_zyx(0.5, np.pi / 2, 0.2)                # only α − γ is defined
    e = g.euler_zyx(lock)
    assert e[2] == 0.0 and np.allclose(g.rotation_zyx(e), lock, atol=1e-12)
    assert np.isnan(g.euler_zyx(np.full((3, 3), np.nan))).all()


@settings(max_examples=100, deadline=None)
@given(axis=unit3, angle=st.one_of(st.floats(0.0, np.pi - 1e-6), st.floats(1e-14, 1e-6)), seed=seeds)
def test_rotation_log_and_angle_of_rodrigues(axis, angle, seed):
    R = g.rodrigues(axis, angle)
    w = g.rotation_log(R)
    np.testing.assert_allclose(w, angle * axis, atol=5e-15 + 1e-9 * (angle > 3.0))
    assert g.rotation_angle(R) == pytest.approx(angle, abs=5e-15)
    stack = np.stack([R, np.full((3, 3), np.nan), random_rotation(seed)])
    ang = g.rotation_angle(stack)
    assert ang.shape == (3,) and np.isnan(ang[1]) and 0 <= ang[2] <= np.pi


@given(axis=unit3, seed=seeds)
def test_rotate_about_axis_is_the_rotation_matrix_applied(axis, seed):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(4, 5, 3))
    ang = rng.uniform(-7, 7, (4, 5))
    out = g.rotate_about_axis(v, axis, ang)
    ref = np.einsum("nkij,nkj->nki", Rotation.from_rotvec(ang.reshape(-1, 1) * axis).as_matrix().reshape(4, 5, 3, 3), v)
    np.testing.assert_allclose(out, ref, atol=1e-12)
    np.testing.assert_allclose(g.rotate_about_axis(v[0, 0], axis, 0.3), g.rodrigues(axis, 0.3) @ v[0, 0], atol=1e-14)
