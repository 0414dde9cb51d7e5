# What the NDT study reports, for `orchard-sim report FOLDER --reference study.yaml`.
# Each row: a metric, the grid points it applies to (name=value parts of the grid-point
# label, or a list of alternatives; empty for all), the study's statement, and a bound the
# simulated mean is compared with ("<": below it; "~": within 50 % of it).
title: NDT + RTK in a Y-trellis pear orchard (the study's figures)
rows:
  - {metric: loc_lateral_mean, grid: ["localizer=ndt", "localizer=ndt_only", "speed_mps=1"], study: "< 5 cm (NDT, RTK+NDT)", op: "<", bound: 0.05}
  - {metric: loc_lateral_sd, grid: ["localizer=ndt", "localizer=ndt_only", "speed_mps=1"], study: "SD < 2 cm", op: "<", bound: 0.02}
  # The study's heading figure is the robot's (IMU) heading against the planned path's
  # direction, not the estimate's error against the truth (loc_heading_*, which the study
  # could not measure): tracking_heading_* is the matching measure.
  - {metric: tracking_heading_mean, grid: ["localizer=ndt", "localizer=ndt_only", "speed_mps=1"], study: "heading to the path < 1°", op: "<", bound: 1.0}
  - {metric: tracking_heading_sd, grid: ["localizer=ndt", "localizer=ndt_only", "speed_mps=1"], study: "SD < 0.6°", op: "<", bound: 0.6}
  - {metric: tracking_fixed_points_heading_mean, grid: ["localizer=ndt", "localizer=ndt_only", "speed_mps=1"], study: "fixed points: heading to the path < 1°", op: "<", bound: 1.0}
  - {metric: loc_lateral_mean, grid: "localizer=rtk_only", study: "< 3 cm in the open, hurt by canopy", op: "<", bound: 0.03}
  - {metric: loc_fixed_points_lateral_mean, grid: "", study: "fixed points: < 5 cm", op: "<", bound: 0.05}
  - {metric: tracking_lateral_mean, grid: "speed_mps=0.5", study: "8 cm at 0.5 m/s", op: "~", bound: 0.08}
  - {metric: tracking_lateral_mean, grid: "speed_mps=1", study: "3.5 cm at 1.0 m/s", op: "~", bound: 0.035}
  - {metric: tracking_lateral_mean, grid: "speed_mps=1.5", study: "7 cm at 1.5 m/s", op: "~", bound: 0.07}
