"""The prior strength from the evidence (cobot_calib/identify/evidence.py, METHOD.md §5 "a prior")
against an independent truth: the exact marginal likelihood of a linear-Gaussian model, and
simulated robots whose deviations are drawn with a known 1σ."""
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from cobot_calib.identify import evidence as E
from cobot_calib.identify.least_squares import Measurements, identify
from cobot_calib.io.models import load_model
from cobot_calib.kinematics import tool_points
from synthetic import perturbed, weak_mocap

NOMINAL = load_model("panda").with_tool_points([[0.0, 0.0, 0.15]])


def exact_log_evidence(y, J, noise, prior_sd):
    """log N(y; 0, noise² I + J diag(prior_sd²) Jᵀ), written out directly."""
    cov = noise ** 2 * np.eye(len(y)) + (J * prior_sd ** 2) @ J.T
    _, logdet = np.linalg.slogdet(cov)
    return -0.5 * (y @ np.linalg.solve(cov, y) + logdet)


def fixed_point(y, J, noise, groups, iterations=2000):
    """MacKay iteration on a linear problem: MAP, posterior variances, update_sigmas."""
    names = list(dict.fromkeys(groups.tolist()))
    sig = {g: E.SIGMA_START for g in names}
    for _ in range(iterations):
        sd = np.array([sig[g] for g in groups])
        H = J.T @ J / noise ** 2 + np.diag(1 / sd ** 2)
        C = np.linalg.inv(H)
        delta = C @ J.T @ y / noise ** 2
        new = E.update_sigmas(delta, np.diag(C), sd, groups)
        if all(abs(np.log(new[g] / sig[g])) < 1e-10 for g in names):
            return new
        sig = new
    return sig


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 31 - 1), n=st.integers(8, 40), p=st.integers(1, 6),
       true_sd=st.floats(1e-4, 3e-2), noise=st.floats(1e-5, 1e-3))
@example(seed=0, n=8, p=6, true_sd=1e-4, noise=1e-3)      # the data can hardly see the prior
def test_fixed_point_maximises_the_exact_evidence(seed, n, p, true_sd, noise):
    """One group: the σ the updates converge to is the maximum of the exact marginal likelihood
    over σ (found by a bounded 1-D search), or both sit at the same bound."""
    rng = np.random.default_rng(seed)
    J = rng.normal(0, 1, (n, p))
    y = J @ rng.normal(0, true_sd, p) + rng.normal(0, noise, n)
    groups = np.array(["length"] * p)
    sig = fixed_point(y, J, noise, groups)["length"]
    lo, hi = np.log(E.SIGMA_MIN), np.log(E.SIGMA_MAX)
    best = minimize_scalar(lambda t: -exact_log_evidence(y, J, noise, np.full(p, np.exp(t))),
                           bounds=(lo, hi), method="bounded", options={"xatol": 1e-9})
    ev = lambda s: exact_log_evidence(y, J, noise, np.full(p, s))
    # the fixed point is at least as good as the search's optimum (to rounding) …
    assert ev(sig) >= -best.fun - 1e-6 * max(1.0, abs(best.fun))
    # … and it is a maximum: a 1 % step either way does not improve it
    assert ev(sig) >= max(ev(min(sig * 1.01, E.SIGMA_MAX)), ev(max(sig / 1.01, E.SIGMA_MIN))) - 1e-9


def test_groups_are_estimated_separately():
    """Two groups with 1σ two decades apart: each group's estimate finds its own scale."""
    rng = np.random.default_rng(3)
    p = 40
    J = rng.normal(0, 1, (400, 2 * p))
    sd = np.r_[np.full(p, 1e-3), np.full(p, 1e-1)]
    y = J @ (rng.normal(0, 1, 2 * p) * sd) + rng.normal(0, 1e-4, 400)
    sig = fixed_point(y, J, 1e-4, np.array(["length"] * p + ["offset"] * p))
    assert sig["length"] == pytest.approx(1e-3, rel=0.3) and sig["offset"] == pytest.approx(1e-1, rel=0.3)


def test_update_bounds_and_groups():
    assert E.prior_group("a3") == "length" and E.prior_group("d1") == "length"
    assert E.prior_group("alpha2") == "twist" and E.prior_group("theta7") == "offset"
    assert E.prior_group("tool1_x") is None and E.prior_group("base_rz") is None and E.prior_group("c3") == "compliance"
    # a group the data determine completely (posterior = prior variance → γ = 0): the 1σ collapses
    out = E.update_sigmas([1e-3], [1e-6], [1e-3], ["length"])
    assert out["length"] == E.SIGMA_MIN
    # perfectly determined (posterior variance 0): σ² = |δ|² / n
    out = E.update_sigmas([3e-3, 4e-3], [0.0, 0.0], [1.0, 1.0], ["length", "length"])
    assert out["length"] == pytest.approx(5e-3 / np.sqrt(2))


def _workspace_error(model, true):
    q = NOMINAL.random_configurations(3000, rng=99)
    return float(np.linalg.norm(tool_points(model, q) - tool_points(true, q), axis=1).mean())


def test_evidence_prior_helps_weak_data():
    """Weak data, a truth drawn with 1σ 0.5 mm / 0.05°: the evidence finds a prior of that order
    and its MAP is much better in the workspace than the unregularised fit."""
    free_e, ev_e = [], []
    for seed in (31, 32, 33):
        truth = perturbed(NOMINAL, seed=seed)
        weak = weak_mocap(truth, seed=seed)
        free = identify(NOMINAL, weak, point_sigma=3e-4)
        ev = identify(NOMINAL, weak, point_sigma=3e-4, prior="evidence")
        assert ev.free == free.free and set(ev.prior_groups) == {"length", "twist", "offset"}
        assert set(ev.prior) == {nm for nm in ev.free if E.prior_group(nm)}
        assert 5e-5 < ev.prior_groups["length"] < 5e-3, ev.prior_groups
        free_e.append(_workspace_error(free.model, truth))
        ev_e.append(_workspace_error(ev.model, truth))
    assert np.mean(ev_e) < 0.5 * np.mean(free_e), (ev_e, free_e)


def test_evidence_prior_leaves_informative_data_alone():
    """Well-spread data determine every parameter: the evidence's prior is far wider than the
    posterior σ and the model is the least-squares one (workspace difference ≪ its error)."""
    truth = perturbed(NOMINAL, seed=8)
    rng = np.random.default_rng(8)
    q = NOMINAL.random_configurations(400, rng=8)
    meas = Measurements(q, points=tool_points(truth, q)[:, None] + rng.normal(0, 1e-4, (400, 1, 3)))
    free = identify(NOMINAL, meas)
    ev = identify(NOMINAL, meas, prior="evidence")
    qq = NOMINAL.random_configurations(2000, rng=9)
    diff = np.linalg.norm(tool_points(ev.model, qq) - tool_points(free.model, qq), axis=1).mean()
    assert diff < 0.2 * _workspace_error(free.model, truth), diff
    assert _workspace_error(ev.model, truth) < 1.1 * _workspace_error(free.model, truth)


def test_evidence_prior_rejects_other_strings():
    q = NOMINAL.random_configurations(30, rng=5)
    with pytest.raises(ValueError, match="evidence"):
        identify(NOMINAL, Measurements(q, points=tool_points(NOMINAL, q)[:, None]), prior="auto")


@pytest.mark.parametrize("seed", [12, 14])
def test_evidence_weighs_the_joint_compliances_too(seed):
    """Under ``prior="evidence"`` the compliances share one prior 1σ around the rigid robot:
    a compliant truth keeps a wide one and its compliances come back within 3σ (2σ for most);
    a rigid truth, on few postures, gets it collapsed and no compliance worth a deflection."""
    from test_identify import NOMINAL as PANDA, _compliant_case
    from cobot_calib.kinematics.gravity import gravity_torques
    inert, true, c, q, pts, pts_rigid = _compliant_case(seed=seed, n=400)
    res = identify(PANDA, Measurements(q, points=pts), identify_base=True, compliance=inert, point_sigma=1e-4,
                   prior="evidence")
    assert res.prior_groups["compliance"] > 3e-5                 # the data ask for compliance
    est = [j for j in range(7) if f"c{j + 1}" in res.free]
    z = np.abs(res.compliance[est] - c[est]) / res.compliance_std[est]
    assert np.all(z < 3) and np.mean(z < 2) >= 0.6, z
    few = slice(0, 40)
    rigid = identify(PANDA, Measurements(q[few], points=pts_rigid[few]), identify_base=True, compliance=inert,
                     point_sigma=1e-4, prior="evidence")
    assert rigid.prior_groups["compliance"] < 1e-5               # ~ held at the rigid robot
    deflection = np.abs(gravity_torques(rigid.model, q[few], inert) * rigid.compliance).max()
    assert deflection < 2e-5, deflection                         # rad: nothing a fit would notice
