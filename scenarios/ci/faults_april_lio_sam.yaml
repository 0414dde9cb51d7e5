# april_lio_sam (the factor graph with AprilTag factors, no GNSS after the alignment) under
# scheduled faults, on the gates' open-sky orchard with the LiDAR on, tags on the trellis
# every 5 m at 0.8 m (below the leaves) and the left camera at 5 Hz, under field realism:
# the LiDAR dark for 3 s, then the robot lifted 1 m forward (a kidnap the next tag sees).
# What the gate holds: the blackout is seen within 1.5 s and misleads nothing, the kidnap is
# seen (the next tags disagree) and its estimate is misleading only until they pull the
# graph over, no collision. Measured, seeds 0 / 1 (2026-12-22): blackout seen in 0.9 / 1.0
# s, kidnap in 1.7 s, nothing misleading, no silent error.
name: faults_april_lio_sam
scenario: base/small_open_sky.yaml
seeds: [0, 1]
set:
  nav.localizer: april_lio_sam
  sensors.lidar.enabled: true
  sensors.camera.enabled: true
  sensors.camera.mount: left
  sensors.camera.rate_hz: 5.0
  orchard.tags.height_m: 0.8
  orchard.tags.spacing_m: 5.0
  # One 33 m alley with the camera on the tags of the row to its left (the tests' tag alley):
  # the tags, not the route's turn, are what is gated.
  orchard.trees_per_row: 12
  route.alleys: [0]
  sim.max_duration_s: 45.0
  realism.gnss.time_to_first_fix_s: 0.0
  realism.gnss.rtk_convergence_s: 0.0
  faults:
    - {kind: lidar_blackout, start_s: 12.0, duration_s: 3.0}
    - {kind: kidnap, start_s: 22.0, offset_m: [1.0, 0.0]}
timeout_s: 900
criteria:
  - {metric: collisions, op: "==", bound: 0, over: max}
  - {metric: fault0_lidar_blackout_detect_s, op: "<", bound: 1.5, over: each}
  - {metric: fault0_lidar_blackout_misleading_s, op: "==", bound: 0, over: max}
  - {metric: fault0_lidar_blackout_silent_error, op: "==", bound: 0, over: max}
  - {metric: fault1_kidnap_detect_s, op: "<", bound: 3.0, over: each}
  - {metric: fault1_kidnap_misleading_s, op: "<=", bound: 0.5, over: each}
