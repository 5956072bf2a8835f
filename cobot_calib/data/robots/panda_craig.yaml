# Franka Emika Panda, Franka's published modified (Craig) DH table (METHOD.md §1) [1.1]:
# ^{i-1}T_i = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i + q_i) Tz(d_i); row i stores (a_{i-1}, alpha_{i-1}, d_i, theta_i).
# The flange row of the table (d = 0.107) is the fixed tool_frame after joint 7. Units: m, rad.
robot: panda_craig
convention: modified_dh
joints:
  - {name: joint1, type: revolute, a: 0.0, alpha: 0.0, d: 0.333, theta: 0.0, limits: [-2.8973, 2.8973], max_velocity: 2.175, effort: 87.0}
  - {name: joint2, type: revolute, a: 0.0, alpha: -1.5707963267948966, d: 0.0, theta: 0.0, limits: [-1.7628, 1.7628], max_velocity: 2.175, effort: 87.0}
  - {name: joint3, type: revolute, a: 0.0, alpha: 1.5707963267948966, d: 0.316, theta: 0.0, limits: [-2.8973, 2.8973], max_velocity: 2.175, effort: 87.0}
  - {name: joint4, type: revolute, a: 0.0825, alpha: 1.5707963267948966, d: 0.0, theta: 0.0, limits: [-3.0718, -0.0698], max_velocity: 2.175, effort: 87.0}
  - {name: joint5, type: revolute, a: -0.0825, alpha: -1.5707963267948966, d: 0.384, theta: 0.0, limits: [-2.8973, 2.8973], max_velocity: 2.61, effort: 12.0}
  - {name: joint6, type: revolute, a: 0.0, alpha: 1.5707963267948966, d: 0.0, theta: 0.0, limits: [-0.0175, 3.7525], max_velocity: 2.61, effort: 12.0}
  - {name: joint7, type: revolute, a: 0.088, alpha: 1.5707963267948966, d: 0.0, theta: 0.0, limits: [-2.8973, 2.8973], max_velocity: 2.61, effort: 12.0}
tool_frame: [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.107], [0.0, 0.0, 0.0, 1.0]]
tool_points: [[0.0, 0.0, 0.107]]   # flange centre in frame 7
