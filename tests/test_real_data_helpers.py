"""The analysis helpers of configs/examples/real/make_sessions.py that need no real data."""
import importlib.util
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[1] / "configs" / "examples" / "real" / "make_sessions.py"


def _script():
    spec = importlib.util.spec_from_file_location("make_sessions_helpers", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_periodic_share_finds_a_once_per_turn_error_in_its_joint():
    ms = _script()
    rng = np.random.default_rng(4)
    q = rng.uniform(-2.5, 2.5, (120, 7))
    socket = np.repeat([0, 1], 60)
    offset = np.array([[1e-3, 0, 0], [0, 2e-3, 0]])[socket]              # per-socket means: not an error
    r = offset + np.column_stack([1e-4 * np.sin(q[:, 2]), 5e-5 * np.cos(q[:, 2]), np.zeros(120)])
    share = ms.periodic_share(r + rng.normal(0, 5e-6, r.shape), q, socket)
    assert share[2] > 0.95 and np.all(np.delete(share, 2) < 0.3), share
    noise = ms.periodic_share(offset + rng.normal(0, 1e-4, r.shape), q, socket)
    assert np.all(noise < 0.25) and np.all(noise >= 0), noise               # chance: ~2/60 per coordinate
