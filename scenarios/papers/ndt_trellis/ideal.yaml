# The comparison (RTK alone and RTK + NDT, orchards 0-2; NDT alone gives RTK + NDT's numbers
# wherever no match fails, as in every field run) under the ideal profile:
# the robot handed the simulator's own truths, as every run was before field realism. For
# the report's "ideal" column, beside the field run and the study's figures.
base: orchard.yaml
grid:
  nav.localizer: [rtk_only, ndt]
  seed: [0, 1, 2]
runs:
  - {realism.profile: ideal}
timeout_s: 1800
