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
