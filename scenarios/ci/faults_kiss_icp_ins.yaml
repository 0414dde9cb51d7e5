# kiss_icp_ins (the LiDAR-inertial filter a user would pick) under scheduled faults, in the ICP study's home (the gates'
# dense canopy) under field realism: GNSS gone for 25 s from 6 s so that the LiDAR carries
# the filter, and meanwhile the LiDAR's driver frozen for 2 s (its last sweep republished
# with fresh stamps), the LiDAR dark for 3 s, and the IMU knocked (20 m/s^2, 3 rad/s for
# 0.1 s). What the gate holds: the mode leaves rtk at the first fix without a solution, each
# LiDAR fault is seen within 1 s (the filters drop the frozen sweeps and say
# dead_reckoning), and no fault makes an estimate misleading or costs a silent error, nor
# does the robot touch anything. Measured, seeds 0 and 1: see the closing note of issue 17.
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
timeout_s: 600
criteria:
  - {metric: collisions, op: "==", bound: 0, over: max}
  - {metric: fault0_gnss_outage_detect_s, op: "<", bound: 0.3, over: each}
  - {metric: fault1_frozen_detect_s, op: "<", bound: 1.0, over: each}
  - {metric: fault1_frozen_misleading_s, op: "==", bound: 0, over: max}
  - {metric: fault1_frozen_silent_error, op: "==", bound: 0, over: max}
  - {metric: fault2_lidar_blackout_detect_s, op: "<", bound: 1.0, over: each}
  - {metric: fault2_lidar_blackout_misleading_s, op: "==", bound: 0, over: max}
  - {metric: fault3_imu_spike_misleading_s, op: "==", bound: 0, over: max}
  - {metric: fault3_imu_spike_silent_error, op: "==", bound: 0, over: max}
