"""Checks of component parameters, with messages that name the parameter and its value."""

from __future__ import annotations


def require_positive(**values: float) -> None:
    """Raise ValueError naming the first of ``values`` that is not > 0."""
    for name, value in values.items():
        if not value > 0:
            raise ValueError(f"{name} = {value}: must be > 0")
