"""Hypothesis strategies shared by the kinematics tests: random serial chains."""
import numpy as np
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cobot_calib.geometry import make_transform
from cobot_calib.kinematics import RobotModel


@st.composite
def robot_models(draw, min_joints=2, max_joints=7, conventions=("standard_dh", "modified_dh"),
                 prismatic=True, base=True, max_tool_points=3):
    n = draw(st.integers(min_joints, max_joints))
    seed = draw(st.integers(0, 2**32 - 2))
    rng = np.random.default_rng(seed)
    convention = draw(st.sampled_from(conventions))
    types = ["prismatic" if prismatic and rng.random() < 0.2 else "revolute" for _ in range(n)]
    k = draw(st.integers(1, max_tool_points))
    T = np.eye(4)
    if base:
        T = make_transform(Rotation.random(random_state=seed).as_matrix(), rng.uniform(-1, 1, 3))
    return RobotModel(
        name="random", convention=convention, joint_names=[f"j{i + 1}" for i in range(n)],
        joint_types=types, a=rng.uniform(-0.4, 0.4, n), alpha=rng.uniform(-np.pi, np.pi, n),
        d=rng.uniform(-0.4, 0.4, n), theta=rng.uniform(-np.pi, np.pi, n),
        q_min=np.where(np.array(types) == "prismatic", -0.3, -np.pi),
        q_max=np.where(np.array(types) == "prismatic", 0.3, np.pi),
        tool_points=rng.uniform(-0.2, 0.2, (k, 3)),
        T_last_tool=make_transform(Rotation.random(random_state=seed + 1).as_matrix(), rng.uniform(-0.1, 0.1, 3)),
        T_world_base=T)
