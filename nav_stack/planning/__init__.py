"""Planning: the vector map the robot is given, paths, and the planners that make them."""

from __future__ import annotations

import itertools
from collections.abc import Iterable

MAX_TURN_ALLEYS = 10
"""The farthest apart two alleys joined by a U-turn are (alley indices). A turn's length grows
with the distance crossed, so joining every alley to every other made a 60-row block's map
cubic in the rows (1.9 million lanes, 29 s to build and 27 s to save); a crossing of more than
ten alleys (60 m at 6 m spacing) is a transit along the headland, not a turn."""


def check_turns(alleys: Iterable[int]) -> None:
    """Raise ValueError (one line) if two consecutive ``alleys`` are farther apart than a U-turn.

    The scenario's route and the serpentine planner both check with it.
    """
    for a, b in itertools.pairwise(alleys):
        if abs(a - b) > MAX_TURN_ALLEYS:
            raise ValueError(
                f"alleys {a} and {b} are {abs(a - b)} apart: the vector map's U-turns join "
                f"alleys at most {MAX_TURN_ALLEYS} apart (cover the alleys between)"
            )
