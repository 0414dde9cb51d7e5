# KISS-ICP's local map in kiss_icp_ins: at most 20 points a voxel (KISS-ICP's default) or 10
# (kiss_icp_ins's, lidar_ins.KISS_INS_MAX_POINTS_PER_VOXEL), paired over ten orchards of the
# study's closed canopy. The runs' table is tables/kiss_voxel.csv (results.csv of
#   orchard-sim sweep scenarios/papers/sift_icp_ins/kiss_voxel.yaml --out results/kiss_voxel
# about 35 minutes on 2 cores).
base: orchard.yaml
grid:
  nav.localizer: [kiss_icp_ins]
  nav.localizer_params.max_points_per_voxel: [20, 10]
  seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
timeout_s: 1800
