# NDT's home: a dense canopy that blocks RTK. Three rows of eight 3.5 m trees with thick leaf
# clusters; one alley. The first run of each seed maps the orchard (cached).
name: small_dense_canopy
orchard:
  n_rows: 3
  trees_per_row: 8
  missing_tree_probability: 0.0
  tree:
    height_m: 3.5
  canopy:
    clusters_per_m: 5.0
    cluster_radius_m: 0.4
    porosity: 0.15
robot:
  speed_mps: 1.0
route:
  alleys: [0]
sim:
  max_duration_s: 80.0
# Field realism: the robot knows only its spec sheets and calibration (see README, Realism).
realism:
  profile: field
