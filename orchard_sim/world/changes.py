"""The orchard a run drives in, changed since its prior map was made (field realism).

Between the mapping drive and a run a few trees are removed, some leaf clusters are pruned or
fall, and the rest grow (``realism.orchard_changes``). The prior map keeps showing the
orchard as it was; the run's physics and sensors see it as it is now.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from orchard_sim.config import OrchardChangeConfig
from orchard_sim.world.layout import OrchardLayout


def changed_layout(
    layout: OrchardLayout, changes: OrchardChangeConfig, rng: np.random.Generator
) -> OrchardLayout:
    """``layout`` with trees removed, clusters pruned and the remaining foliage grown.

    Posts, wires, brackets, tags, lanes and terrain are untouched.
    """
    n_trees = len(layout.planted.tree_row)
    keep_tree = rng.random(n_trees) >= changes.removed_tree_fraction
    new_index = np.cumsum(keep_tree) - 1
    planted = layout.planted
    planted = dataclasses.replace(
        planted,
        tree_row=planted.tree_row[keep_tree],
        tree_index=planted.tree_index[keep_tree],
        tree_xy_m=planted.tree_xy_m[keep_tree],
        tree_height_m=planted.tree_height_m[keep_tree],
        tree_leader_angle_rad=planted.tree_leader_angle_rad[keep_tree],
    )
    canopy = layout.canopy
    keep_cluster = keep_tree[canopy.tree] & (
        rng.random(len(canopy.tree)) >= changes.pruned_cluster_fraction
    )
    canopy = dataclasses.replace(
        canopy,
        tree=new_index[canopy.tree[keep_cluster]],
        centre_xyz_m=canopy.centre_xyz_m[keep_cluster],
        radii_m=canopy.radii_m[keep_cluster] * (1.0 + changes.foliage_growth),
        yaw_rad=canopy.yaw_rad[keep_cluster],
    )
    return dataclasses.replace(
        layout,
        planted=planted,
        tree_base_xyz_m=layout.tree_base_xyz_m[keep_tree],
        tree_row_heading_rad=layout.tree_row_heading_rad[keep_tree],
        canopy=canopy,
    )
