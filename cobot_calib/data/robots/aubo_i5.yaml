# AUBO-i5 (6 revolute joints, payload 5 kg, reach 886.5 mm), modified DH [Table 1.2], METHOD.md §1.
# Row i stores (a_{i-1}, alpha_{i-1}, d_i, theta_i) in m / rad; the thesis table in mm / deg:
#   i  a_{i-1}  alpha_{i-1}  d_i    theta_i
#   1    0        0          122     180
#   2    0      -90          121.5   -90
#   3  408      180            0       0
#   4  376      180            0     -90
#   5    0      -90          102.5     0
#   6    0       90           94       0
# All joints +-175 deg. At q = 0 the flange is at (0, -0.2155, 1.0085) m.
robot: aubo_i5
convention: modified_dh
joints:
  - {name: joint1, type: revolute, a: 0.0, alpha: 0.0, d: 0.122, theta: 3.141592653589793, limits: [-3.0543261909900767, 3.0543261909900767], max_velocity: 2.6179938779914944}
  - {name: joint2, type: revolute, a: 0.0, alpha: -1.5707963267948966, d: 0.1215, theta: -1.5707963267948966, limits: [-3.0543261909900767, 3.0543261909900767], max_velocity: 2.6179938779914944}
  - {name: joint3, type: revolute, a: 0.408, alpha: 3.141592653589793, d: 0.0, theta: 0.0, limits: [-3.0543261909900767, 3.0543261909900767], max_velocity: 2.6179938779914944}
  - {name: joint4, type: revolute, a: 0.376, alpha: 3.141592653589793, d: 0.0, theta: -1.5707963267948966, limits: [-3.0543261909900767, 3.0543261909900767], max_velocity: 2.6179938779914944}
  - {name: joint5, type: revolute, a: 0.0, alpha: -1.5707963267948966, d: 0.1025, theta: 0.0, limits: [-3.0543261909900767, 3.0543261909900767], max_velocity: 2.6179938779914944}
  - {name: joint6, type: revolute, a: 0.0, alpha: 1.5707963267948966, d: 0.094, theta: 0.0, limits: [-3.0543261909900767, 3.0543261909900767], max_velocity: 2.6179938779914944}
tool_points: [[0.0, 0.0, 0.0]]   # flange centre
