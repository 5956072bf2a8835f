"""The thesis's validation layout (Table 4.4, issue 16 deliverable 4): a model calibrated with
another tool gets the ball offset fitted on a sphere set, exactly as the tool on mocap sets."""
import numpy as np

from cobot_calib.identify.validation import closed_chain_errors, scored_sphere_model
from cobot_calib.io.models import load_model
from cobot_calib.kinematics import tool_points
from synthetic import perturbed, socket_configurations

BALL = np.array([0.002, -0.001, 0.157])


def _socket_set(true, centre, n=60, seed=5):
    return socket_configurations(true.with_tool_points([BALL]), centre, n, seed)


def test_ball_offset_fitted_on_a_sphere_set_recovers_the_true_ball():
    true = perturbed(load_model("panda"), seed=11, tool_sigma=0.0)
    q = _socket_set(true, np.array([0.45, 0.1, 0.35]))
    wrong = true.with_tool_points([BALL + [0.004, 0.003, -0.005]])     # the marker tool's model
    e_wrong = closed_chain_errors(wrong.with_tool_points(wrong.tool_points[:1]), q, np.zeros(len(q)))
    fitted = scored_sphere_model(wrong, q, fit_tool=True)
    assert np.abs(fitted.tool_points[0] - BALL).max() < 1e-7            # the true ball, independently known
    assert np.allclose(fitted.parameter_vector()[:28], true.parameter_vector()[:28])   # robot untouched
    e = closed_chain_errors(fitted, q, np.zeros(len(q)))
    assert e.max() < 1e-7 < 1e-4 < e_wrong.mean()


def test_without_fit_the_model_keeps_its_first_tool_point():
    m = load_model("panda").with_tool_points([BALL, BALL + 0.01])
    q = m.random_configurations(5, rng=np.random.default_rng(0))
    out = scored_sphere_model(m, q, fit_tool=False)
    assert out.n_tool_points == 1 and np.array_equal(out.tool_points[0], BALL)
    assert np.allclose(tool_points(out, q), tool_points(m.with_tool_points([BALL]), q))


def test_fit_subsamples_long_logs_evenly():
    true = perturbed(load_model("panda"), seed=2, tool_sigma=0.0)
    q = _socket_set(true, np.array([0.4, -0.2, 0.3]), n=300, seed=1)
    start = true.with_tool_points([BALL + 0.003])
    fitted = scored_sphere_model(start, q, fit_tool=True, max_samples=40)   # 40 of the 300
    assert np.abs(fitted.tool_points[0] - BALL).max() < 1e-7
