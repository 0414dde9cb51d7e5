"""Shared fixtures: small orchards that build in well under a second."""

from __future__ import annotations

import numpy as np
import pytest

from orchard_sim.config import OrchardConfig
from orchard_sim.world.layout import OrchardLayout, generate_layout


def small_orchard(**overrides: object) -> OrchardConfig:
    """Three rows of eight trees unless overridden."""
    fields: dict[str, object] = {"n_rows": 3, "trees_per_row": 8}
    fields.update(overrides)
    return OrchardConfig.model_validate(fields)


@pytest.fixture(scope="session")
def small_layout() -> OrchardLayout:
    return generate_layout(small_orchard(), np.random.default_rng(7))
