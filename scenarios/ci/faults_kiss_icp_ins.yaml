# kiss_icp_ins (the LiDAR-inertial filter a user would pick) under scheduled faults, in the
# ICP study's home (the gates' dense canopy) under field realism: GNSS gone for 25 s from 6 s
# so that the LiDAR carries the filter, and meanwhile the LiDAR's driver frozen for 2 s (its
# last sweep republished with fresh stamps), the LiDAR dark for 3 s, the IMU knocked
# (20 m/s^2, 3 rad/s for 0.1 s), then its biases stepped for good (0.1 m/s^2 forward,
# 0.01 rad/s about z). What the gate holds: each LiDAR fault is seen within 1 s (the filter
# drops the frozen sweeps and says dead_reckoning), no LiDAR fault or knock makes an
# estimate misleading or costs a silent error, the bias step's silent error stays under
# 0.2 m, and the robot touches nothing. (The outage's detection is not held: under this
# canopy RTK comes and goes, and on seed 1 the filter was already without it at 6 s.)
# Measured, seeds 0 and 1 (2026-12-22): frozen and dark seen in 0.4 s, the bias step 0.02 s
# misleading at 0.13 m on seed 0, nothing on seed 1; see the closing notes of issue 17.
name: faults_kiss_icp_ins
scenario: base/small_dense_canopy.yaml
seeds: [0, 1]
set:
  nav.localizer: kiss_icp_ins
  # RTK from power-on (the operator waits for the fixed light before driving off), so that
  # the faults find the filter aligned and driving.
  realism.gnss.time_to_first_fix_s: 0.0
  realism.gnss.rtk_convergence_s: 0.0
  faults:
    - {kind: gnss_outage, start_s: 6.0, duration_s: 25.0}
    - {kind: frozen, sensor: lidar, start_s: 9.0, duration_s: 2.0}
    - {kind: lidar_blackout, start_s: 14.0, duration_s: 3.0}
    - {kind: imu_spike, start_s: 20.0, accel_mps2: [20.0, 0.0, 0.0], gyro_radps: [0.0, 0.0, 3.0]}
    # The biases jump and stay (a knock, a temperature step): 0.1 m/s^2 forward, 0.01 rad/s.
    - {kind: imu_bias_step, start_s: 23.0, accel_mps2: [0.1, 0.0, 0.0], gyro_radps: [0.0, 0.0, 0.01]}
timeout_s: 600
criteria:
  - {metric: collisions, op: "==", bound: 0, over: max}
  - {metric: fault0_gnss_outage_misleading_s, op: "==", bound: 0, over: max}
  - {metric: fault1_frozen_detect_s, op: "<", bound: 1.0, over: each}
  - {metric: fault1_frozen_misleading_s, op: "==", bound: 0, over: max}
  - {metric: fault1_frozen_silent_error, op: "==", bound: 0, over: max}
  - {metric: fault2_lidar_blackout_detect_s, op: "<", bound: 1.0, over: each}
  - {metric: fault2_lidar_blackout_misleading_s, op: "==", bound: 0, over: max}
  - {metric: fault3_imu_spike_misleading_s, op: "==", bound: 0, over: max}
  - {metric: fault3_imu_spike_silent_error, op: "==", bound: 0, over: max}
  - {metric: fault4_imu_bias_step_misleading_s, op: "<=", bound: 0.1, over: max}
  - {metric: fault4_imu_bias_step_silent_error, op: "<", bound: 0.2, over: max}
