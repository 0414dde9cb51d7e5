# sift_icp_ins (the ICP study's registration: sweep-to-sweep ICP from the INS's guess, the
# coarse-to-fine SIFT-ICP when that fails) under the faults of faults_kiss_icp_ins.yaml, in
# the gates' dense canopy under field realism: GNSS gone for 25 s from 6 s so that the LiDAR
# carries the filter; meanwhile the LiDAR's driver frozen for 2 s, the LiDAR dark for 3 s,
# the IMU knocked (20 m/s^2, 3 rad/s for 0.1 s), then its biases stepped for good. What the
# gate holds: as for kiss_icp_ins, except that the bias step may mislead for up to 2 s
# (sweep-to-sweep registrations, 18 mm per sweep, learn a new accelerometer bias more slowly
# than KISS-ICP's local map), its silent error under 0.2 m.
# Measured, seeds 0 and 1 (2026-12-22): frozen and dark seen in 0.4 s, nothing misleading
# but the bias step: 1.06 / 1.50 s misleading at 0.12 m. Before voxel_first_points and the
# 0.5 s max_scan_gap_s, seed 0 was misleading 16 % of the run (1.4 m off after the frozen
# driver); see the closing notes of issue 17.
name: faults_sift_icp_ins
scenario: base/small_dense_canopy.yaml
seeds: [0, 1]
set:
  nav.localizer: sift_icp_ins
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
  - {metric: fault4_imu_bias_step_misleading_s, op: "<=", bound: 2.0, over: max}
  - {metric: fault4_imu_bias_step_silent_error, op: "<", bound: 0.2, over: max}
