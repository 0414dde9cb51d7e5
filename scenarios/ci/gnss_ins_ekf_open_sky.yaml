# gnss_ins_ekf in its home conditions: RTK under an open sky. The NDT study's bar for RTK alone
# in the open is a lateral error under 3 cm; heading within 1 degree.
name: gnss_ins_ekf_open_sky
scenario: base/small_open_sky.yaml
seeds: [0, 1, 2]
set:
  nav.localizer: gnss_ins_ekf
  nav.controller: pure_pursuit
timeout_s: 300
criteria:
  - {metric: loc_lateral_mean, op: "<", bound: 0.03, over: mean}
  - {metric: loc_lateral_mean, op: "<", bound: 0.04, over: each}
  - {metric: loc_heading_mean, op: "<", bound: 1.0, over: mean}
  - {metric: tracking_lateral_mean, op: "<", bound: 0.05, over: mean}
  - {metric: completion, op: ">=", bound: 0.999, over: each}
  - {metric: collisions, op: "==", bound: 0, over: max}
