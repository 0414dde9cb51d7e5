# The tag study's spacing test in a greenhouse-like scene: narrow rows (3.5 m), near-vertical
# supports and a sparse canopy high up that the LiDAR sees through (a structured, almost bare
# scene), otherwise as orchard.yaml; brackets every 3, 5, 7 and 10 m, five seeds each.
base: orchard.yaml
runs:
  - orchard.row_spacing_m: 3.5
    orchard.trellis.y_angle_deg: 8.0
    orchard.trellis.top_height_m: 2.5
    orchard.canopy.clusters_per_m: 0.5
    orchard.canopy.start_height_m: 1.8
    orchard.canopy.porosity: 1.0
grid:
  orchard.tags.spacing_m: [3.0, 5.0, 7.0, 10.0]
  seed: [0, 1, 2, 3, 4]
timeout_s: 1800
