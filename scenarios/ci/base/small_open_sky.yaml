# The gates' orchard: three rows of eight trees, leaves that let the sky through (porosity 1:
# trunks, posts and wires still block satellites), no LiDAR (no localizer gated here uses it).
name: small_open_sky
orchard:
  n_rows: 3
  trees_per_row: 8
  missing_tree_probability: 0.0
  canopy:
    porosity: 1.0
robot:
  speed_mps: 1.0
route:
  alleys: [0, 1]
sensors:
  lidar:
    enabled: false
sim:
  max_duration_s: 120.0
# Field realism: the robot knows only its spec sheets and calibration (see README, Realism).
realism:
  profile: field
