"""The run harness: from a scenario to results, sweeps and gates.

Modules, each importing only those above it:

- ``overrides``: dotted-path overrides of a scenario (``--set``, sweep grids).
- ``session``: the simulation and the sensors wired together and reset.
- ``nav_setup``: what the robot is given (its context, the vector map) and its components.
- ``closed_loop``: one run in memory, the nav stack driving from sensor messages alone.
- ``prior_map``: the mapping drive, map files and the map cache.
- ``results``: a run's results folder.
- ``run``: a run: prior map, closed loop, results.
- ``sweep``: many runs in worker processes or on Ray; ``gate``: criteria over them.
"""
