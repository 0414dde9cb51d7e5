"""ROS 2 bags: a run written as rosbag2 (MCAP), and the nav stack run on a recorded bag."""
