# gnss_ins_ekf under scheduled faults, on the gates' open-sky orchard under field realism: a
# 10 s GNSS outage in alley 0 (the receiver publishes fixes without a solution), then the
# robot lifted 2 m forward in alley 1 (a kidnap: no sensor feels it). What the gate holds
# is what issue 17 asks of a localizer that knows when it is wrong: it says so at once
# (the mode leaves rtk within 0.3 s), it never states a covariance its error breaks for
# longer than it takes the next fix to arrive (misleading <= 0.25 s: a kidnap is invisible
# until then), it drives on without touching anything and finishes the route. The outage
# is covered by dead reckoning with a sigma that grows with the distance driven. Seed 1's
# receiver comes back in float, and its first fixed fix moves the estimate a tenth of the
# way: the stated SD had fallen to 2 cm at once (misleading one fix interval, 0.1 s, at
# 0.12 m: the bounds were 0.15 m and 0.11 s); since the float fixes' correlated error is
# carried in the stated covariance until the fixed fixes have moved it out
# (GnssInsEkf._carry_correlated, 2026-12-24), nothing misleads, and the bounds say so. No
# unscheduled correction-link outage (field realism draws one every 300 s on average): with
# one at 73 s the follower held the robot for the rest of the run (standalone fixes state
# 2.5 m), which is faults_rtk_lost's business, not this gate's. The kidnap's first 0.1 s
# cannot be seen (the silent error there is the kidnap itself), so it is bounded by the
# misleading time instead. Measured, seeds 0 / 1 (2026-12-24): outage seen in 0.02 s,
# misleading 0 / 0 s, silent error 0 / 0, recovered 8.5 / 12.1 s; kidnap seen in 0.12 s,
# misleading 0.1 s, recovered 11.0 s (the code before: outage misleading 0 / 0.1 s at
# 0.12 m on the same runs).
name: faults_gnss_ins_ekf
scenario: base/small_open_sky.yaml
seeds: [0, 1]
set:
  nav.localizer: gnss_ins_ekf
  realism.gnss.link_outage_rate_per_s: 0.0
  faults:
    - {kind: gnss_outage, start_s: 20.0, duration_s: 10.0}
    - {kind: kidnap, start_s: 55.0, offset_m: [2.0, 0.0]}
timeout_s: 300
criteria:
  - {metric: collisions, op: "==", bound: 0, over: max}
  - {metric: completion, op: ">=", bound: 0.999, over: each}
  - {metric: fault0_gnss_outage_detect_s, op: "<", bound: 0.3, over: each}
  - {metric: fault0_gnss_outage_silent_error, op: "<", bound: 0.05, over: each}
  - {metric: fault0_gnss_outage_misleading_s, op: "<=", bound: 0.05, over: each}
  - {metric: fault0_gnss_outage_recover_s, op: "<", bound: 20.0, over: each}
  - {metric: fault1_kidnap_detect_s, op: "<", bound: 0.3, over: each}
  - {metric: fault1_kidnap_misleading_s, op: "<=", bound: 0.25, over: each}
  - {metric: fault1_kidnap_recover_s, op: "<", bound: 12.0, over: each}
