"""orchard-sim: a MuJoCo digital twin of a Y-trellis pear orchard and an AgileX Scout 2.0."""

__version__ = "0.1.0"
