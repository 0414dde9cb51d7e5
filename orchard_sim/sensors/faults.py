"""Scheduled sensor faults: what a scenario's ``faults:`` do to the readings.

Each fault acts on the readings *sampled* within its window ``[start_s, start_s +
duration_s)`` (the ideal sampling time, before the driver's clock error):

- ``gnss_outage``: no satellite reaches the antenna; the receiver keeps publishing fixes of
  quality NONE, loses its RTK fix and must find it again afterwards (its time to fix).
- ``rtk_lost``: no corrections; standalone (SINGLE) solutions with their metre-level error,
  and the fix found again afterwards.
- ``lidar_blackout``: sweeps with no returns; ``lidar_sector``: no returns within a sector of
  azimuth (mud on the window). What each remaining point hit is kept beside it.
- ``imu_spike`` / ``imu_bias_step``: an offset added to specific force and angular rate.
- ``encoder_stuck``: one wheel's count stops; the counts it misses stay missed (a counter
  that did not count), so the wheel's cumulative count lags from then on.
- ``frozen``: the sensor's driver republishes its last reading before the window, with the
  fresh stamp of each sample (stale content that a stamp check cannot see).

The GNSS faults act inside the receiver model (:class:`~orchard_sim.sensors.gnss.Gnss`), so
its fix state follows them; the others transform the reading after the sensor made it. The
sensors' random streams are drawn as without the fault, so a run with a fault equals the run
without it up to the fault's start. The kidnap moves the robot itself
(:meth:`orchard_sim.sim.loop.Simulation.displace`), not a reading.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from nav_stack.geometry import wrap_angle
from nav_stack.messages import ImuSample, LidarScan, WheelOdometry
from orchard_sim.config import WHEEL_NAMES_IN_ORDER, FaultConfig, fault_sensor
from orchard_sim.sensors.gnss import Gnss
from orchard_sim.sensors.lidar import LidarLabels
from orchard_sim.sim.scheduler import Later


def _keep_points(scan: LidarScan, labels: Any, keep: np.ndarray) -> tuple[LidarScan, Any]:
    """The scan (and its labels) with only the points where ``keep`` is True."""
    scan = dataclasses.replace(
        scan,
        points_m=scan.points_m[keep],
        range_m=scan.range_m[keep],
        ring=scan.ring[keep],
        azimuth_rad=scan.azimuth_rad[keep],
        time_offset_s=scan.time_offset_s[keep],
        intensity=None if scan.intensity is None else scan.intensity[keep],
    )
    if isinstance(labels, LidarLabels):
        labels = LidarLabels(labels.category[keep], labels.element[keep])
    return scan, labels


def _restamped(reading: Any, stamp_s: float) -> Any:
    if isinstance(reading, Later):
        return reading.then(lambda r: dataclasses.replace(r, stamp_s=stamp_s))
    return dataclasses.replace(reading, stamp_s=stamp_s)


class SensorFaults:
    """The scenario's sensor faults, applied to each reading as it is made.

    Args:
        faults: The scenario's ``faults`` (kidnaps are skipped: they move the robot).
    """

    def __init__(self, faults: Sequence[FaultConfig]) -> None:
        self.faults = tuple(f for f in faults if f.kind != "kidnap")
        self._on: dict[str, tuple[FaultConfig, ...]] = {}
        for fault in self.faults:
            name = fault_sensor(fault)
            assert name is not None
            self._on[name] = (*self._on.get(name, ()), fault)
        self.reset()

    def reset(self) -> None:
        """Forget the last readings and the counts missed (a new run)."""
        self._last: dict[str, tuple[Any, Any]] = {}
        self._missed_ticks = np.zeros(len(WHEEL_NAMES_IN_ORDER), dtype=np.int64)
        self._previous_ticks: np.ndarray | None = None

    def acting(self, name: str, stamp_s: float) -> list[FaultConfig]:
        """The faults on sensor ``name`` whose window holds ``stamp_s``."""
        return [f for f in self._on.get(name, ()) if f.start_s <= stamp_s < f.end_s]

    def before(self, sensor: Any, stamp_s: float) -> None:
        """Set the receiver's fault state for the epoch about to be measured."""
        if isinstance(sensor, Gnss):
            kinds = {f.kind for f in self.acting(sensor.name, stamp_s)}
            sensor.sky_lost = "gnss_outage" in kinds
            sensor.corrections_lost = "rtk_lost" in kinds

    def after(self, name: str, stamp_s: float, reading: Any, truth: Any) -> tuple[Any, Any]:
        """The reading (and its truth) as the faults acting at ``stamp_s`` leave it."""
        acting = self.acting(name, stamp_s)
        if isinstance(reading, WheelOdometry) and name in self._on:
            reading = self._count(reading, acting)
        if any(f.kind == "frozen" for f in acting) and name in self._last:
            last, last_truth = self._last[name]
            return _restamped(last, stamp_s), last_truth
        for fault in acting:
            if fault.kind == "lidar_blackout":
                reading, truth = _keep_points(reading, truth, np.zeros(len(reading.range_m), bool))
            elif fault.kind == "lidar_sector":
                off = wrap_angle(reading.azimuth_rad - np.radians(fault.azimuth_deg))
                keep = np.abs(off) > 0.5 * np.radians(fault.width_deg)
                reading, truth = _keep_points(reading, truth, keep)
            elif fault.kind in ("imu_spike", "imu_bias_step"):
                assert isinstance(reading, ImuSample)
                reading = dataclasses.replace(
                    reading,
                    specific_force_mps2=reading.specific_force_mps2 + np.array(fault.accel_mps2),
                    angular_velocity_radps=reading.angular_velocity_radps
                    + np.array(fault.gyro_radps),
                )
        if name in self._on:
            self._last[name] = (reading, truth)
        return reading, truth

    def _count(self, reading: WheelOdometry, acting: list[FaultConfig]) -> WheelOdometry:
        raw = np.asarray(reading.ticks, dtype=np.int64)
        if self._previous_ticks is not None:
            for fault in acting:
                if fault.kind == "encoder_stuck":
                    k = WHEEL_NAMES_IN_ORDER.index(fault.wheel)
                    self._missed_ticks[k] += raw[k] - self._previous_ticks[k]
        self._previous_ticks = raw
        if not self._missed_ticks.any():
            return reading
        return dataclasses.replace(reading, ticks=raw - self._missed_ticks)
