"""Kinematic calibration pipeline for collaborative robots (Panda on a mobile base).

The functional core (``geometry``, ``kinematics``, ``identify``) is pure numpy; the shell
(``io``, ``stages``, ``dag``, ``cli``, ``report``) does the I/O. See README.md.
"""
__version__ = "0.1.0"
