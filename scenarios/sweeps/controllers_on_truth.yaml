# Both controllers on the oracle (ground truth as the estimate): the controllers alone.
base: ../ci/base/small_open_sky.yaml
grid:
  nav.localizer: [oracle]
  nav.controller: [pure_pursuit, lqr]
  seed: [0, 1]
timeout_s: 300
