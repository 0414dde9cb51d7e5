"""Gymnasium environments: ``OrchardNav-v0``, the Scout in the orchard, driven by an agent.

``import orchard_sim.envs`` registers it (gymnasium also finds it through the
``gymnasium.envs`` entry point), then ``gymnasium.make("OrchardNav-v0")``.
"""

from __future__ import annotations

import gymnasium

ENV_ID = "OrchardNav-v0"


def register_envs() -> None:
    """Register the environments with gymnasium (idempotent)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="orchard_sim.envs.orchard_nav:OrchardNavEnv")


register_envs()
