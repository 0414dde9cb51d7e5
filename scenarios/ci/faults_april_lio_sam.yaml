# april_lio_sam (the factor graph with AprilTag factors, no GNSS after the alignment) under
# scheduled faults, on the gates' open-sky orchard with the LiDAR on, tags on the trellis
# every 5 m at 0.8 m (below the leaves) and the left camera at 5 Hz, under field realism:
# the LiDAR dark for 3 s, then the robot lifted 1 m forward (a kidnap the next tag sees).
# What the gate holds: the blackout is seen within 1.5 s and misleads nothing, the kidnap is
# seen (the LiDAR registration refuses the sweep across it, the next tags disagree) and its
# estimate is misleading only until then, no collision. Measured, seeds 0 / 1 (2026-12-23):
# blackout seen in 1.0 / 1.1 s; kidnap seen in 0.1 s, misleading 0.08 s, the graph cut where
# the sweep was refused and back within 4 cm 1.5 s after it (before, the stated covariance
# covered it only because the odometry-scale term grew with all the distance driven, and the
# estimate stayed 1 m off to the end of the run).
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
