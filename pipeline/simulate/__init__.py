"""Recording simulator (DESIGN.md §7): a true robot on a swaying mobile base, measured by a
simulated OptiTrack system and logged by a robot controller with its own clock.

Modules: :mod:`~pipeline.simulate.config` (schema of configs/simulation.yaml),
:mod:`~pipeline.simulate.world` (true robot, tools, base plate, sway),
:mod:`~pipeline.simulate.motions` (C, R, G plans, IK, sphere self-motion [3.18]),
:mod:`~pipeline.simulate.mocap` (OptiTrack measurement model),
:mod:`~pipeline.simulate.clocks` (robot clock, joint-log sampling),
:mod:`~pipeline.simulate.sessions` (session folders, driver),
:mod:`~pipeline.simulate.truth` (ground-truth files and their loader),
:mod:`~pipeline.simulate.cli` (``pipeline simulate``).
"""
