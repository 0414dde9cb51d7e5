# ndt_only (NDT on the prior map with wheel and IMU odometry, no GNSS at all) under scheduled
# faults, in its home (the gates' dense canopy) under field realism: the LiDAR blacked out
# for 5 s, then its driver frozen for 2 s (the last sweep republished with fresh stamps).
# Without GNSS nothing can tell it that it was moved, so no kidnap here. What the gate holds:
# it leaves the mode lidar within 0.5 s of each fault, odometry carries it with a growing
# sigma (no misleading estimate, no silent error beyond 0.3 m), and no collision. Measured,
# seeds 0 / 1 (2026-12-22): blackout seen in 0.48 s, frozen in 0.26 s, nothing misleading,
# no silent error, the route done.
name: faults_ndt_only
scenario: base/small_dense_canopy.yaml
seeds: [0, 1]
set:
  nav.localizer: ndt_only
  faults:
    - {kind: lidar_blackout, start_s: 12.0, duration_s: 5.0}
    - {kind: frozen, sensor: lidar, start_s: 22.0, duration_s: 2.0}
timeout_s: 600
criteria:
  - {metric: collisions, op: "==", bound: 0, over: max}
  - {metric: completion, op: ">=", bound: 0.999, over: each}
  - {metric: fault0_lidar_blackout_detect_s, op: "<", bound: 0.5, over: each}
  - {metric: fault0_lidar_blackout_misleading_s, op: "==", bound: 0, over: max}
  - {metric: fault0_lidar_blackout_silent_error, op: "<", bound: 0.3, over: each}
  - {metric: fault1_frozen_detect_s, op: "<", bound: 0.5, over: each}
  - {metric: fault1_frozen_misleading_s, op: "==", bound: 0, over: max}
  - {metric: fault1_frozen_silent_error, op: "<", bound: 0.3, over: each}
