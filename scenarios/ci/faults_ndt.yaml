# RTK + NDT under scheduled faults, in its home (the gates' dense canopy) under field
# realism: the LiDAR blacked out for 5 s (sweeps with no returns), then the robot lifted 3 m
# forward, one tree spacing, where NDT matches the next trees as well as it matched these
# (a periodic row: the case that slipped 6.3 m silently in the ICP study's sweep). The gate
# holds that NDT leaves the mode lidar within 0.5 s of the blackout and is carried by
# odometry with a growing sigma (no silent error beyond 0.3 m), that RTK-fixed fixes that
# NDT cannot explain move it back within 1.5 s of the kidnap, its estimate misleading no
# longer than 0.3 s meanwhile, and no collision. Bounds from the field runs with margin.
name: faults_ndt
scenario: base/small_dense_canopy.yaml
seeds: [0, 1]
set:
  nav.localizer: ndt
  faults:
    - {kind: lidar_blackout, start_s: 16.0, duration_s: 5.0}
    - {kind: kidnap, start_s: 27.0, offset_m: [3.0, 0.0]}
timeout_s: 600
criteria:
  - {metric: collisions, op: "==", bound: 0, over: max}
  - {metric: completion, op: ">=", bound: 0.999, over: each}
  - {metric: fault0_lidar_blackout_detect_s, op: "<", bound: 0.5, over: each}
  - {metric: fault0_lidar_blackout_silent_error, op: "<", bound: 0.3, over: each}
  - {metric: fault1_kidnap_detect_s, op: "<", bound: 1.5, over: each}
  - {metric: fault1_kidnap_misleading_s, op: "<=", bound: 0.3, over: each}
