"""orchard-sim: a MuJoCo digital twin of a Y-trellis pear orchard and an AgileX Scout 2.0."""

import os

# Headless rendering on Mesa: MuJoCo picks its GL backend when it is first imported, so this
# must be set before anything imports mujoco. An explicit MUJOCO_GL in the environment wins.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
