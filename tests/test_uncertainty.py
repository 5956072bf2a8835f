"""Workspace uncertainty of an identified model (cobot_calib.identify.uncertainty) against
independent truths: rigid motions, Monte Carlo over parameters and over noise draws."""
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cobot_calib.geometry import make_transform
from cobot_calib.identify import uncertainty as U
from cobot_calib.identify.least_squares import Measurements, identify
from cobot_calib.kinematics import tool_points
from cobot_calib.kinematics.fk import tool_points_swarm
from cobot_calib.io.models import load_model
from strategies import robot_models
from synthetic import perturbed

NOMINAL = load_model("panda").with_tool_points([[0.0, 0.0, 0.15]])


def rigid_motions(p, t, w):
    """δp = t + ω × p of points ``p`` (M, 3), written out here (independent of the module)."""
    return (t + np.cross(w, p)).ravel()


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 40), shape=st.sampled_from(["general", "collinear"]))
@example(seed=248, n=3, shape="general")     # failed once: a random vector that was 91 % rigid
@example(seed=0, n=1, shape="general")
@example(seed=1, n=2, shape="general")
@example(seed=2, n=7, shape="collinear")
def test_rigid_motion_basis_spans_exactly_the_small_rigid_motions(seed, n, shape):
    """The basis spans every rigid motion of the points and nothing else, for every draw.

    Not-rigid is tested without chance: a rigid motion keeps every distance to first order,
    (p_i − p_j)·(δ_i − δ_j) = 0, so what the projection leaves of any displacement δ must be at
    least |(p_i − p_j)·(δ_i − δ_j)| / (√2 ‖p_i − p_j‖) for every pair (the earlier version asked
    a random δ to be ≥ 10 % non-rigid, which fails for ~0.4 % of the draws with n = 3, where only
    3 of the 9 dimensions are not rigid)."""
    rng = np.random.default_rng(seed)
    if shape == "collinear":
        p = rng.uniform(-1, 1, 3) + rng.uniform(-1, 1, (n, 1)) * rng.uniform(-1, 1, 3)
    else:
        p = rng.uniform(-1, 1, (n, 3))
    Q = U.rigid_motion_basis(p)
    rank = np.linalg.matrix_rank(np.column_stack([rigid_motions(p, t, w) for t, w in np.eye(6).reshape(6, 2, 3)]))
    assert Q.shape == (3 * n, rank)                                # 6, or 5 on a line, 3 for one point
    assert np.allclose(Q.T @ Q, np.eye(rank), atol=1e-10)
    t, w = rng.normal(size=3), rng.normal(size=3)
    dp = rigid_motions(p, t, w)
    assert np.linalg.norm(dp - Q @ (Q.T @ dp)) <= 1e-9 * np.linalg.norm(dp)
    other = rng.normal(size=3 * n)
    left = other - Q @ (Q.T @ other)
    o = other.reshape(n, 3)
    i, j = np.triu_indices(n, 1)
    if len(i):
        dist = np.linalg.norm(p[i] - p[j], axis=1)
        stretch = np.abs(np.einsum("ij,ij->i", p[i] - p[j], o[i] - o[j])) / (np.sqrt(2) * dist)
        assert np.linalg.norm(left) >= stretch.max() * (1 - 1e-9) - 1e-12
    # what is left is not rigid: no rigid motion of the points is in it
    for t_, w_ in np.eye(6).reshape(6, 2, 3):
        assert abs(rigid_motions(p, t_, w_) @ left) < 1e-9 * (1 + np.linalg.norm(p))


@settings(max_examples=15, deadline=None)
@given(model=robot_models(max_joints=6, max_tool_points=2), seed=st.integers(0, 2**31 - 1))
def test_prediction_sigma_matches_monte_carlo_over_parameters(model, seed):
    """Linear propagation against the spread of FK over parameter draws from the covariance."""
    rng = np.random.default_rng(seed)
    names = [nm for nm in model.parameter_names() if not nm.startswith("base_")]
    idx = [model.parameter_names().index(nm) for nm in names]
    A = rng.normal(size=(len(names), len(names)))
    cov = (A @ A.T + np.eye(len(names))) * 1e-10            # ~10 µm / 10 µrad scale: linear regime
    q = model.random_configurations(50, rng=seed)
    x0 = model.parameter_vector()
    draws = rng.multivariate_normal(np.zeros(len(names)), cov, 2000)
    p0 = tool_points(model, q).reshape(-1, 3)
    X = np.tile(x0, (len(draws), 1))
    X[:, idx] += draws
    P = tool_points_swarm(model, q, X).reshape(len(draws), -1, 3)   # FK of every draw at once
    mc = np.sqrt(np.mean(np.sum((P - p0) ** 2, axis=-1)))
    assert U.prediction_sigma(model, names, cov, q) == pytest.approx(mc, rel=0.1)


def test_expected_improvement():
    assert U.expected_improvement(0.0, 1e-3) == float("inf")
    assert U.expected_improvement(1e-3, 1e-3) == 0.0                 # all of the correction is noise
    assert U.expected_improvement(1e-4, np.hypot(5e-4, 1e-4)) == pytest.approx(5.0)


def test_correction_rms_rigid_and_non_rigid():
    q = U.evaluation_configurations(NOMINAL)
    assert U.correction_rms(NOMINAL, NOMINAL, q) == 0.0
    T = make_transform(Rotation.from_rotvec([0.01, -0.02, 0.03]).as_matrix(), [0.002, 0.0, -0.001])
    moved = NOMINAL.replace(T_world_base=T @ NOMINAL.T_world_base)
    assert U.correction_rms(NOMINAL, moved, q, rigid_free=True) < 1e-12
    assert U.correction_rms(NOMINAL, moved, q) > 1e-3
    truth = perturbed(NOMINAL, seed=3)
    e = np.linalg.norm(tool_points(truth, q) - tool_points(NOMINAL, q), axis=1)
    assert U.correction_rms(NOMINAL, truth, q) == pytest.approx(np.sqrt(np.mean(e ** 2)))


def test_identify_reports_its_workspace_sigma_truthfully():
    """Over noise draws on fixed configurations, the RMS workspace error of the identified
    models equals the workspace 1σ that identify() reports (mocap, independent noise)."""
    truth = perturbed(NOMINAL, seed=11)
    q = NOMINAL.random_configurations(300, rng=12)
    qv = U.evaluation_configurations(NOMINAL)
    rng = np.random.default_rng(13)
    sigma, errs, reported = 3e-4, [], []
    for _ in range(30):
        pts = tool_points(truth, q)[:, None] + rng.normal(0, sigma, (300, 1, 3))
        r = identify(NOMINAL, Measurements(q, points=pts), point_sigma=sigma)
        errs.append(np.mean(np.sum((tool_points(r.model, qv) - tool_points(truth, qv)) ** 2, axis=1)))
        reported.append(r.workspace_sigma)
    assert np.sqrt(np.mean(errs)) == pytest.approx(np.mean(reported), rel=0.2)
    assert U.expected_improvement(r.workspace_sigma, r.workspace_correction) > 20
    assert r.trusted and not any(w.startswith("doubtful") for w in r.warnings)


def test_weak_data_are_flagged():
    """Few samples in a small neighbourhood with noise: the correction is not significant, and
    the warning says so (and the model is not better than the nominal here)."""
    truth = perturbed(NOMINAL, seed=31)
    rng = np.random.default_rng(4)
    q = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8]) + rng.normal(0, 0.15, (60, 7))
    pts = tool_points(truth, q)[:, None] + rng.normal(0, 3e-4, (60, 1, 3))
    r = identify(NOMINAL, Measurements(q, points=pts), point_sigma=3e-4)
    assert U.expected_improvement(r.workspace_sigma, r.workspace_correction) < 1
    assert any(w.startswith("untrusted: expected improvement over the start model") for w in r.warnings)
    assert not r.trusted
    qv = U.evaluation_configurations(NOMINAL)
    err = lambda m: np.sqrt(np.mean(np.sum((tool_points(m, qv) - tool_points(truth, qv)) ** 2, axis=1)))
    assert err(r.model) > 0.5 * err(NOMINAL)


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), centred=st.booleans())
def test_point_sigmas_match_monte_carlo_with_compliance_and_sockets(seed, centred):
    """Per configuration, the propagated 1σ of a compliant model's predictions (DH parameters
    and joint compliances together) against the spread of the predictions themselves over
    parameter draws — each draw's points taken about their socket's mean when ``groups`` says
    so (what the spread about a socket's predicted centre can see)."""
    from cobot_calib.identify.validation import predicted_points
    from cobot_calib.kinematics.gravity import Inertials, with_compliance
    rng = np.random.default_rng(seed)
    inert = Inertials(rng.uniform(0.5, 4.0, 7), rng.uniform(-0.1, 0.1, (7, 3)))
    base = with_compliance(NOMINAL, np.array([0, 2e-4, 1e-4, 3e-4, 0, 5e-4, 0]), inert)
    names = ["a2", "d3", "theta4", "alpha5", "tool1_z", "c2", "c4", "c6"]
    A = rng.normal(size=(len(names), len(names)))
    scale = np.array([1e-5] * 5 + [2e-6] * 3)                # m | rad; compliances rad/N·m (as large an effect)
    cov = (A @ A.T + np.eye(len(names))) / len(names) * np.outer(scale, scale)
    q = NOMINAL.random_configurations(40, rng=seed)
    groups = np.repeat([0, 1], 20) if centred else None
    sig = U.point_sigmas(base, names, cov, q, groups=groups)[:, 0]
    x0 = base.parameter_vector()
    idx = [base.parameter_names().index(nm) for nm in names[:5]]
    P = []
    for d in rng.multivariate_normal(np.zeros(len(names)), cov, 400):
        x = x0.copy()
        x[idx] += d[:5]
        c = base.compliance.copy()
        c[[1, 3, 5]] += d[5:]
        p = predicted_points(base.with_parameter_vector(x).replace(compliance=c), q)[:, 0]
        if centred:
            p = p - np.vstack([p[groups == g].mean(axis=0) for g in groups])
        P.append(p)
    P = np.array(P)
    mc = np.sqrt(np.mean(np.sum((P - P.mean(axis=0)) ** 2, axis=-1), axis=0))     # (N,)
    assert np.sqrt(np.mean(sig ** 2)) == pytest.approx(np.sqrt(np.mean(mc ** 2)), rel=0.1)
    assert np.corrcoef(sig, mc)[0, 1] > 0.9                  # per configuration, not only on average


def test_closed_chain_models_predict_their_held_out_spread():
    """Over noise draws on two training sockets, each identified closed-chain model's own 1σ on
    a held-out socket (``api.prediction_sigmas`` → :func:`point_sigmas`, socket centre removed) equals the RMS spread its
    predictions there actually have about their centre (the true points all coincide, so that
    spread is the model's error alone)."""
    from synthetic import socket_configurations
    from cobot_calib import api
    from cobot_calib.identify.validation import closed_chain_errors
    truth = perturbed(NOMINAL, seed=21)
    centres = np.array([[0.45, -0.1, 0.3], [0.45, 0.15, 0.3]])
    q = np.vstack([socket_configurations(truth, c, 60, seed=k) for k, c in enumerate(centres)])
    socket = np.repeat([0, 1], 60)
    held = socket_configurations(truth, np.array([0.3, 0.35, 0.45]), 80, seed=7)
    rng = np.random.default_rng(8)
    sigma, spread, predicted = 2e-4, [], []
    D = float(np.linalg.norm(centres[0] - centres[1]))
    for _ in range(12):
        qn = q + rng.normal(0, sigma / 0.8, q.shape)          # joint noise: ~0.2 mm at the ball
        r = identify(NOMINAL, Measurements(qn, socket=socket, distances=((0, 1, D),)))
        predicted.append(np.mean(api.prediction_sigmas(r, held, socket=np.zeros(len(held), int)) ** 2))
        spread.append(np.mean(closed_chain_errors(r.model, held, np.zeros(len(held), int)) ** 2))
    assert np.sqrt(np.mean(spread)) == pytest.approx(np.sqrt(np.mean(predicted)), rel=0.25)
