# The orchard of the NDT study ("orchard navigation based on fusion of 3D SLAM and point-cloud
# positioning", a Y-trellis pear orchard): rows 6 m apart, trees 3 m apart in the row, about
# 3 m tall, trained on a Y-trellis; a 16-line LiDAR (Leishen C16 pattern), RTK GNSS, IMU and
# wheel encoders on the Scout. The route is the three-row mapping run: down alley 0, back up
# alley 1, down alley 2.
name: ndt_trellis
seed: 0
orchard:
  n_rows: 4
  trees_per_row: 14
  row_spacing_m: 6.0
  tree_spacing_m: 3.0
  missing_tree_probability: 0.03
  tree:
    height_m: 3.0
  canopy:
    porosity: 0.3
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
  localizer: ndt
  controller: pure_pursuit
  # The study measures each localizer's error along the whole route (its robot drove it):
  # the controller's stop on a doubtful estimate (README, Integrity) would hide the drift.
  controller_params: {max_position_sd_m: null}
sim:
  max_duration_s: 400.0
# Field realism: the robot knows only its spec sheets and calibration (see README, Realism).
realism:
  profile: field
