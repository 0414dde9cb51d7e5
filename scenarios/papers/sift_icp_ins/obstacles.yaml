# The ICP study's obstacle avoidance in its orchard (closed canopy, rows 4.5 m apart, the
# three-alley route at 1 m/s, field realism): a fruit bin beside the lane in alley 0 (room to
# pass on one side), a fallen branch reaching 1.6 m into alley 1 from its left row (room on
# the other side), and a person crossing alley 2 back and forth (4 s at each row, out of the
# alley), yielded to. The obstacle-avoiding local planner over each LiDAR localizer the
# project has, five orchards (seeds). Every run is driven a second time without the obstacles
# for time_lost_s.
base: obstacles_course.yaml
grid:
  nav.localizer: [kiss_icp_ins, sift_icp_ins, ndt, lio_sam]
  seed: [0, 1, 2, 3, 4]
timeout_s: 2400
