# The study's three-way comparison of positioning methods (RTK alone, NDT alone, RTK + NDT),
# with the fixed-point test read along the way, five orchards (seeds). Each seed's orchard is
# mapped once by the mapping run first (cached).
base: orchard.yaml
grid:
  nav.localizer: [rtk_only, ndt_only, ndt]
  seed: [0, 1, 2, 3, 4]
timeout_s: 1800
