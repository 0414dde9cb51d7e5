# A commercial block: 60 rows of 180 pear trees at 6 m x 3 m (10,800 trees, about 20 ha),
# the size issue 14 asks the simulator to run at the speed of 400 trees. The robot covers
# two alleys in the middle of the block (540 m each) and the U-turn between them.
#
# MuJoCo holds only the trunks, posts and brackets in the 20 m tiles around the robot
# (sim.physics_tiling: auto tiles an orchard of more than 2,000 trees); the LiDAR and the
# GNSS cast their rays against the whole block. Tags are off: the tag36h11 family has 587
# ids and a block this size has thousands of brackets.
#
#   orchard-sim run scenarios/scale/block_20ha.yaml --out results/block_20ha
name: block_20ha
seed: 0
orchard:
  n_rows: 60
  trees_per_row: 180
  row_spacing_m: 6.0
  tree_spacing_m: 3.0
  tags:
    enabled: false
  terrain:
    roughness_m: 0.02
route:
  alleys: [29, 30]
sim:
  max_duration_s: 1500   # the route is 1,090 m
nav:
  localizer: gnss_ins_ekf
  planner: serpentine
  controller: pure_pursuit
realism:
  profile: field
