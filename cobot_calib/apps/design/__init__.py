"""Experiment design (``pipeline design``; docs/design.md): D-optimal configurations for a mocap
or a socket (self-motion) session, exported as an executable joint trajectory. ``config``
(``design.yaml``), ``run`` (:func:`~.run.design_session`, the Python API, and
:func:`~.run.run`, what the command does), ``cli`` (the click command). The maths is
:mod:`cobot_calib.identify.design`."""
