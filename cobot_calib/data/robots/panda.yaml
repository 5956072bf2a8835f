# Franka Emika Panda, standard DH (METHOD.md §1) [2.15-2.17]: ^{i-1}T_i = Rz(theta+q) Tz(d) Tx(a) Rx(alpha).
# Equivalent to Franka's published Craig table (panda_craig.yaml); frame 7 is the flange.
# Units: m, rad, rad/s, N·m (effort: Franka's published torque limits). At q = 0 the flange is at (0.088, 0, 0.926).
# Franka Hand TCP: flange -> Rz(-pi/4) -> +0.1034 m along z, i.e. tool point [0, 0, 0.1034].
robot: panda
convention: standard_dh
joints:
  - {name: joint1, type: revolute, a: 0.0, alpha: -1.5707963267948966, d: 0.333, theta: 0.0, limits: [-2.8973, 2.8973], max_velocity: 2.175, effort: 87.0}
  - {name: joint2, type: revolute, a: 0.0, alpha: 1.5707963267948966, d: 0.0, theta: 0.0, limits: [-1.7628, 1.7628], max_velocity: 2.175, effort: 87.0}
  - {name: joint3, type: revolute, a: 0.0825, alpha: 1.5707963267948966, d: 0.316, theta: 0.0, limits: [-2.8973, 2.8973], max_velocity: 2.175, effort: 87.0}
  - {name: joint4, type: revolute, a: -0.0825, alpha: -1.5707963267948966, d: 0.0, theta: 0.0, limits: [-3.0718, -0.0698], max_velocity: 2.175, effort: 87.0}
  - {name: joint5, type: revolute, a: 0.0, alpha: 1.5707963267948966, d: 0.384, theta: 0.0, limits: [-2.8973, 2.8973], max_velocity: 2.61, effort: 12.0}
  - {name: joint6, type: revolute, a: 0.088, alpha: 1.5707963267948966, d: 0.0, theta: 0.0, limits: [-0.0175, 3.7525], max_velocity: 2.61, effort: 12.0}
  - {name: joint7, type: revolute, a: 0.0, alpha: 0.0, d: 0.107, theta: 0.0, limits: [-2.8973, 2.8973], max_velocity: 2.61, effort: 12.0}
tool_points: [[0.0, 0.0, 0.0]]   # flange centre; sessions override it (e.g. a marker tool or a ball)
# Body moved by each joint, for gravity torques (joint compliance, METHOD.md §5): mass (kg) and centre
# of mass (m) in the base frame with every joint at q = 0, lumped from example-robot-data 6.0.0's
# panda.urdf (Apache-2.0; joint 7 carries link7, the hand and the fingers).
inertials:
  joint1: {mass: 4.970684, com: [0.003875, 0.002081, 0.28538]}
  joint2: {mass: 0.646926, com: [-0.003141, 0.003495, 0.36172]}
  joint3: {mass: 3.228604, com: [0.027518, 0.039252, 0.582498]}
  joint4: {mass: 3.587895, com: [0.02933, -0.027454, 0.753419]}
  joint5: {mass: 1.225946, com: [-0.011953, 0.041065, 0.994563]}
  joint6: {mass: 1.666555, com: [0.060149, 0.010517, 1.018883]}
  joint7: {mass: 1.495522, com: [0.089721, -0.00136, 0.932515]}
