# Screw-tightening plan for the AUBO-i5 (METHOD.md §8; format in docs/plan.md).
# Robot base frame, SI units (m, rad). The robot stands on a mobile platform next to a table;
# the 600 x 500 x 500 mm part lies on the table, eight screws on its top face (z = 0.10 m),
# 60 mm inside its edges: screws 1-4 along y = +0.19, 5-8 back along y = -0.19, so the
# order 1 -> 8 -> 4 -> 5 -> 3 -> 6 -> 2 -> 7 crosses the part like a tightening pattern.
description: AUBO-i5 screw sequence on a 600 x 500 x 500 mm part (thesis Fig. 2.4)
scene:
  table: {min: [0.10, -0.70, -0.44], max: [1.10, 0.70, -0.40]}
  part:  {min: [0.20, -0.25, -0.40], max: [0.80, 0.25, 0.10]}     # 600 x 500 x 500 mm
  obstacles:
    platform: {min: [-0.45, -0.35, -0.60], max: [0.08, 0.35, -0.01]}   # mobile base under the robot
screws:
  1: [0.26, 0.19, 0.10]
  2: [0.42, 0.19, 0.10]
  3: [0.58, 0.19, 0.10]
  4: [0.74, 0.19, 0.10]
  5: [0.74, -0.19, 0.10]
  6: [0.58, -0.19, 0.10]
  7: [0.42, -0.19, 0.10]
  8: [0.26, -0.19, 0.10]
order: [1, 8, 4, 5, 3, 6, 2, 7]
tool:
  offset: [0.0, 0.0, 0.10]            # 100 mm screwdriver along the flange z axis
  rpy: [3.141592653589793, 0.0, 0.0]  # tool z axis pointing down: perpendicular to the top face
  approach_height: 0.05               # tip 50 mm above the screw plane while moving
step: 0.01                            # Cartesian interpolation step (m) [2.18-2.20]
home: [0.0, -0.26, 1.75, 0.44, 1.57, 0.0]   # rad (0, -15, 100, 25, 90, 0 deg): elbow up, tool down
collision:
  link_radius: 0.05
  tool_radius: 0.02
  spacing: 0.02
  check_step: 0.01
rrt:
  timeout: 2.0
speed:
  cartesian: 0.1
  joint_fraction: 0.25
