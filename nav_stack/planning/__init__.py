"""Planning: the vector map the robot is given, paths, and the planners that make them."""
