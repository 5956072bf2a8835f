# Dual-robot base calibration (pipeline dualbase), see docs/dualbase.md.
# Example data written by make_example.py (seeded synthetic ground truth).
table: measurements.csv        # relative to this file; --table overrides it
robots:                        # the first robot is the reference base B1
  - name: abb
    description: ABB IRB 1600 (B1)
  - name: kuka
    description: KUKA (B2), facing B1 across the platform
geometry:                      # calibration points in {G} [3.15], millimetres
  z1_mm: 450.0                 # p1 = (0, 0, z1)
  z2_mm: 150.0                 # p2 = (0, 0, z2)
  x3_mm: 300.0                 # p3 = (x3, 0, 0)
groups: [A, B]                 # compared for repeatability [4.7-4.12]
fit:
  noise_mm: 0.1                # expected 1 sigma of a rope length
  loss: soft_l1                # robust loss of the first fit
  f_scale: 3.0                 # robust scale, multiples of noise_mm
  gross_k: 5.0                 # gross error: |residual| > gross_k x robust sigma (MAD) ...
  gross_floor_mm: 0.5          # ... and > this floor
  coplanar_tol: 0.001          # teach points coplanar below this singular-value ratio
