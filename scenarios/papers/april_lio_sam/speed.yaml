# The tag study's navigation test: April-LIO-SAM driving the alley at 0.2 and 0.4 m/s (the
# 0.3 m/s runs are spacing.yaml's 5 m runs: the same scenario), lateral and heading deviation
# of the robot from the path, five orchards each.
base: orchard.yaml
grid:
  robot.speed_mps: [0.2, 0.4]
  seed: [0, 1, 2, 3, 4]
timeout_s: 1800
