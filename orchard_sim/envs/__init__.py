"""Gymnasium environments: ``OrchardNav-v0``, the Scout in the orchard, driven by an agent.

``gymnasium.make("orchard_sim.envs:OrchardNav-v0")`` imports this module (which registers
the environment) and makes it, in a fresh interpreter too; after ``import orchard_sim.envs``
the short id ``"OrchardNav-v0"`` works as well. (Gymnasium 1.x no longer loads
environments from package entry points.) ``gymnasium.make_vec`` with either id gives
``num_envs`` copies, ``vectorization_mode="sync"`` or ``"async"`` (a process each).
"""

from __future__ import annotations

import gymnasium

ENV_ID = "OrchardNav-v0"

MAX_EPISODE_STEPS = 1200
"""The default scenario's 120 s at the default 0.1 s action period (a scenario's own
``sim.max_duration_s`` truncates an episode too)."""


def register_envs() -> None:
    """Register the environments with gymnasium (idempotent)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="orchard_sim.envs.orchard_nav:OrchardNavEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
        )


register_envs()
