# pipeline design --config configs/examples/design/socket_p3.yaml --out reports/design/P3
# Null-space self-motion at the socket P3 of configs/simulation.yaml (ball on the flange).
robot: panda
kind: socket
n: 500
candidates: 2000
seed: 1
tool: [[0.0, 0.0, 0.105]]          # the ball centre in the flange frame (m)
socket: [0.35, -0.35, -0.05]       # P, base frame (m)
trajectory: {speed_fraction: 0.2, stop_s: 1.0, rate_hz: 100}
