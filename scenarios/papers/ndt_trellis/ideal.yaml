# The comparison (RTK alone, NDT alone, RTK + NDT, orchards 0-2) under the ideal profile:
# the robot handed the simulator's own truths, as every run was before field realism. For
# the report's "ideal" column, beside the field run and the study's figures.
base: orchard.yaml
grid:
  nav.localizer: [rtk_only, ndt_only, ndt]
  seed: [0, 1, 2]
runs:
  - {realism.profile: ideal}
timeout_s: 1800
