"""The navigation stack: knows nothing of MuJoCo or the simulator, only messages in, commands out.

Nothing in this package may import ``mujoco`` or ``orchard_sim`` (a test checks it).
"""
