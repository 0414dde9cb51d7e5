# The orchard of the tag study ("agricultural autonomous positioning and navigation based on
# LIO-SAM and AprilTag fusion"): a Y-trellis pear orchard with AprilTags (36h11, 16 cm) on
# vertical brackets along the rows, a tag facing each alley, every 5 m. LIO-SAM's factor graph
# takes reprojection factors on the surveyed tags in place of GNSS factors: no fix reaches the
# localizer after the start (the robot is aligned on a surveyed start point with RTK, as the
# study initialises its map frame). The tags hang at 0.8 m, below the lowest leaves at 1 m;
# the camera on the Scout's left side (0.54 m up) looks square across the alley at the tags
# of the row beside it. The route: down alley 0 at 0.3 m/s (the study's middle speed).
name: april_lio_sam
seed: 0
orchard:
  n_rows: 3
  trees_per_row: 12
  tags:
    height_m: 0.8
route:
  alleys: [0]
robot:
  speed_mps: 0.3
sensors:
  camera:
    enabled: true
    mount: left
    rate_hz: 5.0
nav:
  localizer: april_lio_sam
  controller: pure_pursuit
  # The study measures each localizer's error along the whole route (its robot drove it):
  # the controller's stop on a doubtful estimate (README, Integrity) would hide the drift.
  controller_params: {max_position_sd_m: null}
sim:
  max_duration_s: 300.0
# Field realism: the robot knows only its spec sheets and calibration (see README, Realism).
# The start point is surveyed and fixed at once (no time to first fix, no RTK convergence).
realism:
  profile: field
  gnss:
    time_to_first_fix_s: 0.0
    rtk_convergence_s: 0.0
