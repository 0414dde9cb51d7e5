"""Inertial navigation alone: strapdown mechanisation of the IMU after an RTK alignment.

The ICP study's micro-inertial navigation without its LiDAR aiding, and the floor every other
localizer must beat: the filter of :class:`~nav_stack.localization.gnss_ins_ekf.GnssInsEkf`
aligns at a standstill on the first RTK-fixed fix (roll and pitch from gravity, yaw from the
magnetometer, the gyro bias from the mean rate), then integrates specific force and angular
rate (less the biases it started with) and takes nothing else: no fix, no wheel speed. A
consumer MEMS IMU's residual accelerometer bias (a few mg) grows into metres of position
error within tens of seconds; the mode is ``dead_reckoning`` while the filter's own
horizontal sigma stays under ``lost_sigma_m``, then ``lost``.
"""

from __future__ import annotations

from nav_stack.localization.gnss_ins_ekf import GnssInsEkf
from nav_stack.messages import GnssFix, WheelOdometry


class InsOnlyLocalizer(GnssInsEkf):
    """Strapdown INS after alignment (module docstring); the filter's parameters."""

    name = "ins_only"

    def _on_wheels(self, message: WheelOdometry) -> None:
        if self.aligned:
            return  # no wheel aiding once navigating
        super()._on_wheels(message)  # standstill detection for the alignment

    def _on_gnss(self, fix: GnssFix) -> None:
        if self.aligned:
            return  # the first fix aligned the filter; after that, inertial only
        super()._on_gnss(fix)
