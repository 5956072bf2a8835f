"""Recording simulator (DESIGN.md §7): a true robot on a swaying mobile base, measured by a
simulated OptiTrack system and logged by a robot controller with its own clock.

Modules: :mod:`~cobot_calib.simulate.config` (schema of configs/simulation.yaml),
:mod:`~cobot_calib.simulate.world` (true robot, tools, base plate, sway),
:mod:`~cobot_calib.simulate.motions` (C, R, G plans, IK, sphere self-motion [3.18]),
:mod:`~cobot_calib.simulate.mocap` (OptiTrack measurement model),
:mod:`~cobot_calib.simulate.clocks` (robot clock, joint-log sampling),
:mod:`~cobot_calib.simulate.sessions` (session folders, driver),
:mod:`~cobot_calib.simulate.truth` (ground-truth files and their loader),
:mod:`~cobot_calib.simulate.cli` (``pipeline simulate``).
"""
