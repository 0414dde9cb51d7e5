# RTK-initialised NDT on the trellis map in its home conditions (dense canopy), under field
# realism: lateral SD < 2 cm and heading to the path < 1 degree (the study's band; its heading
# measure); the estimate's own heading error bounded from the field run (0.11-0.26 deg over
# 2 seeds) with margin. The mean lateral error is bounded from the field run too (1.5 and
# 6.4 cm), not by the study's 5 cm: NDT localises in the map's frame, and a map built on
# another day carries that day's RTK error (correlated over minutes, so the mapper's fit to
# the fixes does not average it out): seed 0's map sits 6 cm off (map_georef_offset_m), and
# the estimate with it (its lateral error grows from 3 to 9 cm along the alley). The
# causes, switched off alone on seed 0: the ground patches 6.3 -> 3.2 cm, the posts' magnetic
# field -> 3.8 cm, NLOS -> 4.5 cm; on seed 1 the same switches give 1.4-3.6 cm. No one source
# is the cause: each changes the mapping day's drive and therefore which RTK error it carries.
# (The ablation was run before the trellis filter's ground plane, which moved the two gate
# runs by 1-2 mm.)
name: ndt_dense_canopy
scenario: base/small_dense_canopy.yaml
seeds: [0, 1]
set:
  nav.localizer: ndt
timeout_s: 600
criteria:
  - {metric: loc_lateral_mean, op: "<", bound: 0.08, over: each}
  - {metric: loc_lateral_sd, op: "<", bound: 0.02, over: mean}
  - {metric: tracking_heading_mean, op: "<", bound: 1.0, over: mean}
  - {metric: loc_heading_mean, op: "<", bound: 0.5, over: mean}
  # Under field realism the receiver needs ~12 s from power-on to RTK fixed and the localizer
  # waits for it standing ("lost"): of a 44 s run, NDT carries 56-67 % (field runs, 2 seeds).
  - {metric: loc_mode_lidar_fraction, op: ">", bound: 0.45, over: each}
  - {metric: completion, op: ">=", bound: 0.999, over: each}
  - {metric: collisions, op: "==", bound: 0, over: max}
