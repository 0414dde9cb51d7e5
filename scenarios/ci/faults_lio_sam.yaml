# lio_sam (the factor graph on LiDAR odometry and IMU pre-integration alone: the drift
# baseline) under scheduled faults, on the gates' open-sky orchard with the LiDAR on, under
# field realism: the IMU's driver frozen for 1 s, then the LiDAR dark for 3 s. With neither
# GNSS nor tags its sigma passes the controllers' 0.5 m within a row or so and the robot
# stands still (no completion bound here). What the gate holds: each fault is seen within
# 1 s, no estimate is misleading and none claims a mode it does not have, no collision.
# Measured, seeds 0 / 1 (2026-12-22): frozen IMU seen in 0.1 s, blackout in 0.4 s, nothing
# misleading, no silent error; the robot stood still 96 % of the run (its SD past 0.5 m).
name: faults_lio_sam
scenario: base/small_open_sky.yaml
seeds: [0, 1]
set:
  nav.localizer: lio_sam
  sensors.lidar.enabled: true
  realism.gnss.time_to_first_fix_s: 0.0
  realism.gnss.rtk_convergence_s: 0.0
  faults:
    - {kind: frozen, sensor: imu, start_s: 6.0, duration_s: 1.0}
    - {kind: lidar_blackout, start_s: 10.0, duration_s: 3.0}
timeout_s: 600
criteria:
  - {metric: collisions, op: "==", bound: 0, over: max}
  - {metric: fault0_frozen_detect_s, op: "<", bound: 1.0, over: each}
  - {metric: fault0_frozen_misleading_s, op: "==", bound: 0, over: max}
  - {metric: fault0_frozen_silent_error, op: "==", bound: 0, over: max}
  - {metric: fault1_lidar_blackout_detect_s, op: "<", bound: 1.0, over: each}
  - {metric: fault1_lidar_blackout_misleading_s, op: "==", bound: 0, over: max}
  - {metric: fault1_lidar_blackout_silent_error, op: "==", bound: 0, over: max}
