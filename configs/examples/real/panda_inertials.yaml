# Written once from example-robot-data's panda.urdf (see source); read by make_sessions.py.
source:
  package: example-robot-data 6.0.0 (PyPI wheel example_robot_data-6.0.0-0-py3-none-any.whl)
  file: cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf
  sha256: 63792d2679f22c4e41cda2c4d9d903644e628970ad0656b9eec8485113941555
  upstream: https://github.com/frankaemika/franka_ros/tree/noetic-devel/franka_description
  license: Apache-2.0 (panda_description/LICENSE in the wheel)
description: 'Franka Panda body masses (kg) and centres of mass (m) per joint, for gravity torques: each joint''s
  body lumps every link rigidly attached to it (joint 7: panda_link7 + panda_hand + both fingers); centres of mass
  in panda_link0 with every joint at q = 0, through the URDF''s own joint origins (identical to the MUKCa panda_upstream.urdf''s).
  The MUKCa ball and its mount are not included (no mass given upstream).'
frame: panda_link0, q = 0
joints:
  panda_joint1:
    mass: 4.970684
    com:
    - 0.003875
    - 0.002081
    - 0.28538
  panda_joint2:
    mass: 0.646926
    com:
    - -0.003141
    - 0.003495
    - 0.36172
  panda_joint3:
    mass: 3.228604
    com:
    - 0.027518
    - 0.039252
    - 0.582498
  panda_joint4:
    mass: 3.587895
    com:
    - 0.02933
    - -0.027454
    - 0.753419
  panda_joint5:
    mass: 1.225946
    com:
    - -0.011953
    - 0.041065
    - 0.994563
  panda_joint6:
    mass: 1.666555
    com:
    - 0.060149
    - 0.010517
    - 1.018883
  panda_joint7:
    mass: 1.495522
    com:
    - 0.089721
    - -0.00136
    - 0.932515
