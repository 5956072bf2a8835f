"""Robot clock and joint-log sampling (DESIGN.md §7).

The mocap clock is the reference: ``t_mocap`` is 0 at the first frame of the take. The robot
controller runs on its own clock, ``t_robot = offset + (1 + drift) · t_mocap``, with an
offset of seconds and a drift of tens of ppm, and logs at 1 kHz of *its* clock. Encoder noise
and a few dropped samples make the log look recorded.
"""
from __future__ import annotations

import numpy as np

from cobot_calib.simulate.config import RobotLog
from cobot_calib.stages.sync import ClockModel


# One clock model for the simulator and the sync stage: t_robot = offset + (1 + drift) · t_mocap
RobotClock = ClockModel


def draw_clock(cfg: RobotLog, rng: np.random.Generator) -> RobotClock:
    """Offset uniform in ``offset_s`` (the robot clock runs ahead, so its times stay
    positive); drift with a random sign, magnitude uniform in ``drift_ppm``."""
    offset = rng.uniform(*cfg.offset_s)
    drift = rng.choice([-1.0, 1.0]) * rng.uniform(*cfg.drift_ppm) * 1e-6
    return RobotClock(float(offset), float(drift))


def robot_sample_times(clock: RobotClock, t_mocap_start: float, t_mocap_end: float, rate: float) -> np.ndarray:
    """Robot-clock sample instants ``k / rate`` (whole ticks of the robot's clock) covering
    the mocap-clock interval ``[t_mocap_start, t_mocap_end]``."""
    r0, r1 = clock.to_robot([t_mocap_start, t_mocap_end])
    k = np.arange(np.ceil(r0 * rate), np.floor(r1 * rate) + 1)
    return k / rate


def drop_samples(n: int, duration_s: float, per_minute: float, rng: np.random.Generator) -> np.ndarray:
    """Boolean keep-mask of ``n`` samples with Poisson(``per_minute``) bursts of 1–3 dropped
    samples (never the first or last one)."""
    keep = np.ones(n, bool)
    events = rng.poisson(per_minute * duration_s / 60.0)
    if events and n > 10:
        start = rng.integers(1, n - 4, events)
        length = rng.integers(1, 4, events)
        for s, ln in zip(start, length):        # a handful of events
            keep[s:s + ln] = False
    return keep


def encoder_noise(q: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Joint readings with white Gaussian encoder noise (rad)."""
    return q + rng.normal(0.0, sigma, q.shape) if sigma > 0 else q
