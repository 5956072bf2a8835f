# Dual-robot base calibration on the thesis's own protocol (pipeline dualbase), see
# docs/dualbase.md. Example data written by make_example.py (seeded synthetic ground truth).
# kuka's teach points were taught on the pendant at one x, so they are coplanar: each
# calibration point fits the rope lengths on either side of that plane. near_mm, a rough
# position of the point in kuka's base (here: read off the cell's CAD to ~20 mm), picks the
# side. ur, beside the plate, reached only p1 and p2: its points and their repeatability are
# reported, with a note, but no {G}.
table: pendant_measurements.csv
robots:                        # the first robot is the reference base B1
  - name: abb
    description: ABB IRB 1600 (B1), teach points spread over a volume
  - name: kuka
    description: KUKA (B2), pendant teach points at one x
    near_mm:                   # rough positions in kuka's base (mm), from CAD
      p1: [1590, -80, 430]
      p2: [1570, -110, 150]
      p3: [1270, -150, 0]
  - name: ur
    description: cobot beside the plate, reached p1 and p2 only
geometry:                      # calibration points in {G} [3.15], millimetres
  z1_mm: 450.0                 # p1 = (0, 0, z1)
  z2_mm: 150.0                 # p2 = (0, 0, z2)
  x3_mm: 300.0                 # p3 = (x3, 0, 0)
groups: [A, B]                 # compared for repeatability [4.7-4.12]
