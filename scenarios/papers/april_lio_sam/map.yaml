# The tag study's map-accuracy test: the orchard of orchard.yaml with four rows, mapped by
# `orchard-sim map --method M` down alley 0, up alley 1 and down alley 2 (the mapping drive
# is driven by the GNSS/INS stack at 1 m/s; the mapper rides along on the same messages).
# Methods compared (make tag-study): lio_sam (no GNSS, no tags), april_lio_sam (tags),
# lio_sam_gnss (RTK factors) and ndt (the NDT study's mapper, georeferenced to RTK).
name: april_lio_sam_map
seed: 0
orchard:
  n_rows: 4
  trees_per_row: 12
  tags:
    height_m: 0.8
route:
  alleys: [0, 1, 2]
sensors:
  camera:
    enabled: true
    mount: left
    rate_hz: 5.0
nav:
  localizer: april_lio_sam
  controller: pure_pursuit
sim:
  max_duration_s: 400.0
# Field realism: the robot knows only its spec sheets and calibration (see README, Realism).
# The start point is surveyed and fixed at once (no time to first fix, no RTK convergence).
realism:
  profile: field
  gnss:
    time_to_first_fix_s: 0.0
    rtk_convergence_s: 0.0
