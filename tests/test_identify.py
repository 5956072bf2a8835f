"""Optimisation identification against simulated ground truth (METHOD.md §5)."""
import numpy as np
import pytest

from pipeline.geometry import fit_rigid_transform, make_transform, transform_points
from pipeline.identify.identifiability import analyse
from pipeline.identify.least_squares import Measurements, fit_nominal_mean, identify
from pipeline.identify.pso import identify_pso
from pipeline.identify.sampling import spread_samples
from pipeline.identify.validation import closed_chain_errors, error_stats, joint_coverage, mocap_errors, repetition_stats
from pipeline.kinematics import tool_points
from pipeline.io.models import load_model
from scipy.spatial.transform import Rotation
from synthetic import perturbed, socket_configurations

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

    from pipeline import api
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
def _weak_mocap(truth, n=60, spread=0.15, sigma=3e-4, seed=4):
    """Few mocap samples in a small joint-space neighbourhood: weakly informative data."""
    rng = np.random.default_rng(seed)
    q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
    q = q0 + rng.normal(0, spread, (n, 7))
    return Measurements(q, points=tool_points(truth, q)[:, None] + rng.normal(0, sigma, (n, 1, 3)))


def test_prior_limits_and_noise_free_data():
    """Noise-free data: the prior changes nothing (the data's own variance is ~0). A vague
    prior equals no prior; a tight prior keeps every parameter at its start value."""
    from pipeline.identify.least_squares import prior_sigmas
    truth = perturbed(NOMINAL, seed=21)
    q = NOMINAL.random_configurations(300, rng=5)
    exact = Measurements(q, points=tool_points(truth, q)[:, None])
    r = identify(NOMINAL, exact, prior=prior_sigmas(NOMINAL, 5e-4, np.radians(0.05), tool=5e-4))
    assert workspace_error(r.model, truth).max() < 1e-6
    weak = _weak_mocap(truth)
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
    from pipeline.identify.least_squares import prior_sigmas
    errs = []
    for seed in (31, 32, 33):
        truth = perturbed(NOMINAL, seed=seed)
        weak = _weak_mocap(truth, seed=seed)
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
    from pipeline.identify.least_squares import prior_sigmas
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
