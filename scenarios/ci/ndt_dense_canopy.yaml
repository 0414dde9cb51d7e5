# RTK-initialised NDT on the trellis map in its home conditions (dense canopy): the NDT
# study's band, lateral < 5 cm with SD < 2 cm, heading < 1 degree.
name: ndt_dense_canopy
scenario: base/small_dense_canopy.yaml
seeds: [0, 1]
set:
  nav.localizer: ndt
timeout_s: 600
criteria:
  - {metric: loc_lateral_mean, op: "<", bound: 0.05, over: each}
  - {metric: loc_lateral_sd, op: "<", bound: 0.02, over: mean}
  - {metric: loc_heading_mean, op: "<", bound: 1.0, over: mean}
  - {metric: loc_mode_lidar_fraction, op: ">", bound: 0.9, over: each}
  - {metric: completion, op: ">=", bound: 0.999, over: each}
  - {metric: collisions, op: "==", bound: 0, over: max}
