"""Use the calibration on the robot: joint configurations with which the calibrated robot
reaches Cartesian targets, or a corrected joint program (``pipeline compensate``;
docs/compensate.md). ``targets`` (the CSV tables), ``run`` (:func:`~.run.compensate`, the
Python API, and :func:`~.run.run`, what the command does), ``cli`` (the click command). The
solver is :mod:`cobot_calib.kinematics.ik`."""
