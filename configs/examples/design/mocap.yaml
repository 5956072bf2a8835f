# pipeline design --config configs/examples/design/mocap.yaml --out reports/design/mocap
# Mocap poses (marker tool on the flange) inside the cameras' volume, above the table (z > 0).
robot: panda
kind: mocap
n: 80
candidates: 2000
seed: 1
tool: [[0.0, 0.0, 0.06]]           # marker-tool origin in the flange frame (m)
camera_volume: {min: [-0.2, -0.7, 0.1], max: [0.9, 0.7, 1.2]}   # base frame (m)
floor_z: 0.0
coverage: {enforce: true}
trajectory: {speed_fraction: 0.25, stop_s: 2.0, rate_hz: 100}
