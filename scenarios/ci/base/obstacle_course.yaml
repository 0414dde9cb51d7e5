# The obstacle course of the gates: alley 0 of a three-row orchard (rows 6 m apart), a bin
# beside the lane, a barrier across the alley taken away at 50 s, a person crossing from 57 s (under field
# realism the robot waits ~12 s for RTK fixed before it moves).
name: obstacle_course
orchard:
  n_rows: 3
  trees_per_row: 14
  missing_tree_probability: 0.0
robot:
  speed_mps: 1.0
route:
  alleys: [0]
sensors:
  camera:
    enabled: false
nav:
  localizer: gnss_ins_ekf
  local_planner: obstacle_avoidance
sim:
  max_duration_s: 150.0
obstacles:
  - {kind: bin, alley: 0, along_m: 9.0, offset_m: 0.6}
  - {kind: box, alley: 0, along_m: 21.0, size_m: [0.5, 4.6, 1.0], remove_s: 50.0}
  - kind: person
    alley: 0
    along_m: 31.5
    offset_m: -4.0
    path: [{along_m: 31.5, offset_m: 4.0}]
    start_s: 57.0
# Field realism: the robot knows only its spec sheets and calibration (see README, Realism).
realism:
  profile: field
