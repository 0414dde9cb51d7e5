"""The orchard: layout generation (pure data), survey import/export, MjSpec build, mesh."""

from __future__ import annotations

import numpy as np

from orchard_sim.config import OrchardConfig
from orchard_sim.world.layout import OrchardLayout, generate_layout
from orchard_sim.world.survey import layout_from_survey


def make_layout(cfg: OrchardConfig, rng: np.random.Generator) -> OrchardLayout:
    """The orchard of a scenario: read from ``cfg.survey_path`` if set, else generated."""
    if cfg.survey_path is not None:
        return layout_from_survey(cfg, cfg.survey_path, rng)
    return generate_layout(cfg, rng)


__all__ = ["OrchardLayout", "generate_layout", "layout_from_survey", "make_layout"]
