# What the tag study reports, for `orchard-sim report FOLDER --reference study.yaml` (the
# spacing, spacing_greenhouse and speed sweeps). Each row: a metric, the grid points it
# applies to (name=value parts of the grid-point label), the study's statement, and a bound
# the simulated mean is compared with ("<": below it; "~": within 50 % of it). The map and
# detection figures are not sweep metrics: REPORT.md has them beside the study's.
title: April-LIO-SAM, tags along the rows (the study's figures)
rows:
  - {metric: loc_ate_horizontal_rmse, grid: "spacing_m=3", study: "RMSE 0.060 m at 3 m tag spacing", op: "~", bound: 0.060}
  - {metric: loc_ate_horizontal_rmse, grid: "spacing_m=5", study: "RMSE 0.069 m at 5 m", op: "~", bound: 0.069}
  - {metric: loc_ate_horizontal_rmse, grid: "spacing_m=7", study: "RMSE 0.084 m at 7 m", op: "~", bound: 0.084}
  - {metric: loc_ate_horizontal_rmse, grid: "spacing_m=10", study: "RMSE 0.098 m at 10 m", op: "~", bound: 0.098}
  - {metric: tracking_lateral_mean, grid: "speed_mps=0.2", study: "lateral deviation ~4-5 cm at 0.2-0.4 m/s", op: "~", bound: 0.045}
  - {metric: tracking_lateral_mean, grid: "speed_mps=0.4", study: "lateral deviation ~4-5 cm at 0.2-0.4 m/s", op: "~", bound: 0.045}
  - {metric: tracking_heading_mean, grid: "speed_mps=0.2", study: "heading deviation ~2 deg", op: "~", bound: 2.0}
  - {metric: tracking_heading_mean, grid: "speed_mps=0.4", study: "heading deviation ~2 deg", op: "~", bound: 2.0}
