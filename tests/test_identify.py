"""Optimisation identification against simulated ground truth (METHOD.md §5)."""
import numpy as np
import pytest

from cobot_calib.geometry import fit_rigid_transform, make_transform, transform_points
from cobot_calib.identify.identifiability import analyse
from cobot_calib.identify.least_squares import Measurements, fit_nominal_mean, identify
from cobot_calib.identify.pso import identify_pso
from cobot_calib.identify.sampling import spread_samples
from cobot_calib.identify.validation import closed_chain_errors, error_stats, joint_coverage, mocap_errors, repetition_stats
from cobot_calib.kinematics import tool_points
from cobot_calib.io.models import load_model
from scipy.spatial.transform import Rotation
from synthetic import perturbed, socket_configurations, weak_mocap

NOMINAL = load_model("panda").with_tool_points([[0.0, 0.0, 0.15]])
SOCKETS = np.array([[0.5, 0.0, 0.3], [0.5, 0.3, 0.3], [0.4, -0.3, 0.5]])


def workspace_error(model, true, n=3000, align=False):
    q = NOMINAL.random_configurations(n, rng=99)
    a, b = tool_points(model, q), tool_points(true, q)
    if align:
        T, _ = fit_rigid_transform(a, b)
        a = transform_points(T, a)
    return np.linalg.norm(a - b, axis=1)


@pytest.fixture(scope="module")
def truth():
    return perturbed(NOMINAL, seed=7)


@pytest.fixture(scope="module")
def sphere_data(truth):
    qs = [socket_configurations(truth, c, 250, seed=s) for s, c in enumerate(SOCKETS)]
    return np.vstack(qs), np.repeat(np.arange(3), 250)


def distances():
    return tuple((a, b, float(np.linalg.norm(SOCKETS[a] - SOCKETS[b]))) for a, b in [(0, 1), (1, 2), (0, 2)])


# ------------------------------------------------------------------ mocap
def test_mocap_noise_free_is_exact(truth):
    q = NOMINAL.random_configurations(500, rng=1)
    res = identify(NOMINAL, Measurements(q, points=tool_points(truth, q)[:, None]))
    assert res.trusted and res.rms < 1e-6
    assert workspace_error(res.model, truth).max() < 1e-6
    assert workspace_error(NOMINAL, truth).mean() > 1e-4  # the start really was wrong


def test_mocap_noise_matches_reported_uncertainty(truth):
    rng = np.random.default_rng(2)
    q = NOMINAL.random_configurations(2000, rng=3)
    sigma = 3e-4
    pts = tool_points(truth, q)[:, None] + rng.normal(0, sigma, (2000, 1, 3))
    res = identify(NOMINAL, Measurements(q, points=pts), point_sigma=sigma)
    assert res.rms == pytest.approx(sigma * np.sqrt(3), rel=0.05)
    e = workspace_error(res.model, truth)
    assert e.mean() < 0.1e-3  # averaged over 2000 samples the model is far better than one point
    # every identified parameter within 5 sigma of the truth (in the nominal's representation
    # only the kept ones are comparable; here each kept one is tested)
    xt = dict(zip(truth.parameter_names(), truth.parameter_vector()))
    xr = dict(zip(res.model.parameter_names(), res.model.parameter_vector()))
    z = [abs(xr[nm] - xt[nm]) / res.std[nm] for nm in res.free if res.std[nm]]
    # fixed parameters' errors leak into the kept ones, so compare the FK instead of each z;
    # still, the reported sigmas must be of the right order of magnitude
    assert np.median(z) < 50
    assert all(res.std[nm] is None for nm in res.identifiability.fixed)


def test_mocap_in_world_frame_identifies_base(truth):
    T = make_transform(Rotation.from_euler("xyz", [0.02, -0.01, 1.2]).as_matrix(), [2.0, -1.0, 0.4])
    true_w = truth.replace(T_world_base=T)
    q = NOMINAL.random_configurations(800, rng=4)
    start = NOMINAL.replace(T_world_base=make_transform(Rotation.from_euler("z", 1.19).as_matrix(), [1.99, -1.0, 0.4]))
    res = identify(start, Measurements(q, points=tool_points(true_w, q)[:, None]), identify_base=True)
    assert res.rms < 1e-6
    assert np.abs(tool_points(res.model, q) - tool_points(true_w, q)).max() < 1e-6
    assert "base_tx" in res.free


def test_several_tool_points_and_missing_values(truth):
    t4 = truth.with_tool_points([[0.05, 0, 0.1], [-0.05, 0, 0.1], [0, 0.06, 0.12], [0, -0.04, 0.14]])
    start = NOMINAL.with_tool_points([[0.05, 0, 0.1], [-0.05, 0, 0.1], [0, 0.06, 0.12], [0, -0.04, 0.14]])
    q = NOMINAL.random_configurations(400, rng=5)
    pts = tool_points(t4, q)
    pts[::7, 2] = np.nan   # occluded markers
    res = identify(start, Measurements(q, points=pts))
    assert res.rms < 1e-6 and np.isnan(res.residuals[::7, 2]).all()
    assert np.nanmax(mocap_errors(res.model, q, pts)) < 1e-6


def test_robust_loss_resists_outliers(truth):
    rng = np.random.default_rng(6)
    q = NOMINAL.random_configurations(600, rng=6)
    pts = tool_points(truth, q)[:, None] + rng.normal(0, 1e-4, (600, 1, 3))
    pts[:12, 0] += 0.01  # 2 % gross errors of 1 cm
    plain = identify(NOMINAL, Measurements(q, points=pts))
    robust = identify(NOMINAL, Measurements(q, points=pts), loss="soft_l1", f_scale=3e-4)
    assert workspace_error(robust.model, truth).mean() < 0.3 * workspace_error(plain.model, truth).mean()


def test_diverged_or_wrong_start_is_flagged(truth):
    q = NOMINAL.random_configurations(300, rng=8)
    far = tool_points(truth, q)[:, None] + np.array([0.0, 0.0, 0.2]) * (q[:, :1, None] > 0)  # inconsistent data
    res = identify(NOMINAL, Measurements(q, points=far))
    assert not res.trusted and any("implausible" in w for w in res.warnings)


# ------------------------------------------------------------------ closed chain
def test_closed_chain_with_distances_is_exact(truth, sphere_data):
    q, sock = sphere_data
    res = identify(NOMINAL, Measurements(q, socket=sock, socket_names=("P1", "P2", "P3"), distances=distances()))
    assert res.trusted and res.rms < 1e-6
    assert workspace_error(res.model, truth, align=True).max() < 1e-6
    # sockets are estimated in the (unobservable) base of the start model: distances exact
    for a, b, D in distances():
        assert np.linalg.norm(res.sockets[a] - res.sockets[b]) == pytest.approx(D, abs=1e-8)
    assert all("closed chain" in res.identifiability.fixed[f"base_{k}"] for k in ("tx", "ty", "tz", "rx", "ry", "rz"))
    assert "socket centres" in res.identifiability.fixed["d1"]


def test_closed_chain_without_distance_pins_the_scale(truth, sphere_data):
    q, sock = sphere_data
    res = identify(NOMINAL, Measurements(q[sock == 0], socket=sock[sock == 0]))
    pinned = [nm for nm, why in res.identifiability.fixed.items() if "scale" in why]
    assert pinned == ["d5"]  # the largest nominal length
    assert res.rms < 1e-6
    # with d5 pinned at its nominal, the model equals the truth up to a uniform scale
    scale = truth.d[4] / NOMINAL.d[4]
    shrunk = truth.replace(a=truth.a / scale, d=truth.d / scale, tool_points=truth.tool_points / scale)
    assert workspace_error(res.model, shrunk, align=True).max() < 1e-6
    assert workspace_error(res.model, truth, align=True).max() > 1e-5  # the scale really is lost


def test_nominal_mean_baseline_is_biased_and_pso_is_not(truth, sphere_data):
    q, sock = sphere_data
    meas = Measurements(q, socket=sock, socket_names=("P1", "P2", "P3"), distances=distances())
    base = fit_nominal_mean(NOMINAL, meas)
    assert base.method == "closed_chain_nominal_mean"
    small = meas.subset(spread_samples(q, 240, groups=sock))
    pso = identify_pso(NOMINAL, small, iterations=150, seed=1)
    pso_again = identify_pso(NOMINAL, small, iterations=150, seed=1)
    assert np.array_equal(pso.model.parameter_vector(), pso_again.model.parameter_vector())
    e_pso = workspace_error(pso.model, truth, align=True).mean()
    e_base = workspace_error(base.model, truth, align=True).mean()
    e_nom = workspace_error(NOMINAL, truth, align=True).mean()
    assert e_pso < 0.5 * e_nom and e_pso < e_base
    assert closed_chain_errors(pso.model, small.q, small.socket).mean() < closed_chain_errors(NOMINAL, small.q, small.socket).mean()


# ------------------------------------------------------------------ identifiability
def test_identifiability_reports_rank_zero_columns_and_dependencies():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(50, 3))
    J = np.column_stack([A, A[:, 0] + 2 * A[:, 1], np.zeros(50)])
    ident = analyse(J, ["p", "q", "r", "s", "t"])
    assert ident.rank == 3
    assert "zero Jacobian" in ident.fixed["t"]
    dependent = [nm for nm, why in ident.fixed.items() if "linearly dependent" in why]
    assert len(dependent) == 1 and dependent[0] in ("p", "q", "s")
    assert np.isfinite(ident.condition_number) and ident.condition_number >= 1


# ------------------------------------------------------------------ helpers
def test_spread_samples_cover_better_than_random():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(5000, 7)) ** 3  # clustered data with a few far samples
    idx = spread_samples(q, 100)
    assert len(np.unique(idx)) == 100 and np.all(np.diff(idx) > 0)
    rnd = rng.choice(5000, 100, replace=False)
    span = lambda s: np.ptp(q[s], axis=0).sum()
    assert span(idx) > 1.5 * span(rnd)
    g = np.repeat([0, 1], [4000, 1000])
    idx_g = spread_samples(q, 100, groups=g)
    assert np.count_nonzero(g[idx_g] == 1) == 20


def test_statistics():
    s = error_stats(np.array([1.0, 2.0, 3.0, np.nan]))
    assert s == {"mean": 2.0, "std": 1.0, "max": 3.0, "rms": pytest.approx(np.sqrt(14 / 3)), "n": 3}
    r = repetition_stats([{"mean": 1.0, "max": 4.0}, {"mean": 3.0, "max": 6.0}])
    assert r["mean_of_mean"] == 2.0 and r["max_of_max"] == 6.0 and r["std_of_max"] == pytest.approx(np.sqrt(2))
    frac, hist = joint_coverage(np.array([[0.1], [0.2], [0.9]]), np.array([0.0]), np.array([1.0]), bins=10)
    assert frac[0] == pytest.approx(0.3) and hist.sum() == pytest.approx(100)


def test_python_api_end_to_end(truth, sphere_data):
    import doctest

    from cobot_calib import api
    assert doctest.testmod(api).failed == 0
    q, sock = sphere_data
    res = api.identify_closed_chain(NOMINAL, q, sock, distances=distances())
    assert res.rms < 1e-6
    before = api.evaluate_closed_chain(NOMINAL, q, sock)["mean"]
    after = api.evaluate_closed_chain(res.model, q, sock)["mean"]
    assert after < 1e-6 < before
    # known distances: the truth reproduces them, a uniformly shrunk truth (no spread) does not
    for a, b, D in distances():
        assert np.linalg.norm(SOCKETS[a] - SOCKETS[b]) == pytest.approx(D)
    dist = api.evaluate_closed_chain(truth, q, sock, distances=distances())
    assert max(abs(d["error"]) for d in dist["distances"]) < 1e-9 and dist["max"] < 1e-9
    k = 0.99
    shrunk = truth.replace(a=truth.a * k, d=truth.d * k, tool_points=truth.tool_points * k)
    dist = api.evaluate_closed_chain(shrunk, q, sock, distances=distances())
    assert [d["predicted"] for d in dist["distances"]] == pytest.approx([k * D for _, _, D in distances()], rel=1e-9)
    assert min(abs(d["error"]) for d in dist["distances"]) > 1e-3
    qm = NOMINAL.random_configurations(200, rng=11)
    r2 = api.identify_mocap(NOMINAL, qm, tool_points(truth, qm))
    assert api.evaluate_mocap(r2.model, qm, tool_points(truth, qm))["max"] < 1e-6


@pytest.mark.parametrize("fixed, pins", [(["d5"], False), (["d3"], False), (["d1"], True), (["a1"], True),
                                         (["alpha4"], True)])
def test_a_fixed_length_already_pins_the_scale(truth, sphere_data, fixed, pins):
    """A length fixed by the configuration pins a single socket's scale: no second length is
    pinned (which would hold a length the data determine at a wrong value). The joint-1 gauge
    d1, a zero-length a1 and an angle pin nothing, so the largest length is pinned as usual."""
    q, sock = sphere_data
    res = identify(NOMINAL, Measurements(q[sock == 0], socket=sock[sock == 0]), fix=fixed)
    auto = [nm for nm, why in res.identifiability.fixed.items() if "scale" in why]
    assert auto == (["d5"] if pins else [])
    assert all(nm in res.identifiability.fixed for nm in fixed)
    if not pins:
        assert "d5" in res.free or fixed == ["d5"]
        assert "d3" in res.free or fixed == ["d3"]


def test_a_fixed_true_length_gives_the_true_scale(truth, sphere_data):
    """One socket, d3 known (fixed at its true value): noise-free data give the true robot,
    scale included (before the fix, d5 was pinned at its nominal on top and the fit was wrong)."""
    q, sock = sphere_data
    known = NOMINAL.replace(d=np.where(np.arange(7) == 2, truth.d, NOMINAL.d))
    res = identify(known, Measurements(q[sock == 0], socket=sock[sock == 0]), fix=["d3"])
    assert workspace_error(res.model, truth, align=True).max() < 1e-6


# ------------------------------------------------------------------ prior (MAP)
def test_prior_limits_and_noise_free_data():
    """Noise-free data: the prior changes nothing (the data's own variance is ~0). A vague
    prior equals no prior; a tight prior keeps every parameter at its start value."""
    from cobot_calib.identify.least_squares import prior_sigmas
    truth = perturbed(NOMINAL, seed=21)
    q = NOMINAL.random_configurations(300, rng=5)
    exact = Measurements(q, points=tool_points(truth, q)[:, None])
    r = identify(NOMINAL, exact, prior=prior_sigmas(NOMINAL, 5e-4, np.radians(0.05), tool=5e-4))
    assert workspace_error(r.model, truth).max() < 1e-6
    weak = weak_mocap(truth)
    free = identify(NOMINAL, weak, point_sigma=3e-4)
    vague = identify(NOMINAL, weak, point_sigma=3e-4, prior=prior_sigmas(NOMINAL, 10.0, 10.0, tool=10.0))
    assert np.allclose(vague.model.parameter_vector(), free.model.parameter_vector(), atol=1e-7)
    tight = identify(NOMINAL, weak, point_sigma=3e-4, prior=prior_sigmas(NOMINAL, 1e-9, 1e-9, tool=1e-9))
    dx = tight.model.parameter_vector() - NOMINAL.parameter_vector()
    assert np.abs(dx).max() < 1e-8
    assert tight.prior and set(tight.prior) >= {"a1", "alpha2", "tool1_x"}


def test_prior_helps_weak_data_and_reports_posterior_sigma():
    """Weak data, truth drawn from the prior's distribution: the MAP model is better in the
    workspace than the unregularised one, and its posterior σ are below both the prior σ and
    the unregularised σ."""
    from cobot_calib.identify.least_squares import prior_sigmas
    errs = []
    for seed in (31, 32, 33):
        truth = perturbed(NOMINAL, seed=seed)
        weak = weak_mocap(truth, seed=seed)
        prior = prior_sigmas(NOMINAL, 5e-4, np.radians(0.05), tool=5e-4)
        free = identify(NOMINAL, weak, point_sigma=3e-4)
        map_ = identify(NOMINAL, weak, point_sigma=3e-4, prior=prior)
        assert map_.free == free.free
        errs.append((workspace_error(free.model, truth).mean(), workspace_error(map_.model, truth).mean()))
        for nm in map_.free:
            if nm in prior:
                assert map_.std[nm] < prior[nm] and map_.std[nm] <= free.std[nm] * (1 + 1e-9)
    free_e, map_e = np.mean(errs, axis=0)
    assert map_e < 0.5 * free_e


def test_prior_rejects_bad_input():
    q = NOMINAL.random_configurations(50, rng=5)
    meas = Measurements(q, points=tool_points(NOMINAL, q)[:, None])
    with pytest.raises(ValueError, match="unknown parameters"):
        identify(NOMINAL, meas, prior={"a99": 1e-3})
    with pytest.raises(ValueError, match="positive"):
        identify(NOMINAL, meas, prior={"a1": 0.0})


def test_prior_posterior_sigma_with_correlated_residuals():
    """Time-correlated residuals inflate the data's covariance, never the prior's: every
    posterior σ stays below its prior σ even when the inflation is large."""
    from cobot_calib.identify.least_squares import prior_sigmas
    truth = perturbed(NOMINAL, seed=41)
    rng = np.random.default_rng(5)
    n = 400
    q = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8]) + np.cumsum(rng.normal(0, 0.01, (n, 7)), axis=0)
    noise = np.cumsum(rng.normal(0, 5e-5, (n, 1, 3)), axis=0)       # a slow random walk: ρ ≈ 1
    pts = tool_points(truth, q)[:, None] + noise
    prior = prior_sigmas(NOMINAL, 5e-4, np.radians(0.05), tool=5e-4)
    res = identify(NOMINAL, Measurements(q, points=pts), point_sigma=3e-4, prior=prior)
    assert res.std_inflation > 10
    assert all(res.std[nm] < prior[nm] for nm in res.free if nm in prior)


# ------------------------------------------------------------------ automatic gauge (issue 15)
def _columns(strong, weak, rows=400, seed=0):
    """A Jacobian with ``strong`` orthonormal columns and one column per ``(p, dirs)`` of
    ``weak``: unit norm, ``√(1 − p²)`` along the normalised sum of the strong columns ``dirs``
    plus ``p`` along a new orthogonal direction — a near-null direction of relative size ~p."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(rows, strong + len(weak))))
    cols = [Q[:, j] for j in range(strong)]
    for k, (p, dirs) in enumerate(weak):
        u = Q[:, list(dirs)].sum(axis=1)
        cols.append(np.sqrt(1 - p ** 2) * u / np.linalg.norm(u) + p * Q[:, strong + k])
    return np.column_stack(cols)


def test_gap_rule_fixes_near_null_directions_only():
    names = ["p0", "p1", "p2", "p3", "p4"]
    # three clearly identified, two near-null directions (~3e-4, a gap of ×1000 and more)
    J = _columns(3, [(3e-4, (0, 1)), (2e-4, (1, 2))])
    res = analyse(J, names)
    assert res.rank == 3 and len(res.fixed) == 2
    assert all(why.startswith("near-null direction") for why in res.fixed.values())
    assert res.condition_number < 10
    # the gap rule off: rtol alone keeps them (their pivots are above 1e-4)
    off = analyse(J, names, gap=None)
    assert off.rank == 5 and off.condition_number > 1e3
    # small but no gap (×2.5 between them; the ×500 step to them ends above the 1e-3 ceiling)
    assert analyse(_columns(2, [(2e-3, (0,)), (8e-4, (1,))]), names[:4]).rank == 4
    # a ×200 gap whose lower pivot is above the ceiling: kept
    assert analyse(_columns(2, [(5e-3, (0, 1))]), names[:3]).rank == 3
    # exactly dependent columns are still reported as linearly dependent, not as near-null
    Jd = np.column_stack([J[:, :3], J[:, 0] + J[:, 1]])
    r = analyse(Jd, names[:4])
    assert r.rank == 3 and next(iter(r.fixed.values())).startswith("not identifiable")


def test_closed_chain_ball_on_the_last_axis_has_an_automatic_gauge():
    """MUKCa-like: a ball 0.1 mm off the joint-7 axis (as the MUKCa URDF's ball), one socket
    pair with a known distance, noisy real-like data (~0.1 mm). Without any fix list the gauge
    is chosen with reasons (theta1/d1; two near-null directions about axes 6/7), the fit is
    trusted and predicts as the hand-written gauge of docs/real_data.md does."""
    nominal = load_model("panda").with_tool_points([[1e-4, 0.0, 0.2]])
    true = perturbed(nominal, seed=11)
    sockets = np.array([[0.5, 0.0, 0.25], [0.5, 0.05, 0.25]])
    rng = np.random.default_rng(5)
    qs = [socket_configurations(true, c, 40, seed=20 + i) for i, c in enumerate(sockets)]
    q = np.vstack(qs) + rng.normal(0, 2e-4, (80, 7))          # encoder / socket play, ~0.1 mm
    meas = Measurements(q, socket=np.repeat([0, 1], 40), distances=((0, 1, 0.05),))
    plain = identify(nominal, meas)
    hand = identify(nominal, meas, fix=["theta1", "alpha6", "theta6", "a7", "alpha7", "d7", "theta7"])
    assert plain.trusted, plain.warnings
    assert plain.identifiability.condition_number < 1e3
    fixed = plain.identifiability.fixed
    assert {"theta1", "d1"} <= set(fixed) and "joint-1 axis" in fixed["theta1"]
    assert sum(why.startswith("near-null direction") for why in fixed.values()) == 2, fixed
    held = true.random_configurations(300, rng=3)
    pa, ph = tool_points(plain.model, held), tool_points(hand.model, held)
    T, _ = fit_rigid_transform(pa, ph)
    assert np.abs(transform_points(T, pa) - ph).max() < 0.2e-3  # the same predictions (rigid aside)


def test_mocap_in_an_unknown_world_frame_finds_its_start():
    """Static postures in an upside-down world frame half a metre away, four unknown tool
    points (TIAGo-like): the start is registered from the data, and the plain fit reaches the
    truth; without the registration a local fit from the given frames does not."""
    true = perturbed(load_model("panda"), seed=3).with_tool_points(
        [[0.05, 0.0, 0.1], [-0.05, 0.0, 0.1], [0.0, 0.06, 0.12], [0.0, -0.06, 0.08]])
    T = make_transform(Rotation.from_euler("xyz", [3.1, 0.0, 0.0]).as_matrix(), [0.5, 0.0, 0.0])
    true = true.replace(T_world_base=T)
    q = true.random_configurations(60, rng=8)
    pts = tool_points(true, q).reshape(60, 4, 3)
    start = load_model("panda").with_tool_points(np.zeros((4, 3)))
    res = identify(start, Measurements(q, points=pts), identify_base=True)
    assert res.start_from.startswith("data: registration")
    assert res.rms < 1e-6 and res.trusted, res.warnings
    assert np.abs(tool_points(res.model, q) - tool_points(true, q)).max() < 1e-6
    never = identify(start, Measurements(q, points=pts), identify_base=True, register="never")
    assert never.start_from == "given" and never.rms > 1e-3
    # data in the base frame (start frames right): the given start is kept
    base = true.replace(T_world_base=np.eye(4))
    own = identify(load_model("panda").with_tool_points(true.tool_points), Measurements(q, points=tool_points(base, q).reshape(60, 4, 3)),
                   identify_base=True)
    assert own.start_from == "given" and own.rms < 1e-6


def test_register_start_is_the_registration_least_squares_optimum():
    """register_start (closed form + alternation, several starts) against the registration-only
    least squares (DH fixed) started at the true frames: the same RMS and predictions."""
    from cobot_calib.identify.registration import register_start
    nominal = load_model("panda")
    true = perturbed(nominal, seed=4).with_tool_points([[0.03, 0.02, 0.1], [-0.04, 0.0, 0.12]])
    true = true.replace(T_world_base=make_transform(Rotation.from_euler("z", -2.5).as_matrix(), [1.0, 0.2, -0.1]))
    q = true.random_configurations(50, rng=2)
    pts = tool_points(true, q).reshape(50, 2, 3) + np.random.default_rng(1).normal(0, 1e-3, (50, 2, 3))
    pts[3, 1] = np.nan                                              # a missing point
    reg = register_start(nominal, q, pts)
    dh = [nm for nm in nominal.parameter_names() if not nm.startswith(("tool", "base"))]
    ref = identify(nominal.replace(T_world_base=true.T_world_base).with_tool_points(true.tool_points),
                   Measurements(q, points=pts), fix=dh, identify_base=True, register="never")
    assert reg.rms == pytest.approx(ref.rms, rel=1e-4)
    assert np.nanmax(np.abs(tool_points(reg.model, q) - tool_points(ref.model, q))) < 1e-5
    with pytest.raises(ValueError, match="register"):
        identify(nominal, Measurements(q, points=pts), identify_base=True, register="maybe")


# ------------------------------------------------------------------ joint compliance (issue 15)
def _compliant_case(seed=12, n=400, sigma=1e-4):
    from cobot_calib.kinematics.gravity import Inertials, deflected, gravity_torques
    rng = np.random.default_rng(seed)
    inert = Inertials(rng.uniform(1.0, 4.0, 7), rng.uniform(-0.05, 0.05, (7, 3)))
    true = perturbed(NOMINAL, seed=seed)
    c = np.array([0.0, 3e-5, 5e-5, 4e-5, 1e-4, 1e-4, 2e-4])        # rad/N·m (joint 1: no load, vertical axis)
    q = NOMINAL.random_configurations(n, rng=seed + 1)
    q_eff = deflected(q, c, gravity_torques(true, q, inert))
    noise = rng.normal(0, sigma, (n, 1, 3))
    return inert, true, c, q, tool_points(true, q_eff)[:, None] + noise, tool_points(true, q)[:, None] + noise


def test_compliance_is_identified_against_truth():
    """A compliant true robot (deflections up to ~1 mrad under gravity): the compliances come
    back within 3σ (2σ for most), and the workspace error, predicted with q + c·τ, is back at the
    level a rigid truth gives with the same noise; a rigid fit of the same data is far worse."""
    from cobot_calib.kinematics.gravity import deflected, gravity_torques
    inert, true, c, q, pts, pts_rigid = _compliant_case()
    res = identify(NOMINAL, Measurements(q, points=pts), identify_base=True, compliance=inert, point_sigma=1e-4)
    fixed = res.identifiability.fixed
    assert "no effect" in fixed["c1"]                  # vertical joint-1 axis: τ1 ≡ 0
    assert "no effect" in fixed["c7"]                  # the tool point sits on the joint-7 axis
    est = [j for j in range(7) if f"c{j + 1}" in res.free]
    assert est == [1, 2, 3, 4, 5]
    z = np.abs(res.compliance[est] - c[est]) / res.compliance_std[est]
    assert np.all(z < 3) and np.mean(z < 2) >= 0.65, z
    held = NOMINAL.random_configurations(2000, rng=77)
    truth = tool_points(true, deflected(held, c, gravity_torques(true, held, inert)))

    def err(model, comp):
        qq = held if comp is None else deflected(held, comp, gravity_torques(model, held, inert))
        return np.linalg.norm(tool_points(model, qq) - truth, axis=1).mean()

    rigid_truth = identify(NOMINAL, Measurements(q, points=pts_rigid), identify_base=True)
    e_rigid = np.linalg.norm(tool_points(rigid_truth.model, held) - tool_points(true, held), axis=1).mean()
    e_comp = err(res.model, res.compliance)
    e_without = err(identify(NOMINAL, Measurements(q, points=pts), identify_base=True).model, None)
    assert e_comp < 1.5 * e_rigid and e_without > 2 * e_comp, (e_rigid, e_comp, e_without)


def test_compliance_is_non_negative_and_rigid_data_give_none():
    inert, true, c, q, pts, pts_rigid = _compliant_case(seed=13, n=250)
    res = identify(NOMINAL, Measurements(q, points=pts_rigid), identify_base=True, compliance=inert)
    assert np.all(res.compliance >= 0)
    kept = [j for j in range(7) if f"c{j + 1}" in res.free]
    # rigid truth: every estimated compliance is within 3σ of 0
    assert np.all(res.compliance[kept] < 3 * res.compliance_std[kept])
    # fixing one by name holds it at 0
    res2 = identify(NOMINAL, Measurements(q, points=pts), identify_base=True, compliance=inert, fix=["c5"])
    assert res2.compliance[4] == 0 and "c5" in res2.identifiability.fixed


# ------------------------------------------------------------------ model selection by grouped CV (issue 15)
def test_grouped_folds_never_split_a_group():
    from cobot_calib.identify.selection import grouped_folds
    groups = np.repeat(np.arange(23), np.arange(23) % 4 + 1)           # uneven group sizes
    folds = grouped_folds(groups, 5, seed=3)
    tests = np.concatenate([t for _, t in folds])
    assert np.array_equal(np.sort(tests), np.arange(len(groups)))       # every sample tested once
    for train, test in folds:
        assert not set(groups[train]) & set(groups[test])
        assert len(np.intersect1d(train, test)) == 0 and len(train) + len(test) == len(groups)
    assert max(len(set(groups[t])) for _, t in folds) - min(len(set(groups[t])) for _, t in folds) <= 1
    with pytest.raises(ValueError, match="k"):
        grouped_folds(groups, 24)


def test_cross_validation_picks_the_model_the_truth_needs():
    """Simulated mocap (0.1 mm noise) of a true robot with DH errors and joint compliance.
    Candidates: joint offsets only, full geometry, full + compliance. CV on the training data
    ranks them in that order of error, picks full + compliance, and its refit predicts fresh
    configurations of the compliant truth well."""
    from cobot_calib.identify.selection import cross_validate
    from cobot_calib.kinematics.gravity import deflected, gravity_torques
    inert, true, c, q, pts, pts_rigid = _compliant_case(seed=21, n=150)
    names = NOMINAL.parameter_names()
    offsets = [nm for nm in names if nm.startswith(("a", "d"))]
    cands = {"offsets": {"fix": offsets}, "full": {}, "full + compliance": {"compliance": inert}}
    sel = cross_validate(NOMINAL, Measurements(q, points=pts), cands, groups=np.arange(len(q)), k=5,
                         common={"identify_base": True})
    cv = {r["candidate"]: r["cv_rms"] for r in sel.table}
    assert sel.best == "full + compliance" and cv["full + compliance"] < cv["full"] < cv["offsets"], cv
    assert sel.model.compliance is not None and any("CV RMS" in ln for ln in sel.summary_lines())
    held = NOMINAL.random_configurations(1000, rng=5)
    truth = tool_points(true, deflected(held, c, gravity_torques(true, held, inert)))
    pred = tool_points(sel.model.model, deflected(held, sel.model.compliance, gravity_torques(sel.model.model, held, inert)))
    assert np.linalg.norm(pred - truth, axis=1).mean() < 0.3e-3


def test_a_large_well_determined_joint_offset_is_an_encoder_zero_not_a_slide():
    """A joint zero off by 5° (beyond the 3° step limit) that the data pin down to a small
    fraction of it keeps the model trusted, with a note; the same step poorly determined
    (weak data, its 1σ above a fifth of it) is untrusted."""
    names = NOMINAL.parameter_names()
    x = NOMINAL.parameter_vector().copy()
    x[names.index("theta3")] += np.radians(5.0)
    truth = NOMINAL.with_parameter_vector(x)
    q = NOMINAL.random_configurations(300, rng=12)
    rng = np.random.default_rng(12)
    res = identify(NOMINAL, Measurements(q, points=tool_points(truth, q)[:, None] + rng.normal(0, 1e-4, (300, 1, 3))))
    assert res.trusted, res.warnings
    assert any(w.startswith("large joint offsets, well determined (theta3 +5.00°") for w in res.warnings), res.warnings
    from cobot_calib.identify.least_squares import OFFSET_SIGNIFICANCE, check_plausible
    weak = dict(res.std, theta3=np.radians(5.0) / OFFSET_SIGNIFICANCE * 1.5)
    from dataclasses import replace
    msgs = check_plausible(NOMINAL, res.model, res.identifiability, replace(res, std=weak))
    assert any(m.startswith("untrusted: implausible DH parameter steps") and "theta3" in m for m in msgs), msgs
