"""The oracle: ground truth as the estimate, to score planners and controllers alone.

It is the one component that receives :class:`~nav_stack.messages.GroundTruthPose`: the
simulator delivers truth only to localizers that set ``uses_ground_truth = True``. It is not a
navigation method; a run with it measures what the rest of the stack does with a perfect
estimate.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nav_stack.messages import GroundTruthPose, NavContext, PoseEstimate


class OracleLocalizer:
    """Answers the latest ground-truth pose it was fed (mode ``oracle``; ``lost`` before)."""

    name = "oracle"
    uses_ground_truth = True

    def __init__(self, context: NavContext) -> None:
        self.context = context
        self._truth: GroundTruthPose | None = None

    def reset(self) -> None:
        """Forget the last pose."""
        self._truth = None

    def update(self, message: Any) -> None:
        """Keep ground-truth poses (newer than the last); ignore sensor messages."""
        if isinstance(message, GroundTruthPose) and (
            self._truth is None or message.stamp_s >= self._truth.stamp_s
        ):
            self._truth = message

    def estimate(self) -> PoseEstimate | None:
        """The truth, with zero covariance."""
        truth = self._truth
        if truth is None:
            return None
        return PoseEstimate(
            truth.stamp_s,
            np.array(truth.position_m, dtype=float),
            np.array(truth.quat_wxyz, dtype=float),
            np.zeros((6, 6)),
            "oracle",
            np.array(truth.linear_velocity_mps, dtype=float),
        )

    @property
    def mode(self) -> str:
        """``oracle`` once it has a pose."""
        return "lost" if self._truth is None else "oracle"
