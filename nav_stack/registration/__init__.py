"""Point-cloud registration: the rigid motion that lays one LiDAR scan onto another.

- :mod:`nav_stack.registration.icp`: point-to-point ICP (Besl and McKay 1992), the
  baseline of the ICP study.
"""
