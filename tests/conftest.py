"""Shared test setup: make tests/ importable (strategies.py) and locate shared/external."""
import sys
from pathlib import Path

import pytest
from threadpoolctl import threadpool_limits

threadpool_limits(1)  # as the CLI does: small matrices, one BLAS thread

# CI runs the property tests on a fixed sequence of examples (reproducible verdicts); locally
# each run draws new ones and failures are replayed from .hypothesis/
import os

from hypothesis import settings as _hsettings

_hsettings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    _hsettings.load_profile("ci")

TESTS = Path(__file__).resolve().parent
sys.path.insert(0, str(TESTS))
ROOT = TESTS.parent
EXTERNAL = ROOT.parent / "shared" / "external"


@pytest.fixture
def external():
    """Path of the real recordings in ../shared/external (skips when absent)."""
    if not EXTERNAL.is_dir():
        pytest.skip(f"real recordings not found at {EXTERNAL}")
    return EXTERNAL


def simulate_small(root: Path) -> Path:
    """The simulator's small preset in ``root/raw`` and its pipeline config ``root/pipeline.yaml``."""
    import subprocess

    for extra in ([], ["--pipeline-config", str(root / "pipeline.yaml")]):
        out = subprocess.run([sys.executable, "-m", "cobot_calib", "simulate", "--small", "--raw", str(root / "raw"),
                              *extra], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
    return root


def assert_input_error(call, path, match: list[str]):
    """``call()`` raises an InputError naming ``path`` and containing every part of ``match``."""
    from cobot_calib.errors import InputError

    with pytest.raises(InputError) as info:
        call()
    msg = str(info.value)
    assert str(path) in msg
    for part in match:
        assert part in msg, f"{part!r} not in {msg!r}"
    return info.value


# Tests marked `slow` (the fault campaign, whole-pipeline recoveries) run in CI (CI=true) and
# with RUN_SLOW=1 (`make test-all`); a local `make test` skips them to stay under 3 minutes.
def pytest_collection_modifyitems(config, items):
    if os.environ.get("CI") or os.environ.get("RUN_SLOW"):
        return
    skip = pytest.mark.skip(reason="slow: runs in CI and with RUN_SLOW=1 (make test-all)")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
