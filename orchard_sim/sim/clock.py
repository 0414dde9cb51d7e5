"""Simulation time: a fixed physics step and a control period that is a whole number of them."""

from __future__ import annotations


def steps_per_period(rate_hz: float, physics_step_s: float) -> int:
    """Number of physics steps in one period of ``rate_hz``.

    Raises:
        ValueError: If the period is not a whole number (at least one) of physics steps.
    """
    ratio = 1.0 / (rate_hz * physics_step_s)
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
        raise ValueError(
            f"the period 1/{rate_hz:g} Hz must be a whole number of physics steps of "
            f"{physics_step_s:g} s"
        )
    return round(ratio)


class SimClock:
    """Counts physics steps; time is derived from the count so it never drifts.

    Args:
        physics_step_s: The MuJoCo timestep.
        control_rate_hz: Rate of the control loop; its period must be a whole number of
            physics steps.

    Raises:
        ValueError: If the control period is not a whole number of physics steps.
    """

    def __init__(self, physics_step_s: float, control_rate_hz: float) -> None:
        self.physics_step_s = physics_step_s
        self.steps_per_control = steps_per_period(control_rate_hz, physics_step_s)
        self.control_period_s = self.steps_per_control * physics_step_s
        self.physics_steps = 0

    @property
    def time_s(self) -> float:
        """Simulated time since reset."""
        return self.physics_steps * self.physics_step_s

    def advance(self, n_steps: int = 1) -> None:
        """Count ``n_steps`` physics steps."""
        self.physics_steps += n_steps

    def reset(self) -> None:
        """Back to t = 0."""
        self.physics_steps = 0
