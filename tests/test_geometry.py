"""Geometry core against analytic truth (property-based)."""
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipeline import geometry as g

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
