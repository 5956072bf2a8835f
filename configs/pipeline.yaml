# Default pipeline config (DESIGN.md §5) for the recordings of `pipeline simulate`.
# Generated from configs/simulation.yaml (seed 20240514) by
#   pipeline simulate --config configs/simulation.yaml --pipeline-config configs/pipeline.yaml
# The socket distances are the simulator's true ones (m); a test checks them.
robot: panda
datasets:
  P1:
    method: closed_chain
    sessions: [sph_P1_r1, sph_P1_r2, sph_P1_r3, sph_P1_r4, sph_P1_r5]
    repeat_by: repetition
  P2:
    method: closed_chain
    sessions: [sph_P2_r1, sph_P2_r2, sph_P2_r3, sph_P2_r4, sph_P2_r5]
    repeat_by: repetition
  P3:
    method: closed_chain
    sessions: [sph_P3_r1, sph_P3_r2, sph_P3_r3, sph_P3_r4, sph_P3_r5]
    repeat_by: repetition
  Pall:
    method: closed_chain
    sessions: [sph_P1_r1, sph_P1_r2, sph_P1_r3, sph_P1_r4, sph_P1_r5, sph_P2_r1, sph_P2_r2, sph_P2_r3, sph_P2_r4, sph_P2_r5, sph_P3_r1, sph_P3_r2, sph_P3_r3, sph_P3_r4, sph_P3_r5]
    repeat_by: repetition
    distances:
      - {points: [P1, P2], value: 0.836660027}
      - {points: [P1, P3], value: 0.841130192}
      - {points: [P2, P3], value: 1.10792599}
  RSA:
    method: mocap
    sessions: [rsa]
  GEO:
    method: geometric
    sessions: [circles]
validation: [RSA, grid, Pall]
