"""AUBO-i5 motion planning simulation (METHOD.md §8; docs/plan.md): straight-line Cartesian
interpolation with closed-form IK [1.10–1.11, 2.18–2.20] compared with OMPL's RRTConnect in
joint space, on the screw sequence of a plan file.

The maths (numpy, no I/O): ``straight_line`` (interpolation and IK per step; the IK itself is
the core's :mod:`cobot_calib.kinematics.ik_aubo`), ``collision`` (capsules against boxes),
``trajectory`` (densify, time law, metrics), ``rrt`` (OMPL). The shell: ``plan_file`` (the
YAML models), ``planners`` (set-up and both planners over the sequence), ``results``
(Parquet), ``report`` (Markdown, PNG), ``recording`` (Rerun), ``run`` (:func:`run_plan`) and
``cli`` (the click ``command``).
"""
