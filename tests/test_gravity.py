"""Gravity torques and joint compliance (cobot_calib.kinematics.gravity, METHOD.md §5
"Non-geometric errors") against independent truths: the derivative of the potential energy
(computed through plain forward kinematics of truncated chains) and round trips."""
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cobot_calib.kinematics import tool_points
from cobot_calib.kinematics.gravity import G, Inertials, deflected, gravity_torques, inertials_from_base
from strategies import robot_models


def _sub(model, j):
    """The first j joints of ``model`` (body j's frame is then the last DH frame)."""
    keys = ("a", "alpha", "d", "theta", "q_min", "q_max")
    return model.replace(joint_names=model.joint_names[:j], joint_types=model.joint_types[:j],
                         **{k: getattr(model, k)[:j] for k in keys}, v_max=None, effort=None, inertials=None,
                         T_last_tool=np.eye(4))


def _potential(model, q, inertials):
    """V(q) = −Σ m_j g·p_j(q), every centre of mass predicted as the tool point of the
    truncated chain (world frame)."""
    g = model.T_world_base[:3, :3] @ inertials.gravity
    V = np.zeros(len(q))
    for j in range(model.n_joints):
        p = tool_points(_sub(model, j + 1).with_tool_points(inertials.com[j][None]), q[:, : j + 1])
        V -= inertials.mass[j] * (p.reshape(len(q), 3) @ g)
    return V


def _random_inertials(model, seed):
    rng = np.random.default_rng(seed)
    n = model.n_joints
    g = rng.normal(size=3)
    return Inertials(rng.uniform(0.0, 5.0, n), rng.uniform(-0.3, 0.3, (n, 3)), G * g / np.linalg.norm(g))


@settings(max_examples=40, deadline=None)
@given(model=robot_models(), seed=st.integers(0, 2**32 - 1))
def test_torques_are_minus_the_gradient_of_the_potential(model, seed):
    """τ_i = −∂V/∂q_i for every joint, revolute or prismatic, both DH conventions, any base
    (central differences of V through the truncated chains' forward kinematics)."""
    inert = _random_inertials(model, seed)
    q = model.random_configurations(3, rng=seed % 1000)
    tau = gravity_torques(model, q, inert)
    h = 1e-6
    for i in range(model.n_joints):
        dq = np.zeros(model.n_joints)
        dq[i] = h
        fd = -(_potential(model, q + dq, inert) - _potential(model, q - dq, inert)) / (2 * h)
        scale = 1.0 + np.abs(fd).max()
        assert np.allclose(tau[:, i], fd, atol=1e-6 * scale), (i, tau[:, i], fd)


@settings(max_examples=30, deadline=None)
@given(model=robot_models(), seed=st.integers(0, 2**32 - 1))
def test_inertials_from_base_round_trip(model, seed):
    """Centres of mass given at q = 0 (base or world frame) come back at q = 0, and gravity
    is stored in the base frame."""
    rng = np.random.default_rng(seed)
    n = model.n_joints
    com_world = rng.uniform(-1, 1, (n, 3))
    g_world = np.array([0.0, 0.0, -G])
    inert = inertials_from_base(model, np.ones(n), com_world, g_world, frame="world")
    q0 = np.zeros((1, n))
    for j in range(n):
        p = tool_points(_sub(model, j + 1).with_tool_points(inert.com[j][None]), q0[:, : j + 1])
        assert np.allclose(p.reshape(3), com_world[j], atol=1e-9)
    assert np.allclose(model.T_world_base[:3, :3] @ inert.gravity, g_world, atol=1e-12)
    # in the base frame: the same with the base at the identity
    T = model.T_world_base
    com_base = (com_world - T[:3, 3]) @ T[:3, :3]
    b = inertials_from_base(model, np.ones(n), com_base, T[:3, :3].T @ g_world)
    assert np.allclose(b.com, inert.com, atol=1e-9) and np.allclose(b.gravity, inert.gravity, atol=1e-12)


def test_hanging_pendulum_and_tool_mass():
    """Analytic case: one revolute joint about the base z axis turned horizontal — a point mass
    m at distance r has τ = −m g r cos q; a tool adds its own moment; deflection adds c·τ."""
    from cobot_calib.io.models import load_model
    model = load_model("panda")
    one = _sub(model, 1).replace(alpha=np.zeros(1), a=np.zeros(1), d=np.zeros(1), theta=np.zeros(1))
    m, r = 2.0, 0.3
    # gravity along the base −y: the joint axis (z) is horizontal, the mass on the x axis
    inert = Inertials(np.array([m]), np.array([[r, 0.0, 0.0]]), np.array([0.0, -G, 0.0]))
    q = np.linspace(-np.pi, np.pi, 9)[:, None]
    tau = gravity_torques(one, q, inert)[:, 0]
    assert np.allclose(tau, -m * G * r * np.cos(q[:, 0]), atol=1e-12)
    tool = inert.with_tool(1.0, [0.0, 0.5, 0.0])           # at 90° from the link mass
    tau2 = gravity_torques(one, q, tool)[:, 0]
    assert np.allclose(tau2, -m * G * r * np.cos(q[:, 0]) + 1.0 * G * 0.5 * np.sin(q[:, 0]), atol=1e-12)
    assert np.allclose(deflected(q, [1e-3], tau[:, None]), q + 1e-3 * tau[:, None])
