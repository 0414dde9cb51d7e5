# RTK-initialised NDT on the trellis map in its home conditions (dense canopy), under field
# realism: the NDT study's band, lateral < 5 cm with SD < 2 cm, heading to the path < 1 degree
# (the study's heading measure); the estimate's own heading error bounded from the field run
# (0.05-0.23 deg over 2 seeds) with margin.
name: ndt_dense_canopy
scenario: base/small_dense_canopy.yaml
seeds: [0, 1]
set:
  nav.localizer: ndt
timeout_s: 600
criteria:
  - {metric: loc_lateral_mean, op: "<", bound: 0.05, over: each}
  - {metric: loc_lateral_sd, op: "<", bound: 0.02, over: mean}
  - {metric: tracking_heading_mean, op: "<", bound: 1.0, over: mean}
  - {metric: loc_heading_mean, op: "<", bound: 0.5, over: mean}
  # Under field realism the receiver needs ~12 s from power-on to RTK fixed and the localizer
  # waits for it standing ("lost"): of a 44 s run, NDT carries 56-67 % (field runs, 2 seeds).
  - {metric: loc_mode_lidar_fraction, op: ">", bound: 0.45, over: each}
  - {metric: completion, op: ">=", bound: 0.999, over: each}
  - {metric: collisions, op: "==", bound: 0, over: max}
