"""ICARL: self-organizing partitions and cooperative response learning for
backing a truck and trailer (Hougen, Gini & Slagle, ICML 2000)."""

__version__ = "0.1.0"

NUMERICS = 3
"""The version of the numbers runs produce. Bump it with any change that
alters some run's results for the same seed and config (2: the exact
per-period kinematics; 3: the sensing's arctangent by arithmetic,
``sim.kinematics.arctan2``, within 2 ulp of the C library's). Sweep
directories, ``icarl train`` checkpoints and summaries record it, and a
resume or reuse across versions is refused, so results of two versions are
never mixed."""
