# The orchard of the ICP study ("agricultural vehicle navigation positioning and obstacle
# avoidance based on ICP": SIFT-ICP registration fused with micro-inertial navigation): a
# closed canopy, where the leaves of neighbouring rows almost meet over the alley and RTK is
# lost for long stretches, so LiDAR registration and the INS must carry the robot. Rows 4.5 m
# apart, trees 3 m apart, dense leaf clusters from 1 m up; a 16-line LiDAR (C16 pattern), RTK
# GNSS, IMU and wheel encoders on the Scout. The route: down alley 0, back up alley 1, down
# alley 2, with the two headland turns.
name: sift_icp_ins
seed: 0
orchard:
  n_rows: 4
  trees_per_row: 14
  row_spacing_m: 4.5
  tree_spacing_m: 3.0
  missing_tree_probability: 0.03
  tree:
    height_m: 3.2
  trellis:
    y_angle_deg: 35.0
    top_height_m: 3.2
    wire_heights_m: [1.2, 1.8, 2.4, 3.0]
  canopy:
    clusters_per_m: 5.0
    cluster_radius_m: 0.45
    porosity: 0.15
  terrain:
    roughness_m: 0.02
robot:
  speed_mps: 1.0
route:
  alleys: [0, 1, 2]
sensors:
  lidar:
    preset: c16
nav:
  localizer: sift_icp_ins
  controller: pure_pursuit
  # The study measures each localizer's error along the whole route (its robot drove it):
  # the controller's stop on a doubtful estimate (README, Integrity) would hide the drift.
  controller_params: {max_position_sd_m: null}
sim:
  max_duration_s: 400.0
# Field realism: the robot knows only its spec sheets and calibration (see README, Realism).
realism:
  profile: field
