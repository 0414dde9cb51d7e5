# The study's speed test: RTK + NDT localisation and pure pursuit at 0.5, 1.0 and 1.5 m/s.
base: orchard.yaml
grid:
  robot.speed_mps: [0.5, 1.0, 1.5]
  seed: [0, 1, 2, 3, 4]
timeout_s: 1800
