# Recording simulator (`pipeline simulate`, docs/simulate.md). Every knob of the simulated
# world; units SI (m, rad, s) unless a key says _deg / _ppm / _hz. Schema:
# cobot_calib/simulate/config.py (unknown keys are errors). Presets at the end override parts
# of this file: `--small` (tests, a few seconds), `--preset exact` (all noise off).
seed: 20240514          # one seed for everything; each session has its own stream from it
robot: panda            # nominal robot (a name: the project's configs/robots/, else cobot_calib/data/robots/)
workers: 2              # processes writing sessions in parallel (output does not depend on it)

true_robot:             # true robot = nominal DH table + Gaussian errors (1 sigma)
  length_sigma: 0.0005      # m, on every a_i and d_i
  angle_sigma_deg: 0.05     # on every alpha_i
  offset_sigma_deg: 0.05    # joint offsets theta_i
  compliance: null          # rad/N·m per joint: a compliant truth (q_eff = q + c·tau(q), the robot's
                            # inertials); null = rigid. Preset `compliant` sets one.

tool:                   # marker tool on the flange = Motive rigid body "Tool"; ball for spheres
  body_name: Tool
  markers:                  # nominal marker centres in the flange frame (DH frame 7), m
    - [0.060, 0.000, 0.050]
    - [-0.030, 0.055, 0.070]
    - [-0.040, -0.045, 0.060]
    - [0.015, -0.020, 0.110]
  marker_sigma: 0.0003      # true layout = nominal + this error per coordinate (m)
  ball: [0.0, 0.0, 0.105]   # nominal ball centre, flange frame (sphere sessions)
  ball_sigma: 0.0003        # true ball = nominal + this error per coordinate (m)
  create_configuration: [0.0, -0.4, 0.0, -2.0, 0.0, 1.7, 0.785]   # arm pose when the body was
                            # defined in Motive: body axes = world axes then, origin = centroid

base:                   # plate on the mobile base = Motive rigid body "Base" (markers M1..M6)
  body_name: Base
  plate_markers:            # (x, y) in the base plane z = 0 of the robot base frame, m
    M1: [0.26, 0.21]
    M2: [0.24, -0.19]
    M5: [-0.31, -0.23]
    M6: [-0.28, 0.25]
  hole_spacing: 0.30        # M3, M4 in the precision holes: (-b, -/+ spacing/2, 0)
  b: 0.10                   # true offset of the base origin from the holes' midpoint along x0 [3.3]
  world:                    # where the platform stands in the mocap world (before sway)
    position: [1.6, 0.42, -0.9]   # world coordinates (Y up: 0.42 m above the floor)
    yaw_deg: 35.0               # about the world up axis
    tilt_deg: [0.15, -0.10, 0.0]  # floor not level (rotation vector, deg, base frame)
    relocate_position_sigma: 0.25 # m, the platform is parked elsewhere for every take
    relocate_yaw_sigma_deg: 15.0

sway:                   # base sways with the arm's gravity moment + slow drift
  enabled: true
  link_masses: [4.97, 0.65, 3.23, 3.59, 1.23, 1.67, 0.74]   # kg, lumped at DH frame origins 1..7
  tool_mass: 0.8            # kg at the flange
  compliance_deg_per_Nm: 6.0e-4   # tilt per N m of moment (arm moments 10-70 N m -> 0.01-0.04 deg)
  pivot_depth: 0.40         # m, the tilt pivots about a point this far below the base origin
  natural_frequency_hz: 2.5 # suspension resonance: fast moves of the lower links make it ring
  damping_ratio: 0.15
  drift_position_sigma: 3.0e-5    # m, slow random drift (Gauss-Markov)
  drift_angle_sigma_deg: 0.003
  drift_time_constant_s: 20.0

mocap:                  # OptiTrack (Motive CSV export, format 1.23)
  rate: 240.0               # Hz (capture = export rate)
  up_axis: y                # Motive default Y up; z for a Z-up calibration
  length_units: Millimeters # or Centimeters, Meters
  decimals: 6               # Motive writes 6
  float32: true             # Motive's values are single precision
  quality_statistics: true  # Mean Marker Error (rigid body) and Marker Quality columns
  line_ending: crlf         # Motive on Windows; lf possible
  noise_sigma: 1.0e-4       # m, per coordinate per frame
  occlusion:
    tool_rate: 0.05         # gaps per tool marker per second
    base_rate: 0.01         # gaps per base marker per second
    mean_duration_s: 0.25   # exponential gap length
    base_block_rate: 0.0    # events per second hiding several base markers at once (the arm in front of the plate)
    base_block_markers: 2   # markers of M1-M6 hidden per event (drawn at random)
    base_block_duration_s: 0.5  # mean (exponential) length of such an occlusion
  spike_rate: 0.005         # single-frame jumps per labelled marker per second
  spike_magnitude: [0.002, 0.02]  # m
  swap_rate: 0.005          # label swaps per rigid body per second
  swap_duration_s: [0.05, 0.5]
  unlabeled_probability: 0.2      # chance that a gap shows the marker as "Unlabeled NNNN"
  stray_markers: 2          # reflections per take (Unlabeled), random place near the robot
  stray_duration_s: [0.5, 5.0]
  pre_roll_s: 2.0           # robot static before the motion starts / after it ends
  post_roll_s: 1.0
  capture_start: "2024-05-14 14:31:07.250"   # first take; the next ones 7 minutes apart

robot_log:              # robot clock: t_robot = offset + (1 + drift) * t_mocap
  rate: 1000.0              # Hz of the robot's own clock
  encoder_noise_rad: 5.0e-6 # white noise on every reading
  dropped_per_minute: 3.0   # bursts of 1-3 missing samples
  offset_s: [2.0, 8.0]      # uniform; the robot clock runs ahead of the mocap clock
  drift_ppm: [10.0, 50.0]   # |drift| uniform, random sign
  start_lead_s: [0.3, 1.5]  # the log starts (and ends) this much before (after) the take
  decimals: 8               # rad digits in joints.csv
  formats: [csv]            # csv and/or mcap (ROS 2 bag folder joints_bag/, sensor_msgs/JointState);
                            # session.yaml names the first
  topic: /joint_states

circles:                # C-trajectory (session "circles")
  enabled: true
  joints: [1, 2, 3, 4, 5, 6, 7]
  home: [0.0, -0.4, 0.0, -2.0, 0.0, 1.7, 0.785]   # the good configuration the others hold
  speed_fraction: 0.1       # of the joint's max speed during the sweep
  range_fraction: 0.9       # of the joint's range, centred on mid-range
  ramp_s: 1.0               # smooth speed ramps of the sweep
  transfer_speed_fraction: 0.8    # moves to the start of a sweep and back home
  pause_s: 0.5

random:                 # R-trajectory (session "rsa")
  enabled: true
  count: 80
  speed_fraction: 0.6       # peak joint speed of the point-to-point moves
  stop_s: 1.0               # static window at each configuration
  margin_fraction: 0.08     # of each range kept from the limits
  min_height: 0.10          # m, tool origin above the base plane
  min_radius: 0.30          # m, tool origin from the joint-1 axis

grid:                   # G-trajectory (session "grid"): 2 x 7 x 3 = 42 points, 0.2 / 0.3 m apart
  enabled: true
  x: [0.25, 0.45]
  y: [-0.6, -0.4, -0.2, 0.0, 0.2, 0.4, 0.6]
  z: [0.15, 0.45, 0.75]
  speed_fraction: 0.5
  stop_s: 1.0

sphere:                 # sphere sessions sph_<P>_r<k>: ball in a socket, self-motion [3.18]
  enabled: true
  points:                   # true socket centres in the base frame, m
    P1: [0.50, 0.00, 0.70]
    P2: [0.00, 0.60, 0.40]
    P3: [0.35, -0.35, -0.05]  # low, beside the platform: poor q2/q3 coverage (thesis Fig. 4.7)
  repetitions: 5
  duration_s: 60.0
  redraw_s: 2.0             # random joint velocity redrawn every ...
  blend_s: 0.5              # ... and blended in smoothly
  speed_rad_s: 0.7          # fastest joint of the self-motion
  integration_rate: 200.0   # Hz; resampled to the robot rate (cubic spline + Newton projection)
  limit_margin_fraction: 0.08     # joint-limit barrier zone (of each range)
  socket_play_sigma: 3.0e-4 # m per axis, ball-in-socket play (smooth random)
  socket_play_time_constant_s: 0.5
  start_spread_rad: 0.6     # start pose: IK from seed + this random spread
  seed_configuration: [0.0, -0.4, 0.0, -2.0, 0.0, 1.7, 0.785]

presets:
  small:                # tests: a few seconds, every kind of session, all artefacts still on;
    workers: 1          # the same session names as the default set (configs/pipeline.yaml runs)
    circles: {joints: [1, 2, 3, 4, 5, 6, 7], range_fraction: 0.5, speed_fraction: 0.3}
    random: {count: 4}
    grid: {limit: 4}
    sphere: {repetitions: 5, duration_s: 8.0, speed_rad_s: 1.0}   # 5 x 8 s = 40 s per socket
    mocap: {pre_roll_s: 0.5, post_roll_s: 0.5}
  occluded:             # base markers hidden together (tests the auxiliary base frame [3.6-3.8])
    mocap:
      occlusion: {base_block_rate: 0.5, base_block_markers: 2, base_block_duration_s: 0.5}
  compliant:            # a compliant true robot (joint compliance under gravity, METHOD.md §5),
    true_robot:         # a few times the Panda's published joint stiffness: 0.1-0.6 mm at the tool
      compliance: [0.0, 0.0003, 0.0002, 0.0003, 0.0005, 0.0005, 0.0]
  exact:                # all noise off, more digits: files reproduce the truth to < 1e-9 m
    mocap:
      noise_sigma: 0.0
      occlusion: {tool_rate: 0.0, base_rate: 0.0}
      spike_rate: 0.0
      swap_rate: 0.0
      unlabeled_probability: 0.0
      stray_markers: 0
      decimals: 9           # mm with 9 decimals = 1e-12 m
      float32: false
    robot_log: {encoder_noise_rad: 0.0, dropped_per_minute: 0.0, decimals: 12}
    sphere: {socket_play_sigma: 0.0}
