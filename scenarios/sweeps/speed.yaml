# The NDT study's speed test on the demo orchard: pure pursuit at three speeds, five seeds.
base: ../demo.yaml
grid:
  robot.speed_mps: [0.5, 1.0, 1.5]
  seed: [0, 1, 2, 3, 4]
timeout_s: 900
