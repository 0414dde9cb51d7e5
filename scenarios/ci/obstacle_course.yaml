# Obstacle avoidance on the gates' orchard at 1.0 m/s, under field realism, with the
# obstacle-avoiding local planner over the GNSS/INS filter: a fruit bin beside the lane (passed
# with room), then a barrier across the whole alley that is taken away at 50 s (the robot stops
# and waits), then a person crossing the alley ahead of the robot (it yields). The gate holds
# what the issue asks: zero collisions with anything, the route completed, and the chassis
# kept clear of every obstacle. Zero is zero; the clearance bound is the detour's own margin
# (clearance_m 0.4) less the 10 cm the detector's 0.1 m outline cells and a sweep's motion
# can cost.
name: obstacle_course
scenario: base/obstacle_course.yaml
seeds: [0, 1]
timeout_s: 600
criteria:
  - {metric: collisions, op: "==", bound: 0, over: max}
  - {metric: completion, op: ">=", bound: 0.999, over: each}
  - {metric: min_clearance_obstacles, op: ">", bound: 0.3, over: each}
  - {metric: stops, op: ">=", bound: 1, over: each}
