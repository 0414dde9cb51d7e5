# The tag study's spacing test in the orchard: brackets every 3, 5, 7 and 10 m along the
# rows, April-LIO-SAM without GNSS, five orchards (seeds) each.
base: orchard.yaml
grid:
  orchard.tags.spacing_m: [3.0, 5.0, 7.0, 10.0]
  seed: [0, 1, 2, 3, 4]
timeout_s: 1800
