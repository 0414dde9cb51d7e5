"""Wind in the canopy: how far each leaf cluster has swayed at a given time.

Each cluster leans downwind by drag, proportional to the wind speed squared, and swings about
that lean at its branch's natural frequency with a phase of its own. Gusts raise the speed to
``gust_factor`` times the mean once every ``gust_period_s``. Stateless: a cluster's frequency
and phase come from its index (Weyl sequences), so every process and every sweep agree.
"""

from __future__ import annotations

import numpy as np

from orchard_sim.config import WindConfig

_PHASE_STEP = 0.6180339887498949  # golden ratio - 1
_FREQUENCY_STEP = 0.7548776662466927  # plastic number - 1 (independent of the phase)


class CanopySway:
    """Displacement of leaf clusters in the wind.

    Args:
        cfg: The wind (``realism.wind``).
    """

    def __init__(self, cfg: WindConfig) -> None:
        self.cfg = cfg
        towards = np.radians(cfg.direction_deg + 180.0)  # wind *from* direction_deg
        self.downwind_enu = np.array([np.sin(towards), np.cos(towards), 0.0])
        self._all: tuple[np.ndarray, np.ndarray] | None = None  # (2 pi f, phase) of 0..K-1

    def _terms(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Angular frequency 2 pi f (rad/s) and phase (rad) of the clusters ``index``."""
        phase = 2.0 * np.pi * ((index * _PHASE_STEP) % 1.0)
        frequency = self.cfg.sway_frequency_hz * (0.7 + 0.6 * ((index * _FREQUENCY_STEP) % 1.0))
        return 2.0 * np.pi * frequency, phase

    def _swing(self, omega: np.ndarray, phase: np.ndarray, time_s: float) -> np.ndarray:
        lean = self.cfg.sway_m_at_5mps * (self.speed_mps(time_s) / 5.0) ** 2
        swing = lean * (1.0 + 0.5 * np.sin(omega * time_s + phase))
        return swing[:, None] * self.downwind_enu

    def speed_mps(self, time_s: float) -> float:
        """Wind speed at ``time_s``: the mean, raised to the gust peak once a gust period."""
        cfg = self.cfg
        gust = max(0.0, float(np.sin(2.0 * np.pi * time_s / cfg.gust_period_s))) ** 2
        return cfg.speed_mps * (1.0 + (cfg.gust_factor - 1.0) * gust)

    def displacement_m(self, cluster: np.ndarray, time_s: float) -> np.ndarray:
        """(K, 3) displacement of ``cluster`` (indices) from its still-air place at ``time_s``."""
        return self._swing(*self._terms(np.asarray(cluster, dtype=float)), time_s)

    def displacement_of_all_m(
        self, n_clusters: int, time_s: float, only: np.ndarray | None = None
    ) -> np.ndarray:
        """``displacement_m(np.arange(n_clusters), time_s)``, the same to the bit.

        With ``only`` (indices), the other clusters' rows are left 0: a LiDAR scan needs the
        clusters within its range, not a 20 ha block's 215,000 (7 ms a scan). The clusters'
        frequencies and phases are kept between calls (13 ms a scan when recomputed).
        """
        if self._all is None or len(self._all[0]) != n_clusters:
            self._all = self._terms(np.arange(n_clusters, dtype=float))
        omega, phase = self._all
        if only is None:
            return self._swing(omega, phase, time_s)
        out = np.zeros((n_clusters, 3))
        out[only] = self._swing(omega[only], phase[only], time_s)
        return out
