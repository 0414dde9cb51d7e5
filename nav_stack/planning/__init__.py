"""Planning: the vector map the robot is given, paths, and the planners that make them."""

MAX_TURN_ALLEYS = 10
"""The farthest apart two alleys joined by a U-turn are (alley indices). A turn's length grows
with the distance crossed, so joining every alley to every other made a 60-row block's map
cubic in the rows (1.9 million lanes, 29 s to build and 27 s to save); a crossing of more than
ten alleys (60 m at 6 m spacing) is a transit along the headland, not a turn."""
