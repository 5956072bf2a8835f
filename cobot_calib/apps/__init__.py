"""Applications built on the calibration core, each its own package of small modules (maths,
config, readers, report, recording, ``run``, ``cli``), e.g. ``dualbase`` (dual-robot base
calibration by wire-sensor multilateration, METHOD.md §7) and ``aubo`` (AUBO-i5 motion
planning, METHOD.md §8)."""
