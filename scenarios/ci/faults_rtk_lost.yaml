# gnss_ins_ekf when the RTK corrections stop for 10 s (a base station's radio out of reach),
# on the gates' open-sky orchard under field realism. The receiver goes on with standalone
# fixes that are metres off; the filter leaves rtk at once, states metres, and the controller
# stands still while the estimate vouches for less than it needs to drive an alley (the
# follower's max_position_sd_m, 0.5 m), until RTK is fixed again and the doubt of the float
# fixes it followed in between has faded. Without that stop the robot drove on through the
# outage on an estimate it said was metres uncertain (issue 17: 10 collisions in the orchard
# of tests/nav/test_ins.py). Measured (seeds 0, 1): detect 0.02 s, never misleading, no silent
# error, recovered 19.1 / 22.9 s after the corrections return, standing still 28 / 33 % of
# the run (102.7 / 108 s instead of 77 s), no collision.
name: faults_rtk_lost
scenario: base/small_open_sky.yaml
seeds: [0, 1]
set:
  nav.localizer: gnss_ins_ekf
  faults:
    - {kind: rtk_lost, start_s: 20.0, duration_s: 10.0}
timeout_s: 300
criteria:
  - {metric: collisions, op: "==", bound: 0, over: max}
  - {metric: completion, op: ">=", bound: 0.999, over: each}
  - {metric: fault0_rtk_lost_detect_s, op: "<", bound: 0.3, over: each}
  - {metric: fault0_rtk_lost_misleading_s, op: "<=", bound: 0.25, over: each}
  - {metric: fault0_rtk_lost_silent_error, op: "<", bound: 0.1, over: each}
  - {metric: fault0_rtk_lost_recover_s, op: "<", bound: 30.0, over: each}
  - {metric: control_hold_fraction, op: ">", bound: 0.1, over: each}
