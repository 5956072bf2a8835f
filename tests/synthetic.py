"""Synthetic ground truth for identification tests: perturbed robots and socket data."""
import numpy as np

from cobot_calib.kinematics import point_jacobian, tool_points


def perturbed(model, seed, length_sigma=5e-4, angle_sigma=np.radians(0.05), tool_sigma=5e-4):
    """The nominal model with seeded Gaussian errors on every DH parameter and tool point."""
    rng = np.random.default_rng(seed)
    x = model.parameter_vector().copy()
    for i, nm in enumerate(model.parameter_names()):
        if nm.startswith(("alpha", "theta")):
            x[i] += rng.normal(0, angle_sigma)
        elif nm.startswith(("a", "d")):
            x[i] += rng.normal(0, length_sigma)
        elif nm.startswith("tool"):
            x[i] += rng.normal(0, tool_sigma)
    return model.with_parameter_vector(x)


def dh_perturbed(model, seed, scale):
    """A calibrated robot with known DH errors: every DH parameter moved by N(0, scale) (m or
    rad alike), tool and base untouched."""
    rng = np.random.default_rng(seed)
    x = model.parameter_vector()
    n = 4 * model.n_joints
    x[:n] += rng.normal(0, scale, n)
    return model.with_parameter_vector(x)


def rotation_between(Ra, Rb):
    """Angle (rad) of ``Ra Rbᵀ`` for stacks of rotations."""
    from cobot_calib.geometry import rotation_angle

    return rotation_angle(Ra @ np.swapaxes(Rb, -1, -2))


def socket_configurations(model, centre, n, seed, iters=25):
    """``n`` configurations inside the limits with the tool point exactly at ``centre``
    (random starts projected onto the constraint by Gauss-Newton)."""
    rng = np.random.default_rng(seed)
    out = []
    while sum(len(o) for o in out) < n:
        q = model.random_configurations(4 * n, rng=rng)
        for _ in range(iters):
            e = centre - tool_points(model, q)
            q = q + np.einsum("nij,nj->ni", np.linalg.pinv(point_jacobian(model, q)), e)
        ok = (np.linalg.norm(tool_points(model, q) - centre, axis=1) < 1e-10) & model.within_limits(q)
        out.append(q[ok])
    return np.vstack(out)[:n]


def weak_mocap(truth, n=60, spread=0.15, sigma=3e-4, seed=4):
    """Few mocap samples of ``truth`` (a Panda) in a small joint-space neighbourhood: weakly
    informative data (``Measurements`` with one noisy tool point)."""
    from cobot_calib.identify.least_squares import Measurements
    rng = np.random.default_rng(seed)
    q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
    q = q0 + rng.normal(0, spread, (n, 7))
    return Measurements(q, points=tool_points(truth, q)[:, None] + rng.normal(0, sigma, (n, 1, 3)))
