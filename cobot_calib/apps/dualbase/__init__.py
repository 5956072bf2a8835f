"""Dual-robot base calibration by three-point wire-sensor measurement (METHOD.md §7;
docs/dualbase.md).

A calibration tool with frame {G} stands between the robots. A draw-wire sensor's cable end sits
at a calibration point p_k (k = 1, 2, 3); for each point the robot's tool end adapter is taught
to several points t_ij, each giving a rope length L_ijk and the pendant position t_ij in the
robot base {B_i}. From those:

1. multilateration [3.13, 4.6]: p_k in {B_i} from ``‖t_ij − p_k‖ = L_ijk`` (robust least
   squares, gross errors flagged) — :mod:`.multilateration`;
2. {G} in {B_i} [3.14, 3.15] from p1, p2, p3 — :mod:`.frames`;
3. robot to robot [3.12]: ``T_B2_B1 = T_B2_G · (T_B1_G)⁻¹`` (the thesis's H_{B2}^{B1});
4. repeatability between two groups of teach points [4.7–4.12] — :mod:`.frames`,
   :mod:`.calibration` (the whole table);
5. tool-centre frame [3.9, 3.10] from pendant and forward-kinematics poses — :mod:`.frames`.

Coplanar teach points (pendant teach points sharing one x) are solved when a rough position of
the point (``near_mm``) picks the side; a robot may measure only some points (its points, no
{G}, a note). Published matrices with the axes as rows (the thesis's eq 3.14) convert to ours
in :mod:`.published`.

The maths (``multilateration``, ``frames``, ``calibration``, ``synthetic``) is numpy in, numpy
out, metres and radians. The shell: ``config`` (dualbase.yaml), ``tables`` (the CSV inputs,
millimetres and degrees converted at that boundary), ``results`` (output tables, Parquet),
``report`` (Markdown, PNG), ``recording`` (Rerun), ``run`` (``run``, ``summary_text``) and
``cli`` (the click ``command``).
"""
