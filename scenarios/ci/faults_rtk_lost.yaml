# gnss_ins_ekf when the RTK corrections stop for 10 s (a base station's radio out of reach),
# on the gates' open-sky orchard under field realism. The receiver goes on with standalone
# fixes that are metres off; the filter leaves rtk at once, states metres, and the controller
# stands still while the estimate vouches for less than it needs to drive an alley (the
# follower's max_position_sd_m, 0.5 m), until RTK is fixed again and the doubt of the float
# fixes it followed in between has faded. Without that stop the robot drove on through the
# outage on an estimate it said was metres uncertain (issue 17: 10 collisions in the orchard
# of tests/nav/test_ins.py). No unscheduled correction-link outage (field realism draws one
# every 300 s on average): one that came at 64 s in seed 1 (2026-12-24, the trajectory of a
# changed EKF) added 30 s of standalone fixes, the robot stood for them as it should, and
# ran out of the scenario's 120 s; the scheduled outage is this gate's subject, as in
# faults_gnss_ins_ekf. Measured (seeds 0, 1; 2026-12-24): detect 0.02 s, never misleading,
# no silent error, recovered 9.8 / 13.3 s after the corrections return, standing still 22 /
# 25 % of the run (95.2 / 98.6 s instead of 77 s), no collision, NEES 1.18 / 1.65.
name: faults_rtk_lost
scenario: base/small_open_sky.yaml
seeds: [0, 1]
set:
  nav.localizer: gnss_ins_ekf
  realism.gnss.link_outage_rate_per_s: 0.0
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
