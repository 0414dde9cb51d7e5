# A small Y-trellis pear orchard that runs in seconds: three rows of twelve trees. The
# navigation stack aligns its GNSS/INS filter standing still, then covers alley 0, U-turns in
# the headland and comes back up alley 1 by pure pursuit on the surveyed vector map.
name: demo
seed: 0
orchard:
  n_rows: 3
  trees_per_row: 12
  row_spacing_m: 6.0
  tree_spacing_m: 3.0
  missing_tree_probability: 0.05
  tree:
    height_m: 3.0
  canopy:
    porosity: 0.35
  terrain:
    roughness_m: 0.02
robot:
  speed_mps: 1.0
route:
  alleys: [0, 1]
nav:
  localizer: gnss_ins_ekf
  planner: serpentine
  controller: pure_pursuit
# Field realism: the robot knows only its spec sheets and calibration (see README, Realism).
realism:
  profile: field
