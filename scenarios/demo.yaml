# A small Y-trellis pear orchard that runs in seconds: three rows of twelve trees, down
# alley 0, a U-turn in the headland, back up alley 1.
name: demo
seed: 0
orchard:
  n_rows: 3
  trees_per_row: 12
  row_spacing_m: 6.0
  tree_spacing_m: 3.0
  missing_tree_probability: 0.05
  tree:
    height_m: 3.0
  canopy:
    porosity: 0.35
  terrain:
    roughness_m: 0.02
robot:
  speed_mps: 1.0
route:
  alleys: [0, 1]
