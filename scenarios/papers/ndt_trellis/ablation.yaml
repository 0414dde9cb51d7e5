# Which error source moves which figure: RTK + NDT under field realism, then with each source
# switched off alone, and under the ideal profile; two orchards (seeds 0 and 4: the best and
# the worst field map of the comparison). Each variant's mapping drive is its own (the map
# depends on the realism), built once and cached.
base: orchard.yaml
grid:
  seed: [0, 4]
runs:
  - {realism.profile: field}
  - {realism.extrinsics.enabled: false}
  - {realism.wheels.enabled: false}
  - {realism.imu.enabled: false}
  - {realism.gnss.enabled: false}
  - {realism.clocks.enabled: false}
  - {realism.lidar.enabled: false}
  - {realism.mapping_day.enabled: false}
  - {realism.orchard_changes.enabled: false}
  - {realism.wind.enabled: false}
  - {realism.ground.enabled: false}
  - {realism.profile: ideal}
timeout_s: 1800
