"""The training range of a calibration and the postures beyond it (METHOD.md §6): properties
that hold for every set of configurations hypothesis draws."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cobot_calib.identify.validation import RANGE_MARGIN, inside_outside_stats, joints_outside, training_range

finite = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)


@st.composite
def configurations(draw):
    n = draw(st.integers(1, 8))
    q = draw(arrays(float, (draw(st.integers(1, 40)), n), elements=finite))
    prismatic = draw(arrays(bool, n))
    return q, prismatic


@settings(max_examples=200, deadline=None)
@given(configurations())
def test_every_training_configuration_is_inside_its_own_range(case):
    q, prismatic = case
    r = training_range(q)
    assert r.shape == (q.shape[1], 2) and np.all(r[:, 0] <= r[:, 1])
    assert not joints_outside(q, r, prismatic).any()


@settings(max_examples=200, deadline=None)
@given(configurations(), st.data())
def test_a_joint_moved_beyond_the_margin_is_counted_once(case, data):
    q, prismatic = case
    r = training_range(q)
    j = data.draw(st.integers(0, q.shape[1] - 1))
    above = data.draw(st.booleans())
    margin = RANGE_MARGIN["prismatic" if prismatic[j] else "revolute"]
    step = data.draw(st.floats(1e-6, 1.0)) + margin
    p = q[:1].copy()
    p[0, j] = r[j, 1] + step if above else r[j, 0] - step
    assert joints_outside(p, r, prismatic).tolist() == [1]
    p[0, j] = r[j, 1] + 0.99 * margin if above else r[j, 0] - 0.99 * margin     # within the margin: inside
    assert joints_outside(p, r, prismatic).tolist() == [0]


@settings(max_examples=200, deadline=None)
@given(arrays(float, st.integers(1, 50), elements=st.floats(0, 1e-2)), st.data())
def test_inside_and_outside_rms_recombine_into_the_overall_rms(e, data):
    out = data.draw(arrays(np.int64, len(e), elements=st.integers(0, 3)))
    s = inside_outside_stats(e, out)
    share = np.mean(out > 0)
    assert s["outside_share"] == pytest.approx(share)
    total = (0 if share == 0 else share * s["rms_outside"] ** 2) + (0 if share == 1 else (1 - share) * s["rms_inside"] ** 2)
    assert np.sqrt(total) == pytest.approx(np.sqrt(np.mean(e ** 2)), rel=1e-9, abs=1e-15)
    assert np.isnan(s["rms_outside"]) == (share == 0) and np.isnan(s["rms_inside"]) == (share == 1)


def test_a_range_needs_a_finite_configuration():
    with pytest.raises(ValueError, match="no finite configuration"):
        training_range(np.full((3, 2), np.nan))
    r = training_range(np.array([[0.0, np.nan], [1.0, 2.0], [-1.0, 0.5]]))     # the NaN row is not training
    assert r.tolist() == [[-1.0, 1.0], [0.5, 2.0]]
