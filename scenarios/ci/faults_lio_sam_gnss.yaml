# lio_sam_gnss (the factor graph on LiDAR odometry, IMU pre-integration and RTK-fixed GNSS
# factors) under scheduled faults, on the gates' open-sky orchard with the LiDAR on, under
# field realism: the receiver's driver frozen for 2 s, the RTK corrections lost for 4 s,
# then, once the receiver has fixed again, the robot kidnapped 1 m along the row. What the
# gate holds: the frozen fixes and the lost corrections are seen (the mode leaves rtk) and
# never mislead; after the kidnap the graph states the disagreement at the next fix (its
# mode stays rtk: the fixes are there, the estimate is what is doubted), is misleading no
# longer than that takes, and is back on the fixes within 3 s; no collision.
# Measured, seeds 0 / 1 (2026-12-22): frozen fixes seen in 2.0 / 1.8 s (the mode waits for
# gnss_timeout_s), lost corrections in 0.02 s, neither misleading; the kidnap misleading
# 0.1 / 0.1 s, recovered in 1.4 / 1.5 s. Before the graph was cut where the robot was moved
# (LioSam._cut_chain) and iterated after the jump, 0.84 / 1.1 s misleading and 4.3 / 7.0 s
# to recover: the IMU factor across the move spread it over velocity and biases.
name: faults_lio_sam_gnss
scenario: base/small_open_sky.yaml
seeds: [0, 1]
set:
  nav.localizer: lio_sam_gnss
  sensors.lidar.enabled: true
  realism.gnss.time_to_first_fix_s: 0.0
  realism.gnss.rtk_convergence_s: 0.0
  faults:
    - {kind: frozen, sensor: gnss, start_s: 8.0, duration_s: 2.0}
    - {kind: rtk_lost, start_s: 13.0, duration_s: 4.0}
    # The receiver fixes again 5-8 s after corrections return; a kidnap before that, with
    # only float fixes (0.15 m stated, decimetres off), cannot be seen.
    - {kind: kidnap, start_s: 32.0, offset_m: [1.0, 0.0]}
timeout_s: 900
criteria:
  - {metric: collisions, op: "==", bound: 0, over: max}
  - {metric: fault0_frozen_detect_s, op: "<", bound: 2.5, over: each}
  - {metric: fault0_frozen_misleading_s, op: "==", bound: 0, over: max}
  - {metric: fault0_frozen_silent_error, op: "==", bound: 0, over: max}
  - {metric: fault1_rtk_lost_detect_s, op: "<", bound: 0.3, over: each}
  - {metric: fault1_rtk_lost_misleading_s, op: "==", bound: 0, over: max}
  - {metric: fault1_rtk_lost_silent_error, op: "==", bound: 0, over: max}
  - {metric: fault2_kidnap_misleading_s, op: "<=", bound: 0.15, over: max}
  - {metric: fault2_kidnap_recover_s, op: "<", bound: 3.0, over: each}
